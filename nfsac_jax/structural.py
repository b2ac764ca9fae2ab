"""Structural sweeps: one program per setting of the structural fields, run one after another.

Structural fields (sweep.STRUCTURAL: policy, flows, sizes, num_envs, batch, ...) change the compiled
program, so they cannot be traced like the continuous ones. `nfsac train --sweep flows=1,4 --sweep
alpha=0.05,0.1 --out runs/x` runs, for every structural setting in grid order (the last field
varying fastest), a normal run (`runner.run`) whose config is the plain run's with those values; each
of them trains the continuous grid x seeds in one program as usual.

Layout of `--out` (runs/x):
    sweep.json      the plan, written first: the structural grid, the shared config, the settings
                    in order with their folders (a resume checks it)
    flows=1/        a normal run folder per setting, named by its values (FIELD=VALUE joined by ',';
    flows=4/        layer widths joined by x: hidden=64x64), so resume, tables, curves, load work on it
    summary.json    written when every setting has finished: each run's summary under "runs", and
                    every (structural x continuous) setting flat under "settings" (hparams holds
                    both kinds of values), so `nfsac table` lists each in its cell

`--resume` goes through the settings again: a finished run (summary.json at the requested steps) is
skipped, one with a checkpoint resumes from it, one never checkpointed (stopped during its first
segment) starts again, one not started starts.
"""
from __future__ import annotations

import dataclasses
import itertools
import json
import os
import shutil
import sys
from dataclasses import dataclass
from typing import Optional

from nfsac_jax import sweep as sweep_lib
from nfsac_jax.config import Config, ConfigError, config_difference, validate

PLAN = "sweep.json"


@dataclass
class Result:
    config: Config        # the shared config (the continuous sweep included, the structural grid not)
    grid: tuple           # ((field, values), ...)
    runs: list            # runner.Result per setting trained by this call; None for one skipped as finished
    summary: dict
    out: Optional[str]


# ---------------------------------------------------------------- the grid
def normalise(grid) -> tuple:
    """A dict {field: values} or pairs -> ((field, tuple of values), ...); sizes become tuples."""
    items = grid.items() if isinstance(grid, dict) else grid
    out = []
    for name, values in items:
        kind = sweep_lib.STRUCTURAL.get(name)
        if kind is None:
            raise ConfigError("sweep", f"{name!r} is not a structural field; allowed: {', '.join(sweep_lib.STRUCTURAL)}")
        if kind == "sizes" and isinstance(values, (list, tuple)) and any(isinstance(v, int) for v in values):
            raise ConfigError("sweep", f"{name}: give each value as its layer widths, e.g. [[64, 64], [256]] or "
                              f"['64x64', '256'], got {list(values)!r}")
        if isinstance(values, (str, int)):
            values = (values,)
        vals = []
        for v in values:
            if kind == "sizes":
                if isinstance(v, str):
                    (v,) = sweep_lib.parse([f"{name}={v}"])[0][1]
                v = tuple(v) if isinstance(v, (list, tuple)) else v
            vals.append(v)
        out.append((name, tuple(vals)))
    return tuple(out)


def setting_config(cfg: Config, point: dict) -> Config:
    """The plain run's config of one structural setting (gaussian has no flows, as in resolve)."""
    new = dataclasses.replace(cfg, **point)
    if new.policy == "gaussian" and new.flows != 0:
        new = dataclasses.replace(new, flows=0)
    return new


def _resolved(cfg: Config, grid) -> dict:
    return {name: getattr(cfg, name) for name, _ in grid}


def folder_name(point: dict) -> str:
    """'flows=4', 'policy=iaf,hidden=64x64'."""
    return ",".join(f"{k}={sweep_lib.fmt(v)}" for k, v in point.items())


