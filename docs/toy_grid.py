"""The toy grid of issue #21: where does SAC-NF's multimodality claim hold?

    python docs/toy_grid.py [--tasks four_goals,pitfall] [--jobs 4] [--csv-dir docs/toy_grid]
                            [--runs runs/toy_grid] [--deadline-s 0] [--only NAME,...]

For each task: SAC-NF over alpha x flow kind x number of flows, and Gaussian SAC over the same
alphas and with --autotune, 5 seeds each, at the paper's toy settings (the task's presets,
experiments/toy.py, with only the grid's fields changed). Alpha is a sweep (nfsac_jax/sweep.py):
each (task, policy kind, flow count) is ONE training program of the alphas x 5 seeds vmapped (20
agents), Gaussian SAC one program over the alphas, SAC --autotune a program of its own (11 programs
per task). After training, the per-seed measures of nfsac_jax.toy_metrics, per (alpha setting,
seed), from the program's run folder (`toy_metrics.sweep_reports`: each setting's seeds get the keys
of the plain run, so a row is what the plain run with that alpha measures): goals reached per seed
and the gap statistic's best k at the start state and on the way (four_goals), goal / pit / strip
shares per seed (pitfall). One CSV row per setting, appended (and flushed) as soon as its program
finishes, to CSV_DIR/TASK.csv; settings already in the CSV are skipped (a program sweeps only its
missing alphas; one with none missing does not run), so a rerun resumes the grid.
`--jobs N` trains N programs at once in N processes (each pinned to one XLA CPU thread);
`--deadline-s S` submits no new program after S seconds (those running finish).
`--report` prints the CSVs as the Markdown tables of docs/TOY.md and trains nothing.
"""
from __future__ import annotations

import argparse
import concurrent.futures as cf
import csv
import multiprocessing
import os
import platform
import sys
import time

ALPHAS = (0.05, 0.2, 0.5, 1.0)
KINDS = ("radial", "planar", "iaf")
FLOW_COUNTS = (4, 2, 8)  # the paper's 4 first, so a cut-short grid has it
TASKS = ("four_goals", "pitfall")

FIELDS = ("task", "setting", "program", "agents", "policy", "flows", "alpha", "autotune", "seeds", "steps",
          "goals_reached_per_seed", "goals_reached_mean", "seeds_with_3_goals",
          "best_k_start_per_seed", "seeds_multimodal_start", "best_k_way_per_seed",
          "goal_share_per_seed", "pit_share_per_seed", "strip_share_per_seed", "elsewhere_share_per_seed",
          "max_eval_return_mean", "train_wall_s", "measure_wall_s", "machine")


def programs(task: str) -> list[dict]:
    """The training programs of one task, SAC first, then SAC-NF by flow count (4, 2, 8), kind; each
    with its settings (one per alpha, or the autotune one) in the order of the sweep."""
    def sweep_of(name, preset, **fields):
        return dict(name=name, preset=preset, fields=fields, alphas=ALPHAS,
                    settings=[f"{name}-a{a:g}" for a in ALPHAS])

    out = [sweep_of(f"{task}-sac", f"{task}-sac"),
           dict(name=f"{task}-sac-autotune", preset=f"{task}-sac", fields=dict(alpha=1.0, autotune=True),
                alphas=None, settings=[f"{task}-sac-autotune"])]
    for n in FLOW_COUNTS:
        for kind in KINDS:
            out.append(sweep_of(f"{task}-{kind}{n}", f"{task}-sacnf", policy=kind, flows=n))
    return out


def settings(task: str) -> list[str]:
    """Every setting name of one task, in grid order (that of `programs`)."""
    return [name for p in programs(task) for name in p["settings"]]


