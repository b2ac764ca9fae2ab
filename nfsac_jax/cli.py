"""`nfsac` command line (also `python -m nfsac_jax`).

    nfsac train  [--preset NAME] [--env NAME] [flags...]   train (flags override the preset)
    nfsac figure four_goals|pitfall|curves|kl RUN_DIR...   the paper's figures from run folders
    nfsac table  mujoco|sparse|pybullet|ablation|shape|toy [ROOT]  the paper's tables (toy: per-seed measures)
    nfsac analyse RUN_DIR                                 policy-shape analysis (gap statistic, moments, KL)
    nfsac brax-sac --task T --seeds N --out DIR           Brax's SAC on our task, as our run folder
    nfsac merge --out DIR PART...                         one run folder from runs of other seeds (--first-seed)
    nfsac render RUN_DIR [--seed N] [--out FILE.gif|.mp4]  a video of the run's policy
    nfsac tensorboard RUN_DIR...                          TensorBoard event files from metrics.csv
    nfsac bench  flows|update|gpu|sweep|host              benchmarks, JSON on stdout

Exit codes: 0 success; 2 bad input (one line on stderr naming the field, before any compile);
3 a non-finite loss/parameter/return stopped the run (the last good checkpoint is kept).
"""
from __future__ import annotations

import argparse
import sys

EXIT_BAD_INPUT = 2
EXIT_NONFINITE = 3

# flag -> (config field, type, help)
_TRAIN_FLAGS = [
    ("--env", "env", str, "task name"),
    ("--algo", "algo", str, "sac | td3"),
    ("--policy", "policy", str, "gaussian | radial | planar | iaf"),
    ("--flows", "flows", int, "number of flow layers"),
    ("--base", "base", str, "conditional | average"),
    ("--hidden", "hidden", str, "policy hidden sizes, comma separated (e.g. 256 or 256,256)"),
    ("--critic-hidden", "critic_hidden", str, "Q/V hidden sizes, comma separated"),
    ("--critic", "critic", str, "q (twin Q + target Q) | v (V + target V, Algorithm 1)"),
    ("--seeds", "seeds", int, "number of seeds, vmapped in one program"),
    ("--seed", "seed", int, "base random seed"),
    ("--first-seed", "first_seed", int, "train seeds first_seed.. of a larger run (parts for nfsac merge)"),
    ("--steps", "steps", int, "environment steps per seed"),
    ("--num-envs", "num_envs", int, "environments per seed stepped each iteration"),
    ("--updates-per-iter", "updates_per_iter", int, "gradient updates per iteration"),
    ("--batch-size", "batch_size", int, "minibatch size"),
    ("--buffer-size", "buffer_size", int, "replay capacity per seed"),
    ("--start-steps", "start_steps", int, "uniform random actions for the first N steps"),
    ("--episode-length", "episode_length", int, "override the task's episode length"),
    ("--lr", "lr", float, "learning rate of every group not set below"),
    ("--lr-q", "lr_q", float, "Q learning rate"),
    ("--lr-v", "lr_v", float, "V learning rate"),
    ("--lr-theta", "lr_theta", float, "base policy learning rate"),
    ("--lr-phi", "lr_phi", float, "flow layers learning rate"),
    ("--lr-alpha", "lr_alpha", float, "temperature learning rate (with --autotune; 0 holds alpha at its initial value)"),
    ("--flow-weight-decay", "flow_weight_decay", float, "L2 weight decay on flow parameters only"),
    ("--alpha", "alpha", float, "entropy temperature (initial value with --autotune)"),
    ("--target-entropy", "target_entropy", float, "target entropy for --autotune (default -|A|)"),
    ("--gamma", "gamma", float, "discount"),
    ("--tau", "tau", float, "Polyak averaging rate of the targets"),
    ("--reward-scale", "reward_scale", float, "reward multiplier in the critic target"),
    ("--eval-every", "eval_every", int, "environment steps between evaluations"),
    ("--eval-episodes", "eval_episodes", int, "deterministic episodes per evaluation"),
    ("--checkpoint-every", "checkpoint_every", int, "environment steps between checkpoints (0: every evaluation)"),
    ("--keep", "keep", int, "checkpoints to keep (0: none written, so the run cannot resume)"),
    ("--analysis-every", "analysis_every", int, "env steps between in-training KL-to-Gaussian metrics (0: off)"),
    ("--analysis-states", "analysis_states", int, "replay states for that KL"),
    ("--analysis-samples", "analysis_samples", int, "samples per state for that KL"),
    ("--matmul-precision", "matmul_precision", str, "default | high | highest"),
    ("--optimizer-layout", "optimizer_layout", str, "per_leaf (Adam leaf by leaf) | flat (one vector per group: "
     "the same updates, fewer GPU kernels)"),
    ("--eval-mode", "eval_mode", str, "end (evaluate after each segment) | overlap (evaluation episodes step with "
     "the next segments' training environments; reported when they finish)"),
    ("--train-resets", "train_resets", str, "fresh (a finished training env restarts from a new reset: one reset "
     "per env per step under vmap) | segment (from a start cached per env, redrawn once per segment)"),
    ("--host-schedule", "host_schedule", str, "host tasks: serial (update, then act on the updated policy) | "
     "overlap (act first, the updates run while the host steps the environments: one update late)"),
    ("--host-workers", "host_workers", int, "host tasks: 0 (step the training environments here) | N (a share here "
     "and one in each of N worker processes, at once; each polls a core while it waits; the same results)"),
    ("--devices", "devices", int, "devices the agents (seeds x sweep settings) are sharded over (default: all)"),
    ("--out", "out", str, "run folder"),
]