def check(cfg: Config, grid) -> list[tuple[dict, Config]]:
    """Validate every structural value and every setting (its continuous sweep included) before
    anything compiles; [(setting, its config)] in grid order, settings that resolve to the same
    run (policy gaussian with several flow counts) once. ConfigError names the field and what is
    allowed."""
    grid = normalise(grid)
    if not grid:
        raise ConfigError("sweep", "no structural field to sweep")
    for name, values in grid:
        kind = sweep_lib.STRUCTURAL[name]
        if not values:
            raise ConfigError("sweep", f"{name}: needs at least one value")
        if len(set(values)) != len(values):
            raise ConfigError("sweep", f"{name}: a value appears twice in {[sweep_lib.fmt(v) for v in values]}")
        for v in values:
            ok = {"str": lambda x: isinstance(x, str),
                  "int": lambda x: isinstance(x, int) and not isinstance(x, bool),
                  "sizes": lambda x: isinstance(x, tuple) and all(isinstance(w, int) for w in x)}[kind](v)
            if not ok:
                raise ConfigError("sweep", f"{name}: expected {'layer widths' if kind == 'sizes' else kind} values, got {v!r}")
    swept = {name for name, _ in grid}
    if "flows" in swept and "policy" not in swept and cfg.policy == "gaussian":
        raise ConfigError("sweep flows", "policy gaussian has no flow layers, so every value gives the same run; "
                          "set a flow policy (--policy radial|planar|iaf) or sweep policy too")
    # the shared config, but for the swept fields (their values are judged below)
    try:
        validate(cfg)
    except ConfigError as err:
        if err.field not in swept:
            raise
    # each value alone on the shared config: the error names the value itself
    for name, values in grid:
        for v in values:
            probe = setting_config(cfg, {name: v})
            try:
                validate(probe)
            except ConfigError as err:
                if err.field in swept - {name} or err.field.startswith("sweep"):
                    continue  # may depend on another swept field: judged per setting below
                raise ConfigError(f"sweep {err.field}", f"{str(err)[len(err.field) + 2:]} "
                                  f"(sweep value {name}={sweep_lib.fmt(v)})") from None
    out, seen = [], set()
    for combo in itertools.product(*(values for _, values in grid)):
        point = dict(zip((name for name, _ in grid), combo))
        scfg = setting_config(cfg, point)
        try:
            validate(scfg)
        except ConfigError as err:
            raise ConfigError(err.field if err.field.startswith("sweep") else f"sweep {err.field}",
                              f"{str(err)[len(err.field) + 2:]} (setting {sweep_lib.label(point)})") from None
        resolved = _resolved(scfg, grid)
        key = json.dumps({k: list(v) if isinstance(v, tuple) else v for k, v in resolved.items()}, sort_keys=True)
        if key in seen:
            continue
        seen.add(key)
        out.append((resolved, scfg))
    return out


def _json_grid(grid) -> dict:
    return {name: [list(v) if isinstance(v, tuple) else v for v in values] for name, values in grid}


# ---------------------------------------------------------------- folders
def is_sweep(folder) -> bool:
    """Whether `folder` is the top folder of a structural sweep (has sweep.json)."""
    return os.path.isfile(os.path.join(os.fspath(folder), PLAN))


def read_plan(folder) -> dict:
    with open(os.path.join(os.fspath(folder), PLAN)) as f:
        return json.load(f)


def run_folders(folder) -> list[str]:
    """The run folders of a structural sweep, in grid order (also those not started yet)."""
    return [os.path.join(os.fspath(folder), r["folder"]) for r in read_plan(folder)["runs"]]


def expand(folders) -> list[str]:
    """Run folders: a structural sweep's top folder becomes its started runs (those with a
    config.json); any other folder is kept as it is."""
    out = []
    for folder in folders:
        if is_sweep(folder):
            out += [f for f in run_folders(folder) if os.path.isfile(os.path.join(f, "config.json"))]
        else:
            out.append(folder)
    return out


def hint(folder) -> str:
    """' (a structural sweep: ...)' for the top folder of one, else ''."""
    if not is_sweep(folder):
        return ""
    names = [r["folder"] for r in read_plan(folder)["runs"]]
    return f" (it is a structural sweep; use one of its run folders: {', '.join(names)})"


