"""One run folder from finished runs of the same training that hold different seeds.

A cell of 5 seeds need not train in one call: `nfsac train ... --seeds 2 --first-seed 0`, `--seeds 2
--first-seed 2` and `--seeds 1 --first-seed 4` train seeds 0-1, 2-3 and 4 of the 5-seed run (seed i
of a run is keyed by first_seed + i: trainer.seed_keys), e.g. in three device sessions when the
5-seed run would not fit in one. `merge(out, parts)` writes what the 5-seed run writes:

- config.json: the parts' config with seeds = the total and first_seed = 0 (the parts may differ
  only in seeds, first_seed and config.SAME_TRAINING_IGNORES);
- metrics.csv: every part's rows, seed renumbered first_seed + seed, in the 5-seed run's order (a
  run writes each segment's rows seed by seed: row k of every seed, then row k + 1);
- policy.msgpack: the parts' policies stacked along the seed axis;
- summary.json: recomputed from the rows (tables.summary_from_metrics: the runner's summarize; a toy
  task's per-seed measures from the merged policy), wall_s the parts' sum, and "merged_from" naming the parts.

The merged folder has no checkpoint: it is not resumed (resume a part, then merge again). Bad input
(a part not finished, other settings, seeds repeated or missing, an `out` that is not empty) raises
ConfigError naming the field, before anything is written.
"""
from __future__ import annotations

import csv
import json
import os

import numpy as np

from nfsac_jax.config import SAME_TRAINING_IGNORES, ConfigError, config_difference

# fields the parts may differ in beyond the run's name and where it ran
PART_FIELDS = ("seeds", "first_seed")


def _part(folder: str):
    from nfsac_jax.runner import run_config

    if not isinstance(folder, (str, os.PathLike)) or not os.path.isdir(folder):
        raise ConfigError("parts", f"{folder!r} is not a folder")
    for name in ("config.json", "metrics.csv", "summary.json", "policy.msgpack"):
        if not os.path.isfile(os.path.join(folder, name)):
            raise ConfigError("parts", f"{os.fspath(folder)!r} is not a finished run folder (no {name})")
    try:
        cfg = run_config(folder)
    except ValueError as err:
        with open(os.path.join(folder, "config.json")) as f:
            try:
                brax = json.load(f).get("trainer") == "brax"
            except (ValueError, AttributeError):  # not JSON, not an object: run_config's message says so
                brax = False
        if brax:
            raise ConfigError("parts", f"{os.fspath(folder)!r} is a Brax SAC run: merge those with "
                              "nfsac brax-sac --merge") from None
        raise ConfigError("parts", str(err)) from None
    if cfg.sweep:
        raise ConfigError("parts", f"{os.fspath(folder)!r} is a sweep run; only plain runs merge")
    try:
        with open(os.path.join(folder, "summary.json")) as f:
            summary = json.load(f)
    except ValueError:
        summary = None
    if not isinstance(summary, dict):
        raise ConfigError("parts", f"{os.fspath(folder)!r} has a summary.json that is not a JSON object")
    return cfg, summary


def plan(parts) -> list:
    """[(folder, Config, summary)] of the parts in seed order; ConfigError unless they are one
    run's seeds 0..N-1, each once, trained alike."""
    if isinstance(parts, (str, os.PathLike)) or not parts:
        raise ConfigError("parts", f"expected a list of run folders (at least one), got {parts!r}")
    loaded = [(os.fspath(p),) + _part(p) for p in parts]
    first = loaded[0]
    for folder, cfg, _ in loaded[1:]:
        diff = config_difference(first[1].to_dict(), cfg, ignore=SAME_TRAINING_IGNORES + PART_FIELDS,
                                 labels=(repr(first[0]), repr(folder)))
        if diff:
            raise ConfigError("parts", f"another training in each part ({diff})")
    seeds = sorted(c.first_seed + i for _, c, _ in loaded for i in range(c.seeds))
    n = len(seeds)
    if seeds != list(range(n)):
        repeated = sorted({s for s in seeds if seeds.count(s) > 1})
        missing = sorted(set(range(max(seeds) + 1)) - set(seeds))
        raise ConfigError("parts", f"the parts' seeds (first_seed .. first_seed + seeds - 1) must be 0..N-1, "
                          f"each once; repeated: {repeated}, missing: {missing}")
    return sorted(loaded, key=lambda x: x[1].first_seed)


