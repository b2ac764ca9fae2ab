"""The paper's tables from run folders: best average return, mean +- std over seeds, as Markdown and CSV.

A run folder belongs to a table cell through its preset name, f"{row}-{agent}-{protocol}"
(experiments/). A cell with no run of its own preset takes a run of another preset that is the same
training (its config.json equal to the cell's preset in every field but the name, the folder and
where it ran: config.SAME_TRAINING_IGNORES), and says whose: e.g. the ablation's average-base hopper
is the MuJoCo table's hopper SAC-NF, so that one run fills both. Reads run folders only; never trains.
"""
from __future__ import annotations

import csv
import io
import json
import math
import os
from typing import Optional

from nfsac_jax import shape_table

# table -> (module of experiments with the rows, columns (agent, header), parameter-ratio pair)
TABLES = {
    "mujoco": ("experiments.mujoco", [("sac", "SAC"), ("sacnf", "SAC-NF"), ("td3", "TD3"), ("brax_sac", "Brax SAC")],
               ("sacnf", "sac")),
    "sparse": ("experiments.sparse", [("sac", "SAC"), ("sacnf", "SAC-NF"), ("td3", "TD3")], ("sacnf", "sac")),
    "pybullet": ("experiments.pybullet_analog",
                 [("gaussian", "Gaussian"), ("radial", "Radial"), ("planar", "Planar"), ("iaf", "IAF")], None),
    "ablation": ("experiments.ablation", [("conditional", "conditional"), ("average", "average")], None),
}


def find_runs(roots, configs: Optional[dict] = None) -> dict[str, str]:
    """preset name -> run folder (the most recently finished one if several). A preset with no
    finished folder (summary.json) maps to its newest unfinished one (metrics.csv only: a run
    stopped or still going), read by `_summary_of`; finished folders always win, and a part of a
    larger run (config first_seed > 0: README, --first-seed) only where nothing else is there.
    `configs` (a dict), if given, receives every run folder's config.json by folder (`_config_of`'s
    cache), so that the table does not read them again."""
    from nfsac_jax import structural

    found, unfinished = {}, {}
    for root in roots:
        for folder, dirs, files in os.walk(root):
            if structural.PLAN in files:  # a structural sweep counts as one run, of its shared preset
                dirs[:] = []  # its runs are read through it (structural.summary_of)
                stamp = "summary.json" if "summary.json" in files else structural.PLAN
                preset, part = structural.read_plan(folder)["config"].get("preset"), False
            else:
                stamp = "summary.json" if "summary.json" in files else "metrics.csv"
                if "config.json" not in files or stamp not in files:
                    continue
                with open(os.path.join(folder, "config.json")) as f:
                    config = json.load(f)
                if configs is not None:
                    configs[folder] = config
                preset, part = config.get("preset"), bool(config.get("first_seed"))
            pool = found if stamp == "summary.json" else unfinished
            rank = (not part, os.path.getmtime(os.path.join(folder, stamp)))  # whole runs first, then newest
            if preset and (preset not in pool or rank > pool[preset][1]):
                pool[preset] = (folder, rank)
    return {k: v[0] for k, v in {**unfinished, **found}.items()}


def _summary_of(folder: str) -> dict:
    """summary.json of a finished run; for an unfinished one, the same figures from its
    metrics.csv (runner.summarize over the evaluations so far), with "finished": False and the
    step of the last evaluated policy (0: none yet). A structural sweep's top folder: every
    setting of its runs (structural.summary_of)."""
    from nfsac_jax import structural

    if structural.is_sweep(folder):
        return structural.summary_of(folder)
    path = os.path.join(folder, "summary.json")
    if os.path.exists(path):
        with open(path) as f:
            return dict(json.load(f), finished=True)
    summary, evaluated = summary_from_metrics(folder)
    return dict(summary, finished=False, evaluated_steps=evaluated)


