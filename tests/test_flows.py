"""Flow bijectors in float32: API contract, errors, invertibility, log-dets, gradients, jit/vmap/grad,
chains (order), IAF masks and conditioning, distrax.Transformed, density normalisation, squash, Flax."""
from __future__ import annotations

import functools

import distrax
import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from nfsac_jax import flows
from test_flows_helpers import (CASES, DIMS, N, as_jnp, fwd, inv, probe, raw_params, roundtrip_tolerance,
                                tjit)

EPS32 = float(np.finfo(np.float32).eps)
KEY = jax.random.PRNGKey(0)


def _x(dim, n=N, seed=1, scale=1.0):
    return jnp.asarray(np.random.default_rng(seed).normal(size=(n, dim)) * scale, jnp.float32)


# ----------------------------------------------------------------------------------------- API, init

def test_public_api():
    assert flows.KINDS == ("radial", "planar", "iaf")
    for name in ("init", "make", "init_chain", "make_chain", "chain_forward", "chain_inverse", "FlowChain"):
        assert callable(getattr(flows, name))
    bij = flows.make("radial", flows.init("radial", KEY, 3))
    assert isinstance(bij, distrax.Bijector)
    assert bij.event_ndims_in == 1 and bij.event_ndims_out == 1
    cp = flows.init_chain(["radial", "planar"], KEY, 3)
    assert isinstance(cp, list) and len(cp) == 2
    assert isinstance(flows.make_chain(["radial", "planar"], cp), distrax.Bijector)


def test_each_kind_hands_its_pure_functions_to_the_base_class():
    from nfsac_jax.flows import _common, iaf, planar, radial

    mods = {"radial": radial, "planar": planar, "iaf": iaf}
    assert set(_common._PURE) == set(flows.KINDS)
    for kind, mod in mods.items():
        assert _common._PURE[kind] == (mod.forward, mod.inverse)
        params = flows.init(kind, KEY, 3)
        x = jax.random.normal(KEY, (4, 3))
        y, ld = flows.make(kind, params).forward_and_log_det(x)
        y2, ld2 = mod.forward(params, x)
        np.testing.assert_array_equal(np.asarray(y), np.asarray(y2))
        np.testing.assert_array_equal(np.asarray(ld), np.asarray(ld2))
    with pytest.raises(ValueError, match="kind: unknown flow 'sylvester'; allowed: radial, planar, iaf"):
        _common.register("sylvester", radial.forward, radial.inverse)


@pytest.mark.parametrize("kind,dim", CASES)
def test_init_near_identity_not_zero(kind, dim):
    p = flows.init(kind, KEY, dim)
    leaves = jax.tree_util.tree_leaves(p)
    assert all(leaf.dtype == jnp.float32 for leaf in leaves)
    assert any(float(jnp.max(jnp.abs(leaf))) > 0 for leaf in leaves)
    x = _x(dim)
    r = probe(kind, p, x)
    y, ld = r["y"], r["ld"]
    assert y.dtype == jnp.float32 and ld.dtype == jnp.float32 and ld.shape == (N,)
    rel = float(jnp.max(jnp.linalg.norm(y - x, axis=-1) / (1 + jnp.linalg.norm(x, axis=-1))))
    assert 0 < rel < 0.05, rel
    assert float(jnp.max(jnp.abs(ld))) < 0.02 * dim + 0.02
    # a different key gives different parameters
    q = flows.init(kind, jax.random.PRNGKey(1), dim)
    assert any(not np.allclose(a, b) for a, b in zip(jax.tree_util.tree_leaves(p), jax.tree_util.tree_leaves(q)))


# ------------------------------------------------------------------------------------------- errors

def test_errors_unknown_kind_and_dim():
    with pytest.raises(ValueError, match=r"kind: unknown flow 'foo'; allowed: radial, planar, iaf"):
        flows.init("foo", KEY, 3)
    with pytest.raises(ValueError, match="kind: unknown flow 'foo'"):
        flows.make("foo", {})
    with pytest.raises(ValueError, match="kind: unknown flow 'foo'"):
        flows.init_chain(["radial", "foo"], KEY, 3)
    with pytest.raises(ValueError, match="kind: unknown flow"):
        flows.make_chain(["foo"], [{}])
    for kind in flows.KINDS:
        with pytest.raises(ValueError, match="dim: expected an integer >= "):
            flows.init(kind, KEY, 0)
        with pytest.raises(ValueError, match="dim"):
            flows.init(kind, KEY, 2.5)
    with pytest.raises(ValueError, match="iaf dim: expected an integer >= 2"):
        flows.init("iaf", KEY, 1)
    with pytest.raises(ValueError, match="iaf dim"):
        flows.init_chain(["radial", "iaf"], KEY, 1)
    with pytest.raises(ValueError, match="kinds: expected a list"):
        flows.init_chain("radial", KEY, 3)


