"""The core table of docs/RESULTS.md ("MuJoCo at the `gpu` protocol"), rebuilt from the per-run files
archived under docs/gpu-*/, so that a reader can check every cell against the runs' own rows.

    python docs/core_table.py OUT        (make table-gpu-archive: OUT = runs-archive)

CELLS below names the archived CSV of each cell (several for Brax's SAC, whose seeds ran as
separate processes). This writes OUT/parts/ (docs/rebuild_runs.py on every CSV), OUT/table/ (one run
folder per cell; Brax's seeds merged as `nfsac brax-sac --merge` merges them) and prints the table
as `nfsac table mujoco OUT/table --protocol gpu` does (also written to OUT/table_mujoco_gpu.md/.csv).
Not part of the library; tests/test_tables.py checks that the table in docs/RESULTS.md says what
this prints. An OUT folder that exists exits with a one-line error and code 2 (nothing overwritten).
"""
from __future__ import annotations

import importlib.util
import os
import shutil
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
    "halfcheetah-brax_sac-gpu": ["gpu-2026-12-24e/halfcheetah-brax_sac-gpu-s0.csv"],
    "ant-sac-gpu": ["gpu-2026-12-22c/ant-sac-gpu.csv"],
    "ant-sacnf-gpu": ["gpu-2026-12-22c/ant-sacnf-gpu.csv"],
    "ant-brax_sac-gpu": ["gpu-2026-12-22c/ant-brax_sac-gpu-s0.csv", "gpu-2026-12-22d/ant-brax_sac-gpu-s1.csv",
                         "gpu-2026-12-22d/ant-brax_sac-gpu-s2.csv"],
}


def _rebuild_runs():
    spec = importlib.util.spec_from_file_location("rebuild_runs", os.path.join(DOCS, "rebuild_runs.py"))
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def build(out: str) -> str:
    """Rebuild every cell's run folder under `out` (a new folder) and return the table's Markdown."""
    from nfsac_jax.peers.brax_sac import merge
    from nfsac_jax.tables import build as build_table

    rebuild = _rebuild_runs().rebuild
    parts, table = os.path.join(out, "parts"), os.path.join(out, "table")
    os.makedirs(parts)
    os.makedirs(table)
    for cell, csvs in CELLS.items():
        folders = [rebuild(parts, os.path.join(DOCS, c)) for c in csvs]
        if len(folders) == 1:
            shutil.copytree(folders[0], os.path.join(table, cell))
        else:
            merge(os.path.join(table, cell), folders)
    md, csv, _ = build_table("mujoco", [table], protocol="gpu")
    with open(os.path.join(out, "table_mujoco_gpu.md"), "w") as f:
        f.write(md)
    with open(os.path.join(out, "table_mujoco_gpu.csv"), "w") as f:
        f.write(csv)
    return md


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
    print(build(out))
    return 0


if __name__ == "__main__":
    sys.path.insert(0, os.path.dirname(DOCS))  # the repository, for nfsac_jax and envs
    sys.exit(main(sys.argv[1:]))
