"""Session-wide test settings.

JAX's persistent compilation cache, in a fresh temporary folder per pytest session (shared by the
xdist workers of that session and by the subprocesses the tests start), removed at the end: many
tests build the same program again (a resumed run compiles the segment of the run it resumes, the
CLI tests train the same tiny preset, ...); within a session each such program compiles once. Nothing
survives the session, so every `make test` compiles every program at least once: no compile bug is
hidden by an old entry. NFSAC_TEST_XLA_CACHE=off turns it off; NFSAC_TEST_XLA_CACHE=DIR (an existing
folder; `make test-fast` passes .cache/xla-test-fast) keeps the cache there across sessions (it
grows by the programs each change makes new: `make clean` empties it).

What is cached (NFSAC_TEST_XLA_MIN_COMPILE_S, JAX's minimum compile time): in a fresh folder, programs
that took >= 0.5 s to compile; a kept folder stores every program, so a rerun loads even the
thousands of small ones. Writing those costs more than compiling them once, so a fresh folder skips
them (docs/TESTS-SPEED.md, eighteenth session, has the measurement).

XLA's fast-compile options (tests/_helpers.py's FAST_COMPILE) for every compile of the session:
building programs is most of the suite's CPU time, and the tests run them for a few steps. Every
module's `jax.jit` calls get FAST_COMPILE as compiler options; everything else it compiles (eager
ops, functions jitted at import, JAX's own jitted helpers such as its random-number programs) gets
the classic fusion emitters from XLA_FLAGS and no LLVM optimisation from JAX's
`jax_disable_most_optimizations`; subprocesses get all of them as XLA_FLAGS (tests/_helpers.py). Modules
whose run time counts keep XLA's defaults (COMPILE below); NFSAC_TEST_XLA_FAST=off turns the fast
options off everywhere.
"""
from __future__ import annotations

import atexit
import os
import shutil
import tempfile

from _helpers import DEFAULT_COMPILE, FAST_COMPILE, fast_compile_on, xla_flags  # imports no jax

_FAST = fast_compile_on()
# XLA's classic fusion emitters for every compile of the process (they compile much faster here, and
# only XLA_FLAGS reaches eager ops and functions jitted at import; the other fast options are set
# per module below), set before jax starts its backend; a setting already there (a user's) wins
_EMITTERS = "--xla_cpu_use_fusion_emitters="
if _FAST and _EMITTERS not in os.environ.get("XLA_FLAGS", ""):
    _flag = next(f for f in xla_flags() if f.startswith(_EMITTERS))  # FAST_COMPILE's, as subprocesses get it
    os.environ["XLA_FLAGS"] = f"{_flag} " + os.environ.get("XLA_FLAGS", "")

_VAR = "NFSAC_TEST_XLA_CACHE"
_MIN_VAR = "NFSAC_TEST_XLA_MIN_COMPILE_S"

if os.environ.get(_VAR) != "off":
    if not os.environ.get(_VAR):  # the first process of the session (xdist workers inherit it)
        os.environ[_VAR] = tempfile.mkdtemp(prefix="nfsac-test-xla-cache-")
        os.environ.setdefault(_MIN_VAR, "0.5")
        atexit.register(shutil.rmtree, os.environ[_VAR], ignore_errors=True)
    elif not os.path.isdir(os.environ[_VAR]):
        raise SystemExit(f"{_VAR}={os.environ[_VAR]!r}: not a folder; allowed: off, unset (a fresh "
                         "folder per session) or an existing folder")
    os.environ.setdefault(_MIN_VAR, "0")  # a kept folder (the workers inherit the fresh one's 0.5)
    try:
        _min_compile_s = float(os.environ[_MIN_VAR])
        if not _min_compile_s >= 0:  # NaN too
            raise ValueError
    except ValueError:
        raise SystemExit(f"{_MIN_VAR}={os.environ[_MIN_VAR]!r}: allowed: a number of seconds >= 0") from None
    # env vars reach the subprocesses (CLI tests); the config update covers an already-imported jax
    os.environ["JAX_COMPILATION_CACHE_DIR"] = os.environ[_VAR]
    os.environ["JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS"] = os.environ[_MIN_VAR]

    import jax

    jax.config.update("jax_compilation_cache_dir", os.environ[_VAR])
    jax.config.update("jax_persistent_cache_min_compile_time_secs", _min_compile_s)


import functools  # noqa: E402

import jax  # noqa: E402
import pytest  # noqa: E402
from jax._src import core as jax_core  # noqa: E402

# JAX's trace/compile events of this process, for tests that assert bad input is refused before
# anything compiles (the `compiles` fixture): a listener on the events jax.jit records.
_COMPILE_EVENTS: list = []
jax.monitoring.register_event_duration_secs_listener(
    lambda event, duration, **kw: _COMPILE_EVENTS.append(event) if event.startswith("/jax/core/compile/") else None)


@pytest.fixture
def compiles():
    """The list of JAX trace/compile events recorded in this process from the test's start on."""
    _COMPILE_EVENTS.clear()
    return _COMPILE_EVENTS


