"""The paper's MuJoCo tasks on Brax's MJX pipeline.

Every factory returns an environment with the project's protocol (`envs.base`): reset(key) -> State,
step(state, action) -> State, observation_size, action_size and `episode_length = 1000`. Actions are
in [-1, 1]; they are mapped linearly onto the actuators' control range, as in Brax. Brax's own
EpisodeWrapper/AutoResetWrapper are never applied (`envs.make` adds ours).

Standard tasks (Brax's own tasks, backend "mjx", keyword options go to Brax's constructor):
    ant, halfcheetah, hopper, humanoid, walker2d
Custom tasks, built by subclassing Brax's MJX environments and reusing their physics pipeline:
    humanoid_rllab            rllab's simple_humanoid reward/termination/observation (`HumanoidRllab`)
    sparse_halfcheetah        reward 1 when |x of the root| >= 15 (`SparseHalfcheetah`)
    sparse_humanoid           reward 1 when |x of the centre of mass| >= 0.6 (`SparseHumanoid`)
    humanoid_flagrun          run to a flag that moves when reached (`HumanoidFlagrun`)
    humanoid_flagrun_harder   the same, starting lying down and with random pushes (`HumanoidFlagrunHarder`)

Physics state. `state.pipeline_state` is Brax's MJX state, an `mujoco.mjx.Data` (qpos, qvel, xpos,
xipos, subtree_com, cvel, ...). After a step, `qpos`/`qvel` are the new state, while the derived
quantities (xipos, subtree_com, cvel, contacts) are those MuJoCo computed at the start of the last
physics sub-step (MuJoCo's mj_step convention; one sub-step is 0.003 s of the 0.015 s env step).
Rewards that read positions read `qpos` where possible. Each custom task exposes its reward and
termination as separate methods of the physics state so they can be checked directly.

All states leave reset and step with strongly typed float32 reward/done/metrics, so a jitted function
that takes a state does not retrace when it is fed its own output.
"""
from __future__ import annotations

import copy
import math
from typing import Any, Dict, Optional, Sequence

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from brax.envs import get_environment
from brax.envs.base import State
from brax.envs.half_cheetah import Halfcheetah
from brax.envs.humanoid import Humanoid
from brax.io import mjcf
from mujoco import mjx

EPISODE_LENGTH = 1000
# envs.make_task wraps every task of this module in envs.Traced: an MJX step or reset takes seconds
# to trace, and a training run calls them from several programs and sites
TRACE_ONCE = True


# --------------------------------------------------------------------------------------------------
# helpers


def _f32(x) -> jax.Array:
    return jnp.asarray(x, dtype=jnp.float32)


def _settle(state: State) -> State:
    """Strong float32 reward, done and metrics (Brax mixes weakly typed Python floats in)."""
    return state.replace(
        reward=_f32(state.reward),
        done=_f32(state.done),
        metrics={k: _f32(v) for k, v in state.metrics.items()},
    )


def _raw_key(key: jax.Array) -> jax.Array:
    """Keys kept in info are raw uint32 arrays, so wrappers can jnp.where over them."""
    if jnp.issubdtype(key.dtype, jax.dtypes.prng_key):
        return jax.random.key_data(key)
    return key


def _quat_mul(a: jax.Array, b: jax.Array) -> jax.Array:
    """Hamilton product of (w, x, y, z) quaternions."""
    aw, ax, ay, az = a[0], a[1], a[2], a[3]
    bw, bx, by, bz = b[0], b[1], b[2], b[3]
    return jnp.stack([
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    ])


def _quat_rotate(q: jax.Array, v: jax.Array) -> jax.Array:
    """Rotate vector v by unit quaternion q = (w, x, y, z)."""
    w, u = q[0], q[1:]
    return v + 2.0 * jnp.cross(u, jnp.cross(u, v) + w * v)


def _axis_quat(axis: Sequence[float], angle) -> jax.Array:
    half = 0.5 * jnp.asarray(angle, jnp.float32)
    axis = jnp.asarray(axis, jnp.float32)
    return jnp.concatenate([jnp.cos(half)[None], jnp.sin(half) * axis])


def _to_ctrl(sys, action: jax.Array) -> jax.Array:
    """[-1, 1] -> actuator control range (Brax's mapping)."""
    lo = sys.actuator.ctrl_range[:, 0]
    hi = sys.actuator.ctrl_range[:, 1]
    return (action + 1.0) * (hi - lo) * 0.5 + lo


