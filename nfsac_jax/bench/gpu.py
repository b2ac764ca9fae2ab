"""`nfsac bench gpu`: our SAC and SAC-NF against Brax's and rejax's SAC, one process, one GPU.

Equal settings for every trainer (defaults: MJX hopper, 128 envs, batch 512, 64 updates per
iteration, 256x256 networks). Figures: environment steps/s, gradient updates/s, seconds per agent
for 1M environment steps, compile time, peak GPU memory; and each part alone (environment step,
replay insert+sample, the iteration's updates with XLA's FLOP count of them) at 1 and 64 seeds, so
the loop's overhead beyond its parts shows and so does what bounds each part. Matmul precision:
every row at the first of --precision, plus a SAC row at the most seeds for each other one.
Training restarts (`train_resets`): every row at the first of --train-resets, plus a 1-seed SAC row
for each other one, and then the parts also time the env step with the other kind of restart.
Timed calls never recompile: each compiled function is called twice before timing.
Writes `gpu.json` and `gpu.md` into --out and prints the JSON.
"""
from __future__ import annotations

import argparse
import dataclasses
import datetime
import json
import os
import time

import jax
import jax.numpy as jnp
import numpy as np

from nfsac_jax.bench import counts


def _peak_gib():
    try:
        return jax.devices()[0].memory_stats().get("peak_bytes_in_use", 0) / 2**30
    except Exception:
        return None


def _timed(fn, *args, repeats=3):
    out = jax.block_until_ready(fn(*args))
    out = jax.block_until_ready(fn(*args))
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = jax.block_until_ready(fn(*args))
        ts.append(time.perf_counter() - t0)
    return min(ts), out


def env_rates(env_name, env_counts, steps=100):
    """Environment steps/s of the task alone (random actions, jitted scan, no policy)."""
    import envs

    env = envs.AutoReset(envs.make(env_name))
    out = {}
    for n in env_counts:
        state = jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.PRNGKey(0), n))

        @jax.jit
        def roll(state, key):
            def body(s, k):
                a = jax.random.uniform(k, (n, env.action_size), minval=-1, maxval=1)
                return jax.vmap(env.step)(s, a), None
            return jax.lax.scan(body, state, jax.random.split(key, steps))[0]

        t0 = time.perf_counter()
        jax.block_until_ready(roll(state, jax.random.PRNGKey(1)))
        compile_s = time.perf_counter() - t0
        best, _ = _timed(roll, state, jax.random.PRNGKey(2))
        out[str(n)] = {"env_steps_per_s": n * steps / best, "compile_s": compile_s}
    return out


def _time_segments(seg, state, segments):
    """(compile s, mean wall s per segment, last metrics) of `seg: state -> (state, metrics)`.

    The first call compiles; a second untimed call follows because the output state may retrace
    once; then `segments` calls are timed, the state threaded (and donated) through each."""
    t0 = time.perf_counter()
    state, m = jax.block_until_ready(seg(state))
    compile_s = time.perf_counter() - t0
    state, m = jax.block_until_ready(seg(state))
    t0 = time.perf_counter()
    for _ in range(segments):
        state, m = seg(state)
    jax.block_until_ready((state, m))
    return compile_s, (time.perf_counter() - t0) / segments, m


def ours(base_cfg, seeds, segments=2):
    """Full training segments (acting, stepping, replay, updates, evaluation) for `seeds` vmapped seeds."""
    from nfsac_jax.trainer import Program, seed_keys

    cfg = dataclasses.replace(base_cfg, seeds=seeds)
    p = Program(cfg)
    init = jax.jit(jax.vmap(p.init))
    seg = jax.jit(jax.vmap(p.segment, in_axes=(0, None)), donate_argnums=0)
    no = jnp.zeros((), bool)
    with jax.default_matmul_precision(cfg.matmul_precision):  # traced (and so compiled) under it
        compile_s, wall, m = _time_segments(lambda s: seg(s, no), init(seed_keys(cfg)), segments)
    steps = cfg.eval_every * seeds
    updates = cfg.iters_per_segment * cfg.updates_per_iter * seeds
    finite = bool(np.all(np.isfinite(np.asarray(m["q_loss"]))))
    return {"seeds": seeds, "policy": cfg.policy, "flows": cfg.num_flows, "eval_mode": cfg.eval_mode,
            "optimizer_layout": cfg.optimizer_layout, "precision": cfg.matmul_precision,
            "train_resets": cfg.train_resets, "segment_s": wall,
            "env_steps_per_s": steps / wall, "updates_per_s": updates / wall,
            "s_per_agent_per_1M": wall / steps * 1e6, "compile_s": compile_s, "finite": finite,
            "peak_gib_so_far": _peak_gib(),
            "eval_return_mean": float(np.nanmean(np.asarray(m["eval_return"]))) if np.isfinite(m["eval_return"]).any() else None}


