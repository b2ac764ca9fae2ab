"""The paper's toy experiments (supplementary): four-goal navigation and the deceptive pitfall room.

Paper: SAC-NF with 4 radial flows and one hidden layer of 8 units; SAC with two hidden layers of
16; batch 256; 500 epochs of 20 steps (10,000 environment steps).
"""
_COMMON = dict(
    steps=10_000,
    eval_every=1_000,
    eval_episodes=10,
    batch_size=256,
    buffer_size=10_000,
    start_steps=1_000,
    num_envs=1,
    updates_per_iter=1,
    critic_hidden=(64, 64),
    seeds=5,
    alpha=0.2,
    lr=3e-3,
)
_NF = dict(policy="radial", flows=4, hidden=(8,), base="conditional")
_SAC = dict(policy="gaussian", flows=0, hidden=(16, 16), base="conditional")

PRESETS = {
    # four_goals: a higher temperature (0.5, both agents) keeps the four symmetric modes in play.
    "four_goals-sacnf": dict(_COMMON, env="four_goals", **_NF, alpha=0.5),
    "four_goals-sac": dict(_COMMON, env="four_goals", **_SAC, alpha=0.5),
    "pitfall-sacnf": dict(_COMMON, env="pitfall", **_NF),
    "pitfall-sac": dict(_COMMON, env="pitfall", **_SAC),
}

DEFAULT_PRESETS = {"four_goals": "four_goals-sacnf", "pitfall": "pitfall-sacnf"}
