"""Several processes (jax.distributed, nfsac_jax/sharding.py), tested as two local CPU processes of 2
devices each (4 global devices, gloo collectives): a 4-seed toy run trained in 2 processes, stopped
after its first segment and resumed in 2 processes, has the metrics, summary and policy of the
uninterrupted one-process run (to float rounding, as tests/test_sharding.py: a device vmapping 1
agent rounds a few reductions differently from one vmapping 4); process 0 alone writes the files and
reports; bad distributed flags are refused (exit 2, one line) before anything starts. Each process
compiles its own program, on the shared 2-core CPU: slow."""
import json
import os
import socket
import subprocess
import sys

import numpy as np
import pytest

from nfsac_jax.cli import main

from _helpers import assert_refused, metrics_rows, rows_close, subprocess_env

FLAGS = ["train", "--preset", "four_goals-sacnf", "--eval-every", "100", "--seeds", "4", "--batch-size", "16",
         "--buffer-size", "300", "--start-steps", "20", "--flows", "1", "--hidden", "8", "--critic-hidden", "8",
         "--eval-episodes", "1", "--analysis-every", "0", "--quiet"]


def _free_port():
    with socket.socket() as s:
        s.bind(("localhost", 0))
        return s.getsockname()[1]


def _one(args):
    proc = subprocess.run([sys.executable, "-m", "nfsac_jax", *FLAGS, *args], capture_output=True, text=True,
                          env=subprocess_env(devices=1), timeout=1500)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return proc


def _two(args):
    """The same command in 2 processes of 2 devices each: [(returncode, stdout, stderr)] by process id."""
    port = _free_port()
    procs = [subprocess.Popen([sys.executable, "-m", "nfsac_jax", *FLAGS, *args, "--coordinator", f"localhost:{port}",
                               "--num-processes", "2", "--process-id", str(i)],
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=subprocess_env(devices=2))
             for i in range(2)]
    out = []
    try:
        for p in procs:
            stdout, stderr = p.communicate(timeout=1500)
            out.append((p.returncode, stdout, stderr))
    finally:
        for p in procs:  # one that failed leaves the other waiting at a barrier
            if p.poll() is None:
                p.kill()
                p.wait()
    return out


def _errors(results):
    """The stderr of each process without stack frames and gloo chatter (for a failure's message)."""
    keep = lambda line: line.strip() and not line.lstrip().startswith(("@", "[Gloo]"))  # noqa: E731
    return ["\n".join([x for x in err.splitlines() if keep(x)][:40]) for _, _, err in results]


@pytest.mark.slow
def test_two_processes_equal_one_and_resume(tmp_path):
    from flax import serialization

    one, two = tmp_path / "one", tmp_path / "two"
    _one(["--steps", "200", "--out", str(one)])
    first = _two(["--steps", "100", "--out", str(two)])
    assert [rc for rc, _, _ in first] == [0, 0], _errors(first)
    assert len(metrics_rows(two)) == 4  # one segment: a row per seed
    second = _two(["--steps", "200", "--out", str(two), "--resume"])
    assert [rc for rc, _, _ in second] == [0, 0], _errors(second)
    assert "done: best eval return" in second[0][1] and "done" not in second[1][1]  # process 0 reports
    a, b = metrics_rows(two), metrics_rows(one)
    assert len(a) == len(b) == 8
    assert all(rows_close(x, y) for x, y in zip(a, b)), (a, b)
    assert sorted(os.listdir(two)) == sorted(os.listdir(one))  # no file of the other process
    assert sorted(os.listdir(two / "checkpoints")) == ["100", "200"]
    s2, s1 = (json.load(open(p / "summary.json")) for p in (two, one))
    np.testing.assert_allclose(s2["per_seed_max_eval_return"], s1["per_seed_max_eval_return"], rtol=1e-5, atol=1e-6)
    assert s2["policy_params"] == s1["policy_params"]
    p2, p1 = (serialization.msgpack_restore(open(p / "policy.msgpack", "rb").read()) for p in (two, one))
    import jax

    leaves2, leaves1 = jax.tree_util.tree_leaves(p2), jax.tree_util.tree_leaves(p1)
    assert len(leaves2) == len(leaves1) and leaves2[0].shape[0] == 4  # every seed's policy, gathered
    for x, y in zip(leaves2, leaves1):
        np.testing.assert_allclose(x, y, rtol=1e-4, atol=1e-5)
    # a device subset would leave a process without agents: refused in both, before anything
    bad = _two(["--steps", "100", "--devices", "2", "--out", str(tmp_path / "bad")])
    for rc, _, err in bad:
        lines = [x for x in err.splitlines() if x.startswith("nfsac: error:")]
        assert rc == 2 and len(lines) == 1 and "devices: with 2 processes every device is used (4 in all)" in lines[0]
    assert not (tmp_path / "bad").exists()


@pytest.mark.parametrize("flags, expect", [
    (["--coordinator", "nohost"], "coordinator: expected HOST:PORT (process 0's host, e.g. host0:1234) or auto"),
    (["--coordinator", "localhost:99999", "--num-processes", "2", "--process-id", "0"], "coordinator: expected HOST:PORT"),
    (["--coordinator", "localhost:1234"], "num_processes: needed with --coordinator localhost:1234"),
    (["--coordinator", "localhost:1234", "--num-processes", "2"], "process_id: needed with --coordinator"),
    (["--coordinator", "localhost:1234", "--num-processes", "2", "--process-id", "2"], "process_id: must be in [0, 1]"),
    (["--coordinator", "localhost:1234", "--num-processes", "0", "--process-id", "0"], "num_processes: must be an integer >= 1"),
    (["--num-processes", "2", "--process-id", "0"], "coordinator: --num-processes and --process-id need --coordinator"),
])
def test_bad_distributed_flags_exit_2_before_anything(flags, expect, tmp_path, capsys):
    out = tmp_path / "never"
    assert_refused(main, [*FLAGS, "--steps", "100", "--out", str(out), *flags], capsys, expect, out)