class _ShapeCache:
    """observation_size by tracing reset once (Brax's property runs reset eagerly, which is slow)."""

    _obs_size: Optional[int] = None

    @property
    def observation_size(self) -> int:
        if self._obs_size is None:
            shape = jax.eval_shape(self.reset, jax.random.PRNGKey(0)).obs.shape
            self._obs_size = int(shape[-1])
        return self._obs_size


# --------------------------------------------------------------------------------------------------
# 1. Brax's own tasks


class BraxTask:
    """A thin delegate around a Brax MJX environment: adds `episode_length`, strong dtypes, nothing else."""

    def __init__(self, name: str, episode_length: int = EPISODE_LENGTH, **kwargs):
        kwargs.setdefault("backend", "mjx")
        self.name = name
        self.env = get_environment(name, **kwargs)
        self.episode_length = int(episode_length)
        self._obs_size: Optional[int] = None

    def __getattr__(self, name):  # sys, dt, backend, pipeline_init, ... come from the Brax env
        if name == "env":
            raise AttributeError(name)
        return getattr(self.env, name)

    @property
    def unwrapped(self):
        return self

    @property
    def observation_size(self) -> int:
        if self._obs_size is None:
            self._obs_size = int(jax.eval_shape(self.env.reset, jax.random.PRNGKey(0)).obs.shape[-1])
        return self._obs_size

    @property
    def action_size(self) -> int:
        return self.env.action_size

    def reset(self, key: jax.Array) -> State:
        return _settle(self.env.reset(key))

    def step(self, state: State, action: jax.Array) -> State:
        return _settle(self.env.step(state, action))


def ant(**kwargs) -> BraxTask:
    """Brax `ant` (MJX): obs 27, action 8."""
    return BraxTask("ant", **kwargs)


def halfcheetah(**kwargs) -> BraxTask:
    """Brax `halfcheetah` (MJX): obs 17, action 6."""
    return BraxTask("halfcheetah", **kwargs)


def hopper(**kwargs) -> BraxTask:
    """Brax `hopper` (MJX): obs 11, action 3."""
    return BraxTask("hopper", **kwargs)


def humanoid(**kwargs) -> BraxTask:
    """Brax `humanoid` (MJX): obs 244, action 17."""
    return BraxTask("humanoid", **kwargs)


def walker2d(**kwargs) -> BraxTask:
    """Brax `walker2d` (MJX): obs 17, action 6."""
    return BraxTask("walker2d", **kwargs)


# --------------------------------------------------------------------------------------------------
# 2. Humanoid (rllab)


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


# --------------------------------------------------------------------------------------------------
# 3. Sparse tasks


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


# --------------------------------------------------------------------------------------------------
# 4. Flagrun


def _lying_root_height(mj: mujoco.MjModel, qpos: np.ndarray, margin: float = 0.005) -> float:
    """Root height that puts the lowest colliding geom `margin` above the floor for this pose."""
    d = mujoco.MjData(mj)
    q = np.array(qpos, dtype=np.float64)
    q[2] = 0.0
    d.qpos[:] = q
    mujoco.mj_kinematics(mj, d)
    lowest = np.inf
    for g in range(mj.ngeom):
        if mj.geom_bodyid[g] == 0:  # the floor
            continue
        c = d.geom_xpos[g]
        r = d.geom_xmat[g].reshape(3, 3)
        size = mj.geom_size[g]
        t = mj.geom_type[g]
        if t == mujoco.mjtGeom.mjGEOM_SPHERE:
            low = c[2] - size[0]
        elif t == mujoco.mjtGeom.mjGEOM_CAPSULE:
            low = c[2] - abs(r[2, 2]) * size[1] - size[0]
        elif t == mujoco.mjtGeom.mjGEOM_BOX:
            low = c[2] - np.sum(np.abs(r[2, :]) * size)
        else:
            low = c[2] - mj.geom_rbound[g]
        lowest = min(lowest, low)
    return float(-lowest + margin)


