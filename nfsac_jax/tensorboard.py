"""TensorBoard logs of a run: every numeric column of metrics.csv as scalars, one event folder per seed.

Written from the host loop (after each segment's rows reach metrics.csv), never from inside the
compiled program, with tensorboardX (already in the dependency tree: Brax requires it). The event
files are rebuilt from metrics.csv each time (`RUN/tensorboard/seed_N/`), so a resumed run, whose
CSV holds exactly the uninterrupted run's rows, never has a step twice; for a finished run
`nfsac tensorboard RUN_DIR` writes them after the fact (also for Brax SAC run folders).
`read_scalars` reads them back (TFRecord framing + tensorboardX's Event protobuf), for the tests and
for users without TensorBoard installed.
"""
from __future__ import annotations

import math
import os
import shutil
import struct

FOLDER = "tensorboard"
# columns that are not scalars of their own; eval_return/eval_return_std are logged at the step of
# the evaluated policy (eval_env_steps), everything else at env_steps
_NOT_SCALARS = ("seed", "env_steps", "eval_env_steps")
_AT_EVAL_STEP = ("eval_return", "eval_return_std")


def write_run(run_dir: str) -> list[str]:
    """(Re)write RUN/tensorboard/seed_N/ from RUN/metrics.csv; returns the seed folders written."""
    from tensorboardX import SummaryWriter

    if not os.path.isfile(os.path.join(run_dir, "metrics.csv")):
        raise FileNotFoundError(f"run_dir: {run_dir!r} has no metrics.csv")
    root = os.path.join(run_dir, FOLDER)
    tmp = root + ".tmp"
    shutil.rmtree(tmp, ignore_errors=True)
    written = []
    for name, rows in sorted(_groups(run_dir).items()):
        folder = os.path.join(tmp, name)
        with SummaryWriter(logdir=folder, flush_secs=3600) as writer:
            for r in rows:
                for name, value in r.items():
                    if name in _NOT_SCALARS or not math.isfinite(value):
                        continue
                    step = r.get("eval_env_steps", r["env_steps"]) if name in _AT_EVAL_STEP else r["env_steps"]
                    if not math.isfinite(step):
                        continue
                    writer.add_scalar(name, value, global_step=int(step))
        written.append(os.path.join(root, name))
    shutil.rmtree(root, ignore_errors=True)
    if os.path.isdir(tmp):
        os.replace(tmp, root)
    else:  # no rows yet
        os.makedirs(root, exist_ok=True)
    return written


def _groups(run_dir: str) -> dict[str, list[dict]]:
    """Rows of metrics.csv by agent: "seed_N", or "sweep_alpha=0.1,seed_N" in a sweep (its
    sweep_FIELD columns); cells as floats, NaN where empty; cut lines skipped."""
    import csv

    groups: dict[str, list[dict]] = {}
    with open(os.path.join(run_dir, "metrics.csv")) as f:
        for row in csv.DictReader(f):
            try:
                values = {k: float(v) if v != "" else math.nan for k, v in row.items() if not k.startswith("sweep_")}
                seed = int(row["seed"])
            except (TypeError, ValueError):
                continue
            setting = [f"{k}={row[k]}" for k in sorted(row) if k.startswith("sweep_")]
            groups.setdefault(",".join(setting + [f"seed_{seed}"]), []).append(values)
    return groups


def _records(path: str):
    """The records of one TFRecord file: 8-byte length, 4-byte crc, data, 4-byte crc."""
    with open(path, "rb") as f:
        while True:
            head = f.read(12)
            if len(head) < 12:
                return
            (length,) = struct.unpack("<Q", head[:8])
            data = f.read(length)
            f.read(4)
            yield data


def read_scalars(seed_folder: str) -> dict[str, list[tuple[int, float]]]:
    """{tag: [(step, value), ...]} of every event file in one seed's folder, in file order."""
    from tensorboardX.proto import event_pb2

    out: dict[str, list[tuple[int, float]]] = {}
    for name in sorted(os.listdir(seed_folder)):
        if "tfevents" not in name:
            continue
        for data in _records(os.path.join(seed_folder, name)):
            event = event_pb2.Event()
            event.ParseFromString(data)
            for v in event.summary.value:
                out.setdefault(v.tag, []).append((int(event.step), float(v.simple_value)))
    return out
