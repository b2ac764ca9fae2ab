"""Normalizing-flow bijectors for SAC-NF: radial, planar and IAF, pure-functional and distrax-compatible.

    from nfsac_jax import flows
    params = flows.init(kind, key, dim, **options)      # kind in flows.KINDS
    bij = flows.make(kind, params)                       # distrax.Bijector (iaf also takes context=...)
    cparams = flows.init_chain(kinds, key, dim)          # list of per-flow params, kinds[0] applied first
    chain = flows.make_chain(kinds, cparams)             # distrax.Bijector
    y, logdet = flows.chain_forward(kinds, cparams, x)   # fast pure path (same numbers as make_chain)

All flows act on vectors (event_ndims_in=1): x: [..., dim] -> logdet: [...]. Parameters are raw
(unconstrained) float arrays; every raw value gives an invertible flow.
"""
from ._common import KINDS, FlowBijector
from .chain import (chain_forward, chain_inverse, iaf_orders, init, init_chain, make, make_chain,
                    param_dim)
from .squash import (DiagAffine, TanhSquash, affine_forward, affine_inverse, tanh_forward, tanh_inverse,
                     tanh_log_det_elementwise)
from . import iaf, planar, radial, squash
from .nn import FlowChain

__all__ = [
    "KINDS", "FlowBijector", "init", "make", "init_chain", "make_chain", "chain_forward", "chain_inverse",
    "iaf_orders", "param_dim", "DiagAffine", "TanhSquash", "affine_forward", "affine_inverse",
    "tanh_forward", "tanh_inverse", "tanh_log_det_elementwise", "FlowChain", "radial", "planar", "iaf",
    "squash",
]
