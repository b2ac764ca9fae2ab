"""Brax's own SAC trainer (`brax.training.agents.sac.train`) as a learning peer on our MJX tasks.

It trains the same Brax MJX environment objects our tasks wrap (`envs.make_task(name)`), at the
settings of one of our protocols, one seed after another (Brax's trainer cannot vmap seeds), and
writes its evaluations as a run folder of ours (config.json, metrics.csv, summary.json) with the
preset name f"{task}-brax_sac-{protocol}", so `nfsac table mujoco` and `nfsac figure curves` put
"Brax SAC" beside our SAC and SAC-NF with no other step.

    nfsac brax-sac --task hopper --protocol gpu --seeds 3 --out runs/mujoco/hopper-brax_sac-gpu

Settings made equal to ours: environments per step (num_envs), updates per iteration
(grad_updates_per_step), batch, learning rate 3e-4 (all three groups), discount 0.99, tau 0.005,
replay 1M, min replay = our start steps, reward scaling 1, 256x256 policy and Q networks, no
observation normalisation, deterministic evaluation of `eval_episodes` episodes, one evaluation
every ~`eval_every` steps. Settings that cannot be made equal are listed in `DIFFERENCES` (and in
each run's config.json).

Evaluation (`eval_mode`): Brax's trainer evaluates after each epoch, stepping its evaluation episodes'
1,000 steps one after another while training waits; on a GPU that is most of a hopper seed's time
(docs/RESULTS.md). `after` (the default) runs the same evaluations after training instead: a stand-in
for Brax's `acting.Evaluator` records each epoch's policy parameters and the key Brax's evaluator
would have drawn for it, and `DeferredEvaluator.evaluate` then runs Brax's own unroll
(`Evaluator._generate_eval_unroll`) for all of them in one vmapped call. Training is untouched (the
evaluator's key is split off before training starts); the returns equal the in-loop ones
(tests/test_brax_peer.py, Brax's `fast` env and MJX hopper, on the CPU). `inline` runs Brax's
evaluator as Brax does.
"""
from __future__ import annotations

import json
import math
import os
import time

# What differs from our SAC at the same protocol, as far as Brax's train() lets us set things.
DIFFERENCES = (
    "target entropy -0.5*|A| (Brax's losses.py, not an argument) vs ours -|A|",
    "replay prefill: Brax's initial (untrained) policy for min_replay_size steps vs ours uniform random actions",
    "evaluation grid: Brax trains (steps - prefill) / (num_evals - 1) steps per epoch, rounded up to whole "
    "iterations (10,176 at the gpu protocol) vs ours every 10,240",
    "episode ends: Brax's own EpisodeWrapper/AutoResetWrapper (time-limit ends bootstrap as in ours)",
    "evaluation episodes run by Brax's own evaluator (eval_mode inline: after each epoch while training "
    "waits; after: every epoch's policy, with the key Brax's evaluator draws for it, evaluated after "
    "training in one call vmapped over the policies) vs ours overlapped with training",
    "seeds run one after another (Brax cannot vmap seeds) vs ours vmapped in one program",
)

TASKS = ("ant", "halfcheetah", "hopper", "walker2d", "humanoid")
EVAL_MODES = ("after", "inline")


