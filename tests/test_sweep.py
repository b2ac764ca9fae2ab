"""Hyperparameter sweeps in one program (nfsac_jax/sweep.py): traced hyperparameters are bitwise the
constant program, every point of a sweep is the plain run with that value, the run folder groups by
setting, resume continues the whole sweep, bad sweeps are refused before compiling, the NaN guard
names the setting."""
import csv
import functools
import json
import os

import jax
import numpy as np
import pytest

from nfsac_jax import sweep
from nfsac_jax.cli import main
from nfsac_jax.config import ConfigError, resolve, validate
from nfsac_jax.runner import NonFiniteError, run
from nfsac_jax.trainer import make_train, seed_keys

from _helpers import DEFAULT_COMPILE, assert_refused

# XLA's default optimisation (the session compiles with the fast options: tests/conftest.py)
_default_jit = functools.partial(jax.jit, compiler_options=DEFAULT_COMPILE)

TINY = dict(steps=200, eval_every=100, seeds=2, batch_size=16, buffer_size=300, start_steps=20, flows=1,
            hidden=(8,), critic_hidden=(8,), eval_episodes=1, analysis_every=0)
ALPHAS = (0.02, 0.1)


def tiny(**kw):
    return resolve("four_goals-sacnf", **{**TINY, **kw})


def stacked(hp, n):
    return jax.tree_util.tree_map(lambda x: np.broadcast_to(x, (n,)), hp)


@pytest.fixture(scope="module")
def pure():
    """Metrics of: the constant program (alpha 0.02, 2 seeds), the traced program at alpha 0.02 and
    0.1 (one compile; 4 seeds, of which the first 2 are the plain run's: seed i does not depend on the
    number of seeds), and the 2-point alpha sweep (2 settings x 2 seeds: 4 agents in one program).
    The session compiles with XLA's fast-compile options (tests/conftest.py). Traced and swept both
    vmap 4 agents (the sweep lowers to the traced program's HLO, hyperparameters being leaves), so
    the comparison is bit for bit and tests what the sweep adds: each agent's key and values, and no
    agent reading another's. Last, the traced program at XLA's default optimisation at 2 agents and
    at 4, for the batch-size check."""
    cfg = tiny(alpha=ALPHAS[0])
    train = make_train(cfg)
    program = jax.jit(jax.vmap(train))  # without hparams the constant program, with them the traced one
    _, const = program(seed_keys(cfg))
    keys4 = seed_keys(tiny(seeds=4))
    plain = [program(keys4, stacked(train.program.hparams(tiny(alpha=a)), 4))[1] for a in ALPHAS]
    scfg = tiny(sweep={"alpha": list(ALPHAS)})
    strain = make_train(scfg)
    _, swept = jax.jit(jax.vmap(strain))(sweep.agent_keys(scfg), sweep.agent_hparams(strain.program))
    plain = [jax.tree_util.tree_map(lambda x: x[:cfg.seeds], p) for p in plain]  # seeds 0 and 1
    # the traced program at default optimisation, 2 agents and 4 (the batch-size check below)
    hp = train.program.hparams(cfg)
    default = _default_jit(jax.vmap(train))
    batch2 = default(seed_keys(cfg), stacked(hp, cfg.seeds))[1]
    batch4 = default(keys4, stacked(hp, 4))[1]
    batch4 = jax.tree_util.tree_map(lambda x: x[:cfg.seeds], batch4)
    return jax.device_get((const, plain, swept, (batch2, batch4)))


def test_traced_hyperparameters_match_the_constant_program(pure):
    # The same training: XLA fuses a program with constant hyperparameters differently from one with
    # traced ones, which moves a reduction's rounding (seen: the entropy metric, 3e-6 relative after
    # 2 segments, while the losses and returns stayed equal); 1e-5 relative bounds it here.
    const, plain, _, _ = pure
    assert set(const) == set(plain[0])
    for name in const:
        np.testing.assert_allclose(const[name], plain[0][name], rtol=1e-5, atol=1e-6, err_msg=name)
    assert np.all(plain[0]["nonfinite"] == -1)


def test_two_agents_train_as_the_first_two_of_four(pure):
    # default optimisation: the training bit for bit at either batch size; the evaluation returns
    # (a sum of rewards over an episode) within 4 ulp: XLA's CPU loops take vector or scalar paths
    # by batch size, which moved a return's last bit (1 ulp in 1 of 4, 2026-12-17)
    batch2, batch4 = pure[3]
    for name in batch2:
        if name.startswith("eval_return"):
            np.testing.assert_array_max_ulp(batch2[name], batch4[name], maxulp=4)
        else:
            np.testing.assert_array_equal(batch2[name], batch4[name], err_msg=name)


