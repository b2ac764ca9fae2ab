"""Per-seed toy outputs of tiny runs: summary.json's measures, `nfsac figure` per seed, `nfsac table toy`."""
import json
import os

import pytest

from nfsac_jax.cli import main
from nfsac_jax.config import resolve
from nfsac_jax.runner import run

TINY = dict(steps=200, eval_every=100, seeds=2, batch_size=32, buffer_size=500, start_steps=50,
            critic_hidden=(16, 16), eval_episodes=2, flows=2)


@pytest.fixture(scope="module")
def toy_runs(tmp_path_factory):
    root = tmp_path_factory.mktemp("toy")
    paths = {}
    for task in ("four_goals", "pitfall"):
        out = str(root / f"{task}-nf")
        run(resolve(f"{task}-sacnf", out=out, **TINY), progress=False)
        paths[task] = out
    return str(root), paths


def test_summary_has_per_seed_toy_measures(toy_runs):
    _, paths = toy_runs
    fg = json.load(open(os.path.join(paths["four_goals"], "summary.json")))
    assert len(fg["goals_reached_per_seed"]) == 2 and all(0 <= g <= 4 for g in fg["goals_reached_per_seed"])
    assert all(sum(c) <= 100 for c in fg["goal_counts"])
    pf = json.load(open(os.path.join(paths["pitfall"], "summary.json")))
    for s in range(2):
        total = sum(pf[f"{o}_share_per_seed"][s] for o in ("goal", "pit", "strip", "elsewhere"))
        assert total == pytest.approx(1.0)


def test_per_seed_figures_and_bad_seed(toy_runs, tmp_path, capsys):
    _, paths = toy_runs
    assert main(["figure", "four_goals", paths["four_goals"], "--out", str(tmp_path)]) == 0
    assert main(["figure", "pitfall", paths["pitfall"], "--out", str(tmp_path), "--seed", "1"]) == 0
    out = capsys.readouterr().out
    assert "goals reached per seed [" in out and "goal share per seed [" in out
    for name in ("four_goals_four_goals-nf.png", "pitfall_pitfall-nf_seed1.png"):
        data = open(tmp_path / name, "rb").read()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 5000
    assert main(["figure", "four_goals", paths["four_goals"], "--seed", "2"]) == 2
    assert main(["figure", "curves", paths["four_goals"], "--seed", "0"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2 and err[0].startswith("nfsac: error: seed: must be in [0, 1]")
    assert err[1].startswith("nfsac: error: seed: only for")


def test_table_toy_ranks_runs(toy_runs, tmp_path, capsys):
    root, paths = toy_runs
    assert main(["table", "toy", root, "--out", str(tmp_path)]) == 0
    md = open(tmp_path / "table_toy.md").read()
    assert "### four_goals" in md and "### pitfall" in md and "goals reached per seed" in md
    goals = json.load(open(os.path.join(paths["four_goals"], "summary.json")))["goals_reached_per_seed"]
    assert " ".join(map(str, goals)) in md
    assert main(["table", "nope", root]) == 2
    assert "toy" in capsys.readouterr().err
