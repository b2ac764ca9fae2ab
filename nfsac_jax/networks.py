"""MLPs, the twin Q critic and the V critic (Flax linen modules, applied as pure functions)."""
from __future__ import annotations

from typing import Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp


class MLP(nn.Module):
    """ReLU MLP: hidden layers of `hidden` widths, then a linear layer of `out` units."""

    hidden: Sequence[int]
    out: int

    @nn.compact
    def __call__(self, x):
        for width in self.hidden:
            x = nn.relu(nn.Dense(width)(x))
        return nn.Dense(self.out)(x)


class Critics:
    """Twin Q(s, a) (two independent MLPs with stacked parameters) and V(s).

    q_params: leaves with a leading axis of 2. `q(params, obs [B, o], act [B, a]) -> [2, B]`.
    """

    def __init__(self, hidden: Sequence[int], num_q: int = 2):
        self.net = MLP(tuple(hidden), 1)
        self.num_q = num_q

    def init_q(self, key, obs_size: int, act_size: int):
        x = jnp.zeros((1, obs_size + act_size), jnp.float32)
        return jax.vmap(lambda k: self.net.init(k, x))(jax.random.split(key, self.num_q))

    def init_v(self, key, obs_size: int):
        return self.net.init(key, jnp.zeros((1, obs_size), jnp.float32))

    def q(self, q_params, obs, act):
        x = jnp.concatenate([obs, act], axis=-1)
        return jax.vmap(lambda p: self.net.apply(p, x)[..., 0])(q_params)

    def v(self, v_params, obs):
        return self.net.apply(v_params, obs)[..., 0]
