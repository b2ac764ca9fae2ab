"""Initialising, building and applying flows by kind name, alone or composed in chains.

Order convention: in ``kinds`` (and ``cparams``) element 0 is applied FIRST. distrax.Chain applies its
list last-to-first, so `make_chain` hands it the reversed list. IAF layers of a chain alternate their
autoregressive ordering: the j-th IAF of the chain (counting IAFs only) uses the natural order for even j
and the reversed order for odd j. The order is fixed by position, not stored in the parameters, so the
parameters stay plain float arrays; `init_chain`, `make_chain` and `chain_forward` all follow it.
"""
from __future__ import annotations

from typing import Any, Sequence

import distrax
import jax
import jax.numpy as jnp

from nfsac_jax import _checks

from ._common import KINDS, check_dim, check_input, check_kind, float_dtype, shape_of
from ._registry import MODULES


def init(kind: str, key, dim: int, **options) -> dict:
    """Raw (unconstrained) near-identity parameters of one flow; options depend on the kind:
    radial/planar: scale, dtype; iaf: hidden, cond_dim, logit_bias, scale, dtype."""
    mod = MODULES[check_kind(kind)]
    mod.check_init_options(options)
    check_dim(dim, minimum=2 if kind == "iaf" else 1, kind=kind)
    return mod.init(key, dim, **options)


def param_dim(kind: str, params) -> int:
    """Validate a flow's parameter shapes (static) and return its dim."""
    check_kind(kind)
    if kind == "iaf":
        return MODULES["iaf"].structure(params)[0]
    return MODULES[kind].validate(params)


def make(kind: str, params, **options) -> distrax.Bijector:
    """A distrax bijector (event_ndims_in=1). iaf accepts context=[..., cond_dim] and order=."""
    mod = MODULES[check_kind(kind)]
    if kind == "iaf":
        allowed = ("context", "order")
        bad = sorted(set(options) - set(allowed))
        if bad:
            raise ValueError(f"iaf make options: unknown {', '.join(map(repr, bad))}; allowed: context, order")
        return mod.make(params, **options)
    if options:
        raise ValueError(f"{kind} make options: unknown {', '.join(map(repr, sorted(options)))}; allowed: (none)")
    return mod.make(params)


def _check_kinds(kinds) -> tuple[str, ...]:
    if isinstance(kinds, str) or not isinstance(kinds, Sequence):
        raise ValueError(f"kinds: expected a list of flow names from {', '.join(KINDS)}, got {kinds!r}")
    for k in kinds:
        check_kind(k)
    return tuple(kinds)


def iaf_orders(kinds: Sequence[str]) -> list[str | None]:
    """Per position: 'natural' / 'reversed' for IAF layers (alternating), None for others."""
    kinds = _check_kinds(kinds)
    out, j = [], 0
    for k in kinds:
        if k == "iaf":
            out.append("natural" if j % 2 == 0 else "reversed")
            j += 1
        else:
            out.append(None)
    return out


def init_chain(kinds: Sequence[str], key, dim: int, **options) -> list:
    """Per-flow parameters for `kinds` (applied in order). Each option goes to the kinds that accept it
    (e.g. cond_dim and hidden to IAF layers); an option no kind in the chain accepts is an error."""
    kinds = _check_kinds(kinds)
    check_dim(dim, minimum=2 if "iaf" in kinds else 1, kind="iaf" if "iaf" in kinds else "")
    _checks.check_key(key)
    used = set()
    for k in set(kinds):
        used |= set(options) & set(MODULES[k].INIT_OPTIONS)
    unused = sorted(set(options) - used)
    if unused:
        allowed = sorted({o for k in set(kinds) for o in MODULES[k].INIT_OPTIONS})
        raise ValueError(f"init_chain options: {', '.join(map(repr, unused))} not accepted by any of "
                         f"{', '.join(kinds) or '(no flows)'}; allowed: {', '.join(allowed)}")
    keys = jax.random.split(key, max(len(kinds), 1))
    return [MODULES[k].init(keys[i], dim, **{o: v for o, v in options.items() if o in MODULES[k].INIT_OPTIONS})
            for i, k in enumerate(kinds)]