def test_errors_bad_params():
    p = flows.init("radial", KEY, 3)
    with pytest.raises(ValueError, match=r"radial params\['alpha_raw'\]: expected shape \(\), got \(2,\)"):
        flows.make("radial", {**p, "alpha_raw": jnp.zeros(2)})
    with pytest.raises(ValueError, match=r"radial params: missing 'beta_raw'"):
        flows.make("radial", {"z0": p["z0"], "alpha_raw": p["alpha_raw"]})
    with pytest.raises(ValueError, match=r"radial params: unexpected 'zz'"):
        flows.make("radial", {**p, "zz": 1.0})
    q = flows.init("planar", KEY, 3)
    with pytest.raises(ValueError, match=r"planar params\['u'\]: expected shape \(3,\), got \(4,\)"):
        flows.make("planar", {**q, "u": jnp.zeros(4)})
    with pytest.raises(ValueError, match=r"planar params\['w'\]"):
        flows.make("planar", {**q, "w": jnp.zeros((3, 1))})
    r = flows.init("iaf", KEY, 3)
    with pytest.raises(ValueError, match=r"iaf params\['w1'\]: expected shape \(12, width\)"):
        flows.make("iaf", {**r, "w1": jnp.zeros((5, 6))})
    with pytest.raises(ValueError, match=r"iaf params\['b0'\]"):
        flows.make("iaf", {**r, "b0": jnp.zeros(3)})
    with pytest.raises(ValueError, match=r"iaf params\['w1'\]: expected 6 outputs"):
        flows.make("iaf", {**r, "w1": jnp.zeros((12, 5)), "b1": jnp.zeros(5)})
    with pytest.raises(ValueError, match="radial params: expected a dict"):
        flows.make("radial", [1, 2])
    # the wrong kind's parameters
    with pytest.raises(ValueError, match="planar params: missing"):
        flows.make("planar", p)


def test_errors_inputs_options_chains():
    p = flows.init("radial", KEY, 3)
    with pytest.raises(ValueError, match=r"radial x: expected shape \[\.\.\., 3\], got \[2, 4\]"):
        flows.make("radial", p).forward(jnp.zeros((2, 4)))
    with pytest.raises(ValueError, match=r"radial y: expected shape \[\.\.\., 3\]"):
        flows.make("radial", p).inverse(jnp.zeros((2, 4)))
    with pytest.raises(ValueError, match="radial options: unknown 'hidden'; allowed: scale, dtype"):
        flows.init("radial", KEY, 3, hidden=(4,))
    with pytest.raises(ValueError, match="radial make options: unknown 'context'"):
        flows.make("radial", p, context=jnp.zeros(2))
    with pytest.raises(ValueError, match="iaf hidden"):
        flows.init("iaf", KEY, 3, hidden=(0,))
    with pytest.raises(ValueError, match="iaf cond_dim"):
        flows.init("iaf", KEY, 3, cond_dim=-1)
    with pytest.raises(ValueError, match="init_chain options: 'hidden' not accepted by any of radial, planar"):
        flows.init_chain(["radial", "planar"], KEY, 3, hidden=(4,))
    cp = flows.init_chain(["radial", "planar"], KEY, 3)
    with pytest.raises(ValueError, match="cparams: expected a list of 2 per-flow params"):
        flows.make_chain(["radial", "planar"], cp[:1])
    with pytest.raises(ValueError, match=r"cparams\[1\]: planar params: missing"):
        flows.make_chain(["radial", "planar"], [cp[0], cp[0]])
    with pytest.raises(ValueError, match="same dim"):
        flows.make_chain(["radial", "radial"], [cp[0], flows.init("radial", KEY, 4)])
    with pytest.raises(ValueError, match=r"chain x: expected shape \[\.\.\., 3\]"):
        flows.chain_forward(["radial", "planar"], cp, jnp.zeros((2, 5)))
    with pytest.raises(ValueError, match="context: no flow of this chain takes a conditioning input"):
        flows.chain_forward(["radial", "planar"], cp, jnp.zeros((2, 3)), context=jnp.zeros((2, 2)))
    ic = flows.init("iaf", KEY, 3, cond_dim=2)
    with pytest.raises(ValueError, match="iaf context: this IAF is conditioned"):
        flows.make("iaf", ic)
    with pytest.raises(ValueError, match=r"iaf context: expected shape \[\.\.\., 2\]"):
        flows.make("iaf", ic, context=jnp.zeros((4, 3)))
    with pytest.raises(ValueError, match="iaf context: this IAF has no conditioning input"):
        flows.make("iaf", flows.init("iaf", KEY, 3), context=jnp.zeros(2))
    with pytest.raises(ValueError, match="iaf order"):
        flows.make("iaf", flows.init("iaf", KEY, 3), order=(0, 0, 1))
    with pytest.raises(ValueError, match="a chain needs at least one flow"):
        flows.make_chain([], [])


