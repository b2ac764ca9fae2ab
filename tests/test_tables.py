"""Tables collect run folders into the paper's layout; figures draw from metrics.csv."""
import json
import os

import pytest

from nfsac_jax.cli import main
from nfsac_jax.tables import build


def fake_run(root, preset, returns, params, steps=1_003_520, config=None):
    d = os.path.join(root, preset)
    os.makedirs(d)
    config = config or {"preset": preset, "env": preset.split("-")[0], "policy": "radial", "flows": 5,
                        "seeds": len(returns)}
    json.dump(config, open(os.path.join(d, "config.json"), "w"))
    mean = sum(returns) / len(returns)
    std = (sum((r - mean) ** 2 for r in returns) / len(returns)) ** 0.5
    json.dump({"max_eval_return_mean": mean, "max_eval_return_std": std, "env_steps": steps,
               "policy_params": params, "per_seed_max_eval_return": returns},
              open(os.path.join(d, "summary.json"), "w"))
    with open(os.path.join(d, "metrics.csv"), "w") as f:
        f.write("seed,env_steps,eval_return,kl_to_gaussian\n")
        for s, r in enumerate(returns):
            for i in range(1, 9):
                f.write(f"{s},{i * 10240},{r * i / 8},{'' if i % 2 else 0.1}\n")
    return d


def test_mujoco_table_cells_and_param_ratio(tmp_path):
    root = str(tmp_path)
    fake_run(root, "hopper-sac-fast", [3000.0, 3200.0], 70_406)
    fake_run(root, "hopper-sacnf-fast", [3500.0, 3600.0], 3_861)
    md, text, records = build("mujoco", [root], "fast")
    row = [line for line in md.splitlines() if line.startswith("| hopper")][0]
    assert row == "| hopper | 3100 +- 100 | 3550 +- 50 | - | - | 0.05 |"
    assert "| ant | - | - | - | - | - |" in md
    rec = [r for r in records if r["task"] == "hopper"][0]
    assert rec["SAC-NF_mean"] == 3550.0 and rec["param_ratio"] == pytest.approx(3861 / 70406)
    assert text.splitlines()[0].startswith("task,")
    md_paper, _, _ = build("mujoco", [root], "paper")
    assert "| hopper | - | - | - | - | - |" in md_paper


def test_gpu_protocol_trains_at_tf32_and_a_highest_run_is_another_training(tmp_path):
    # The gpu protocol's matmul precision is "default" (TF32 on a GPU) since the full hopper SAC run
    # at TF32 learned as the "highest" one did; the other protocols stay at "highest".
    from nfsac_jax.config import presets, resolve

    protocols = {}
    for name in presets():
        protocols.setdefault(name.rsplit("-", 1)[-1], set()).add(resolve(name).matmul_precision)
    assert protocols["gpu"] == {"default"} and protocols["fast"] == protocols["paper"] == {"highest"}
    # The core table's runs were trained at "highest": their own cells stand, but they are not the
    # same training as an ablation preset that now trains at TF32.
    root = str(tmp_path)
    old = dict(resolve("hopper-sacnf-gpu").to_dict(), out="runs/hopper-sacnf-gpu", matmul_precision="highest")
    fake_run(root, "hopper-sacnf-gpu", [3300.0, 3500.0], 3_871, config=old)
    md, _, _ = build("mujoco", [root], "gpu")
    assert "| hopper | - | 3400 +- 100 | - | - | - |" in md
    md, _, _ = build("ablation", [root], "gpu")
    assert "| ablation_hopper | - | - |" in md


def test_a_one_seed_cell_says_so_instead_of_a_zero_spread(tmp_path):
    root = str(tmp_path)
    fake_run(root, "ant-sac-gpu", [1000.0, 1200.0], 77_072)
    fake_run(root, "ant-brax_sac-gpu", [943.3], None,
             config={"preset": "ant-brax_sac-gpu", "env": "ant", "trainer": "brax", "algo": "sac", "seeds": 1})
    md, _, records = build("mujoco", [root], "gpu")
    assert "| ant | 1100 +- 100 | - | - | 943 (1 seed) | - |" in md
    assert [r for r in records if r["task"] == "ant"][0]["Brax SAC_std"] == 0.0  # the CSV keeps the figure


