"""The sparse-reward tasks: SparseHalfCheetah and SparseHumanoid on Brax's MJX physics."""
from __future__ import annotations

import jax
import jax.numpy as jnp
from brax.envs.base import State
from brax.envs.half_cheetah import Halfcheetah
from brax.envs.humanoid import Humanoid

from ._common import EPISODE_LENGTH, _settle, _ShapeCache, _to_ctrl


class SparseHalfcheetah(_ShapeCache, Halfcheetah):
    """Brax's MJX half-cheetah with the sparseMuJoCo reward: 1 when |qpos[0]| >= x_threshold (15), else 0.

    qpos[0] is the root's x (rootx slide joint), read from the physics state after the step. No
    control cost, never terminates (the time limit ends episodes). Observation and reset are Brax's
    (obs 17: qpos without x, qvel).
    """

    episode_length = EPISODE_LENGTH

    def __init__(self, x_threshold: float = 15.0, **kwargs):
        kwargs["backend"] = "mjx"
        super().__init__(**kwargs)
        self.x_threshold = float(x_threshold)

    def sparse_reward(self, ps) -> jax.Array:
        return jnp.where(jnp.abs(ps.qpos[0]) >= self.x_threshold, 1.0, 0.0).astype(jnp.float32)

    def reset(self, rng: jax.Array) -> State:
        state = super().reset(rng)
        zero = jnp.zeros((), jnp.float32)
        return _settle(state.replace(metrics={"x_position": state.pipeline_state.qpos[0]}, reward=zero,
                                     done=zero))

    def step(self, state: State, action: jax.Array) -> State:
        ps = self.pipeline_step(state.pipeline_state, action)
        return _settle(state.replace(
            pipeline_state=ps, obs=self._get_obs(ps), reward=self.sparse_reward(ps),
            done=jnp.zeros((), jnp.float32), metrics={"x_position": ps.qpos[0]},
        ))


def sparse_halfcheetah(**kwargs) -> SparseHalfcheetah:
    """Sparse half-cheetah (x_threshold=15): obs 17, action 6."""
    return SparseHalfcheetah(**kwargs)


class SparseHumanoid(_ShapeCache, Humanoid):
    """Brax's MJX humanoid with the sparseMuJoCo reward.

    reward 1 when |x of the mass-weighted centre of mass| >= com_threshold (0.6), else 0, where the COM
    is sum_b mass_b * xipos_b / sum_b mass_b from the MJX data (xipos of the last physics sub-step);
    no alive bonus, no control cost. done when the torso height qpos[2] leaves healthy_z_range [1, 2].
    Observation and reset are Brax's humanoid ones (obs 244; the gym version's 376 also has cinert/cvel
    in MuJoCo's layout and external contact forces).
    """

    episode_length = EPISODE_LENGTH

    def __init__(self, com_threshold: float = 0.6, healthy_z_range=(1.0, 2.0), **kwargs):
        kwargs["backend"] = "mjx"
        super().__init__(healthy_z_range=healthy_z_range, **kwargs)
        self.com_threshold = float(com_threshold)
        self._mass = jnp.asarray(self.sys.mj_model.body_mass, jnp.float32)

    def com(self, ps) -> jax.Array:
        return jnp.sum(self._mass[:, None] * ps.xipos, axis=0) / jnp.sum(self._mass)

    def sparse_reward(self, ps) -> jax.Array:
        return jnp.where(jnp.abs(self.com(ps)[0]) >= self.com_threshold, 1.0, 0.0).astype(jnp.float32)

    def terminated(self, ps) -> jax.Array:
        lo, hi = self._healthy_z_range
        z = ps.qpos[2]
        return jnp.where((z < lo) | (z > hi), 1.0, 0.0).astype(jnp.float32)

    def reset(self, rng: jax.Array) -> State:
        state = super().reset(rng)
        zero = jnp.zeros((), jnp.float32)
        return _settle(state.replace(metrics={"com_x": self.com(state.pipeline_state)[0]}, reward=zero,
                                     done=zero))

    def step(self, state: State, action: jax.Array) -> State:
        ctrl = _to_ctrl(self.sys, action)
        ps = self.pipeline_step(state.pipeline_state, ctrl)
        return _settle(state.replace(
            pipeline_state=ps, obs=self._get_obs(ps, ctrl), reward=self.sparse_reward(ps),
            done=self.terminated(ps), metrics={"com_x": self.com(ps)[0]},
        ))


def sparse_humanoid(**kwargs) -> SparseHumanoid:
    """Sparse humanoid (com_threshold=0.6, healthy_z_range=(1, 2)): obs 244, action 17."""
    return SparseHumanoid(**kwargs)