class HumanoidFlagrun(_ShapeCache, Humanoid):
    """A JAX-native analog of PyBullet's HumanoidFlagrunBulletEnv on Brax's MJX humanoid.

    A flag (target on the ground) is placed uniformly in [-13.125, 13.125] x [-6.25, 6.25] m around the
    world origin (PyBullet: the stadium's half-length/half-width 26.25 x 12.5 times its `more_compact`
    0.5); the humanoid starts at the origin facing a random yaw. When the torso (root, qpos[0:2]) is
    within `flag_radius` (1 m) of the flag, or after `flag_timeout` steps (150, PyBullet's 600 /
    frame_skip) with the same flag, the flag moves to a new random spot. Keys and counters live in
    info: flag [2], flag_key (raw uint32 key), flag_steps (int32), frame (int32, steps since reset).

    reward = progress + alive - costs, with
        progress = (d_before - d_after) / dt, d = ||flag - torso xy|| for the flag of this step (PyBullet's
                   potential difference; a new flag never makes a jump: both distances use the same flag)
        alive    = alive_bonus (2, PyBullet's humanoid) while healthy
        costs    = electricity_cost * mean(|a * 0.1 qvel_joint|) + stall_torque_cost * mean(a^2)
                   + joints_at_limit_cost * #(joints within 1% of a limit), with PyBullet's humanoid
                   constants 8.5 (= 4.25 * 2.0), 0.425 (= 4.25 * 0.1) and 0.1; a is the [-1, 1] action and
                   0.1 qvel is PyBullet's joint-speed scaling.
    done when the torso height qpos[2] leaves healthy_z_range [1.0, 2.0] (Brax's humanoid range).
    Observation (248): Brax's humanoid observation (244: qpos without x/y, qvel, COM inertia,
    COM velocity, actuator forces) + [flag - torso xy in the torso's heading frame (2), in the world
    frame (2)]; the heading is the direction of the torso's x axis projected on the ground.

    What differs from PyBullet: the physics engine (MuJoCo MJX instead of Bullet) and model (Brax's
    humanoid.xml: 1.4 m standing torso height, only the feet collide with the floor unless
    `body_floor_contacts`); the observation layout (PyBullet's 44-vector of body-frame speeds, roll,
    pitch, scaled joint positions/speeds and feet contacts vs Brax's humanoid obs + flag vector); distance
    measured from the torso instead of the mean of all parts; termination height 1.0 m of Brax's model
    instead of PyBullet's 0.78 (PyBullet gives -1 and ends the episode there); no feet-collision cost;
    dt 0.015 s instead of 0.0165 s.
    """

    episode_length = EPISODE_LENGTH

    def __init__(
        self,
        flag_radius: float = 1.0,
        flag_range=(13.125, 6.25),
        flag_timeout: int = 150,
        alive_bonus: float = 2.0,
        electricity_cost: float = 8.5,
        stall_torque_cost: float = 0.425,
        joints_at_limit_cost: float = 0.1,
        healthy_z_range=(1.0, 2.0),
        reset_noise_scale: float = 0.01,
        random_yaw: bool = True,
        body_floor_contacts: bool = False,
        **kwargs,
    ):
        kwargs["backend"] = "mjx"
        super().__init__(healthy_z_range=healthy_z_range, reset_noise_scale=reset_noise_scale, **kwargs)
        if body_floor_contacts:
            # Every humanoid geom collides with the floor (contype 1 vs the floor's conaffinity 1), still
            # not with each other (their conaffinity stays 0). Needed to lie on the ground.
            mj = copy.deepcopy(self.sys.mj_model)
            body_geoms = np.asarray(mj.geom_bodyid) > 0
            mj.geom_contype[body_geoms] = 1
            mj.geom_conaffinity[body_geoms] = 0
            sys = mjcf.load_model(mj)
            sys = sys.tree_replace({
                "opt.solver": mujoco.mjtSolver.mjSOL_NEWTON,
                "opt.disableflags": mujoco.mjtDisableBit.mjDSBL_EULERDAMP,
                "opt.iterations": 1,
                "opt.ls_iterations": 4,
            })
            self.sys = sys
        self.flag_radius = float(flag_radius)
        self.flag_range = jnp.asarray(flag_range, jnp.float32)
        self.flag_timeout = int(flag_timeout)
        self._alive = float(alive_bonus)
        self._electricity = float(electricity_cost)
        self._stall = float(stall_torque_cost)
        self._at_limit = float(joints_at_limit_cost)
        self._random_yaw = bool(random_yaw)
        mj = self.sys.mj_model
        joints = np.asarray(mj.actuator_trnid)[:, 0]
        self._act_dof = jnp.asarray(np.asarray(mj.jnt_dofadr)[joints])
        self._act_qpos = jnp.asarray(np.asarray(mj.jnt_qposadr)[joints])
        rng = np.asarray(mj.jnt_range)[joints]
        self._jnt_mid = jnp.asarray(rng.mean(axis=1), jnp.float32)
        self._jnt_half = jnp.asarray((rng[:, 1] - rng[:, 0]) * 0.5, jnp.float32)

    # flag and geometry ----------------------------------------------------------------------------
    def sample_flag(self, key: jax.Array) -> jax.Array:
        return jax.random.uniform(key, (2,), minval=-self.flag_range, maxval=self.flag_range)

    def flag_vector(self, ps, flag: jax.Array) -> jax.Array:
        """[flag - torso xy in the torso's heading frame (2), in the world frame (2)]."""
        rel = flag - ps.qpos[:2]
        fwd = _quat_rotate(ps.qpos[3:7], jnp.array([1.0, 0.0, 0.0]))
        yaw = jnp.arctan2(fwd[1], fwd[0])
        c, s = jnp.cos(yaw), jnp.sin(yaw)
        local = jnp.stack([c * rel[0] + s * rel[1], -s * rel[0] + c * rel[1]])
        return jnp.concatenate([local, rel])

    def terminated(self, ps) -> jax.Array:
        lo, hi = self._healthy_z_range
        z = ps.qpos[2]
        return jnp.where((z < lo) | (z > hi), 1.0, 0.0).astype(jnp.float32)

    def control_cost(self, ps, action: jax.Array) -> jax.Array:
        speed = 0.1 * ps.qvel[self._act_dof]
        pos = (ps.qpos[self._act_qpos] - self._jnt_mid) / self._jnt_half
        at_limit = jnp.sum(jnp.abs(pos) > 0.99).astype(jnp.float32)
        return (self._electricity * jnp.mean(jnp.abs(action * speed)) + self._stall * jnp.mean(jnp.square(action))
                + self._at_limit * at_limit)

    def _obs(self, ps, ctrl: jax.Array, flag: jax.Array) -> jax.Array:
        return jnp.concatenate([self._get_obs(ps, ctrl), self.flag_vector(ps, flag)])

    def _initial_pose(self, key: jax.Array, qpos: jax.Array):
        """Root orientation/height of the start pose; the plain task stands facing a random yaw."""
        yaw = jax.random.uniform(key, (), minval=-math.pi, maxval=math.pi) if self._random_yaw else 0.0
        quat = _axis_quat((0.0, 0.0, 1.0), yaw)
        return qpos.at[3:7].set(quat)

    def _extra_info(self, key: jax.Array) -> Dict[str, Any]:
        return {}

    # protocol ---------------------------------------------------------------------------------
    def reset(self, rng: jax.Array) -> State:
        rng = _raw_key(rng)
        k_q, k_v, k_pose, k_flag, k_carry, k_extra = jax.random.split(rng, 6)
        n = self._reset_noise_scale
        qpos = self.sys.init_q + jax.random.uniform(k_q, (self.sys.q_size(),), minval=-n, maxval=n)
        qpos = self._initial_pose(k_pose, qpos)
        qvel = jax.random.uniform(k_v, (self.sys.qd_size(),), minval=-n, maxval=n)
        ps = self.pipeline_init(qpos, qvel)
        flag = self.sample_flag(k_flag)
        info = {
            "flag": flag,
            "flag_key": k_carry,
            "flag_steps": jnp.zeros((), jnp.int32),
            "frame": jnp.zeros((), jnp.int32),
        }
        info.update(self._extra_info(k_extra))
        zero = jnp.zeros((), jnp.float32)
        metrics = {k: zero for k in ("progress", "alive", "control_cost", "flag_distance", "flags_reached")}
        metrics["flag_distance"] = jnp.linalg.norm(flag - ps.qpos[:2])
        obs = self._obs(ps, jnp.zeros(self.sys.act_size()), flag)
        return _settle(State(ps, obs, zero, zero, metrics, info))

    def _before_physics(self, state: State):
        """Hook for the harder task's pushes: returns (pipeline_state, info updates)."""
        return state.pipeline_state, {}

    def _alive_done(self, state: State, ps0, ps, info) -> tuple:
        """(alive bonus, progress multiplier, done, info updates) of the plain task."""
        done = self.terminated(ps)
        return _f32(self._alive), _f32(1.0), done, {}

    def step(self, state: State, action: jax.Array) -> State:
        info = dict(state.info)
        ps0, extra = self._before_physics(state)
        info.update(extra)
        ctrl = _to_ctrl(self.sys, action)
        ps = self.pipeline_step(ps0, ctrl)

        flag = info["flag"]
        d0 = jnp.linalg.norm(flag - ps0.qpos[:2])
        d1 = jnp.linalg.norm(flag - ps.qpos[:2])
        progress = (d0 - d1) / self.dt
        alive, progress_gate, done, extra = self._alive_done(state, ps0, ps, info)
        info.update(extra)
        cost = self.control_cost(ps, action)
        reward = progress_gate * progress + alive - cost

        # the flag moves when reached (or timed out); the observation shows the new one
        flag_steps = info["flag_steps"] + 1
        reached = d1 < self.flag_radius
        move = reached
        if self.flag_timeout > 0:
            move = move | (flag_steps >= self.flag_timeout)
        flag_key, sub = jax.random.split(info["flag_key"])
        new_flag = jnp.where(move, self.sample_flag(sub), flag)
        info.update(
            flag=new_flag,
            flag_key=flag_key,
            flag_steps=jnp.where(move, 0, flag_steps).astype(jnp.int32),
            frame=(info["frame"] + 1).astype(jnp.int32),
        )
        metrics = {
            "progress": progress,
            "alive": alive,
            "control_cost": cost,
            "flag_distance": jnp.linalg.norm(new_flag - ps.qpos[:2]),
            "flags_reached": state.metrics["flags_reached"] + reached.astype(jnp.float32),
        }
        obs = self._obs(ps, ctrl, new_flag)
        return _settle(state.replace(pipeline_state=ps, obs=obs, reward=reward, done=done, metrics=metrics,
                                     info=info))