def test_a_cell_takes_the_run_of_another_preset_that_is_the_same_training(tmp_path):
    from nfsac_jax.config import resolve

    def run_config(preset, **changes):  # what a run of the preset writes as config.json
        return dict(resolve(preset).to_dict(), out=f"runs/{preset}", **changes)

    root = str(tmp_path)
    fake_run(root, "hopper-sacnf-gpu", [3300.0, 3500.0], 3_871, config=run_config("hopper-sacnf-gpu"))
    # a run from before a field existed (its default keeps the old behaviour) still counts; one
    # trained where the work ran differently (host workers, devices) too
    old = run_config("humanoid-sac-gpu", host_workers=4)
    del old["train_resets"]
    fake_run(root, "humanoid-sac-gpu", [5000.0, 5200.0], 90_000, config=old)
    # a run of the same preset trained for fewer steps is another training: not shared
    fake_run(root, "walker2d-sacnf-gpu", [900.0, 1100.0], 7_732, steps=501_760,
             config=run_config("walker2d-sacnf-gpu", steps=501_760))
    md, _, records = build("ablation", [root], "gpu")
    assert "| ablation_hopper | - | 3400 +- 100 (the hopper-sacnf-gpu run: the same training) |" in md
    assert "| ablation_walker2d | - | - |" in md
    rec = [r for r in records if r["task"] == "ablation_hopper"][0]
    assert rec["average_run"] == "hopper-sacnf-gpu" and rec["average_mean"] == 3400.0
    assert "conditional_run" not in rec
    md, _, _ = build("pybullet", [root], "gpu")
    assert "| pybullet_humanoid | 5100 +- 100 (the humanoid-sac-gpu run: the same training) | - | - | - |" in md
    md, _, _ = build("mujoco", [root], "gpu")  # its own preset's cells: no note
    assert "| hopper | - | 3400 +- 100 | - | - | - |" in md
    # a run of the cell's own preset wins over the shared one
    fake_run(root, "ablation_hopper-average-gpu", [3000.0, 3200.0], 3_871,
             config=run_config("ablation_hopper-average-gpu"))
    md, _, _ = build("ablation", [root], "gpu")
    assert "| ablation_hopper | - | 3100 +- 100 |" in md


def test_a_part_of_a_larger_run_is_marked_and_loses_to_a_whole_run(tmp_path):
    root = str(tmp_path)
    part = {"preset": "hopper-sacnf-gpu", "env": "hopper", "seeds": 2, "first_seed": 2}
    fake_run(os.path.join(root, "p23"), "hopper-sacnf-gpu", [3300.0, 3500.0], 3_871, config=part)
    md, _, records = build("mujoco", [root], "gpu")
    assert "| hopper | - | 3400 +- 100 (seeds 2-3 only: a part, nfsac merge) |" in md
    assert [r for r in records if r["task"] == "hopper"][0]["SAC-NF_seeds"] == "2-3"
    # the merged run (first_seed 0), older or not, is the cell
    whole = dict(part, seeds=4, first_seed=0)
    fake_run(os.path.join(root, "merged"), "hopper-sacnf-gpu", [3000.0, 3200.0, 3300.0, 3500.0], 3_871, config=whole)
    os.utime(os.path.join(root, "merged", "hopper-sacnf-gpu", "summary.json"), (0, 0))
    md, _, _ = build("mujoco", [root], "gpu")
    assert "| hopper | - | 3250 +- 180 |" in md


def test_table_command_and_curves_figure(tmp_path, capsys):
    root = str(tmp_path)
    a = fake_run(root, "hopper-sac-fast", [3000.0, 3200.0], 70_406)
    b = fake_run(root, "hopper-sacnf-fast", [3500.0, 3600.0], 3_861)
    assert main(["table", "mujoco", root]) == 0
    assert os.path.isfile(os.path.join(root, "table_mujoco.md")) and os.path.isfile(os.path.join(root, "table_mujoco.csv"))
    capsys.readouterr()
    assert main(["table", "nope", root]) == 2
    assert "table: unknown table 'nope'; allowed: mujoco, sparse, pybullet, ablation, shape, toy" in capsys.readouterr().err
    assert main(["table", "mujoco", root, "--protocol", "slow"]) == 2
    capsys.readouterr()
    assert main(["figure", "curves", a, b, "--out", root]) == 0
    assert os.path.getsize(os.path.join(root, "curves.png")) > 5000
    assert main(["figure", "nope", a]) == 2