def _sizes(text: str, flag: str):
    try:
        sizes = tuple(int(v) for v in text.split(",") if v.strip())
    except ValueError:
        raise SystemExit(_bad(f"{flag}: expected comma-separated integers, got {text!r}"))
    return sizes


def _bad(message: str) -> int:
    print(f"nfsac: error: {message}", file=sys.stderr)
    return EXIT_BAD_INPUT


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # argparse's own errors: one line, exit 2
        self.exit(EXIT_BAD_INPUT, f"nfsac: error: {message}\n")


def _train_epilog() -> str:
    import envs
    from nfsac_jax.config import default_presets, presets

    defaults = default_presets()
    lines = ["tasks (default preset):"]
    for name in envs.names():
        lines.append(f"  {name:<26} {defaults.get(name, '(config defaults)')}")
    lines.append("  host tasks (nfsac-jax[host]): gym:{Hopper,HalfCheetah,Walker2d,Ant,Humanoid}-{v5,v4}, "
                 "pybullet:{Hopper,Walker2D,HalfCheetah,Ant,Humanoid}BulletEnv-v0")
    lines.append("presets:")
    for name, values in sorted(presets().items()):
        lines.append(f"  {name:<26} env={values.get('env')} policy={values.get('policy')} flows={values.get('flows', '-')}")
    return "\n".join(lines)


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="nfsac", description="SAC-NF in JAX: train, benchmark.")
    sub = parser.add_subparsers(dest="command", parser_class=_Parser)
    train = sub.add_parser("train", help="train SAC / SAC-NF / TD3", epilog=_train_epilog(),
                           formatter_class=argparse.RawDescriptionHelpFormatter)
    train.add_argument("--preset", help="named preset (default: the task's default preset)")
    for flag, dest, typ, text in _TRAIN_FLAGS:
        train.add_argument(flag, dest=dest, type=str if dest in ("hidden", "critic_hidden") else typ, help=text)
    train.add_argument("--autotune", action="store_true", default=None, help="learn alpha (target entropy -|A|)")
    train.add_argument("--sweep", action="append", metavar="FIELD=V1,V2,...",
                       help="sweep a hyperparameter (repeatable: the grid of all --sweep flags). Continuous "
                       "FIELDs train their grid x --seeds agents in one program: alpha, lr, lr_q, lr_v, lr_theta, "
                       "lr_phi, lr_alpha, tau, gamma, reward_scale, flow_weight_decay, target_entropy. Structural "
                       "FIELDs run one program per setting, one after another, each in --out/FIELD=VALUE/: algo, "
                       "policy, base, critic, flows, hidden, critic_hidden (widths joined by x: hidden=64x64,256), "
                       "num_envs, updates_per_iter, batch_size, buffer_size")
    train.add_argument("--coordinator", metavar="HOST:PORT|auto",
                       help="several processes (one per host, each given the same command): process 0's host and a "
                       "free port, or auto (JAX's cluster detection: Slurm, Open MPI, TPU); with HOST:PORT also "
                       "--num-processes and --process-id")
    train.add_argument("--num-processes", type=int, help="with --coordinator: how many processes")
    train.add_argument("--process-id", type=int, help="with --coordinator: this process's number, 0 to P-1")
    train.add_argument("--resume", action="store_true", help="continue the run in --out from its latest checkpoint")
    train.add_argument("--overwrite", action="store_true", help="replace a non-empty --out folder")
    train.add_argument("--quiet", action="store_true", help="no progress output")
    train.add_argument("--tensorboard", action="store_true",
                       help="also write metrics.csv as TensorBoard scalars (RUN/tensorboard/) after every segment")
    fig = sub.add_parser("figure", help="draw the paper's figures from run folders")
    fig.add_argument("kind", help="four_goals | pitfall | curves | kl (the in-training KL to a Gaussian) | all (scan folders for runs)")
    fig.add_argument("runs", nargs="+", help="run folders (for all: folders to scan)")
    fig.add_argument("--out", help="folder for the PNGs (default: the first run folder)")
    fig.add_argument("--seed", type=int, help="four_goals, pitfall: draw only this seed (default: one panel per seed)")
    ana = sub.add_parser("analyse", help="policy-shape analysis of a run (analysis.json, analysis.png)")
    ana.add_argument("run", help="run folder")
    ana.add_argument("--gap-states", type=int, default=500)
    ana.add_argument("--gap-actions", type=int, default=250)
    ana.add_argument("--kl-states", type=int, default=1000)
    ana.add_argument("--kl-samples", type=int, default=500)
    ana.add_argument("--seeds", help="comma-separated seeds (default: all)")
    tab = sub.add_parser("table", help="collect run folders into one of the paper's tables (Markdown + CSV)")
    tab.add_argument("name", help="mujoco | sparse | pybullet | ablation | shape (the policy-shape table, from "
                     "each run's analysis.json) | toy (per-seed toy measures, ranked)")
    tab.add_argument("roots", nargs="*", default=["runs"], help="folders to scan for runs (default: runs)")
    tab.add_argument("--protocol", default="gpu", help="gpu | fast | paper")
    tab.add_argument("--out", help="folder for table_NAME.md / .csv (default: the first root)")
    peer = sub.add_parser("brax-sac", help="Brax's SAC trainer on our task, written as our run folder "
                          "(`nfsac brax-sac --help`)", add_help=False)
    peer.add_argument("rest", nargs=argparse.REMAINDER)
    ren = sub.add_parser("render", help="a video of a run's policy (.gif, or .mp4 with ffmpeg)")
    ren.add_argument("run", help="run folder")
    ren.add_argument("--seed", type=int, default=0)
    ren.add_argument("--episodes", type=int, default=1)
    ren.add_argument("--steps", type=int, default=None, help="steps per episode at most (default: the task's length)")
    ren.add_argument("--sample", action="store_true", help="the stochastic policy (default: deterministic)")
    ren.add_argument("--size", default="320,240", help="width,height in pixels")
    ren.add_argument("--fps", type=int, default=30)
    ren.add_argument("--out", help="FILE.gif or FILE.mp4 (default: RUN/seed{N}.gif)")
    mrg = sub.add_parser("merge", help="one run folder from finished runs of the same training that hold "
                         "other seeds (trained with --first-seed)")
    mrg.add_argument("parts", nargs="+", help="run folders, e.g. of --seeds 2 --first-seed 0 and --seeds 3 --first-seed 2")
    mrg.add_argument("--out", required=True, help="the merged run folder (new, or an empty folder)")
    tb = sub.add_parser("tensorboard", help="TensorBoard event files of a run's metrics.csv (RUN/tensorboard/)")
    tb.add_argument("runs", nargs="+", help="run folders")
    bench = sub.add_parser("bench", help="benchmarks (JSON on stdout)")
    bench.add_argument("name", help="flows | update | gpu | sweep | host")
    bench.add_argument("rest", nargs=argparse.REMAINDER)
    return parser