# ---------------------------------------------------------------- summaries
def combine(entries, cfg_seeds: int, structural: list, swept: list) -> dict:
    """The top summary from [(setting, folder name, run summary)]: "runs" as given, and "settings"
    flat, one per (structural x continuous) setting with both kinds of values under hparams,
    its run folder and its setting number in that run (for nfsac_jax.load)."""
    runs, flat = [], []
    for point, name, s in entries:
        runs.append({"setting": _jsonable(point), "folder": name, "summary": s})
        inner = s.get("settings") or [dict(s, hparams={})]
        for i, p in enumerate(inner):
            keep = {k: v for k, v in p.items() if k not in ("hparams", "wall_s", "policy_params")}
            flat.append({"hparams": {**_jsonable(point), **p["hparams"]}, "folder": name, "setting": i, **keep})
    return {"structural": structural, "swept": swept, "seeds": cfg_seeds, "runs": runs, "settings": flat,
            "env_steps": max((s.get("env_steps", 0) for _, _, s in entries), default=0),
            "wall_s": sum(float(s.get("wall_s", 0.0)) for _, _, s in entries)}


def _jsonable(point: dict) -> dict:
    return {k: list(v) if isinstance(v, tuple) else v for k, v in point.items()}


def summary_of(folder) -> dict:
    """The top summary of a structural sweep, finished or not: summary.json when every run has
    finished; otherwise built from the runs that have metrics (an unfinished run read from its
    metrics.csv, as tables do), with "finished": False, its env_steps and evaluated_steps the
    least over the runs started, and "runs_started" / "runs_planned"."""
    from nfsac_jax.tables import _summary_of

    path = os.path.join(os.fspath(folder), "summary.json")
    if os.path.exists(path):
        with open(path) as f:
            return dict(json.load(f), finished=True)
    plan = read_plan(folder)
    entries, steps, evaluated = [], [], []
    for r in plan["runs"]:
        sub = os.path.join(os.fspath(folder), r["folder"])
        if not all(os.path.isfile(os.path.join(sub, n)) for n in ("config.json", "metrics.csv")):
            continue
        s = _summary_of(sub)
        entries.append((r["setting"], r["folder"], s))
        steps.append(int(s.get("env_steps") or 0))
        evaluated.append(int(s.get("evaluated_steps", s.get("env_steps")) or 0))
    cfg = plan["config"]
    out = combine(entries, cfg["seeds"], list(plan["structural"]), list(cfg.get("sweep") or {}))
    return dict(out, finished=False, env_steps=min(steps, default=0), evaluated_steps=min(evaluated, default=0),
                runs_started=len(entries), runs_planned=len(plan["runs"]))


# ---------------------------------------------------------------- the driver
def _prepare(cfg: Config, grid, settings, resume: bool, overwrite: bool) -> list[tuple[str, bool]]:
    """Check the top folder and every run's before anything compiles; per setting, what to do:
    ("skip" | "resume" | "fresh", overwrite that run's folder)."""
    from nfsac_jax import checkpoint as ckpt
    from nfsac_jax import runner

    out = cfg.out
    if out is None:
        if resume:
            raise ConfigError("resume", "needs --out (the structural sweep's folder to continue)")
        return [("fresh", False)] * len(settings)
    runner._check_writable(out)
    if os.path.exists(out) and not os.path.isdir(out):
        raise ConfigError("out", f"{out!r} exists and is not a folder")
    exists = os.path.isdir(out) and bool(os.listdir(out))
    if not resume:
        if exists and not overwrite:
            raise ConfigError("out", f"{out!r} exists and is not empty; pass --resume to continue it or "
                              f"--overwrite to replace it")
        return [("fresh", False)] * len(settings)
    if not exists:
        raise ConfigError("resume", f"no structural sweep to resume in {out!r} (missing or empty)")
    if not is_sweep(out):
        raise ConfigError("resume", f"{out!r} has no {PLAN}: not a structural sweep (resume a plain run without "
                          f"structural --sweep values)")
    plan = read_plan(out)
    if plan.get("structural") != _json_grid(grid):
        raise ConfigError("resume", f"sweep: the folder's structural grid is {plan.get('structural')}, "
                          f"this run's {_json_grid(grid)}")
    diff = config_difference(plan["config"], cfg)
    if diff:
        raise ConfigError("resume", f"config differs from the sweep's: {diff}")
    todo = []
    for (point, scfg) in settings:
        sub = scfg.out
        done = os.path.join(sub, "summary.json")
        if ckpt.latest_step(os.path.join(sub, "checkpoints")) is None:
            todo.append(("fresh", os.path.isdir(sub)))  # never checkpointed: starts again
            continue
        runner.prepare_out(scfg, resume=True, overwrite=False)  # the checkpoint's config must match
        if os.path.isfile(done):
            with open(done) as f:
                if int(json.load(f).get("env_steps", -1)) >= scfg.steps:
                    todo.append(("skip", False))
                    continue
        todo.append(("resume", False))
    return todo


