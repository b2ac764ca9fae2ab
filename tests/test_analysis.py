"""Tests of nfsac_jax.analysis on distributions with known answers."""

import json
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.scipy.special import logsumexp
from scipy import special, stats

from nfsac_jax import analysis as A

KS = tuple(range(1, 7))
CORNERS = np.array([[3.0, 3.0], [3.0, -3.0], [-3.0, 3.0], [-3.0, -3.0]], np.float32)


def _blob(rng, n=200):
    return rng.normal(size=(n, 2)).astype(np.float32)


def _clusters(rng, centres, n=200, sd=0.2):
    lab = rng.integers(0, len(centres), n)
    return (centres[lab] + sd * rng.normal(size=(n, centres.shape[1]))).astype(np.float32)


# ------------------------------------------------------------------------------------------------
# count_params
# ------------------------------------------------------------------------------------------------
def test_count_params_hand_count():
    tree = {"dense": {"w": jnp.zeros((3, 4)), "b": jnp.zeros(4)},
            "flows": [np.zeros((2, 2, 2)), {"alpha": jnp.zeros(())}],
            "scale": 1.0}
    n = A.count_params(tree)
    assert n == 12 + 4 + 8 + 1 + 1
    assert type(n) is int
    assert A.count_params({}) == 0


# ------------------------------------------------------------------------------------------------
# gap statistic
# ------------------------------------------------------------------------------------------------
def test_gap_one_blob_picks_one():
    rng = np.random.default_rng(0)
    for seed in range(2):
        r = A.gap_statistic(_blob(rng), ks=KS, key=jax.random.PRNGKey(seed))
        assert r["best_k"] == 1
        assert isinstance(r["best_k"], int)
        assert r["gap"].shape == r["s"].shape == (len(KS),)
        np.testing.assert_array_equal(r["k"], np.array(KS))
        assert np.all(np.asarray(r["s"]) > 0)
        d = A.gap_differences(r)
        assert float(d["k1_k2"]) < 0.25  # unimodal: no gain from a second cluster
        assert "k1_k10" not in d


def test_gap_four_clusters_picks_four():
    rng = np.random.default_rng(1)
    for seed in range(2):
        r = A.gap_statistic(_clusters(rng, CORNERS), ks=KS, key=jax.random.PRNGKey(seed))
        assert r["best_k"] == 4
        d = A.gap_differences(r)
        gap = np.asarray(r["gap"])
        np.testing.assert_allclose(np.asarray(d["diff"]), gap - gap[0], rtol=0, atol=1e-6)
        assert float(d["diff"][3]) > 2.0  # gap(4) - gap(1): strongly in favour of four modes


def test_gap_two_clusters_positive_k1_k2_difference():
    rng = np.random.default_rng(2)
    x = _clusters(rng, np.array([[-2.0, 0.0], [2.0, 0.0]], np.float32), sd=0.3)
    r = A.gap_statistic(x, ks=KS, key=jax.random.PRNGKey(0))
    assert r["best_k"] == 2
    assert float(A.gap_differences(r)["k1_k2"]) > 0.5


def test_gap_batched_matches_per_state():
    rng = np.random.default_rng(3)
    xs = np.stack([_blob(rng), _clusters(rng, CORNERS), 0.1 * _blob(rng) + 5.0,
                   _clusters(rng, CORNERS[:2])]).reshape(2, 2, 200, 2)
    key = jax.random.PRNGKey(7)
    rb = A.gap_statistic(xs, ks=KS, key=key, batch_size=3)  # 4 states: a chunk of 3 + remainder
    assert rb["gap"].shape == rb["s"].shape == (2, 2, len(KS))
    assert rb["best_k"].shape == (2, 2)
    np.testing.assert_array_equal(np.asarray(rb["best_k"]).ravel(), [1, 4, 1, 2])
    keys = jax.random.split(key, 4)
    flat = xs.reshape(4, 200, 2)
    for i in range(4):
        r = A.gap_statistic(flat[i], ks=KS, key=keys[i])
        assert r["best_k"] == int(np.asarray(rb["best_k"]).ravel()[i])
        np.testing.assert_allclose(np.asarray(rb["gap"]).reshape(4, -1)[i], np.asarray(r["gap"]), atol=2e-3)
        np.testing.assert_allclose(np.asarray(rb["s"]).reshape(4, -1)[i], np.asarray(r["s"]), atol=2e-3)
    d = A.gap_differences(rb)
    assert d["k1_k2"].shape == (2, 2)


