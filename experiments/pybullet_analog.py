"""The PyBullet table on JAX-native analogs (MJX humanoid, flagrun, flagrun-harder):
Gaussian SAC vs radial, planar and IAF flows, with the supplementary table's settings.

| task | radial | IAF | planar |  (flows, alpha, base)
| Humanoid | 3, 0.05, average | 3, 0.01, conditional | 4, 0.01, conditional |
| Flagrun | 5, 0.05, conditional | 4, 0.05, conditional | 3, 0.05, average |
| FlagrunHarder | 3, 0.05, conditional | 3, 0.01, average | 3, 0.05, average |
Presets: f"{name}-{gaussian|radial|planar|iaf}-{paper|fast|gpu}" with name pybullet_humanoid,
pybullet_flagrun, pybullet_flagrun_harder.
"""
from experiments._protocols import SAC, presets_for, sacnf

TABLE = {
    "pybullet_humanoid": ("humanoid", {"radial": sacnf(3, "radial", 0.05, "average"),
                                       "iaf": sacnf(3, "iaf", 0.01, "conditional"),
                                       "planar": sacnf(4, "planar", 0.01, "conditional")}),
    "pybullet_flagrun": ("humanoid_flagrun", {"radial": sacnf(5, "radial", 0.05, "conditional"),
                                              "iaf": sacnf(4, "iaf", 0.05, "conditional"),
                                              "planar": sacnf(3, "planar", 0.05, "average")}),
    "pybullet_flagrun_harder": ("humanoid_flagrun_harder", {"radial": sacnf(3, "radial", 0.05, "conditional"),
                                                            "iaf": sacnf(3, "iaf", 0.01, "average"),
                                                            "planar": sacnf(3, "planar", 0.05, "average")}),
}

PRESETS = {}
for _name, (_task, _flows) in TABLE.items():
    PRESETS.update(presets_for(_task, {"gaussian": SAC, **_flows}, name=_name))

DEFAULT_PRESETS = {"humanoid_flagrun": "pybullet_flagrun-radial-fast",
                   "humanoid_flagrun_harder": "pybullet_flagrun_harder-radial-fast"}