def test_each_sweep_point_is_the_plain_run_with_that_value(pure):
    _, plain, swept, _ = pure
    for i, _ in enumerate(ALPHAS):
        for name in plain[i]:  # exact: the same agents, the other setting's agents beside them
            np.testing.assert_array_equal(swept[name][2 * i:2 * i + 2], plain[i][name], err_msg=name)
    # the settings really differ, and each used its own alpha
    assert not np.array_equal(swept["q_loss"][:2], swept["q_loss"][2:])
    np.testing.assert_allclose(swept["alpha"][:, -1], np.repeat(np.float32(ALPHAS), 2))


def test_lr_alpha_zero_holds_the_autotuned_temperature():
    # the fixed-temperature control of an autotune sweep: lr_alpha 0 leaves log_alpha where it
    # started (Adam's step times 0), while the learned setting beside it moves
    scfg = tiny(alpha=0.05, autotune=True, sweep={"lr_alpha": [0.0, 0.03]})
    strain = make_train(scfg)
    _, m = jax.device_get(jax.jit(jax.vmap(strain))(sweep.agent_keys(scfg), sweep.agent_hparams(strain.program)))
    held, learned = m["alpha"][:2], m["alpha"][2:]
    assert np.all(held == held[:, :1])  # not a bit moved over the run
    np.testing.assert_allclose(held, 0.05, rtol=1e-6)  # exp(log(0.05)): a few ulp from 0.05
    assert np.all(np.abs(learned[:, -1] / 0.05 - 1) > 0.01), learned
    assert np.all(m["nonfinite"] == -1)
    with pytest.raises(ConfigError, match="lr_alpha: must be a finite number >= 0"):
        validate(tiny(autotune=True, lr_alpha=-1e-4))
    with pytest.raises(ConfigError, match="lr_q: must be a finite number > 0"):
        validate(tiny(lr_q=0.0))  # only the temperature's rate may be 0


def _rows(out):
    with open(os.path.join(out, "metrics.csv")) as f:
        return list(csv.DictReader(f))


