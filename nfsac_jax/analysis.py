"""Policy-shape statistics for SAC-NF.

Implements the measurements of the supplementary section "Assessing the shape of SAC-NF and its
multimodality" (Mazoure et al. 2019):

* the gap statistic of Tibshirani, Walther & Hastie (2001) for k-means, per state, on actions
  sampled from pi(.|s) (paper: 250 actions per state, 500 states, gap differences k1-k2 and k1-k10);
* per-dimension skewness and excess kurtosis of the same samples;
* the KL divergence between the standardised policy (zero mean, unit variance per state and per
  dimension) and N(0, I), by Monte Carlo with the flow's exact log-density (paper: 500 samples,
  1,000 states).

Everything numerical is written in JAX, traces under ``jax.jit`` and works on leading batch axes
(one batch element = one state). ``policy_shape_report`` glues it together for a trainer's policy.

Conventions
-----------
Sample arrays have shape ``[..., n, d]``: leading axes index states, ``n`` indexes samples (actions)
and ``d`` action dimensions. A 1-D sample ``[n]`` is one dimension (as in ``scipy.stats``);
per-dimension results then drop the ``d`` axis. Moments use the biased (population, ``1/n``)
estimators unless ``bias=False`` is asked for, matching ``scipy.stats.skew`` /
``scipy.stats.kurtosis`` defaults.

Integer samples are converted to float32; bool, complex, empty or scalar inputs and bad options are
refused with a one-line ``ValueError`` naming the argument. The checks read only static shapes and
dtypes, so every function still traces under ``jax.jit`` and ``jax.vmap``.
"""

from __future__ import annotations

import functools
import math
from typing import Any, Callable, Sequence

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from nfsac_jax import _checks

__all__ = [
    "count_params",
    "kmeans_wk",
    "gap_statistic",
    "gap_differences",
    "skewness",
    "excess_kurtosis",
    "shape_moments",
    "kl_to_standard_normal",
    "mean_kl_to_standard_normal",
    "policy_shape_report",
    "policy_param_count",
]

_LOG_FLOOR = 1e-30  # W_k floor before the log (W_k = 0 when every point is its own centroid)


# --------------------------------------------------------------------------------------------------
# Parameters
# --------------------------------------------------------------------------------------------------
def count_params(params: Any) -> int:
    """Total number of scalars in a pytree of arrays (Python scalars count as one)."""
    for leaf in jax.tree_util.tree_leaves(params):
        if isinstance(leaf, (str, bytes)):
            raise ValueError(f"params: expected a pytree of arrays, found a leaf {_checks.describe(leaf)}")
    return int(sum(int(np.prod(np.shape(leaf), dtype=np.int64)) for leaf in jax.tree_util.tree_leaves(params)))


# --------------------------------------------------------------------------------------------------
# k-means (fixed max-k centroid array with masking, so one compiled function serves every k)
# --------------------------------------------------------------------------------------------------
def _as_float(x: Any, name: str = "x") -> jax.Array:
    return _checks.as_float(x, name)


_SAMPLE_SHAPE = "[n] (one dimension) or [..., n, d]"


def _sample(x: Any, name: str = "x", shape: str = _SAMPLE_SHAPE) -> tuple[jax.Array, bool]:
    """(x as a float array [..., n, d], whether it came 1-D) with n, d >= 1; [n] becomes [n, 1]."""
    x = _as_float(x, name)
    if x.ndim == 0:
        raise ValueError(f"{name}: expected a sample of shape {shape}, got a scalar")
    one_d = x.ndim == 1
    if one_d:
        x = x[:, None]
    if x.shape[-2] < 1 or x.shape[-1] < 1:
        raise ValueError(f"{name}: expected a sample of shape {shape} with n >= 1 samples and d >= 1 "
                         f"dimensions, got shape {tuple(x.shape[:-1]) if one_d else tuple(x.shape)}")
    return x, one_d


def _check_ks(ks: Any, n: int, name: str = "ks") -> tuple[int, ...]:
    msg = f"{name}: expected strictly increasing cluster counts in [1, n={n}] (n = samples per state)"
    if isinstance(ks, (str, bytes)):
        raise ValueError(f"{msg}, got {ks!r}")
    try:
        ks = tuple(ks)
    except TypeError:
        raise ValueError(f"{msg}, got {ks!r}") from None
    for k in ks:
        _checks.check_int(k, f"{name} entries")
    ks = tuple(int(k) for k in ks)
    if not ks or ks[0] < 1 or any(b <= a for a, b in zip(ks, ks[1:])) or ks[-1] > n:
        raise ValueError(f"{msg}, got {ks}")
    return ks


