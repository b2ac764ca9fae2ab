"""Benchmarks (not tests): `nfsac bench NAME` / `python -m nfsac_jax.bench NAME` print JSON.

Each benchmark module defines `run(argv: list[str]) -> dict`; the result is printed as JSON on stdout.
"""
from __future__ import annotations

import contextlib
import importlib
import json
import sys

BENCHMARKS = {
    "flows": "nfsac_jax.bench.flows",    # jitted forward+log-det of flow chains vs one affine bijector
    "update": "nfsac_jax.bench.update",  # one SAC-NF update vs one Gaussian SAC update (CPU)
    "gpu": "nfsac_jax.bench.gpu",        # our SAC / SAC-NF vs Brax SAC on MJX hopper, one GPU
    "sweep": "nfsac_jax.bench.sweep",    # a sweep's cost per agent vs seeds alone (CPU)
    "host": "nfsac_jax.bench.host",      # the host runner (gym:Hopper-v5) at the paper protocol
    "scale": "nfsac_jax.bench.scale",    # the agent axis sharded over 1, 2, 4, ... devices of one host
}


def counts(field: str, text: str, minimum: int = 1) -> list[int]:
    """A comma list of integers >= minimum ('' is none), or ConfigError naming the field."""
    from nfsac_jax.config import ConfigError

    parts = [x.strip() for x in text.split(",") if x.strip()]
    if not all(x.isdigit() and int(x) >= minimum for x in parts):
        allowed = "positive integers (e.g. 1,64)" if minimum == 1 else f"integers >= {minimum} (e.g. {minimum},4)"
        raise ConfigError(field, f"{text!r} is not a comma list of {allowed}")
    return [int(x) for x in parts]


def time_interleaved(runs: dict, rounds: int, segments: int, step) -> None:
    """Time `segments` calls of `step(r)` (one compiled segment; returns its metrics) per entry `r`
    of `runs`, the entries interleaved over `rounds` (so a shared machine's drift falls on all of
    them alike); appends each call's seconds to r["times"] (a list each entry starts with) and keeps
    its last metrics in r["last"]."""
    import time

    import jax

    for _ in range(rounds):
        for r in runs.values():
            for _ in range(segments):
                t = time.perf_counter()
                r["last"] = jax.block_until_ready(step(r))
                r["times"].append(time.perf_counter() - t)


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ("-h", "--help"):
        print(f"usage: nfsac bench {{{','.join(BENCHMARKS)}}} [options]")
        return 0 if argv else 2
    name, rest = argv[0], argv[1:]
    if name not in BENCHMARKS:
        print(f"nfsac bench: unknown benchmark {name!r}; allowed: {', '.join(BENCHMARKS)}", file=sys.stderr)
        return 2
    from nfsac_jax.config import ConfigError

    try:
        # stdout carries the JSON alone: what libraries print while they load or run (mujoco.mjx
        # prints "Failed to import warp: ..." on import) goes to stderr
        with contextlib.redirect_stdout(sys.stderr):
            result = importlib.import_module(BENCHMARKS[name]).run(rest)
    except ConfigError as err:  # a bad setting: one line, exit 2, before any compilation
        print(f"nfsac bench {name}: error: {err}", file=sys.stderr)
        return 2
    print(json.dumps(result, indent=2))
    return 0