def _update_gflop(p, state, batch, seeds):
    """XLA's FLOP count of one gradient update of every seed (cost analysis of the compiled update:
    one update, no loop, so no while-loop trip count to guess)."""
    def one(params, target, opt, key):
        return p.update(params, target, opt, jnp.zeros((), jnp.int32), batch, key)[:3]
    args = (state.params, state.target, state.opt_state, jax.random.split(jax.random.PRNGKey(4), seeds))
    try:
        cost = jax.jit(jax.vmap(one)).lower(*args).compile().cost_analysis()
        cost = cost[0] if isinstance(cost, (list, tuple)) else cost
        return float(cost["flops"]) / 1e9
    except Exception:  # a backend without cost analysis: the timing still stands
        return None


def parts(base_cfg, seeds=1, n=20, other_resets=False):
    """Each part of one iteration alone, `seeds` vmapped seeds: env step x num_envs, replay
    insert+sample, the iteration's updates; with XLA's FLOP count of those updates, so the achieved
    FLOP/s says whether they are bound by launches (low) or by arithmetic (near the device's peak).
    The env step is the config's (`env_step_ms`, in the sum) and, with `other_resets`, beside it the
    step with the other kind of restart (`env_step_cached_ms` or `env_step_fresh_ms`, not in the
    sum; off by default: it is one more MJX compile)."""
    import envs
    from nfsac_jax import replay as replay_lib
    from nfsac_jax.trainer import Program, seed_keys

    cfg = dataclasses.replace(base_cfg, seeds=seeds)
    p = Program(cfg)
    state = jax.jit(jax.vmap(p.init))(seed_keys(cfg))
    k = cfg.updates_per_iter
    keys = lambda i: jax.random.split(jax.random.PRNGKey(i), seeds)

    def stepper(env):
        @jax.jit
        @jax.vmap
        def steps(policy_params, env_state, key):
            def body(s, kk):
                a = p.policy.sample_and_log_prob(policy_params, s.obs, kk)[0]
                return jax.vmap(env.step)(s, a), None
            return jax.lax.scan(body, env_state, jax.random.split(key, n))[0]
        return steps

    if other_resets:  # the same envs with the other kind of restart: re-adopted, so each holds what its step reads
        other = "fresh" if p.train_env.starts == "cached" else "cached"
        other_env = envs.AutoReset(p.eval_env, starts=other)

        def readopt(s):
            info = {name: v for name, v in s.info.items() if name != "next_start"}
            return other_env.adopt(s.replace(info=info), s.info["reset_key"])
        other_state = jax.jit(jax.vmap(jax.vmap(readopt)))(state.env_state)

    tr = replay_lib.Transition(jnp.ones((cfg.num_envs, p.obs_size)), jnp.ones((cfg.num_envs, p.act_size)),
                               jnp.ones((cfg.num_envs,)), jnp.ones((cfg.num_envs, p.obs_size)), jnp.zeros((cfg.num_envs,)))

    @jax.jit
    @jax.vmap
    def replay_ops(replay, key):
        def body(r, kk):
            r = replay_lib.insert(r, tr)
            def sample(c, k2):
                return c + replay_lib.sample(r, k2, cfg.batch_size).reward.sum(), None
            tot, _ = jax.lax.scan(sample, 0.0, jax.random.split(kk, k))
            return r, tot
        return jax.lax.scan(body, replay, jax.random.split(key, n))

    # one batch of each seed's replay, filled with transitions so the sample is of real rows
    replay = jax.vmap(lambda r, key: replay_lib.insert(r, replay_lib.sample(r, key, cfg.batch_size)))(state.replay, keys(0))
    batch = jax.vmap(lambda r, key: replay_lib.sample(r, key, cfg.batch_size))(replay, keys(1))

    @jax.jit
    @jax.vmap
    def updates(params, target, opt, batch, key):
        def body(c, kk):
            out = p.update(c[0], c[1], c[2], jnp.zeros((), jnp.int32), batch, kk)
            return out[:3], out[3]["q_loss"]
        return jax.lax.scan(body, (params, target, opt), jax.random.split(key, n * k))[1]

    t_env, _ = _timed(stepper(p.train_env), state.params["policy"], state.env_state, keys(5))
    t_rep, _ = _timed(replay_ops, state.replay, keys(2))
    t_upd, _ = _timed(updates, state.params, state.target, state.opt_state, batch, keys(3))
    per_iter = {"env_step_ms": 1e3 * t_env / n, "replay_ms": 1e3 * t_rep / n, "updates_ms": 1e3 * t_upd / n}
    per_iter["sum_ms"] = sum(per_iter.values())
    if other_resets:
        t_other, _ = _timed(stepper(other_env), state.params["policy"], other_state, keys(5))
        per_iter[f"env_step_{other}_ms"] = 1e3 * t_other / n
    one_batch = jax.tree.map(lambda x: x[0], batch)
    gflop = _update_gflop(p, state, one_batch, seeds)
    if gflop is not None:  # FLOPs of the iteration's updates (all seeds) over their measured time
        per_iter["updates_gflop_per_iter"] = gflop * k
        per_iter["updates_tflop_per_s"] = gflop * k / per_iter["updates_ms"]
    return per_iter


