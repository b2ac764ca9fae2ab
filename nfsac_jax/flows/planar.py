"""Planar flow (Rezende & Mohamed 2015): f(z) = z + u_hat tanh(w.z + b).

Raw parameters ``{"w": [dim], "u": [dim], "b": []}``. The constraint w.u_hat >= -1 (invertibility) is
enforced by u_hat = u + (m(w.u) - w.u) w / ||w||^2 with m(x) = -1 + softplus(x), so that
c := w.u_hat = m(w.u) and 1 + c = softplus(w.u) > 0 exactly (computed without forming 1 + c).

log|det| = log(1 + c sech^2(a)), a = w.z + b. With th2 = tanh^2(a) and sech2 = 1 - th2 computed from
log sech^2(a) = 2 (log 2 - |a| - softplus(-2|a|)), the argument is th2 + (1 + c) sech2: a sum of
non-negative terms, so it stays accurate as c -> -1; log1p(c sech2) is used when c is not near -1.

Inverse: t = w.z + b solves g(t) = t + c tanh(t) = w.y + b (g strictly increasing), found by a fixed
number of safeguarded Newton steps inside the bracket [a_y - |c|, a_y + |c|] (bisection when a Newton
step leaves the bracket); then z = y - u_hat tanh(t).
"""
from __future__ import annotations

import jax
import jax.numpy as jnp

from nfsac_jax import _checks

from ._common import (check_dim, check_init_args, check_input, check_options, check_param_keys, check_param_shape,
                      check_param_values, float_dtype, safe_log, shape_of, tiny, FlowBijector, register)

KIND = "planar"
KEYS = ("w", "u", "b")
INIT_OPTIONS = ("scale", "dtype")
NEWTON_STEPS = 60
_LOG_ROOT_E_MINUS_1 = 0.5413248546129181  # softplus^-1(1): m(x) = 0 there


def init(key, dim: int, *, scale: float = 0.01, dtype=jnp.float32) -> dict:
    """Near-identity parameters: w ~ N(0, I/dim), u chosen so that u_hat ~ scale (m(w.u) ~ 0)."""
    dim = check_dim(dim, kind=KIND)
    check_init_args(KIND, key, scale, dtype)
    k1, k2, k3 = jax.random.split(key, 3)
    w = jax.random.normal(k1, (dim,), dtype) / jnp.sqrt(jnp.asarray(dim, dtype))
    ww = jnp.maximum(jnp.sum(w * w), 1e-6)
    u = _LOG_ROOT_E_MINUS_1 * w / ww + scale * jax.random.normal(k2, (dim,), dtype)
    b = scale * jax.random.normal(k3, (), dtype)
    return {"w": w, "u": u.astype(dtype), "b": b}


def validate(params) -> int:
    check_param_keys(KIND, params, KEYS)
    check_param_values(KIND, params)
    w_shape = shape_of(params["w"])
    if len(w_shape) != 1 or w_shape[0] < 1:
        raise ValueError(f"{KIND} params['w']: expected shape (dim,) with dim >= 1, got {w_shape}")
    check_param_shape(KIND, params, "u", w_shape)
    check_param_shape(KIND, params, "b", ())
    return w_shape[0]


def _constants(params, dtype):
    """(w, u_hat, b, c = w.u_hat, 1 + c) with ||w|| = 0 guarded (then u_hat = u)."""
    w = jnp.asarray(params["w"], dtype)
    u = jnp.asarray(params["u"], dtype)
    b = jnp.asarray(params["b"], dtype)
    wu = jnp.sum(w * u)
    ww = jnp.sum(w * w)
    ok = ww > 1e-30 if dtype == jnp.float64 else ww > 1e-20
    inv_ww = jnp.where(ok, 1.0 / jnp.where(ok, ww, 1.0), 0.0)
    # m(wu) - wu = softplus(wu) - 1 - wu = softplus(-wu) - 1 (no cancellation at large wu)
    u_hat = u + ((jax.nn.softplus(-wu) - 1.0) * inv_ww) * w
    onepc = jnp.where(ok, jax.nn.softplus(wu), 1.0 + wu)
    c = jnp.where(ok, onepc - 1.0, wu)
    return w, u_hat, b, c, onepc


