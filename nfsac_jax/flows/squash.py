"""The policy's base affine map and the tanh squash, as pure functions and as distrax bijectors.

Both act on vectors (event_ndims_in=1): log-dets are summed over the last axis.
- Diagonal affine: y = mean + scale * x, log|det| = sum log|scale|; give `scale` or `log_scale`.
- Tanh squash: y = tanh(x), log|det| = sum log(1 - tanh(x)^2) = sum 2 (log 2 - x - softplus(-2x)).
  Training never inverts tanh (keep the pre-squash value); `tanh_inverse` clips for completeness.
"""
from __future__ import annotations

import math

import distrax
import jax
import jax.numpy as jnp
import numpy as np

from nfsac_jax import _checks

from ._common import float_dtype

LOG2 = math.log(2.0)


def _check_vector(x, name: str) -> None:
    _checks.check_numeric(x, name)
    if len(np.shape(x)) < 1:
        raise ValueError(f"{name}: expected shape [..., d] (vectors), got a scalar")


def _check_eps(eps) -> None:
    if eps is not None and not 0 < _checks.check_number(eps, "eps", "None or a number in (0, 1)") < 1:
        raise ValueError(f"eps: expected None or a number in (0, 1), got {eps!r}")


def _check_affine(x, mean, scale, log_scale, what: str) -> None:
    """Static checks of an affine call: numeric arrays whose shapes broadcast against x [..., d]."""
    if (scale is None) == (log_scale is None):
        raise ValueError("scale, log_scale: give exactly one of scale or log_scale")
    _check_vector(x, f"affine {what}")
    s_name, s = ("scale", scale) if scale is not None else ("log_scale", log_scale)
    shapes = {}
    for name, value in ((what, x), ("mean", mean), (s_name, s)):
        _checks.check_numeric(value, f"affine {name}")
        shapes[name] = tuple(np.shape(value))
    try:
        out = jnp.broadcast_shapes(*shapes.values())
    except ValueError:
        out = None
    if out is None or out[-1:] != shapes[what][-1:]:
        raise ValueError(f"affine mean, {s_name}: shapes {list(shapes['mean'])}, {list(shapes[s_name])} must "
                         f"broadcast against {what} {list(shapes[what])} (last axis 1 or {shapes[what][-1]})")


def _scale_terms(scale, log_scale, dtype):
    if (scale is None) == (log_scale is None):
        raise ValueError("scale, log_scale: give exactly one of scale or log_scale")
    if log_scale is not None:
        log_scale = jnp.asarray(log_scale, dtype)
        return jnp.exp(log_scale), log_scale
    scale = jnp.asarray(scale, dtype)
    return scale, jnp.log(jnp.abs(scale))


def affine_forward(x, mean, scale=None, log_scale=None):
    """y = mean + scale * x over the last axis; returns (y: [..., d], logdet: [...])."""
    _check_affine(x, mean, scale, log_scale, "x")
    dtype = float_dtype(x, mean, scale if scale is not None else log_scale)
    x = jnp.asarray(x, dtype)
    s, ls = _scale_terms(scale, log_scale, dtype)
    y = jnp.asarray(mean, dtype) + s * x
    logdet = jnp.broadcast_to(jnp.sum(ls, axis=-1), jnp.broadcast_shapes(y.shape[:-1], jnp.shape(ls)[:-1]))
    return y, logdet


def affine_inverse(y, mean, scale=None, log_scale=None):
    """x = (y - mean) / scale over the last axis; returns (x: [..., d], logdet: [...])."""
    _check_affine(y, mean, scale, log_scale, "y")
    dtype = float_dtype(y, mean, scale if scale is not None else log_scale)
    y = jnp.asarray(y, dtype)
    s, ls = _scale_terms(scale, log_scale, dtype)
    x = (y - jnp.asarray(mean, dtype)) / s
    logdet = jnp.broadcast_to(-jnp.sum(ls, axis=-1), jnp.broadcast_shapes(x.shape[:-1], jnp.shape(ls)[:-1]))
    return x, logdet


def tanh_log_det_elementwise(x):
    """log(1 - tanh(x)^2), stable for every x."""
    _checks.check_numeric(x, "x")
    x = jnp.asarray(x, float_dtype(x))
    return 2.0 * (LOG2 - x - jax.nn.softplus(-2.0 * x))


def tanh_forward(x):
    """(tanh(x), sum log(1 - tanh(x)^2)) over the last axis."""
    _check_vector(x, "tanh x")
    x = jnp.asarray(x, float_dtype(x))
    return jnp.tanh(x), jnp.sum(tanh_log_det_elementwise(x), axis=-1)


def tanh_inverse(y, eps: float | None = None):
    """(atanh(clip(y)), -sum log(1 - tanh^2)) with y clipped to [-1 + eps, 1 - eps] (not for training)."""
    _check_vector(y, "tanh y")
    _check_eps(eps)
    y = jnp.asarray(y, float_dtype(y))
    eps = float(jnp.finfo(y.dtype).eps) if eps is None else eps
    x = jnp.arctanh(jnp.clip(y, -1.0 + eps, 1.0 - eps))
    return x, -jnp.sum(tanh_log_det_elementwise(x), axis=-1)


class DiagAffine(distrax.Bijector):
    """y = mean + scale * x (diagonal), event_ndims_in=1; scale or log_scale (broadcast over batch axes)."""

    def __init__(self, mean, scale=None, log_scale=None):
        super().__init__(event_ndims_in=1, event_ndims_out=1)
        if (scale is None) == (log_scale is None):
            raise ValueError("scale, log_scale: give exactly one of scale or log_scale")
        self._mean = mean
        self._scale = scale
        self._log_scale = log_scale

    def forward_and_log_det(self, x):
        return affine_forward(x, self._mean, self._scale, self._log_scale)

    def inverse_and_log_det(self, y):
        return affine_inverse(y, self._mean, self._scale, self._log_scale)

    def same_as(self, other) -> bool:
        return other is self


class TanhSquash(distrax.Bijector):
    """y = tanh(x) elementwise on vectors (event_ndims_in=1), stable log-det; clipped inverse."""

    def __init__(self, eps: float | None = None):
        super().__init__(event_ndims_in=1, event_ndims_out=1)
        _check_eps(eps)
        self._eps = eps

    def forward_and_log_det(self, x):
        return tanh_forward(x)

    def inverse_and_log_det(self, y):
        return tanh_inverse(y, self._eps)

    def same_as(self, other) -> bool:
        return isinstance(other, TanhSquash)