def brax_sac(env_name, args):
    """Brax's own SAC trainer at the same settings (one seed: it cannot vmap seeds)."""
    import brax.envs
    from brax.training.agents.sac import train as brax_train

    from nfsac_jax.peers.brax_sac import patch_jax

    patch_jax()
    env = brax.envs.get_environment(env_name, backend="mjx")
    marks = []
    t_start = time.perf_counter()
    brax_train.train(
        environment=env, num_timesteps=args.brax_steps, episode_length=1000, num_envs=args.num_envs,
        batch_size=args.batch, grad_updates_per_step=args.updates, max_replay_size=args.buffer,
        min_replay_size=8192, num_evals=args.brax_evals, learning_rate=3e-4, discounting=0.99,
        reward_scaling=1.0, num_eval_envs=args.eval_episodes, seed=0,
        progress_fn=lambda step, metrics: marks.append((time.perf_counter(), int(step))))
    total = time.perf_counter() - t_start
    (t1, s1), (t2, s2) = marks[1], marks[-1]  # from the end of the first epoch (compiled) on
    return {"env_steps_per_s": (s2 - s1) / (t2 - t1), "first_result_s": marks[0][0] - t_start,
            "total_s": total, "steps": s2, "updates_per_s": (s2 - s1) / args.num_envs * args.updates / (t2 - t1)}


