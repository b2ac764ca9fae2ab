"""Humanoid (rllab): rllab's simple_humanoid reward, termination and observation on Brax's MJX humanoid."""
from __future__ import annotations

from typing import Dict, Optional

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from brax.envs.base import State
from brax.envs.humanoid import Humanoid
from mujoco import mjx

from ._common import EPISODE_LENGTH, _f32, _settle, _ShapeCache, _to_ctrl


class HumanoidRllab(_ShapeCache, Humanoid):
    """rllab's `SimpleHumanoidEnv` reward, termination and observation on Brax's MJX humanoid.

    reward = v_x + alive_bonus - 0.5*ctrl_cost_coeff*||ctrl/scale||^2
             - 0.5*impact_cost_coeff*||clip(cfrc_ext, -1, 1)||^2 - 0.5*vel_deviation_cost_coeff*||(v_y, v_z)||^2
    with alive_bonus 0.2, ctrl 1e-3, impact 1e-5, vel_deviation 1e-2 (rllab's defaults), scale = half the
    control range per actuator (so ctrl/scale is the [-1, 1] action for this symmetric range), and v the
    linear velocity of the torso subtree's centre of mass (rllab's `get_body_comvel("torso")`; the torso
    is the root, so this is the whole body's COM velocity). v is computed exactly from the MJX data:
    v = sum_b m_b (cvel_b.lin + cvel_b.ang x (xipos_b - subtree_com[root])) / sum_b m_b over the torso's
    subtree (MuJoCo's cvel is the spatial velocity expressed at subtree_com of the root).
    done when the root height qpos[2] leaves [0.8, 2.0] (`healthy_z_range`).

    Observation (122 = 24 + 23 + 72 + 3): [qpos (24, x and y included, as rllab), qvel (23),
    clip(cfrc_ext, -1, 1) (12 bodies x 6, world body included, MuJoCo's (torque, force) layout),
    subtree_com of the torso (3)].

    MJX data and cfrc_ext: MJX's step does not fill cfrc_ext (like MuJoCo, it is computed by
    rne_postconstraint only when a sensor needs it), so each step calls `mujoco.mjx.rne_postconstraint`
    on the final sub-step's data; this is the exact MuJoCo quantity (external contact/perturbation
    wrench per body, in the COM frame), for the state at the start of the last physics sub-step.
    subtree_com and cvel are likewise from the start of the last sub-step, while rllab calls mj_forward
    after stepping (a 0.003 s lag here; we skip the extra forward pass for speed).

    Deviations from rllab: Brax's humanoid.xml lets only the two feet collide with the floor (gym's
    humanoid.xml collides every geom, self-collisions included), so cfrc_ext holds foot contacts only;
    Brax's MJX solver settings (Newton, 1 iteration) and timestep (5 x 0.003 s = 0.015 s per env step)
    replace rllab's model options. Reset as rllab's MujocoEnv: qpos0 + N(0, 0.01^2), qvel N(0, 0.1^2).
    """

    episode_length = EPISODE_LENGTH

    def __init__(
        self,
        alive_bonus: float = 0.2,
        ctrl_cost_coeff: float = 1e-3,
        impact_cost_coeff: float = 1e-5,
        vel_deviation_cost_coeff: float = 1e-2,
        healthy_z_range=(0.8, 2.0),
        qpos_noise: float = 0.01,
        qvel_noise: float = 0.1,
        **kwargs,
    ):
        kwargs["backend"] = "mjx"
        super().__init__(healthy_z_range=healthy_z_range, **kwargs)
        self._alive_bonus = float(alive_bonus)
        self._ctrl_cost_coeff = float(ctrl_cost_coeff)
        self._impact_cost_coeff = float(impact_cost_coeff)
        self._vel_dev_coeff = float(vel_deviation_cost_coeff)
        self._qpos_noise = float(qpos_noise)
        self._qvel_noise = float(qvel_noise)
        mj = self.sys.mj_model
        self._torso = mujoco.mj_name2id(mj, mujoco.mjtObj.mjOBJ_BODY, "torso")
        # bodies in the torso's subtree (the torso and all its descendants)
        parent = np.asarray(mj.body_parentid)
        in_subtree = np.zeros(mj.nbody, bool)
        for b in range(mj.nbody):
            a = b
            while a > 0 and a != self._torso:
                a = parent[a]
            in_subtree[b] = a == self._torso
        self._subtree_mass = jnp.asarray(np.where(in_subtree, mj.body_mass, 0.0), jnp.float32)
        self._rootid = jnp.asarray(mj.body_rootid)
        lo, hi = np.asarray(mj.actuator_ctrlrange).T
        self._ctrl_scale = jnp.asarray((hi - lo) * 0.5, jnp.float32)

    # physics-state functions -------------------------------------------------------------------
    def cfrc_ext(self, ps) -> jax.Array:
        """[nbody, 6] external wrenches from MJX (rne_postconstraint on the given data)."""
        return mjx.rne_postconstraint(self.sys, ps)._impl.cfrc_ext

    def torso_com_velocity(self, ps) -> jax.Array:
        """Linear velocity of the torso subtree's centre of mass, [3]."""
        ang, lin = ps.cvel[:, :3], ps.cvel[:, 3:]
        offset = ps.xipos - ps.subtree_com[self._rootid]
        vel = lin + jnp.cross(ang, offset)
        m = self._subtree_mass
        return jnp.sum(m[:, None] * vel, axis=0) / jnp.sum(m)

    def terminated(self, ps) -> jax.Array:
        lo, hi = self._healthy_z_range
        z = ps.qpos[2]
        return jnp.where((z < lo) | (z > hi), 1.0, 0.0).astype(jnp.float32)

    def reward_terms(self, ps, ctrl: jax.Array, cfrc_ext: jax.Array) -> Dict[str, jax.Array]:
        comvel = self.torso_com_velocity(ps)
        ctrl_cost = 0.5 * self._ctrl_cost_coeff * jnp.sum(jnp.square(ctrl / self._ctrl_scale))
        impact_cost = 0.5 * self._impact_cost_coeff * jnp.sum(jnp.square(jnp.clip(cfrc_ext, -1.0, 1.0)))
        vel_dev_cost = 0.5 * self._vel_dev_coeff * jnp.sum(jnp.square(comvel[1:]))
        return {
            "lin_vel_reward": comvel[0],
            "alive_bonus": _f32(self._alive_bonus),
            "ctrl_cost": ctrl_cost,
            "impact_cost": impact_cost,
            "vel_deviation_cost": vel_dev_cost,
        }

    def reward(self, ps, ctrl: jax.Array, cfrc_ext: Optional[jax.Array] = None) -> jax.Array:
        cfrc = self.cfrc_ext(ps) if cfrc_ext is None else cfrc_ext
        t = self.reward_terms(ps, ctrl, cfrc)
        return t["lin_vel_reward"] + t["alive_bonus"] - t["ctrl_cost"] - t["impact_cost"] - t["vel_deviation_cost"]

    def _rllab_obs(self, ps, cfrc_ext: jax.Array) -> jax.Array:
        return jnp.concatenate([
            ps.qpos, ps.qvel, jnp.clip(cfrc_ext, -1.0, 1.0).ravel(), ps.subtree_com[self._torso],
        ])

    # protocol ---------------------------------------------------------------------------------
    def reset(self, rng: jax.Array) -> State:
        k1, k2 = jax.random.split(rng)
        qpos = self.sys.init_q + self._qpos_noise * jax.random.normal(k1, (self.sys.q_size(),))
        qvel = self._qvel_noise * jax.random.normal(k2, (self.sys.qd_size(),))
        ps = self.pipeline_init(qpos, qvel)
        obs = self._rllab_obs(ps, self.cfrc_ext(ps))
        zero = jnp.zeros((), jnp.float32)
        metrics = {k: zero for k in ("lin_vel_reward", "alive_bonus", "ctrl_cost", "impact_cost",
                                     "vel_deviation_cost", "x_position")}
        return _settle(State(ps, obs, zero, zero, metrics, {}))

    def step(self, state: State, action: jax.Array) -> State:
        ctrl = _to_ctrl(self.sys, action)
        ps = self.pipeline_step(state.pipeline_state, ctrl)
        cfrc = self.cfrc_ext(ps)
        terms = self.reward_terms(ps, ctrl, cfrc)
        reward = (terms["lin_vel_reward"] + terms["alive_bonus"] - terms["ctrl_cost"]
                  - terms["impact_cost"] - terms["vel_deviation_cost"])
        metrics = dict(terms, x_position=ps.qpos[0])
        return _settle(state.replace(pipeline_state=ps, obs=self._rllab_obs(ps, cfrc), reward=reward,
                                     done=self.terminated(ps), metrics=metrics))


def humanoid_rllab(**kwargs) -> HumanoidRllab:
    """rllab's simple_humanoid task on the MJX humanoid: obs 122, action 17."""
    return HumanoidRllab(**kwargs)