def settings(task: str, protocol: str, seeds: int, steps: int | None, first_seed: int = 0,
             eval_mode: str = "after") -> dict:
    """The run's config.json: our SAC preset's settings at `protocol`, checked before anything runs."""
    from nfsac_jax.config import presets

    PRESETS = presets()
    if task not in TASKS:
        raise ValueError(f"task: got {task!r}; allowed: {', '.join(TASKS)}")
    name = f"{task}-sac-{protocol}"
    if name not in PRESETS:
        protocols = sorted({p.rsplit('-', 1)[1] for p in PRESETS if p.startswith(f"{task}-sac-")})
        raise ValueError(f"protocol: got {protocol!r}; allowed: {', '.join(protocols)}")
    ours = PRESETS[name]
    if not isinstance(seeds, int) or seeds < 1:
        raise ValueError(f"seeds: must be an integer >= 1, got {seeds!r}")
    if not isinstance(first_seed, int) or first_seed < 0:
        raise ValueError(f"first_seed: must be an integer >= 0, got {first_seed!r}")
    if eval_mode not in EVAL_MODES:
        raise ValueError(f"eval_mode: got {eval_mode!r}; allowed: {', '.join(EVAL_MODES)}")
    steps = ours["steps"] if steps is None else steps
    if not isinstance(steps, int) or steps < ours["start_steps"] + ours["num_envs"]:
        raise ValueError(f"steps: must be an integer >= start steps + num_envs = "
                         f"{ours['start_steps'] + ours['num_envs']}, got {steps!r}")
    return {
        "preset": f"{task}-brax_sac-{protocol}", "trainer": "brax", "algo": "sac", "policy": "gaussian", "flows": 0,
        "env": task, "protocol": protocol, "seeds": seeds, "first_seed": first_seed, "steps": steps, "num_envs": ours["num_envs"],
        "updates_per_iter": ours["updates_per_iter"], "batch_size": ours["batch_size"],
        "buffer_size": ours["buffer_size"], "start_steps": ours["start_steps"], "lr": ours["lr"],
        "gamma": ours["gamma"], "tau": ours["tau"], "reward_scale": 1.0, "hidden": [256, 256],
        "critic_hidden": [256, 256], "episode_length": 1000, "eval_every": ours["eval_every"], "eval_episodes": ours["eval_episodes"],
        "num_evals": steps // ours["eval_every"] + 1, "eval_mode": eval_mode, "differences": list(DIFFERENCES),
    }


def patch_jax():
    """Brax 0.14's trainers call `jax.device_put_replicated`, gone from jax's namespace in 0.10."""
    import jax

    if hasattr(jax, "device_put_replicated"):
        return
    from jax._src import api as _api

    if hasattr(_api, "device_put_replicated"):
        jax.device_put_replicated = _api.device_put_replicated
        return

    def _replicated(x, devices):  # same semantics: copies on the devices along a new leading axis
        return jax.tree_util.tree_map(lambda a: jax.device_put_sharded([a] * len(devices), devices), x)

    jax.device_put_replicated = _replicated


def brax_env(task: str):
    """The Brax MJX environment our task `task` wraps (the same object our trainer steps)."""
    import envs

    return envs.make_task(task).unwrapped.env


class DeferredEvaluator:
    """Takes the place of Brax's `acting.Evaluator` inside `sac.train` (same constructor): its
    `run_evaluation` records the policy parameters and draws the unroll key exactly as Brax's does,
    runs nothing and returns the training metrics alone; `evaluate()` runs Brax's own unroll for every
    recorded policy in one call, vmapped over the policies (`chunk` at a time), and returns for each,
    in order, the metrics of Brax's we read (episode reward mean and std, mean episode length)."""

    def __init__(self, eval_env, eval_policy_fn, num_eval_envs, episode_length, action_repeat, key):
        from brax.training import acting

        self._brax = acting.Evaluator(eval_env, eval_policy_fn, num_eval_envs, episode_length,
                                      action_repeat, key)
        self._key = key
        self.pending = []  # (policy params, unroll key), one per run_evaluation call

    def run_evaluation(self, policy_params, training_metrics, aggregate_episodes: bool = True):
        import jax

        self._key, unroll_key = jax.random.split(self._key)  # as acting.Evaluator.run_evaluation
        self.pending.append((policy_params, unroll_key))
        return dict(training_metrics)

    def evaluate(self, chunk: int | None = None) -> list[dict]:
        import jax
        import numpy as np

        unroll = self._brax._generate_eval_unroll
        unroll = getattr(unroll, "__wrapped__", unroll)  # the function Brax jits (with donation)
        batched = jax.jit(jax.vmap(unroll, in_axes=(None, 0, 0)))
        state0 = self._brax._eval_state_to_donate
        out, n = [], len(self.pending)
        chunk = n if chunk is None else chunk
        for lo in range(0, n, chunk):
            part = self.pending[lo:lo + chunk]
            pad = part + [part[-1]] * (chunk - len(part))  # one compiled shape for every chunk
            params = jax.tree_util.tree_map(lambda *x: jax.numpy.stack(x), *[p for p, _ in pad])
            keys = jax.numpy.stack([k for _, k in pad])
            metrics = jax.tree_util.tree_map(np.asarray, batched(state0, params, keys).info["eval_metrics"])
            # the metrics we read, aggregated over the episodes as run_evaluation does
            reward, steps = metrics.episode_metrics["reward"], metrics.episode_steps
            out += [{"eval/episode_reward": np.mean(reward[i]), "eval/episode_reward_std": np.std(reward[i]),
                     "eval/avg_episode_length": np.mean(steps[i])} for i in range(len(part))]
        return out


