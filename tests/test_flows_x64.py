"""Flow log-dets against autodiff Jacobians in float64 (jax.enable_x64 context, no subprocess), positivity
of the Jacobian determinant over the raw space, tight invertibility, and float32-vs-float64 log-dets
(no catastrophic cancellation in the float32 formulas)."""
from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from test_flows_helpers import CASES, N, as_jnp, fwd, fwd_jac, probe, raw_params, roundtrip_tolerance

EPS64 = float(np.finfo(np.float64).eps)
# IAF raws: weights up to scale / sqrt(fan_in) and biases up to scale; beyond ~5 the gates saturate
# below float64's range (s = sigmoid(-1000) = 0) and slogdet of the autodiff Jacobian is -inf.
SCALES = {"radial": (0.1, 1.0, 5.0, 20.0), "planar": (0.1, 1.0, 5.0, 20.0), "iaf": (0.1, 1.0, 3.0, 5.0)}


@pytest.fixture(autouse=True)
def _x64():
    with jax.enable_x64(True):
        yield


def _x(dim, seed, scale, dtype=np.float64):
    return jnp.asarray(np.random.default_rng(seed).normal(size=(N, dim)) * scale, dtype)


def _probe_at_outputs(kind, p, x):
    """probe() at y = f(x) (so its inverse is taken where the flow actually maps to)."""
    return probe(kind, p, fwd(kind, p, x)[0])


@pytest.mark.parametrize("kind,dim", CASES)
def test_logdet_equals_slogdet_of_jacobian_x64(kind, dim):
    rng = np.random.default_rng(1000 + dim)
    for scale in SCALES[kind]:
        for rep, xs in enumerate((0.3, 1.0, 5.0)):
            p = as_jnp(raw_params(kind, dim, scale, rng, dtype=np.float64))
            x = _x(dim, rep, xs)
            if kind == "iaf":   # J at x itself (an IAF inverse may not recover x at saturated gates)
                _, ld, jac = fwd_jac(kind, p, x)
            else:               # J at f^-1(x): one compiled probe serves several tests
                r = probe(kind, p, x)
                ld, jac = r["ldi"], r["jac"]
            assert ld.dtype == jnp.float64
            jac, ld = np.asarray(jac), np.asarray(ld)
            sign, ref = np.linalg.slogdet(jac)
            if kind == "iaf" and scale > 1.0:
                # saturated gates make J (lower triangular, natural order) so badly scaled that LU with
                # pivoting is the less accurate reference (its det can even underflow): use the exact
                # triangular determinant, positive since every diagonal entry is
                np.testing.assert_array_equal(jac, np.tril(jac))
                diag = np.diagonal(jac, axis1=-2, axis2=-1)
                assert np.all(diag > 0)
                ref_tri = np.sum(np.log(diag), axis=-1)
                np.testing.assert_allclose(ld, ref_tri, rtol=1e-9, atol=1e-9 * dim, err_msg=f"scale={scale}")
            else:
                assert np.all(sign > 0), (scale, xs)                # det J > 0 for every raw value
                np.testing.assert_allclose(ld, ref, rtol=1e-9, atol=1e-9 * dim, err_msg=f"scale={scale} xs={xs}")


@pytest.mark.parametrize("kind,dim", CASES)
def test_invertibility_tight_x64(kind, dim):
    rng = np.random.default_rng(2000 + dim)
    for scale in SCALES[kind]:
        # IAF: with saturated gates and large inputs, y_i = s x_i + (1 - s) m rounds s x_i away even
        # in float64 (then no inverse can recover x_i); keep IAF inputs moderate
        for rep, xs in enumerate((0.1, 1.0, 10.0) if kind != "iaf" else (0.1, 0.5, 1.0)):
            p = as_jnp(raw_params(kind, dim, scale, rng, dtype=np.float64))
            x = _x(dim, 10 + rep, xs)
            r = _probe_at_outputs(kind, p, x) if kind == "iaf" else probe(kind, p, x)
            y = fwd(kind, p, x)[0] if kind == "iaf" else x
            err = np.max(np.abs(np.asarray(r["yi"] - y)), axis=-1)
            tol = roundtrip_tolerance(np.asarray(y), np.asarray(r["xi"]), np.asarray(r["jnorm"]), p, kind, EPS64)
            assert np.all(err <= tol), (scale, xs, float(np.max(err / tol)))
            np.testing.assert_allclose(r["ild"], -r["ldi"], rtol=1e-7, atol=1e-7)


@pytest.mark.parametrize("kind,dim", CASES)
def test_float32_logdet_close_to_float64(kind, dim):
    """The float32 formulas lose no more than input rounding allows, at raw values up to 20."""
    rng = np.random.default_rng(3000 + dim)
    for scale in SCALES[kind]:
        p32 = as_jnp(raw_params(kind, dim, scale, rng, dtype=np.float32))
        p64 = jax.tree_util.tree_map(lambda a: jnp.asarray(np.asarray(a), jnp.float64), p32)
        x32 = _x(dim, 5, 3.0, np.float32)
        y32, ld32 = fwd(kind, p32, x32)
        y64, ld64 = fwd(kind, p64, jnp.asarray(np.asarray(x32), jnp.float64))
        assert ld32.dtype == jnp.float32 and ld64.dtype == jnp.float64
        ld32, ld64 = np.asarray(ld32, np.float64), np.asarray(ld64)
        np.testing.assert_allclose(ld32, ld64, rtol=1e-4, atol=1e-4, err_msg=f"scale={scale}")