def todo_programs(tasks, done: dict, only=None) -> list:
    """(task, program, alphas to sweep or None) still to run, the paper's 4 flows (and SAC) of every
    task first, then 2 flows, then 8: a cut-short grid has the paper's family on both tasks.
    done: {task: finished setting names}; only: setting names to restrict to (None: all)."""
    def tier(p):
        flows = p["fields"].get("flows")
        return 0 if flows in (None, 4) else FLOW_COUNTS.index(flows)

    out = []
    for task in tasks:
        for p in programs(task):
            wanted = [s for s in p["settings"] if s not in done.get(task, set()) and (only is None or s in only)]
            if not wanted:
                continue
            alphas = None if p["alphas"] is None else tuple(a for a, s in zip(p["alphas"], p["settings"]) if s in wanted)
            out.append((tier(p), task, p, alphas))
    out.sort(key=lambda t: t[0])  # stable: within a tier, task order, then program order
    return [t[1:] for t in out]


def _joined(values, fmt="{}") -> str:
    return " ".join(fmt.format(v) for v in values)


def machine() -> str:
    import jax

    return f"{platform.node()} {os.cpu_count()} cpus, jax {jax.__version__} {jax.default_backend()}"


def run_program(task: str, prog: dict, alphas, runs_dir: str) -> list:
    """Train one program (the alphas given x 5 vmapped seeds; alphas None: a plain run) and measure
    every (alpha setting, seed) from its run folder; returns its CSV rows, one per setting."""
    from nfsac_jax import toy_metrics
    from nfsac_jax.config import resolve
    from nfsac_jax.runner import load_all, run

    out = os.path.join(runs_dir, task, prog["name"])
    overrides = dict(prog["fields"])
    if alphas is not None:
        overrides["sweep"] = {"alpha": list(alphas)}
    cfg = resolve(prog["preset"], out=out, **overrides)
    t0 = time.perf_counter()
    result = run(cfg, overwrite=True, progress=False)
    t1 = time.perf_counter()
    program, params = load_all(out)  # the saved policies: what the run folder holds
    if alphas is None:
        reps, summaries = [toy_metrics.seed_report(program, params, task)], [result.summary]
        names = prog["settings"]
    else:
        reps = toy_metrics.sweep_reports(program, params, task, cfg.seeds)
        summaries = result.summary["settings"]
        names = [f"{prog['name']}-a{a:g}" for a in alphas]
        got = [float(s["hparams"]["alpha"]) for s in summaries]
        if got != [float(a) for a in alphas]:  # the run folder's settings must be the grid's, in order
            raise RuntimeError(f"{prog['name']}: summary settings {got} are not the sweep {list(alphas)}")
    t2 = time.perf_counter()
    agents = cfg.seeds * len(names)
    rows = []
    for name, rep, summ in zip(names, reps, summaries):
        alpha = float(summ["hparams"]["alpha"]) if alphas is not None else cfg.alpha
        ks = rep["best_k_per_seed"]
        row = dict(task=task, setting=name, program=prog["name"], agents=agents, policy=cfg.policy,
                   flows=cfg.flows, alpha=alpha, autotune=cfg.autotune, seeds=cfg.seeds, steps=cfg.steps,
                   best_k_start_per_seed=_joined(k[0] for k in ks),
                   seeds_multimodal_start=sum(k[0] >= 2 for k in ks),
                   best_k_way_per_seed=_joined("/".join(str(v) for v in k[1:]) for k in ks),
                   max_eval_return_mean=round(summ["max_eval_return_mean"], 3),
                   train_wall_s=round(t1 - t0, 1), measure_wall_s=round(t2 - t1, 1), machine=machine())
        if task == "four_goals":
            goals = rep["goals_reached_per_seed"]
            row.update(goals_reached_per_seed=_joined(goals), goals_reached_mean=sum(goals) / len(goals),
                       seeds_with_3_goals=sum(g >= 3 for g in goals))
        else:
            for o in toy_metrics.PITFALL_OUTCOMES:
                row[f"{o}_share_per_seed"] = _joined(rep[f"{o}_share_per_seed"], "{:.2f}")
        rows.append(row)
    return rows


