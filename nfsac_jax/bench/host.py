"""The host runner's speed at the paper protocol (`nfsac bench host`): env steps per second of a
host-stepped gymnasium task (host steps + the one jitted call per step), after a warm-up that
includes the compile; no evaluation; then where a step's time goes (`parts_ms`,
host_runner.benchmark). `--optimizer-layouts`, `--host-schedules` and `--host-workers` time each preset once
per value (their product), side by side in one process. docs/BENCHMARKS.md ("Host tasks") has the measured figures.

The 1M-step estimate is the timed rate extrapolated (updates run at every timed step); the issue's
target is a 5-seed 1M-step run in <= 20 minutes on one GPU.
"""
from __future__ import annotations

import argparse

from nfsac_jax.bench import counts


def run(argv: list[str]) -> dict:
    import jax

    from nfsac_jax import host_runner
    from nfsac_jax.config import ConfigError, resolve, validate

    p = argparse.ArgumentParser(prog="nfsac bench host")
    p.add_argument("--presets", default="gym_hopper-sacnf-paper,gym_hopper-sac-paper",
                   help="comma-separated host presets, timed one after the other")
    p.add_argument("--seeds", type=int, default=5)
    p.add_argument("--steps", type=int, default=2000, help="timed iterations")
    p.add_argument("--warmup", type=int, default=300, help="iterations before timing (>= the batch size, so every timed step updates)")
    p.add_argument("--probe", type=int, default=200,
                   help="iterations after the timed ones with a wait after each part (parts_ms; 0: none)")
    p.add_argument("--optimizer-layouts", default="",
                   help="comma-separated, e.g. flat,per_leaf: each preset once per layout, side by side "
                        "(default: the preset's own; the gym presets use flat)")
    p.add_argument("--host-schedules", default="",
                   help="comma-separated, e.g. serial,overlap: each preset once per schedule, side by side "
                        "(default: the preset's own, serial)")
    p.add_argument("--host-workers", default="",
                   help="comma-separated, e.g. 0,5: each preset once per worker count, side by side (default: the "
                        "preset's own, 0)")
    args = p.parse_args(argv)  # steps and probe: host_runner.benchmark refuses them before building
    cfgs = []
    variants = [{}]  # the fields given side by side: one row per combination, named by them
    for field, given in (("optimizer_layout", args.optimizer_layouts), ("host_schedule", args.host_schedules),
                         ("host_workers", args.host_workers)):
        values = counts(field, given, minimum=0) if field == "host_workers" else [x for x in given.split(",") if x]
        if values:
            variants = [dict(v, **{field: x}) for v in variants for x in values]
    for name in args.presets.split(","):
        for fields in variants:
            cfg = validate(resolve(name, seeds=args.seeds, **fields))
            if args.warmup < cfg.batch_size:
                raise ConfigError("warmup", f"expected >= the batch size {cfg.batch_size} (so timed steps update), got {args.warmup}")
            cfgs.append((" ".join([name] + [f"{k}={v}" for k, v in fields.items()]), cfg))
    rows = {}
    for name, cfg in cfgs:
        r = host_runner.benchmark(cfg, steps=args.steps, warmup=args.warmup, probe=args.probe)
        r["hours_per_1m_steps"] = round(1e6 / r["iterations_per_s"] / 3600.0, 2)
        rows[name] = r
    return {"device": str(jax.devices()[0].device_kind), "backend": jax.default_backend(), "rows": rows}