def test_best_k_rule():
    ks = jnp.array([1, 2, 3, 4])
    gap = jnp.array([[0.0, 1.0, 0.9, 2.0],     # k=2: 1.0 >= 0.9 - 0.2
                     [0.5, 0.3, 0.2, 0.1],     # k=1
                     [0.0, 1.0, 2.0, 3.0]])    # never: largest k
    s = jnp.full((3, 4), 0.2).at[0, 1].set(0.1)
    np.testing.assert_array_equal(np.asarray(A._best_k(gap, s, ks)), [2, 1, 4])


def test_gap_statistic_jits_and_validates():
    rng = np.random.default_rng(4)
    x = _clusters(rng, CORNERS[:2], n=60)
    f = jax.jit(lambda x, k: A.gap_statistic(x, ks=(1, 2, 3), key=k, n_refs=5)["best_k"])
    assert int(f(x, jax.random.PRNGKey(0))) == 2
    with pytest.raises(ValueError):
        A.gap_statistic(x, ks=(2, 1))
    with pytest.raises(ValueError):
        A.gap_statistic(x[:2], ks=(1, 2, 3))
    with pytest.raises(ValueError):
        A.gap_differences({"k": np.array([2, 3]), "gap": jnp.zeros(2)})


def test_kmeans_wk_exact_on_separated_clusters():
    rng = np.random.default_rng(5)
    x = _clusters(rng, CORNERS, n=120, sd=0.1)
    lab = np.argmin(((x[:, None] - CORNERS[None]) ** 2).sum(-1), 1)
    w4 = sum(((x[lab == j] - x[lab == j].mean(0)) ** 2).sum() for j in range(4))
    w1 = ((x - x.mean(0)) ** 2).sum()
    np.testing.assert_allclose(float(A.kmeans_wk(x, 4, jax.random.PRNGKey(0))), w4, rtol=1e-4)
    np.testing.assert_allclose(float(A.kmeans_wk(x, 1, jax.random.PRNGKey(0), k_max=4)), w1, rtol=1e-4)


# ------------------------------------------------------------------------------------------------
# skewness / excess kurtosis
# ------------------------------------------------------------------------------------------------
def test_moments_gaussian_near_zero():
    x = np.random.default_rng(6).normal(size=(200_000, 3)).astype(np.float32) * [1.0, 5.0, 0.1] + 3.0
    m = A.shape_moments(x)
    assert m["skewness"].shape == m["excess_kurtosis"].shape == (3,)
    assert np.all(np.abs(np.asarray(m["skewness"])) < 0.03)
    assert np.all(np.abs(np.asarray(m["excess_kurtosis"])) < 0.06)


def test_moments_known_shapes():
    rng = np.random.default_rng(7)
    n = 200_000
    e = rng.exponential(size=(n, 1))
    assert 1.7 < float(A.skewness(e)[0]) < 2.3            # exact: 2
    assert float(A.skewness(-e)[0]) < -1.7
    u = rng.uniform(-1, 1, size=(n, 1))
    np.testing.assert_allclose(float(A.excess_kurtosis(u)[0]), -1.2, atol=0.03)
    mu, sd = 3.0, 0.1                                     # symmetric two-spike mixture
    b = rng.choice([-mu, mu], size=(n, 1)) + sd * rng.normal(size=(n, 1))
    m2, m4 = mu**2 + sd**2, mu**4 + 6 * mu**2 * sd**2 + 3 * sd**4
    np.testing.assert_allclose(float(A.excess_kurtosis(b)[0]), m4 / m2**2 - 3, atol=0.02)
    assert float(A.excess_kurtosis(b)[0]) < -1.8
    assert abs(float(A.skewness(b)[0])) < 0.03


def test_moments_match_scipy_batched_and_constant():
    rng = np.random.default_rng(8)
    x = rng.gamma(2.0, size=(4, 3, 50, 2)).astype(np.float32)
    for bias in (True, False):
        np.testing.assert_allclose(np.asarray(A.skewness(x, bias)), stats.skew(x, axis=-2, bias=bias), rtol=1e-3, atol=1e-4)
        np.testing.assert_allclose(np.asarray(A.excess_kurtosis(x, bias)), stats.kurtosis(x, axis=-2, bias=bias),
                                   rtol=1e-3, atol=1e-4)
    m = A.shape_moments(x)
    assert m["skewness"].shape == (4, 3, 2)
    np.testing.assert_allclose(float(m["mean_skewness"]), stats.skew(x, axis=-2).mean(), rtol=1e-3)
    np.testing.assert_allclose(float(m["mean_excess_kurtosis"]), stats.kurtosis(x, axis=-2).mean(), rtol=1e-3)
    c = np.concatenate([np.full((100, 1), 0.7, np.float32), rng.normal(size=(100, 1)).astype(np.float32)], 1)
    assert float(A.skewness(c)[0]) == 0.0 and float(A.excess_kurtosis(c)[0]) == 0.0
    assert np.all(np.isfinite(np.asarray(A.excess_kurtosis(c))))


