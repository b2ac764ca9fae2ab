"""nfsac-jax: SAC with normalizing-flow policies (SAC-NF, Mazoure et al. 2019) in JAX.

    from nfsac_jax import flows                    # radial / planar / IAF bijectors (distrax API)
    result = nfsac_jax.train(config)               # config: Config, dict, or preset name + overrides
    agent = nfsac_jax.load(run_dir, seed=0)        # agent.act(obs, key, deterministic=False)
"""
from __future__ import annotations

# importing envs chooses MuJoCo's OpenGL backend before anything imports MuJoCo (envs._gl)
import envs  # noqa: F401

__version__ = "0.1.0"


def train(config=None, *, resume: bool = False, overwrite: bool = False, progress: bool = False, **overrides):
    """Train and return a `runner.Result` (rows, summary, final state).

    `config` is a `Config`, a dict of fields, a preset name, or None (the env's default preset; with
    resume=True and out=DIR, the run's own config, as `nfsac train --out DIR --resume`); keyword
    overrides apply on top. Bad values raise `ConfigError` before anything compiles.
    A `sweep` with structural fields (e.g. sweep={"flows": [1, 4], "alpha": [0.05, 0.1]}) runs one
    program per structural setting and returns a `structural.Result` (nfsac_jax/structural.py).
    """
    import dataclasses

    from nfsac_jax import sweep as sweep_lib
    from nfsac_jax.config import Config, resolve
    from nfsac_jax.runner import resume_config, run

    resumed = resume_config(overrides["out"], overrides) if config is None and resume and overrides.get("out") else None
    if resumed is not None:  # the run's own config (and structural grid), the overrides on top
        config, grid = resumed
        if grid:
            config = dataclasses.replace(config, sweep=config.sweep + grid)
        overrides = {}
    if isinstance(config, Config):
        cfg = dataclasses.replace(config, **overrides) if overrides else config
        cfg = dataclasses.replace(cfg, sweep=sweep_lib.normalise(cfg.sweep))
    elif isinstance(config, dict):
        merged = dict(config, **overrides)
        cfg = resolve(merged.pop("preset", None), **merged)
    else:
        cfg = resolve(config, **overrides)
    continuous, grid = sweep_lib.split(cfg.sweep)
    cfg = dataclasses.replace(cfg, sweep=continuous)
    if grid:
        from nfsac_jax import structural

        return structural.run(cfg, grid, resume=resume, overwrite=overwrite, progress=progress)
    return run(cfg, resume=resume, overwrite=overwrite, progress=progress)


def load(run_dir: str, seed: int = 0, setting: int = 0):
    """The trained policy of `seed` in `run_dir` (of sweep setting number `setting`, in the order of
    summary.json's "settings"; 0 for a plain run): `agent.act(obs, key, deterministic=False)`.

    A missing folder or one that is not a run raises FileNotFoundError; a bad seed, or a bad
    observation, key or flag given to `act`, a one-line ValueError naming the argument."""
    from nfsac_jax.runner import load as _load

    return _load(run_dir, seed, setting)