# ------------------------------------------------------------------------- invertibility, log-dets

def _all_finite(tree):
    return all(bool(jnp.all(jnp.isfinite(leaf))) for leaf in jax.tree_util.tree_leaves(tree))


@pytest.mark.parametrize("kind,dim", CASES)
def test_roundtrip_moderate_tight(kind, dim):
    rng = np.random.default_rng(dim)
    for scale in (0.1, 1.0):
        p = as_jnp(raw_params(kind, dim, scale, rng))
        x = _x(dim, seed=2, scale=2.0)
        r = probe(kind, p, x)
        tol = 1e-5 * (1 + float(jnp.max(jnp.abs(x))))
        np.testing.assert_allclose(r["yi"], x, atol=tol, rtol=0)        # f(f^-1(y)) == y
        np.testing.assert_allclose(r["ild"], -r["ldi"], atol=1e-4, rtol=1e-4)
        np.testing.assert_allclose(r["xf"], x, atol=2 * tol, rtol=0)    # f^-1(f(x)) == x
        np.testing.assert_allclose(r["ildf"], -r["ld"], atol=1e-4, rtol=1e-4)


@pytest.mark.parametrize("kind,dim", CASES)
def test_roundtrip_extreme_within_rounding(kind, dim):
    """|raw| up to 20: f(f^-1(y)) == y up to what float32 rounding of the exact inverse allows.

    IAF: raw weights up to 1.5 / sqrt(fan_in) and y = f(x); with saturated gates (s ~ 0) f itself
    rounds x away in float32, so no inverse can recover it (tests_x64 covers larger IAF raws)."""
    rng = np.random.default_rng(100 + dim)
    scales = (5.0, 20.0) if kind != "iaf" else (1.0, 1.5)
    for scale in scales:
        for rep in range(3):
            p = as_jnp(raw_params(kind, dim, scale, rng))
            x = _x(dim, seed=rep, scale=[0.1, 1.0, 10.0][rep])
            if kind == "iaf":
                # an IAF inverse divides by s once per dimension: use outputs y = f(x) of the flow
                x = fwd(kind, p, x)[0]
            r = probe(kind, p, x)
            y, xinv, back, jn, ild = x, r["xi"], r["yi"], r["jnorm"], r["ild"]
            assert np.all(np.isfinite(np.asarray(xinv))) and np.all(np.isfinite(np.asarray(ild)))
            err = np.max(np.abs(np.asarray(back - y)), axis=-1)
            tol = roundtrip_tolerance(np.asarray(y), np.asarray(xinv), np.asarray(jn), p, kind, EPS32)
            assert np.all(err <= tol), (scale, rep, float(np.max(err / tol)))
            assert np.all(np.isfinite(np.asarray(r["ld"])))


@pytest.mark.parametrize("kind,dim", CASES)
def test_logdet_matches_jacobian_float32(kind, dim):
    rng = np.random.default_rng(7 * dim)
    for scale in (0.1, 1.0, 3.0):
        p = as_jnp(raw_params(kind, dim, scale, rng))
        r = probe(kind, p, _x(dim, seed=3))   # the Jacobian is taken at xi = f^-1(x)
        sign, ref = jnp.linalg.slogdet(r["jac"])
        assert np.all(np.asarray(sign) > 0)
        np.testing.assert_allclose(r["ldi"], ref, atol=2e-4 * dim, rtol=1e-4)