def rejax_sac(env_id, args, seeds, segments=2):
    """rejax's SAC (whole run jitted, seeds vmapped) at the same settings, `seeds` vmapped seeds.

    Timed like our rows: one segment is `--iters` iterations of num_envs steps and --updates
    updates; rejax's own evaluation (128 episodes run after the segment, not overlapped) is
    replaced by none, so its rows count training only while ours include our evaluation.
    """
    from rejax import SAC

    steps = args.num_envs * args.iters
    env_params = {"backend": "mjx"} if env_id.startswith("brax/") else {}
    algo = SAC.create(env=env_id, env_params=env_params, num_envs=args.num_envs,
                      num_epochs=args.updates, batch_size=args.batch, buffer_size=args.buffer,
                      fill_buffer=args.batch, total_timesteps=steps, eval_freq=steps,
                      skip_initial_evaluation=True, hidden_layer_sizes=(256, 256), learning_rate=3e-4,
                      gamma=0.99)
    algo = algo.replace(eval_callback=lambda algo, ts, rng: jnp.zeros(()))
    keys = jax.random.split(jax.random.PRNGKey(0), seeds)
    seg = jax.jit(jax.vmap(lambda ts: (algo.train(train_state=ts)[0], ())), donate_argnums=0)
    compile_s, wall, _ = _time_segments(seg, jax.jit(jax.vmap(algo.init_state))(keys), segments)
    return {"seeds": seeds, "segment_s": wall, "env_steps_per_s": steps * seeds / wall,
            "updates_per_s": args.iters * args.updates * seeds / wall,
            "s_per_agent_per_1M": wall / steps * 1e6, "compile_s": compile_s, "peak_gib_so_far": _peak_gib()}


def _ratios(res):
    """Every target ratio whose two rows exist so far (all measured in this process)."""
    ratios = {}
    first = res["settings"]["eval_modes"].split(",")[0]
    layout = res["settings"]["optimizer_layouts"].split(",")[0]
    precision = res["settings"]["precision"].split(",")[0]
    resets = res["settings"]["train_resets"].split(",")[0]
    same_build = [r for r in res["ours"] if r["optimizer_layout"] == layout and r["precision"] == precision]
    main_rows = [r for r in same_build if r["train_resets"] == resets]
    by = {(r["policy"], r["seeds"]): r for r in main_rows if r["eval_mode"] == first}
    for r in same_build:  # another kind of training restart over the first, the same 1-seed SAC row otherwise
        if (r["train_resets"] != resets and r["eval_mode"] == first and (r["policy"], r["seeds"]) == ("gaussian", 1)
                and ("gaussian", 1) in by):
            ratios[f"{r['train_resets']}_over_{resets}_resets_sac_1seed"] = (
                r["env_steps_per_s"] / by[("gaussian", 1)]["env_steps_per_s"])
    for r in main_rows:
        if r["eval_mode"] != first and ("gaussian", 1) in by:
            ratios[f"eval_{first}_over_{r['eval_mode']}_1seed"] = by[("gaussian", 1)]["env_steps_per_s"] / r["env_steps_per_s"]
    other = {}
    for r in res["ours"]:
        if r["train_resets"] != resets:
            continue
        if r["precision"] != precision and ("gaussian", r["seeds"]) in by:  # the other precision over the first
            ratios[f"{r['precision']}_over_{precision}_sac_{r['seeds']}seeds"] = (
                r["env_steps_per_s"] / by[("gaussian", r["seeds"])]["env_steps_per_s"])
        if r["optimizer_layout"] != layout and r["seeds"] == 1 and r["precision"] == precision:
            other[(r["optimizer_layout"], r["policy"])] = r
    for (lay, pol), r in other.items():
        name = "sac" if pol == "gaussian" else "nf"
        if (pol, 1) in by:  # speed of the other layout over the first, same row otherwise
            ratios[f"{lay}_over_{layout}_{name}_1seed"] = r["env_steps_per_s"] / by[(pol, 1)]["env_steps_per_s"]
        if name == "nf" and (lay, "gaussian") in other:
            ratios[f"nf_time_over_sac_1seeds_{lay}"] = other[(lay, "gaussian")]["env_steps_per_s"] / r["env_steps_per_s"]
    g1 = by.get(("gaussian", 1))
    for r in res.get("rejax", []):
        if ("gaussian", r["seeds"]) in by:
            ratios[f"ours_sac_over_rejax_{r['seeds']}seeds"] = by[("gaussian", r["seeds"])]["env_steps_per_s"] / r["env_steps_per_s"]
    if g1 and res.get("brax"):
        ratios["ours_sac_1seed_vs_brax"] = g1["env_steps_per_s"] / res["brax"]["env_steps_per_s"]
    for s in (1, 64):
        if ("radial", s) in by and ("gaussian", s) in by:
            ratios[f"nf_time_over_sac_{s}seeds"] = by[("gaussian", s)]["env_steps_per_s"] / by[("radial", s)]["env_steps_per_s"]
    if g1 and ("gaussian", 64) in by:
        ratios["aggregate_64_over_1"] = by[("gaussian", 64)]["env_steps_per_s"] / g1["env_steps_per_s"]
    for s, part in res.get("parts", {}).items():
        if ("gaussian", int(s)) in by:
            iter_ms = 1e3 * by[("gaussian", int(s))]["segment_s"] / res["settings"]["iters"]
            ratios[f"loop_overhead_vs_parts_{s}seeds"] = iter_ms / part["sum_ms"] - 1.0
    return ratios


