"""CLI: bad input exits 2 with one line naming the field, before compiling, touching nothing."""
import json
import os
import subprocess
import sys

import pytest

from nfsac_jax.cli import main

BASE = ["train", "--steps", "100", "--eval-every", "100", "--seeds", "1", "--quiet"]


@pytest.mark.parametrize("flags, field", [
    (["--env", "nope"], "env"),
    (["--policy", "gauss"], "policy"),
    (["--base", "median"], "base"),
    (["--critic", "w"], "critic"),
    (["--preset", "nope"], "preset"),
    (["--flows", "-1"], "flows"),
    (["--seeds", "0"], "seeds"),
    (["--steps", "0"], "steps"),
    (["--num-envs", "0"], "num_envs"),
    (["--batch-size", "0"], "batch_size"),
    (["--buffer-size", "0"], "buffer_size"),
    (["--buffer-size", "100", "--batch-size", "200"], "batch_size"),
    (["--lr", "nan"], "lr"),
    (["--lr", "-1"], "lr"),
    (["--lr-phi", "inf"], "lr_phi"),
    (["--steps", "150"], "steps"),
    (["--hidden", "8,x"], "--hidden"),
    (["--hidden", "0"], "hidden"),
    (["--matmul-precision", "tf32"], "matmul_precision"),
    (["--train-resets", "bogus"], "train_resets: got 'bogus'; allowed: fresh, segment"),
    (["--gamma", "1.5"], "gamma"),
    (["--first-seed", "-1"], "first_seed"),
    (["--bogus"], "unrecognized"),
])
def test_bad_input_one_line_exit_2(flags, field, capsys, compiles):
    assert run_cli(BASE + flags) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("nfsac: error:"), err
    assert field in err[0], err
    assert compiles == []  # refused before anything was traced or compiled


def run_cli(argv):
    try:
        return main(argv)
    except SystemExit as exc:  # argparse's own errors
        return exc.code


def test_allowed_values_listed(capsys):
    assert main(BASE + ["--env", "nope"]) == 2
    err = capsys.readouterr().err
    assert "four_goals" in err and "hopper" in err
    assert main(BASE + ["--policy", "x"]) == 2
    assert "gaussian, radial, planar, iaf" in capsys.readouterr().err


def test_out_folder_rules(tmp_path, capsys):
    existing = tmp_path / "run"
    existing.mkdir()
    (existing / "keep.txt").write_text("mine")
    assert main(BASE + ["--out", str(existing)]) == 2
    assert "--overwrite" in capsys.readouterr().err
    assert (existing / "keep.txt").read_text() == "mine"  # untouched
    # resume on a folder without a checkpoint
    assert main(BASE + ["--out", str(existing), "--resume"]) == 2
    assert "checkpoint" in capsys.readouterr().err
    assert main(BASE + ["--out", str(tmp_path / "missing"), "--resume"]) == 2
    assert not (tmp_path / "missing").exists()
    # unwritable output
    ro = tmp_path / "ro"
    ro.mkdir()
    os.chmod(ro, 0o500)
    try:
        if not os.access(ro, os.W_OK):  # root can write anywhere; /proc below covers that case
            assert main(BASE + ["--out", str(ro / "x")]) == 2
            assert "out" in capsys.readouterr().err
    finally:
        os.chmod(ro, 0o700)
    assert main(BASE + ["--out", "/proc/nfsac-cannot-write-here"]) == 2
    assert "out:" in capsys.readouterr().err


def test_resume_incompatible_and_corrupt(tmp_path, capsys):
    out = str(tmp_path / "r")
    tiny = ["--batch-size", "16", "--buffer-size", "200", "--start-steps", "20", "--critic-hidden", "8",
            "--eval-episodes", "1", "--out", out]
    assert main(BASE + tiny) == 0
    capsys.readouterr()
    assert main(BASE + tiny + ["--resume", "--lr", "0.1"]) == 2
    err = capsys.readouterr().err
    assert "lr" in err and "checkpoint" in err
    assert main(BASE + tiny + ["--resume", "--steps", "0"]) == 2
    # `--out DIR --resume` alone takes the run's own config (config.json): it extends the run; a flag
    # given that differs from it is still refused by name
    capsys.readouterr()
    assert main(["train", "--out", out, "--resume", "--lr", "0.1", "--quiet"]) == 2
    assert "lr: checkpoint has" in capsys.readouterr().err
    assert main(["train", "--out", out, "--resume", "--steps", "200", "--quiet"]) == 0
    assert json.load(open(os.path.join(out, "config.json")))["batch_size"] == 16  # the run's own, not the preset's
    with open(os.path.join(out, "metrics.csv")) as f:
        assert [line.split(",")[1] for line in f.readlines()[1:]] == ["100", "200"]  # seed, env_steps
    # corrupt every file of the checkpoint's metadata: a clear error, nothing overwritten
    ck = os.path.join(out, "checkpoints")
    before = {}
    for root, _, files in os.walk(ck):
        for f in files:
            p = os.path.join(root, f)
            with open(p, "wb") as fh:
                fh.write(b"\x00garbage")
            before[p] = b"\x00garbage"
    capsys.readouterr()
    assert main(BASE + tiny + ["--resume", "--steps", "200"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "corrupt" in err[0], err
    for p, data in before.items():
        assert open(p, "rb").read() == data


def test_resume_of_an_unreadable_config_is_refused(tmp_path, capsys):
    out = tmp_path / "r"
    out.mkdir()
    (out / "config.json").write_text("{not json")
    assert main(["train", "--out", str(out), "--resume"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "resume:" in err[0] and "config.json is not a readable run config" in err[0], err
    assert (out / "config.json").read_text() == "{not json" and os.listdir(out) == ["config.json"]


def test_help_lists_presets_and_tasks():
    proc = subprocess.run([sys.executable, "-m", "nfsac_jax", "train", "--help"], capture_output=True, text=True)
    assert proc.returncode == 0
    for word in ("four_goals-sacnf", "pitfall-sac", "hopper", "--resume", "--policy"):
        assert word in proc.stdout


def test_subprocess_exit_code_and_no_compile():
    # JAX_LOG_COMPILES: every trace or compile would log a line of its own to stderr
    proc = subprocess.run([sys.executable, "-m", "nfsac_jax", *BASE, "--env", "nope"], capture_output=True, text=True,
                          env=dict(os.environ, JAX_LOG_COMPILES="1"))
    assert proc.returncode == 2
    assert proc.stderr.count("\n") == 1 and "env: unknown task 'nope'" in proc.stderr