# ------------------------------------------------------------------------------------------------
# KL of the standardised policy to N(0, I)
# ------------------------------------------------------------------------------------------------
def _normal_logpdf(x, mean, std):
    return jnp.sum(-0.5 * ((x - mean) / std) ** 2 - jnp.log(std) - 0.5 * math.log(2 * math.pi), -1)


def _gaussian_states(seed, s, n, d):
    """n samples at each of s states from diagonal Gaussians of random means and scales, with their
    exact log-densities: ([s, n, d], [s, n])."""
    rng = np.random.default_rng(seed)
    mean = rng.normal(size=(s, 1, d)) * 3
    std = rng.uniform(0.05, 4.0, size=(s, 1, d))
    a = (mean + std * rng.normal(size=(s, n, d))).astype(np.float32)
    return a, _normal_logpdf(a, mean.astype(np.float32), std.astype(np.float32))


def test_kl_gaussian_is_zero_batched():
    s = 4
    a, lp = _gaussian_states(9, s, 20_000, 3)
    kl = A.kl_to_standard_normal(a, lp)
    assert kl.shape == (s,)
    assert np.all(np.abs(np.asarray(kl)) < 0.03)
    assert abs(float(A.mean_kl_to_standard_normal(a, lp))) < 0.02


def test_kl_gaussian_is_zero_at_few_samples():
    # at n = 16 samples per state the plug-in Gaussian entropy alone is biased by -8 c(16) = -0.53 nats
    # for 8 dimensions (n std^2 / sigma^2 ~ chi-squared(n - 1)); the estimator adds it back, so its
    # mean over many states is 0 for a Gaussian of any mean and scales
    n, d = 16, 8
    a, lp = _gaussian_states(13, 4000, n, d)
    assert d * A.log_std_bias(n) > 0.5
    assert abs(float(A.mean_kl_to_standard_normal(a, lp))) < 0.04  # std over the 4,000 states: ~0.015
    # c(n) is the exact Gaussian bias: (log(n/2) - digamma((n-1)/2)) / 2
    for k in (2, 3, 16, 500):
        np.testing.assert_allclose(A.log_std_bias(k), 0.5 * (math.log(k / 2) - special.digamma((k - 1) / 2)), rtol=1e-8)
    with pytest.raises(ValueError, match="samples: expected n >= 2"):
        A.kl_to_standard_normal(a[:, :1], lp[:, :1])


def test_kl_correlated_gaussian_exact():
    # Per-dimension standardisation keeps correlations: KL = -0.5 log det(corr).
    rho, n = 0.8, 50_000
    cov = np.array([[1.0, rho], [rho, 1.0]]) * np.array([[4.0, 2.0], [2.0, 1.0]])
    a = np.random.default_rng(10).multivariate_normal([1.0, -2.0], cov, size=n)
    lp = stats.multivariate_normal([1.0, -2.0], cov).logpdf(a)
    np.testing.assert_allclose(float(A.kl_to_standard_normal(a, lp)), -0.5 * math.log(1 - rho**2), atol=0.02)


def test_kl_bimodal_and_skewed_positive():
    rng = np.random.default_rng(11)
    n, m, sd = 40_000, 2.0, 0.5
    a = (rng.choice([-m, m], size=(n, 1)) + sd * rng.normal(size=(n, 1))).astype(np.float32)
    comp = jnp.stack([_normal_logpdf(a, -m, sd), _normal_logpdf(a, m, sd)], -1)
    lp = logsumexp(comp, -1) + math.log(0.5)
    # exact value: H(N(0, var)) - H(mixture), H(mixture) by quadrature
    grid = np.linspace(-8, 8, 200_001)
    p = 0.5 * (stats.norm.pdf(grid, -m, sd) + stats.norm.pdf(grid, m, sd))
    h_mix = -np.sum(p * np.log(p)) * (grid[1] - grid[0])
    exact = 0.5 * math.log(2 * math.pi * math.e * (m**2 + sd**2)) - h_mix
    kl = float(A.kl_to_standard_normal(a, lp))
    assert kl > 0.5
    np.testing.assert_allclose(kl, exact, atol=0.03)
    e = rng.exponential(size=(n, 1)).astype(np.float32)   # Exp(1): KL = 0.5 log(2 pi e) - 1
    kl_e = float(A.kl_to_standard_normal(e, -e[:, 0]))
    np.testing.assert_allclose(kl_e, 0.5 * math.log(2 * math.pi * math.e) - 1.0, atol=0.03)
    assert kl_e > 0.3


