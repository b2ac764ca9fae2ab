"""Scaling of the agent axis over the devices of one host (`nfsac bench scale`).

For each device count N of --devices (default: 1, 2, 4, ... up to every device jax sees), the
compiled segment of `nfsac train` (runner.compiled: jit(shard_map(vmap(Program.segment)))) with
--agents-per-device x N agents sharded over the first N devices. Each program is compiled ahead of
time (its compile timed alone), run once untimed (at the `gpu` presets: the start steps), then timed per
segment in interleaved rounds, so the device counts are measured side by side in one process.
Reported per N: median seconds per segment, aggregate environment steps per second, its ratio to N
times the one-device figure (`vs_linear`) and the compile time against one device's; then the
issue's targets (throughput >= 0.9 x N x one device, compile within 20% of one device's; null
where only one device was timed).

--check-seeds S (0: none) also trains a plain run of --check-preset (default hopper-sacnf-gpu, SAC-NF)
for --check-steps (default: two segments of --check-eval-every steps), once on one device and once sharded over the most devices of the list (S must
divide over them), and reports the largest difference of their metrics rows, overall and per
segment: equal up to the order of float reductions, which training amplifies update by update;
the integer columns must match exactly.

--out FILE also writes the JSON to FILE (a new one) after the compiles, after the timing and after
the check, so a call stopped by its time limit keeps what was measured; --check-only runs the check
alone (a second call, when the timing and the check do not fit one).

Memory: every timed program keeps its state (replays included) until the end, so device 0 holds
the states of every N at once (hopper-sac-gpu, 64 agents: ~8 GiB each).
"""
from __future__ import annotations

import argparse
import datetime
import json
import math
import os
import time

import jax
import numpy as np

TARGET_THROUGHPUT = 0.9  # aggregate steps/s on N devices >= this x N x one device's
TARGET_COMPILE = 1.2     # compile on N devices <= this x one device's


def _device_counts(text: str | None, available: int) -> list[int]:
    from nfsac_jax.bench import counts
    from nfsac_jax.config import ConfigError

    if text is None:
        ns = [1 << k for k in range(available.bit_length())]  # the powers of 2 up to `available`
        return ns + ([available] if available not in ns else [])
    ns = sorted(set(counts("devices", text)))
    if not ns or ns[-1] > available:
        raise ConfigError("devices", f"{text!r}: a comma list of device counts from 1 to the {available} "
                          f"device(s) jax sees")
    if ns[0] != 1:
        ns = [1] + ns  # every ratio is against one device
    return ns


def _largest_difference(a_rows: list[dict], b_rows: list[dict]) -> dict:
    """Two runs' rows compared: whether every integer column and every empty cell matches, and the
    largest difference over the float columns (wall_s left out), overall and per segment (by
    env_steps), as `abs` and as `rel` = abs / max(|a|, |b|, 1) (absolute below 1, where a
    relative figure of values near 0, e.g. a std of 1e-6, says nothing). Training amplifies the
    differences of float reduction order update by update, so the per-segment figures grow."""
    exact = ("seed", "env_steps", "updates", "eval_env_steps")
    same = len(a_rows) == len(b_rows)
    cells = 0
    by_segment: dict = {}
    for a, b in zip(a_rows, b_rows):
        seg = by_segment.setdefault(a.get("env_steps"), {"env_steps": a.get("env_steps"), "column": None,
                                                          "abs": 0.0, "rel": 0.0})
        for k, x in a.items():
            if k == "wall_s":
                continue
            y = b.get(k)
            if k in exact or x in ("", None) or y in ("", None):  # "": a cell with no value
                same &= x == y
                continue
            x, y = float(x), float(y)
            if math.isnan(x) or math.isnan(y):
                same &= math.isnan(x) and math.isnan(y)
                continue
            cells += 1
            d = abs(x - y)
            rel = d / max(abs(x), abs(y), 1.0)
            if rel > seg["rel"]:
                seg.update(column=k, abs=d, rel=rel)
    segments = list(by_segment.values())
    worst = max(segments, key=lambda r: r["rel"], default=None)
    return {"rows": len(a_rows), "float_cells": cells, "integer_columns_equal": bool(same),
            "largest_difference": worst, "by_segment": segments}