def _targets(res):
    """(name, measured, bound, at_least) for each target whose rows exist so far."""
    r, out = res["ratios"], []
    if "ours_sac_1seed_vs_brax" in r:
        out.append(("ours SAC / Brax SAC env steps/s, 1 seed", r["ours_sac_1seed_vs_brax"], 2.0, True))
    for row in res.get("rejax", []):
        if f"ours_sac_over_rejax_{row['seeds']}seeds" in r:
            out.append((f"ours SAC / rejax SAC env steps/s, {row['seeds']} seeds",
                        r[f"ours_sac_over_rejax_{row['seeds']}seeds"], 1.2, True))
    for s in (1, 64):
        if f"nf_time_over_sac_{s}seeds" in r:
            out.append((f"SAC-NF time / SAC time, {s} seeds", r[f"nf_time_over_sac_{s}seeds"], 1.15, False))
    if "aggregate_64_over_1" in r:
        out.append(("64 seeds / 1 seed aggregate env steps/s", r["aggregate_64_over_1"], 20.0, True))
    big = [row for row in res["ours"] if row["seeds"] >= 64 and row["policy"] == "gaussian"]
    if big:
        out.append(("s per agent per 1M steps, >= 64 seeds", min(b["s_per_agent_per_1M"] for b in big), 5.0, False))
    for s in res.get("parts", {}):
        if f"loop_overhead_vs_parts_{s}seeds" in r:
            out.append((f"loop overhead beyond its parts, {s} seeds", r[f"loop_overhead_vs_parts_{s}seeds"], 0.20, False))
    if res["ours"]:
        out.append(("compile s (slowest trainer row)", max(row["compile_s"] for row in res["ours"]), 60.0, False))
    return out


def _markdown(res):
    first_precision = res["settings"]["precision"].split(",")[0]
    lines = [f"device: {res['device']}  date: {res['date']}  jax {res['jax']}",
             "", "| trainer | seeds | env steps/s | updates/s | s per agent per 1M steps | compile s |",
             "|---|---|---|---|---|---|"]
    for r in res["ours"]:
        name = "ours SAC" if r["policy"] == "gaussian" else f"ours SAC-NF ({r['flows']} {r['policy']})"
        name += f", eval {r['eval_mode']}"
        if r["optimizer_layout"] != "per_leaf":
            name += f", {r['optimizer_layout']} Adam"
        if r["precision"] != first_precision:
            name += f", precision {r['precision']}"
        if r["train_resets"] != "fresh":
            name += f", {r['train_resets']} resets"
        lines.append(f"| {name} | {r['seeds']} | {r['env_steps_per_s']:.0f} | {r['updates_per_s']:.0f} | "
                     f"{r['s_per_agent_per_1M']:.1f} | {r['compile_s']:.1f} |")
    if res.get("brax"):
        b = res["brax"]
        lines.append(f"| Brax SAC | 1 | {b['env_steps_per_s']:.0f} | {b['updates_per_s']:.0f} | "
                     f"{1e6 / b['env_steps_per_s']:.1f} | {b['first_result_s']:.1f} (to first result) |")
    for r in res.get("rejax", []):
        lines.append(f"| rejax SAC, no evaluation | {r['seeds']} | {r['env_steps_per_s']:.0f} | {r['updates_per_s']:.0f} | "
                     f"{r['s_per_agent_per_1M']:.1f} | {r['compile_s']:.1f} |")
    if res.get("rejax_error"):
        lines.append(f"| rejax SAC | - | {res['rejax_error']} | | | |")
    lines += ["", "ratios: " + ", ".join(f"{k} {v:.2f}" for k, v in res["ratios"].items())]
    lines += ["", "| target (issue 7) | measured | met |", "|---|---|---|"]
    for name, value, bound, at_least in _targets(res):
        lines.append(f"| {name} {'>=' if at_least else '<='} {bound:g} | {value:.2f} | "
                     f"{'yes' if (value >= bound if at_least else value <= bound) else 'NO'} |")
    if res.get("env_alone"):
        lines += ["", "task alone, random actions: " + ", ".join(
            f"{n} envs {v['env_steps_per_s']:.0f} steps/s (compile {v['compile_s']:.1f} s)" for n, v in res["env_alone"].items())]
    if res.get("peak_gib") is not None:
        lines += ["", f"peak device memory of the process: {res['peak_gib']:.2f} GiB"]
    for s, part in res.get("parts", {}).items():
        lines += ["", f"one iteration, {s} seeds, parts alone: " + ", ".join(f"{k} {v:.2f}" for k, v in part.items())]
    return "\n".join(lines) + "\n"


