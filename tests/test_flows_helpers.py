"""Shared helpers for the flows tests (no tests here): raw-parameter generators and jitted wrappers.

Jitted functions take the parameters as arguments with the kind static, so each (kind, dim, dtype)
compiles once and every example of a test (hypothesis included) reuses it.
"""
from __future__ import annotations

import functools
import os

import jax
import jax.numpy as jnp
import numpy as np

from nfsac_jax import flows

DIMS = {"radial": (1, 2, 5, 17), "planar": (1, 2, 5, 17), "iaf": (2, 5, 17)}
CASES = [(k, d) for k in flows.KINDS for d in DIMS[k]]
# |raw| scales from small to extreme; IAF weights are further divided by sqrt(fan_in) (see raw_params)
SCALES = (0.1, 1.0, 5.0, 20.0)
IAF_HIDDEN = {2: (8,), 5: (12, 12), 17: (24,)}  # small MADEs keep the Jacobian tests quick


def template(kind, dim, cond_dim=0):
    opts = {}
    if kind == "iaf":
        opts = {"hidden": IAF_HIDDEN[dim], "cond_dim": cond_dim}
    return flows.init(kind, jax.random.PRNGKey(0), dim, **opts)


def raw_params(kind, dim, scale, rng, dtype=np.float32, cond_dim=0):
    """Raw parameters uniform in [-scale, scale] (IAF weights / sqrt(fan_in)), as numpy arrays."""
    out = {}
    for name, v in template(kind, dim, cond_dim).items():
        shape = np.shape(v)
        a = rng.uniform(-scale, scale, size=shape)
        if kind == "iaf" and name[0] in "wc":
            a = a / np.sqrt(shape[0])
        out[name] = np.asarray(a, dtype)
    return out


def as_jnp(params, dtype=None):
    return jax.tree_util.tree_map(lambda a: jnp.asarray(a, dtype), params)


# Test-only jits compile at XLA backend optimisation level 0: about half the compile time, the same
# float32/float64 semantics (only scheduling differs). NFSAC_TEST_XLA_OPT=default restores the default.
_OPTS = {} if os.environ.get("NFSAC_TEST_XLA_OPT") == "default" else {"xla_backend_optimization_level": 0}


def tjit(fun=None, **kwargs):
    """jax.jit for tests (see _OPTS); usable as @tjit, tjit(f) or functools.partial(tjit, ...)."""
    if fun is None:
        return functools.partial(tjit, **kwargs)
    return jax.jit(fun, compiler_options=_OPTS, **kwargs)


N = 32  # batch size of every probe: one compilation per (kind, dim, dtype)


@functools.partial(tjit, static_argnums=0)
def fwd(kind, p, x):
    return flows.make(kind, p).forward_and_log_det(x)


@functools.partial(tjit, static_argnums=0)
def inv(kind, p, y):
    return flows.make(kind, p).inverse_and_log_det(y)


@functools.partial(tjit, static_argnums=0)
def fwd_jac(kind, p, x):
    """(y, logdet, J_f(x)) at x: [N, dim]."""
    bij = flows.make(kind, p)
    y, ld = bij.forward_and_log_det(x)
    return y, ld, jax.vmap(jax.jacfwd(bij.forward))(x)


@functools.partial(tjit, static_argnums=0)
def probe(kind, p, x):
    """Everything the per-kind tests look at, in one compiled function. x: [N, dim].

    y, ld = f(x); xf, ildf = f^-1(y) (so xf ~ x); xi, ild = f^-1(x) (x taken as an output);
    yi, ldi = f(xi) (so yi ~ x); jac = J_f(xi) and jnorm = its Frobenius norm;
    gp, gx = gradients of a loss using forward and inverse w.r.t. params and x.
    """
    bij = flows.make(kind, p)
    y, ld = bij.forward_and_log_det(x)
    xf, ildf = bij.inverse_and_log_det(y)
    xi, ild = bij.inverse_and_log_det(x)
    yi, ldi = bij.forward_and_log_det(xi)
    j = jax.vmap(jax.jacfwd(bij.forward))(xi)

    def loss(p, x):
        b = flows.make(kind, p)
        y, ld = b.forward_and_log_det(x)
        xb, ild = b.inverse_and_log_det(y)
        return jnp.sum(y ** 2) + jnp.sum(ld) + jnp.sum(ild) + jnp.sum(xb)

    gp, gx = jax.grad(loss, argnums=(0, 1))(p, x)
    return dict(y=y, ld=ld, xi=xi, ild=ild, yi=yi, ldi=ldi, xf=xf, ildf=ildf, jac=j,
                jnorm=jnp.sqrt(jnp.sum(j * j, axis=(-2, -1))), gp=gp, gx=gx)


def roundtrip_tolerance(y, x, jnorm, params, kind, eps):
    """Error bound of f(f^-1(y)) allowed by float rounding: a perfect inverse rounded to the working
    precision already misses y by about eps * ||J|| * |x| (plus eps * |y|). For radial, |x - z0| is what
    is rounded relative to |z0|, hence |z0| in the scale."""
    xs = np.max(np.abs(x), axis=-1)
    if kind == "radial":
        xs = xs + np.max(np.abs(params["z0"]))
    return 32 * eps * (jnorm * (1 + xs) + 1 + np.max(np.abs(y), axis=-1))
