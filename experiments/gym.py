"""The paper's own setting: gymnasium's MuJoCo tasks stepped on the host (nfsac_jax/host_runner.py),
1 environment and 1 update per step (the paper protocol), with the MuJoCo table's agents
(experiments/mujoco.py: SAC, SAC-NF with the supplementary table's flows, TD3).
Presets: f"gym_{task}-{sac|sacnf|td3}-paper" on gym:{Task}-v5; `--env gym:{Task}-v4` for v4.
"""
from experiments._protocols import COMMON, PROTOCOLS, SAC, TD3
from experiments.mujoco import TASKS

IDS = {"hopper": "Hopper", "walker2d": "Walker2d", "halfcheetah": "HalfCheetah", "ant": "Ant", "humanoid": "Humanoid"}

PRESETS = {}
DEFAULT_PRESETS = {}
for _task, _gym in IDS.items():
    _nf, _steps = TASKS[_task]
    for _agent, _values in {"sac": SAC, "sacnf": _nf, "td3": TD3}.items():
        # optimizer_layout flat: the same Adam on one vector per group (tests/test_optimizer.py), so
        # the per-step jitted call passes ~56 arrays, not ~100; each costs host dispatch time
        # (docs/BENCHMARKS.md, host tasks)
        PRESETS[f"gym_{_task}-{_agent}-paper"] = dict(
            COMMON, **PROTOCOLS["paper"], **_values, env=f"gym:{_gym}-v5", steps=_steps, optimizer_layout="flat")
    for _v in ("v5", "v4"):
        DEFAULT_PRESETS[f"gym:{_gym}-{_v}"] = f"gym_{_task}-sacnf-paper"