def _uniform(key: jax.Array, shape: tuple, dtype) -> jax.Array:
    """U[0, 1) of ``shape``, drawn flat and reshaped (multi-dimensional draws compile much slower)."""
    return jax.random.uniform(key, (int(np.prod(shape)),), dtype).reshape(shape)


def _kmeanspp_init(u: jax.Array, x: jax.Array) -> jax.Array:
    """k-means++ seeding of ``k_max = u.shape[0]`` centroids [k_max, d] from the rows of x [n, d].

    ``u`` [k_max] are uniforms in [0, 1): the first centroid is row floor(u_0 n), centroid i is drawn
    with probability proportional to D^2 (squared distance to the nearest chosen centroid) by
    inverting the cumulative D^2 at u_i. Centroid i depends only on centroids < i, so the first k
    rows are a k-means++ seeding for k. (All randomness comes in through ``u``: one PRNG call per
    gap statistic instead of one per seeding keeps XLA compile times low.)
    """
    n, d = x.shape
    k_max = u.shape[0]
    first = jnp.clip((u[0] * n).astype(jnp.int32), 0, n - 1)
    c0 = x[first]
    cents = jnp.zeros((k_max, d), x.dtype).at[0].set(c0)
    d2 = jnp.sum((x - c0) ** 2, axis=-1)

    def body(i, carry):
        cents, d2 = carry
        cdf = jnp.cumsum(d2)
        tot = cdf[-1]
        by_d2 = jnp.sum(cdf <= u[i] * tot).astype(jnp.int32)  # inverse CDF (never picks d2 == 0)
        idx = jnp.where(tot > 0, by_d2, (u[i] * n).astype(jnp.int32))  # all points coincide
        c = x[jnp.clip(idx, 0, n - 1)]
        return cents.at[i].set(c), jnp.minimum(d2, jnp.sum((x - c) ** 2, axis=-1))

    cents, _ = lax.fori_loop(1, k_max, body, (cents, d2))
    return cents


def _lloyd_wk(x: jax.Array, cents: jax.Array, valid: jax.Array, n_iter: int) -> jax.Array:
    """Run ``n_iter`` Lloyd steps with the centroids where ``valid`` is True; return W_k.

    W_k is the within-cluster sum of squared distances to the cluster means of the final partition
    (= sum over clusters of pairwise squared distances / (2 n_r)).
    """
    k_max = cents.shape[0]
    x2 = jnp.sum(x * x, axis=-1)

    def assign(c):
        d2 = x2[:, None] - 2.0 * (x @ c.T) + jnp.sum(c * c, axis=-1)[None, :]
        return jnp.argmin(jnp.where(valid[None, :], d2, jnp.inf), axis=-1)

    def update(c, a):
        oh = jax.nn.one_hot(a, k_max, dtype=x.dtype)
        counts = jnp.sum(oh, axis=0)
        means = (oh.T @ x) / jnp.maximum(counts, 1.0)[:, None]
        return jnp.where(counts[:, None] > 0, means, c)  # empty clusters keep their centroid

    c = lax.fori_loop(0, n_iter, lambda _, c: update(c, assign(c)), cents)
    a = assign(c)
    c = update(c, a)
    return jnp.sum((x - c[a]) ** 2)


def _kmeans_wk_u(x: jax.Array, k: Any, u: jax.Array, n_iter: int) -> jax.Array:
    """min over restarts r of W_k, seeding restart r with the uniforms ``u[r]`` ([R, k_max])."""
    valid = jnp.arange(u.shape[-1]) < k
    return jnp.min(jax.vmap(lambda ur: _lloyd_wk(x, _kmeanspp_init(ur, x), valid, n_iter))(u))


def kmeans_wk(x: jax.Array, k: Any, key: jax.Array, *, k_max: int | None = None, n_iter: int = 25,
              n_restarts: int = 3) -> jax.Array:
    """Best (smallest) within-cluster sum of squares W_k of k-means on ``x`` [n, d].

    k-means++ seeding, ``n_iter`` Lloyd iterations under ``lax.fori_loop``, ``n_restarts`` restarts.
    ``k`` may be a traced integer when ``k_max`` (static, >= k) is given: centroids live in a
    [k_max, d] array and those with index >= k are masked out. A 1-D ``x`` [n] is one dimension.
    """
    x, _ = _sample(x, "x", "[n, d] (or [n], one dimension; for many states use gap_statistic)")
    if x.ndim != 2:
        raise ValueError(f"x: expected a sample of shape [n, d] (or [n]), got shape {tuple(x.shape)}; "
                         "for many states use gap_statistic")
    n = x.shape[0]
    if k_max is None:
        k = k_max = _checks.check_int(k, "k", 1, n)
    else:
        k_max = _checks.check_int(k_max, "k_max", 1, n)
        if isinstance(k, jax.core.Tracer):  # traced k: only its static shape and dtype can be checked
            if not (k.ndim == 0 and jnp.issubdtype(k.dtype, jnp.integer)):
                raise ValueError(f"k: expected an integer (scalar) in [1, k_max={k_max}], got {_checks.describe(k)}")
        else:
            k = _checks.check_int(k, "k", 1, k_max)
    n_iter = _checks.check_int(n_iter, "n_iter", 0)
    n_restarts = _checks.check_int(n_restarts, "n_restarts", 1)
    _checks.check_key(key)
    return _kmeans_wk_jit(x, k, key, k_max=k_max, n_iter=n_iter, n_restarts=n_restarts)


