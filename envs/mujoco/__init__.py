"""The paper's MuJoCo tasks on Brax's MJX pipeline.

Every factory returns an environment with the project's protocol (`envs.base`): reset(key) -> State,
step(state, action) -> State, observation_size, action_size and `episode_length = 1000`. Actions are
in [-1, 1]; they are mapped linearly onto the actuators' control range, as in Brax. Brax's own
EpisodeWrapper/AutoResetWrapper are never applied (`envs.make` adds ours).

Standard tasks (Brax's own tasks, backend "mjx", keyword options go to Brax's constructor):
    ant, halfcheetah, hopper, humanoid, walker2d
    ant_no_termination        Brax's ant with terminate_when_unhealthy=False (no early episode end;
                              not a paper task, a diagnostic: docs/RESULTS.md, "Ant")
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

The families live in one module each: brax_tasks (Brax's own), rllab, sparse, flagrun; _common holds
what they share.
"""
from __future__ import annotations

from ._common import EPISODE_LENGTH
from .brax_tasks import BraxTask, ant, ant_no_termination, halfcheetah, hopper, humanoid, walker2d
from .flagrun import HumanoidFlagrun, HumanoidFlagrunHarder, humanoid_flagrun, humanoid_flagrun_harder
from .rllab import HumanoidRllab, humanoid_rllab
from .sparse import SparseHalfcheetah, SparseHumanoid, sparse_halfcheetah, sparse_humanoid

# envs.make_task wraps every task of this module in envs.Traced: an MJX step or reset takes seconds
# to trace, and a training run calls them from several programs and sites
TRACE_ONCE = True

__all__ = ["EPISODE_LENGTH", "TRACE_ONCE", "BraxTask", "HumanoidRllab", "SparseHalfcheetah", "SparseHumanoid",
           "HumanoidFlagrun", "HumanoidFlagrunHarder", "ant", "ant_no_termination", "halfcheetah", "hopper",
           "humanoid", "walker2d", "humanoid_rllab", "sparse_halfcheetah", "sparse_humanoid", "humanoid_flagrun",
           "humanoid_flagrun_harder"]