@pytest.mark.parametrize("kind,dim", CASES)
def test_logdet_and_gradients_finite(kind, dim):
    """Log-dets finite for raw values up to 20 (IAF: every weight up to 20 / sqrt(fan_in)) and inputs
    up to 30; gradients w.r.t. parameters and inputs finite wherever the inverse is representable."""
    rng = np.random.default_rng(11 + dim)
    for scale in (0.1, 1.0, 5.0, 20.0):
        for xs in (0.0, 1.0, 30.0):
            p = as_jnp(raw_params(kind, dim, scale, rng))
            r = probe(kind, p, _x(dim, seed=4, scale=xs))
            assert np.all(np.isfinite(np.asarray(r["y"]))) and np.all(np.isfinite(np.asarray(r["ld"])))
            if kind != "iaf" or scale <= 1.0:
                assert _all_finite(r["gp"]) and _all_finite(r["gx"]), (scale, xs)


@pytest.mark.parametrize("dim", DIMS["radial"])
def test_radial_at_center(dim):
    """z = z0 exactly: finite value and gradients; y = z0, logdet = d log(sb / alpha), J = (sb / alpha) I."""
    p = flows.init("radial", KEY, dim, scale=0.5)
    x = jnp.broadcast_to(p["z0"], (N, dim))
    r = probe("radial", p, x)
    np.testing.assert_allclose(r["y"], x, atol=1e-6)
    alpha, sb = jax.nn.softplus(p["alpha_raw"]), jax.nn.softplus(p["beta_raw"])
    np.testing.assert_allclose(r["ld"], dim * (jnp.log(sb) - jnp.log(alpha)), atol=1e-5)
    assert _all_finite(r["gp"]) and _all_finite(r["gx"])
    np.testing.assert_allclose(r["jac"][0], (sb / alpha) * jnp.eye(dim), atol=1e-5)
    np.testing.assert_allclose(r["xi"], x, atol=1e-6)


def test_extreme_raw_values_by_hand():
    """Corners of the raw space: radial alpha/beta raw at +-20, planar w.u at +-large."""
    x = _x(3, 16, seed=5)
    for ar in (-20.0, 0.0, 20.0):
        for br in (-20.0, 0.0, 20.0):
            p = {"z0": jnp.array([0.3, -0.2, 0.1]), "alpha_raw": jnp.asarray(ar), "beta_raw": jnp.asarray(br)}
            y, ld = fwd("radial", p, x)
            assert np.all(np.isfinite(np.asarray(ld)))
            with jax.enable_x64(True):
                p64 = as_jnp(jax.tree_util.tree_map(np.asarray, p), jnp.float64)
                y64, ld64 = fwd("radial", p64, jnp.asarray(np.asarray(x), jnp.float64))
            # no catastrophic cancellation: float32 log-det close to the float64 one
            np.testing.assert_allclose(ld, ld64, rtol=1e-5, atol=1e-5)
            np.testing.assert_allclose(y, y64, rtol=1e-5, atol=1e-5)
    for wu_sign in (-1.0, 1.0):
        w = jnp.array([2.0, -1.0, 0.5])
        p = {"w": w, "u": wu_sign * 20.0 * w, "b": jnp.asarray(0.3)}
        y, ld = fwd("planar", p, x)
        assert np.all(np.isfinite(np.asarray(ld)))
        xb, ild = inv("planar", p, y)
        assert np.all(np.isfinite(np.asarray(xb)))
    # planar with w = 0: guarded, u_hat = u, identity-plus-shift
    p = {"w": jnp.zeros(3), "u": jnp.ones(3), "b": jnp.asarray(0.5)}
    y, ld = fwd("planar", p, x)
    np.testing.assert_allclose(y, x + jnp.tanh(0.5), atol=1e-6)
    np.testing.assert_allclose(ld, 0.0, atol=1e-7)
    xb, _ = inv("planar", p, y)
    np.testing.assert_allclose(xb, x, atol=1e-6)


# ----------------------------------------------------------------------- jit, vmap, grad, batching

@pytest.mark.parametrize("kind", flows.KINDS)
def test_batch_shapes(kind):
    p = flows.init(kind, KEY, 3)
    for shape in [(3,), (2, 4, 3)]:
        x = jnp.ones(shape) * 0.3
        y, ld = fwd(kind, p, x)
        assert y.shape == shape and ld.shape == shape[:-1]
        xb, ild = inv(kind, p, y)
        assert xb.shape == shape and ild.shape == shape[:-1]
    # per-sample results do not depend on the batch
    x = _x(3, 8)[:6].reshape(2, 3, 3)
    y, ld = fwd(kind, p, x.reshape(2, 3, 3))
    y, ld = y.reshape(6, 3), ld.reshape(6)
    y0, ld0 = fwd(kind, p, x.reshape(6, 3)[2])
    np.testing.assert_allclose(y[2], y0, atol=1e-6)
    np.testing.assert_allclose(ld[2], ld0, atol=1e-6)