def test_shape_table_reads_each_runs_analysis_beside_its_control_and_the_paper(tmp_path, capsys):
    root = str(tmp_path)

    def analysed(preset, gap12, kurt, seeds=2):
        d = fake_run(root, preset, [1000.0] * seeds, 40_000)
        mean = {"gap_diff_k1_k2": gap12, "gap_diff_k1_k10": 2 * gap12, "skewness": -0.5, "excess_kurtosis": kurt}
        json.dump({"mean": mean, "std_over_seeds": {k: 0.01 for k in mean}, "per_seed": [mean] * seeds},
                  open(os.path.join(d, "analysis.json"), "w"))
        return d

    analysed("ant-sacnf-gpu", 7.0, -0.25)
    analysed("ant-sac-gpu", 0.5, 0.0, seeds=3)
    fake_run(root, "walker2d-sacnf-gpu", [1000.0], 5_000)  # trained, never analysed
    stale = analysed("humanoid_rllab-sacnf-gpu", 3.0, -0.9)
    with open(os.path.join(stale, "policy.msgpack"), "wb") as f:  # saved after its analysis
        f.write(b"x")
    os.utime(os.path.join(stale, "analysis.json"), (1, 1))
    md, text, records = build("shape", [root], "gpu")
    rows = {tuple(c.strip() for c in line.strip("|").split("|")[:2]): line for line in md.splitlines()[2:8]}
    assert rows["ant", "SAC-NF"] == ("| ant | SAC-NF | 7.000 +- 0.010 | 14.000 +- 0.010 | -0.500 +- 0.010 | "
                                     "-0.250 +- 0.010 | 2 | 6.8 / 11.8 / -0.017 / -0.26 |")
    assert "| 0.500 +- 0.010 | 1.000 +- 0.010 |" in rows["ant", "SAC"] and rows["ant", "SAC"].endswith("| 3 | gaps < 1 |")
    assert f"- (not analysed: nfsac analyse {os.path.join(root, 'walker2d-sacnf-gpu')})" in rows["walker2d", "SAC-NF"]
    assert rows["walker2d", "SAC"].startswith("| walker2d | SAC | - (no run) | - |")
    assert "3.000 +- 0.010 (stale: the policy was saved after this analysis)" in rows["humanoid_rllab", "SAC-NF"]
    rec = {(r["task"], r["policy"]): r for r in records}
    assert rec["ant", "SAC"]["excess kurtosis_mean"] == 0.0 and rec["ant", "SAC"]["seeds"] == 3
    assert text.splitlines()[0].startswith("policy,task,")
    # the other protocols' runs are other cells; the command writes table_shape.md/.csv
    assert "| ant | SAC-NF | - (no run) |" in build("shape", [root], "fast")[0]
    assert main(["table", "shape", root]) == 0
    assert os.path.isfile(os.path.join(root, "table_shape.md")) and os.path.isfile(os.path.join(root, "table_shape.csv"))
    capsys.readouterr()
    assert main(["table", "shape", root, "--protocol", "slow"]) == 2
    assert "protocol: got 'slow'; allowed:" in capsys.readouterr().err
    json.dump({"gap": 1}, open(os.path.join(root, "ant-sac-gpu", "analysis.json"), "w"))  # not nfsac analyse's
    assert main(["table", "shape", root]) == 2
    assert "ant-sac-gpu/analysis.json is not an analysis.json of `nfsac analyse`" in capsys.readouterr().err
    open(os.path.join(root, "ant-sac-gpu", "analysis.json"), "w").write("{cut off")  # not JSON at all
    assert main(["table", "shape", root]) == 2
    assert "ant-sac-gpu/analysis.json is not an analysis.json of `nfsac analyse`" in capsys.readouterr().err


def test_unfinished_run_is_read_from_metrics_and_marked(tmp_path):
    # a run stopped before its end has config.json and metrics.csv but no summary.json
    root = str(tmp_path)
    d = fake_run(root, "walker2d-sacnf-fast", [800.0, 1000.0], 3_861)
    os.remove(os.path.join(d, "summary.json"))
    with open(os.path.join(d, "metrics.csv"), "a") as f:
        f.write("0,92160,,\n1,92160,,\n")  # eval_mode overlap: segments with no finished evaluation
        f.write("1,")  # ... and a line cut short when the process was killed
    md, _, records = build("mujoco", [root], "fast")
    row = [line for line in md.splitlines() if line.startswith("| walker2d")][0]
    assert row == "| walker2d | - | 900 +- 100 (unfinished: 92k steps, evaluated to 82k) | - | - | - |"
    rec = [r for r in records if r["task"] == "walker2d"][0]
    assert rec["SAC-NF_finished"] is False and rec["SAC-NF_steps"] == 92160
    # a finished folder of the same preset wins over the unfinished one
    fake_run(os.path.join(root, "later"), "walker2d-sacnf-fast", [500.0, 700.0], 3_861)
    md, _, _ = build("mujoco", [root], "fast")
    assert "| walker2d | - | 600 +- 100 | - | - | - |" in md


def test_unfinished_run_without_an_evaluation_yet(tmp_path):
    root = str(tmp_path)
    d = fake_run(root, "ant-sac-fast", [1.0, 2.0], 70_406)
    os.remove(os.path.join(d, "summary.json"))
    with open(os.path.join(d, "metrics.csv"), "w") as f:  # overlap mode, first segments: no evaluation
        f.write("seed,env_steps,eval_return,eval_env_steps\n0,10240,,\n1,10240,,\n")
    md, _, _ = build("mujoco", [root], "fast")
    assert "| ant | - (unfinished: 10k steps, no evaluation yet) | - | - | - | - |" in md


