"""The paper's shape table (its supplementary): the gap-statistic differences k1-k2 and k1-k10, the
skewness and the excess kurtosis of SAC-NF's policy on Ant, Walker2d and rllab's Humanoid, each beside
the Gaussian SAC control of the same task and the paper's figures (`nfsac table shape`, through
tables.build, which finds the runs and writes the CSV).

A cell is read from the analysis.json that `nfsac analyse RUN` writes into the run folder of the
preset f"{task}-{agent}-{protocol}": mean +- std over the seeds analysed. A run
with no analysis.json is "- (not analysed: nfsac analyse FOLDER)"; one whose policy was saved after
its analysis is marked stale. Reads run folders only; never trains or analyses.
"""
from __future__ import annotations

import json
import os

TASKS = ("ant", "walker2d", "humanoid_rllab")
AGENTS = (("sacnf", "SAC-NF"), ("sac", "SAC"))
# analysis.json key -> header
FIGURES = (("gap_diff_k1_k2", "gap k1-k2"), ("gap_diff_k1_k10", "gap k1-k10"), ("skewness", "skewness"),
           ("excess_kurtosis", "excess kurtosis"))
# the paper's SAC-NF figures in FIGURES' order (REFERENCE.md, "Shape analysis"); of SAC it gives
# only that its gap differences are below 1
PAPER = {"ant": (6.8, 11.8, -0.017, -0.26), "walker2d": (16.8, 31, -0.53, -0.57),
         "humanoid_rllab": (3.2, 7.3, -0.34, -0.9)}
PAPER_SAC = "gaps < 1"


def read_analysis(folder: str) -> tuple[dict | None, str]:
    """(analysis.json of a run folder or None, a note: '' or why the cells are missing or stale)."""
    path = os.path.join(folder, "analysis.json")
    if not os.path.exists(path):
        return None, f"not analysed: nfsac analyse {folder}"
    try:
        with open(path) as f:
            result = json.load(f)
    except ValueError:  # not JSON at all
        result = None
    if not isinstance(result, dict) or not isinstance(result.get("mean"), dict):
        raise ValueError(f"run: {path} is not an analysis.json of `nfsac analyse` (no 'mean' figures)")
    policy = os.path.join(folder, "policy.msgpack")
    if os.path.exists(policy) and os.path.getmtime(policy) > os.path.getmtime(path):
        return result, "stale: the policy was saved after this analysis"
    return result, ""


def _figure(result: dict, key: str) -> str:
    mean, std = result["mean"].get(key), result.get("std_over_seeds", {}).get(key)
    if mean is None:
        return "-"
    return f"{mean:.3f}" if std is None else f"{mean:.3f} +- {std:.3f}"


def build(runs: dict[str, str], protocol: str) -> tuple[str, list[dict]]:
    """(markdown, records): one row per task and agent of TASKS x AGENTS, from `runs` (preset -> run
    folder, as tables.find_runs finds them)."""
    header = ["task", "policy"] + [h for _, h in FIGURES] + ["seeds", "paper (k1-k2 / k1-k10 / skew / kurtosis)"]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    records = []
    for task in TASKS:
        for agent, head in AGENTS:
            preset = f"{task}-{agent}-{protocol}"
            paper = " / ".join(f"{v:g}" for v in PAPER[task]) if agent == "sacnf" else PAPER_SAC
            rec = {"task": task, "policy": head, "preset": preset, "protocol": protocol}
            folder = runs.get(preset)
            result, note = read_analysis(folder) if folder else (None, "no run")
            if result is None:
                cells = [f"- ({note})"] + ["-"] * (len(FIGURES) - 1) + ["-"]
            else:
                rec["seeds"] = len(result.get("per_seed", []))
                cells = [_figure(result, key) for key, _ in FIGURES] + [str(rec["seeds"])]
                if note:
                    cells[0] += f" ({note})"
                for key, h in FIGURES:
                    rec[f"{h}_mean"] = result["mean"].get(key)
                    rec[f"{h}_std"] = result.get("std_over_seeds", {}).get(key)
            rec["note"] = note
            lines.append("| " + " | ".join([task, head] + cells + [paper]) + " |")
            records.append(rec)
    note = (f"\nPolicy shape (`nfsac analyse`: samples of the flow's output before tanh at states of each "
            f"seed's own rollouts), mean +- std over the seeds analysed; protocol {protocol}. The paper's "
            f"column gives its SAC-NF figures; of SAC it reports only gap differences below 1.\n")
    return "\n".join(lines) + "\n" + note, records