def summary_from_metrics(folder: str, wall_s: float = float("nan")) -> tuple[dict, int]:
    """(summary, step of the last evaluated policy) of a run folder from its config.json and
    metrics.csv alone: `runner.summarize` over the evaluations in the CSV (what the run writes as
    summary.json when it finishes); `policy_params` None (a run counts them when it finishes)."""
    from nfsac_jax.plots import read_metrics
    from nfsac_jax.runner import summarize

    with open(os.path.join(folder, "config.json")) as f:
        config = json.load(f)
    from nfsac_jax.sweep import column

    names = [column(n) for n in config.get("sweep") or {}]
    rows, evaluated = [], 0
    for seed, seed_rows in read_metrics(folder, by_agent=True).items():
        for r in seed_rows:
            scored = math.isfinite(r["eval_return"])
            if scored:  # eval_mode overlap reports an evaluation after its policy's step
                evaluated = max(evaluated, int(r.get("eval_env_steps", r["env_steps"])))
            rows.append({**{n: r[n] for n in names}, "seed": int(r["seed"]), "env_steps": int(r["env_steps"]),
                         "eval_return": r["eval_return"] if scored else ""})
    if names:  # a sweep: per setting, never one mean over settings (runner.summarize_sweep)
        from nfsac_jax.config import Config
        from nfsac_jax.runner import summarize_sweep

        cfg = Config(seeds=int(config["seeds"]), sweep=tuple((n, tuple(v)) for n, v in config["sweep"].items()))
        summary = dict(summarize_sweep(rows, cfg, wall_s), policy_params=None)
        return summary, evaluated
    summary = dict(summarize(rows, int(config["seeds"]), wall_s=wall_s), policy_params=None)
    return summary, evaluated


def _same_training(preset: str, runs: dict[str, str], configs: dict) -> Optional[tuple[str, str]]:
    """(other preset, its folder) of a run that trained exactly what `preset` would (a finished one
    before an unfinished one), or None. `configs` caches the runs' config.json by folder."""
    from nfsac_jax.config import SAME_TRAINING_IGNORES, ConfigError, config_difference, resolve

    try:
        cfg = resolve(preset)
    except ConfigError:  # no such preset (a column some rows lack)
        return None
    found = []
    for other, folder in sorted(runs.items()):
        config = _config_of(folder, configs)
        if other == preset or config is None:  # (a structural sweep's folder has none)
            continue
        if config_difference(config, cfg, ignore=SAME_TRAINING_IGNORES) is None:
            found.append((not os.path.exists(os.path.join(folder, "summary.json")), other, folder))
    return min(found)[1:] if found else None


def _config_of(folder: str, configs: dict) -> Optional[dict]:
    """A run folder's config.json (None without one: a structural sweep), cached in `configs`."""
    if folder not in configs:
        path = os.path.join(folder, "config.json")
        if not os.path.exists(path):
            return None
        with open(path) as f:
            configs[folder] = json.load(f)
    return configs[folder]


def _cell(s: dict) -> str:
    """mean +- std of the best returns; a sweep's cell lists every setting's (never one mean); a run of
    one seed has no spread, so its cell says so instead of "+- 0"."""
    if "settings" in s:
        from nfsac_jax.sweep import label

        return "<br>".join(f"{label(p['hparams'])}: {p['max_eval_return_mean']:.0f} +- {p['max_eval_return_std']:.0f}"
                           for p in s["settings"])
    if len(s.get("per_seed_max_eval_return") or ()) == 1:
        return f"{s['max_eval_return_mean']:.0f} (1 seed)"
    return f"{s['max_eval_return_mean']:.0f} +- {s['max_eval_return_std']:.0f}"


def _rows_of(table):
    import importlib

    module = importlib.import_module(TABLES[table][0])
    if table == "pybullet":
        return list(module.TABLE)
    if table == "ablation":
        return [f"ablation_{t}" for t in module.TASKS]
    return list(module.TASKS)


TOY_TASKS = ("four_goals", "pitfall")


def _toy_runs(roots) -> list[tuple[str, dict, dict]]:
    """(folder, config, summary) of every finished toy run under roots."""
    out = []
    for root in roots:
        for folder, _, files in sorted(os.walk(root)):
            if "config.json" not in files or "summary.json" not in files:
                continue
            with open(os.path.join(folder, "config.json")) as f:
                config = json.load(f)
            if config.get("env") not in TOY_TASKS:
                continue
            with open(os.path.join(folder, "summary.json")) as f:
                out.append((folder, config, json.load(f)))
    return out