def done_settings(path: str) -> set:
    if not os.path.exists(path):
        return set()
    with open(path) as f:
        return {r["setting"] for r in csv.DictReader(f) if r.get("machine")}  # a cut line has no machine


def append_row(path: str, row: dict) -> None:
    new = not os.path.exists(path) or os.path.getsize(path) == 0
    if not new:
        with open(path, newline="") as f:
            reader = csv.DictReader(f)
            old = list(reader)
            header = tuple(reader.fieldnames or ())
        if header != FIELDS:  # a CSV of an older FIELDS: rewrite it with the current columns (blank where new)
            tmp = path + ".tmp"
            with open(tmp, "w", newline="") as f:
                writer = csv.DictWriter(f, fieldnames=FIELDS)
                writer.writeheader()
                for r in old:
                    writer.writerow({k: r.get(k, "") for k in FIELDS})
            os.replace(tmp, path)
    with open(path, "a", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=FIELDS)
        if new:
            writer.writeheader()
        writer.writerow({k: row.get(k, "") for k in FIELDS})
        f.flush()
        os.fsync(f.fileno())


def report(csv_dir: str) -> str:
    """Markdown tables of every finished setting in CSV_DIR/TASK.csv (for docs/TOY.md), in grid order,
    and the settings that met the preset criterion (four_goals: best k >= 2 at the start in >= 4 of 5
    seeds and >= 3 goals in every seed; pitfall: best k >= 2 in >= 4 of 5 seeds and the goal reached
    by >= 10% of every seed's episodes)."""
    lines = []
    for task in TASKS:
        path = os.path.join(csv_dir, f"{task}.csv")
        if not os.path.exists(path):
            continue
        with open(path) as f:
            rows = {r["setting"]: r for r in csv.DictReader(f) if r.get("machine")}
        order = settings(task)
        ran = [rows[n] for n in order if n in rows]
        missing = [n for n in order if n not in rows]
        lines += [f"### {task}: {len(ran)} of {len(order)} settings", ""]
        if task == "four_goals":
            head = ["setting", "goals reached per seed", "mean", "best k at the start per seed",
                    "best k on the way (steps 1/2/3) per seed", "max eval return", "program: agents, train s"]
            cells = [[r["setting"], r["goals_reached_per_seed"], f"{float(r['goals_reached_mean']):.1f}",
                      r["best_k_start_per_seed"], r["best_k_way_per_seed"], r["max_eval_return_mean"],
                      _program_cell(r)] for r in ran]
        else:
            head = ["setting", "goal share per seed", "pit share per seed", "strip share per seed",
                    "best k at the start per seed", "best k on the way (steps 3/9/17) per seed", "max eval return",
                    "program: agents, train s"]
            cells = [[r["setting"], r["goal_share_per_seed"], r["pit_share_per_seed"], r["strip_share_per_seed"],
                      r["best_k_start_per_seed"], r["best_k_way_per_seed"], r["max_eval_return_mean"],
                      _program_cell(r)] for r in ran]
        lines += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        lines += ["| " + " | ".join(c) + " |" for c in cells]
        met = [r["setting"] for r in ran if r["policy"] != "gaussian" and meets_criterion(task, r)]
        lines += ["", f"Met the preset criterion: {', '.join(met) if met else 'none'}."]
        if missing:
            lines += [f"Not run: {', '.join(missing)}."]
        machines = sorted({r["machine"] for r in ran})
        lines += [f"Machines: {'; '.join(machines)}.", ""]
    return "\n".join(lines)


def _program_cell(row: dict) -> str:
    """'20, 1800.0' (agents in the setting's training program, its training wall time); rows of
    the grid's first version (one program per setting, no program column) had 5 agents."""
    return f"{row.get('agents') or row['seeds']}, {row['train_wall_s']}"