@functools.partial(jax.jit, static_argnames=("k_max", "n_iter", "n_restarts"))
def _kmeans_wk_jit(x, k, key, *, k_max, n_iter, n_restarts):
    return _kmeans_wk_u(x, k, _uniform(key, (n_restarts, k_max), x.dtype), n_iter)


# --------------------------------------------------------------------------------------------------
# Gap statistic
# --------------------------------------------------------------------------------------------------
def _reference_sets(x: jax.Array, u: jax.Array, reference: str) -> jax.Array:
    """Uniform reference sets [B, n, d] over the bounding box of ``x`` (centred) from U[0,1) ``u``.

    ``reference="uniform"``: box of the original features (Tibshirani et al. method (a));
    ``reference="pca"``: box of the principal components, rotated back (method (b)).
    """
    if reference == "uniform":
        lo, hi = jnp.min(x, axis=0), jnp.max(x, axis=0)
        return lo + (hi - lo) * u
    if reference == "pca":
        _, _, vt = jnp.linalg.svd(x, full_matrices=False)  # x is already centred
        xp = x @ vt.T
        lo, hi = jnp.min(xp, axis=0), jnp.max(xp, axis=0)
        return (lo + (hi - lo) * u) @ vt
    raise ValueError(f"reference must be 'uniform' or 'pca', got {reference!r}")


def _best_k(gap: jax.Array, s: jax.Array, ks: jax.Array) -> jax.Array:
    """Smallest k (in the order of ``ks``) with gap(k) >= gap(k+) - s(k+), k+ the next entry of ks.

    When no k qualifies the largest k is returned. Works on leading batch axes.
    """
    if gap.shape[-1] == 1:
        return jnp.broadcast_to(ks[0], gap.shape[:-1])
    cond = gap[..., :-1] >= gap[..., 1:] - s[..., 1:]
    idx = jnp.where(jnp.any(cond, axis=-1), jnp.argmax(cond, axis=-1), ks.shape[0] - 1)
    return ks[idx]


def _gap_single(x, key, ks, n_refs, n_iter, n_restarts, reference):
    """Gap statistic of one sample ``x`` [n, d]; ``ks`` a static tuple."""
    x = x - jnp.mean(x, axis=0)  # translation invariant; keeps the distance expansion accurate
    n, d = x.shape
    u_shape = (n_refs + 1, len(ks), n_restarts, max(ks))
    n_ref_u, n_init_u = n_refs * n * d, int(np.prod(u_shape))
    u_all = jax.random.uniform(key, (n_ref_u + n_init_u,), x.dtype)  # all randomness in one draw
    refs = _reference_sets(x, u_all[:n_ref_u].reshape(n_refs, n, d), reference)
    data = jnp.concatenate([x[None], refs], axis=0)
    ks_arr = jnp.asarray(ks, jnp.int32)
    u = u_all[n_ref_u:].reshape(u_shape)

    def log_wks(xx, uu):
        wk = jax.vmap(lambda k, uk: _kmeans_wk_u(xx, k, uk, n_iter))(ks_arr, uu)
        return jnp.log(jnp.maximum(wk, _LOG_FLOOR))

    logw = jax.vmap(log_wks)(data, u)  # [B+1, K]
    log_wk, log_ref = logw[0], logw[1:]
    ref_mean = jnp.mean(log_ref, axis=0)
    gap = ref_mean - log_wk
    s = jnp.std(log_ref, axis=0) * math.sqrt(1.0 + 1.0 / n_refs)  # sd with 1/B, as in the paper
    return gap, s, _best_k(gap, s, ks_arr), log_wk, ref_mean


_STATIC = ("ks", "n_refs", "n_iter", "n_restarts", "reference")


@functools.partial(jax.jit, static_argnames=_STATIC)
def _gap_one_jit(x, key, *, ks, n_refs, n_iter, n_restarts, reference):
    return _gap_single(x, key, ks, n_refs, n_iter, n_restarts, reference)


@functools.partial(jax.jit, static_argnames=_STATIC + ("batch_size",))
def _gap_many_jit(xs, keys, *, ks, n_refs, n_iter, n_restarts, reference, batch_size):
    f = lambda a: _gap_single(a[0], a[1], ks, n_refs, n_iter, n_restarts, reference)
    return lax.map(f, (xs, keys), batch_size=batch_size)


