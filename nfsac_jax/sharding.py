"""The agent axis (seeds x sweep settings) laid over devices: N devices each train 1/N of the agents.

A one-axis `Mesh` ("agents") of the first N devices; every array of the training state, the keys,
the hyperparameters and the metrics has the agent axis first and is sharded on it
(`NamedSharding(mesh, P("agents"))`). The per-agent program (`jax.vmap` of `Program.segment`) runs
under `jax.shard_map`, so each device runs its own agents' vmap with nothing exchanged between
devices inside the loop; the only transfer is the metrics the host reads once per segment. (Under
plain GSPMD the batched `while_loop` of the evaluation would all-reduce its stop condition over
the agents at every step; shard_map keeps that condition per device.)

Several hosts: call `jax.distributed.initialize()` in one process per host before anything else
(README, "Several GPUs and hosts"); `jax.devices()` is then every host's devices and the same
global mesh applies; not tested here (one host).
"""
from __future__ import annotations

from functools import partial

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
        """Host arrays (agent axis first) -> arrays sharded over the mesh."""
        return jax.device_put(tree, self.agents)

    def abstract(self, tree):
        """ShapeDtypeStructs of `tree` with the agent sharding (templates for a restore)."""
        return jax.tree_util.tree_map(lambda x: jax.ShapeDtypeStruct(x.shape, x.dtype, sharding=self.agents), tree)

    def jit(self, fn, *, replicated=(), donate=()):
        """jit(shard_map(fn)): `fn` takes agent-batched arguments (leading axis: this device's
        agents) and returns agent-batched outputs; positional arguments in `replicated` are the same
        for every agent (e.g. the segment's `analyse` flag). With one device, plain jit (the same
        program as before sharding existed)."""
        if self.n == 1:
            return jax.jit(fn, donate_argnums=donate)

        def sharded(*args):
            specs = tuple(P() if i in replicated else P(AXIS) for i in range(len(args)))
            inner = jax.shard_map(fn, mesh=self.mesh, in_specs=specs, out_specs=P(AXIS), check_vma=False)
            return inner(*args)

        return jax.jit(sharded, donate_argnums=donate, out_shardings=self.agents)


def is_primary() -> bool:
    """Whether this process writes the run's files (process 0; the only one without jax.distributed)."""
    return jax.process_index() == 0


def barrier(name: str) -> None:
    """Wait until every process gets here (nothing to wait for in one process)."""
    if jax.process_count() > 1:
        from jax.experimental import multihost_utils

        multihost_utils.sync_global_devices(name)
