"""Hyperparameter sweeps in one program: the grid of `Config.sweep` x seeds, vmapped as one agent axis.

`Config.sweep` is a tuple of (field, values) pairs, e.g. (("alpha", (0.02, 0.05)), ("lr_phi", (1e-4,))):
the grid is their product, the last field varying fastest. Agent `a` of a run is setting
`a // seeds`, seed `a % seeds`; every setting uses the seed keys of a plain run (`seed_keys`), so
each point of a sweep is the plain run with that point's values. The swept values enter the
compiled program as traced inputs (`trainer.HParams`), so the whole grid is one compile.

Only continuous hyperparameters can be swept in one program (SWEEPABLE); `lr` sets every group's
rate that the config leaves unset (None), as `--lr` does. Structural fields (STRUCTURAL: they change
the program's shapes or code) are swept by nfsac_jax/structural.py, one program per setting; `parse`
reads both kinds and `split` separates them.
"""
from __future__ import annotations

import dataclasses
import itertools
import math

import jax
import numpy as np

from nfsac_jax.config import Config, ConfigError

SWEEPABLE = ("alpha", "lr", "lr_q", "lr_v", "lr_theta", "lr_phi", "lr_alpha", "tau", "gamma", "reward_scale",
             "flow_weight_decay", "target_entropy")
# structural field -> how a value is written on the command line: "str", "int" or "sizes" (layer
# widths joined by x, e.g. 64x64; a comma separates values, so it cannot separate widths)
STRUCTURAL = {"algo": "str", "policy": "str", "base": "str", "critic": "str", "flows": "int", "hidden": "sizes",
              "critic_hidden": "sizes", "num_envs": "int", "updates_per_iter": "int", "batch_size": "int",
              "buffer_size": "int"}


def _allowed_fields() -> str:
    return (f"in one program: {', '.join(SWEEPABLE)}; one program per value: {', '.join(STRUCTURAL)}")


def _parse_value(name: str, text: str, spec: str):
    text = text.strip()
    kind = STRUCTURAL.get(name, "float")
    try:
        if kind == "float":
            return float(text)
        if kind == "int":
            return int(text)
        if kind == "sizes":
            if not text:
                return ()
            return tuple(int(w) for w in text.split("x"))
    except ValueError:
        what = {"float": "a number", "int": "an integer",
                "sizes": "layer widths joined by x (e.g. 64x64)"}[kind]
        raise ConfigError("sweep", f"{name}: {text!r} is not {what} (in {spec!r})") from None
    if not text:
        raise ConfigError("sweep", f"{name}: an empty value (in {spec!r})")
    return text


def parse(specs) -> tuple:
    """['alpha=0.02,0.05', 'hidden=64x64,256'] -> (('alpha', (0.02, 0.05)), ('hidden', ((64, 64), (256,)))).
    Continuous values are floats, structural ones of their field's kind (STRUCTURAL). Raises
    ConfigError('sweep', ...) naming the spec and what is allowed."""
    out, seen = [], set()
    for spec in specs or ():
        name, sep, values = str(spec).partition("=")
        name = name.strip().replace("-", "_")
        if not sep or not name or not values.strip():
            raise ConfigError("sweep", f"expected FIELD=V1,V2,... (e.g. alpha=0.02,0.05), got {spec!r}")
        if name not in SWEEPABLE and name not in STRUCTURAL:
            raise ConfigError("sweep", f"cannot sweep {name!r}; allowed: {_allowed_fields()}")
        parsed = [_parse_value(name, text, spec) for text in values.split(",")]
        if name in seen:
            raise ConfigError("sweep", f"{name} is swept twice; give its values once, comma separated")
        seen.add(name)
        out.append((name, tuple(parsed)))
    return tuple(out)


def split(pairs) -> tuple[tuple, tuple]:
    """(continuous pairs, structural pairs) of `parse` or `normalise` output, each in the given order."""
    pairs = tuple(pairs)
    return (tuple(p for p in pairs if p[0] not in STRUCTURAL), tuple(p for p in pairs if p[0] in STRUCTURAL))