def _gap_options(n_refs, n_iter, n_restarts, reference) -> dict:
    return dict(n_refs=_checks.check_int(n_refs, "n_refs", 1), n_iter=_checks.check_int(n_iter, "n_iter", 0),
                n_restarts=_checks.check_int(n_restarts, "n_restarts", 1),
                reference=_checks.check_choice(reference, "reference", ("uniform", "pca")))


def gap_statistic(x: Any, ks: Sequence[int] = range(1, 11), key: jax.Array | None = None,
                  n_refs: int = 10, n_iter: int = 25, *, n_restarts: int = 3, reference: str = "uniform",
                  batch_size: int = 8) -> dict:
    """Gap statistic (Tibshirani, Walther & Hastie 2001) of k-means on ``x``.

    x: [n, d] or batched [..., n, d] (one batch element per state); [n] is one dimension.
    ks: strictly increasing cluster counts (>= 1, <= n). key: PRNG key (default PRNGKey(0)); for
    batched input state i (row-major over the leading axes) uses ``jax.random.split(key, S)[i]``,
    so a batched call equals per-state calls with those keys.

    W_k is the best within-cluster sum of squares over ``n_restarts`` k-means++ restarts of
    ``n_iter`` Lloyd iterations; the B = ``n_refs`` reference sets are uniform over the data's
    bounding box (``reference="pca"``: over the box of its principal components).
      gap(k) = mean_b log W*_kb - log W_k,   s(k) = sd_k sqrt(1 + 1/B)  (sd_k with 1/B),
      best_k = smallest k with gap(k) >= gap(k+) - s(k+), k+ the next entry of ``ks``
               (the largest k when none qualifies).

    Returns a dict with ``k`` (numpy [K]), ``gap`` and ``s`` ([..., K]), ``best_k`` (Python int
    for unbatched input outside jit, else an int array [...]), plus ``log_wk`` and
    ``log_wk_ref`` (mean_b log W*_kb), both [..., K]. Batched input is processed with ``lax.map``
    in vmapped chunks of ``batch_size`` states, so memory stays bounded.
    """
    x, _ = _sample(x)
    ks = _check_ks(ks, x.shape[-2])
    static = _gap_options(n_refs, n_iter, n_restarts, reference)
    batch_size = _checks.check_int(batch_size, "batch_size", 1)
    key = jax.random.PRNGKey(0) if key is None else _checks.check_key(key)
    static["ks"] = ks
    if x.ndim == 2:
        gap, s, best, log_wk, log_ref = _gap_one_jit(x, key, **static)
        best_k = best if isinstance(best, jax.core.Tracer) else int(best)
    else:
        lead = x.shape[:-2]
        n_states = int(np.prod(lead))
        xs = x.reshape((n_states,) + x.shape[-2:])
        keys = jax.random.split(key, n_states)
        gap, s, best, log_wk, log_ref = _gap_many_jit(
            xs, keys, batch_size=max(1, min(int(batch_size), n_states)), **static)
        gap, s, log_wk, log_ref = (a.reshape(lead + (len(ks),)) for a in (gap, s, log_wk, log_ref))
        best_k = best.reshape(lead)
    return {"k": np.asarray(ks), "gap": gap, "s": s, "best_k": best_k, "log_wk": log_wk,
            "log_wk_ref": log_ref}


def gap_differences(result: dict) -> dict:
    """Gap differences relative to k = 1, as reported in the paper.

    Sign convention: ``diff_k = gap(k) - gap(1)``, so that (as in the paper's "differences between
    GS values for k=1 and k=2, and between k=1 and k=10", where a higher difference means more
    likely to have more than one mode) a positive value favours k clusters over one and a
    unimodal sample gives a value near zero or negative. ``result`` is a ``gap_statistic`` output
    (``k`` must contain 1); batched results give arrays over the leading axes.

    Returns ``{"k": ks, "diff": [..., K] (gap(k) - gap(1) for every k)}`` plus ``"k1_k2"`` =
    gap(2) - gap(1) and ``"k1_k10"`` = gap(10) - gap(1) when those k were computed.
    """
    if not isinstance(result, dict) or "k" not in result or "gap" not in result:
        raise ValueError(f"result: expected a gap_statistic output (a dict with 'k' and 'gap'), got "
                         f"{_checks.describe(result) if not isinstance(result, dict) else 'keys ' + str(sorted(result))}")
    k_arr = np.asarray(result["k"])
    if k_arr.ndim != 1 or not jnp.issubdtype(k_arr.dtype, jnp.integer):
        raise ValueError(f"result['k']: expected a 1-D integer array of cluster counts, got {_checks.describe(k_arr)}")
    ks = [int(k) for k in k_arr]
    if 1 not in ks:
        raise ValueError(f"result['k']: gap differences need k = 1 among the computed ks, got {ks}")
    gap = _as_float(result["gap"], "result['gap']")
    if gap.ndim < 1 or gap.shape[-1] != len(ks):
        raise ValueError(f"result['gap']: expected shape [..., {len(ks)}] (one gap per k), got {list(gap.shape)}")
    i1 = ks.index(1)
    diff = gap - gap[..., i1:i1 + 1]
    out = {"k": np.asarray(ks), "diff": diff}
    for name, k in (("k1_k2", 2), ("k1_k10", 10)):
        if k in ks:
            out[name] = diff[..., ks.index(k)]
    return out