@pytest.fixture
def cache_lookups():
    """A function that returns the persistent-cache events ('/jax/compilation_cache/cache_hits',
    '.../cache_misses', ...) recorded since its last call; while the test runs every compiled
    program is cached (no minimum compile time). Skips when the session runs without the cache."""
    if not jax.config.jax_compilation_cache_dir:
        pytest.skip("the session's persistent compilation cache is off (NFSAC_TEST_XLA_CACHE=off)")
    # JAX's in-memory caches hold the programs of earlier tests in this process, some of which took
    # under the minimum compile time and never reached the persistent cache: cleared, every program
    # the test uses is compiled (and cached) within it, whatever ran before in this worker
    jax.clear_caches()
    events: list = []
    listener = lambda event, **kw: events.append(event) if event.startswith("/jax/compilation_cache/") else None  # noqa: E731
    before = jax.config.jax_persistent_cache_min_compile_time_secs
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    jax.monitoring.register_event_listener(listener)

    def since_last():
        out = list(events)
        events.clear()
        return out

    yield since_last
    jax.monitoring.unregister_event_listener(listener)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", before)


class _OptionsJit:
    """jax.jit(fun, **kw) that compiles with `options` when called at top level; called inside
    another trace (optax, rejax and others jit helpers that run nested) it is the plain jit, since
    JAX takes compiler options only on a top-level jit. Attributes (lower, eval_shape, ...) are the
    optioned one's."""

    def __init__(self, real, fun, kw, options):
        self._plain = real(fun, **kw)
        self._opts = real(fun, **{**kw, "compiler_options": {**options, **(kw.get("compiler_options") or {})}})
        functools.update_wrapper(self, fun)

    def __call__(self, *args, **kwargs):
        return (self._opts if jax_core.trace_state_clean() else self._plain)(*args, **kwargs)

    def __get__(self, obj, objtype=None):  # a jitted method binds its instance, as jax.jit's does
        return self if obj is None else functools.partial(self, obj)

    def __getattr__(self, name):
        return getattr(self._opts, name)


jax.config.update("jax_disable_most_optimizations", _FAST)  # collection and session fixtures too

# module: (the options of its jax.jit calls, of everything else it compiles), where they are not
# both "fast". Run time counts in these: the learning run (10,000 steps: at the fast options it took
# 577 s instead of 162 s, docs/TESTS-SPEED.md, eleventh session) and the gap statistic's k-means
# (analysis.py's kernels, jitted at import) that the toy figures and measures compute.
COMPILE = {"test_learning_four_goals": ("default", "default"),
           "test_toy_figures": ("fast", "default"),
           "test_toy_metrics": ("fast", "default")}


@pytest.fixture(scope="module", autouse=True)
def compile_options(request):
    """The module's compile options (COMPILE): every `jax.jit` called in it (the library's included,
    module fixtures too) compiles with FAST_COMPILE or XLA's defaults (DEFAULT_COMPILE), and JAX's
    `jax_disable_most_optimizations` is on or off for the rest."""
    if not _FAST:
        yield
        return
    jits, rest = COMPILE.get(request.module.__name__.rsplit(".", 1)[-1], ("fast", "fast"))
    options = FAST_COMPILE if jits == "fast" else DEFAULT_COMPILE
    real = jax.jit

    def jit(fun=None, /, **kw):
        return (lambda f: _OptionsJit(real, f, kw, options)) if fun is None else _OptionsJit(real, fun, kw, options)

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(jax, "jit", jit)
        jax.config.update("jax_disable_most_optimizations", rest == "fast")
        try:
            yield
        finally:
            jax.config.update("jax_disable_most_optimizations", _FAST)


# The costliest files first (by their CPU time in `make test`: docs/TESTS-SPEED.md, seventeenth
# session): xdist's loadfile hands files to whichever worker is free in
# collection order (the Makefile turns off its own reordering by test count, which put these last),
# so the long ones start at once and the short ones fill in at the end: the two workers finish
# together instead of one waiting minutes for the other. Files not named keep their order after these.
COSTLIEST_FIRST = ("test_mujoco_envs", "test_mjx_train_smoke", "test_train", "test_bench_gpu", "test_flows",
                   "test_learning_four_goals", "test_reliability", "test_multiprocess", "test_host_envs",
                   "test_eval_overlap", "test_toy_figures", "test_shape")
_unknown = sorted(n for n in set(COMPILE) | set(COSTLIEST_FIRST)
                  if not os.path.isfile(os.path.join(os.path.dirname(__file__), n + ".py")))
if _unknown:  # a renamed or removed file would silently lose its options or its place
    raise pytest.UsageError(f"tests/conftest.py names no such test file: {', '.join(_unknown)}")


def _module_name(item) -> str:
    module = getattr(item, "module", None)
    return "" if module is None else module.__name__.rsplit(".", 1)[-1]


def pytest_collection_modifyitems(config, items):
    rank = {name: i for i, name in enumerate(COSTLIEST_FIRST)}
    items.sort(key=lambda item: rank.get(_module_name(item), len(rank)))  # stable: within a file, as written
