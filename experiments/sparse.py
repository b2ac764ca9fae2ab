"""The sparse-reward table: SparseHalfCheetah and SparseHumanoid (sparseMuJoCo definitions).

SAC-NF uses its dense counterpart's settings (HalfCheetah: 3 radial conditional; Humanoid: 4 radial
average; the paper's NF/SAC parameter ratio for SparseHumanoid, 0.6, is Humanoid's).
"""
from experiments._protocols import SAC, TD3, presets_for, sacnf

TASKS = {
    "sparse_halfcheetah": sacnf(3, base="conditional"),
    "sparse_humanoid": sacnf(4, base="average"),
}

PRESETS = {}
for _task, _nf in TASKS.items():
    PRESETS.update(presets_for(_task, {"sac": SAC, "sacnf": _nf, "td3": TD3}))

DEFAULT_PRESETS = {task: f"{task}-sacnf-fast" for task in TASKS}
