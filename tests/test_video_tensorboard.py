"""Watching a run: `nfsac render` videos (toy task and MJX hopper) and TensorBoard event files.

The run folders here hold a real config.json and an untrained policy.msgpack written as the trainer
writes them (`runner.save_policy`): the video code path (load, rollout on the run's task, render,
write) is the one a trained run takes, without paying an MJX training compile on this CPU.
"""
import csv
import json
import os

import jax
import numpy as np
import pytest

from nfsac_jax.cli import main
from nfsac_jax.config import resolve
from nfsac_jax.runner import save_policy
from nfsac_jax.trainer import Program, seed_keys


def _untrained_run(folder, preset, **overrides):
    cfg = resolve(preset, seeds=2, out=str(folder), **overrides)
    program = Program(cfg)
    params = jax.vmap(lambda k: program.policy.init(k, program.obs_size))(seed_keys(cfg))
    os.makedirs(folder, exist_ok=True)
    with open(os.path.join(folder, "config.json"), "w") as f:
        json.dump(cfg.to_dict(), f)
    save_policy(str(folder), params)
    return str(folder)


def _frames(path):
    from PIL import Image

    img = Image.open(path)
    out = []
    for i in range(img.n_frames):
        img.seek(i)
        out.append(np.asarray(img.convert("RGB")))
    return img.size, out


def test_toy_video_frames_differ_and_have_the_size_asked(tmp_path, capsys):
    run = _untrained_run(tmp_path / "fg", "four_goals-sacnf")
    out = str(tmp_path / "fg.gif")
    assert main(["render", run, "--steps", "20", "--size", "160,120", "--seed", "1", "--sample", "--out", out]) == 0
    assert "21 frames" in capsys.readouterr().out
    size, frames = _frames(out)
    assert size == (160, 120) and len(frames) == 21
    assert any(not np.array_equal(frames[0], f) for f in frames[1:])


@pytest.mark.mjx
def test_mjx_hopper_video(tmp_path):
    from nfsac_jax.video import render_run

    run = _untrained_run(tmp_path / "hop", "hopper-sac-gpu")
    res = render_run(run, out=str(tmp_path / "hop.gif"), steps=20, size=(96, 64))
    size, frames = _frames(res["path"])
    assert size == (96, 64) and len(frames) == res["frames"] >= 2  # an untrained hopper may fall before 20
    assert res["frames"] <= 21 and np.isfinite(res["returns"]).all()
    assert any(not np.array_equal(frames[0], f) for f in frames[1:])  # it moves
    assert frames[-1].std() > 5  # a scene, not a blank frame


def test_render_refuses_bad_input_before_anything_runs(tmp_path, capsys):
    run = _untrained_run(tmp_path / "fg", "four_goals-sacnf")
    for argv, field in ((["--out", str(tmp_path / "x.avi")], "out:"), (["--episodes", "0"], "episodes:"),
                        (["--size", "12"], "size:"), (["--seed", "2"], "seed:"), (["--steps", "0"], "steps:")):
        assert main(["render", run, *argv]) == 2, argv
        err = capsys.readouterr().err
        assert field in err and len(err.strip().splitlines()) == 1, (argv, err)
    assert main(["render", str(tmp_path / "nope")]) == 2
    assert "run_dir:" in capsys.readouterr().err
    assert not os.path.exists(tmp_path / "x.avi")


def test_tensorboard_event_files_read_back_the_csv(tmp_path, capsys):
    from nfsac_jax.tensorboard import read_scalars, write_run

    run = tmp_path / "run"
    run.mkdir()
    cols = ["seed", "env_steps", "eval_return", "eval_return_std", "eval_env_steps", "q_loss", "kl_to_gaussian"]
    rows = [[0, 1000, "", "", "", 0.5, ""], [1, 1000, "", "", "", 0.7, ""],
            [0, 2000, 10.0, 1.0, 1000, 0.4, 0.1], [1, 2000, 12.0, 2.0, 1000, 0.6, ""],
            [0, 2000, 11.0, 0.5, 2000, "", ""]]  # a drained evaluation row (eval_mode overlap)
    with open(run / "metrics.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(cols)
        w.writerows(rows)
    assert main(["tensorboard", str(run)]) == 0
    s0 = read_scalars(str(run / "tensorboard" / "seed_0"))
    assert s0["eval_return"] == [(1000, 10.0), (2000, 11.0)]  # at the evaluated policy's step
    assert s0["q_loss"] == [(1000, 0.5), (2000, pytest.approx(0.4))]
    assert s0["kl_to_gaussian"] == [(2000, pytest.approx(0.1))]
    assert read_scalars(str(run / "tensorboard" / "seed_1"))["eval_return_std"] == [(1000, 2.0)]
    # rewritten, never appended: a second write (e.g. after a resume) has every step once
    write_run(str(run))
    assert read_scalars(str(run / "tensorboard" / "seed_0"))["q_loss"] == s0["q_loss"]
    assert len(os.listdir(run / "tensorboard" / "seed_0")) == 1
    assert main(["tensorboard", str(tmp_path / "nothing")]) == 2
    assert "runs:" in capsys.readouterr().err


def test_train_tensorboard_flag_writes_the_csv_values(tmp_path):
    """`nfsac train --tensorboard`: event files written from the host loop equal metrics.csv."""
    from nfsac_jax.plots import read_metrics
    from nfsac_jax.tensorboard import read_scalars

    out = str(tmp_path / "r")
    # test_cli.py's tiny run (same program: the session's compile cache serves it)
    argv = ["train", "--steps", "100", "--eval-every", "100", "--seeds", "1", "--quiet", "--batch-size", "16",
            "--buffer-size", "200", "--start-steps", "20", "--critic-hidden", "8", "--eval-episodes", "1",
            "--out", out, "--tensorboard"]
    assert main(argv) == 0
    rows = read_metrics(out)[0]
    got = read_scalars(os.path.join(out, "tensorboard", "seed_0"))
    assert got["eval_return"] == [(int(r["eval_env_steps"]), pytest.approx(r["eval_return"])) for r in rows]
    assert got["q_loss"] == [(int(r["env_steps"]), pytest.approx(r["q_loss"])) for r in rows]


def test_mujoco_gl_defaults_to_egl_only_where_the_machine_has_it(monkeypatch):
    # MUJOCO_GL=egl without libEGL made `import mujoco` fail (PyOpenGL's AttributeError), and with it
    # every MJX task: the GPU machines lent here have no libEGL
    from envs._gl import default_mujoco_gl

    monkeypatch.delenv("MUJOCO_GL", raising=False)
    assert default_mujoco_gl(find_library=lambda name: None) is None and "MUJOCO_GL" not in os.environ
    assert default_mujoco_gl(find_library=lambda name: "libEGL.so.1") == "egl"
    monkeypatch.setenv("MUJOCO_GL", "osmesa")  # the user's choice stays
    assert default_mujoco_gl(find_library=lambda name: "libEGL.so.1") == "osmesa"
