"""Helpers shared by several test modules: XLA's fast-compile options (for the session and for a
test's subprocesses), a run folder's metrics rows, their comparison to float rounding, and a CLI call that
must be refused (exit 2, one line on stderr, nothing written)."""
from __future__ import annotations

import csv
import os

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

# XLA's fast-compile options: no LLVM optimisation of the CPU code, and the classic fusion emitters
# instead of the MLIR ones (they compile an MJX step slower here). They halve compile time or
# better; the compiled code runs much slower, which only matters for tests that run long (figures:
# docs/TESTS-SPEED.md). The program is the same HLO: results match to rounding. The whole session
# compiles with them (tests/conftest.py: every module's jits, its eager ops, the subprocesses the
# tests start); NFSAC_TEST_XLA_FAST=off compiles everything at XLA's defaults instead.
FAST_COMPILE = {"xla_backend_optimization_level": 0, "xla_llvm_disable_expensive_passes": True,
                "xla_cpu_use_fusion_emitters": False}
# XLA's own defaults of the same options (xla/debug_options_flags.cc), as jit compiler options:
# for one program, where a test needs the code users get (a run-bound learning test, a check of the
# default-optimised program).
DEFAULT_COMPILE = {"xla_backend_optimization_level": 3, "xla_llvm_disable_expensive_passes": False,
                   "xla_cpu_use_fusion_emitters": True}
FAST_VAR = "NFSAC_TEST_XLA_FAST"


def fast_compile_on() -> bool:
    """Whether this session compiles with FAST_COMPILE (NFSAC_TEST_XLA_FAST: on, the default, or off)."""
    value = os.environ.get(FAST_VAR, "on")
    if value not in ("on", "off"):
        raise SystemExit(f"{FAST_VAR}={value!r}: allowed: on (the default) or off")
    return value == "on"


def xla_flags(devices: int | None = None) -> list[str]:
    """XLA_FLAGS entries: FAST_COMPILE's (unless NFSAC_TEST_XLA_FAST=off), `devices` forced CPU
    devices where given."""
    flags = [f"--{k}={str(v).lower()}" for k, v in FAST_COMPILE.items()] if fast_compile_on() else []
    if devices is not None:
        flags.append(f"--xla_force_host_platform_device_count={devices}")
    return flags


def subprocess_env(devices: int | None = None) -> dict:
    """The environment of a test's subprocess (`python -m nfsac_jax ...`, `python -c ...`): this
    repository on PYTHONPATH, JAX on the CPU, the session's compile options (XLA_FLAGS, as in the
    test process: the runs a test compares all compile alike), and `devices` forced CPU devices
    where given."""
    return dict(os.environ, XLA_FLAGS=" ".join(xla_flags(devices)), JAX_PLATFORMS="cpu",
                PYTHONPATH=os.pathsep.join([ROOT, os.environ.get("PYTHONPATH", "")]))


def metrics_rows(folder, drop=("wall_s",)) -> list[dict]:
    """The rows of FOLDER/metrics.csv as dicts of strings, without the columns in `drop` (wall
    times differ between two otherwise equal runs)."""
    with open(os.path.join(folder, "metrics.csv")) as f:
        return [{k: v for k, v in r.items() if k not in drop} for r in csv.DictReader(f)]


def rows_close(a: dict, b: dict) -> bool:
    """Integer cells equal, float cells within 1e-5 relative (+1e-6), empty cells empty."""
    if a.keys() != b.keys():
        return False
    for k in a:
        if a[k] == b[k]:
            continue
        if "" in (a[k], b[k]) or k in ("seed", "env_steps", "updates", "eval_env_steps"):
            return False
        x, y = float(a[k]), float(b[k])
        if abs(x - y) > 1e-6 + 1e-5 * abs(y):
            return False
    return True


def exit_code(main, argv) -> int:
    """main(argv)'s return value, or the code of the SystemExit it raised (argparse exits)."""
    try:
        return main(argv)
    except SystemExit as exc:
        return exc.code


def assert_refused(main, argv, capsys, expect: str, out=None) -> None:
    """main(argv) exits 2 with one line on stderr that contains `expect`; `out` (a path) was not
    created."""
    assert exit_code(main, argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and expect in err[0], err
    if out is not None:
        assert not os.path.exists(out), out