def humanoid_flagrun(**kwargs) -> HumanoidFlagrun:
    """Flagrun on the MJX humanoid: obs 248, action 17."""
    return HumanoidFlagrun(**kwargs)


class HumanoidFlagrunHarder(HumanoidFlagrun):
    """HumanoidFlagrun that starts lying down and is pushed (analog of HumanoidFlagrunHarderBulletEnv).

    Start: with probability `lying_prob` (1.0 here; PyBullet lies down in half of the episodes) the
    root is pitched by +90 deg (on the belly) or -90 deg (on the back), with equal odds, then yawed at
    random; its height is set so the lowest geom is 5 mm above the floor (computed once with MuJoCo for
    each pose). Every humanoid geom collides with the floor in this task (Brax's model lets only the feet
    collide), so it can lie, crawl and get up.

    Pushes: at frames f > push_after (100) with f % push_every == 0 (30), if the robot is up (ground
    counter 0, as PyBullet), the root's linear velocity qvel[0:3] gets a horizontal kick of random
    direction and speed U(push_speed) = U(0.5, 0.75) m/s plus U(-0.025, 0.025) per axis. PyBullet throws
    a 1.2 kg cube at 20-30 m/s; on this 40 kg humanoid an impulse of 24-36 N s is a 0.6-0.9 m/s change of
    COM velocity if fully transferred; a velocity kick applies it to every body at once. info["push"] [3]
    is the last kick (zeros when none), info["push_key"] its key.

    Termination (falling cannot end the episode, the robot starts on the ground): a ground counter
    (info["ground_steps"]) goes up by one each step the torso height is below get_up_height (1.0) and
    down by one (to 0) otherwise; the episode ends when it reaches max_ground_steps (170, PyBullet's rule)
    or when the torso rises above 2.0 m.
    Reward (PyBullet's harder shaping): alive = alive_bonus * (1 + h) / 2 with h = clip(z, 0, 1.0) / 1.0, i.e.
    1..2; progress towards the flag counts only while the torso is up (no crawling, as PyBullet freezes
    the potential); getting up is rewarded by get_up_reward * (h_after - h_before) (PyBullet's 100x leak
    potential); the same control costs as the plain task.
    Observation (248) as the plain task.
    """

    def __init__(
        self,
        lying_prob: float = 1.0,
        push_every: int = 30,
        push_after: int = 100,
        push_speed=(0.5, 0.75),
        get_up_height: float = 1.0,
        max_ground_steps: int = 170,
        get_up_reward: float = 100.0,
        **kwargs,
    ):
        kwargs.setdefault("body_floor_contacts", True)
        super().__init__(**kwargs)
        self.lying_prob = float(lying_prob)
        self.push_every = int(push_every)
        self.push_after = int(push_after)
        self.push_speed = tuple(float(s) for s in push_speed)
        self.get_up_height = float(get_up_height)
        self.max_ground_steps = int(max_ground_steps)
        self.get_up_reward = float(get_up_reward)
        mj = self.sys.mj_model
        q0 = np.asarray(mj.qpos0, np.float64).copy()
        heights = []
        for pitch in (0.5 * math.pi, -0.5 * math.pi):
            q = q0.copy()
            q[3:7] = [math.cos(pitch / 2), 0.0, math.sin(pitch / 2), 0.0]
            heights.append(_lying_root_height(mj, q))
        self.lying_heights = tuple(heights)  # (belly, back)

    def _initial_pose(self, key: jax.Array, qpos: jax.Array):
        k_yaw, k_lie, k_side = jax.random.split(key, 3)
        yaw = jax.random.uniform(k_yaw, (), minval=-math.pi, maxval=math.pi) if self._random_yaw else 0.0
        lying = jax.random.uniform(k_lie) < self.lying_prob
        belly = jax.random.bernoulli(k_side)
        pitch = jnp.where(lying, jnp.where(belly, 0.5 * math.pi, -0.5 * math.pi), 0.0)
        z = jnp.where(lying, jnp.where(belly, self.lying_heights[0], self.lying_heights[1]), qpos[2])
        quat = _quat_mul(_axis_quat((0.0, 0.0, 1.0), yaw), _axis_quat((0.0, 1.0, 0.0), pitch))
        return qpos.at[3:7].set(quat).at[2].set(z)

    def _extra_info(self, key: jax.Array) -> Dict[str, Any]:
        return {
            "push_key": key,
            "push": jnp.zeros(3, jnp.float32),
            "ground_steps": jnp.zeros((), jnp.int32),
        }

    def _before_physics(self, state: State):
        info = state.info
        ps = state.pipeline_state
        frame = info["frame"]
        push_key, k_dir, k_speed, k_noise = jax.random.split(info["push_key"], 4)
        due = (frame > self.push_after) & (frame % self.push_every == 0) & (info["ground_steps"] == 0)
        angle = jax.random.uniform(k_dir, (), minval=-math.pi, maxval=math.pi)
        speed = jax.random.uniform(k_speed, (), minval=self.push_speed[0], maxval=self.push_speed[1])
        noise = jax.random.uniform(k_noise, (3,), minval=-0.025, maxval=0.025)
        kick = jnp.stack([speed * jnp.cos(angle), speed * jnp.sin(angle), 0.0]) + noise
        kick = jnp.where(due, kick, 0.0).astype(jnp.float32)
        qvel = ps.qvel.at[0:3].add(kick)
        ps = ps.replace(qvel=qvel, qd=qvel)
        return ps, {"push_key": push_key, "push": kick}

    def height_level(self, z: jax.Array) -> jax.Array:
        return jnp.clip(z, 0.0, self.get_up_height) / self.get_up_height

    def terminated_harder(self, ps, ground_steps: jax.Array) -> jax.Array:
        too_high = ps.qpos[2] > self._healthy_z_range[1]
        return jnp.where((ground_steps >= self.max_ground_steps) | too_high, 1.0, 0.0).astype(jnp.float32)

    def _alive_done(self, state: State, ps0, ps, info) -> tuple:
        z = ps.qpos[2]
        down = z < self.get_up_height
        g = info["ground_steps"]
        ground = jnp.where(down, g + 1, jnp.maximum(g - 1, 0)).astype(jnp.int32)
        h0, h1 = self.height_level(ps0.qpos[2]), self.height_level(z)
        alive = self._alive * 0.5 * (1.0 + h1) + self.get_up_reward * (h1 - h0)
        gate = jnp.where(down, 0.0, 1.0)
        done = self.terminated_harder(ps, ground)
        return alive, gate, done, {"ground_steps": ground}


def humanoid_flagrun_harder(**kwargs) -> HumanoidFlagrunHarder:
    """Flagrun starting lying down, with pushes: obs 248, action 17."""
    return HumanoidFlagrunHarder(**kwargs)
