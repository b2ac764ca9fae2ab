"""Inverse autoregressive flow (Kingma et al. 2016) on a MADE (Germain et al. 2015).

Raw parameters, a flat dict of float arrays (friendly to optax, Flax and orbax):
  "w{l}": [n_{l}, n_{l+1}], "b{l}": [n_{l+1}] for l = 0..L-1, with n_0 = dim, n_L = 2 * dim,
  "c{l}": [cond_dim, n_{l+1}] (only with a conditioning input): the context enters with degree 0, so it
  is connected to every hidden and output unit.
Degrees: input i has degree order.index(i) + 1 (1..dim); hidden unit k of every hidden layer has degree
1 + k mod (dim - 1) (1..dim-1); the 2*dim outputs are laid out as [shift m (dim) | logit (dim)], output j
carrying the degree of dimension j mod dim. Hidden masks connect where deg_out >= deg_in, the output mask
where deg_out > deg_in, so (m_i, logit_i) depend only on inputs of lower degree.

Update (stable form): s = sigmoid(logit + 2), y = s x + (1 - s) m, log|det| = sum log s with
log s = -softplus(-(logit + 2)). Inverse: dim sequential MADE passes (lax.fori_loop).

The ordering is static: ``order=None`` (natural, degree i+1 for input i), ``"reversed"``, or a permutation
tuple. Chains (`make_chain`, `chain_forward`) alternate natural / reversed over their IAF layers.
"""
from __future__ import annotations

import functools
from collections.abc import Mapping
import re

import jax
import jax.numpy as jnp
import numpy as np

from nfsac_jax import _checks

from ._common import (check_dim, check_init_args, check_input, check_options, check_param_keys, check_param_values,
                      float_dtype, shape_of, FlowBijector, register)

KIND = "iaf"
INIT_OPTIONS = ("hidden", "cond_dim", "logit_bias", "scale", "dtype")
GATE_BIAS = 2.0  # the fixed +2 of s = sigmoid(logit + 2)


def _check_hidden(hidden) -> tuple[int, ...]:
    try:
        hidden = tuple(hidden)
    except TypeError:
        raise ValueError(f"{KIND} hidden: expected a tuple of positive layer widths, got {hidden!r}") from None
    for h in hidden:
        if isinstance(h, bool) or not isinstance(h, (int, np.integer)) or h < 1:
            raise ValueError(f"{KIND} hidden: expected a tuple of positive layer widths, got {hidden!r}")
    return tuple(int(h) for h in hidden)


def init(key, dim: int, *, hidden=None, cond_dim: int = 0, logit_bias: float = 3.0,
         scale: float = 0.01, dtype=jnp.float32) -> dict:
    """Near-identity MADE: small output weights, shift bias 0, logit bias `logit_bias`.

    With the default logit_bias=3, s = sigmoid(5) ~ 0.993 and m ~ 0, so y ~ 0.993 x at initialisation.
    hidden: widths of the hidden layers (default (4 * dim,)); cond_dim: size of the conditioning input.
    """
    dim = check_dim(dim, minimum=2, kind=KIND)
    check_init_args(KIND, key, scale, dtype)
    _checks.check_number(logit_bias, f"{KIND} logit_bias")
    hidden = _check_hidden((4 * dim,) if hidden is None else hidden)
    if isinstance(cond_dim, bool) or not isinstance(cond_dim, (int, np.integer)) or cond_dim < 0:
        raise ValueError(f"{KIND} cond_dim: expected an integer >= 0, got {cond_dim!r}")
    sizes = (dim,) + hidden + (2 * dim,)
    n_layers = len(sizes) - 1
    keys = jax.random.split(key, 2 * n_layers)
    params = {}
    for l in range(n_layers):
        fan_in, fan_out = sizes[l], sizes[l + 1]
        last = l == n_layers - 1
        std = (scale if last else 1.0) / np.sqrt(fan_in)
        params[f"w{l}"] = std * jax.random.normal(keys[2 * l], (fan_in, fan_out), dtype)
        if last:
            params[f"b{l}"] = jnp.concatenate([jnp.zeros((dim,), dtype), jnp.full((dim,), logit_bias, dtype)])
        else:
            params[f"b{l}"] = jnp.zeros((fan_out,), dtype)
        if cond_dim:
            cstd = (scale if last else 1.0) / np.sqrt(cond_dim)
            params[f"c{l}"] = cstd * jax.random.normal(keys[2 * l + 1], (int(cond_dim), fan_out), dtype)
    return params


