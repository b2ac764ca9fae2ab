"""Hypothesis property tests: invertibility over the raw parameter space (|raw| <= 20), float32.

Every example reuses the compiled probes of test_flows_helpers (parameters are jit arguments, shapes
are fixed per (kind, dim)), so examples cost microseconds, not compilations.
"""
from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from hypothesis import HealthCheck, given, settings, strategies as st

from test_flows_helpers import CASES, N, as_jnp, fwd, probe, raw_params, roundtrip_tolerance

EPS32 = float(np.finfo(np.float32).eps)
SETTINGS = dict(deadline=None, max_examples=30, derandomize=True,
                suppress_health_check=[HealthCheck.too_slow])
raw = st.floats(-20.0, 20.0, allow_nan=False, width=32)


def _check_roundtrip(kind, p, y):
    r = probe(kind, p, y)
    x, yi, ild, ld = (np.asarray(r[k]) for k in ("xi", "yi", "ild", "ld"))
    assert np.all(np.isfinite(x)) and np.all(np.isfinite(ild)) and np.all(np.isfinite(ld))
    err = np.max(np.abs(yi - np.asarray(y)), axis=-1)
    tol = roundtrip_tolerance(np.asarray(y), x, np.asarray(r["jnorm"]), p, kind, EPS32)
    assert np.all(err <= tol), float(np.max(err / tol))
    return r


@settings(**SETTINGS)
@given(case=st.sampled_from(CASES), scale=st.floats(0.01, 20.0), seed=st.integers(0, 2 ** 31 - 1),
       xscale=st.sampled_from([0.1, 1.0, 10.0]))
def test_invertible_over_raw_space(case, scale, seed, xscale):
    kind, dim = case
    rng = np.random.default_rng(seed)
    if kind == "iaf":
        scale = min(scale, 1.5)   # float32 cannot hold x through saturated gates (see test_flows_x64)
    p = as_jnp(raw_params(kind, dim, scale, rng))
    y = jnp.asarray(rng.normal(size=(N, dim)) * xscale, jnp.float32)
    if kind == "iaf":
        y = fwd(kind, p, y)[0]
    r = _check_roundtrip(kind, p, y)
    if scale <= 2.0:
        np.testing.assert_allclose(r["ild"], -r["ldi"], atol=1e-3, rtol=1e-4)


@settings(**SETTINGS)
@given(alpha_raw=raw, beta_raw=raw, z0=st.lists(raw, min_size=5, max_size=5), seed=st.integers(0, 2 ** 31 - 1),
       xscale=st.sampled_from([0.01, 1.0, 30.0]))
def test_radial_invertible_any_raw(alpha_raw, beta_raw, z0, seed, xscale):
    """Each raw value chosen independently anywhere in [-20, 20], corners included."""
    p = {"z0": jnp.asarray(z0, jnp.float32), "alpha_raw": jnp.asarray(alpha_raw, jnp.float32),
         "beta_raw": jnp.asarray(beta_raw, jnp.float32)}
    rng = np.random.default_rng(seed)
    y = p["z0"] + jnp.asarray(rng.normal(size=(N, 5)) * xscale, jnp.float32)
    r = _check_roundtrip("radial", p, y)
    assert all(bool(jnp.all(jnp.isfinite(g))) for g in jax.tree_util.tree_leaves((r["gp"], r["gx"])))


@settings(**SETTINGS)
@given(w=st.lists(raw, min_size=5, max_size=5), u=st.lists(raw, min_size=5, max_size=5), b=raw,
       seed=st.integers(0, 2 ** 31 - 1), xscale=st.sampled_from([0.1, 1.0, 10.0]))
def test_planar_invertible_any_raw(w, u, b, seed, xscale):
    """Planar inverse (safeguarded Newton) is accurate for every raw value in [-20, 20]."""
    p = {"w": jnp.asarray(w, jnp.float32), "u": jnp.asarray(u, jnp.float32), "b": jnp.asarray(b, jnp.float32)}
    rng = np.random.default_rng(seed)
    y = jnp.asarray(rng.normal(size=(N, 5)) * xscale, jnp.float32)
    r = _check_roundtrip("planar", p, y)
    # and the other direction, f^-1(f(x)), stays finite, as do input gradients through both
    assert np.all(np.isfinite(np.asarray(r["xf"]))) and np.all(np.isfinite(np.asarray(r["gx"])))