# --------------------------------------------------------------------------------------------------
# Moments
# --------------------------------------------------------------------------------------------------
def _central_moments(x: jax.Array):
    """Per-dimension central moments over the sample axis (-2) of a checked x [..., n, d]:
    (m2, m3, m4, scale2, n)."""
    mu = jnp.mean(x, axis=-2, keepdims=True)
    dx = x - mu
    dx2 = dx * dx
    m2 = jnp.mean(dx2, axis=-2)
    m3 = jnp.mean(dx2 * dx, axis=-2)
    m4 = jnp.mean(dx2 * dx2, axis=-2)
    scale2 = jnp.mean(x * x, axis=-2)
    return m2, m3, m4, scale2, x.shape[-2]


def _degenerate(m2, scale2):
    """Dimensions whose variance is at round-off level (constant samples)."""
    eps = jnp.finfo(m2.dtype).eps
    return m2 <= (32.0 * eps) ** 2 * scale2 + jnp.finfo(m2.dtype).tiny


def skewness(x: Any, bias: bool = True) -> jax.Array:
    """Per-dimension skewness over the sample axis: x [..., n, d] -> [..., d]; x [n] -> a scalar.

    g1 = m3 / m2^{3/2} (biased, scipy.stats.skew default); ``bias=False`` gives the adjusted
    Fisher-Pearson G1 = g1 sqrt(n (n-1)) / (n-2). Constant dimensions give 0.
    """
    x, one_d = _sample(x)
    bias = _checks.check_bool(bias, "bias")
    m2, m3, _, scale2, n = _central_moments(x)
    bad = _degenerate(m2, scale2)
    g1 = jnp.where(bad, 0.0, m3 / jnp.where(bad, 1.0, m2) ** 1.5)
    if not bias:
        if n < 3:
            raise ValueError(f"x: unbiased skewness (bias=False) needs n >= 3 samples, got {n}")
        g1 = g1 * math.sqrt(n * (n - 1)) / (n - 2)
    return g1[..., 0] if one_d else g1


def excess_kurtosis(x: Any, bias: bool = True) -> jax.Array:
    """Per-dimension excess kurtosis over the sample axis: x [..., n, d] -> [..., d]; x [n] -> a scalar.

    g2 = m4 / m2^2 - 3 (biased, scipy.stats.kurtosis default); ``bias=False`` gives
    G2 = ((n+1) g2 + 6) (n-1) / ((n-2)(n-3)). 0 for a Gaussian, -1.2 for a uniform, -> -2 for a
    symmetric two-spike mixture. Constant dimensions give 0.
    """
    x, one_d = _sample(x)
    bias = _checks.check_bool(bias, "bias")
    m2, _, m4, scale2, n = _central_moments(x)
    bad = _degenerate(m2, scale2)
    g2 = jnp.where(bad, 0.0, m4 / jnp.where(bad, 1.0, m2) ** 2 - 3.0)
    if not bias:
        if n < 4:
            raise ValueError(f"x: unbiased excess kurtosis (bias=False) needs n >= 4 samples, got {n}")
        g2 = jnp.where(bad, 0.0, ((n + 1) * g2 + 6.0) * (n - 1) / ((n - 2) * (n - 3)))
    return g2[..., 0] if one_d else g2


def shape_moments(x: Any, bias: bool = True) -> dict:
    """Skewness and excess kurtosis of x [..., n, d] (or [n], one dimension).

    Returns ``skewness`` and ``excess_kurtosis`` per state and dimension ([..., d]) and the paper's
    averaged figures ``mean_skewness`` / ``mean_excess_kurtosis`` (mean over dimensions and over
    all leading state axes; scalars).
    """
    sk = skewness(x, bias)
    ku = excess_kurtosis(x, bias)
    return {"skewness": sk, "excess_kurtosis": ku, "mean_skewness": jnp.mean(sk),
            "mean_excess_kurtosis": jnp.mean(ku)}