_KEY_RE = re.compile(r"^([wbc])(\d+)$")


def structure(params) -> tuple[int, tuple[int, ...], int]:
    """Validate the static shapes; return (dim, hidden, cond_dim)."""
    if not isinstance(params, Mapping) or not params:
        raise ValueError(f"{KIND} params: expected a dict with keys w0, b0, w1, b1, ... (optionally c0, c1, ...), "
                         f"got {type(params).__name__}")
    bad = [k for k in params if not (isinstance(k, str) and _KEY_RE.match(k))]
    if bad:
        raise ValueError(f"{KIND} params: unexpected {', '.join(map(repr, bad))}; expected keys: w{{l}}, b{{l}}, c{{l}}")
    n_layers = 1 + max(int(_KEY_RE.match(k).group(2)) for k in params)
    required = tuple(f"{p}{l}" for l in range(n_layers) for p in "wb")
    has_ctx = any(k.startswith("c") for k in params)
    optional = tuple(f"c{l}" for l in range(n_layers))
    check_param_keys(KIND, params, required, optional)
    check_param_values(KIND, params)
    if has_ctx:
        missing = [f"c{l}" for l in range(n_layers) if f"c{l}" not in params]
        if missing:
            raise ValueError(f"{KIND} params: missing {', '.join(map(repr, missing))}; a conditioned IAF needs "
                             f"c0..c{n_layers - 1}")
    w0 = shape_of(params["w0"])
    if len(w0) != 2:
        raise ValueError(f"{KIND} params['w0']: expected shape (dim, width), got {w0}")
    dim = w0[0]
    check_dim(dim, minimum=2, kind=KIND)
    sizes = [dim]
    for l in range(n_layers):
        ws = shape_of(params[f"w{l}"])
        if len(ws) != 2 or ws[0] != sizes[-1] or ws[1] < 1:
            raise ValueError(f"{KIND} params['w{l}']: expected shape ({sizes[-1]}, width), got {ws}")
        sizes.append(ws[1])
        bs = shape_of(params[f"b{l}"])
        if bs != (ws[1],):
            raise ValueError(f"{KIND} params['b{l}']: expected shape {(ws[1],)}, got {bs}")
    if sizes[-1] != 2 * dim:
        raise ValueError(f"{KIND} params['w{n_layers - 1}']: expected {2 * dim} outputs (shift and logit per "
                         f"dimension), got {sizes[-1]}")
    cond_dim = 0
    if has_ctx:
        c0 = shape_of(params["c0"])
        cond_dim = c0[0] if len(c0) == 2 else -1
        for l in range(n_layers):
            cs = shape_of(params[f"c{l}"])
            if cond_dim < 1 or cs != (cond_dim, sizes[l + 1]):
                raise ValueError(f"{KIND} params['c{l}']: expected shape (cond_dim, {sizes[l + 1]}), got {cs}")
    return dim, tuple(sizes[1:-1]), cond_dim


def normalize_order(order, dim: int) -> tuple[int, ...]:
    if order is None or (isinstance(order, str) and order == "natural"):
        return tuple(range(dim))
    if isinstance(order, str) and order in ("reversed", "reverse"):
        return tuple(range(dim - 1, -1, -1))
    try:
        perm = tuple(int(i) for i in order)
    except (TypeError, ValueError):
        perm = None
    if perm is None or sorted(perm) != list(range(dim)):
        raise ValueError(f"{KIND} order: expected None, 'natural', 'reversed' or a permutation of 0..{dim - 1}, "
                         f"got {order!r}")
    return perm


def input_degrees(dim: int, order: tuple[int, ...]) -> np.ndarray:
    """Degree (1..dim) of each input: order[k] is the input that comes k-th."""
    deg = np.empty(dim, np.int32)
    deg[list(order)] = np.arange(1, dim + 1)
    return deg


@functools.lru_cache(maxsize=256)
def masks(dim: int, hidden: tuple[int, ...], order: tuple[int, ...]) -> tuple[np.ndarray, ...]:
    """Binary MADE masks [n_l, n_{l+1}] (numpy, static)."""
    deg_in = input_degrees(dim, order)
    degrees = [deg_in]
    for h in hidden:
        degrees.append(1 + np.arange(h) % (dim - 1))
    out = []
    for l in range(len(hidden)):
        out.append((degrees[l + 1][None, :] >= degrees[l][:, None]).astype(np.float32))
    deg_out = np.concatenate([deg_in, deg_in])
    out.append((deg_out[None, :] > degrees[-1][:, None]).astype(np.float32))
    return tuple(out)


