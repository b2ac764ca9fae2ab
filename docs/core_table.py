"""The core table of docs/RESULTS.md ("MuJoCo at the `gpu` protocol"), rebuilt from the per-run files
archived under docs/gpu-*/, so that a reader can check every cell against the runs' own rows; and
the humanoid and rllab humanoid rows of the same `nfsac table mujoco`, the sparse table (`nfsac
table sparse`; the rest of the paper) as their runs come back, and the shape table (`nfsac table
shape`, from the archived `{preset}.analysis.json` that docs/rebuild_runs.py puts in each folder).

    python docs/core_table.py OUT        (make table-gpu-archive: OUT = runs-archive)

CELLS below names the archived CSV of each cell (several for Brax's SAC, whose seeds ran as
separate processes). This writes OUT/table/ (one run folder per cell,
by docs/rebuild_runs.py; Brax's seeds rebuilt in OUT/parts/ and merged as `nfsac brax-sac --merge`
merges them; the in-training KL of the runs measured before its bias correction corrected, see
KL_BEFORE_BIAS_FIX), then runs `nfsac table T OUT/table --protocol gpu --out OUT` for each T of TABLES (each table
printed and written to OUT/table_T.md/.csv; a cell with no archived run is "-").
Not part of the library; tests/test_tables.py checks that the table in docs/RESULTS.md says what
this prints. An OUT folder that exists exits with a one-line error and code 2 (nothing overwritten).
"""
from __future__ import annotations

import importlib.util
import os
import sys

DOCS = os.path.dirname(os.path.abspath(__file__))

# cell run -> archived CSVs (paths under docs/), in seed order
CELLS = {
    "hopper-sac-gpu": ["gpu-2026-12-21b/hopper-sac-gpu.csv"],
    "hopper-sacnf-gpu": ["gpu-2026-12-21/hopper-sacnf-gpu.csv"],
    "hopper-brax_sac-gpu": ["gpu-2026-12-24/hopper-brax_sac-gpu-s0.csv", "gpu-2026-12-24b/hopper-brax_sac-gpu-s1.csv",
                            "gpu-2026-12-24b/hopper-brax_sac-gpu-s2.csv"],
    "walker2d-sac-gpu": ["gpu-2026-12-22/walker2d-sac-gpu.csv"],
    "walker2d-sacnf-gpu": ["gpu-2026-12-21b/walker2d-sacnf-gpu.csv"],
    "walker2d-brax_sac-gpu": ["gpu-2026-12-24d/walker2d-brax_sac-gpu-s0.csv",
                              "gpu-2026-12-24d/walker2d-brax_sac-gpu-s1.csv",
                              "gpu-2026-12-24e/walker2d-brax_sac-gpu-s2.csv"],
    "halfcheetah-sac-gpu": ["gpu-2026-12-22b/halfcheetah-sac-gpu.csv"],
    "halfcheetah-sacnf-gpu": ["gpu-2026-12-22b/halfcheetah-sacnf-gpu.csv"],
    "halfcheetah-brax_sac-gpu": ["gpu-2026-12-24e/halfcheetah-brax_sac-gpu-s0.csv",
                                 "gpu-2026-12-24g/halfcheetah-brax_sac-gpu-s1.csv",
                                 "gpu-2026-12-24h/halfcheetah-brax_sac-gpu-s2.csv"],
    "ant-sac-gpu": ["gpu-2026-12-22c/ant-sac-gpu.csv"],
    "ant-sacnf-gpu": ["gpu-2026-12-22c/ant-sacnf-gpu.csv"],
    "ant-brax_sac-gpu": ["gpu-2026-12-22c/ant-brax_sac-gpu-s0.csv", "gpu-2026-12-22d/ant-brax_sac-gpu-s1.csv",
                         "gpu-2026-12-22d/ant-brax_sac-gpu-s2.csv"],
    # the rest of the paper's mujoco table (issue 18); SAC's first run (gpu-2026-12-24g, stopped by the
    # device budget one segment short of 1M, archived as a partial CSV) was rerun in full on 2026-12-25
    "humanoid-sac-gpu": ["gpu-2026-12-25e/humanoid-sac-gpu.csv"],
    "humanoid-sacnf-gpu": ["gpu-2026-12-25/humanoid-sacnf-gpu.csv"],
    "humanoid_rllab-sac-gpu": ["gpu-2026-12-25d/humanoid_rllab-sac-gpu.csv"],  # 3M steps
    "humanoid_rllab-sacnf-gpu": ["gpu-2026-12-25b/humanoid_rllab-sacnf-gpu.csv"],  # 3M steps
    # the sparse table (issue 18)
    "sparse_humanoid-sac-gpu": ["gpu-2026-12-25c/sparse_humanoid-sac-gpu.csv"],
    "sparse_humanoid-td3-gpu": ["gpu-2026-12-25c/sparse_humanoid-td3-gpu.csv"],
    "sparse_humanoid-sacnf-gpu": ["gpu-2026-12-25e/sparse_humanoid-sacnf-gpu.csv"],
}