class _Acting:
    """Brax's `acting` module as `sac.train` sees it, with `Evaluator` replaced."""

    def __init__(self, real, evaluator):
        self._real, self.Evaluator = real, evaluator

    def __getattr__(self, name):
        return getattr(self._real, name)


def train_seed(cfg: dict, seed: int, on_eval=None, environment=None, on_epoch=None) -> list[dict]:
    """Seed `seed` (0-based in the run; Brax's seed first_seed + seed) of Brax's SAC; a metrics row
    (our columns) per evaluation, `on_eval(row)` as each comes (with eval_mode `after`, all after
    training; `on_epoch(step)` after each epoch then). `environment`: a Brax env to train instead of
    the task's (tests use Brax's tiny `fast` env)."""
    patch_jax()
    from brax.training.agents.sac import train as brax_train

    rows, t0 = [], time.perf_counter()
    mode = cfg["eval_mode"]

    def progress(step, metrics):
        row = {"seed": seed, "env_steps": int(step), "eval_return": math.nan, "eval_return_std": math.nan,
               "eval_env_steps": int(step), "train_return": "",
               "q_loss": float(metrics.get("training/critic_loss", math.nan)),
               "pi_loss": float(metrics.get("training/actor_loss", math.nan)),
               "alpha": float(metrics.get("training/alpha", math.nan)),
               "updates": "", "wall_s": round(time.perf_counter() - t0, 3)}
        for k in ("q_loss", "pi_loss", "alpha"):
            if not math.isfinite(row[k]):
                row[k] = ""
        rows.append(row)
        if mode == "inline":
            evaluated(row, metrics)
        elif on_epoch is not None:
            on_epoch(int(step))

    def evaluated(row, metrics):
        row["eval_return"] = ret = float(metrics.get("eval/episode_reward", math.nan))
        row["eval_return_std"] = float(metrics.get("eval/episode_reward_std", math.nan))
        if not math.isfinite(ret):
            raise FloatingPointError(f"Brax SAC: non-finite evaluation return at env step {row['env_steps']}, "
                                     f"seed {seed}")
        if on_eval is not None:
            on_eval(row)

    recorders = []

    def deferred(*args, **kw):
        recorders.append(DeferredEvaluator(*args, **kw))
        return recorders[-1]

    real_acting = brax_train.acting
    if mode == "after":
        brax_train.acting = _Acting(real_acting, deferred)
    try:
        brax_train.train(
            environment=environment or brax_env(cfg["env"]), num_timesteps=cfg["steps"],
            episode_length=cfg["episode_length"],
            num_envs=cfg["num_envs"], num_eval_envs=cfg["eval_episodes"], deterministic_eval=True,
            learning_rate=cfg["lr"], discounting=cfg["gamma"], tau=cfg["tau"], seed=cfg["first_seed"] + seed,
            batch_size=cfg["batch_size"], num_evals=cfg["num_evals"], normalize_observations=False,
            reward_scaling=cfg["reward_scale"], min_replay_size=cfg["start_steps"],
            max_replay_size=cfg["buffer_size"], grad_updates_per_step=cfg["updates_per_iter"],
            progress_fn=progress)
    finally:
        brax_train.acting = real_acting
    if mode == "after":
        (recorder,) = recorders
        results = recorder.evaluate()
        if len(results) != len(rows):
            raise RuntimeError(f"Brax SAC: {len(results)} recorded evaluations for {len(rows)} epochs")
        for row, metrics in zip(rows, results):
            evaluated(row, metrics)
    return rows


def _done_seeds(out: str, cfg: dict) -> dict[int, list[dict]]:
    """Rows of the seeds a stopped run finished (their last evaluation reached `steps`)."""
    from nfsac_jax.plots import read_metrics

    path = os.path.join(out, "metrics.csv")
    if not os.path.isfile(path):
        return {}
    done = {}
    for seed, rows in read_metrics(out).items():
        if rows and max(r["env_steps"] for r in rows) >= cfg["steps"]:
            done[seed] = [_row(r, seed) for r in rows]
    return done


