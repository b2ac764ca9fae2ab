"""Crash safety: SIGKILL at any moment then --resume reproduces the uninterrupted run; --keep;
a NaN after a good checkpoint keeps that checkpoint; memory stays flat over many segments."""
import csv
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from nfsac_jax.cli import main

from _helpers import subprocess_env

TINY = ["train", "--preset", "four_goals-sac", "--eval-every", "100", "--seeds", "2", "--batch-size", "16",
        "--buffer-size", "300", "--start-steps", "20", "--critic-hidden", "8", "--eval-episodes", "1",
        "--analysis-every", "0", "--quiet"]


def _rows(out):
    with open(os.path.join(out, "metrics.csv")) as f:
        return [{k: v for k, v in r.items() if k != "wall_s"} for r in csv.DictReader(f)]


def _ckpts(out):
    d = os.path.join(out, "checkpoints")
    return sorted(int(x) for x in os.listdir(d) if x.isdigit()) if os.path.isdir(d) else []


@pytest.mark.slow
def test_sigkill_then_resume_equals_uninterrupted(tmp_path):
    # Every run of this test is a subprocess: the reference, the killed runs and the final resume all
    # compile with the same XLA options (the tests' fast-compile ones, as XLA_FLAGS).
    cmd = [sys.executable, "-m", "nfsac_jax", *TINY, "--steps", "800"]
    env = subprocess_env()
    full = str(tmp_path / "full")
    done = subprocess.run(cmd + ["--out", full], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env=env)
    assert done.returncode == 0, done.stderr.decode()
    out = str(tmp_path / "killed")
    cmd = cmd + ["--out", out]
    rng = np.random.default_rng(0)
    kills = 0
    # three kills at random moments, each after the run made progress past its starting checkpoint;
    # then one resume runs to the end (the number of segments a killed process gets through depends
    # on this machine's load, so the kills alone need not reach the end)
    for attempt in range(3):
        args = cmd + (["--resume"] if _ckpts(out) else ["--overwrite"])
        proc = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env=env)
        start = _ckpts(out)[-1] if _ckpts(out) else 0
        t0 = time.time()
        while proc.poll() is None and time.time() - t0 < 240:
            if _ckpts(out) and _ckpts(out)[-1] > start:
                time.sleep(rng.uniform(0.0, 1.5))
                break
            time.sleep(0.05)
        if proc.poll() is None:
            proc.send_signal(signal.SIGKILL)
            proc.wait()
            kills += 1
        else:
            assert proc.returncode == 0, proc.stderr.read().decode()
            break
    assert kills >= 1 and _ckpts(out), "no run was killed after writing a checkpoint"
    if _ckpts(out)[-1] < 800:
        done = subprocess.run(cmd + ["--resume"], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env=env)
        assert done.returncode == 0, done.stderr.decode()
    assert _rows(out) == _rows(full)
    # no temporary checkpoint folder is ever taken for a finished one
    assert all(x.isdigit() or x.startswith(".") or "tmp" in x for x in os.listdir(os.path.join(out, "checkpoints")))


def test_keep_n_latest_checkpoints(tmp_path):
    out = str(tmp_path / "keep")
    assert main(TINY + ["--steps", "500", "--keep", "2", "--out", out]) == 0
    assert _ckpts(out) == [400, 500]


def test_nan_after_good_checkpoint_keeps_it(tmp_path, capsys):
    out = str(tmp_path / "nan")
    # No update before 150 stored transitions, so the first segment (100 steps) is finite and
    # checkpointed; then a learning rate of 1e12 blows the parameters up.
    code = main(TINY + ["--steps", "1000", "--batch-size", "150", "--lr", "1e12", "--out", out])
    assert code == 3
    line = capsys.readouterr().err.strip().splitlines()[-1]
    assert "non-finite" in line and "seed" in line and "environment step" in line
    assert "last good checkpoint kept" in line and os.path.join(out, "checkpoints", "100") in line
    assert 100 in _ckpts(out)
    assert max(_ckpts(out)) < int(line.split("environment step ")[1].split(";")[0])


def test_replay_that_cannot_fit_is_refused(tmp_path, capsys):
    out = tmp_path / "big"
    assert main(TINY + ["--steps", "100", "--buffer-size", str(10**11), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "buffer_size" in err and "GiB" in err
    assert not out.exists()


def test_memory_flat_over_many_segments(tmp_path):
    from nfsac_jax.config import resolve
    from nfsac_jax.runner import run

    def rss_mb():
        with open("/proc/self/statm") as f:
            return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20

    samples = []

    class Probe:
        def write(self, text):
            if text.endswith("\n"):
                samples.append(rss_mb())

        def flush(self):
            pass

    cfg = resolve("four_goals-sac", steps=4000, eval_every=100, seeds=2, batch_size=16, buffer_size=300,
                  start_steps=20, critic_hidden=(8,), eval_episodes=1, analysis_every=0,
                  out=str(tmp_path / "long"), checkpoint_every=100, keep=1)
    run(cfg, progress=True, stream=Probe())
    assert len(samples) == 40
    early, late = np.median(samples[5:10]), np.median(samples[-5:])
    assert late - early < 40, f"RSS grew from {early:.0f} MB to {late:.0f} MB over 30 segments"
