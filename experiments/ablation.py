"""The conditional-vs-average ablation (supplementary): the same SAC-NF with the base scale either
state-dependent (conditional, sigma(s)) or a free vector (average), on every MuJoCo table task.
Presets: f"ablation_{task}-{conditional|average}-{paper|fast|gpu}".
"""
from experiments._protocols import presets_for, sacnf
from experiments.mujoco import TASKS

PRESETS = {}
for _task, (_nf, _steps) in TASKS.items():
    agents = {base: sacnf(_nf["flows"], base=base) for base in ("conditional", "average")}
    PRESETS.update(presets_for(_task, agents, steps=_steps, name=f"ablation_{_task}"))