def test_curves_draw_runs_still_training(tmp_path, capsys):
    # `make curves` while a run trains: it has config.json and metrics.csv, no policy.msgpack nor
    # summary.json yet; a run still compiling (no evaluation yet) is left out, not an error
    from nfsac_jax.plots import all_figures

    root = str(tmp_path)
    done = fake_run(root, "hopper-sac-fast", [3000.0, 3200.0], 70_406)
    open(os.path.join(done, "policy.msgpack"), "wb").close()
    running = fake_run(root, "hopper-sacnf-fast", [800.0, 1000.0], 3_861)
    os.remove(os.path.join(running, "summary.json"))
    compiling = fake_run(root, "walker2d-sac-fast", [1.0, 2.0], 70_406)
    os.remove(os.path.join(compiling, "summary.json"))
    with open(os.path.join(compiling, "metrics.csv"), "w") as f:
        f.write("seed,env_steps,eval_return,kl_to_gaussian\n0,10240,,\n1,10240,,\n")
    also_compiling = os.path.join(root, "hopper-td3-fast")
    os.makedirs(also_compiling)
    for name in ("config.json", "metrics.csv"):
        with open(os.path.join(compiling, name)) as src, open(os.path.join(also_compiling, name), "w") as dst:
            dst.write(src.read().replace("walker2d", "hopper"))
    paths = all_figures([root])
    # the hopper runs' curves and in-training KL; no walker2d figure: nothing to draw
    assert paths == [os.path.join(root, "curves_hopper", name) for name in ("curves.png", "kl_to_gaussian.png")]
    assert os.path.getsize(paths[0]) > 5000
    # a folder holding only the running run still gets its curves
    alone = tmp_path / "alone"
    os.makedirs(alone)
    os.rename(running, alone / "hopper-sacnf-fast")
    running = str(alone / "hopper-sacnf-fast")
    assert all_figures([str(alone)]) == [str(alone / "curves_hopper" / name) for name in ("curves.png", "kl_to_gaussian.png")]
    # explicit folders: the running one draws; a folder with no evaluation draws nothing and says so
    assert main(["figure", "curves", running, "--out", str(tmp_path / "one")]) == 0
    assert os.path.isfile(tmp_path / "one" / "curves.png")
    capsys.readouterr()
    assert main(["figure", "curves", compiling, "--out", str(tmp_path / "none")]) == 0
    assert "nothing drawn" in capsys.readouterr().err
    assert not os.path.exists(tmp_path / "none" / "curves.png")
    # the trajectory figures need the trained policy: a clear error, exit 2
    assert main(["figure", "four_goals", running]) == 2
    err = capsys.readouterr().err.strip()
    assert "policy.msgpack" in err and len(err.splitlines()) == 1
    os.remove(os.path.join(running, "metrics.csv"))
    assert main(["figure", "curves", running]) == 2
    assert "metrics.csv" in capsys.readouterr().err


