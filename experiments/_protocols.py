"""The three protocols every MuJoCo-family preset comes in, and the per-algorithm settings.

paper: 1 environment, 1 update per step, 10,000 uniform random start steps, 1M steps (3M for rllab
       humanoid), evaluation every 10,000 steps with 10 deterministic episodes, 5 seeds.
fast:  128 environments per seed, 16 updates per iteration (update-to-data ratio 1/8) with batch
       512, the same number of environment steps (rounded up to whole evaluation segments of
       10,240 = 80 iterations), evaluation every 10,240 steps with 10 episodes, 5 vmapped seeds,
       eval_mode "overlap": the evaluation episodes step inside the training iterations' batched
       environment step and are reported when they finish (13 segments later for 1,000-step
       episodes; the last ones at the end). Why: on the H100 one batched MJX hopper step took 12 ms
       whether it held 10 or 128 environments (latency-bound), so a separate 1,000-step evaluation
       cost as long as 1,000 training iterations (128,000 environment steps at ~15 ms each with 16
       updates): ~90% of the wall time on halfcheetah, whose episodes last. The same evaluations as
       eval_mode "end" (tests/test_eval_overlap.py); the speed-up on the GPU is not measured yet.
gpu:   the update-to-data-1 protocol of the paper's tables on a GPU: 64 environments per seed, 64
       updates per iteration with batch 256 (the paper's), i.e. one update of 256 samples per
       environment step as in the paper, CleanRL and SB3 (fast: 1/8 update of 512); everything else
       as fast (5 vmapped seeds, 10,240 start steps, evaluation every 10,240 steps with 10 episodes,
       overlapped), and matmul precision "default" (TF32 on an NVIDIA GPU; plain float32 on the
       CPU): hopper SAC learned as it did at "highest" over a full 5-seed run (docs/RESULTS.md, "TF32
       on hopper"), and 64 seeds trained 1.73x faster (docs/BENCHMARKS.md). The core table's runs of
       2026-12-21/22 were trained at "highest" (each run's config.json says so). Measured cost:
       docs/BENCHMARKS.md.
All write a full checkpoint (replay included) every ~100,000 steps and at the end.
"""

PROTOCOLS = {
    "paper": dict(num_envs=1, updates_per_iter=1, batch_size=256, start_steps=10_000, eval_every=10_000,
                  eval_episodes=10, seeds=5, checkpoint_every=100_000),
    "fast": dict(num_envs=128, updates_per_iter=16, batch_size=512, start_steps=10_240, eval_every=10_240,
                 eval_episodes=10, seeds=5, checkpoint_every=102_400, eval_mode="overlap"),
    "gpu": dict(num_envs=64, updates_per_iter=64, batch_size=256, start_steps=10_240, eval_every=10_240,
                eval_episodes=10, seeds=5, checkpoint_every=102_400, eval_mode="overlap",
                matmul_precision="default"),
}

# Shared by every agent (paper + public SAC-NF code defaults).
COMMON = dict(buffer_size=1_000_000, lr=3e-4, gamma=0.99, tau=0.005, critic_hidden=(256, 256), critic="q")

# Gaussian SAC baseline: two hidden layers of 256; the SAC paper's automatic temperature.
SAC = dict(algo="sac", policy="gaussian", flows=0, hidden=(256, 256), base="conditional", autotune=True, alpha=1.0)
# TD3 (supplementary baseline): deterministic actor of two layers of 256.
TD3 = dict(algo="td3", policy="gaussian", flows=0, hidden=(256, 256), base="conditional", alpha=0.0)


def sacnf(flows, kind="radial", alpha=0.05, base="average"):
    """SAC-NF: one hidden layer of 256 (state embedding), then `flows` flows, fixed alpha."""
    return dict(algo="sac", policy=kind, flows=flows, hidden=(256,), base=base, alpha=alpha, autotune=False)


def steps_for(protocol, steps):
    every = PROTOCOLS[protocol]["eval_every"]
    return -(-steps // every) * every


def presets_for(task, agents, steps=1_000_000, name=None):
    """{f"{name}-{agent}-{protocol}": config} for every agent and both protocols."""
    out = {}
    for agent, values in agents.items():
        for protocol, proto in PROTOCOLS.items():
            out[f"{name or task}-{agent}-{protocol}"] = dict(
                COMMON, **proto, **values, env=task, steps=steps_for(protocol, steps))
    return out
