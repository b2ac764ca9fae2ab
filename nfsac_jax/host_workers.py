"""A host run's training environments stepped in worker processes (config `host_workers` = N > 0).

The seeds x n environments are split in N + 1 contiguous shares (seed-major). The main process
steps the first share itself while each of the N workers steps one of the others. A step's host
time is then about one share's, instead of every environment's one after another. `WorkerEnvs` is
an envs.host.HostEnvs whose environments step elsewhere: HostEnvs' reset and step (seeds, running
returns) run unchanged over its shares, each stepped by envs.host.step_envs, so the results are
HostEnvs' bit for bit (tests/test_host_envs.py).

Each worker shares one block of memory with the main process (multiprocessing.shared_memory). The
main process writes the actions, then a command counter. The worker polls the counter, steps, writes
the observations, rewards and flags, then its done counter, which the main process polls. Pipes
cost more than they saved on a 2-core CPU, and shared memory halved the host time there
(docs/BENCHMARKS.md, "Tried on the CPU"). Waiting is busy: a waiting side polls for ~1 ms, then
sleeps 20 us between polls. So this is for machines with a core to spare per worker, such as a
GPU's host; it is off by default. Stores are assumed to be seen in program order by the other
process (x86's memory model).
"""
from __future__ import annotations

import multiprocessing
import os
import time
from multiprocessing import shared_memory

import numpy as np

from envs import host as host_envs

_STEP, _RESET, _QUIT = 1, 2, 3
_SPIN = 5000          # polls before a waiting side starts sleeping between polls
_NAP = 20e-6          # seconds slept between polls after that
_ERR = 2048           # bytes for a worker's error message