def test_rebuild_runs_from_archived_csv_feeds_the_table(tmp_path, capsys):
    # docs/rebuild_runs.py turns an archived {preset}.csv (no summary.json beside it) back into a run
    # folder; its summary is runner.summarize over the rows, so the cell is the rows' best per seed
    import importlib.util

    spec = importlib.util.spec_from_file_location(
        "rebuild_runs", os.path.join(os.path.dirname(__file__), "..", "docs", "rebuild_runs.py"))
    rebuild_runs = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(rebuild_runs)
    archive, out = tmp_path / "archive", tmp_path / "out"
    archive.mkdir()
    csv_path = archive / "hopper-sac-fast.csv"
    with open(csv_path, "w") as f:
        f.write("seed,env_steps,eval_return,eval_env_steps\n")
        for s in range(5):
            for i in range(1, 4):
                f.write(f"{s},{i * 10240},{100.0 * s + 10 * i if i > 1 else ''},{(i - 1) * 10240}\n")
    (archive / "hopper-sac-fast.policy.msgpack").write_bytes(b"\x81policy")
    folder = rebuild_runs.rebuild(str(out), str(csv_path), wall_s=12.5)
    summary = json.load(open(os.path.join(folder, "summary.json")))
    assert summary["per_seed_max_eval_return"] == [30.0, 130.0, 230.0, 330.0, 430.0]
    assert summary["wall_s"] == 12.5 and summary["policy_params"] == 70_406
    from nfsac_jax.runner import run_config

    assert run_config(folder).preset == "hopper-sac-fast"  # a run config, as nfsac_jax.load reads it
    assert open(os.path.join(folder, "policy.msgpack"), "rb").read() == b"\x81policy"
    md, _, _ = build("mujoco", [str(out)], "fast")
    assert "| hopper | 230 +- 141 | - | - | - | - |" in md
    before = open(os.path.join(folder, "summary.json")).read()
    assert rebuild_runs.main([str(out), str(csv_path)]) == 2  # never overwrites a folder
    assert open(os.path.join(folder, "summary.json")).read() == before
    bad = archive / "nope-sac-fast.csv"
    bad.write_text(csv_path.read_text())
    assert rebuild_runs.main([str(tmp_path / "out2"), str(bad)]) == 2  # unknown preset
    assert rebuild_runs.main([str(tmp_path / "out2"), str(csv_path) + ":soon"]) == 2
    assert rebuild_runs.main([str(tmp_path / "out2"), str(archive / "missing.csv")]) == 2
    assert rebuild_runs.main([str(tmp_path / "out2"), str(csv_path), str(bad)]) == 2  # checked before writing
    assert not (tmp_path / "out2").exists()
    # a run stopped early, archived as {preset}.partial-{N}k.csv beside a finished run's files: its
    # folder gets no summary (not the finished run's), so the table marks the cell unfinished
    (archive / "hopper-sac-fast.summary.json").write_text(before)
    partial = archive / "hopper-sac-fast.partial-31k.csv"
    partial.write_text(csv_path.read_text())
    assert rebuild_runs.main([str(tmp_path / "out3"), str(partial)]) == 0
    folder = tmp_path / "out3" / "hopper-sac-fast"
    assert sorted(os.listdir(folder)) == ["config.json", "metrics.csv"]
    md, _, _ = build("mujoco", [str(tmp_path / "out3")], "fast")
    assert "| hopper | 230 +- 141 (unfinished: 31k steps" in md
    odd = archive / "hopper-sac-fast.partial-soon.csv"
    odd.write_text(csv_path.read_text())
    assert rebuild_runs.main([str(tmp_path / "out4"), str(odd)]) == 2
    assert not (tmp_path / "out4").exists()
    # a run archived with its own config.json (a Brax SAC part: not one of our presets) rebuilds from
    # that file, as the run wrote it; a config.json that is not a JSON object is refused before writing
    brax_cfg = {"preset": "ant-brax_sac-gpu", "trainer": "brax", "algo": "sac", "env": "ant", "seeds": 1,
                "first_seed": 0, "protocol": "gpu", "differences": ["target entropy"]}
    part = archive / "ant-brax_sac-gpu-s0.csv"
    part.write_text("seed,env_steps,eval_return,eval_env_steps\n0,10176,500.0,10176\n0,20352,943.5,20352\n")
    (archive / "ant-brax_sac-gpu-s0.config.json").write_text(json.dumps(brax_cfg))
    assert rebuild_runs.main([str(tmp_path / "out5"), str(part)]) == 0
    folder = tmp_path / "out5" / "ant-brax_sac-gpu-s0"
    assert json.load(open(folder / "config.json")) == brax_cfg
    summary = json.load(open(folder / "summary.json"))
    assert summary["per_seed_max_eval_return"] == [943.5] and summary["policy_params"] is None
    md, _, _ = build("mujoco", [str(tmp_path / "out5")], "gpu")
    assert "| ant | - | - | - | 944 (1 seed) | - |" in md
    (archive / "ant-brax_sac-gpu-s0.config.json").write_text("[1, 2]")
    assert rebuild_runs.main([str(tmp_path / "out6"), str(part)]) == 2
    # an archived config of ours that this version cannot read (a field it does not know) is refused
    # with the field named, before the first file's folder is written
    (archive / "ant-brax_sac-gpu-s0.config.json").write_text(json.dumps(brax_cfg))
    (archive / "hopper-sac-fast.config.json").write_text(json.dumps({"preset": "hopper-sac-fast", "warp": 9}))
    capsys.readouterr()
    assert rebuild_runs.main([str(tmp_path / "out6"), str(part), str(csv_path)]) == 2
    assert "warp" in capsys.readouterr().err
    assert not (tmp_path / "out6").exists()