def test_kl_degenerate_dimension_is_nan_and_left_out_of_the_mean():
    a = np.zeros((100, 2), np.float32)
    a[:, 1] = np.random.default_rng(12).normal(size=100)
    assert np.isnan(float(A.kl_to_standard_normal(a, jnp.zeros(100))))  # no spread in dimension 0
    with pytest.raises(ValueError):
        A.kl_to_standard_normal(a, jnp.zeros(99))
    # beside a state that can be standardised, the mean over states is that state's KL
    b, lp = _gaussian_states(14, 1, 100, 2)
    both = A.kl_to_standard_normal(jnp.stack([b[0], a]), jnp.stack([lp[0], jnp.zeros(100)]))
    assert np.isfinite(float(both[0])) and np.isnan(float(both[1]))
    assert float(A.mean_kl_to_standard_normal(jnp.stack([b[0], a]), jnp.stack([lp[0], jnp.zeros(100)]))) == float(both[0])


def test_kl_of_a_gaussian_with_a_tiny_sigma():
    # log sigma's floor is -20 (nfsac_jax/policy.py): a Gaussian with sigma = 1e-8 in one dimension
    # still reads 0 where float32 resolves its samples (around a mean of 1e-3; a floor of 1e-6 on
    # the std read +log(1e-6 / 1e-8) = 4.6 nats here), and NaN where it cannot (around a mean of 7,
    # whose float32 spacing is 5e-7: every sample is the same float)
    rng = np.random.default_rng(15)
    n = 2000
    sd = np.array([1e-8, 1.0])
    eps = rng.normal(size=(2, n, 2))
    lp = np.sum(-0.5 * eps**2 - 0.5 * math.log(2 * math.pi) - np.log(sd), -1)
    a = (np.array([[[1e-3, 0.0]], [[7.0, 0.0]]]) + sd * eps).astype(np.float32)
    kl = np.asarray(A.kl_to_standard_normal(a, lp.astype(np.float32)))
    assert abs(kl[0]) < 0.01, kl
    assert np.isnan(kl[1]), kl


# ------------------------------------------------------------------------------------------------
# policy_shape_report
# ------------------------------------------------------------------------------------------------
def _mixture_sample_fn(states, key, n):
    """Per state: 0.5 N(-c(s), 0.3^2 I) + 0.5 N(c(s), 0.3^2 I), c(s) = (2 + |s_0|, s_1)."""
    sd = 0.3
    centre = jnp.stack([2.0 + jnp.abs(states[:, 0]), states[:, 1]], -1)[:, None, :]   # [S, 1, 2]
    k1, k2 = jax.random.split(key)
    sign = jnp.where(jax.random.bernoulli(k1, 0.5, (states.shape[0], n, 1)), 1.0, -1.0)
    a = sign * centre + sd * jax.random.normal(k2, (states.shape[0], n, 2))
    lp = logsumexp(jnp.stack([_normal_logpdf(a, centre, sd), _normal_logpdf(a, -centre, sd)], -1), -1) + math.log(0.5)
    return a, lp


def test_policy_shape_report_on_fake_policy():
    states = jax.random.normal(jax.random.PRNGKey(0), (40, 3))
    rep = A.policy_shape_report(jax.jit(_mixture_sample_fn, static_argnums=2), states, jax.random.PRNGKey(1),
                                n_gap_states=6, n_gap_actions=100, n_kl_states=10, n_kl_samples=200,
                                ks=(1, 2, 3, 4), n_refs=5, gap_chunk=4, kl_chunk=4)
    json.dumps(rep)
    assert all(type(v) is float and math.isfinite(v) for v in rep.values()), rep
    for k in ("gap_diff_k1_k2", "gap_diff_k1_k4", "gap_mean_k1", "gap_frac_multimodal", "skewness",
              "excess_kurtosis", "kl_to_standard_normal"):
        assert k in rep
    assert rep["n_gap_states"] == 6.0 and rep["n_kl_states"] == 10.0
    assert rep["gap_frac_multimodal"] == 1.0
    assert rep["gap_diff_k1_k2"] > 0.5
    assert rep["excess_kurtosis"] < -0.5       # bimodal along the first action dimension
    assert rep["kl_to_standard_normal"] > 0.3