def _views(buf, k: int, obs: int, act: int) -> dict:
    """Named arrays over one worker's shared block (8-byte aligned)."""
    layout = [("ctl", np.int64, (4,)),  # command counter, done counter, command, status (1: failed)
              ("seeds", np.int64, (k,)), ("reward", np.float64, (k,)), ("action", np.float32, (k, act)),
              ("final", np.float32, (k, obs)), ("next", np.float32, (k, obs)), ("flags", np.uint8, (k, 2)),
              ("error", np.uint8, (_ERR,))]
    out, at = {}, 0
    for name, dtype, shape in layout:
        size = int(np.prod(shape)) * np.dtype(dtype).itemsize
        if buf is not None:
            out[name] = np.ndarray(shape, dtype, buffer=buf, offset=at)
        at += -(-size // 8) * 8
    out["nbytes"] = at
    return out


def _serve(block: str, task: str, episode_length, k: int, obs: int, act: int):  # a worker process's loop
    shm = shared_memory.SharedMemory(name=block)
    v = _views(shm.buf, k, obs, act)
    ctl, parent, seen = v["ctl"], os.getppid(), 0
    envs = None
    try:
        envs = [host_envs.HostEnv(task, episode_length) for _ in range(k)]
        while True:
            polls = 0
            while ctl[0] == seen:
                polls += 1
                if polls > _SPIN:
                    time.sleep(_NAP)
                    if polls % 10000 == 0 and os.getppid() != parent:  # the main process is gone
                        return
            seen = int(ctl[0])
            if ctl[2] == _QUIT:
                return
            if ctl[2] == _RESET:
                for j, env in enumerate(envs):
                    v["next"][j] = env.reset(seed=int(v["seeds"][j]))
            else:
                host_envs.step_envs(envs, v["action"], v["final"], v["reward"], v["flags"], v["next"])
            ctl[1] = seen
    except BaseException as err:  # raised by the main process when it next waits for this worker
        msg = f"{type(err).__name__}: {err}".encode()[:_ERR - 1]
        v["error"][:] = 0
        v["error"][:len(msg)] = np.frombuffer(msg, np.uint8)
        ctl[3] = 1
    finally:
        if envs is not None:
            for env in envs:
                env.close()
        del v, ctl
        shm.close()


class WorkerEnvs(host_envs.HostEnvs):
    """HostEnvs' environments, stepped in a share here and one in each of `cfg.host_workers`
    processes; HostEnvs' reset and step (seeds, running returns) over these shares."""

    def __init__(self, cfg, n: int):
        self.cfg, self.n = cfg, n
        spec = host_envs.spec(cfg.env, cfg.episode_length)
        self.obs_size, self.act_size, self.episode_length = spec.observation_size, spec.action_size, spec.episode_length
        sizes = [len(s) for s in np.array_split(np.arange(cfg.seeds * n), cfg.host_workers + 1)]
        self.bounds = np.cumsum([0] + sizes)  # share 0 (this process's), then one per worker
        self.ep_return = np.zeros((cfg.seeds, n), np.float64)
        self.seq = 0
        ctx = multiprocessing.get_context("spawn")  # fork is unsafe once JAX's threads run
        self.blocks, self.views, self.procs, self.local = [], [], [], []
        try:
            self.local = [host_envs.HostEnv(cfg.env, cfg.episode_length) for _ in range(sizes[0])]
            for k in sizes[1:]:
                block = shared_memory.SharedMemory(create=True, size=_views(None, k, self.obs_size, self.act_size)["nbytes"])
                self.blocks.append(block)
                self.views.append(_views(block.buf, k, self.obs_size, self.act_size))
                self.views[-1]["ctl"][:] = 0
                proc = ctx.Process(target=_serve, args=(block.name, cfg.env, cfg.episode_length, k, self.obs_size,
                                                        self.act_size), daemon=True)
                proc.start()
                self.procs.append(proc)
        except BaseException:
            self.close()
            raise

    def _command(self, cmd: int, here):
        """Post `cmd` to the workers, run `here()` (this process's share), wait for the workers."""
        self.seq += 1
        for v in self.views:
            v["ctl"][2] = cmd
            v["ctl"][0] = self.seq  # last: the worker reads the command's data once it sees this
        here()
        for w, (v, proc) in enumerate(zip(self.views, self.procs), start=1):
            ctl, polls = v["ctl"], 0
            while ctl[1] != self.seq and not ctl[3]:
                polls += 1
                if polls > _SPIN:
                    time.sleep(_NAP)
                    if polls % 2000 == 0 and not proc.is_alive() and not ctl[3]:
                        raise RuntimeError(f"host worker {w} (pid {proc.pid}) exited with code {proc.exitcode} "
                                           f"before answering; its stderr has the cause")
            if ctl[3]:  # it caught an error (building, resetting or stepping its environments)
                msg = bytes(v["error"]).rstrip(b"\0").decode(errors="replace")
                raise RuntimeError(f"host worker {w} (environments {self.bounds[w]}-{self.bounds[w + 1] - 1}) failed: {msg}")

    def _reset_all(self, seeds) -> np.ndarray:
        for w, v in enumerate(self.views, start=1):
            v["seeds"][:] = seeds[self.bounds[w]:self.bounds[w + 1]]
        mine = np.empty((len(self.local), self.obs_size), np.float32)

        def here():
            for j, env in enumerate(self.local):
                mine[j] = env.reset(seed=seeds[j])

        self._command(_RESET, here)
        return np.concatenate([mine] + [v["next"] for v in self.views])

    def _step_all(self, actions, final, reward, flags, nxt):
        for w, v in enumerate(self.views, start=1):
            v["action"][:] = actions[self.bounds[w]:self.bounds[w + 1]]
        self._command(_STEP, lambda: host_envs.step_envs(self.local, actions, final, reward, flags, nxt))
        for w, v in enumerate(self.views, start=1):
            at = slice(self.bounds[w], self.bounds[w + 1])
            final[at], reward[at], flags[at], nxt[at] = v["final"], v["reward"], v["flags"], v["next"]

    def close(self):
        for view, proc in zip(self.views, self.procs):
            if proc.is_alive():
                view["ctl"][2] = _QUIT
                view["ctl"][0] = self.seq + 1
        view = None  # noqa: F841  (no array may point into a block when it closes)
        for proc in self.procs:
            proc.join(timeout=10)
            if proc.is_alive():
                proc.kill()
                proc.join()
        self.views, self.procs = [], []
        for block in self.blocks:
            try:
                block.close()
            except BufferError:  # an error in flight still holds a view of it (its traceback's frames)
                pass  # the mapping goes with the process; the name goes now
            block.unlink()
        self.blocks = []
        for env in self.local:
            env.close()
        self.local = []
