"""The agent axis (seeds x sweep settings) laid over devices: N devices each train 1/N of the agents.

A one-axis `Mesh` ("agents") of the first N devices; every array of the training state, the keys,
the hyperparameters and the metrics has the agent axis first and is sharded on it
(`NamedSharding(mesh, P("agents"))`). The per-agent program (`jax.vmap` of `Program.segment`) runs
under `jax.shard_map`, so each device runs its own agents' vmap with nothing exchanged between
devices inside the loop; the only transfer is the metrics the host reads once per segment. (Under
plain GSPMD the batched `while_loop` of the evaluation would all-reduce its stop condition over
the agents at every step; shard_map keeps that condition per device.)

Several processes (one per host): `initialize` (`jax.distributed.initialize`) before anything touches
jax; `jax.devices()` is then every process's devices and the same global mesh applies, each process
holding only its own devices' agents. The host side reads them through `gather` (every process
gets every agent's values) and only process 0 (`is_primary`) writes files; orbax checkpoints the
global arrays from every process (checkpoint.py). Tested with 2 CPU processes on one machine
(tests/test_multiprocess.py).
"""
from __future__ import annotations

import itertools

import jax
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec as P

from nfsac_jax.config import ConfigError

AXIS = "agents"


def resolve_devices(requested, agents: int) -> int:
    """The device count to use: `requested` (None: all of jax.devices()); ConfigError naming the
    numbers when there are not that many or the agents do not divide over them."""
    available = len(jax.devices())
    n = available if requested is None else int(requested)
    if jax.process_count() > 1 and n != available:  # a subset would leave some process without agents
        raise ConfigError("devices", f"with {jax.process_count()} processes every device is used ({available} in all); "
                          f"got {n} (leave --devices out)")
    if n < 1 or n > available:
        raise ConfigError("devices", f"must be between 1 and the {available} device(s) jax sees, got {n}")
    if agents % n:
        how = "" if requested is not None else " (all of them; pass --devices to use fewer)"
        raise ConfigError("devices", f"{agents} agents (seeds x sweep settings) do not divide over {n} "
                          f"devices{how}; use an agent count that is a multiple of {n}")
    return n


class Layout:
    """The mesh of `n` devices and the jitted, agent-sharded forms of per-agent-batch functions."""

    def __init__(self, n: int):
        self.n = n
        self.mesh = Mesh(np.asarray(jax.devices()[:n]), (AXIS,))
        self.agents = NamedSharding(self.mesh, P(AXIS))
        self.replicated = NamedSharding(self.mesh, P())

    def put(self, tree):
        """Host arrays (agent axis first) -> arrays sharded over the mesh. With several processes each
        process supplies its own devices' slices (every process holds the same host values)."""
        if jax.process_count() == 1:
            return jax.device_put(tree, self.agents)

        def one(x):
            if isinstance(x, jax.Array) and not x.is_fully_addressable:
                return x  # already global (a restored checkpoint's arrays)
            host = np.asarray(x)
            return jax.make_array_from_callback(host.shape, self.agents, lambda index: host[index])

        return jax.tree_util.tree_map(one, tree)

    def put_replicated(self, x):
        """A value every agent shares (e.g. the segment's `analyse` flag), as an argument of `jit`."""
        if jax.process_count() == 1:
            return x
        host = np.asarray(x)
        return jax.make_array_from_callback(host.shape, self.replicated, lambda index: host[index])

    def abstract(self, tree):
        """ShapeDtypeStructs of `tree` with the agent sharding (templates for a restore)."""
        return jax.tree_util.tree_map(lambda x: jax.ShapeDtypeStruct(x.shape, x.dtype, sharding=self.agents), tree)

    def jit(self, fn, *, replicated=(), donate=()):
        """jit(shard_map(fn)): `fn` takes agent-batched arguments (leading axis: this device's
        agents) and returns agent-batched outputs; positional arguments in `replicated` are the same
        for every agent (e.g. the segment's `analyse` flag). With one device, plain jit (the same
        computation as before sharding existed) whose outputs are placed as `put` places a restored
        state: a fresh run's state and a resumed one then reach the segment with the same sharding,
        so a resume reuses the compiled segment (XLA's cache) instead of compiling a second program
        that differs only in its sharding annotations (P() from jit vs P('agents') from `put`)."""
        if self.n == 1:
            return jax.jit(fn, donate_argnums=donate, out_shardings=self.agents)

        def sharded(*args):
            specs = tuple(P() if i in replicated else P(AXIS) for i in range(len(args)))
            inner = jax.shard_map(fn, mesh=self.mesh, in_specs=specs, out_specs=P(AXIS), check_vma=False)
            return inner(*args)

        return jax.jit(sharded, donate_argnums=donate, out_shardings=self.agents)