def test_jit_vmap_grad_over_params():
    """vmap over stacked parameters (as for vmapped seeds), grad through the chain, bijector through jit."""
    kinds = ("radial", "planar", "iaf")
    keys = jax.random.split(KEY, 3)
    x = _x(4, 8)

    def loss(cp):
        y, ld = flows.chain_forward(kinds, cp, x)
        return jnp.mean(jnp.sum(y ** 2, -1) - ld)

    @tjit
    def run(keys, x):
        stacked = jax.vmap(lambda k: flows.init_chain(list(kinds), k, 4, scale=0.3))(keys)
        ys, lds = jax.vmap(lambda cp: flows.chain_forward(kinds, cp, x))(stacked)
        yd, ldd = jax.vmap(lambda cp: flows.make_chain(list(kinds), cp).forward_and_log_det(x))(stacked)
        one = jax.tree_util.tree_map(lambda a: a[1], stacked)
        y1, ld1 = flows.make_chain(list(kinds), one).forward_and_log_det(x)
        g = jax.vmap(jax.grad(loss))(stacked)
        return stacked, ys, lds, yd, ldd, y1, ld1, g

    stacked, ys, lds, yd, ldd, y1, ld1, g = run(keys, x)
    np.testing.assert_allclose(ys, yd, atol=1e-6)
    np.testing.assert_allclose(lds, ldd, atol=1e-6)
    np.testing.assert_allclose(ys[1], y1, atol=1e-5)
    np.testing.assert_allclose(lds[1], ld1, atol=1e-5)
    assert not np.allclose(ys[0], ys[1], atol=1e-4)      # different seeds, different flows
    assert _all_finite(g)
    assert jax.tree_util.tree_structure(g) == jax.tree_util.tree_structure(stacked)
    # the bijector object itself passes through jit as an argument
    bij = flows.make_chain(list(kinds), jax.tree_util.tree_map(lambda a: a[0], stacked))
    y0 = tjit(lambda b, x: b.forward(x))(bij, x)
    np.testing.assert_allclose(y0, ys[0], atol=1e-5)


# ------------------------------------------------------------------------------------------ chains

def test_chain_order_and_fast_path_agree():
    kinds = ["radial", "planar", "iaf", "iaf"]
    cp = [as_jnp(raw_params(k, 3, 1.0, np.random.default_rng(i))) if k != "iaf" else
          flows.init("iaf", jax.random.PRNGKey(i), 3, scale=0.5, logit_bias=0.0) for i, k in enumerate(kinds)]
    x = _x(3, 10)

    @tjit
    def run(cp, x):
        # manual composition: kinds[0] first; IAF layers alternate natural / reversed
        h, total = x, 0.0
        for k, p, order in zip(kinds, cp, [None, None, "natural", "reversed"]):
            bij = flows.make(k, p, order=order) if k == "iaf" else flows.make(k, p)
            h, ld = bij.forward_and_log_det(h)
            total = total + ld
        chain = flows.make_chain(kinds, cp)
        y, ld = chain.forward_and_log_det(x)
        yf, ldf = flows.chain_forward(kinds, cp, x)
        rev = flows.make_chain(kinds[::-1], cp[::-1]).forward(x)
        xb, ild = chain.inverse_and_log_det(y)
        xc, ildc = flows.chain_inverse(kinds, cp, y)
        return h, total, y, ld, yf, ldf, rev, xb, ild, xc, ildc

    h, total, y, ld, yf, ldf, rev, xb, ild, xc, ildc = run(cp, x)
    np.testing.assert_allclose(y, h, atol=1e-5)
    np.testing.assert_allclose(ld, total, atol=1e-5)
    np.testing.assert_allclose(yf, y, atol=1e-6)
    np.testing.assert_allclose(ldf, ld, atol=1e-6)
    assert not np.allclose(rev, y, atol=1e-3)            # the order matters
    np.testing.assert_allclose(xb, x, atol=1e-4)
    np.testing.assert_allclose(ild, -ld, atol=1e-4)
    np.testing.assert_allclose(xc, xb, atol=1e-6)
    np.testing.assert_allclose(ildc, ild, atol=1e-6)
    assert flows.iaf_orders(kinds) == [None, None, "natural", "reversed"]