# the `nfsac table` tables built from the cells above
TABLES = ("mujoco", "sparse", "shape")


# Cells whose archived `kl_to_gaussian` column was logged before the KL's finite-sample bias was added
# back (2026-12-25, nfsac_jax.analysis.kl_to_standard_normal): the rebuild adds that exact constant,
# d c(n) for d action dimensions and n samples per state, as docs/RESULTS.md's KL figures do, so that
# every rebuilt KL is the corrected one. Runs trained since log the corrected value.
KL_BEFORE_BIAS_FIX = ("hopper-sac-gpu", "hopper-sacnf-gpu", "walker2d-sac-gpu", "walker2d-sacnf-gpu",
                      "halfcheetah-sac-gpu", "halfcheetah-sacnf-gpu", "ant-sac-gpu", "ant-sacnf-gpu",
                      "humanoid-sacnf-gpu")  # humanoid SAC's cell is its 2026-12-25 rerun, logged corrected


def add_kl_bias(run_dir: str) -> float:
    """Add d c(n) to every logged `kl_to_gaussian` of a rebuilt run folder's metrics.csv, in place;
    returns the constant added."""
    import csv
    import json

    import envs
    from nfsac_jax.analysis import log_std_bias

    with open(os.path.join(run_dir, "config.json")) as f:
        cfg = json.load(f)
    shift = envs.make(cfg["env"]).action_size * log_std_bias(cfg["analysis_samples"])
    path = os.path.join(run_dir, "metrics.csv")
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    fields = list(rows[0])
    for row in rows:
        if row["kl_to_gaussian"]:
            row["kl_to_gaussian"] = repr(float(row["kl_to_gaussian"]) + shift)
    with open(path, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=fields)
        writer.writeheader()
        writer.writerows(rows)
    return shift


def _rebuild_runs():
    spec = importlib.util.spec_from_file_location("rebuild_runs", os.path.join(DOCS, "rebuild_runs.py"))
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def build(out: str) -> None:
    """Rebuild every cell's run folder under `out` (a new folder): a cell of one CSV named as the cell
    straight into OUT/table/; Brax's seeds (`-sN` parts, one or more) into OUT/parts/, merged into
    OUT/table/ under the cell's name."""
    from nfsac_jax.peers.brax_sac import merge

    rebuild_runs = _rebuild_runs()
    rebuild = rebuild_runs.rebuild
    parts, table = os.path.join(out, "parts"), os.path.join(out, "table")
    os.makedirs(parts)
    os.makedirs(table)
    for cell, csvs in CELLS.items():
        if len(csvs) == 1 and rebuild_runs.archived_name(csvs[0])[0] == cell:  # one run (or one stopped early) under the cell's name
            rebuild(table, os.path.join(DOCS, csvs[0]))
        else:
            merge(os.path.join(table, cell), [rebuild(parts, os.path.join(DOCS, c)) for c in csvs])
        if cell in KL_BEFORE_BIAS_FIX:
            add_kl_bias(os.path.join(table, cell))


def main(argv) -> int:
    if len(argv) != 1:
        print("usage: " + __doc__.split("\n\n")[1].strip(), file=sys.stderr)
        return 2
    out = argv[0]
    if os.path.exists(out):
        print(f"OUT: {out!r} exists; name a new folder (nothing is overwritten)", file=sys.stderr)
        return 2
    missing = [c for csvs in CELLS.values() for c in csvs if not os.path.isfile(os.path.join(DOCS, c))]
    if missing:
        print(f"CELLS: archived files missing under docs/: {', '.join(missing)}", file=sys.stderr)
        return 2
    from nfsac_jax.cli import main as nfsac

    build(out)
    for table in TABLES:
        rc = nfsac(["table", table, os.path.join(out, "table"), "--protocol", "gpu", "--out", out])
        if rc:
            return rc
    return 0


if __name__ == "__main__":
    sys.path.insert(0, os.path.dirname(DOCS))  # the repository, for nfsac_jax and envs
    sys.exit(main(sys.argv[1:]))