def is_primary() -> bool:
    """Whether this process writes the run's files (process 0; the only one without jax.distributed)."""
    return jax.process_index() == 0


_BARRIERS = itertools.count()
BARRIER_TIMEOUT_S = 4 * 3600  # a process may compile for a long time before it gets there


def barrier(name: str) -> None:
    """Wait until every process gets here (nothing to wait for in one process). A barrier of the
    coordination service, not a collective: on the CPU, gloo gives a new collective 30 s for every
    process to arrive (seen when one process compiled longer), so every collective of the run
    (gather, orbax's own) comes right after one of these."""
    if jax.process_count() > 1:
        from orbax.checkpoint import multihost

        multihost.get_barrier_sync_fn()(key=f"nfsac-{name}-{next(_BARRIERS)}", timeout_ms=BARRIER_TIMEOUT_S * 1000)


def gather(tree):
    """Host (numpy) values of arrays sharded over the mesh, on every process: with several processes
    an all-gather (the agents of other processes are not addressable here), else jax.device_get."""
    if jax.process_count() == 1:
        return jax.device_get(tree)
    from jax.experimental import multihost_utils

    barrier("gather")
    return multihost_utils.process_allgather(tree, tiled=True)


def initialize(coordinator: str, num_processes=None, process_id=None) -> None:
    """jax.distributed.initialize, checked first: `coordinator` is HOST:PORT (process 0's host and a
    free port; then num_processes and process_id are needed) or "auto" (JAX's cluster detection:
    Slurm, Open MPI, TPU pods, ...). ConfigError names the bad argument. Call it before anything
    touches jax's devices."""
    if coordinator != "auto":
        host, sep, port = str(coordinator).rpartition(":")
        if not sep or not host or not port.isdigit() or not 1 <= int(port) <= 65535:
            raise ConfigError("coordinator", f"expected HOST:PORT (process 0's host, e.g. host0:1234) or auto, "
                              f"got {coordinator!r}")
        for name, value, what in (("num_processes", num_processes, "how many processes, one per host"),
                                  ("process_id", process_id, "this process's number, 0 to num_processes - 1")):
            if value is None:
                raise ConfigError(name, f"needed with --coordinator {coordinator} ({what})")
    if num_processes is not None and (isinstance(num_processes, bool) or not isinstance(num_processes, int)
                                      or num_processes < 1):
        raise ConfigError("num_processes", f"must be an integer >= 1, got {num_processes!r}")
    if process_id is not None:
        top = (num_processes - 1) if num_processes is not None else None
        if isinstance(process_id, bool) or not isinstance(process_id, int) or process_id < 0 or (
                top is not None and process_id > top):
            where = f"[0, {top}] (--num-processes {num_processes})" if top is not None else "an integer >= 0"
            raise ConfigError("process_id", f"must be in {where}, got {process_id!r}")
    kwargs = {} if coordinator == "auto" else {"coordinator_address": coordinator}
    if num_processes is not None:
        kwargs["num_processes"] = num_processes
    if process_id is not None:
        kwargs["process_id"] = process_id
    try:
        jax.distributed.initialize(**kwargs)
    except Exception as err:  # a timeout, a refused connection, no cluster detected, jax already started
        first = (str(err).strip().splitlines() or [type(err).__name__])[0]
        raise ConfigError("coordinator", f"could not join the distributed run at {coordinator} "
                          f"({type(err).__name__}: {first})") from None