def test_sweep_run_is_tabled_and_drawn_per_setting(tmp_path):
    # a sweep folder (alpha 0.1 and 0.2, 2 seeds each): never one mean over settings
    from nfsac_jax.plots import curve_series
    from nfsac_jax.tables import summary_from_metrics

    root = str(tmp_path)
    d = os.path.join(root, "hopper-sac-fast")
    os.makedirs(d)
    json.dump({"preset": "hopper-sac-fast", "env": "hopper", "policy": "gaussian", "flows": 0, "seeds": 2,
               "sweep": {"alpha": [0.1, 0.2]}}, open(os.path.join(d, "config.json"), "w"))
    best = {(0.1, 0): 1000.0, (0.1, 1): 1200.0, (0.2, 0): 3000.0, (0.2, 1): 3400.0}
    with open(os.path.join(d, "metrics.csv"), "w") as f:
        f.write("sweep_alpha,seed,env_steps,eval_return\n")
        for i in range(1, 9):
            for (alpha, seed), r in best.items():
                f.write(f"{alpha},{seed},{i * 10240},{r * i / 8}\n")
    summary, evaluated = summary_from_metrics(d)  # unfinished: read from metrics.csv
    assert evaluated == 8 * 10240 and "max_eval_return_mean" not in summary
    assert [(s["hparams"], s["max_eval_return_mean"], s["max_eval_return_std"]) for s in summary["settings"]] == \
        [({"alpha": 0.1}, 1100.0, 100.0), ({"alpha": 0.2}, 3200.0, 200.0)]
    md, _, records = build("mujoco", [root], "fast")
    row = [line for line in md.splitlines() if line.startswith("| hopper")][0]
    assert "alpha=0.1: 1100 +- 100<br>alpha=0.2: 3200 +- 200" in row
    rec = [r for r in records if r["task"] == "hopper"][0]
    assert rec["SAC alpha=0.2_mean"] == 3200.0
    series = curve_series([d])
    assert [label.split("(")[1].split(",")[:2] for label, *_ in series] == \
        [["hopper-sac-fast", " alpha=0.1"], ["hopper-sac-fast", " alpha=0.2"]]
    assert series[1][2][-1] == pytest.approx(3200.0)  # mean of that setting's seeds only


def test_learning_speed_areas_steps_to_thresholds_and_refusals(tmp_path, capsys):
    # docs/learning_speed.py: per seed the mean evaluation return and the first evaluated policy's
    # steps at or above each threshold; a seed that never reaches one is counted, not averaged
    import importlib.util

    spec = importlib.util.spec_from_file_location(
        "learning_speed", os.path.join(os.path.dirname(__file__), "..", "docs", "learning_speed.py"))
    learning_speed = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(learning_speed)

    def write(name, curves, config=None):
        folder = tmp_path / name
        folder.mkdir()
        json.dump(config or {"preset": "hopper-sac-gpu", "seeds": len(curves)}, open(folder / "config.json", "w"))
        with open(folder / "metrics.csv", "w") as f:
            f.write("seed,env_steps,eval_return,eval_env_steps,train_return\n")
            for s, curve in enumerate(curves):
                for i, r in enumerate(curve):
                    f.write(f"{s},{(i + 2) * 10_000},{r},{(i + 1) * 10_000},1.0\n")
                f.write(f"{s},{(len(curve) + 2) * 10_000},,,2.0\n")  # a row without an evaluation
        return str(folder)

    a = write("a", [[0, 10, 20, 30], [0, 0, 10, 20], [10, 20, 30, 40]])
    b = write("b", [[0, 30, 30, 30], [10, 30, 40, 40], [0, 0, 0, 5]])
    s = learning_speed.speed(a, [10, 30])
    assert s["area"] == [15.0, 7.5, 25.0]
    assert s["steps"] == {10: [20_000, 30_000, 10_000], 30: [40_000, None, 30_000]}
    md = learning_speed.table(a, b, [10, 30])
    assert md.splitlines()[2] == "| a | 16 +- 7 | 20k +- 8k | 35k +- 5k (1 never) |"
    assert md.splitlines()[3] == "| b | 18 +- 12 | 15k +- 5k (1 never) | 20k +- 0k (1 never) |"
    # the thresholds some seed never reached get no rank test; the areas always do
    assert "area: Welch p = " in md and "steps to 10:" not in md
    assert learning_speed.main(["10,30", a, a]) == 0
    assert "Mann-Whitney p = 1.00 (a against a)" in capsys.readouterr().out
    assert learning_speed.main(["10,x", a, b]) == 2
    assert "THRESHOLDS" in capsys.readouterr().err
    assert learning_speed.main(["10", a, str(tmp_path / "missing")]) == 2
    assert "not a run folder (no config.json)" in capsys.readouterr().err
    empty = write("empty", [[]])
    assert learning_speed.main(["10", a, empty]) == 2
    assert "no evaluation rows" in capsys.readouterr().err
    sweep = write("sweep", [[0, 10]], config={"seeds": 1, "sweep": {"alpha": [0.05, 0.1]}})
    assert learning_speed.main(["10", a, sweep]) == 2
    assert "a sweep" in capsys.readouterr().err
    # a one-seed run (a Brax part) has no variance: no Welch p ("nan"), the rank test still runs
    one = write("one", [[0, 30, 30, 30]])
    md = learning_speed.table(a, one, [10])
    assert "nan" not in md and "Welch's test needs 2 seeds a run, Mann-Whitney p = " in md


