"""`nfsac bench gpu` at toy size on the CPU: every row it is asked for, the ratios of rows measured
side by side, and the target table, written after every row."""
import json
import os

import pytest

from nfsac_jax.bench.gpu import _markdown, _ratios, _targets, run


@pytest.mark.slow  # ~100 programs (eight trainer rows, the parts at two seed counts): 50-76 s in make test
def test_bench_gpu_rows_ratios_and_targets(tmp_path):
    out = str(tmp_path / "bench")
    res = run(["--env", "four_goals", "--num-envs", "4", "--iters", "3", "--batch", "32", "--updates", "2",
               "--buffer", "2048", "--seeds", "1,2", "--nf-seeds", "1", "--flows", "2", "--env-counts", "4",
               "--eval-episodes", "2", "--optimizer-layouts", "per_leaf,flat", "--rejax-seeds", "",
               "--parts-seeds", "1,2", "--precision", "highest,default", "--train-resets", "fresh,segment",
               "--out", out])
    rows = [(r["policy"], r["seeds"], r["eval_mode"]) for r in res["ours"]]
    # SAC and SAC-NF paired at 1 seed, then SAC at 2, then the second evaluation mode's 1-seed row,
    # then the second kind of training restart's 1-seed row, then the 1-seed pair with the second
    # Adam layout, then SAC at the most seeds, second precision
    assert rows == [("gaussian", 1, "overlap"), ("radial", 1, "overlap"), ("gaussian", 2, "overlap"),
                    ("gaussian", 1, "end"), ("gaussian", 1, "overlap"), ("gaussian", 1, "overlap"),
                    ("radial", 1, "overlap"), ("gaussian", 2, "overlap")]
    assert [r["train_resets"] for r in res["ours"]] == ["fresh"] * 4 + ["segment"] + ["fresh"] * 3
    assert [r["optimizer_layout"] for r in res["ours"]] == ["per_leaf"] * 5 + ["flat"] * 2 + ["per_leaf"]
    assert [r["precision"] for r in res["ours"]] == ["highest"] * 7 + ["default"]
    assert res["ratios"]["default_over_highest_sac_2seeds"] == pytest.approx(
        res["ours"][7]["env_steps_per_s"] / res["ours"][2]["env_steps_per_s"])
    assert res["ratios"]["segment_over_fresh_resets_sac_1seed"] == pytest.approx(
        res["ours"][4]["env_steps_per_s"] / res["ours"][0]["env_steps_per_s"])
    for key in ("flat_over_per_leaf_sac_1seed", "flat_over_per_leaf_nf_1seed", "nf_time_over_sac_1seeds_flat"):
        assert res["ratios"][key] > 0
    assert all(r["finite"] and r["env_steps_per_s"] > 0 and r["compile_s"] > 0 for r in res["ours"])
    g1, nf1 = res["ours"][0], res["ours"][1]
    assert abs(res["ratios"]["nf_time_over_sac_1seeds"] - g1["env_steps_per_s"] / nf1["env_steps_per_s"]) < 1e-9
    assert "eval_overlap_over_end_1seed" in res["ratios"]
    # the parts at each seed count: their sum against that count's whole iteration, and the updates'
    # FLOPs (XLA's count) growing with the seeds while the per-seed work stays the same
    assert set(res["parts"]) == {"1", "2"}
    for s in ("1", "2"):
        part = res["parts"][s]
        assert part["sum_ms"] == pytest.approx(part["env_step_ms"] + part["replay_ms"] + part["updates_ms"])
        assert part["env_step_cached_ms"] > 0  # the env step with cached starts, beside the fresh one
        iter_ms = 1e3 * res["ours"][0 if s == "1" else 2]["segment_s"] / 3
        assert res["ratios"][f"loop_overhead_vs_parts_{s}seeds"] == pytest.approx(iter_ms / part["sum_ms"] - 1)
        assert part["updates_tflop_per_s"] == pytest.approx(part["updates_gflop_per_iter"] / part["updates_ms"])
    assert res["parts"]["2"]["updates_gflop_per_iter"] == pytest.approx(2 * res["parts"]["1"]["updates_gflop_per_iter"], rel=0.05)
    assert "aggregate_64_over_1" not in res["ratios"]  # no 64-seed row: no such ratio
    with open(os.path.join(out, "gpu.json")) as f:
        assert json.load(f)["ratios"] == res["ratios"]
    with open(os.path.join(out, "gpu.md")) as f:
        md = f.read()
    assert "| ours SAC-NF (2 radial), eval overlap | 1 |" in md
    assert "| ours SAC-NF (2 radial), eval overlap, flat Adam | 1 |" in md
    assert "| SAC-NF time / SAC time, 1 seeds <= 1.15 |" in md and "| compile s (slowest trainer row) <= 60 |" in md
    assert "| ours SAC, eval overlap, precision default | 2 |" in md
    assert "| ours SAC, eval overlap, segment resets | 1 |" in md
    assert "| loop overhead beyond its parts, 2 seeds <= 0.2 |" in md and "one iteration, 2 seeds, parts alone" in md


