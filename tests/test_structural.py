"""Structural sweeps (nfsac_jax/structural.py): `--sweep flows=1,2 --sweep alpha=...` runs one program per
flow count into OUT/flows=N/, each the plain run with that value (metrics rows equal); the top folder
has the plan and a flat summary, and tables, curves and the toy table read it; a resume skips the
finished run and resumes the unfinished one to the uninterrupted rows; bad structural values are
refused (exit 2, one line) before anything is created or compiled. Two tiny programs; the plain
reference runs load them from the session's compilation cache."""
import json
import os
import shutil

import pytest

from nfsac_jax import structural
from nfsac_jax.cli import main
from nfsac_jax.config import resolve

from _helpers import assert_refused, exit_code, metrics_rows

TINY = dict(steps=200, eval_every=100, seeds=2, batch_size=16, buffer_size=300, start_steps=20,
            hidden=(8,), critic_hidden=(8,), eval_episodes=1, analysis_every=0)
FLAGS = ["--preset", "four_goals-sacnf", "--steps", "200", "--eval-every", "100", "--seeds", "2", "--batch-size", "16",
         "--buffer-size", "300", "--start-steps", "20", "--hidden", "8", "--critic-hidden", "8", "--eval-episodes", "1",
         "--analysis-every", "0", "--quiet"]
GRID = ["--sweep", "flows=1,2", "--sweep", "alpha=0.02,0.1"]
ALPHAS = [0.02, 0.1]


@pytest.fixture(scope="module")
def swept(tmp_path_factory):
    out = tmp_path_factory.mktemp("structural") / "sw"
    assert main(["train", *FLAGS, *GRID, "--out", str(out)]) == 0
    return out


def test_layout_each_run_is_the_plain_run(swept, tmp_path):
    plan = json.load(open(swept / "sweep.json"))
    assert plan["structural"] == {"flows": [1, 2]}
    assert [r["folder"] for r in plan["runs"]] == ["flows=1", "flows=2"]
    assert sorted(os.listdir(swept)) == ["flows=1", "flows=2", "summary.json", "sweep.json"]
    from nfsac_jax.runner import run

    for flows in (1, 2):
        sub = swept / f"flows={flows}"
        plain = run(resolve("four_goals-sacnf", **TINY, flows=flows, sweep={"alpha": ALPHAS},
                            out=str(tmp_path / f"plain{flows}")), progress=False)
        assert metrics_rows(sub) == metrics_rows(plain.out)  # the same program, the same rows, bit for bit
        saved = json.load(open(sub / "config.json"))
        assert saved == dict(plain.config.to_dict(), out=str(sub))
    assert metrics_rows(swept / "flows=1") != metrics_rows(swept / "flows=2")
    top = json.load(open(swept / "summary.json"))
    assert [s["hparams"] for s in top["settings"]] == [{"flows": f, "alpha": a} for f in (1, 2) for a in ALPHAS]
    for s in top["settings"]:
        own = json.load(open(swept / s["folder"] / "summary.json"))["settings"][s["setting"]]
        assert own["hparams"] == {"alpha": s["hparams"]["alpha"]}
        assert s["per_seed_max_eval_return"] == own["per_seed_max_eval_return"]
    params = [r["summary"]["policy_params"] for r in top["runs"]]
    assert params[0] < params[1]  # a second radial flow has parameters of its own

    import nfsac_jax

    agent = nfsac_jax.load(str(swept / "flows=2"), seed=1, setting=1)
    assert agent.act([[0.0, 0.0]], deterministic=True).shape == (1, 2)
    with pytest.raises(FileNotFoundError, match="structural sweep; use one of its run folders: flows=1, flows=2"):
        nfsac_jax.load(str(swept))


