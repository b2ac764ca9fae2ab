"""The SAC-NF policy: state embedding -> Gaussian base -> N flows -> tanh.

    eps ~ N(0, I);  z = mu(s) + sigma * eps;  a_pre = f_N o ... o f_1(z);  a = tanh(a_pre)
    log pi(a|s) = log N(eps; 0, I) - sum log sigma - sum_i log|det df_i| - sum log(1 - tanh(a_pre)^2)

sigma is "conditional" (a head of the embedding network, sigma(s)) or "average" (a free vector).
log sigma is clamped to [-20, 2]. Flow parameters do not depend on the state (as in the public
SAC-NF code). With zero flows this is exactly the Gaussian SAC policy, so one code path serves both.

Parameters: {"theta": {"net": ..., ["log_std": [A]]}, "phi": [flow params ...]} so the optimiser can
give the base policy (theta) and the flows (phi) their own learning rates.
"""
from __future__ import annotations

import math
from typing import Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp

from nfsac_jax import flows

LOG_STD_MIN, LOG_STD_MAX = -20.0, 2.0
_HALF_LOG_2PI = 0.5 * math.log(2.0 * math.pi)
# log(1 - tanh(x)^2) from x, without inverting tanh: 2 (log 2 - x - softplus(-2x))
tanh_log_det = flows.tanh_log_det_elementwise


class Embedding(nn.Module):
    """State embedding: ReLU MLP, then mu (and log sigma for the conditional base)."""

    hidden: Sequence[int]
    action_size: int
    conditional: bool

    @nn.compact
    def __call__(self, obs):
        x = obs
        for width in self.hidden:
            x = nn.relu(nn.Dense(width)(x))
        mu = nn.Dense(self.action_size, name="mu")(x)
        if not self.conditional:
            return mu, None
        return mu, nn.Dense(self.action_size, name="log_std")(x)


class Policy:
    """Static description of a policy; every method is a pure function of its parameters."""

    def __init__(self, action_size: int, hidden: Sequence[int], base: str = "conditional",
                 flow_kinds: Sequence[str] = ()):
        if base not in ("conditional", "average"):
            raise ValueError(f"base: got {base!r}; allowed: conditional, average")
        self.action_size = int(action_size)
        self.flow_kinds = tuple(flow_kinds)
        self.base = base
        self.net = Embedding(tuple(hidden), self.action_size, base == "conditional")

    def init(self, key, obs_size: int):
        k_net, k_flow = jax.random.split(key)
        theta = {"net": self.net.init(k_net, jnp.zeros((1, obs_size), jnp.float32))}
        if self.base == "average":
            theta["log_std"] = jnp.zeros((self.action_size,), jnp.float32)
        phi = flows.init_chain(self.flow_kinds, k_flow, self.action_size) if self.flow_kinds else []
        return {"theta": theta, "phi": phi}

    def base_dist(self, params, obs):
        """mu(s) and log sigma(s) (clamped), both [..., A]."""
        mu, log_std = self.net.apply(params["theta"]["net"], obs)
        if log_std is None:
            log_std = jnp.broadcast_to(params["theta"]["log_std"], mu.shape)
        return mu, jnp.clip(log_std, LOG_STD_MIN, LOG_STD_MAX)

    def _flow(self, params, z):
        if not self.flow_kinds:
            return z, jnp.zeros(z.shape[:-1], z.dtype)
        return flows.chain_forward(self.flow_kinds, params["phi"], z)

    def sample_and_log_prob(self, params, obs, key, squash: bool = True):
        """a ~ pi(.|s) and log pi(a|s). obs: [..., obs_size] -> a: [..., A], log_prob: [...].

        squash=False returns the flow's output a_pre (before tanh) and its log-density: the shape the
        flows learn, used by the shape analysis (a Gaussian policy is exactly Gaussian there)."""
        mu, log_std = self.base_dist(params, obs)
        return self._sample_from_base(params, mu, log_std, key, squash)

    def _sample_from_base(self, params, mu, log_std, key, squash):
        eps = jax.random.normal(key, mu.shape, mu.dtype)
        z = mu + jnp.exp(log_std) * eps
        a_pre, flow_log_det = self._flow(params, z)
        log_q0 = jnp.sum(-0.5 * eps**2 - _HALF_LOG_2PI - log_std, axis=-1)
        if not squash:
            return a_pre, log_q0 - flow_log_det
        log_prob = log_q0 - flow_log_det - jnp.sum(tanh_log_det(a_pre), axis=-1)
        return jnp.tanh(a_pre), log_prob

    def sample_n(self, params, obs, key, n: int, squash: bool = True):
        """n actions per state: obs [S, o] -> actions [S, n, A], log_probs [S, n] (for analysis).

        The network runs once per state and only its output (mu, log sigma) is repeated n times:
        the flows do not depend on the state, and repeating the observations instead would hold
        S * n hidden activations (gigabytes at the analysis defaults)."""
        mu, log_std = self.base_dist(params, obs)
        shape = mu.shape[:-1] + (n, mu.shape[-1])
        mu, log_std = (jnp.broadcast_to(x[..., None, :], shape) for x in (mu, log_std))
        return self._sample_from_base(params, mu, log_std, key, squash)

    def deterministic_action(self, params, obs):
        """The evaluation action, noise set to 0: a = tanh(f(mu(s)))."""
        mu, _ = self.base_dist(params, obs)
        a_pre, _ = self._flow(params, mu)
        return jnp.tanh(a_pre)

    def act(self, params, obs, key, deterministic: bool = False):
        if deterministic:
            return self.deterministic_action(params, obs)
        return self.sample_and_log_prob(params, obs, key)[0]


def make_policy(cfg, action_size: int) -> Policy:
    return Policy(action_size, cfg.hidden, cfg.base, cfg.flow_kinds)
