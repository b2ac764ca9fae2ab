"""A non-finite loss stops the run with a one-line report (quantity, seed, step) and exit code 3."""
import os

from nfsac_jax.cli import main

ARGS = ["train", "--preset", "four_goals-sac", "--steps", "200", "--eval-every", "100", "--seeds", "2",
        "--batch-size", "16", "--buffer-size", "200", "--start-steps", "20", "--critic-hidden", "8",
        "--eval-episodes", "1", "--quiet"]


def test_nonfinite_loss_exits_3_with_report(tmp_path, capsys):
    out = tmp_path / "run"
    # A reward scale of 1e38 overflows the critic target to inf at the first update.
    code = main(ARGS + ["--reward-scale", "1e38", "--out", str(out)])
    assert code == 3
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    line = err[0]
    assert "non-finite q_loss in seed 0 at environment step" in line, line
    step = int(line.split("environment step ")[1].split(";")[0])
    assert 16 <= step <= 100  # the first update happens once 16 transitions are stored
    assert "no checkpoint was written yet" in line
    ck = out / "checkpoints"
    assert not ck.exists() or not [d for d in os.listdir(ck) if d.isdigit()]


def test_finite_run_has_no_report(tmp_path, capsys):
    assert main(ARGS + ["--out", str(tmp_path / "ok")]) == 0
    assert "non-finite" not in capsys.readouterr().err
