"""A sweep's cost per agent vs seeds alone at the same agent count (`nfsac bench sweep`).

Three programs of the same agent count on one device, each a jit(vmap(segment)) timed per
segment after a warm-up (compile) call, in interleaved rounds (the machine may be shared):
    seeds_const   N seeds, hyperparameters as compile-time constants (the program before sweeps)
    seeds         N seeds, hyperparameters as traced inputs (what `nfsac train` runs now)
    sweep         the grid of --alphas x N/len(alphas) seeds, traced (one program)
Reported: median seconds per segment and per agent-segment, and the ratios to the first program
timed (seeds_const unless --programs leaves it out: the sweep's cost is then read against seeds).
"""
from __future__ import annotations

import argparse
import time

import jax
import numpy as np


PROGRAMS = ("seeds_const", "seeds", "sweep")


def run(argv: list[str]) -> dict:
    from nfsac_jax import sweep as sweep_lib
    from nfsac_jax.bench import time_interleaved
    from nfsac_jax.config import ConfigError, resolve, validate
    from nfsac_jax.trainer import Program

    p = argparse.ArgumentParser(prog="nfsac bench sweep")
    p.add_argument("--preset", default="four_goals-sacnf")
    p.add_argument("--agents", type=int, default=8)
    p.add_argument("--alphas", default="0.02,0.05,0.1,0.2")
    p.add_argument("--eval-every", type=int, default=500)
    p.add_argument("--segments", type=int, default=3, help="timed segments per round")
    p.add_argument("--rounds", type=int, default=3)
    p.add_argument("--programs", default=",".join(PROGRAMS),
                   help="which programs to time, a comma list of " + ", ".join(PROGRAMS))
    args = p.parse_args(argv)
    programs = [n for n in args.programs.split(",") if n]
    bad = [n for n in programs if n not in PROGRAMS]
    if bad or not programs:
        raise ConfigError("programs", f"got {args.programs!r}; allowed: a comma list of {', '.join(PROGRAMS)}")
    programs = [n for n in PROGRAMS if n in programs]
    alphas = [float(a) for a in args.alphas.split(",")]
    if args.agents % len(alphas):
        raise ConfigError("agents", f"{args.agents} agents do not divide over {len(alphas)} alphas")
    base = dict(steps=args.eval_every * (1 + args.segments * args.rounds), eval_every=args.eval_every,
                start_steps=100, analysis_every=0)
    plain = validate(resolve(args.preset, seeds=args.agents, **base))
    swept = validate(resolve(args.preset, seeds=args.agents // len(alphas), sweep={"alpha": alphas}, **base))
    program = Program(plain)

    def build(cfg, traced):
        seg = jax.jit(jax.vmap(program.segment, in_axes=(0, None, 0 if traced else None)), donate_argnums=0)
        keys = sweep_lib.agent_keys(cfg)
        hp = sweep_lib.agent_hparams(program, cfg) if traced else None
        state = jax.jit(jax.vmap(program.init, in_axes=(0, 0 if traced else None)))(keys, hp)
        t = time.perf_counter()
        state, m = seg(state, False, hp)
        jax.block_until_ready(m)
        return {"seg": seg, "state": state, "hp": hp, "compile_s": time.perf_counter() - t, "times": []}

    specs = {"seeds_const": (plain, False), "seeds": (plain, True), "sweep": (swept, True)}
    runs = {name: build(*specs[name]) for name in programs}
    def step(r):
        r["state"], m = r["seg"](r["state"], False, r["hp"])
        return m

    time_interleaved(runs, args.rounds, args.segments, step)
    out = {"preset": args.preset, "agents": args.agents, "alphas": alphas, "eval_every": args.eval_every,
           "num_envs": plain.num_envs, "updates_per_iter": plain.updates_per_iter,
           "timed_segments": args.segments * args.rounds, "devices": str(jax.devices()[0].platform), "rows": {}}
    out["reference"] = programs[0]
    ref = float(np.median(runs[programs[0]]["times"]))
    for name, r in runs.items():
        med = float(np.median(r["times"]))
        out["rows"][name] = {"s_per_segment": med, "s_per_agent_segment": med / args.agents,
                             f"vs_{programs[0]}": med / ref, "first_call_s": r["compile_s"]}
    return out