def normalise(sweep) -> tuple:
    """A dict {field: values} or pairs -> the Config form (pairs of (field, tuple of floats))."""
    if sweep is None:
        return ()
    items = sweep.items() if isinstance(sweep, dict) else sweep
    out = []
    for item in items:
        if not isinstance(item, (list, tuple)) or len(item) != 2:
            raise ConfigError("sweep", f"expected (field, values) pairs or a dict, got {item!r}")
        name, values = item
        values = (values,) if isinstance(values, (int, float)) else values
        out.append((str(name), tuple(values)))
    return tuple(out)


def check(cfg: Config) -> None:
    """Every swept field is sweepable and every value valid (the same checks as a plain run with
    that value); the error names the field and what is allowed. Compiles nothing."""
    from nfsac_jax.config import validate

    for name, values in cfg.sweep:
        if name in STRUCTURAL:
            raise ConfigError("sweep", f"cannot sweep {name!r} in one program (a structural field: one run per value, "
                              f"by `nfsac train --sweep` or nfsac_jax.train(sweep=...)); allowed in one program: "
                              f"{', '.join(SWEEPABLE)}")
        if name not in SWEEPABLE:
            raise ConfigError("sweep", f"cannot sweep {name!r}; allowed: {_allowed_fields()}")
        if not values:
            raise ConfigError("sweep", f"{name}: needs at least one value")
        for v in values:
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise ConfigError("sweep", f"{name}: values must be numbers, got {v!r}")
        if len(set(values)) != len(values):
            raise ConfigError("sweep", f"{name}: a value appears twice in {list(values)}")
        for v in values:
            try:
                validate(dataclasses.replace(cfg, sweep=(), **{name: float(v)}))
            except ConfigError as err:
                message = str(err)[len(err.field) + 2:]
                raise ConfigError(f"sweep {err.field}", f"{message} (sweep value {name}={v!r})") from None


def points(cfg: Config) -> list[dict]:
    """The grid settings in agent order: [{field: value}, ...]; [{}] without a sweep."""
    names = [name for name, _ in cfg.sweep]
    return [dict(zip(names, combo)) for combo in itertools.product(*(values for _, values in cfg.sweep))]


def point_config(cfg: Config, point: dict) -> Config:
    """The plain run's config of one setting."""
    return dataclasses.replace(cfg, sweep=(), **{k: float(v) for k, v in point.items()})


def num_settings(cfg: Config) -> int:
    return math.prod(len(values) for _, values in cfg.sweep)


def num_agents(cfg: Config) -> int:
    return cfg.seeds * num_settings(cfg)


def agent_keys(cfg: Config):
    """[agents, 2]: the plain run's seed keys, repeated for every setting."""
    from nfsac_jax.trainer import seed_keys

    keys = np.asarray(seed_keys(cfg))
    return np.tile(keys, (num_settings(cfg), 1))


def agent_hparams(program, cfg: Config | None = None):
    """trainer.HParams with a leading agent axis: each setting's values, repeated for its seeds."""
    cfg = program.cfg if cfg is None else cfg
    per_setting = [program.hparams(point_config(cfg, p)) for p in points(cfg)]
    return jax.tree_util.tree_map(lambda *xs: np.repeat(np.stack(xs), cfg.seeds, axis=0), *per_setting)


def column(name: str) -> str:
    """The metrics.csv column of a swept field: sweep_FIELD (a plain `alpha` column already holds
    the temperature the agent used, learned with autotune)."""
    return f"sweep_{name}"


def columns(cfg: Config) -> tuple:
    """The swept fields' metrics.csv columns, before `seed`."""
    return tuple(column(name) for name, _ in cfg.sweep)


def row_point(point: dict) -> dict:
    """A setting's values as metrics-row cells."""
    return {column(k): v for k, v in point.items()}


def fmt(value) -> str:
    """A swept value as written on the command line: 0.02, 4, radial, 64x64."""
    if isinstance(value, (list, tuple)):
        return "x".join(str(int(w)) for w in value)
    if isinstance(value, float):
        return f"{value:g}"
    return str(value)


def label(point: dict) -> str:
    """'alpha=0.02, lr_phi=0.0001' ('' for a plain run)."""
    return ", ".join(f"{k}={fmt(v)}" for k, v in point.items())


def setting_of_row(row: dict, cfg: Config) -> tuple:
    """The setting a metrics row belongs to: the values of its swept columns, as floats."""
    return tuple(float(row[c]) for c in columns(cfg))