def test_tables_and_figures_read_the_top_folder(swept, tmp_path):
    from nfsac_jax.plots import curve_series
    from nfsac_jax.tables import _cell, _summary_of, build_toy, find_runs

    root = os.path.dirname(swept)
    assert find_runs([root]) == {"four_goals-sacnf": str(swept)}  # one run of the preset, not two
    cell = _cell(_summary_of(str(swept)))
    assert cell.count("<br>") == 3 and "flows=1, alpha=0.02:" in cell and "flows=2, alpha=0.1:" in cell
    labels = [label for label, *_ in curve_series(structural.expand([str(swept)]))]
    assert len(labels) == 4 and "(flows=1, alpha=0.02)" in labels[0] and "(flows=2, alpha=0.1)" in labels[3]
    _, _, records = build_toy([str(swept)])
    # one row per run and alpha setting of it
    assert sorted(r["run"] for r in records) == sorted(f"{swept / f'flows={n}'} [alpha={a:g}]"
                                                       for n in (1, 2) for a in (0.02, 0.1))
    out = tmp_path / "fig"
    assert main(["figure", "curves", str(swept), "--out", str(out)]) == 0
    assert (out / "curves.png").is_file()
    # unfinished (no top summary.json): the same settings, read from the runs, marked unfinished
    part = tmp_path / "part"
    shutil.copytree(swept, part)
    os.remove(part / "summary.json")
    shutil.rmtree(part / "flows=2")
    s = _summary_of(str(part))
    assert not s["finished"] and (s["runs_started"], s["runs_planned"]) == (1, 2)
    assert [p["hparams"] for p in s["settings"]] == [{"flows": 1, "alpha": a} for a in ALPHAS]