def test_sweep_run_folder_resume_tables_curves(pure, tmp_path):
    from nfsac_jax.plots import curve_series
    from nfsac_jax.tables import _cell, summary_from_metrics

    _, _, swept, _ = pure
    grid = {"alpha": list(ALPHAS)}
    full = str(tmp_path / "full")
    run(tiny(out=full, sweep=grid), progress=False)
    out = str(tmp_path / "sweep")
    run(tiny(steps=100, out=out, sweep=grid), progress=False)
    result = run(tiny(out=out, sweep=grid), resume=True, progress=False)  # 100 -> 200
    rows = _rows(out)
    strip = lambda rs: [{k: v for k, v in r.items() if k != "wall_s"} for r in rs]  # noqa: E731
    assert strip(rows) == strip(_rows(full))  # the resumed sweep is the uninterrupted one, bit for bit
    assert list(rows[0])[:2] == ["sweep_alpha", "seed"]
    assert len(rows) == 2 * len(ALPHAS) * TINY["seeds"]  # one row per (setting, seed) per evaluation
    for seg in range(2):  # the runner's rows are the pure sweep's metrics, agent by agent
        for a in range(4):
            r = rows[seg * 4 + a]
            assert float(r["sweep_alpha"]) == ALPHAS[a // 2] and int(r["seed"]) == a % 2
            for name in ("eval_return", "q_loss", "pi_loss", "entropy", "alpha"):
                # segment by segment vs one scan over segments: as test_train's runner-vs-pure check
                np.testing.assert_allclose(float(r[name]), swept[name][a, seg], rtol=1e-5, atol=1e-6,
                                           err_msg=f"{seg} {a} {name}")
    summary = json.load(open(os.path.join(out, "summary.json")))
    assert "max_eval_return_mean" not in summary  # no mean over settings
    # the toy measures per setting, one entry per seed (none at the top level)
    assert "goals_reached_per_seed" not in summary
    assert all(len(s["goals_reached_per_seed"]) == TINY["seeds"] for s in summary["settings"])
    from nfsac_jax.tables import build_toy  # nfsac table toy: one row per setting

    _, _, records = build_toy([out])
    assert sorted(r["alpha"] for r in records) == sorted(ALPHAS)
    assert all(len(r["goals_reached_per_seed"].split()) == TINY["seeds"] for r in records)
    assert [s["hparams"] for s in summary["settings"]] == [{"alpha": a} for a in ALPHAS]
    for i, s in enumerate(summary["settings"]):
        expect = swept["eval_return"][2 * i:2 * i + 2].max(axis=1)
        np.testing.assert_allclose(s["per_seed_max_eval_return"], expect, rtol=1e-5, atol=1e-6)
    # tables read the same per-setting summary from metrics.csv; a table cell lists each setting
    from_csv, _ = summary_from_metrics(out)
    assert [s["per_seed_max_eval_return"] for s in from_csv["settings"]] == \
        [s["per_seed_max_eval_return"] for s in summary["settings"]]
    assert _cell(summary).count("<br>") == 1 and "alpha=0.02:" in _cell(summary)
    labels = [label for label, *_ in curve_series([out])]
    assert len(labels) == 2 and "alpha=0.02" in labels[0] and "alpha=0.1" in labels[1]
    # the policy of (setting 1, seed 0) is agent 2 of the state
    import nfsac_jax

    agent = nfsac_jax.load(out, seed=0, setting=1)
    want = jax.tree_util.tree_map(lambda x: np.asarray(x[2]), result.state.params["policy"])
    jax.tree_util.tree_map(np.testing.assert_array_equal, want, agent.params)
    with pytest.raises(ValueError, match="setting"):
        nfsac_jax.load(out, seed=0, setting=2)
    # resuming with another grid is refused, naming the field
    with pytest.raises(ConfigError, match="sweep"):
        run(tiny(out=out, sweep={"alpha": [0.02, 0.2]}), resume=True, progress=False)


@pytest.mark.parametrize("flags, expect", [
    (["--sweep", "alpha=-1"], "sweep alpha: must be a finite number >= 0"),
    (["--sweep", "tau=0.5,2"], "sweep tau: must be in (0, 1]"),
    (["--sweep", "policy=1,2"], "sweep policy: got '1'; allowed: gaussian, radial, planar, iaf"),
    (["--sweep", "episode_length=10"], "cannot sweep 'episode_length'; allowed: in one program: alpha, lr,"),
    (["--sweep", "alpha"], "sweep: expected FIELD=V1,V2"),
    (["--sweep", "alpha=0.1,x"], "sweep: alpha: 'x' is not a number"),
    (["--sweep", "alpha=0.1,0.1"], "appears twice"),
    (["--sweep", "alpha=0.1", "--sweep", "alpha=0.2"], "swept twice"),
    (["--devices", "2"], "devices: must be between 1 and the 1 device(s)"),
    (["--devices", "0"], "devices: must be an integer >= 1"),
])
def test_bad_sweep_one_line_exit_2_before_compiling(flags, expect, tmp_path, capsys):
    out = tmp_path / "never"
    argv = ["train", "--preset", "four_goals-sac", "--steps", "100", "--eval-every", "100", "--seeds", "1",
            "--quiet", "--out", str(out), *flags]
    assert_refused(main, argv, capsys, expect, out)


def test_sweep_config_round_trips_and_names_points():
    cfg = validate(tiny(sweep={"alpha": [0.02, 0.05], "lr_phi": [1e-4]}))
    assert cfg.sweep == (("alpha", (0.02, 0.05)), ("lr_phi", (1e-4,)))
    assert sweep.num_agents(cfg) == 4
    assert type(cfg).from_dict(json.loads(json.dumps(cfg.to_dict()))) == cfg
    assert sweep.points(cfg) == [{"alpha": 0.02, "lr_phi": 1e-4}, {"alpha": 0.05, "lr_phi": 1e-4}]
    # `lr` sets the groups left unset, as --lr does
    p = sweep.point_config(tiny(lr_q=1e-3, sweep={"lr": [1e-2]}), {"lr": 1e-2})
    assert (p.lr_of("phi"), p.lr_of("q")) == (1e-2, 1e-3)


def test_nonfinite_is_reported_with_seed_setting_and_step(tmp_path):
    # setting lr=1e12 blows up once updates start; the error names it (not the finite setting)
    with pytest.raises(NonFiniteError) as err:
        run(tiny(steps=100, seeds=1, sweep={"lr": [3e-4, 1e12]}), progress=False)
    text = str(err.value)
    assert "(lr=1e+12)" in text and "seed 0" in text and "environment step" in text
    assert err.value.setting == "lr=1e+12"


def test_bench_sweep_times_the_programs_asked_for_against_the_first(capsys):
    from nfsac_jax.bench import main as bench

    argv = ["sweep", "--agents", "2", "--alphas", "0.02,0.1", "--eval-every", "100", "--segments", "1",
            "--rounds", "1"]
    assert bench(argv + ["--programs", "sweep,seeds"]) == 0
    out = json.loads(capsys.readouterr().out)
    # the programs run in their fixed order, the first named is the reference of the ratios
    assert out["reference"] == "seeds" and list(out["rows"]) == ["seeds", "sweep"]
    assert out["rows"]["seeds"]["vs_seeds"] == 1.0
    sw = out["rows"]["sweep"]
    assert sw["s_per_segment"] > 0 and sw["vs_seeds"] == sw["s_per_segment"] / out["rows"]["seeds"]["s_per_segment"]
    assert sw["s_per_agent_segment"] == sw["s_per_segment"] / 2
    assert_refused(bench, argv + ["--programs", "seeds,bogus"], capsys,
                   "programs: got 'seeds,bogus'; allowed: a comma list of seeds_const, seeds, sweep")