@pytest.mark.parametrize("flag, value, words", [
    ("--optimizer-layouts", "per_leaf,diagonal", ("optimizer_layout", "per_leaf, flat")),
    ("--rejax-seeds", "1,x", ("--rejax-seeds", "positive integers")),
    ("--precision", "highest,tf32", ("matmul_precision", "default, high, highest")),
    ("--parts-seeds", "0", ("--parts-seeds", "positive integers")),
    ("--train-resets", "fresh,bogus", ("train_resets", "fresh, segment")),
])
def test_bench_gpu_bad_setting_fails_before_compiling(tmp_path, capsys, flag, value, words):
    from nfsac_jax.bench import main

    assert main(["gpu", "--env", "four_goals", flag, value, "--env-counts", "", "--out", str(tmp_path / "b")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and all(w in err[0] for w in words)
    assert not (tmp_path / "b").exists()


def test_rejax_ratio_pairs_equal_seed_counts():
    row = lambda pol, s, rate: {"policy": pol, "seeds": s, "eval_mode": "overlap", "optimizer_layout": "per_leaf",
                                "precision": "highest", "train_resets": "fresh",
                                "env_steps_per_s": rate, "updates_per_s": 1.0, "s_per_agent_per_1M": 1.0,
                                "compile_s": 1.0, "flows": 0, "segment_s": 1.0}
    res = {"settings": {"eval_modes": "overlap", "optimizer_layouts": "per_leaf", "precision": "highest",
                        "train_resets": "fresh", "iters": 80},
           "ours": [row("gaussian", 1, 300.0), row("gaussian", 64, 6400.0)],
           "rejax": [{"seeds": 1, "env_steps_per_s": 100.0, "updates_per_s": 1.0, "s_per_agent_per_1M": 1.0,
                      "compile_s": 2.0}, {"seeds": 64, "env_steps_per_s": 8000.0, "updates_per_s": 1.0,
                                          "s_per_agent_per_1M": 1.0, "compile_s": 2.0}],
           "device": "cpu", "date": "today", "jax": "x"}
    res["ratios"] = _ratios(res)
    assert res["ratios"]["ours_sac_over_rejax_1seeds"] == pytest.approx(3.0)
    assert res["ratios"]["ours_sac_over_rejax_64seeds"] == pytest.approx(0.8)
    met = {name: value >= bound for name, value, bound, at_least in _targets(res) if "rejax" in name}
    assert met == {"ours SAC / rejax SAC env steps/s, 1 seeds": True, "ours SAC / rejax SAC env steps/s, 64 seeds": False}
    md = _markdown(res)
    assert "| rejax SAC, no evaluation | 64 | 8000 |" in md and "| 0.80 | NO |" in md


def test_rejax_rows_time_rejax_itself(tmp_path):
    # rejax's real SAC on a gymnax task (the GPU bench gives it brax/hopper on MJX; the same code path
    # after rejax's own env adapter, which takes minutes to compile on this CPU)
    pytest.importorskip("rejax", reason="rejax is the optional [bench] extra (make install has it)")
    res = run(["--env", "four_goals", "--rejax-env", "Pendulum-v1", "--num-envs", "2", "--iters", "2",
               "--batch", "16", "--updates", "1", "--buffer", "256", "--seeds", "", "--nf-seeds", "",
               "--rejax-seeds", "2", "--env-counts", "", "--skip-parts", "--out", str(tmp_path / "b")])
    assert "rejax_error" not in res, res.get("rejax_error")
    (r,) = res["rejax"]
    assert r["seeds"] == 2 and r["env_steps_per_s"] > 0 and r["compile_s"] > 0
    assert r["updates_per_s"] == pytest.approx(r["env_steps_per_s"] / 2)  # 1 update per 2 env steps