def _sech2_tanh2(a):
    """(sech^2 a, tanh^2 a) without forming 1 - tanh^2."""
    abs_a = jnp.abs(a)
    sech2 = jnp.exp(2.0 * (jnp.log(2.0).astype(a.dtype) - abs_a - jax.nn.softplus(-2.0 * abs_a)))
    t = jnp.tanh(a)
    return sech2, t * t, t


def _log_one_plus(c, onepc, sech2, th2):
    """log(1 + c sech2) = log(th2 + (1 + c) sech2), stable for every c > -1."""
    near = c > -0.5
    via_log1p = jnp.log1p(jnp.where(near, c * sech2, 0.0))
    via_sum = safe_log(jnp.where(near, 1.0, th2 + onepc * sech2))
    return jnp.where(near, via_log1p, via_sum)


def forward(params, x):
    """x: [..., dim] -> (y: [..., dim], logdet: [...])."""
    check_input(KIND, x, validate(params), "x")
    dtype = float_dtype(x, params["w"])
    x = jnp.asarray(x, dtype)
    w, u_hat, b, c, onepc = _constants(params, dtype)
    a = x @ w + b
    sech2, th2, t = _sech2_tanh2(a)
    y = x + t[..., None] * u_hat
    return y, _log_one_plus(c, onepc, sech2, th2)


def _solve(a_y, c, onepc, steps: int):
    """t with t + c tanh(t) = a_y, elementwise, by safeguarded Newton (Numerical Recipes' rtsafe rule).

    The root lies in [a_y - |c|, a_y + |c|] (|tanh| <= 1, g increasing). Each step keeps the bracket
    from the sign of g and bisects whenever the Newton point leaves it or the step fails to halve the
    step before last (g has an inflection at 0 where pure Newton can creep in a near 2-cycle).
    """
    half_width = jnp.abs(c) + jnp.zeros_like(a_y)
    lo0 = a_y - half_width
    hi0 = a_y + half_width
    width0 = hi0 - lo0

    def body(_, state):
        t, lo, hi, dx, dx_old = state
        th = jnp.tanh(t)
        g = t + c * th - a_y
        sech2, th2, _ = _sech2_tanh2(t)
        gp = jnp.maximum(th2 + onepc * sech2, tiny(t.dtype))
        lo = jnp.where(g < 0, t, lo)
        hi = jnp.where(g > 0, t, hi)
        step = g / gp
        t_newton = t - step
        ok = (t_newton > lo) & (t_newton < hi) & (2.0 * jnp.abs(step) <= jnp.abs(dx_old))
        t_next = jnp.where(ok, t_newton, 0.5 * (lo + hi))
        dx_next = jnp.where(ok, jnp.abs(step), 0.5 * (hi - lo))
        done = g == 0
        return (jnp.where(done, t, t_next), lo, hi, jnp.where(done, dx, dx_next), dx)

    state = (a_y, lo0, hi0, width0, width0)
    t = jax.lax.fori_loop(0, steps, body, state)[0]
    return t


def inverse(params, y, *, steps: int = NEWTON_STEPS):
    check_input(KIND, y, validate(params), "y")
    steps = _checks.check_int(steps, "planar steps", 1)
    dtype = float_dtype(y, params["w"])
    y = jnp.asarray(y, dtype)
    w, u_hat, b, c, onepc = _constants(params, dtype)
    a_y = y @ w + b
    # solve without differentiating the iterations; t keeps the solver's value and gets the
    # implicit-function gradient dt = -dg / g'(t) (g(t*) = 0) through a zero-valued Newton correction.
    t0 = jax.lax.stop_gradient(_solve(jax.lax.stop_gradient(a_y), jax.lax.stop_gradient(c),
                                      jax.lax.stop_gradient(onepc), steps))
    s0, th2_0, th0 = _sech2_tanh2(t0)
    g = t0 + c * th0 - a_y
    t = t0 - (g - jax.lax.stop_gradient(g)) / jnp.maximum(th2_0 + onepc * s0, tiny(dtype))
    sech2, th2, th = _sech2_tanh2(t)
    z = y - th[..., None] * u_hat
    return z, -_log_one_plus(c, onepc, sech2, th2)


def make(params) -> FlowBijector:
    dim = validate(params)
    return FlowBijector(KIND, params, dim)


def check_init_options(options) -> None:
    check_options(KIND, options, INIT_OPTIONS)


register(KIND, forward, inverse)