# --------------------------------------------------------------------------------------------------
# KL of the standardised policy to N(0, I)
# --------------------------------------------------------------------------------------------------
def kl_to_standard_normal(samples: Any, log_probs: Any, eps: float = 1e-6) -> jax.Array:
    """Monte-Carlo KL(pi' || N(0, I)) of the standardised policy, per state.

    samples: [..., n, d] actions a ~ pi(.|s), n >= 2 ([n]: one dimension); log_probs: [..., n] exact
    log pi(a|s). Each state's samples are standardised with their sample moments, a' = (a - mean) / std
    (per dimension, std with 1/n); the density of a' is
    log pi'(a') = log pi(a) + sum_j log std_j, and
      KL = mean_n [log pi'(a') - log N(a'; 0, I)] + d c(n)               -> [...]
    Since the a' have unit sample variance the plug-in term equals H(N(0, diag std^2)) - H_MC(pi),
    whose Gaussian entropy is biased low at finite n: for Gaussian samples n std_j^2 / sigma_j^2 is
    chi-squared with n - 1 degrees of freedom, so E[log std_j] = log sigma_j - c(n) with
    c(n) = (log(n / 2) - digamma((n - 1) / 2)) / 2 (~1/n; 0.0020 at n = 500, so without it a Gaussian
    policy of 8 action dimensions read -0.016). Adding d c(n) makes the estimate exactly unbiased for
    a Gaussian with a diagonal covariance (expectation 0, whatever its mean and scales), > 0 in
    expectation for a policy that is not one (up to the same O(1/n) error in the moments' entropy).

    A state is NaN where a dimension cannot be standardised: its sample std is at most ``eps`` times
    its largest |sample| (within a few float32 steps of zero spread: a policy whose sigma(s) is far
    below |mu(s)|, as log sigma's floor of -20 allows, samples the same float every time). Its log
    pi still counts the true sigma, so no floor on the std gives the KL there (a floor of 1e-6 read
    +6 nats per such dimension of a Gaussian: the sigma of e^-20 against it). Means over states
    (``mean_kl_to_standard_normal``, the trainer's column, the report) leave such states out.
    """
    a, one_d = _sample(samples, "samples")
    _checks.check_numeric(log_probs, "log_probs")
    lp = jnp.asarray(log_probs, a.dtype)
    if lp.shape != a.shape[:-1]:
        want = a.shape[:-1] if not one_d else a.shape[:1]
        raise ValueError(f"log_probs: expected shape {tuple(want)} (one log-density per sample: "
                         f"samples.shape{'' if one_d else '[:-1]'}), got {tuple(lp.shape)}")
    if not isinstance(eps, jax.Array):
        _checks.check_number(eps, "eps", "a number > 0")
        if not eps > 0:
            raise ValueError(f"eps: expected a number > 0, got {eps!r}")
    n, d = a.shape[-2], a.shape[-1]
    if n < 2:
        raise ValueError(f"samples: expected n >= 2 samples per state (each state's samples are standardised "
                         f"by their variance), got shape {tuple(a.shape[:-1]) if one_d else tuple(a.shape)}")
    mean = jnp.mean(a, axis=-2, keepdims=True)
    std = jnp.sqrt(jnp.mean((a - mean) ** 2, axis=-2, keepdims=True))
    resolved = jnp.all(std > eps * jnp.max(jnp.abs(a), axis=-2, keepdims=True), axis=(-2, -1))
    std = jnp.where(std > 0, std, 1.0)  # unresolved states are NaN below; no division by zero on the way
    z = (a - mean) / std
    log_pi_std = lp + jnp.sum(jnp.log(std), axis=-1)
    log_normal = -0.5 * jnp.sum(z * z, axis=-1) - 0.5 * d * math.log(2.0 * math.pi)
    kl = jnp.mean(log_pi_std - log_normal, axis=-1) + d * log_std_bias(n)
    return jnp.where(resolved, kl, jnp.nan)


def log_std_bias(n: int) -> float:
    """c(n) = log sigma - E[log std] of n >= 2 Gaussian samples (std with 1/n): (log(n/2) - digamma((n-1)/2)) / 2.
    In Python floats, as n is a static shape (a jnp digamma would be staged under jit)."""
    x, psi = (n - 1) / 2.0, 0.0
    while x < 10.0:  # digamma(x) = digamma(x + 1) - 1/x, then its asymptotic series (error < 1e-10 at x >= 10)
        psi -= 1.0 / x
        x += 1.0
    x2 = 1.0 / (x * x)
    psi += math.log(x) - 0.5 / x - x2 * (1.0 / 12 - x2 * (1.0 / 120 - x2 / 252))
    return 0.5 * (math.log(n / 2.0) - psi)


def mean_kl_to_standard_normal(samples: Any, log_probs: Any, eps: float = 1e-6) -> jax.Array:
    """State-averaged ``kl_to_standard_normal`` (the paper's E_s[KL]) over the states it can
    standardise; a scalar, NaN where it can standardise none."""
    return jnp.nanmean(kl_to_standard_normal(samples, log_probs, eps))