def run(argv: list[str]) -> dict:
    from nfsac_jax import runner
    from nfsac_jax.config import ConfigError, resolve, validate

    p = argparse.ArgumentParser(prog="nfsac bench scale")
    p.add_argument("--preset", default="hopper-sac-gpu")
    p.add_argument("--agents-per-device", type=int, default=64)
    p.add_argument("--devices", default=None, help="comma list of device counts (default 1, 2, 4, ... all)")
    p.add_argument("--eval-every", type=int, default=None,
                   help="environment steps per segment, of the timed programs and the check (default: their presets')")
    p.add_argument("--segments", type=int, default=2, help="timed segments per round")
    p.add_argument("--rounds", type=int, default=2)
    p.add_argument("--check-preset", default="hopper-sacnf-gpu")
    p.add_argument("--check-seeds", type=int, default=None,
                   help="seeds of the equality check (default: the least multiple of the most devices >= 5; 0: no check)")
    p.add_argument("--check-steps", type=int, default=None,
                   help="steps of the equality check (default: two of its segments)")
    p.add_argument("--check-eval-every", type=int, default=None,
                   help="steps per segment of the check (default: --eval-every, else its preset's); a short "
                        "first segment holds few updates, so its difference is float rounding before training amplifies it")
    p.add_argument("--check-only", action="store_true", help="no timed programs: the equality check alone")
    p.add_argument("--out", default=None,
                   help="also write the JSON to this new file after each stage (a call's time limit keeps what was measured)")
    args = p.parse_args(argv)
    if args.out is not None and os.path.exists(args.out):
        raise ConfigError("out", f"{args.out!r} exists; name a new file (nothing is overwritten)")
    if args.check_only and args.check_seeds == 0:
        raise ConfigError("check_seeds", "0 (no check) with --check-only leaves nothing to run; allowed: >= 1 or left out")
    available = len(jax.devices())
    ns = _device_counts(args.devices, available)
    for name, value in (("agents_per_device", args.agents_per_device), ("segments", args.segments),
                        ("rounds", args.rounds)):
        if value < 1:
            raise ConfigError(name, f"must be an integer >= 1, got {value}")
    # every config is checked before anything compiles
    eval_every = args.eval_every or resolve(args.preset).eval_every
    cfgs = {n: validate(resolve(args.preset, seeds=args.agents_per_device * n, devices=n, eval_every=eval_every,
                                steps=eval_every * (1 + args.segments * args.rounds), analysis_every=0))
            for n in ns}
    check = None
    if args.check_seeds != 0:
        top = ns[-1]
        seeds = args.check_seeds or top * -(-5 // top)
        if seeds % top:
            raise ConfigError("check_seeds", f"{seeds} seeds do not divide over {top} devices; "
                              f"use a multiple of {top} (or 0: no check)")
        check_every = args.check_eval_every or args.eval_every or resolve(args.check_preset).eval_every
        steps = args.check_steps or 2 * check_every
        check = {n: validate(resolve(args.check_preset, seeds=seeds, devices=n, steps=steps, eval_every=check_every,
                                     analysis_every=0))
                 for n in sorted({1, top})}

    one = cfgs[1]
    out = {"benchmark": "scale", "date": datetime.date.today().isoformat(), "device": jax.devices()[0].device_kind,
           "platform": jax.devices()[0].platform, "devices_seen": available, "jax": jax.__version__,
           "preset": args.preset, "agents_per_device": args.agents_per_device, "eval_every": one.eval_every,
           "num_envs": one.num_envs, "updates_per_iter": one.updates_per_iter,
           "timed_segments": 0 if args.check_only else args.segments * args.rounds, "rows": {}}
    write = (lambda: _write(args.out, out)) if args.out is not None else (lambda: None)
    if not args.check_only:
        runs = _time(cfgs, args.segments, args.rounds, out, write)
        runs.clear()  # free the timed states before the check trains
    if check is not None:
        results = {n: runner.run(cfg, progress=False) for n, cfg in check.items()}
        top = max(check)
        out["check"] = {"preset": args.check_preset, "seeds": check[top].seeds, "steps": check[top].steps,
                        "devices": [1, top],
                        **_largest_difference(results[1].rows, results[top].rows)}
        write()
    return out


def _write(path: str, out: dict) -> None:
    from nfsac_jax.runner import atomic_write

    atomic_write(path, json.dumps(out, indent=2) + "\n")


def _time(cfgs: dict, segments: int, rounds: int, out: dict, write) -> dict:
    """Compile, warm and time the programs of `cfgs` (device count -> config), the device counts
    interleaved; fills out["rows"] and out["targets"], calling `write` after the compiles and at the end."""
    from nfsac_jax import runner, sweep as sweep_lib
    from nfsac_jax.bench import time_interleaved

    runs = {}
    for n, cfg in cfgs.items():
        c = runner.compiled(cfg, n)
        runner.check_memory(cfg, c.program.obs_size, c.program.act_size, n)
        layout = c.layout
        state = c.init(layout.put(sweep_lib.agent_keys(cfg)), None)
        flag = layout.put_replicated(np.asarray(False))
        t = time.perf_counter()
        with jax.default_matmul_precision(cfg.matmul_precision):  # traced (and so compiled) under it, as a run
            segment = c.segment.lower(state, flag, None).compile()
        compile_s = time.perf_counter() - t
        state, m = segment(state, flag, None)  # the first segment (at the gpu presets: the start steps), untimed
        jax.block_until_ready(m)
        spread = len(jax.tree_util.tree_leaves(state)[0].sharding.device_set)  # the devices holding agents
        runs[n] = {"segment": segment, "state": state, "flag": flag, "compile_s": compile_s, "times": [],
                   "steps": cfg.seeds * cfg.eval_every, "spread": spread}
        out["rows"][str(n)] = {"devices": n, "devices_holding_agents": spread, "agents": cfg.seeds,
                               "compile_s": compile_s, "compile_vs_1": compile_s / runs[1]["compile_s"]}
        write()
    def step(r):
        r["state"], m = r["segment"](r["state"], r["flag"], None)
        return m

    time_interleaved(runs, rounds, segments, step)
    for r in runs.values():
        r["finite"] = bool(np.all(np.isfinite(np.asarray(jax.device_get(r["last"]["q_loss"])))))
    base_rate = runs[1]["steps"] / float(np.median(runs[1]["times"]))
    for n, r in runs.items():
        med = float(np.median(r["times"]))
        rate = r["steps"] / med
        out["rows"][str(n)].update(s_per_segment=med, env_steps_per_s=rate, vs_linear=rate / (n * base_rate),
                                   finite=r["finite"])
    out["targets"] = targets(out["rows"])
    write()
    return runs


def targets(rows: dict) -> dict:
    """The issue's two targets read from the timed rows (device count -> row): each True or False
    over every row of more than one device, or None (not measured) where only one device was timed,
    as on a one-GPU machine, whose run gives the baseline row alone."""
    several = [r for key, r in rows.items() if key != "1"]
    return {
        f"throughput >= {TARGET_THROUGHPUT} x N x one device":
            all(r["vs_linear"] >= TARGET_THROUGHPUT for r in several) if several else None,
        f"compile <= {TARGET_COMPILE} x one device":
            all(r["compile_vs_1"] <= TARGET_COMPILE for r in several) if several else None,
    }