def _cmd_train(args) -> int:
    from nfsac_jax.config import ConfigError, resolve, validate

    overrides = {dest: getattr(args, dest) for _, dest, _, _ in _TRAIN_FLAGS}
    overrides["autotune"] = args.autotune
    for name, flag in (("hidden", "--hidden"), ("critic_hidden", "--critic-hidden")):
        if overrides[name] is not None:
            overrides[name] = _sizes(overrides[name], flag)
    grid = ()  # structural sweep: one program per setting (nfsac_jax/structural.py)
    try:
        if args.sweep:
            from nfsac_jax.sweep import parse, split

            overrides["sweep"], grid = split(parse(args.sweep))
        resumed = None
        if args.resume and args.preset is None and args.out:  # the run's own config, the flags on top
            from nfsac_jax.runner import resume_config

            resumed = resume_config(args.out, overrides)
        if resumed is not None:
            cfg, saved_grid = resumed
            grid = grid or saved_grid  # the saved grid is () where --sweep was given
        else:
            cfg = resolve(args.preset, **overrides)
        from envs.host import is_host

        if is_host(cfg.env) and (grid or args.coordinator is not None):  # one program, one process, one device
            raise ConfigError("sweep" if grid else "coordinator",
                              "host tasks (gym:, pybullet:) train one setting in one process; allowed: no sweep, "
                              "no --coordinator")
        if grid:
            from nfsac_jax import structural

            structural.check(cfg, grid)  # every setting, before anything compiles
        else:
            cfg = validate(cfg)
        if args.coordinator is not None:  # after the config checks, before anything touches the devices
            from nfsac_jax.sharding import initialize

            initialize(args.coordinator, args.num_processes, args.process_id)
        elif args.num_processes is not None or args.process_id is not None:
            raise ConfigError("coordinator", "--num-processes and --process-id need --coordinator HOST:PORT")
    except ConfigError as err:
        return _bad(str(err))
    from nfsac_jax.runner import NonFiniteError, run

    if is_host(cfg.env):  # gym:/pybullet: tasks, stepped on the host (nfsac_jax/host_runner.py)
        from nfsac_jax.host_runner import run

    try:  # run() checks the output folder and the memory before anything compiles
        if grid:
            result = structural.run(cfg, grid, resume=args.resume, overwrite=args.overwrite,
                                    progress=not args.quiet, tensorboard=args.tensorboard)
        else:
            result = run(cfg, resume=args.resume, overwrite=args.overwrite, progress=not args.quiet,
                         tensorboard=args.tensorboard)
    except ConfigError as err:
        return _bad(str(err))
    except NonFiniteError as err:
        print(f"nfsac: error: {err}", file=sys.stderr)
        return EXIT_NONFINITE
    from nfsac_jax.sharding import is_primary

    if not is_primary():  # several processes: process 0 reports
        return 0
    s = result.summary
    where = f", run folder {cfg.out}" if cfg.out else ""
    if "settings" in s:  # a sweep: one line per setting
        from nfsac_jax.sweep import label

        for point in s["settings"]:
            print(f"{label(point['hparams'])}: best eval return {point['max_eval_return_mean']:.2f} +- "
                  f"{point['max_eval_return_std']:.2f} over {cfg.seeds} seeds")
        runs = f" in {len(s['runs'])} programs" if grid else ""
        print(f"done: {len(s['settings'])} settings{runs} x {cfg.seeds} seeds, {s['wall_s']:.1f}s{where}")
        return 0
    print(f"done: best eval return {s['max_eval_return_mean']:.2f} +- {s['max_eval_return_std']:.2f} "
          f"over {cfg.seeds} seeds, {s['wall_s']:.1f}s{where}")
    return 0