# --------------------------------------------------------------------------------------------------
# Report
# --------------------------------------------------------------------------------------------------
@jax.jit
def _moments_kernel(a):
    return skewness(a), excess_kurtosis(a)


_kl_kernel = jax.jit(kl_to_standard_normal)


def _chunks(idx: np.ndarray, size: int):
    """Yield (chunk indices padded to ``size`` by repeating the last one, number of real entries)."""
    for start in range(0, len(idx), size):
        part = idx[start:start + size]
        m = len(part)
        if m < size:
            part = np.concatenate([part, np.full(size - m, part[-1], part.dtype)])
        yield part, m


def policy_shape_report(sample_fn: Callable[[Any, jax.Array, int], tuple], states: Any, key: jax.Array,
                        n_gap_states: int = 500, n_gap_actions: int = 250, n_kl_states: int = 1000,
                        n_kl_samples: int = 500, ks: Sequence[int] = tuple(range(1, 11)), *,
                        n_refs: int = 10, n_iter: int = 25, n_restarts: int = 3,
                        reference: str = "uniform", gap_chunk: int = 50, kl_chunk: int = 250) -> dict:
    """Shape analysis of a policy, as in the paper's supplementary, as a flat dict of Python floats.

    sample_fn(states [S, ...], key, n) -> (actions [S, n, d], log_probs [S, n]), exact log pi.
    states: array (or pytree of arrays) with a leading axis of N observed states.

    Up to ``n_gap_states`` states (sampled without replacement) get ``n_gap_actions`` actions each:
    gap statistic per state over ``ks`` and skewness / excess kurtosis of those same samples. Up to
    ``n_kl_states`` states get ``n_kl_samples`` actions for the KL of the standardised policy to
    N(0, I). States are processed in chunks of ``gap_chunk`` / ``kl_chunk`` (the last chunk padded
    to the same size, so ``sample_fn`` and the kernels compile once).

    Keys (every value a finite Python float when the policy is non-degenerate):
      gap_mean_k{k}: mean gap(k) over states; gap_diff_k1_k{k}: mean of gap(k) - gap(1) (the paper's
      "k1-k2", "k1-k10"; higher = more modes; only when 1 is in ks); gap_best_k_mean: mean best k;
      gap_frac_multimodal: fraction of states with best_k >= 2; skewness, excess_kurtosis: mean over
      dimensions and states; abs_skewness: mean |skewness|; kl_to_standard_normal (mean over states),
      kl_to_standard_normal_std (sd over states); n_gap_states, n_gap_actions, n_kl_states,
      n_kl_samples: the sizes actually used.
    """
    if not callable(sample_fn):
        raise ValueError(f"sample_fn: expected a function (states, key, n) -> (actions, log_probs), "
                         f"got {_checks.describe(sample_fn)}")
    leaves = jax.tree_util.tree_leaves(states)
    if not leaves:
        raise ValueError("states: expected an array (or pytree of arrays) with a leading axis of states, got none")
    lead = {tuple(np.shape(leaf))[:1] for leaf in leaves}
    if () in lead or len(lead) != 1 or lead == {(0,)}:
        raise ValueError(f"states: expected arrays with the same leading axis of N >= 1 states, got shapes "
                         f"{[list(np.shape(leaf)) for leaf in leaves][:4]}")
    n_total = int(np.shape(leaves[0])[0])
    _checks.check_key(key)
    sizes = {name: _checks.check_int(v, name, low) for name, v, low in (
        ("n_gap_states", n_gap_states, 1), ("n_gap_actions", n_gap_actions, 1), ("n_kl_states", n_kl_states, 1),
        ("n_kl_samples", n_kl_samples, 2),  # the KL standardises each state's samples by their variance
        ("gap_chunk", gap_chunk, 1), ("kl_chunk", kl_chunk, 1))}
    n_gap_actions, n_kl_samples = sizes["n_gap_actions"], sizes["n_kl_samples"]
    ks = _check_ks(ks, n_gap_actions, "ks")
    gap_opts = _gap_options(n_refs, n_iter, n_restarts, reference)

    def sampled(out, m, n, what):
        """Check what sample_fn returned: (actions [m, n, d], log_probs [m, n])."""
        ok = isinstance(out, (tuple, list)) and len(out) == 2
        a_shape = tuple(np.shape(out[0])) if ok else ()
        ok = ok and len(a_shape) == 3 and a_shape[:2] == (m, n) and tuple(np.shape(out[1])) == (m, n)
        if not ok:
            got = (f"shapes {[list(np.shape(o)) for o in out]}" if isinstance(out, (tuple, list))
                   else _checks.describe(out))
            raise ValueError(f"sample_fn: expected (actions [{m}, {n}, d], log_probs [{m}, {n}]) for {m} states "
                             f"and n={n} ({what}), got {got}")
        return out
    k_gsel, k_ksel, k_gsamp, k_ksamp, k_gap = jax.random.split(key, 5)

    def pick(k, m):
        m = min(int(m), n_total)
        return np.asarray(jax.random.permutation(k, n_total))[:m], m

    def take(idx):
        return jax.tree_util.tree_map(lambda s: jnp.asarray(s)[idx], states)

    out: dict[str, float] = {}

    # gap statistic + moments on the same samples
    gap_idx, m_gap = pick(k_gsel, sizes["n_gap_states"])
    gaps, bests, sks, kus = [], [], [], []
    size = max(1, min(sizes["gap_chunk"], m_gap))
    for c, (idx, m) in enumerate(_chunks(gap_idx, size)):
        actions, _ = sampled(sample_fn(take(idx), jax.random.fold_in(k_gsamp, c), n_gap_actions),
                             len(idx), n_gap_actions, "n_gap_actions")
        actions = _as_float(actions, "sample_fn actions")
        g = gap_statistic(actions, ks, key=jax.random.fold_in(k_gap, c), batch_size=min(8, size), **gap_opts)
        sk, ku = _moments_kernel(actions)
        gaps.append(np.asarray(g["gap"])[:m])
        bests.append(np.asarray(g["best_k"])[:m])
        sks.append(np.asarray(sk)[:m])
        kus.append(np.asarray(ku)[:m])
    gap = np.concatenate(gaps, 0).astype(np.float64)     # [m_gap, K]
    best = np.concatenate(bests, 0).astype(np.float64)   # [m_gap]
    for j, k in enumerate(ks):
        out[f"gap_mean_k{k}"] = float(gap[:, j].mean())
    if 1 in ks:
        j1 = ks.index(1)
        for j, k in enumerate(ks):
            if k != 1:
                out[f"gap_diff_k1_k{k}"] = float((gap[:, j] - gap[:, j1]).mean())
    out["gap_best_k_mean"] = float(best.mean())
    out["gap_frac_multimodal"] = float((best >= 2).mean())
    sk = np.concatenate(sks, 0).astype(np.float64)
    ku = np.concatenate(kus, 0).astype(np.float64)
    out["skewness"] = float(sk.mean())
    out["abs_skewness"] = float(np.abs(sk).mean())
    out["excess_kurtosis"] = float(ku.mean())

    # KL of the standardised policy to N(0, I)
    kl_idx, m_kl = pick(k_ksel, sizes["n_kl_states"])
    kls = []
    size = max(1, min(sizes["kl_chunk"], m_kl))
    for c, (idx, m) in enumerate(_chunks(kl_idx, size)):
        actions, log_probs = sampled(sample_fn(take(idx), jax.random.fold_in(k_ksamp, c), n_kl_samples),
                                     len(idx), n_kl_samples, "n_kl_samples")
        kls.append(np.asarray(_kl_kernel(_as_float(actions, "sample_fn actions"), jnp.asarray(log_probs)))[:m])
    kl = np.concatenate(kls, 0).astype(np.float64)
    kl_ok = kl[np.isfinite(kl)]  # states with a dimension that cannot be standardised are left out
    out["kl_to_standard_normal"] = float(kl_ok.mean()) if kl_ok.size else float("nan")
    out["kl_to_standard_normal_std"] = float(kl_ok.std()) if kl_ok.size else float("nan")
    out["kl_unresolved_states"] = float(kl.size - kl_ok.size)

    out["n_gap_states"] = float(m_gap)
    out["n_gap_actions"] = float(n_gap_actions)
    out["n_kl_states"] = float(m_kl)
    out["n_kl_samples"] = float(n_kl_samples)
    return out


def policy_param_count(config, obs_size: int, act_size: int) -> int:
    """Policy parameters of a run config (`Config` or its dict) at these sizes: the paper's
    NF/SAC ratio column is policy_param_count(nf) / policy_param_count(sac)."""
    from nfsac_jax.config import Config
    from nfsac_jax.policy import make_policy

    if not isinstance(config, (Config, dict)):
        raise ValueError(f"config: expected a Config or a dict of its fields, got {_checks.describe(config)}")
    obs_size = _checks.check_int(obs_size, "obs_size", 1)
    act_size = _checks.check_int(act_size, "act_size", 1)
    cfg = Config.from_dict(config) if isinstance(config, dict) else config
    # shapes only: eval_shape traces the init and runs nothing
    policy = make_policy(cfg, act_size)
    return count_params(jax.eval_shape(lambda key: policy.init(key, obs_size), jax.random.PRNGKey(0)))
