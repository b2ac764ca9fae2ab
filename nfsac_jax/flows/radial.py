"""Radial flow (Rezende & Mohamed 2015): f(z) = z + beta / (alpha + r) (z - z0), r = ||z - z0||.

Raw parameters ``{"z0": [dim], "alpha_raw": [], "beta_raw": []}``, every raw value valid:
alpha = softplus(alpha_raw) > 0 and beta = -alpha + softplus(beta_raw) >= -alpha (invertible).

Written with sb = softplus(beta_raw) = alpha + beta, everything is a ratio of positive quantities:
  f(z) = z0 + (z - z0) (sb + r) / (alpha + r)
  1 + beta h = (sb + r) / (alpha + r),                 h = 1 / (alpha + r)
  1 + beta h - beta h^2 r = 1 + alpha beta h^2 = (alpha (sb + r) + r (alpha + r)) / (alpha + r)^2
so log|det| = (d - 1) log(1 + beta h) + log(1 + alpha beta h^2) has no catastrophic cancellation: each
log term uses log1p of a small ratio when the ratio is small and logs of the positive factors otherwise.
"""
from __future__ import annotations

import jax
import jax.numpy as jnp

from ._common import (check_dim, check_init_args, check_input, check_options, check_param_keys, check_param_shape,
                      check_param_values, float_dtype, safe_log, safe_norm, shape_of, tiny, FlowBijector, register)

KIND = "radial"
KEYS = ("z0", "alpha_raw", "beta_raw")
INIT_OPTIONS = ("scale", "dtype")


def init(key, dim: int, *, scale: float = 0.01, dtype=jnp.float32) -> dict:
    """Near-identity parameters: beta ~ 0.5 * scale * N(0, 1), z0 ~ scale * N(0, I), alpha ~ log 2."""
    dim = check_dim(dim, kind=KIND)
    check_init_args(KIND, key, scale, dtype)
    k1, k2, k3 = jax.random.split(key, 3)
    alpha_raw = scale * jax.random.normal(k2, (), dtype)
    return {
        "z0": scale * jax.random.normal(k1, (dim,), dtype),
        "alpha_raw": alpha_raw,
        "beta_raw": alpha_raw + scale * jax.random.normal(k3, (), dtype),
    }


def validate(params) -> int:
    """Check keys and static shapes; return dim."""
    check_param_keys(KIND, params, KEYS)
    check_param_values(KIND, params)
    z0_shape = shape_of(params["z0"])
    if len(z0_shape) != 1 or z0_shape[0] < 1:
        raise ValueError(f"{KIND} params['z0']: expected shape (dim,) with dim >= 1, got {z0_shape}")
    check_param_shape(KIND, params, "alpha_raw", ())
    check_param_shape(KIND, params, "beta_raw", ())
    return z0_shape[0]


def _constants(params, dtype):
    alpha = jax.nn.softplus(jnp.asarray(params["alpha_raw"], dtype))
    sb = jax.nn.softplus(jnp.asarray(params["beta_raw"], dtype))  # alpha + beta >= 0
    return alpha, sb


def _log_det(alpha, sb, r, dim: int):
    """log|det J| of the radial map at distance r from z0 (see the module docstring)."""
    apr = jnp.maximum(alpha + r, tiny(r.dtype))
    beta = sb - alpha
    # log(1 + beta h)
    x1 = beta / apr
    small1 = jnp.abs(x1) < 0.5
    l1 = jnp.where(small1, jnp.log1p(jnp.where(small1, x1, 0.0)),
                   safe_log(sb + r) - safe_log(apr))
    # log(1 + alpha beta h^2)
    x2 = alpha * x1 / apr
    small2 = jnp.abs(x2) < 0.5
    l2 = jnp.where(small2, jnp.log1p(jnp.where(small2, x2, 0.0)),
                   safe_log(alpha * (sb + r) + r * apr) - 2.0 * safe_log(apr))
    return (dim - 1) * l1 + l2


def forward(params, x):
    """x: [..., dim] -> (y: [..., dim], logdet: [...])."""
    check_input(KIND, x, validate(params), "x")
    dtype = float_dtype(x, params["z0"])
    x = jnp.asarray(x, dtype)
    z0 = jnp.asarray(params["z0"], dtype)
    alpha, sb = _constants(params, dtype)
    diff = x - z0
    r = safe_norm(diff)
    ratio = (sb + r) / jnp.maximum(alpha + r, tiny(dtype))
    y = z0 + diff * ratio[..., None]
    return y, _log_det(alpha, sb, r, x.shape[-1])


def inverse(params, y):
    """Closed form: rho = ||y - z0|| = r (sb + r) / (alpha + r), i.e. r^2 + (sb - rho) r - alpha rho = 0."""
    check_input(KIND, y, validate(params), "y")
    dtype = float_dtype(y, params["z0"])
    y = jnp.asarray(y, dtype)
    z0 = jnp.asarray(params["z0"], dtype)
    alpha, sb = _constants(params, dtype)
    yp = y - z0
    rho = safe_norm(yp)
    bq = sb - rho
    q = bq * bq + 4.0 * alpha * rho
    qpos = q > 0
    disc = jnp.where(qpos, jnp.sqrt(jnp.where(qpos, q, 1.0)), 0.0)
    # cancellation-free non-negative root of r^2 + bq r - alpha rho = 0; each branch only ever sees
    # arguments that are safe for it (double where), so unselected branches cannot poison gradients
    pos = bq >= 0
    den = jnp.where(pos, jnp.maximum(bq + disc, tiny(dtype)), 1.0)
    r = jnp.where(pos, 2.0 * alpha * rho / den, 0.5 * (disc - bq))
    r = jnp.maximum(r, 0.0)
    ratio = (alpha + r) / jnp.maximum(sb + r, tiny(dtype))
    z = z0 + yp * ratio[..., None]
    return z, -_log_det(alpha, sb, r, y.shape[-1])


def make(params) -> FlowBijector:
    dim = validate(params)
    return FlowBijector(KIND, params, dim)


def check_init_options(options) -> None:
    check_options(KIND, options, INIT_OPTIONS)


register(KIND, forward, inverse)
