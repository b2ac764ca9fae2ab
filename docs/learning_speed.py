"""How fast two runs learn, from their metrics.csv files (a run's own, or one archived under docs/gpu-*/):
the area under each seed's evaluation curve and the steps at which each seed first reached a return.

    python docs/learning_speed.py THRESHOLDS A.csv B.csv

THRESHOLDS is a comma-separated list of returns (e.g. 1000,2000,3000). Prints one Markdown table:
per run, the mean +- std over seeds of the area (the mean evaluation return over the run's
evaluations, by the steps of the evaluated policy, `eval_env_steps`) and of the steps to each
threshold (a seed that never reached it is counted and left out of the mean); then, for B against A,
Welch's t-test on the areas and Mann-Whitney's test on the areas and on the steps to each threshold
that every seed reached. Not part of the library; docs/RESULTS.md quotes its output. Bad input (a
file that is not a metrics.csv with evaluations, thresholds that are not numbers) exits with a
one-line error and code 2.
"""
from __future__ import annotations

import csv
import math
import os
import sys


def curves(path: str) -> dict[int, list[tuple[int, float]]]:
    """seed -> [(steps of the evaluated policy, evaluation return)], sorted; ValueError if none."""
    per: dict[int, dict[int, float]] = {}
    with open(path, newline="") as f:
        reader = csv.DictReader(f)
        need = {"seed", "eval_return", "eval_env_steps"}
        if not need <= set(reader.fieldnames or ()):
            raise ValueError(f"{path}: not a metrics.csv (columns {sorted(need)} wanted)")
        for row in reader:
            if row["eval_return"] and row["eval_env_steps"]:
                per.setdefault(int(row["seed"]), {})[int(float(row["eval_env_steps"]))] = float(row["eval_return"])
    if not per:
        raise ValueError(f"{path}: no evaluation rows")
    return {s: sorted(d.items()) for s, d in sorted(per.items())}


def speed(path: str, thresholds) -> dict:
    """{'area': [per seed], 'steps': {threshold: [per seed, None = never]}}."""
    per = curves(path)
    area = [sum(r for _, r in c) / len(c) for c in per.values()]
    steps = {t: [next((s for s, r in c if r >= t), None) for c in per.values()] for t in thresholds}
    return {"area": area, "steps": steps}


def _mean_std(xs, unit: str = "") -> str:
    m = sum(xs) / len(xs)
    return f"{m:,.0f}{unit} +- {math.sqrt(sum((x - m) ** 2 for x in xs) / len(xs)):,.0f}{unit}"


def table(a_path: str, b_path: str, thresholds) -> str:
    from scipy import stats

    runs = [(os.path.basename(p)[: -len(".csv")], speed(p, thresholds)) for p in (a_path, b_path)]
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
    p = [f"area: Welch p = {stats.ttest_ind(b['area'], a['area'], equal_var=False).pvalue:.2f}, "
         f"Mann-Whitney p = {stats.mannwhitneyu(b['area'], a['area']).pvalue:.2f}"]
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
    for path in argv[1:]:
        if not os.path.isfile(path):
            print(f"{path}: no such metrics.csv file", file=sys.stderr)
            return 2
    try:
        print(table(argv[1], argv[2], thresholds), end="")
    except ValueError as err:
        print(err, file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