def test_kl_figure_draws_the_in_training_kl_where_it_was_computed(tmp_path, capsys):
    # the paper's KL-during-training figure from the kl_to_gaussian column: only the rows that carry
    # it (every analysis_every steps), at their env_steps, mean and std over seeds, not smoothed
    import numpy as np

    from nfsac_jax.plots import curve_series

    root = str(tmp_path)
    nf = fake_run(root, "walker2d-sacnf-gpu", [4000.0, 5000.0], 3_861)
    with open(os.path.join(nf, "metrics.csv"), "w") as f:
        f.write("seed,env_steps,eval_return,kl_to_gaussian\n")
        for i in range(1, 9):
            for s in range(2):
                f.write(f"{s},{i * 10240},{100.0 * i},{'' if i % 2 else 0.01 * i * (1 + s)}\n")
    (label, x, mean, std), = curve_series([nf], window=1, column="kl_to_gaussian")
    assert label.startswith("SAC-NF") and list(x) == [20480, 40960, 61440, 81920]
    np.testing.assert_allclose(mean, [0.03, 0.06, 0.09, 0.12])
    np.testing.assert_allclose(std, [0.01, 0.02, 0.03, 0.04])
    out = str(tmp_path / "fig")
    assert main(["figure", "kl", nf, "--out", out]) == 0
    assert os.path.getsize(os.path.join(out, "kl_to_gaussian.png")) > 5000
    # a run trained with analysis_every 0 has no KL: nothing drawn, and the message says why
    off = fake_run(root, "walker2d-sac-gpu", [4000.0, 4500.0], 70_406)
    with open(os.path.join(off, "metrics.csv"), "w") as f:
        f.write("seed,env_steps,eval_return,kl_to_gaussian\n0,10240,5.0,\n1,10240,6.0,\n")
    capsys.readouterr()
    assert main(["figure", "kl", off, "--out", str(tmp_path / "none")]) == 0
    assert "in-training KL" in capsys.readouterr().err and not os.path.exists(tmp_path / "none" / "kl_to_gaussian.png")