def _check_chain(kinds, cparams, context):
    kinds = _check_kinds(kinds)
    if not isinstance(cparams, (list, tuple)) or len(cparams) != len(kinds):
        n = len(cparams) if isinstance(cparams, (list, tuple)) else type(cparams).__name__
        raise ValueError(f"cparams: expected a list of {len(kinds)} per-flow params (one per kind), got {n}")
    dims = []
    for i, (k, p) in enumerate(zip(kinds, cparams)):
        try:
            dims.append(param_dim(k, p))
        except ValueError as e:
            raise ValueError(f"cparams[{i}]: {e}") from None
        if k == "iaf":
            cond = MODULES["iaf"].structure(p)[2]
            if cond and context is None:
                raise ValueError(f"cparams[{i}]: iaf is conditioned (cond_dim={cond}); pass context=[..., {cond}]")
            if context is not None and cond and shape_of(context)[-1:] != (cond,):
                raise ValueError(f"context: expected shape [..., {cond}] for cparams[{i}], got {list(shape_of(context))}")
    if len(set(dims)) > 1:
        raise ValueError(f"cparams: all flows of a chain need the same dim, got {dims}")
    if context is not None and not any(k == "iaf" and MODULES["iaf"].structure(p)[2]
                                       for k, p in zip(kinds, cparams)):
        raise ValueError("context: no flow of this chain takes a conditioning input (iaf with cond_dim > 0)")
    return kinds, (dims[0] if dims else None)


def _layer_kwargs(kind, params, order, context):
    if kind != "iaf":
        return {}
    kw = {"order": order}
    if context is not None and MODULES["iaf"].structure(params)[2]:
        kw["context"] = context
    return kw


def make_chain(kinds: Sequence[str], cparams, context=None) -> distrax.Bijector:
    """distrax bijector of the composition: kinds[0] is applied first. Agrees with `chain_forward`."""
    kinds, _ = _check_chain(kinds, cparams, context)
    bijs = [make(k, p, **_layer_kwargs(k, p, o, context))
            for k, p, o in zip(kinds, cparams, iaf_orders(kinds))]
    if not bijs:
        raise ValueError("kinds: a chain needs at least one flow")
    return distrax.Chain(list(reversed(bijs)))


def chain_forward(kinds: Sequence[str], cparams, x, context=None):
    """Fast pure path: x: [..., dim] -> (y, logdet: [...]), kinds[0] applied first."""
    kinds, dim = _check_chain(kinds, cparams, context)
    if dim is not None:
        check_input("chain", x, dim, "x")
    dtype = float_dtype(x)
    y = jnp.asarray(x, dtype)
    logdet = jnp.zeros(y.shape[:-1], dtype)
    for k, p, o in zip(kinds, cparams, iaf_orders(kinds)):
        y, ld = MODULES[k].forward(p, y, **_layer_kwargs(k, p, o, context))
        logdet = logdet + ld
    return y, logdet


def chain_inverse(kinds: Sequence[str], cparams, y, context=None):
    """Inverse of `chain_forward`: (x, inverse logdet) with the last flow undone first."""
    kinds, dim = _check_chain(kinds, cparams, context)
    if dim is not None:
        check_input("chain", y, dim, "y")
    dtype = float_dtype(y)
    x = jnp.asarray(y, dtype)
    logdet = jnp.zeros(x.shape[:-1], dtype)
    for k, p, o in reversed(list(zip(kinds, cparams, iaf_orders(kinds)))):
        x, ld = MODULES[k].inverse(p, x, **_layer_kwargs(k, p, o, context))
        logdet = logdet + ld
    return x, logdet
