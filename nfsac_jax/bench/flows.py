"""Benchmark (not a test): jitted forward + log-det of flow chains vs one diagonal affine bijector.

    python -m nfsac_jax.bench flows [--batch 256] [--dim 17] [--max-len 5] [--repeats 300]

For every kind and chain length 1..max-len, `flows.chain_forward` (the trainer's hot path) is jitted
with the parameters as arguments, run twice to warm up (compile + first call), then timed `repeats`
times with block_until_ready, interleaved with the other configurations in 10 rounds; the median (and
min) is reported in microseconds with the median's ratio to the affine.
"""
from __future__ import annotations

import argparse
import datetime
import platform
import statistics
import time

import jax
import jax.numpy as jnp

from nfsac_jax import flows


def _time_interleaved(fns: dict, repeats: int, rounds: int = 10) -> dict:
    """Per name: (median, min) microseconds per call over repeats calls, interleaved across names in
    `rounds` rounds so that load from other processes falls on every configuration alike."""
    for fn, args in fns.values():
        for _ in range(2):  # warm up: compile, then one steady call
            jax.block_until_ready(fn(*args))
    samples = {name: [] for name in fns}
    per_round = max(1, repeats // rounds)
    for _ in range(rounds):
        for name, (fn, args) in fns.items():
            for _ in range(per_round):
                t0 = time.perf_counter()
                jax.block_until_ready(fn(*args))
                samples[name].append(time.perf_counter() - t0)
    return {name: (statistics.median(v) * 1e6, min(v) * 1e6) for name, v in samples.items()}


def run(argv: list[str]) -> dict:
    ap = argparse.ArgumentParser(prog="nfsac bench flows", description=__doc__.splitlines()[0])
    ap.add_argument("--batch", type=int, default=256)
    ap.add_argument("--dim", type=int, default=17)
    ap.add_argument("--max-len", type=int, default=5)
    ap.add_argument("--repeats", type=int, default=1000)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)

    key = jax.random.PRNGKey(args.seed)
    kx, kp, ka = jax.random.split(key, 3)
    x = jax.random.normal(kx, (args.batch, args.dim), jnp.float32)
    mean = 0.1 * jax.random.normal(ka, (args.dim,), jnp.float32)
    log_scale = 0.1 * jax.random.normal(jax.random.fold_in(ka, 1), (args.dim,), jnp.float32)

    affine = jax.jit(lambda m, ls, x: flows.DiagAffine(m, log_scale=ls).forward_and_log_det(x))
    fns = {"affine": (affine, (mean, log_scale, x))}
    for kind in flows.KINDS:
        for n in range(1, args.max_len + 1):
            kinds = (kind,) * n
            cparams = flows.init_chain(list(kinds), jax.random.fold_in(kp, n), args.dim)
            fn = jax.jit(lambda cp, x, kinds=kinds: flows.chain_forward(kinds, cp, x))
            fns[f"{kind}/{n}"] = (fn, (cparams, x))
    timed = _time_interleaved(fns, args.repeats)
    affine_us, affine_min = timed["affine"]

    results: dict[str, dict[str, dict[str, float]]] = {}
    for kind in flows.KINDS:
        results[kind] = {}
        for n in range(1, args.max_len + 1):
            us, us_min = timed[f"{kind}/{n}"]
            results[kind][str(n)] = {"us": round(us, 2), "min_us": round(us_min, 2),
                                     "ratio_to_affine": round(us / affine_us, 2)}

    dev = jax.devices()[0]
    return {
        "benchmark": "flows",
        "what": "jitted chain_forward (y, logdet) of N flows vs one DiagAffine, median of repeats",
        "device": f"{dev.platform}:{getattr(dev, 'device_kind', '')}",
        "cpu_count": __import__("os").cpu_count(),
        "machine": platform.machine(),
        "jax": jax.__version__,
        "date": datetime.date.today().isoformat(),
        "batch": args.batch,
        "dim": args.dim,
        "repeats": args.repeats,
        "iaf_hidden": [4 * args.dim],
        "affine_us": round(affine_us, 2),
        "affine_min_us": round(affine_min, 2),
        "flows": results,
    }