def _cmd_analyse(args) -> int:
    import json
    import os

    for name, low in (("gap_states", 1), ("gap_actions", 1), ("kl_states", 1), ("kl_samples", 2)):
        if getattr(args, name) < low:
            return _bad(f"{name}: must be an integer >= {low}, got {getattr(args, name)}")
    from nfsac_jax.runner import run_config

    try:  # no folder, no policy, a config.json that is not a run's: refused before anything compiles
        cfg = run_config(args.run)
    except (ValueError, FileNotFoundError) as err:
        return _bad(str(err))
    seeds = None
    if args.seeds:
        try:
            seeds = [int(s) for s in args.seeds.split(",")]
        except ValueError:
            return _bad(f"seeds: expected comma-separated integers, got {args.seeds!r}")
        wrong = [s for s in seeds if not 0 <= s < cfg.seeds]
        if wrong:
            return _bad(f"seeds: {wrong[0]} is not a seed of this run; allowed: 0 to {cfg.seeds - 1}")
    from nfsac_jax.shape import analyse_run, not_analysable

    why = not_analysable(cfg.algo)  # a TD3 run
    if why:
        return _bad(why)

    result = analyse_run(args.run, seeds=seeds, n_gap_states=args.gap_states, n_gap_actions=args.gap_actions,
                         n_kl_states=args.kl_states, n_kl_samples=args.kl_samples)
    print(json.dumps(result["mean"], indent=2))
    print(os.path.join(args.run, "analysis.json"))
    return 0


def _cmd_table(args) -> int:
    import os

    from nfsac_jax.tables import build

    try:
        md, text, _ = build(args.name, args.roots, args.protocol)
    except ValueError as err:
        return _bad(str(err))
    out = args.out or args.roots[0]
    os.makedirs(out, exist_ok=True)
    for ext, data in (("md", md), ("csv", text)):
        with open(os.path.join(out, f"table_{args.name}.{ext}"), "w") as f:
            f.write(data)
    print(md)
    return 0


