"""The paper's tables from run folders: best average return, mean +- std over seeds, as Markdown and CSV.

A run folder belongs to a table cell through its preset name, f"{row}-{agent}-{protocol}"
(experiments/). Reads run folders only; never trains.
"""
from __future__ import annotations

import csv
import io
import json
import os

# table -> (module of experiments with the rows, columns (agent, header), parameter-ratio pair)
TABLES = {
    "mujoco": ("experiments.mujoco", [("sac", "SAC"), ("sacnf", "SAC-NF"), ("td3", "TD3")], ("sacnf", "sac")),
    "sparse": ("experiments.sparse", [("sac", "SAC"), ("sacnf", "SAC-NF"), ("td3", "TD3")], ("sacnf", "sac")),
    "pybullet": ("experiments.pybullet_analog",
                 [("gaussian", "Gaussian"), ("radial", "Radial"), ("planar", "Planar"), ("iaf", "IAF")], None),
    "ablation": ("experiments.ablation", [("conditional", "conditional"), ("average", "average")], None),
}


def find_runs(roots) -> dict[str, str]:
    """preset name -> run folder (the most recently finished one if several). A preset with no
    finished folder (summary.json) maps to its unfinished one (metrics.csv only: a run stopped or
    still going), read by `_summary_of`; finished folders always win."""
    found, unfinished = {}, {}
    for root in roots:
        for folder, _, files in os.walk(root):
            if "config.json" not in files:
                continue
            finished = "summary.json" in files
            if not finished and "metrics.csv" not in files:
                continue
            with open(os.path.join(folder, "config.json")) as f:
                preset = json.load(f).get("preset")
            if not preset:
                continue
            pool = found if finished else unfinished
            stamp = os.path.join(folder, "summary.json" if finished else "metrics.csv")
            if preset not in pool or os.path.getmtime(stamp) > os.path.getmtime(
                    os.path.join(pool[preset], "summary.json" if finished else "metrics.csv")):
                pool[preset] = folder
    return {**unfinished, **found}


def _summary_of(folder: str) -> dict:
    """summary.json of a finished run; for an unfinished one, the same figures from its
    metrics.csv (best evaluation per seed, mean and std over seeds) with "finished": False."""
    path = os.path.join(folder, "summary.json")
    if os.path.exists(path):
        with open(path) as f:
            return dict(json.load(f), finished=True)
    from nfsac_jax.runner import summarize

    rows, evaluated = [], 0
    with open(os.path.join(folder, "metrics.csv"), newline="") as f:
        for r in csv.DictReader(f):
            try:
                row = {"seed": int(r["seed"]), "env_steps": int(r["env_steps"]),
                       "eval_return": float(r["eval_return"]) if r.get("eval_return") else ""}
                if row["eval_return"] != "":
                    # the step of the last evaluated policy (eval_mode overlap reports evaluations late)
                    evaluated = max(evaluated, int(r.get("eval_env_steps") or r["env_steps"]))
            except (TypeError, ValueError):  # a line cut short by a killed process: skip it
                continue
            rows.append(row)
    seeds = max((r["seed"] for r in rows), default=-1) + 1
    with open(os.path.join(folder, "config.json")) as f:
        params = json.load(f).get("policy_params")
    if not evaluated:  # no finished evaluation yet: no figures to summarise
        nan = float("nan")
        return {"max_eval_return_mean": nan, "max_eval_return_std": nan, "policy_params": params,
                "env_steps": max((r["env_steps"] for r in rows), default=0), "finished": False,
                "evaluated_steps": 0}
    return dict(summarize(rows, seeds, wall_s=float("nan")), policy_params=params, finished=False,
                evaluated_steps=evaluated)


def _rows_of(table):
    import importlib

    module = importlib.import_module(TABLES[table][0])
    if table == "pybullet":
        return list(module.TABLE)
    if table == "ablation":
        return [f"ablation_{t}" for t in module.TASKS]
    return list(module.TASKS)


def build(table: str, roots, protocol: str = "fast") -> tuple[str, str, list[dict]]:
    """(markdown, csv, records) for one table; missing cells are '-'."""
    if table not in TABLES:
        raise ValueError(f"table: unknown table {table!r}; allowed: {', '.join(TABLES)}")
    if protocol not in ("fast", "paper"):
        raise ValueError(f"protocol: got {protocol!r}; allowed: fast, paper")
    runs = find_runs(roots)
    _, columns, ratio = TABLES[table]
    records = []
    header = ["task"] + [h for _, h in columns] + (["policy params NF/SAC"] if ratio else [])
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for row in _rows_of(table):
        cells, rec, params = [row], {"task": row, "protocol": protocol}, {}
        for agent, head in columns:
            folder = runs.get(f"{row}-{agent}-{protocol}")
            if folder is None:
                cells.append("-")
                continue
            s = _summary_of(folder)
            cell = f"{s['max_eval_return_mean']:.0f} +- {s['max_eval_return_std']:.0f}"
            if not s["finished"] and not s["evaluated_steps"]:  # started, nothing evaluated yet
                cell = f"- (unfinished: {s['env_steps'] / 1000:.0f}k steps, no evaluation yet)"
            elif not s["finished"]:
                cell += (f" (unfinished: {s['env_steps'] / 1000:.0f}k steps, "
                         f"evaluated to {s['evaluated_steps'] / 1000:.0f}k)")
            cells.append(cell)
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
    buf = io.StringIO()
    fields = sorted({k for r in records for k in r}, key=lambda k: (k != "task", k))
    writer = csv.DictWriter(buf, fieldnames=fields)
    writer.writeheader()
    writer.writerows(records)
    note = (f"\nBest average evaluation return (deterministic policy), mean +- std over seeds; "
            f"protocol {protocol}. A cell marked unfinished is read from the metrics.csv of a run that has "
            f"not finished (no summary.json): its best evaluation so far, with the environment steps trained and those of the last "
            f"evaluated policy.\n")
    return "\n".join(lines) + "\n" + note, buf.getvalue(), records
