"""`nfsac bench scale` (nfsac_jax/bench/scale.py) on 2 forced CPU devices in a subprocess: one row per
device count with the aggregate rate, its ratio to N x one device and the compile against one
device's, the targets read from those rows, and the equality check of a run on one device against
the same run sharded over both (trained past its start steps, so the losses are compared too).
Bad counts are refused with the field's name before anything compiles."""
import json
import subprocess
import sys

import pytest

from _helpers import assert_refused, subprocess_env


def test_bench_scale_rows_targets_and_the_one_device_check(tmp_path):
    argv = ["-m", "nfsac_jax", "bench", "scale", "--preset", "four_goals-sacnf", "--agents-per-device", "1",
            "--eval-every", "300", "--segments", "1", "--rounds", "1", "--check-preset", "four_goals-sac",
            "--check-seeds", "2", "--check-steps", "900"]
    saved = tmp_path / "scale.json"
    proc = subprocess.run([sys.executable, *argv, "--out", str(saved)], capture_output=True, text=True,
                          env=subprocess_env(devices=2), timeout=1200)
    assert proc.returncode == 0, proc.stderr[-3000:]
    out = json.loads(proc.stdout)
    assert json.loads(saved.read_text()) == out  # the file's last write is the whole result
    assert out["devices_seen"] == 2 and list(out["rows"]) == ["1", "2"]
    one, two = out["rows"]["1"], out["rows"]["2"]
    assert (one["agents"], two["agents"]) == (1, 2)
    assert (one["devices_holding_agents"], two["devices_holding_agents"]) == (1, 2)
    assert one["vs_linear"] == 1.0 and one["compile_vs_1"] == 1.0
    assert two["env_steps_per_s"] == pytest.approx(2 * 300 / two["s_per_segment"])
    assert two["vs_linear"] == pytest.approx(two["env_steps_per_s"] / (2 * one["env_steps_per_s"]))
    assert two["compile_vs_1"] == pytest.approx(two["compile_s"] / one["compile_s"])
    assert one["finite"] and two["finite"]
    throughput, compile_ = out["targets"].values()
    assert throughput == (two["vs_linear"] >= 0.9) and compile_ == (two["compile_vs_1"] <= 1.2)
    check = out["check"]
    assert check["devices"] == [1, 2] and check["seeds"] == 2 and check["steps"] == 900
    assert check["rows"] == 2 * 3 and check["integer_columns_equal"]
    # the updates' losses and alpha are compared as well as the returns
    assert check["float_cells"] >= 2 * 3 * 4
    segments = check["by_segment"]
    assert [s["env_steps"] for s in segments] == [300, 600, 900]
    # after the first segment's ~44 updates the two runs differ only by float reduction order (~1e-7
    # here); training amplifies that update by update (~1e-1 by 900 steps on this CPU), so the later
    # segments' figures are reported, not bounded
    assert segments[0]["rel"] <= 1e-5, segments
    assert check["largest_difference"] == max(segments, key=lambda s: s["rel"])

    # the check alone (a second call's share): no timed rows, the same comparison
    proc = subprocess.run([sys.executable, *argv, "--check-only"], capture_output=True, text=True,
                          env=subprocess_env(devices=2), timeout=1200)
    assert proc.returncode == 0, proc.stderr[-3000:]
    alone = json.loads(proc.stdout)
    assert alone["rows"] == {} and "targets" not in alone and alone["timed_segments"] == 0
    assert alone["check"]["by_segment"][0]["rel"] <= 1e-5 and alone["check"]["rows"] == check["rows"]


def test_largest_difference_compares_integers_exactly_and_floats_from_1_up():
    from nfsac_jax.bench.scale import _largest_difference

    a = [{"seed": 0, "env_steps": 10, "updates": 5, "eval_return": 100.0, "eval_return_std": 1e-6, "q_loss": "",
          "wall_s": 1.0}]
    b = [{**a[0], "eval_return": 99.0, "eval_return_std": 0.0, "wall_s": 2.0}]
    d = _largest_difference(a, b)
    assert d["integer_columns_equal"] and d["float_cells"] == 2  # wall_s and the empty cell left out
    assert d["largest_difference"] == {"env_steps": 10, "column": "eval_return", "abs": 1.0, "rel": 0.01}
    assert not _largest_difference(a, [{**b[0], "updates": 6}])["integer_columns_equal"]
    assert not _largest_difference(a, [{**b[0], "q_loss": 0.5}])["integer_columns_equal"]  # empty against a value
    assert not _largest_difference(a, a + a)["integer_columns_equal"]


def test_targets_are_read_from_the_rows_of_several_devices_and_are_null_on_one():
    from nfsac_jax.bench.scale import targets

    one = {"vs_linear": 1.0, "compile_vs_1": 1.0}
    # a one-GPU machine times the baseline row alone: the targets are not measured, not failed
    assert list(targets({"1": one}).values()) == [None, None]
    rows = {"1": one, "2": {"vs_linear": 0.95, "compile_vs_1": 1.1}, "4": {"vs_linear": 0.91, "compile_vs_1": 1.3}}
    assert list(targets(rows).values()) == [True, False]
    rows["4"] = {"vs_linear": 0.85, "compile_vs_1": 1.0}
    assert list(targets(rows).values()) == [False, True]


def test_bench_scale_refuses_bad_counts(tmp_path, capsys):
    from nfsac_jax.bench import main as bench

    # this process sees one device
    assert_refused(bench, ["scale", "--devices", "1,2"], capsys,
                   "devices: '1,2': a comma list of device counts from 1 to the 1 device(s) jax sees")
    assert_refused(bench, ["scale", "--devices", "0"], capsys, "devices: '0' is not a comma list of positive integers")
    assert_refused(bench, ["scale", "--agents-per-device", "0"], capsys, "agents_per_device: must be an integer >= 1")
    assert_refused(bench, ["scale", "--check-only", "--check-seeds", "0"], capsys, "check_seeds: 0 (no check) with --check-only")
    existing = tmp_path / "old.json"
    existing.write_text("kept")
    assert_refused(bench, ["scale", "--out", str(existing)], capsys, "out: ")
    assert existing.read_text() == "kept"


def test_bench_prints_only_its_json_on_stdout(tmp_path, monkeypatch, capsys):
    # what a library prints while a benchmark runs (mujoco.mjx's "Failed to import warp: ..." on
    # import, in every MJX benchmark's output before) goes to stderr: stdout parses as JSON
    from nfsac_jax import bench

    (tmp_path / "noisy_bench.py").write_text(
        "def run(argv):\n    print('Failed to import warp: no module')\n    return {'argv': argv}\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.setitem(bench.BENCHMARKS, "noisy", "noisy_bench")
    assert bench.main(["noisy", "--x", "1"]) == 0
    captured = capsys.readouterr()
    assert json.loads(captured.out) == {"argv": ["--x", "1"]}
    assert "Failed to import warp" in captured.err