def run(cfg: Config, grid, resume: bool = False, overwrite: bool = False, progress: bool = True, stream=None,
        tensorboard: bool = False) -> Result:
    """Train every structural setting of `grid` ({field: values} or pairs), one program each, one
    after another; `cfg` is the shared config (its continuous sweep runs inside each program)."""
    from nfsac_jax import runner, sharding
    from nfsac_jax.trainer import Program

    grid = normalise(grid)
    settings = check(cfg, grid)
    names = [folder_name(point) for point, _ in settings]
    if cfg.out is not None:
        settings = [(p, dataclasses.replace(s, out=os.path.join(cfg.out, n))) for (p, s), n in zip(settings, names)]
    else:
        settings = [(p, s) for p, s in settings]
    for _, scfg in settings:  # agents per device and memory, per setting, still before compiling
        n = sharding.resolve_devices(scfg.devices, sweep_lib.num_agents(scfg))
        program = Program(scfg)
        runner.check_memory(scfg, program.obs_size, program.act_size, n)
    todo = _prepare(cfg, grid, settings, resume, overwrite)

    primary = sharding.is_primary()
    if cfg.out is not None:
        sharding.barrier("structural-checked")  # every process checked before any writes
        if primary:
            if overwrite and not resume and os.path.isdir(cfg.out):
                shutil.rmtree(cfg.out)
            os.makedirs(cfg.out, exist_ok=True)
            plan = {"structural": _json_grid(grid), "config": cfg.to_dict(),
                    "runs": [{"setting": _jsonable(p), "folder": n} for (p, _), n in zip(settings, names)]}
            runner.atomic_write(os.path.join(cfg.out, PLAN), json.dumps(plan, indent=2))
        sharding.barrier("structural-planned")
    stream = stream or sys.stdout
    results, entries = [], []
    for i, ((point, scfg), name, (what, fresh_over)) in enumerate(zip(settings, names, todo)):
        head = f"[{i + 1}/{len(settings)}] {sweep_lib.label(point)}"
        if what == "skip":
            if progress and primary:
                print(f"{head}: finished, skipped ({scfg.out})", file=stream, flush=True)
            with open(os.path.join(scfg.out, "summary.json")) as f:
                entries.append((point, name, json.load(f)))
            results.append(None)
            continue
        if progress and primary:
            print(f"{head}: {'resumed' if what == 'resume' else 'training'}"
                  + (f" -> {scfg.out}" if scfg.out else ""), file=stream, flush=True)
        res = runner.run(scfg, resume=what == "resume", overwrite=fresh_over, progress=progress, stream=stream,
                         tensorboard=tensorboard)
        results.append(res)
        entries.append((point, name, res.summary))
    summary = combine(entries, cfg.seeds, [n for n, _ in grid], [n for n, _ in cfg.sweep])
    if cfg.out is not None and primary:
        runner.atomic_write(os.path.join(cfg.out, "summary.json"), json.dumps(summary, indent=2))
    return Result(cfg, grid, results, summary, cfg.out)

