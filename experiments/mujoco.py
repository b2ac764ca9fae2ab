"""The MuJoCo table (paper Table 1 and supplementary): SAC, SAC-NF and TD3 on six tasks.

SAC-NF settings per task from the supplementary table (all radial, alpha 0.05):
Ant 4 average, HalfCheetah 3 conditional, Hopper 5 average, Humanoid 4 average,
Walker2d 5 conditional, Humanoid (rllab) 2 conditional (3M steps).
Presets: f"{task}-{sac|sacnf|td3}-{paper|fast}".
"""
from experiments._protocols import SAC, TD3, presets_for, sacnf

TASKS = {
    "ant": (sacnf(4, base="average"), 1_000_000),
    "halfcheetah": (sacnf(3, base="conditional"), 1_000_000),
    "hopper": (sacnf(5, base="average"), 1_000_000),
    "humanoid": (sacnf(4, base="average"), 1_000_000),
    "walker2d": (sacnf(5, base="conditional"), 1_000_000),
    "humanoid_rllab": (sacnf(2, base="conditional"), 3_000_000),
}

PRESETS = {}
for _task, (_nf, _steps) in TASKS.items():
    PRESETS.update(presets_for(_task, {"sac": SAC, "sacnf": _nf, "td3": TD3}, steps=_steps))

DEFAULT_PRESETS = {task: f"{task}-sacnf-fast" for task in TASKS}