def run(argv):
    from nfsac_jax.config import resolve, validate

    ap = argparse.ArgumentParser(prog="nfsac bench gpu")
    ap.add_argument("--env", default="hopper")
    ap.add_argument("--num-envs", type=int, default=128)
    ap.add_argument("--batch", type=int, default=512)
    ap.add_argument("--updates", type=int, default=64, help="gradient updates per iteration")
    ap.add_argument("--buffer", type=int, default=1_048_576)
    ap.add_argument("--iters", type=int, default=80, help="iterations per timed segment (80: the fast protocol)")
    ap.add_argument("--eval-episodes", type=int, default=10)
    ap.add_argument("--seeds", default="1,8,64")
    ap.add_argument("--nf-seeds", default="1,64")
    ap.add_argument("--flows", type=int, default=5)
    ap.add_argument("--env-counts", default="128,1024,4096")
    ap.add_argument("--precision", default="highest,default",
                    help="matmul precisions (default | high | highest): every row uses the first; each other one "
                         "adds a SAC row at the largest --seeds count, where the updates are bound by arithmetic")
    ap.add_argument("--brax-steps", type=int, default=0, help="0 skips Brax's trainer")
    ap.add_argument("--brax-evals", type=int, default=5)
    ap.add_argument("--eval-modes", default="overlap,end",
                    help="evaluation modes: every trainer row uses the first; each other one adds a 1-seed SAC row")
    ap.add_argument("--train-resets", default="fresh",
                    help="training restarts (fresh, segment: a start cached per env, redrawn once per segment): "
                         "every row uses the first; each other one adds a 1-seed SAC row")
    ap.add_argument("--optimizer-layouts", default="per_leaf",
                    help="Adam layouts (per_leaf, flat): every row uses the first; each other one adds a "
                         "1-seed SAC and SAC-NF pair")
    ap.add_argument("--rejax-seeds", default="1,64",
                    help="seed counts for rejax's SAC, each right after our SAC row at that count ('' skips; needs .[bench])")
    ap.add_argument("--rejax-env", default="", help="rejax's name of the task (default: brax/<--env>, MJX backend)")
    ap.add_argument("--parts-seeds", default="1,64", help="seed counts at which each part of one iteration is timed alone")
    ap.add_argument("--skip-parts", action="store_true")
    ap.add_argument("--out", default="runs/bench")
    args = ap.parse_args(argv)
    precisions = args.precision.split(",")

    eval_every = args.num_envs * args.iters
    base = resolve(None, env=args.env, policy="gaussian", flows=0, hidden=(256, 256), critic_hidden=(256, 256),
                   num_envs=args.num_envs, updates_per_iter=args.updates, batch_size=args.batch,
                   buffer_size=args.buffer, start_steps=0, eval_every=eval_every, steps=eval_every * 4,
                   eval_episodes=args.eval_episodes, alpha=0.05, matmul_precision=precisions[0],
                   eval_mode=args.eval_modes.split(",")[0], train_resets=args.train_resets.split(",")[0],
                   optimizer_layout=args.optimizer_layouts.split(",")[0])
    gauss, flows = counts("--seeds", args.seeds), counts("--nf-seeds", args.nf_seeds)
    peer = counts("--rejax-seeds", args.rejax_seeds)
    part_counts = [] if args.skip_parts else counts("--parts-seeds", args.parts_seeds)
    for mode in args.eval_modes.split(","):  # bad values fail here, before any compilation
        validate(dataclasses.replace(base, eval_mode=mode))
    for resets in args.train_resets.split(","):
        validate(dataclasses.replace(base, train_resets=resets))
    for layout in args.optimizer_layouts.split(","):
        validate(dataclasses.replace(base, optimizer_layout=layout))
    for precision in precisions:
        validate(dataclasses.replace(base, matmul_precision=precision))
    jax.config.update("jax_default_matmul_precision", precisions[0])  # the peers' rows run under the first
    os.makedirs(args.out, exist_ok=True)
    res = {"benchmark": "gpu", "date": datetime.date.today().isoformat(), "device": str(jax.devices()[0]),
           "jax": jax.__version__, "settings": vars(args), "ours": []}

    def save():
        # after every row, JSON and table both: a time limit leaves whatever was measured so far
        res["ratios"] = _ratios(res)
        with open(os.path.join(args.out, "gpu.json"), "w") as f:
            json.dump(res, f, indent=2)
        with open(os.path.join(args.out, "gpu.md"), "w") as f:
            f.write(_markdown(res))

    if args.env_counts:
        res["env_alone"] = env_rates(args.env, [int(c) for c in args.env_counts.split(",")])
        save()
    for s in part_counts:
        res.setdefault("parts", {})[str(s)] = parts(base, s, other_resets="," in args.train_resets)
        save()
    if args.brax_steps:  # early, so a time limit cuts our larger configurations rather than the peer
        try:
            res["brax"] = brax_sac(args.env, args)
        except Exception as err:  # the peer's own API drift must not lose our figures
            res["brax_error"] = f"{type(err).__name__}: {err}"[:500]
        save()
    nf = dataclasses.replace(base, policy="radial", flows=args.flows)
    # Grouped by seed count, the counts in the order given, so a time limit cuts the counts
    # given last, and every ratio that exists was measured side by side in this process.
    if peer:
        try:
            import rejax  # noqa: F401  (optional: the [bench] extra)
        except ImportError as err:
            res["rejax_error"] = f"not installed ({err}); pip install -e .[bench]"
            peer = []
    for s in dict.fromkeys(gauss + flows + peer):  # at each count: our SAC, rejax's SAC, our SAC-NF
        if s in gauss:
            res["ours"].append(ours(base, s))
            save()
        if s in peer:
            try:
                res.setdefault("rejax", []).append(rejax_sac(args.rejax_env or f"brax/{args.env}", args, s))
            except Exception as err:  # the peer's API drift must not lose our figures
                res["rejax_error"] = f"{type(err).__name__}: {err}"[:500]
            save()
        if s in flows:
            res["ours"].append(ours(nf, s))
            save()
    for mode in args.eval_modes.split(",")[1:]:  # the same 1-seed SAC, another evaluation mode
        res["ours"].append(ours(dataclasses.replace(base, eval_mode=mode), 1))
        save()
    for resets in args.train_resets.split(",")[1:]:  # the same 1-seed SAC, another kind of restart
        res["ours"].append(ours(dataclasses.replace(base, train_resets=resets), 1))
        save()
    for layout in args.optimizer_layouts.split(",")[1:]:  # the 1-seed pair, another Adam layout
        for cfg in (base, nf):
            res["ours"].append(ours(dataclasses.replace(cfg, optimizer_layout=layout), 1))
            save()
    for precision in precisions[1:]:  # SAC at the most seeds: there the updates are arithmetic-bound
        if gauss:
            res["ours"].append(ours(dataclasses.replace(base, matmul_precision=precision), max(gauss)))
            save()
    res["peak_gib"] = _peak_gib()
    save()
    return res