def merge(out: str, parts) -> dict:
    """Merge the finished run folders `parts` into the new run folder `out`; returns its summary."""
    import jax
    from flax import serialization

    from nfsac_jax import toy_metrics
    from nfsac_jax.runner import atomic_write, csv_text, load_all
    from nfsac_jax.tables import summary_from_metrics

    ordered = plan(parts)
    if not isinstance(out, (str, os.PathLike)) or not os.fspath(out):
        raise ConfigError("out", f"expected a folder path, got {out!r}")
    if os.path.exists(out) and (not os.path.isdir(out) or os.listdir(out)):
        raise ConfigError("out", f"{os.fspath(out)!r} exists and is not an empty folder (nothing was written)")
    n = sum(c.seeds for _, c, _ in ordered)
    per_seed = {}  # global seed -> its rows (the CSV's strings, kept as written), in the part's order
    for folder, cfg, _ in ordered:
        with open(os.path.join(folder, "metrics.csv")) as f:
            for r in csv.DictReader(f):
                if not r.get("seed", "").isdigit() or int(r["seed"]) >= cfg.seeds:
                    raise ConfigError("parts", f"{folder!r}: a metrics.csv row with seed {r.get('seed')!r} "
                                      f"(the run has {cfg.seeds} seeds)")
                seed = cfg.first_seed + int(r["seed"])
                per_seed.setdefault(seed, []).append(dict(r, seed=str(seed)))
    lengths = {len(r) for r in per_seed.values()}
    if sorted(per_seed) != list(range(n)) or len(lengths) != 1:
        raise ConfigError("parts", f"the parts' metrics.csv must hold as many rows for every seed 0..{n - 1}; "
                          f"rows per seed: {sorted(lengths)} (a part stopped early?)")
    rows = [per_seed[s][k] for k in range(lengths.pop()) for s in range(n)]

    policies = []
    for folder, _, _ in ordered:
        with open(os.path.join(folder, "policy.msgpack"), "rb") as f:
            policies.append(serialization.msgpack_restore(f.read()))
    shapes = [jax.tree_util.tree_structure(p) for p in policies]
    if any(s != shapes[0] for s in shapes):
        raise ConfigError("parts", "the parts' policy.msgpack have other parameter layouts")
    policy = jax.tree_util.tree_map(lambda *xs: np.concatenate(xs, axis=0), *policies)

    cfg = ordered[0][1]
    os.makedirs(out, exist_ok=True)
    atomic_write(os.path.join(out, "config.json"),
                 json.dumps(dict(cfg.to_dict(), seeds=n, first_seed=0, out=os.fspath(out)), indent=2))
    atomic_write(os.path.join(out, "metrics.csv"), csv_text(rows))
    atomic_write(os.path.join(out, "policy.msgpack"), serialization.msgpack_serialize(policy))
    # what the run writes as summary.json, from the rows just written (tables.summary_from_metrics)
    summary, _ = summary_from_metrics(out, wall_s=float(sum(s.get("wall_s", 0.0) for _, _, s in ordered)))
    summary["policy_params"] = ordered[0][2].get("policy_params")
    summary["merged_from"] = [{"folder": f, "first_seed": c.first_seed, "seeds": c.seeds} for f, c, _ in ordered]
    if cfg.env in toy_metrics.TASKS:  # per-seed measures of the sampled policy, as the runner adds them
        program, params = load_all(out)
        summary.update(toy_metrics.summary_fields(program, params, cfg.env))
    atomic_write(os.path.join(out, "summary.json"), json.dumps(summary, indent=2))
    return summary