def test_results_core_table_is_what_the_archived_runs_say(tmp_path):
    # docs/core_table.py rebuilds every cell of RESULTS.md's core GPU table from the archived CSVs:
    # the table in the docs must state the same best returns (mean +- std over seeds) cell by cell
    import importlib.util
    import re

    docs = os.path.join(os.path.dirname(__file__), "..", "docs")
    spec = importlib.util.spec_from_file_location("core_table", os.path.join(docs, "core_table.py"))
    core_table = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(core_table)
    assert core_table.main([str(tmp_path / "x")]) == 0
    assert core_table.main([str(tmp_path / "x")]) == 2  # an existing OUT is refused, not overwritten
    number = lambda cell: re.match(r"(\d+)(?: \+- (\d+))?", cell.replace("*", "").replace(",", "")).groups()  # noqa: E731

    def markdown_table(lines, header=None):
        """The rows of the Markdown table in `lines` (its first, or the first whose header line starts
        with `header`): first cell -> the other cells."""
        head = next(i for i, line in enumerate(lines) if line.startswith(header or "|"))
        rows = {}
        for line in lines[head + 2:]:
            if not line.startswith("|"):
                break
            cells = [c.strip() for c in line.strip("|").split("|")]
            rows[cells[0]] = cells[1:]
        return rows

    def built_table(name):
        return markdown_table((tmp_path / "x" / f"table_{name}.md").read_text().splitlines())

    lines = open(os.path.join(docs, "RESULTS.md")).read().splitlines()
    results_table = lambda header: markdown_table(lines, header)  # noqa: E731

    def assert_stated(stated, built):
        """Each cell the docs state is the rebuilt one: a cell not run as "- (...)", else the same
        mean +- std, marked (unfinished, ...) exactly where the rebuilt one is."""
        assert set(stated) == set(built), (set(stated), set(built))
        for task, cells in stated.items():
            assert len(cells) == len(built[task]), (task, cells, built[task])
            for stated_cell, built_cell in zip(cells, built[task]):
                if built_cell == "-":
                    assert stated_cell.startswith("- "), (task, stated_cell)
                else:
                    assert number(stated_cell) == number(built_cell), (task, stated_cell, built_cell)
                    assert stated_cell.endswith(")") == built_cell.endswith(")"), (task, stated_cell, built_cell)

    built = {task: (c[0], c[1], c[3]) for task, c in built_table("mujoco").items()}  # SAC, SAC-NF, Brax SAC

    stated = {task: cells[:3] for task, cells in results_table("| task | ours SAC | ours SAC-NF").items()}
    assert set(stated) == {"hopper", "walker2d", "halfcheetah", "ant"}
    for task, cells in stated.items():
        assert [number(c) for c in cells] == [number(c) for c in built[task]], (task, cells, built[task])
    # humanoid's SAC cell is its full rerun (the first run, stopped at 993k, stays archived as a partial
    # CSV) and SAC-NF's full run: both final
    assert core_table.CELLS["humanoid-sac-gpu"] == ["gpu-2026-12-25e/humanoid-sac-gpu.csv"]
    assert all(re.fullmatch(r"\d+ \+- \d+", cell) for cell in built["humanoid"][:2]), built["humanoid"]
    # a run stopped early (archived as {preset}.partial-{N}k.csv) is rebuilt unfinished, never final:
    # the first humanoid SAC run, alone in a table of its own
    partial = core_table._rebuild_runs().rebuild(str(tmp_path / "partial"),
                                                 os.path.join(docs, "gpu-2026-12-24g/humanoid-sac-gpu.partial-993k.csv"))
    assert not os.path.exists(os.path.join(partial, "summary.json"))
    row = next(line for line in build("mujoco", [str(tmp_path / "partial")], "gpu")[0].splitlines()
               if line.startswith("| humanoid |"))
    assert row.startswith("| humanoid | 5382 +- 158 (unfinished: 993k steps, evaluated to 922k) | - |"), row
    assert re.fullmatch(r"\d+ \+- \d+", built["humanoid_rllab"][1]), built["humanoid_rllab"]  # 3M steps: final
    # the rest of the paper's humanoid rows: the docs' table states what the archived runs say, a cell
    # not run as "-", an unfinished one with the same steps
    rest = {task: cells[1:3] for task, cells in results_table("| task | steps | ours SAC | ours SAC-NF | paper").items()}
    assert set(rest) == {"humanoid", "humanoid_rllab"}
    assert_stated(rest, {task: built[task][:2] for task in rest})
    # the sparse table (table_sparse.md: SAC, SAC-NF, TD3) says what the archived sparse runs say
    sparse = {task: c[:3] for task, c in built_table("sparse").items()}
    stated = {task: cells[1:4] for task, cells in results_table("| task | steps | ours SAC | ours SAC-NF | ours TD3").items()}
    assert set(stated) == {"sparse_halfcheetah", "sparse_humanoid"}
    assert_stated(stated, sparse)
    assert "-" not in sparse["sparse_humanoid"], sparse["sparse_humanoid"]  # SAC, SAC-NF, TD3 all run
    # the shape table (table_shape.md, from the archived analysis.json of each SAC-NF run and its SAC
    # control) stands in the docs line for line, every cell analysed
    shape = (tmp_path / "x" / "table_shape.md").read_text().splitlines()[:8]
    assert len(shape) == 8 and not any("- (" in line for line in shape), shape
    start = lines.index(shape[0])
    assert lines[start:start + 8] == shape
    # the KL of runs logged before its bias correction is rebuilt corrected (d c(n) added), the later
    # runs' as logged: the Gaussian controls then read 0 in expectation, as the corrected estimator does
    import csv

    import numpy as np

    from nfsac_jax.analysis import log_std_bias

    def kl_column(path):
        with open(path) as f:
            return np.array([float(r["kl_to_gaussian"]) for r in csv.DictReader(f) if r["kl_to_gaussian"]])

    table = tmp_path / "x" / "table"
    for cell, d in (("ant-sac-gpu", 8), ("humanoid-sacnf-gpu", 17)):
        archived = kl_column(os.path.join(docs, core_table.CELLS[cell][0]))
        np.testing.assert_allclose(kl_column(table / cell / "metrics.csv"), archived + d * log_std_bias(500), rtol=1e-6)
    assert abs(kl_column(table / "ant-sac-gpu" / "metrics.csv").mean()) < 2e-3  # a Gaussian policy: ~0
    for cell in ("humanoid_rllab-sacnf-gpu", "humanoid-sac-gpu"):  # trained with the correction
        assert cell not in core_table.KL_BEFORE_BIAS_FIX
        np.testing.assert_array_equal(kl_column(table / cell / "metrics.csv"),
                                      kl_column(os.path.join(docs, core_table.CELLS[cell][0])))
    assert abs(kl_column(table / "humanoid-sac-gpu" / "metrics.csv").mean()) < 2e-3  # a Gaussian policy: ~0