def _row(r: dict, seed: int) -> dict:
    """A metrics row read back (`plots.read_metrics`: floats, NaN for empty cells) as written."""
    row = {k: ("" if isinstance(v, float) and math.isnan(v) else v) for k, v in r.items()}
    return dict(row, seed=seed, env_steps=int(r["env_steps"]), eval_env_steps=int(r["eval_env_steps"]))


def check_out(cfg: dict, out: str, resume: bool, overwrite: bool) -> None:
    """Refuse (ValueError naming the field) a run folder `out` that is not empty without resume or
    overwrite, or whose run has other settings than `cfg` when resuming it. Nothing is touched."""
    if os.path.isdir(out) and os.listdir(out) and not (resume or overwrite):
        raise ValueError(f"out: {out!r} is not empty; pass --resume to continue it or --overwrite to replace it")
    path = os.path.join(out, "config.json")
    if not (resume and os.path.isfile(path)):
        return
    with open(path) as f:
        saved = json.load(f)
    for name in ("env", "protocol", "steps", "num_envs", "updates_per_iter", "batch_size"):
        if saved.get(name) != cfg[name]:
            raise ValueError(f"{name}: the run in {out!r} has {saved.get(name)!r}, this call {cfg[name]!r}")
    # one run folder, one evaluation schedule (folders from before eval_mode evaluated inline)
    had, has = saved.get("eval_mode", "inline"), cfg["eval_mode"]
    if had != has:
        raise ValueError(f"eval_mode: the run in {out!r} has {had!r}, this call {has!r}; pass --eval-mode {had}")


def run(cfg: dict, out: str, resume: bool = False, overwrite: bool = False, progress: bool = True,
        environment=None) -> dict:
    """Train cfg["seeds"] seeds one after another into the run folder `out`; returns the summary.
    `resume` keeps the seeds a stopped run finished (same config) and trains the rest."""
    from nfsac_jax.runner import csv_text, atomic_write, summarize

    check_out(cfg, out, resume, overwrite)
    rows_by_seed = {}
    if resume and os.path.isfile(os.path.join(out, "config.json")):
        rows_by_seed = {s: r for s, r in _done_seeds(out, cfg).items() if s < cfg["seeds"]}
    os.makedirs(out, exist_ok=True)
    if overwrite:
        for name in ("metrics.csv", "summary.json"):
            if os.path.exists(os.path.join(out, name)):
                os.remove(os.path.join(out, name))
    atomic_write(os.path.join(out, "config.json"), json.dumps(cfg, indent=2))
    t0 = time.perf_counter()

    def flush(extra=()):
        rows = [r for s in sorted(rows_by_seed) for r in rows_by_seed[s]] + list(extra)
        atomic_write(os.path.join(out, "metrics.csv"), csv_text(rows))
        return rows

    for seed in range(cfg["seeds"]):
        if seed in rows_by_seed:
            continue
        live = []

        def on_eval(row):
            live.append(row)
            flush(live)
            if progress:
                print(f"brax_sac {cfg['env']} seed {seed}: step {row['env_steps']} eval {row['eval_return']:.1f} "
                      f"({row['wall_s']:.0f}s)", flush=True)

        def on_epoch(step):
            if progress:
                print(f"brax_sac {cfg['env']} seed {seed}: step {step} ({time.perf_counter() - t0:.0f}s; "
                      f"evaluated after training)", flush=True)

        rows_by_seed[seed] = train_seed(cfg, seed, on_eval, environment, on_epoch)
        flush()
    rows = flush()
    summary = summarize(rows, cfg["seeds"], wall_s=time.perf_counter() - t0)
    summary["policy_params"] = None
    atomic_write(os.path.join(out, "summary.json"), json.dumps(summary, indent=2))
    return summary