def meets_criterion(task: str, row: dict) -> bool:
    start_k = [int(k) for k in row["best_k_start_per_seed"].split()]
    multimodal = sum(k >= 2 for k in start_k) >= 4
    if task == "four_goals":
        return multimodal and all(int(g) >= 3 for g in row["goals_reached_per_seed"].split())
    return multimodal and all(float(g) >= 0.10 for g in row["goal_share_per_seed"].split())


def _bad(message: str) -> int:
    print(f"toy_grid: error: {message}", file=sys.stderr)
    return 2


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--tasks", default=",".join(TASKS))
    parser.add_argument("--jobs", type=int, default=1)
    parser.add_argument("--csv-dir", default=os.path.join(os.path.dirname(os.path.abspath(__file__)), "toy_grid"))
    parser.add_argument("--runs", default="runs/toy_grid")
    parser.add_argument("--deadline-s", type=float, default=0.0, help="submit nothing new after S seconds (0: none)")
    parser.add_argument("--only", help="comma-separated setting names (default: the whole grid)")
    parser.add_argument("--report", action="store_true", help="print the Markdown tables of the CSVs; train nothing")
    args = parser.parse_args(argv)
    if args.report:
        print(report(args.csv_dir))
        return 0
    tasks = [t for t in args.tasks.split(",") if t]
    if not tasks or any(t not in TASKS for t in tasks):
        return _bad(f"tasks: got {args.tasks!r}; allowed: comma-separated {', '.join(TASKS)}")
    if args.jobs < 1:
        return _bad(f"jobs: must be an integer >= 1, got {args.jobs}")
    os.makedirs(args.csv_dir, exist_ok=True)
    only = set(args.only.split(",")) if args.only else None
    done = {t: done_settings(os.path.join(args.csv_dir, f"{t}.csv")) for t in tasks}
    todo = todo_programs(tasks, done, only)
    n_settings = sum(len(p["settings"]) if alphas is None else len(alphas) for _, p, alphas in todo)
    print(f"toy_grid: {len(todo)} programs ({n_settings} settings) to run, {args.jobs} at once", flush=True)
    # one XLA CPU thread per process: N small programs side by side use N cores better than one
    # program spread thin (the toy networks are far too small for intra-op parallelism)
    os.environ.setdefault("XLA_FLAGS", "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1")
    t0 = time.perf_counter()
    ctx = multiprocessing.get_context("spawn")  # JAX is not fork-safe
    with cf.ProcessPoolExecutor(max_workers=args.jobs, mp_context=ctx) as pool:
        pending, queue = {}, list(todo)
        while queue or pending:
            while queue and len(pending) < args.jobs and not (args.deadline_s and time.perf_counter() - t0 > args.deadline_s):
                task, prog, alphas = queue.pop(0)
                what = prog["name"] + ("" if alphas is None else f" (alpha {', '.join(f'{a:g}' for a in alphas)})")
                print(f"toy_grid: {what} started at {time.perf_counter() - t0:.0f}s", flush=True)
                pending[pool.submit(run_program, task, prog, alphas, args.runs)] = (what, task)
            if not pending:
                break
            finished, _ = cf.wait(pending, return_when=cf.FIRST_COMPLETED)
            for fut in finished:
                what, task = pending.pop(fut)
                try:
                    rows = fut.result()
                except Exception as err:  # one failed program must not lose the others
                    print(f"toy_grid: {what} failed: {type(err).__name__}: {err}", flush=True)
                    continue
                for row in rows:
                    append_row(os.path.join(args.csv_dir, f"{task}.csv"), row)
                print(f"toy_grid: {what} done ({rows[0]['train_wall_s']}s train, {rows[0]['measure_wall_s']}s "
                      f"measure) at {time.perf_counter() - t0:.0f}s", flush=True)
    left = len(queue)
    print(f"toy_grid: finished in {time.perf_counter() - t0:.0f}s; {left} programs not started", flush=True)
    return 0


if __name__ == "__main__":
    sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    sys.exit(main())
