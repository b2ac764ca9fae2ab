"""Policy-shape analysis on our own policies: parameter counts, KL of Gaussian vs flow policies,
the in-training KL metric and `nfsac analyse`."""
import csv
import json
import os

import jax
import jax.numpy as jnp
import numpy as np

from nfsac_jax import analysis
from nfsac_jax.cli import main
from nfsac_jax.policy import Policy


def test_policy_param_counts_by_hand():
    gauss = Policy(2, (16, 16), "conditional", ()).init(jax.random.PRNGKey(0), 2)
    # 2->16 (32+16) + 16->16 (256+16) + mu 16->2 (32+2) + log_std 16->2 (32+2)
    assert analysis.count_params(gauss) == 48 + 272 + 34 + 34
    nf = Policy(3, (8,), "average", ("radial",) * 4).init(jax.random.PRNGKey(0), 5)
    # 5->8 (40+8) + mu 8->3 (24+3) + free log_std (3) + 4 radial flows x (z0 3 + alpha + beta)
    assert analysis.count_params(nf) == 48 + 27 + 3 + 4 * 5


def test_per_config_param_count_and_paper_hopper_ratio():
    from nfsac_jax.config import resolve

    # hopper: obs 11, action 3. Paper: SAC 70,406 vs SAC-NF 3,861 policy parameters (ratio 0.055).
    sac = analysis.policy_param_count(resolve("hopper-sac-paper"), 11, 3)
    nf = analysis.policy_param_count(resolve("hopper-sacnf-paper"), 11, 3)
    # SAC: 11->256 (3072) + 256->256 (65792) + mu (771) + log_std (771)
    assert sac == 3072 + 65792 + 771 + 771
    # SAC-NF: 11->256 (3072) + mu (771) + average log_std (3) + 5 radial x (3 + 2)
    assert nf == 3072 + 771 + 3 + 25
    assert 0.05 < nf / sac < 0.06


def _kl(policy, params, n_states=64, n=2000):
    obs = jax.random.normal(jax.random.PRNGKey(1), (n_states, 2))
    a, lp = policy.sample_n(params, obs, jax.random.PRNGKey(2), n, squash=False)
    return float(analysis.mean_kl_to_standard_normal(a, lp))


def test_kl_zero_for_gaussian_positive_for_radial_flows():
    gauss = Policy(2, (16,), "conditional", ())
    assert abs(_kl(gauss, gauss.init(jax.random.PRNGKey(0), 2))) < 0.02
    radial = Policy(2, (16,), "average", ("radial",) * 3)
    params = radial.init(jax.random.PRNGKey(0), 2)
    assert abs(_kl(radial, params)) < 0.02  # near-identity flows at init: still ~Gaussian
    # non-trivial flows: strong expansions around offset centres make the policy non-Gaussian
    params["phi"] = [dict(p, z0=jnp.array([0.3 * i, -0.2]), alpha_raw=jnp.array(-3.0), beta_raw=jnp.array(4.0))
                     for i, p in enumerate(params["phi"])]
    assert _kl(radial, params) > 0.1


def test_kl_of_a_gaussian_policy_is_zero_at_the_training_sample_size():
    # the in-training KL's sizes (500 samples per state) on an 8-dimensional Gaussian policy: before
    # the estimator added back its finite-sample bias this read -8 c(500) = -0.016 (ant SAC's column)
    gauss = Policy(8, (16,), "conditional", ())
    kl = _kl(gauss, gauss.init(jax.random.PRNGKey(0), 2), n_states=200, n=500)
    assert abs(kl) < 0.003, kl


def test_analysis_samples_below_two_are_refused():
    import dataclasses

    import pytest

    from nfsac_jax.config import ConfigError, resolve, validate

    with pytest.raises(ConfigError, match="analysis_samples: must be an integer >= 2, got 1"):
        validate(dataclasses.replace(resolve("four_goals-sacnf"), analysis_samples=1))


TINY = ["train", "--preset", "four_goals-sacnf", "--steps", "200", "--eval-every", "100", "--seeds", "2",
        "--batch-size", "16", "--buffer-size", "200", "--start-steps", "20", "--critic-hidden", "8",
        "--eval-episodes", "1", "--analysis-every", "200", "--analysis-states", "20", "--analysis-samples", "50",
        "--quiet"]


def test_training_kl_metric_and_analyse_command(tmp_path, capsys):
    out = str(tmp_path / "run")
    assert main(TINY + ["--out", out]) == 0
    rows = list(csv.DictReader(open(os.path.join(out, "metrics.csv"))))
    kl = {int(r["env_steps"]): r["kl_to_gaussian"] for r in rows}
    assert kl[100] == "" and np.isfinite(float(kl[200]))  # only where a multiple of analysis_every is crossed
    capsys.readouterr()
    assert main(["analyse", out, "--gap-states", "6", "--gap-actions", "40", "--kl-states", "10",
                 "--kl-samples", "40"]) == 0
    result = json.load(open(os.path.join(out, "analysis.json")))
    for key in ("gap_diff_k1_k2", "gap_diff_k1_k10", "skewness", "excess_kurtosis", "kl_to_standard_normal"):
        assert np.isfinite(result["mean"][key]), key
    assert len(result["per_seed"]) == 2
    assert result["policy_params"] < result["gaussian_sac_policy_params"]
    assert os.path.getsize(os.path.join(out, "analysis.png")) > 1000
    assert main(["analyse", str(tmp_path / "nope")]) == 2
    capsys.readouterr()
    assert main(["analyse", out, "--seeds", "0,2"]) == 2  # the run has seeds 0 and 1
    assert capsys.readouterr().err.strip() == "nfsac: error: seeds: 2 is not a seed of this run; allowed: 0 to 1"
    import shutil

    edited = str(tmp_path / "edited")
    shutil.copytree(out, edited)
    cfg = json.load(open(os.path.join(edited, "config.json")))
    json.dump(dict(cfg, policy_params=3871), open(os.path.join(edited, "config.json"), "w"))
    assert main(["analyse", edited]) == 2  # a one-line error, not a traceback
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "not a run config (policy_params: unknown config field" in err


def test_td3_runs_have_no_shape_kl_entropy_or_alpha_and_analyse_refuses_them(tmp_path, capsys):
    # TD3 acts with its deterministic action and never trains its Gaussian head: the in-training
    # KL is not computed (the column stays empty where a SAC run has a value), its entropy and alpha
    # cells stay empty too, and `nfsac analyse` refuses the run with one line, writing nothing
    out = str(tmp_path / "td3")
    argv = [a for a in TINY if a != "--quiet"]
    argv[argv.index("four_goals-sacnf")] = "four_goals-sac"
    assert main(argv + ["--algo", "td3", "--alpha", "0", "--quiet", "--out", out]) == 0
    rows = list(csv.DictReader(open(os.path.join(out, "metrics.csv"))))
    assert {int(r["env_steps"]) for r in rows} == {100, 200} and all(r["kl_to_gaussian"] == "" for r in rows)
    assert all(np.isfinite(float(r["q_loss"])) for r in rows)
    # nor an entropy or a temperature: empty, not the 0.0 placeholders the program returns
    assert all(r["alpha"] == "" and r["entropy"] == "" for r in rows)
    capsys.readouterr()
    assert main(["analyse", out]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["nfsac: error: algo: the shape analysis measures a stochastic policy; allowed: sac, this run has td3"]
    assert not os.path.exists(os.path.join(out, "analysis.json"))
