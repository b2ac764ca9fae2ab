"""How fast two runs learn, from their run folders (a run's own, or one that docs/rebuild_runs.py
rebuilt from the CSVs archived under docs/gpu-*/): the area under each seed's evaluation curve and
the steps at which each seed first reached a return.

    python docs/learning_speed.py THRESHOLDS RUN_A RUN_B

THRESHOLDS is a comma-separated list of returns (e.g. 1000,2000,3000). Prints one Markdown table:
per run, the mean +- std over seeds of the area (the mean evaluation return over the run's
evaluations, at the steps of the evaluated policy, as `nfsac figure curves` draws them) and of the
steps to each threshold (a seed that never reached it is counted and left out of the mean); then,
for B against A, Welch's t-test on the areas and Mann-Whitney's test on the areas and on the steps to
each threshold that every seed reached. Not part of the library; docs/RESULTS.md quotes its output.
Bad input (a folder without config.json and metrics.csv or without evaluations, a sweep, thresholds that are not
numbers) exits with a one-line error and code 2.
"""
from __future__ import annotations

import os
import sys

import numpy as np


def curves(run_dir: str) -> dict[int, list[tuple[float, float]]]:
    """seed -> [(steps of the evaluated policy, evaluation return)], sorted (`plots.points` of the
    rows `plots.read_metrics` reads, as `nfsac figure curves` draws them); ValueError for a sweep or a run without evaluations."""
    from nfsac_jax.plots import points, read_metrics, swept_fields

    if swept_fields(run_dir):
        raise ValueError(f"{run_dir}: a sweep; compare plain runs (one setting each)")
    per = {seed: points(rows) for seed, rows in sorted(read_metrics(run_dir).items())}
    bare = [seed for seed, c in per.items() if not c]
    if not per or bare:
        raise ValueError(f"{run_dir}: no evaluation rows in its metrics.csv" + (f" for seed {bare[0]}" if bare else ""))
    return per


def speed(run_dir: str, thresholds) -> dict:
    """{'area': [per seed], 'steps': {threshold: [per seed, None = never]}}."""
    per = curves(run_dir)
    area = [float(np.mean([r for _, r in c])) for c in per.values()]
    steps = {t: [next((s for s, r in c if r >= t), None) for c in per.values()] for t in thresholds}
    return {"area": area, "steps": steps}


def _mean_std(xs, unit: str = "") -> str:
    return f"{np.mean(xs):,.0f}{unit} +- {np.std(xs):,.0f}{unit}"  # std over seeds, as the tables


def table(a_dir: str, b_dir: str, thresholds) -> str:
    from scipy import stats

    runs = [(os.path.basename(os.path.normpath(d)), speed(d, thresholds)) for d in (a_dir, b_dir)]
    head = "| run | area (mean eval return) | " + " | ".join(f"steps to {t:,.0f}" for t in thresholds) + " |"
    lines = [head, "|" + "---|" * (2 + len(thresholds))]
    for name, s in runs:
        cells = [_mean_std(s["area"])]
        for t in thresholds:
            hit = [x for x in s["steps"][t] if x is not None]
            never = len(s["steps"][t]) - len(hit)
            cell = _mean_std([h / 1000 for h in hit], "k") if hit else "-"
            cells.append(cell + (f" ({never} never)" if never else ""))
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    (_, a), (_, b) = runs
    # Welch's t needs a variance on each side: a one-seed run (a Brax part) gets none, not "nan"
    welch = (f"Welch p = {stats.ttest_ind(b['area'], a['area'], equal_var=False).pvalue:.2f}"
             if min(len(a["area"]), len(b["area"])) > 1 else "Welch's test needs 2 seeds a run")
    p = [f"area: {welch}, Mann-Whitney p = {stats.mannwhitneyu(b['area'], a['area']).pvalue:.2f}"]
    for t in thresholds:
        x, y = a["steps"][t], b["steps"][t]
        if None not in x and None not in y:
            p.append(f"steps to {t:,.0f}: Mann-Whitney p = {stats.mannwhitneyu(y, x).pvalue:.2f}")
    return "\n".join(lines) + "\n\n" + "; ".join(p) + f" ({runs[1][0]} against {runs[0][0]}).\n"


def main(argv) -> int:
    if len(argv) != 3:
        print("usage: " + __doc__.split("\n\n")[1].strip(), file=sys.stderr)
        return 2
    try:
        thresholds = [float(t) for t in argv[0].split(",")]
    except ValueError:
        print(f"THRESHOLDS: got {argv[0]!r}; allowed: comma-separated numbers, e.g. 1000,2000", file=sys.stderr)
        return 2
    for run_dir in argv[1:]:
        missing = [f for f in ("config.json", "metrics.csv") if not os.path.isfile(os.path.join(run_dir, f))]
        if missing:
            print(f"RUN: {run_dir!r} is not a run folder (no {missing[0]})", file=sys.stderr)
            return 2
    try:
        print(table(argv[1], argv[2], thresholds), end="")
    except ValueError as err:
        print(err, file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