def test_iaf_masks_autoregressive_and_alternating():
    dim = 5
    cp = flows.init_chain(["iaf", "iaf"], KEY, dim, scale=1.0, logit_bias=0.0)
    x = _x(dim, 1)[0]
    perm = (2, 0, 4, 1, 3)

    @tjit
    def jacs(cp, x):
        j0 = jax.jacfwd(flows.make("iaf", cp[0], order="natural").forward)(x)
        j1 = jax.jacfwd(flows.make("iaf", cp[1], order="reversed").forward)(x)
        jp = jax.jacfwd(flows.make("iaf", cp[0], order=perm).forward)(x)
        # the chain's own layers: what make_chain does with two IAFs
        jc = jax.jacfwd(lambda v: flows.chain_forward(["iaf", "iaf"], [cp[1], cp[1]], v)[0])(x)
        return j0, j1, jp, jc

    j0, j1, jp, jc = map(np.asarray, jacs(cp, x))
    for J, tri in ((j0, np.tril), (j1, np.triu)):
        np.testing.assert_array_equal(J, tri(J))          # triangular in the layer's order
        assert np.all(np.abs(np.diag(J)) > 0)
        off = J - np.diag(np.diag(J))
        assert np.count_nonzero(np.abs(off) > 1e-6) > 0    # and genuinely autoregressive
    # a general permutation: y[perm[k]] depends on x[perm[:k+1]] only
    Jp = jp[np.ix_(perm, perm)]
    np.testing.assert_array_equal(Jp, np.tril(Jp))
    # alternating orders in a chain: the composition is no longer triangular either way
    assert np.count_nonzero(np.abs(np.triu(jc, 1)) > 1e-6) and np.count_nonzero(np.abs(np.tril(jc, -1)) > 1e-6)
    # masks: hidden deg_out >= deg_in, output deg_out > deg_in
    mk = flows.iaf.masks(3, (4,), (0, 1, 2))
    np.testing.assert_array_equal(mk[0], [[1, 1, 1, 1], [0, 1, 0, 1], [0, 0, 0, 0]])
    np.testing.assert_array_equal(mk[1][:, :3], [[0, 1, 1], [0, 0, 1], [0, 1, 1], [0, 0, 1]])
    np.testing.assert_array_equal(mk[1][:, 3:], mk[1][:, :3])


def test_iaf_context():
    dim, cond = 4, 3
    p = flows.init("iaf", KEY, dim, cond_dim=cond, scale=1.0, logit_bias=0.0)
    x = _x(dim, 6)
    c = _x(cond, 6, seed=9)
    kinds = ["radial", "iaf", "iaf"]
    cp = flows.init_chain(kinds, KEY, dim, cond_dim=cond)

    @tjit
    def run(p, cp, x, c):
        bij = flows.make("iaf", p, context=c)
        y, ld = bij.forward_and_log_det(x)
        y_other = flows.make("iaf", p, context=c + 1.0).forward(x)
        J = jax.jacfwd(lambda v: flows.make("iaf", p, context=c[0]).forward(v))(x[0])
        xb, ild = bij.inverse_and_log_det(y)
        y1 = flows.make("iaf", p, context=c[0]).forward(x)
        ys, lds = bij.forward_and_log_det(jnp.broadcast_to(x, (2, 6, dim)))
        yc, ldc = flows.chain_forward(kinds, cp, x, context=c)
        yd, ldd = flows.make_chain(kinds, cp, context=c).forward_and_log_det(x)
        xc, _ = flows.chain_inverse(kinds, cp, yc, context=c)
        return y, ld, y_other, J, xb, ild, y1, ys, lds, yc, ldc, yd, ldd, xc

    y, ld, y_other, J, xb, ild, y1, ys, lds, yc, ldc, yd, ldd, xc = run(p, cp, x, c)
    assert not np.allclose(y, y_other, atol=1e-4)        # the context matters...
    J = np.asarray(J)
    np.testing.assert_array_equal(J, np.tril(J))         # ...without breaking the autoregressive mask
    np.testing.assert_allclose(xb, x, atol=1e-5)
    np.testing.assert_allclose(ild, -ld, atol=1e-5)
    # broadcasting: one context for a batch of samples, and sample axes in front of a context batch
    assert y1.shape == x.shape
    assert ys.shape == (2, 6, dim) and lds.shape == (2, 6)
    np.testing.assert_allclose(ys[1], y, atol=1e-6)
    # chains pass the context to their conditioned IAF layers
    np.testing.assert_allclose(yc, yd, atol=1e-6)
    np.testing.assert_allclose(ldc, ldd, atol=1e-6)
    np.testing.assert_allclose(xc, x, atol=1e-5)
    with pytest.raises(ValueError, match="conditioned"):
        flows.chain_forward(kinds, cp, x)


