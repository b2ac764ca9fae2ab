"""Runs of other seeds of one training (--first-seed) merged into one run folder (nfsac_jax/merge.py):
the merge of seed 0 and seeds 1-3 is the 4-seed run (rows, policy, config, summary, to float rounding:
1 or 3 agents vmapped may round a few reductions otherwise than 4), so seed i does not depend on how
many seeds run with it, nor on where it starts; bad parts are refused with one line naming the field,
writing nothing."""
import json
import os

import jax
import numpy as np
import pytest
from flax import serialization

from nfsac_jax.cli import main
from nfsac_jax.config import ConfigError, resolve
from nfsac_jax.merge import merge
from nfsac_jax.runner import load_all, run

from _helpers import assert_refused, metrics_rows, rows_close

TINY = dict(steps=200, eval_every=100, batch_size=16, buffer_size=300, start_steps=20, flows=1, hidden=(8,),
            critic_hidden=(8,), eval_episodes=2, analysis_every=0, checkpoint_every=0)


def tiny(out, **kw):
    return resolve("four_goals-sacnf", **{**TINY, **kw}, out=str(out))


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    root = tmp_path_factory.mktemp("merge")
    run(tiny(root / "whole", seeds=4), progress=False)
    run(tiny(root / "low", seeds=1), progress=False)
    run(tiny(root / "high", seeds=3, first_seed=1), progress=False)
    return root


def _json(path):
    with open(path) as f:
        return json.load(f)


def test_merged_parts_are_the_run_of_all_seeds(runs, tmp_path, capsys):
    out = tmp_path / "merged"
    # the parts in any order: they are put in seed order
    assert main(["merge", "--out", str(out), str(runs / "high"), str(runs / "low")]) == 0
    assert "merged 2 runs" in capsys.readouterr().out
    whole, merged = metrics_rows(runs / "whole"), metrics_rows(out)
    assert len(merged) == len(whole) and [r["seed"] for r in merged] == [r["seed"] for r in whole]
    assert all(rows_close(a, b) for a, b in zip(merged, whole)), [
        (a, b) for a, b in zip(merged, whole) if not rows_close(a, b)][:1]
    # the part of seeds 1-3 trained seeds 1-3, not copies of seed 0
    assert metrics_rows(runs / "high")[0]["q_loss"] != metrics_rows(runs / "low")[0]["q_loss"]
    cfg_whole, cfg_merged = _json(runs / "whole" / "config.json"), _json(out / "config.json")
    assert dict(cfg_merged, out=None) == dict(cfg_whole, out=None)
    s_whole, s_merged = _json(runs / "whole" / "summary.json"), _json(out / "summary.json")
    np.testing.assert_allclose(s_merged["per_seed_max_eval_return"], s_whole["per_seed_max_eval_return"], rtol=1e-5)
    assert s_merged["policy_params"] == s_whole["policy_params"]
    assert s_merged["goals_reached_per_seed"] == s_whole["goals_reached_per_seed"]  # the toy measures, seed by seed
    assert [p["first_seed"] for p in s_merged["merged_from"]] == [0, 1]
    # the merged policy loads as a 4-seed run's and holds each part's seeds in place
    program, params = load_all(out)
    _, want = load_all(runs / "whole")
    assert program.cfg.seeds == 4
    for a, b in zip(*(jax_leaves(p) for p in (params, want))):
        np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-6)
    with open(runs / "high" / "policy.msgpack", "rb") as f:
        high = serialization.msgpack_restore(f.read())
    for a, b in zip(jax_leaves(high), jax_leaves(params)):
        np.testing.assert_array_equal(a, b[1:])


def jax_leaves(tree):
    return [np.asarray(x) for x in jax.tree_util.tree_leaves(tree)]


def test_bad_parts_are_refused_and_nothing_is_written(runs, tmp_path, capsys):
    out = tmp_path / "merged"
    low, high = str(runs / "low"), str(runs / "high")
    assert_refused(main, ["merge", "--out", str(out), low, low], capsys, "repeated: [0], missing: []", out=out)
    assert_refused(main, ["merge", "--out", str(out), high], capsys, "missing: [0]", out=out)
    assert_refused(main, ["merge", "--out", str(out), low, str(tmp_path)], capsys,
                   "is not a finished run folder (no config.json)", out=out)
    other = tmp_path / "other"  # the part of seeds 1-3, as if trained at another alpha
    other.mkdir()
    for name in ("metrics.csv", "summary.json", "policy.msgpack"):
        (other / name).write_bytes((runs / "high" / name).read_bytes())
    (other / "config.json").write_text(json.dumps(dict(_json(runs / "high" / "config.json"), alpha=0.3)))
    assert_refused(main, ["merge", "--out", str(out), low, str(other)], capsys,
                   f"parts: another training in each part (alpha: {low!r} has 0.5, {str(other)!r} has 0.3)", out=out)
    unfinished = tmp_path / "unfinished"
    unfinished.mkdir()
    for name in ("config.json", "metrics.csv", "policy.msgpack"):
        (unfinished / name).write_bytes((runs / "high" / name).read_bytes())
    assert_refused(main, ["merge", "--out", str(out), low, str(unfinished)], capsys, "(no summary.json)", out=out)
    (unfinished / "summary.json").write_text("{cut short")
    assert_refused(main, ["merge", "--out", str(out), low, str(unfinished)], capsys, "not a JSON object", out=out)
    (other / "config.json").write_text(json.dumps(dict(_json(runs / "high" / "config.json"),
                                                       sweep={"alpha": [0.1, 0.2]})))
    assert_refused(main, ["merge", "--out", str(out), low, str(other)], capsys, "is a sweep run", out=out)
    (other / "config.json").write_text(json.dumps({"trainer": "brax", "env": "hopper"}))
    assert_refused(main, ["merge", "--out", str(out), low, str(other)], capsys, "nfsac brax-sac --merge", out=out)
    out.mkdir()
    (out / "keep.txt").write_text("mine")
    assert_refused(main, ["merge", "--out", str(out), low, high], capsys, "out: ")
    assert os.listdir(out) == ["keep.txt"] and (out / "keep.txt").read_text() == "mine"
    with pytest.raises(ConfigError, match="parts: expected a list of run folders"):
        merge(str(tmp_path / "x"), low)


def test_first_seed_is_checked():
    with pytest.raises(ConfigError, match="first_seed"):
        from nfsac_jax.config import validate

        validate(resolve("four_goals-sacnf", first_seed=-1))
