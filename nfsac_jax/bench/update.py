"""`nfsac bench update`: the time of one SAC-NF update vs one Gaussian SAC update at the same trunk.

Both policies use the same state embedding (hidden sizes) and critics; SAC-NF adds N radial flows.
Updates run as a jitted lax.scan of `--updates` steps on batches from a filled replay, so dispatch
overhead is amortised; the first two calls are warm-up (compile, and a possible retrace).
"""
from __future__ import annotations

import argparse
import datetime
import statistics
import time

import jax
import jax.numpy as jnp

from nfsac_jax import replay as replay_lib
from nfsac_jax.config import resolve
from nfsac_jax.trainer import Program


class _Shape:
    """An environment stand-in with only sizes: the update never steps an environment."""

    def __init__(self, obs_size, act_size):
        self.observation_size, self.action_size, self.episode_length = obs_size, act_size, 1

    @property
    def unwrapped(self):
        return self


def _time_update(policy, flows, args, layout="per_leaf"):
    cfg = resolve(None, env="four_goals", policy=policy, flows=flows, hidden=tuple(args.hidden),
                  critic_hidden=tuple(args.critic_hidden), batch_size=args.batch, buffer_size=10_000,
                  base="conditional", critic=args.critic, optimizer_layout=layout)
    p = Program(cfg, env=_Shape(args.obs, args.act))
    key = jax.random.PRNGKey(0)
    params = {"policy": p.policy.init(key, p.obs_size), "q": p.critics.init_q(key, p.obs_size, p.act_size),
              "log_alpha": jnp.zeros(())}
    target = {"q": params["q"]}
    if cfg.critic == "v":
        params["v"] = p.critics.init_v(key, p.obs_size)
        target = {"v": params["v"]}
    opt = p.tx.init(params)
    k = jax.random.split(key, 5)
    rows = replay_lib.Transition(jax.random.normal(k[0], (10_000, p.obs_size)),
                                 jax.random.uniform(k[1], (10_000, p.act_size), minval=-1, maxval=1),
                                 jax.random.normal(k[2], (10_000,)), jax.random.normal(k[3], (10_000, p.obs_size)),
                                 jnp.zeros((10_000,)))
    buf = replay_lib.insert(replay_lib.init(10_000, p.obs_size, p.act_size), rows)

    @jax.jit
    def many(params, target, opt, key):
        def body(c, k):
            params, target, opt, n = c
            kb, ku = jax.random.split(k)
            out = p.update(params, target, opt, n, replay_lib.sample(buf, kb, cfg.batch_size), ku)
            return (out[0], out[1], out[2], n + 1), out[3]["q_loss"]
        return jax.lax.scan(body, (params, target, opt, jnp.zeros((), jnp.int32)), jax.random.split(key, args.updates))

    # kernels of one update as compiled (fusions in the entry computation): on a latency-bound
    # GPU their number, not their arithmetic, sets the time
    one = jax.jit(lambda pa, t, o, k: p.update(pa, t, o, jnp.zeros((), jnp.int32),
                                                replay_lib.sample(buf, k, cfg.batch_size), k))
    hlo = one.lower(params, target, opt, key).compile().as_text()
    fusions = hlo[hlo.index("ENTRY"):].count(" fusion(")
    t0 = time.perf_counter()
    jax.block_until_ready(many(params, target, opt, key))
    compile_s = time.perf_counter() - t0
    jax.block_until_ready(many(params, target, opt, key))
    times = []
    for r in range(args.repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(many(params, target, opt, jax.random.PRNGKey(r)))
        times.append((time.perf_counter() - t0) / args.updates)
    n_policy = sum(x.size for x in jax.tree_util.tree_leaves(params["policy"]))
    return {"policy": policy, "flows": flows, "optimizer_layout": layout, "fusions_per_update": fusions,
            "us_per_update": 1e6 * statistics.median(times),
            "us_per_update_min": 1e6 * min(times), "compile_s": compile_s, "policy_params": n_policy}


def run(argv):
    ap = argparse.ArgumentParser(prog="nfsac bench update")
    ap.add_argument("--obs", type=int, default=11, help="observation size (default: hopper's 11)")
    ap.add_argument("--act", type=int, default=3, help="action size (default: hopper's 3)")
    ap.add_argument("--hidden", type=int, nargs="+", default=[256], help="policy trunk, same for both")
    ap.add_argument("--critic-hidden", type=int, nargs="+", default=[256, 256])
    ap.add_argument("--critic", default="q")
    ap.add_argument("--flows", type=int, default=5)
    ap.add_argument("--batch", type=int, default=256)
    ap.add_argument("--updates", type=int, default=200)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--optimizer-layouts", default="per_leaf",
                    help="per_leaf, flat: the first gives the main pair; each other one adds a pair")
    args = ap.parse_args(argv)
    from nfsac_jax.config import validate

    layouts = args.optimizer_layouts.split(",")
    for layout in layouts:  # bad values fail before any compilation
        validate(resolve(None, env="four_goals", optimizer_layout=layout))
    # Interleave every measurement so drift on a shared machine hits all alike; best of two kept.
    runs = {}
    for _ in range(2):
        for layout in layouts:
            for policy, flows in (("gaussian", 0), ("radial", args.flows)):
                runs.setdefault((policy, layout), []).append(_time_update(policy, flows, args, layout))
    best = {k: min(v, key=lambda r: r["us_per_update"]) for k, v in runs.items()}
    gauss, radial = best[("gaussian", layouts[0])], best[("radial", layouts[0])]
    others = {}
    for layout in layouts[1:]:
        og, on = best[("gaussian", layout)], best[("radial", layout)]
        others[layout] = {"gaussian": og, "sac_nf": on, "ratio_nf_to_gaussian": on["us_per_update"] / og["us_per_update"],
                          f"gaussian_time_over_{layouts[0]}": og["us_per_update"] / gauss["us_per_update"],
                          f"sac_nf_time_over_{layouts[0]}": on["us_per_update"] / radial["us_per_update"]}
    return {
        "benchmark": "update",
        "date": datetime.date.today().isoformat(),
        "device": str(jax.devices()[0]),
        "jax": jax.__version__,
        "settings": vars(args),
        "gaussian": gauss,
        "sac_nf": radial,
        "ratio_nf_to_gaussian": radial["us_per_update"] / gauss["us_per_update"],
        "other_layouts": others,
    }
