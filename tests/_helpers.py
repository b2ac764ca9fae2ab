"""Helpers shared by several test modules: a run folder's metrics rows, their comparison to float
rounding, and a CLI call that must be refused (exit 2, one line on stderr, nothing written)."""
from __future__ import annotations

import csv
import os


def metrics_rows(folder, drop=("wall_s",)) -> list[dict]:
    """The rows of FOLDER/metrics.csv as dicts of strings, without the columns in `drop` (wall
    times differ between two otherwise equal runs)."""
    with open(os.path.join(folder, "metrics.csv")) as f:
        return [{k: v for k, v in r.items() if k not in drop} for r in csv.DictReader(f)]


def rows_close(a: dict, b: dict) -> bool:
    """Integer cells equal, float cells within 1e-5 relative (+1e-6), empty cells empty."""
    if a.keys() != b.keys():
        return False
    for k in a:
        if a[k] == b[k]:
            continue
        if "" in (a[k], b[k]) or k in ("seed", "env_steps", "updates", "eval_env_steps"):
            return False
        x, y = float(a[k]), float(b[k])
        if abs(x - y) > 1e-6 + 1e-5 * abs(y):
            return False
    return True


def exit_code(main, argv) -> int:
    """main(argv)'s return value, or the code of the SystemExit it raised (argparse exits)."""
    try:
        return main(argv)
    except SystemExit as exc:
        return exc.code


def assert_refused(main, argv, capsys, expect: str, out=None) -> None:
    """main(argv) exits 2 with one line on stderr that contains `expect`; `out` (a path) was not
    created."""
    assert exit_code(main, argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and expect in err[0], err
    if out is not None:
        assert not os.path.exists(out), out
