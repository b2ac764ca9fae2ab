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
    """preset name -> run folder (the most recently finished one if several)."""
    found = {}
    for root in roots:
        for folder, _, files in os.walk(root):
            if "config.json" in files and "summary.json" in files:
                with open(os.path.join(folder, "config.json")) as f:
                    preset = json.load(f).get("preset")
                if preset and (preset not in found or os.path.getmtime(os.path.join(folder, "summary.json"))
                               > os.path.getmtime(os.path.join(found[preset], "summary.json"))):
                    found[preset] = folder
    return found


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
            with open(os.path.join(folder, "summary.json")) as f:
                s = json.load(f)
            cells.append(f"{s['max_eval_return_mean']:.0f} +- {s['max_eval_return_std']:.0f}")
            rec[f"{head}_mean"], rec[f"{head}_std"] = s["max_eval_return_mean"], s["max_eval_return_std"]
            rec[f"{head}_steps"] = s["env_steps"]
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
            f"protocol {protocol}.\n")
    return "\n".join(lines) + "\n" + note, buf.getvalue(), records
