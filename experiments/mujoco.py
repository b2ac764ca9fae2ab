"""The MuJoCo table (paper Table 1 and supplementary): SAC, SAC-NF and TD3 on six tasks.

SAC-NF settings per task from the supplementary table (all radial, alpha 0.05):
Ant 4 average, HalfCheetah 3 conditional, Hopper 5 average, Humanoid 4 average,
Walker2d 5 conditional, Humanoid (rllab) 2 conditional (3M steps).
Presets: f"{task}-{sac|sacnf|td3}-{paper|fast|gpu}"; ant_no_termination-{sac|sacnf}-{paper|fast|gpu}
(a diagnostic, not a paper task; below).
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

# Not a paper task: ant whose episodes end only at the time limit, the test of whether early
# terminations keep every trainer standing on Brax's ant (docs/RESULTS.md, "Ant"). Ant's SAC and
# SAC-NF settings under presets of their own, so its runs never read as ant's in a table.
PRESETS.update(presets_for("ant_no_termination", {"sac": SAC, "sacnf": TASKS["ant"][0]}))

DEFAULT_PRESETS = {task: f"{task}-sacnf-fast" for task in TASKS}
