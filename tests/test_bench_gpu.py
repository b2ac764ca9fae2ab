"""`nfsac bench gpu` at toy size on the CPU: every row it is asked for, the ratios of rows measured
side by side, and the target table, written after every row."""
import json
import os

from nfsac_jax.bench.gpu import run


def test_bench_gpu_rows_ratios_and_targets(tmp_path):
    out = str(tmp_path / "bench")
    res = run(["--env", "four_goals", "--num-envs", "4", "--iters", "3", "--batch", "32", "--updates", "2",
               "--buffer", "2048", "--seeds", "1,2", "--nf-seeds", "1", "--flows", "2", "--env-counts", "4",
               "--eval-episodes", "2", "--optimizer-layouts", "per_leaf,flat", "--out", out])
    rows = [(r["policy"], r["seeds"], r["eval_mode"]) for r in res["ours"]]
    # SAC and SAC-NF paired at 1 seed, then SAC at 2, then the second evaluation mode's 1-seed row,
    # then the 1-seed pair with the second Adam layout
    assert rows == [("gaussian", 1, "overlap"), ("radial", 1, "overlap"), ("gaussian", 2, "overlap"),
                    ("gaussian", 1, "end"), ("gaussian", 1, "overlap"), ("radial", 1, "overlap")]
    assert [r["optimizer_layout"] for r in res["ours"]] == ["per_leaf"] * 4 + ["flat"] * 2
    for key in ("flat_over_per_leaf_sac_1seed", "flat_over_per_leaf_nf_1seed", "nf_time_over_sac_1seeds_flat"):
        assert res["ratios"][key] > 0
    assert all(r["finite"] and r["env_steps_per_s"] > 0 and r["compile_s"] > 0 for r in res["ours"])
    g1, nf1 = res["ours"][0], res["ours"][1]
    assert abs(res["ratios"]["nf_time_over_sac_1seeds"] - g1["env_steps_per_s"] / nf1["env_steps_per_s"]) < 1e-9
    assert "eval_overlap_over_end_1seed" in res["ratios"] and "loop_overhead_vs_parts" in res["ratios"]
    assert "aggregate_64_over_1" not in res["ratios"]  # no 64-seed row: no such ratio
    with open(os.path.join(out, "gpu.json")) as f:
        assert json.load(f)["ratios"] == res["ratios"]
    with open(os.path.join(out, "gpu.md")) as f:
        md = f.read()
    assert "| ours SAC-NF (2 radial), eval overlap | 1 |" in md
    assert "| ours SAC-NF (2 radial), eval overlap, flat Adam | 1 |" in md
    assert "| SAC-NF time / SAC time, 1 seeds <= 1.15 |" in md and "| compile s (slowest trainer row) <= 60 |" in md


def test_bench_gpu_bad_layout_fails_before_compiling(tmp_path, capsys):
    from nfsac_jax.bench import main

    assert main(["gpu", "--env", "four_goals", "--optimizer-layouts", "per_leaf,diagonal", "--env-counts", "",
                 "--out", str(tmp_path / "b")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "optimizer_layout" in err[0] and "per_leaf, flat" in err[0]
    assert not (tmp_path / "b").exists()
