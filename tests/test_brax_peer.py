"""Brax's own SAC trainer as a learning peer (nfsac_jax.peers.brax_sac): its evaluations land in a run
folder of ours that `nfsac table mujoco` reads as the "Brax SAC" column.

The trainer is Brax's real `sac.train`. On this CPU it takes minutes to compile on an MJX task, so the
training test runs it on Brax's tiny `fast` environment (same code path, other physics); the MJX
tasks are trained by it on the GPU (docs/RESULTS.md). The settings test reads our real presets.
"""
import json
import os

import pytest

from nfsac_jax.cli import main
from nfsac_jax.peers import brax_sac
from nfsac_jax.tables import build


def test_settings_follow_our_sac_preset_and_refuse_bad_input():
    cfg = brax_sac.settings("hopper", "gpu", 3, None)
    assert cfg["preset"] == "hopper-brax_sac-gpu" and cfg["trainer"] == "brax"
    assert (cfg["num_envs"], cfg["updates_per_iter"], cfg["batch_size"]) == (64, 64, 256)
    assert (cfg["start_steps"], cfg["steps"], cfg["eval_every"], cfg["eval_episodes"]) == (10_240, 1_003_520, 10_240, 10)
    assert cfg["num_evals"] == 1_003_520 // 10_240 + 1
    assert (cfg["lr"], cfg["gamma"], cfg["tau"], cfg["buffer_size"]) == (3e-4, 0.99, 0.005, 1_000_000)
    assert any("target entropy" in d for d in cfg["differences"])
    with pytest.raises(ValueError, match="task: got 'pitfall'; allowed: ant"):
        brax_sac.settings("pitfall", "gpu", 3, None)
    with pytest.raises(ValueError, match="protocol: got 'slow'; allowed: fast, gpu, paper"):
        brax_sac.settings("hopper", "slow", 3, None)
    with pytest.raises(ValueError, match="seeds: must be an integer >= 1"):
        brax_sac.settings("hopper", "gpu", 0, None)
    with pytest.raises(ValueError, match="steps: must be an integer >= "):
        brax_sac.settings("hopper", "gpu", 1, 100)