def test_resume_skips_the_finished_run_and_resumes_the_other(swept, tmp_path, capsys):
    part = tmp_path / "part"
    shutil.copytree(swept, part)
    # as if killed during flows=2's second segment: its checkpoint at 100 is the latest
    os.remove(part / "summary.json")
    os.remove(part / "flows=2" / "summary.json")
    shutil.rmtree(part / "flows=2" / "checkpoints" / "200")
    rows = metrics_rows(part / "flows=2")
    with open(part / "flows=2" / "metrics.csv") as f:
        lines = f.readlines()
    with open(part / "flows=2" / "metrics.csv", "w") as f:
        f.writelines(lines[:1 + len(rows) // 2])
    finished = {n: os.stat(part / "flows=1" / n).st_mtime_ns for n in ("metrics.csv", "summary.json", "policy.msgpack")}

    import nfsac_jax

    # no preset, no sweep: resume=True with out=DIR reads the plan's config and grid (sweep.json)
    res = nfsac_jax.train(out=str(part), resume=True, progress=True)
    assert res.runs[0] is None and res.runs[1] is not None  # flows=1 skipped, flows=2 trained on
    assert "[1/2] flows=1: finished, skipped" in capsys.readouterr().out
    assert {n: os.stat(part / "flows=1" / n).st_mtime_ns for n in finished} == finished
    assert metrics_rows(part / "flows=2") == metrics_rows(swept / "flows=2")  # resumed = uninterrupted
    strip = lambda s: [{k: v for k, v in p.items() if k != "wall_s"} for p in s["settings"]]  # noqa: E731
    assert strip(json.load(open(part / "summary.json"))) == strip(json.load(open(swept / "summary.json")))
    # the same with the preset and grid given, and with `--out DIR --resume` alone: every run
    # finished, both skipped; another grid, or no --resume, is refused and changes nothing
    capsys.readouterr()
    assert exit_code(main, ["train", *[f for f in FLAGS if f != "--quiet"], *GRID, "--out", str(part), "--resume"]) == 0
    out = capsys.readouterr().out
    assert "[1/2] flows=1: finished, skipped" in out and "[2/2] flows=2: finished, skipped" in out, out
    assert exit_code(main, ["train", "--out", str(part), "--resume"]) == 0  # the CLI reads sweep.json too
    out = capsys.readouterr().out
    assert "[1/2] flows=1: finished, skipped" in out and "[2/2] flows=2: finished, skipped" in out, out
    before = {p: os.stat(p).st_mtime_ns for p in part.rglob("*") if p.is_file()}
    for argv, expect in (([*GRID[:1], "flows=1,3", *GRID[2:], "--resume"], "resume: sweep: the folder's structural grid"),
                         (GRID, "exists and is not empty; pass --resume")):
        assert exit_code(main, ["train", *FLAGS, *argv, "--out", str(part)]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and expect in err[0], err
    assert {p: os.stat(p).st_mtime_ns for p in part.rglob("*") if p.is_file()} == before


@pytest.mark.parametrize("preset, flags, expect", [
    ("four_goals-sacnf", ["--sweep", "policy=radial,foo"], "sweep policy: got 'foo'; allowed: gaussian, radial, planar, iaf"),
    ("four_goals-sacnf", ["--sweep", "flows=1,0"], "sweep flows: policy radial needs flows >= 1"),
    ("four_goals-sacnf", ["--sweep", "flows=1,x"], "sweep: flows: 'x' is not an integer"),
    ("four_goals-sacnf", ["--sweep", "hidden=8,4y4"], "sweep: hidden: '4y4' is not layer widths joined by x"),
    ("four_goals-sacnf", ["--sweep", "num_envs=1,3"], "sweep eval_every: must be a multiple of num_envs (3)"),
    ("four_goals-sacnf", ["--sweep", "batch_size=16,400"], "sweep batch_size: must be <= buffer_size (300), got 400"),
    ("four_goals-sacnf", ["--sweep", "flows=1,1"], "sweep: flows: a value appears twice"),
    ("four_goals-sacnf", ["--sweep", "algo=sac,td3"], "sweep policy: td3 uses a deterministic policy"),
    ("four_goals-sacnf", ["--sweep", "flows=1,2", "--sweep", "alpha=0.1,-1"], "sweep alpha: must be a finite number >= 0"),
    ("four_goals-sac", ["--sweep", "flows=1,2"], "sweep flows: policy gaussian has no flow layers"),
    ("four_goals-sacnf", ["--sweep", "flows=1,2", "--devices", "2"], "devices: must be between 1 and the 1 device(s)"),
    ("four_goals-sacnf", ["--sweep", "flows=1,2", "--resume"], "resume: no structural sweep to resume"),
])
def test_bad_structural_value_exit_2_before_anything(preset, flags, expect, tmp_path, capsys):
    out = tmp_path / "never"
    argv = ["train", *FLAGS, "--preset", preset, "--out", str(out), *flags]
    assert_refused(main, argv, capsys, expect, out)  # the first setting is valid in most: nothing of it ran


def test_grid_parsing_and_settings():
    from nfsac_jax import sweep

    pairs = sweep.parse(["hidden=64x64,256", "critic_hidden=32x32", "policy=gaussian,radial", "flows=1,2", "tau=0.1"])
    continuous, grid = sweep.split(pairs)
    assert continuous == (("tau", (0.1,)),)
    assert grid[0] == ("hidden", ((64, 64), (256,)))
    settings = structural.check(resolve("four_goals-sacnf", **TINY), grid)
    names = [structural.folder_name(p) for p, _ in settings]
    # gaussian has no flows: its two flow counts are one run (flows=0)
    assert names == ["hidden=64x64,critic_hidden=32x32,policy=gaussian,flows=0",
                     "hidden=64x64,critic_hidden=32x32,policy=radial,flows=1",
                     "hidden=64x64,critic_hidden=32x32,policy=radial,flows=2",
                     "hidden=256,critic_hidden=32x32,policy=gaussian,flows=0",
                     "hidden=256,critic_hidden=32x32,policy=radial,flows=1",
                     "hidden=256,critic_hidden=32x32,policy=radial,flows=2"]
    assert settings[2][1].hidden == (64, 64) and settings[2][1].critic_hidden == (32, 32)
    assert structural.normalise({"hidden": [[64, 64], "8x8"]}) == (("hidden", ((64, 64), (8, 8))),)
    with pytest.raises(ValueError, match="hidden: give each value as its layer widths"):
        structural.normalise({"hidden": [64, 256]})