# ------------------------------------------------------------------------ distributions, densities

def _moderate_chain(kind, dim, seed=0):
    kinds = [kind, kind]
    rng = np.random.default_rng(seed)
    if kind == "iaf":
        cp = [flows.init("iaf", jax.random.PRNGKey(seed + i), dim, hidden=(8,), scale=1.0, logit_bias=-1.0)
              for i in range(2)]
    else:
        cp = [as_jnp(raw_params(kind, dim, 1.0, rng)) for _ in range(2)]
    return kinds, cp


@pytest.mark.parametrize("kind", flows.KINDS)
def test_transformed_sample_and_log_prob(kind):
    dim = 3
    kinds, cp = _moderate_chain(kind, dim)

    @tjit
    def run(cp, key):
        dist = distrax.Transformed(distrax.MultivariateNormalDiag(jnp.zeros(dim), jnp.ones(dim)),
                                   flows.make_chain(kinds, cp))
        s, lp = dist.sample_and_log_prob(seed=key, sample_shape=(128,))
        return s, lp, dist.log_prob(s)

    s, lp, lp2 = run(cp, KEY)
    assert s.shape == (128, dim) and lp.shape == (128,)
    np.testing.assert_allclose(lp, lp2, atol=2e-4, rtol=1e-5)

    @tjit
    def by_hand(cp, eps):
        # the change of variables by hand with the fast path
        y, ld = flows.chain_forward(kinds, cp, eps)
        base = distrax.MultivariateNormalDiag(jnp.zeros(dim), jnp.ones(dim))
        dist = distrax.Transformed(base, flows.make_chain(kinds, cp))
        return dist.log_prob(y), base.log_prob(eps) - ld

    a, b = by_hand(cp, jax.random.normal(jax.random.PRNGKey(3), (128, dim)))
    np.testing.assert_allclose(a, b, atol=2e-4, rtol=1e-5)


@pytest.mark.parametrize("kind", flows.KINDS)
def test_density_integrates_to_one_2d(kind):
    kinds, cp = _moderate_chain(kind, 2, seed=3)
    lim, n = 9.0, 451
    g = np.linspace(-lim, lim, n, dtype=np.float32)
    grid = jnp.asarray(np.stack(np.meshgrid(g, g, indexing="ij"), -1).reshape(-1, 2))

    @tjit
    def log_prob(cp, y):
        dist = distrax.Transformed(distrax.MultivariateNormalDiag(jnp.zeros(2), jnp.ones(2)),
                                   flows.make_chain(kinds, cp))
        return dist.log_prob(y)

    dens = np.exp(np.asarray(log_prob(cp, grid), np.float64))
    cell = (g[1] - g[0]) ** 2
    total = float(dens.sum() * cell)
    assert abs(total - 1.0) < 0.01, total
    # the flow moved the density: not simply the base
    base = np.exp(-0.5 * np.sum(np.asarray(grid, np.float64) ** 2, -1)) / (2 * np.pi)
    assert np.abs(dens - base).sum() * cell > 0.05


# ------------------------------------------------------------------------------------------ squash