def test_cli_bad_input_exits_2_and_touches_nothing(tmp_path, capsys):
    keep = tmp_path / "old"
    keep.mkdir()
    (keep / "metrics.csv").write_text("precious")
    assert main(["brax-sac", "--task", "hopper", "--out", str(keep)]) == 2
    assert "out:" in capsys.readouterr().err
    assert (keep / "metrics.csv").read_text() == "precious"
    assert main(["brax-sac", "--task", "nope", "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err
    assert "task: got 'nope'" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "x").exists()

    # a run folder from before eval_mode (evaluated inline) resumes only as inline
    old = tmp_path / "inline"
    old.mkdir()
    saved = brax_sac.settings("hopper", "gpu", 3, None)
    del saved["eval_mode"]
    (old / "config.json").write_text(json.dumps(saved))
    assert main(["brax-sac", "--task", "hopper", "--resume", "--out", str(old)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "eval_mode: the run in" in err[0] and "pass --eval-mode inline" in err[0], err
    assert sorted(os.listdir(old)) == ["config.json"] and json.loads((old / "config.json").read_text()) == saved
    assert main(["brax-sac", "--task", "hopper", "--eval-mode", "later", "--out", str(tmp_path / "y")]) == 2
    assert "eval_mode: got 'later'; allowed: after, inline" in capsys.readouterr().err


def _tiny(seeds):
    import brax.envs

    cfg = brax_sac.settings("hopper", "gpu", seeds, None)
    cfg.update(num_envs=4, updates_per_iter=2, batch_size=16, start_steps=16, steps=16 + 4 * 4 * 2,
               eval_every=16, eval_episodes=2, num_evals=3, buffer_size=1000, episode_length=20)
    return cfg, brax.envs.get_environment("fast")


@pytest.mark.slow  # three compiles of Brax's trainer (~70 s on the 2-core CPU)
def test_brax_sac_trains_into_a_run_folder_that_the_table_reads(tmp_path):
    cfg, env = _tiny(seeds=2)
    out = str(tmp_path / "mujoco" / "hopper-brax_sac-gpu")
    summary = brax_sac.run(cfg, out, progress=False, environment=env)
    for name in ("config.json", "metrics.csv", "summary.json"):
        assert os.path.isfile(os.path.join(out, name))
    from nfsac_jax.plots import read_metrics

    rows = read_metrics(out)
    assert sorted(rows) == [0, 1]
    for seed_rows in rows.values():
        steps = [int(r["env_steps"]) for r in seed_rows]
        assert len(steps) == cfg["num_evals"] and steps[0] == 0 and steps[-1] >= cfg["steps"]
        assert all(r["eval_env_steps"] == r["env_steps"] for r in seed_rows)
    per_seed = summary["per_seed_max_eval_return"]
    assert per_seed == [max(r["eval_return"] for r in rows[s]) for s in (0, 1)]
    assert all(r["eval_return"] == r["eval_return"] for v in rows.values() for r in v)  # no NaN
    md, _, records = build("mujoco", [str(tmp_path)], "gpu")
    assert "Brax SAC" in md.splitlines()[0]
    hopper = next(r for r in records if r["task"] == "hopper")
    assert hopper["Brax SAC_mean"] == pytest.approx(summary["max_eval_return_mean"]) and hopper["Brax SAC_finished"]

    # resume keeps the finished seeds (nothing retrained: their rows, wall times included, unchanged)
    before = open(os.path.join(out, "metrics.csv")).read()
    brax_sac.run(cfg, out, resume=True, progress=False, environment=env)
    assert open(os.path.join(out, "metrics.csv")).read() == before
    with pytest.raises(ValueError, match="not empty"):
        brax_sac.run(cfg, out, progress=False, environment=env)
    with pytest.raises(ValueError, match="eval_mode: the run in .* has 'after', this call 'inline'"):
        brax_sac.run(dict(cfg, eval_mode="inline"), out, resume=True, progress=False, environment=env)
    assert open(os.path.join(out, "metrics.csv")).read() == before

    # eval_mode after (the default) is Brax's in-loop evaluation moved after training: the same rows
    assert cfg["eval_mode"] == "after"
    inline = brax_sac.train_seed(dict(cfg, eval_mode="inline"), 0, environment=env)
    for a, b in zip(rows[0], inline, strict=True):
        for k in ("env_steps", "eval_return", "eval_return_std", "q_loss", "pi_loss", "alpha"):
            if b[k] == "":  # no training metrics yet (the evaluation at step 0): read back as NaN
                assert a[k] != a[k], (k, a, b)
            else:
                assert a[k] == pytest.approx(b[k], rel=1e-6), (k, a, b)

    # a part trained in another process (Brax seed 2, evaluated inline) merges with the 2-seed run
    part, _ = _tiny(seeds=1)
    part.update(first_seed=2, eval_mode="inline")
    other = str(tmp_path / "part2")
    brax_sac.run(part, other, progress=False, environment=env)
    merged = str(tmp_path / "merged")
    s = brax_sac.merge(merged, [out, other])
    cfg_merged = json.load(open(os.path.join(merged, "config.json")))
    assert cfg_merged["seeds"] == 3 and cfg_merged["brax_seeds"] == [0, 1, 2]
    assert cfg_merged["eval_modes"] == ["after", "after", "inline"] and "eval_mode" not in cfg_merged
    assert sorted(read_metrics(merged)) == [0, 1, 2]
    single = json.load(open(os.path.join(other, "summary.json")))["per_seed_max_eval_return"]
    assert s["per_seed_max_eval_return"] == pytest.approx(per_seed + single)
    with pytest.raises(ValueError, match="seeds repeat"):
        brax_sac.merge(str(tmp_path / "again"), [out, out])


def _evaluations(evaluator, params):
    return [evaluator.run_evaluation(p, {"training/alpha": 1.0}) for p in params]


@pytest.mark.mjx  # Brax's evaluator unrolled on the real MJX hopper (two compiles, ~1 min on the CPU)
def test_deferred_evaluation_is_brax_evaluators_on_mjx_hopper():
    """eval_mode `after` evaluates each recorded policy with the key Brax's own evaluator draws for
    it, through Brax's own unroll: the returns equal Brax's in-loop evaluations, on the real physics."""
    import functools

    import jax
    from brax import envs as brax_envs
    from brax.training import acting
    from brax.training.acme import running_statistics, specs
    from brax.training.agents.sac import networks as sac_networks

    import envs

    brax_sac.patch_jax()
    env = brax_sac.brax_env("hopper")
    # the sizes from our task's shape cache: Brax's env.observation_size steps an eager reset (~27 s
    # on the CPU)
    task = envs.make_task("hopper")
    obs_size, act_size = task.observation_size, task.action_size
    eval_env = brax_envs.training.wrap(env, episode_length=40, action_repeat=1)
    nets = sac_networks.make_sac_networks(obs_size, act_size)
    policy_fn = functools.partial(sac_networks.make_inference_fn(nets), deterministic=True)
    norm = running_statistics.init_state(specs.Array((obs_size,), jax.numpy.float32))
    params = [(norm, nets.policy_network.init(k)) for k in jax.random.split(jax.random.PRNGKey(3), 4)]
    args = (eval_env, policy_fn, 2, 40, 1, jax.random.PRNGKey(7))

    inline = _evaluations(acting.Evaluator(*args), params)  # Brax's evaluator: one compile, 4 runs
    deferred = brax_sac.DeferredEvaluator(*args)
    assert _evaluations(deferred, params[:3]) == [{"training/alpha": 1.0}] * 3  # nothing run yet
    after = deferred.evaluate()  # all 3 in one call (as `nfsac brax-sac` does)
    for name in ("eval/episode_reward", "eval/episode_reward_std", "eval/avg_episode_length"):
        assert [a[name] for a in after] == pytest.approx([b[name] for b in inline[:3]], rel=1e-5, abs=1e-4), name
    returns = [b["eval/episode_reward"] for b in inline]
    assert len(set(returns)) == 4 and all(r > 0 for r in returns)  # four policies, four returns
    # in chunks of 3, the last padded to the same compiled shape (the program above, from JAX's
    # cache): the same
    again = brax_sac.DeferredEvaluator(*args)
    _evaluations(again, params)
    assert [a["eval/episode_reward"] for a in again.evaluate(chunk=3)] == pytest.approx(returns, rel=1e-5)
