"""Flax linen holder of a flow chain's parameters, for use inside policy networks.

    chain = FlowChain(kinds=("radial",) * 4, dim=3)
    variables = chain.init(key, jnp.zeros((1, 3)))
    y, logdet = chain.apply(variables, x)
    x_back, inv_logdet = chain.apply(variables, y, method=FlowChain.inverse)

Parameters live under params/flow_{i}, each the plain dict that `flows.init(kinds[i], ...)` returns, so
`flows.make(kinds[i], variables["params"][f"flow_{i}"])` works on them too.
"""
from __future__ import annotations

from typing import Optional, Sequence

import flax.linen as nn
import jax.numpy as jnp

from . import chain as _chain
from ._common import check_dim


class FlowChain(nn.Module):
    kinds: Sequence[str]
    dim: int
    cond_dim: int = 0                       # conditioning input size for IAF layers (0: unconditioned)
    iaf_hidden: Optional[Sequence[int]] = None  # IAF MADE hidden widths (default (4 * dim,))
    scale: float = 0.01                     # initial parameter noise (near identity)
    dtype: jnp.dtype = jnp.float32

    def setup(self):
        kinds = _chain._check_kinds(self.kinds)
        check_dim(self.dim, minimum=2 if "iaf" in kinds else 1, kind="iaf" if "iaf" in kinds else "")
        params = []
        for i, kind in enumerate(kinds):
            opts = {"scale": self.scale, "dtype": self.dtype}
            if kind == "iaf":
                opts["cond_dim"] = self.cond_dim
                if self.iaf_hidden is not None:
                    opts["hidden"] = tuple(self.iaf_hidden)
            params.append(self.param(f"flow_{i}", lambda key, k=kind, o=opts: _chain.init(k, key, self.dim, **o)))
        self.flow_params = params

    def _context(self, context):
        if self.cond_dim and context is None:
            raise ValueError(f"FlowChain context: cond_dim={self.cond_dim}; pass context=[..., {self.cond_dim}]")
        return context if self.cond_dim else None

    def __call__(self, x, context=None):
        """x: [..., dim] -> (y: [..., dim], logdet: [...]); kinds[0] applied first."""
        return _chain.chain_forward(tuple(self.kinds), list(self.flow_params), x, self._context(context))

    def inverse(self, y, context=None):
        """y: [..., dim] -> (x, inverse logdet: [...])."""
        return _chain.chain_inverse(tuple(self.kinds), list(self.flow_params), y, self._context(context))

    def bijector(self, context=None):
        """The chain as a distrax bijector (e.g. for distrax.Transformed)."""
        return _chain.make_chain(tuple(self.kinds), list(self.flow_params), self._context(context))