def _made(params, x, context, mk, dtype):
    """Masked MLP: x: [..., dim] -> (shift m, logit), each [..., dim]."""
    dim = x.shape[-1]
    h = x
    n_layers = len(mk)
    for l in range(n_layers):
        w = jnp.asarray(params[f"w{l}"], dtype) * jnp.asarray(mk[l], dtype)
        h = h @ w + jnp.asarray(params[f"b{l}"], dtype)
        if context is not None:
            h = h + context @ jnp.asarray(params[f"c{l}"], dtype)
        if l < n_layers - 1:
            h = jax.nn.elu(h)
    return h[..., :dim], h[..., dim:]


def _prepare(params, x, context, order, what="x"):
    dim, hidden, cond_dim = structure(params)
    check_input(KIND, x, dim, what)
    if cond_dim and context is None:
        raise ValueError(f"{KIND} context: this IAF is conditioned (cond_dim={cond_dim}); pass context=[..., {cond_dim}]")
    if not cond_dim and context is not None:
        raise ValueError(f"{KIND} context: this IAF has no conditioning input (init with cond_dim > 0); got a context")
    dtype = float_dtype(x, params["w0"])
    if context is not None:
        _checks.check_numeric(context, f"{KIND} context")
        cs = shape_of(context)
        if len(cs) < 1 or cs[-1] != cond_dim:
            raise ValueError(f"{KIND} context: expected shape [..., {cond_dim}], got {list(cs)}")
        context = jnp.asarray(context, dtype)
    mk = masks(dim, hidden, normalize_order(order, dim))
    return jnp.asarray(x, dtype), context, mk, dtype


def _gate(logit):
    """(log s, s, 1 - s) for s = sigmoid(logit + 2), each computed directly."""
    g = logit + GATE_BIAS
    return -jax.nn.softplus(-g), jax.nn.sigmoid(g), jax.nn.sigmoid(-g)


def _batch_shape(x_shape, context):
    if context is None:
        return x_shape
    return jnp.broadcast_shapes(x_shape, tuple(context.shape[:-1]) + (x_shape[-1],))


def forward(params, x, *, context=None, order=None):
    x, context, mk, dtype = _prepare(params, x, context, order)
    m, logit = _made(params, x, context, mk, dtype)
    log_s, s, oms = _gate(logit)
    y = s * x + oms * m
    return y, jnp.sum(log_s, axis=-1)


def inverse(params, y, *, context=None, order=None):
    y, context, mk, dtype = _prepare(params, y, context, order, "y")
    dim = y.shape[-1]
    shape = _batch_shape(y.shape, context)
    y = jnp.broadcast_to(y, shape)

    deg = jnp.asarray(input_degrees(dim, normalize_order(order, dim)))

    def body(i, carry):
        x, _ = carry
        m, logit = _made(params, x, context, mk, dtype)
        log_s, _, oms = _gate(logit)
        # pass i fixes the inputs of degree i + 1 (their MADE outputs only see exact lower degrees);
        # the others stay 0 until their turn, so no garbage (e.g. overflow) reaches later passes
        return jnp.where(deg == i + 1, (y - oms * m) * jnp.exp(-log_s), x), log_s

    # the last pass's gates are computed from exact inputs: they are the final ones
    x, log_s = jax.lax.fori_loop(0, dim, body, (jnp.zeros(shape, dtype), jnp.zeros(shape, dtype)))
    return x, -jnp.sum(log_s, axis=-1)


def make(params, *, context=None, order=None) -> FlowBijector:
    dim, _, cond_dim = structure(params)
    order = normalize_order(order, dim)
    if cond_dim and context is None:
        raise ValueError(f"{KIND} context: this IAF is conditioned (cond_dim={cond_dim}); pass context=[..., {cond_dim}]")
    if not cond_dim and context is not None:
        raise ValueError(f"{KIND} context: this IAF has no conditioning input (init with cond_dim > 0); got a context")
    if context is not None and shape_of(context)[-1:] != (cond_dim,):
        raise ValueError(f"{KIND} context: expected shape [..., {cond_dim}], got {list(shape_of(context))}")
    return FlowBijector(KIND, params, dim, static=(("order", order),), context=context)


def check_init_options(options) -> None:
    check_options(KIND, options, INIT_OPTIONS)


register(KIND, forward, inverse)