def _per_seed(values, fmt="{}") -> str:
    return " ".join(fmt.format(v) for v in values) if values is not None else "-"


def build_toy(roots) -> tuple[str, str, list[dict]]:
    """(markdown, csv, records): one row per finished toy run, ranked within each task by goals
    reached per seed (four_goals, mean over seeds) or by the mean goal share (pitfall). A run whose
    summary.json predates these measures shows '-' and ranks last."""
    records = []
    for folder, cfg, summary in _toy_runs(roots):
        agent = "SAC" if cfg["policy"] == "gaussian" else f"SAC-NF ({cfg['flows']} {cfg['policy']})"
        # a sweep run: one row per setting, with its swept values (its measures are per setting)
        for s in summary.get("settings") or [summary]:
            hp = s.get("hparams", {})
            label = ", ".join(f"{k}={v:g}" for k, v in hp.items())
            rec = {"task": cfg["env"], "run": f"{folder} [{label}]" if hp else folder, "agent": agent,
                   "alpha": hp.get("alpha", cfg["alpha"]), "autotune": cfg.get("autotune", False),
                   "seeds": cfg["seeds"], "steps": summary.get("env_steps"),
                   "max_eval_return_mean": s.get("max_eval_return_mean")}
            if cfg["env"] == "four_goals":
                goals = s.get("goals_reached_per_seed")
                rec["goals_reached_per_seed"] = _per_seed(goals)
                rec["goals_reached_mean"] = float(sum(goals) / len(goals)) if goals else None
                rec["rank_by"] = rec["goals_reached_mean"]
            else:
                for o in ("goal", "pit", "strip"):
                    shares = s.get(f"{o}_share_per_seed")
                    rec[f"{o}_share_per_seed"] = _per_seed(shares, "{:.2f}")
                    rec[f"{o}_share_mean"] = float(sum(shares) / len(shares)) if shares else None
                rec["rank_by"] = rec["goal_share_mean"]
            records.append(rec)
    records.sort(key=lambda r: (r["task"], r["rank_by"] is None, -(r["rank_by"] or 0.0), r["run"]))
    lines = []
    for task in TOY_TASKS:
        rows = [r for r in records if r["task"] == task]
        if not rows:
            continue
        if task == "four_goals":
            head = ["run", "agent", "alpha", "goals reached per seed", "mean", "best eval return"]
            cells = [[r["run"], r["agent"], _alpha(r), r["goals_reached_per_seed"], _num(r["goals_reached_mean"], "{:.1f}"),
                      _num(r["max_eval_return_mean"], "{:.2f}")] for r in rows]
        else:
            head = ["run", "agent", "alpha", "goal share per seed", "pit share per seed", "strip share per seed",
                    "mean goal share", "best eval return"]
            cells = [[r["run"], r["agent"], _alpha(r), r["goal_share_per_seed"], r["pit_share_per_seed"],
                      r["strip_share_per_seed"], _num(r["goal_share_mean"], "{:.2f}"),
                      _num(r["max_eval_return_mean"], "{:.2f}")] for r in rows]
        lines += [f"### {task}", "", "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        lines += ["| " + " | ".join(c) + " |" for c in cells] + [""]
    for r in records:
        del r["rank_by"]
    if not lines:
        lines = ["(no finished four_goals or pitfall run under " + ", ".join(map(str, roots)) + ")", ""]
    note = ("Per seed, 100 sampled episodes of the trained policy (nfsac_jax/toy_metrics.py): four_goals, the "
            "goals at which >= 5% of them end within 0.25; pitfall, the share that reach the goal, fall into the "
            "pit, end in the strip. Ranked by the mean over seeds.\n")
    return "\n".join(lines) + "\n" + note, records_csv(records, ("task", "run")), records


def _alpha(rec) -> str:
    return f"{rec['alpha']:g} (autotune)" if rec["autotune"] else f"{rec['alpha']:g}"


def _num(value, fmt) -> str:
    return "-" if value is None else fmt.format(value)


def build(table: str, roots, protocol: str = "fast") -> tuple[str, str, list[dict]]:
    """(markdown, csv, records) for one table; missing cells are '-'. `toy` ignores the protocol;
    `shape` reads the runs' analysis.json (nfsac_jax/shape_table.py), not their returns."""
    if table == "toy":
        return build_toy(roots)
    if table not in TABLES and table != "shape":
        raise ValueError(f"table: unknown table {table!r}; allowed: {', '.join(TABLES)}, shape, toy")
    from experiments._protocols import PROTOCOLS

    if protocol not in PROTOCOLS:
        raise ValueError(f"protocol: got {protocol!r}; allowed: {', '.join(PROTOCOLS)}")
    configs: dict = {}  # run folder -> its config.json, read once (find_runs, _config_of)
    runs = find_runs(roots, configs)
    if table == "shape":
        md, records = shape_table.build(runs, protocol)
        return md, records_csv(records, ("task", "policy")), records
    _, columns, ratio = TABLES[table]
    records = []
    header = ["task"] + [h for _, h in columns] + (["policy params NF/SAC"] if ratio else [])
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for row in _rows_of(table):
        cells, rec, params = [row], {"task": row, "protocol": protocol}, {}
        for agent, head in columns:
            preset = f"{row}-{agent}-{protocol}"
            folder, shared = runs.get(preset), None
            if folder is None and (same := _same_training(preset, runs, configs)):
                shared, folder = same
            if folder is None:
                cells.append("-")
                continue
            s = _summary_of(folder)
            cell = _cell(s)
            if not s["finished"] and not s["evaluated_steps"]:  # started, nothing evaluated yet
                cell = f"- (unfinished: {s['env_steps'] / 1000:.0f}k steps, no evaluation yet)"
            elif not s["finished"]:
                cell += (f" (unfinished: {s['env_steps'] / 1000:.0f}k steps, "
                         f"evaluated to {s['evaluated_steps'] / 1000:.0f}k)")
            if shared:
                cell += f" (the {shared} run: the same training)"
                rec[f"{head}_run"] = shared
            config = _config_of(folder, configs) or {}
            first = config.get("first_seed") or 0
            if first:  # a part of a larger run (--first-seed), not yet merged with the others
                seeds = config["seeds"]
                cell += f" (seeds {first}-{first + seeds - 1} only: a part, nfsac merge)"
                rec[f"{head}_seeds"] = f"{first}-{first + seeds - 1}"
            cells.append(cell)
            if "settings" in s:  # a sweep: one mean +- std per setting
                from nfsac_jax.sweep import label

                for point in s["settings"]:
                    tag = label(point["hparams"]).replace(", ", " ")
                    rec[f"{head} {tag}_mean"] = point["max_eval_return_mean"]
                    rec[f"{head} {tag}_std"] = point["max_eval_return_std"]
            else:
                rec[f"{head}_mean"], rec[f"{head}_std"] = s["max_eval_return_mean"], s["max_eval_return_std"]
            rec[f"{head}_steps"], rec[f"{head}_finished"] = s["env_steps"], s["finished"]
            params[agent] = s.get("policy_params")
        if ratio:
            a, b = params.get(ratio[0]), params.get(ratio[1])
            value = f"{a / b:.2f}" if a and b else "-"
            cells.append(value)
            rec["param_ratio"] = a / b if a and b else None
        lines.append("| " + " | ".join(cells) + " |")
        records.append(rec)
    note = (f"\nBest average evaluation return (deterministic policy), mean +- std over seeds; "
            f"protocol {protocol}. A cell marked unfinished is read from the metrics.csv of a run that has "
            f"not finished (no summary.json): its best evaluation so far, with the environment steps trained and those of the last "
            f"evaluated policy. A cell marked 'the same training' is the run of the preset it names, whose "
            f"config equals this cell's preset but for its name.\n")
    return "\n".join(lines) + "\n" + note, records_csv(records, ("task",)), records


def records_csv(records: list[dict], first: tuple) -> str:
    """CSV text of a table's records: every key of any record a column, the `first` ones first."""
    buf = io.StringIO()
    fields = sorted({k for r in records for k in r}, key=lambda k: (k not in first, k))
    writer = csv.DictWriter(buf, fieldnames=fields)
    writer.writeheader()
    writer.writerows(records)
    return buf.getvalue()