def _cmd_figure(args) -> int:
    import json
    import os

    from nfsac_jax.plots import FIGURES, NEEDS

    if args.kind not in FIGURES:
        return _bad(f"figure: unknown figure {args.kind!r}; allowed: {', '.join(FIGURES)}")
    out = args.out or (None if args.kind == "all" else args.runs[0])
    if args.kind != "all":  # a structural sweep's top folder: its runs, one line (curves) or PNG each
        from nfsac_jax.structural import expand

        args.runs = expand(args.runs)
        if not args.runs:
            print("figure: no run of the structural sweep has started; nothing drawn", file=sys.stderr)
            return 0
    for run in args.runs:
        if args.kind == "all":
            if not os.path.isdir(run):
                return _bad(f"runs: {run!r} is not a folder")
            continue
        if not os.path.isfile(os.path.join(run, "config.json")):
            return _bad(f"runs: {run!r} is not a run folder (no config.json)")
        need = NEEDS[args.kind]
        if not os.path.isfile(os.path.join(run, need)):
            return _bad(f"runs: {run!r} has no {need} (figure {args.kind} needs it)")
    if args.seed is not None:
        if args.kind not in ("four_goals", "pitfall", "all"):
            return _bad(f"seed: only for the per-seed figures four_goals, pitfall, all; got figure {args.kind!r}")
        if args.kind != "all":
            for run in args.runs:
                with open(os.path.join(run, "config.json")) as f:
                    seeds = json.load(f).get("seeds", 1)
                if not 0 <= args.seed < seeds:
                    return _bad(f"seed: must be in [0, {seeds - 1}] (run {run!r} has {seeds} seeds), got {args.seed}")
    if args.kind in ("curves", "kl"):
        paths = FIGURES[args.kind](args.runs, out)
    else:
        paths = FIGURES[args.kind](args.runs, out, seed=args.seed)
    for path in paths:
        print(path)
    if not paths:
        what = "an in-training KL (analysis_every > 0)" if args.kind == "kl" else "an evaluation"
        print(f"figure: no run folder with {what} yet; nothing drawn", file=sys.stderr)
    return 0


def _cmd_render(args) -> int:
    from nfsac_jax.video import render_run

    try:
        w, h = (int(v) for v in args.size.split(","))
    except ValueError:
        return _bad(f"size: expected width,height in pixels, e.g. 320,240; got {args.size!r}")
    if args.fps < 1:
        return _bad(f"fps: must be an integer >= 1, got {args.fps}")
    try:
        res = render_run(args.run, out=args.out, seed=args.seed, episodes=args.episodes, steps=args.steps,
                         sample=args.sample, size=(w, h), fps=args.fps)
    except (ValueError, FileNotFoundError) as err:
        return _bad(str(err))
    print(f"{res['path']}: {res['frames']} frames, episode returns {[round(r, 2) for r in res['returns']]}")
    return 0


def _cmd_tensorboard(args) -> int:
    import os

    from nfsac_jax.structural import expand
    from nfsac_jax.tensorboard import write_run

    args.runs = expand(args.runs)  # a structural sweep: each of its runs
    for run in args.runs:
        if not os.path.isfile(os.path.join(run, "metrics.csv")):
            return _bad(f"runs: {run!r} is not a run folder (no metrics.csv)")
    for run in args.runs:
        for folder in write_run(run):
            print(folder)
    return 0


def _cmd_merge(args) -> int:
    from nfsac_jax.config import ConfigError
    from nfsac_jax.merge import merge

    try:
        s = merge(args.out, args.parts)
    except ConfigError as err:
        return _bad(str(err))
    print(f"merged {len(args.parts)} runs into {args.out}: {len(s['per_seed_max_eval_return'])} seeds, best eval "
          f"return {s['max_eval_return_mean']:.2f} +- {s['max_eval_return_std']:.2f}")
    return 0


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv[:1] == ["brax-sac"]:  # its own parser: argparse's REMAINDER drops a leading --flag
        from nfsac_jax.peers.brax_sac import main as brax_sac_main

        return brax_sac_main(argv[1:])
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command == "train":
        return _cmd_train(args)
    if args.command == "analyse":
        return _cmd_analyse(args)
    if args.command == "table":
        return _cmd_table(args)
    if args.command == "figure":
        return _cmd_figure(args)
    if args.command == "render":
        return _cmd_render(args)
    if args.command == "tensorboard":
        return _cmd_tensorboard(args)
    if args.command == "merge":
        return _cmd_merge(args)
    if args.command == "bench":
        from nfsac_jax.bench import main as bench_main

        return bench_main([args.name, *args.rest])
    parser.print_help()
    return EXIT_BAD_INPUT


if __name__ == "__main__":
    sys.exit(main())