def merge(out: str, parts) -> dict:
    """One run folder from several finished ones of the same settings (e.g. seeds trained in parallel
    processes with --first-seed 0, 1, 2): rows renumbered in the parts' order; returns the summary."""
    from nfsac_jax.plots import read_metrics
    from nfsac_jax.runner import csv_text, atomic_write, summarize

    cfgs = []
    for part in parts:
        if not os.path.isfile(os.path.join(part, "summary.json")):
            raise ValueError(f"parts: {part!r} is not a finished Brax SAC run folder (no summary.json)")
        with open(os.path.join(part, "config.json")) as f:
            cfgs.append(json.load(f))
    # parts may differ in how their evaluations were scheduled (eval_mode: the same evaluations)
    same = lambda c: {k: v for k, v in c.items()  # noqa: E731
                      if k not in ("seeds", "first_seed", "eval_mode", "differences")}
    for part, c in zip(parts, cfgs):
        if c.get("trainer") != "brax" or same(c) != same(cfgs[0]):
            raise ValueError(f"parts: {part!r} has other settings than {parts[0]!r}")
    firsts = [c["first_seed"] + i for c in cfgs for i in range(c["seeds"])]
    if len(set(firsts)) != len(firsts):
        raise ValueError(f"parts: Brax seeds repeat across the parts: {firsts}")
    if os.path.isdir(out) and os.listdir(out):
        raise ValueError(f"out: {out!r} is not empty")
    rows, offset = [], 0
    for part, c in zip(parts, cfgs):
        for seed, seed_rows in sorted(read_metrics(part).items()):
            rows += [_row(r, offset + seed) for r in seed_rows]
        offset += c["seeds"]
    cfg = dict(cfgs[0], seeds=offset, first_seed=None, brax_seeds=firsts,
               eval_modes=[c.get("eval_mode", "inline") for c in cfgs for _ in range(c["seeds"])])
    cfg.pop("eval_mode", None)
    cfg["differences"] = list(DIFFERENCES)
    os.makedirs(out, exist_ok=True)
    atomic_write(os.path.join(out, "config.json"), json.dumps(cfg, indent=2))
    atomic_write(os.path.join(out, "metrics.csv"), csv_text(rows))
    summary = summarize(rows, offset, wall_s=max(json.load(open(os.path.join(p, "summary.json")))["wall_s"]
                                                 for p in parts))
    summary["policy_params"] = None
    atomic_write(os.path.join(out, "summary.json"), json.dumps(summary, indent=2))
    return summary


def main(argv=None) -> int:
    import argparse
    import sys

    ap = argparse.ArgumentParser(prog="nfsac brax-sac", description=__doc__.split("\n\n")[0])
    ap.add_argument("--task", help=" | ".join(TASKS))
    ap.add_argument("--protocol", default="gpu", help="a protocol of our presets (gpu, fast, paper)")
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--first-seed", type=int, default=0, help="Brax's seed of the run's seed 0 (parallel parts)")
    ap.add_argument("--merge", nargs="+", metavar="PART", help="merge finished run folders into --out; trains nothing")
    ap.add_argument("--steps", type=int, default=None, help="environment steps per seed (default: the preset's)")
    ap.add_argument("--eval-mode", default="after", help="after (every epoch's policy evaluated after training, "
                    "in one vmapped call) | inline (Brax's evaluator after each epoch)")
    ap.add_argument("--out", required=True, help="run folder")
    ap.add_argument("--resume", action="store_true", help="keep the seeds a stopped run finished")
    ap.add_argument("--overwrite", action="store_true")
    ap.add_argument("--quiet", action="store_true")
    args = ap.parse_args(argv)
    if args.merge:
        try:
            s = merge(args.out, args.merge)
        except ValueError as err:
            print(f"nfsac brax-sac: error: {err}", file=sys.stderr)
            return 2
        print(f"merged {len(args.merge)} parts: best eval return {s['max_eval_return_mean']:.2f} "
              f"+- {s['max_eval_return_std']:.2f}, run folder {args.out}")
        return 0
    try:
        if args.task is None:
            raise ValueError(f"task: required; allowed: {', '.join(TASKS)}")
        cfg = settings(args.task, args.protocol, args.seeds, args.steps, args.first_seed, args.eval_mode)
        check_out(cfg, args.out, args.resume, args.overwrite)  # before anything compiles
    except ValueError as err:
        print(f"nfsac brax-sac: error: {err}", file=sys.stderr)
        return 2
    s = run(cfg, args.out, resume=args.resume, overwrite=args.overwrite, progress=not args.quiet)
    print(f"done: Brax SAC best eval return {s['max_eval_return_mean']:.2f} +- {s['max_eval_return_std']:.2f} "
          f"over {cfg['seeds']} seeds, run folder {args.out}")
    return 0
