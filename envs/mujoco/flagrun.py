"""The flag runs (PyBullet's HumanoidFlagrun and HumanoidFlagrunHarder) on Brax's MJX humanoid."""
from __future__ import annotations

import copy
import math
from typing import Any, Dict

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from brax.envs.base import State
from brax.envs.humanoid import Humanoid
from brax.io import mjcf

from ._common import EPISODE_LENGTH, _axis_quat, _f32, _quat_mul, _quat_rotate, _raw_key, _settle, _ShapeCache, _to_ctrl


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