def test_tanh_squash_stable_and_consistent():
    x = jnp.array([[-30.0, -5.0, -0.3, 0.0, 0.7, 4.0, 30.0]])
    y, ld = tjit(flows.tanh_forward)(x)
    el = tjit(flows.tanh_log_det_elementwise)(x)
    assert np.all(np.isfinite(np.asarray(el)))
    with jax.enable_x64(True):
        x64 = jnp.asarray(np.asarray(x), jnp.float64)
        ref = jnp.log1p(-jnp.tanh(x64) ** 2)
        ref = jnp.where(jnp.abs(x64) > 15, 2 * (np.log(2) - jnp.abs(x64)), ref)
    np.testing.assert_allclose(el, ref, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(ld, jnp.sum(el, -1), rtol=1e-6)
    # tanh bijector inside distrax matches the autodiff Jacobian
    xm = _x(3, 4)

    @tjit
    def run(xm):
        sq = flows.TanhSquash()
        _, ldm = sq.forward_and_log_det(xm)
        ref = jnp.linalg.slogdet(jax.vmap(jax.jacfwd(jnp.tanh))(xm))[1]
        return ldm, ref, sq.inverse_and_log_det(jnp.tanh(xm))

    ldm, ref, (xi, ildi) = run(xm)
    np.testing.assert_allclose(ldm, ref, atol=1e-5)
    np.testing.assert_allclose(xi, xm, atol=1e-4)
    np.testing.assert_allclose(ildi, -ldm, atol=1e-4)
    # the clipped inverse stays finite at +-1
    xe, lde = tjit(flows.tanh_inverse)(jnp.array([[-1.0, 1.0, 0.0]]))
    assert np.all(np.isfinite(np.asarray(xe))) and np.all(np.isfinite(np.asarray(lde)))


def test_diag_affine():
    mean = jnp.array([0.5, -1.0, 2.0])
    log_scale = jnp.array([0.1, -2.0, 1.0])
    x = _x(3, 5)
    kinds = ["radial", "planar"]
    cp = flows.init_chain(kinds, KEY, 3)

    @tjit
    def run(x):
        outs = []
        for bij in (flows.DiagAffine(mean, log_scale=log_scale), flows.DiagAffine(mean, scale=jnp.exp(log_scale))):
            y, ld = bij.forward_and_log_det(x)
            outs.append((y, ld) + bij.inverse_and_log_det(y))
        ls = jnp.stack([log_scale, 2 * log_scale])
        batched = flows.affine_forward(x[:2], mean, log_scale=ls)[1]
        # base + flows + squash composed as a policy would
        full = distrax.Chain([flows.TanhSquash(), flows.make_chain(kinds, cp),
                              flows.DiagAffine(mean, log_scale=log_scale)])
        a, lda = full.forward_and_log_det(x)
        z, ld1 = flows.affine_forward(x, mean, log_scale=log_scale)
        pre, ld2 = flows.chain_forward(kinds, cp, z)
        a2, ld3 = flows.tanh_forward(pre)
        return outs, batched, ls, (a, lda, a2, ld1 + ld2 + ld3)

    outs, batched, ls, (a, lda, a2, ldsum) = run(x)
    for y, ld, xb, ild in outs:
        np.testing.assert_allclose(y, mean + jnp.exp(log_scale) * x, atol=1e-6)
        np.testing.assert_allclose(ld, jnp.full(5, jnp.sum(log_scale)), atol=1e-6)
        np.testing.assert_allclose(xb, x, atol=1e-5)
        np.testing.assert_allclose(ild, -ld, atol=1e-6)
    np.testing.assert_allclose(batched, jnp.sum(ls, -1), atol=1e-6)   # state-dependent (batched) scales
    np.testing.assert_allclose(a, a2, atol=1e-6)
    np.testing.assert_allclose(lda, ldsum, atol=1e-5)
    with pytest.raises(ValueError, match="exactly one of scale or log_scale"):
        flows.DiagAffine(mean)


# -------------------------------------------------------------------------------------------- Flax

def test_flax_flow_chain():
    mod = flows.FlowChain(kinds=("radial",) * 4, dim=3)
    x = _x(3, 7)

    @tjit
    def run(x):
        variables = mod.init(KEY, x)
        y, ld = mod.apply(variables, x)
        cp = [variables["params"][f"flow_{i}"] for i in range(4)]
        yf, ldf = flows.chain_forward(["radial"] * 4, cp, x)
        xb, ild = mod.apply(variables, y, method=flows.FlowChain.inverse)
        return y, ld, yf, ldf, xb, ild

    y, ld, yf, ldf, xb, ild = run(x)
    assert y.shape == (7, 3) and ld.shape == (7,)
    np.testing.assert_allclose(y, yf, atol=1e-6)
    np.testing.assert_allclose(ld, ldf, atol=1e-6)
    np.testing.assert_allclose(xb, x, atol=1e-5)
    np.testing.assert_allclose(ild, -ld, atol=1e-5)

    class Policy(nn.Module):
        @nn.compact
        def __call__(self, s):
            mu = nn.Dense(4)(s)
            return flows.FlowChain(kinds=("iaf", "planar", "iaf"), dim=4, cond_dim=s.shape[-1],
                                   iaf_hidden=(16,))(mu, context=s)

    s = _x(5, 3)

    @tjit
    def run2(s):
        pv = Policy().init(KEY, s)
        a, lda = Policy().apply(pv, s)
        g = jax.grad(lambda v: jnp.sum(Policy().apply(v, s)[1]))(pv)
        return a, lda, g

    a, lda, g = run2(s)
    assert a.shape == (3, 4) and lda.shape == (3,)
    assert _all_finite(g)
    with pytest.raises(ValueError, match="kind: unknown flow 'nope'"):
        flows.FlowChain(kinds=("nope",), dim=2).init(KEY, jnp.zeros((1, 2)))
