"""Every figure of the project (matplotlib, Agg): drawing the toy tasks (reward maps with
trajectories, the four-goal KDE figure, action samples) and the paper's figures from run folders
(toy trajectories, learning curves).

The drawing functions take arrays: trajectories are numpy arrays [n, T, 2] of positions (raw
positions, not normalised observations), or a list of [T_i, 2] arrays when the episodes have
different lengths (e.g. some ended in the pit). The run-folder figures read run folders only
(config.json, policy.msgpack, metrics.csv); never train. Learning curves need only config.json and
metrics.csv, so they draw a run that is still training.
"""
from __future__ import annotations

import csv
import json
import os
from collections import defaultdict
from typing import Optional

import jax
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.colors import ListedColormap  # noqa: E402

from nfsac_jax import toy_metrics  # noqa: E402

# ------------------------------------------------------------------ drawing the toy tasks (arrays)


def _as_list(trajectories) -> list[np.ndarray]:
    if trajectories is None:
        return []
    if isinstance(trajectories, np.ndarray) or hasattr(trajectories, "shape"):
        arr = np.asarray(trajectories, dtype=np.float64)
        if arr.ndim == 2:
            arr = arr[None]
        if arr.ndim != 3 or arr.shape[-1] != 2:
            raise ValueError(f"trajectories: expected [n, T, 2], got shape {arr.shape}")
        return [a for a in arr]
    out = [np.asarray(t, dtype=np.float64) for t in trajectories]
    for t in out:
        if t.ndim != 2 or t.shape[-1] != 2:
            raise ValueError(f"trajectories: each must be [T, 2], got shape {t.shape}")
    return out


def _extent(env) -> tuple[float, float, float, float]:
    if hasattr(env, "x_min"):  # Pitfall
        return env.x_min, env.x_max, env.y_min, env.y_max
    b = float(env.bound)  # FourGoals
    return -b, b, -b, b


def _draw_trajectories(ax, trajs: list[np.ndarray], start: Optional[np.ndarray], max_lines: int = 64):
    if not trajs:
        return
    cmap = plt.get_cmap("cool")
    n = min(len(trajs), max_lines)
    for i, t in enumerate(trajs[:n]):
        if start is not None:
            t = np.concatenate([np.asarray(start, np.float64)[None], t], axis=0)
        colour = cmap(i / max(n - 1, 1))
        ax.plot(t[:, 0], t[:, 1], "-", color=colour, lw=1.2, alpha=0.85)
        ax.plot(t[-1, 0], t[-1, 1], "o", color=colour, ms=4, mec="k", mew=0.5)


def _reward_grid(env, res: int):
    """(x grid, y grid, reward) on a res x res grid over the task's extent."""
    x0, x1, y0, y1 = _extent(env)
    gx, gy = np.meshgrid(np.linspace(x0, x1, res), np.linspace(y0, y1, res))
    return gx, gy, np.asarray(env.reward_map(np.stack([gx, gy], axis=-1).astype(np.float32)))


def _pitfall_panel(env, ax):
    x0, x1, y0, y1 = _extent(env)
    gx, gy, rmap = _reward_grid(env, 400)
    # Discrete colours per region: pit, neutral, strip, goal (the values themselves are in the legend).
    levels = sorted({float(env.pit_reward), 0.0, float(env.strip_reward), float(env.goal_reward)})
    index = np.argmin(np.abs(rmap[..., None] - np.asarray(levels, np.float32)), axis=-1)
    colours = {float(env.pit_reward): "#3b0f4f", 0.0: "#d9d9d9", float(env.strip_reward): "#f2d13a",
               float(env.goal_reward): "#35b779"}
    cmap = ListedColormap([colours[v] for v in levels])
    ax.imshow(index, origin="lower", extent=(x0, x1, y0, y1), cmap=cmap, vmin=-0.5,
              vmax=len(levels) - 0.5, interpolation="nearest", aspect="equal")
    px0, px1, py0, py1 = env.pit_box
    ax.text((px0 + px1) / 2, (py0 + py1) / 2, f"pit\n{env.pit_reward:+g}, dies", color="w",
            ha="center", va="center", fontsize=11)
    ax.text((x0 + env.goal_x_max) / 2, (y0 + y1) / 2, f"goal\n{env.goal_reward:+g}", color="k",
            ha="center", va="center", fontsize=9, rotation=90)
    ax.text((env.strip_x_min + x1) / 2, (y0 + y1) / 2 - 1.5, f"strip\n{env.strip_reward:+g}", color="k",
            ha="center", va="center", fontsize=9, rotation=90)
    start = np.asarray(env.start)
    ax.plot(start[0], start[1], "*", color="r", ms=14, mec="k", zorder=5, label="start")
    return start


def _four_goals_panel(env, ax):
    x0, x1, y0, y1 = _extent(env)
    gx, gy, rmap = _reward_grid(env, 300)
    cf = ax.contourf(gx, gy, rmap, levels=20, cmap="viridis")
    ax.contour(gx, gy, rmap, levels=10, colors="k", linewidths=0.4, alpha=0.5)
    plt.colorbar(cf, ax=ax, fraction=0.046, pad=0.04, label="reward")
    goals = np.asarray(env.goals)
    ax.plot(goals[:, 0], goals[:, 1], "X", color="gold", ms=13, mec="k", zorder=5, label="goals")
    start = np.asarray(env.start)
    ax.plot(start[0], start[1], "*", color="r", ms=14, mec="k", zorder=5, label="start")
    ax.set_aspect("equal")
    return start


def draw_env(env, ax):
    """A toy task's reward map on `ax` (the figures' and the toy videos' background); returns
    (the unwrapped task, its start point)."""
    env = getattr(env, "unwrapped", env)
    if hasattr(env, "pit_box"):
        return env, _pitfall_panel(env, ax)
    if hasattr(env, "goals"):
        return env, _four_goals_panel(env, ax)
    raise ValueError(f"render_reward_map: no reward map for {type(env).__name__}")


def _save(fig, path: str):
    folder = os.path.dirname(os.path.abspath(path))
    os.makedirs(folder, exist_ok=True)
    fig.savefig(path, dpi=120, bbox_inches="tight")
    plt.close(fig)


def render_reward_map(env, trajectories=None, path: Optional[str] = "reward_map.png",
                      title: Optional[str] = None, ax=None):
    """Draw the reward map of a toy task, with trajectories [n, T, 2] overlaid.

    Pitfall: the regions of `reward_map` as an image (pit, neutral, strip, goal) and the start.
    FourGoals: filled contours of the distance reward, the goals and the start.
    Each trajectory is drawn from the start (prepended) to its last point (dot).
    With `ax` given, draws into it and saves nothing (the caller owns the figure); otherwise makes
    a figure, saves it to `path` as PNG, and returns the path.
    """
    own = ax is None
    if own:
        fig, ax = plt.subplots(figsize=(6, 5.4))
    base, start = draw_env(env, ax)
    _draw_trajectories(ax, _as_list(trajectories), start)
    x0, x1, y0, y1 = _extent(base)
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    ax.set_xlabel("x")
    ax.set_ylabel("y")
    ax.set_title(title if title is not None else type(base).__name__)
    if own:
        if path is None:
            plt.close(fig)
            return None
        _save(fig, path)
        return path
    return ax


def draw_terminal_kde(ax, env, terminal, bw_method=None):
    """KDE of terminal states [n, 2] over a FourGoals box, the states as dots and the goals; into `ax`.

    `bw_method` goes to scipy.stats.gaussian_kde (None: Scott's rule)."""
    from scipy.stats import gaussian_kde

    base = getattr(env, "unwrapped", env)
    x0, x1, y0, y1 = _extent(base)
    terminal = np.asarray(terminal, np.float64).reshape(-1, 2)
    res = 200
    gx, gy = np.meshgrid(np.linspace(x0, x1, res), np.linspace(y0, y1, res))
    if len(terminal) >= 3:
        pts = terminal.T
        # gaussian_kde needs a non-singular covariance: jitter degenerate samples very slightly.
        if np.linalg.matrix_rank(np.cov(pts)) < 2:
            pts = pts + np.random.default_rng(0).normal(0.0, 1e-2 * (x1 - x0), pts.shape)
        density = gaussian_kde(pts, bw_method=bw_method)(np.vstack([gx.ravel(), gy.ravel()])).reshape(gx.shape)
        ax.contourf(gx, gy, density, levels=20, cmap="magma")
    else:
        ax.set_facecolor("black")
    if len(terminal):
        ax.plot(terminal[:, 0], terminal[:, 1], ".", color="w", ms=3, alpha=0.6)
    goals = np.asarray(base.goals)
    ax.plot(goals[:, 0], goals[:, 1], "X", color="gold", ms=13, mec="k", zorder=5)
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    ax.set_aspect("equal")
    ax.set_xlabel("x")
    ax.set_ylabel("y")
    return ax


def draw_action_samples(ax, samples, labels=None, title: Optional[str] = None, max_points: int = 1000):
    """Scatter of actions before tanh, samples [M, n, 2] (one colour per state) into `ax`."""
    samples = np.asarray(samples, np.float64)
    if samples.ndim == 2:
        samples = samples[None]
    colours = plt.get_cmap("tab10")
    for m, pts in enumerate(samples):
        label = labels[m] if labels is not None else None
        ax.plot(pts[:max_points, 0], pts[:max_points, 1], ".", ms=2, alpha=0.35, color=colours(m % 10), label=label)
    ax.axhline(0, color="k", lw=0.4)
    ax.axvline(0, color="k", lw=0.4)
    ax.set_xlabel("action x (before tanh)")
    ax.set_ylabel("action y (before tanh)")
    if labels is not None:
        ax.legend(fontsize=7, markerscale=4, loc="best")
    if title:
        ax.set_title(title, fontsize=9)
    return ax


def four_goals_figure(trajectories, path: str = "four_goals.png", env=None, title: Optional[str] = None,
                      bw_method=None):
    """Two panels: sampled trajectories on the reward map, and a KDE of their terminal states.

    `bw_method` goes to scipy.stats.gaussian_kde (None: Scott's rule).
    """
    if env is None:
        from envs.toy import FourGoals

        env = FourGoals()
    base = getattr(env, "unwrapped", env)
    trajs = _as_list(trajectories)
    fig, (ax0, ax1) = plt.subplots(1, 2, figsize=(13, 5.4), gridspec_kw={"wspace": 0.35})
    render_reward_map(base, trajs, path=None, title="sampled trajectories", ax=ax0)

    terminal = np.array([t[-1] for t in trajs]) if trajs else np.zeros((0, 2))
    draw_terminal_kde(ax1, base, terminal, bw_method)
    ax1.set_title(f"KDE of terminal states (n={len(terminal)})")
    if title:
        fig.suptitle(title)
    _save(fig, path)
    return path

# ------------------------------------------------------------------ figures from run folders


def _label(run_dir: str) -> str:
    with open(os.path.join(run_dir, "config.json")) as f:
        cfg = json.load(f)
    kind = "SAC" if cfg["policy"] == "gaussian" else f"SAC-NF ({cfg['flows']} {cfg['policy']})"
    if cfg.get("algo") == "td3":
        kind = "TD3"
    if cfg.get("trainer") == "brax":  # nfsac brax-sac: Brax's own SAC trainer
        kind = "Brax SAC"
    return kind


def sampled_trajectories(run_dir: str, per_seed: int = 20, key: int = 0, loaded=None):
    """Positions of sampled (not deterministic) episodes of every seed: list of [T_i, 2] arrays,
    each cut where its episode ended. All seeds roll out in one vmapped, compiled call.
    `loaded`: the (program, params) of `runner.load_all(run_dir)` if the caller has them."""
    from nfsac_jax.runner import load_all

    program, params = loaded if loaded is not None else load_all(run_dir)
    task = program.eval_env.unwrapped
    if getattr(task, "normalize_obs", False):
        raise ValueError("figure: trajectories need raw positions; this run used normalize_obs=True")
    seeds = jax.tree_util.tree_leaves(params)[0].shape[0]
    keys = jax.vmap(lambda s: jax.random.fold_in(jax.random.PRNGKey(key), s))(np.arange(seeds))
    roll = jax.jit(jax.vmap(lambda p, k: program.rollout(p, k, per_seed, False)))
    obs, alive, _ = jax.device_get(roll(params, keys))
    trajs = []
    for s in range(seeds):
        for i in range(per_seed):
            trajs.append(np.asarray(obs[s, i, : int(alive[s, i].sum()), :2]))  # up to the last state
    return trajs


def _chosen_seeds(seed, n_seeds: int) -> list[int]:
    if seed is None:
        return list(range(n_seeds))
    if not 0 <= seed < n_seeds:  # the CLI checks this before anything loads; the API raises
        raise ValueError(f"seed: must be in [0, {n_seeds - 1}] (the run's seeds), got {seed}")
    return [seed]


def _modes_title(ks) -> str:
    way = "/".join(str(k) for k in ks[1:])
    return f"pi(.|s) before tanh: best k start {ks[0]}, on the way {way}"


def _probe_labels(probes) -> list[str]:
    return ["start"] + [f"({p[0]:.2f}, {p[1]:.2f})" for p in probes[1:]]


def _per_seed_figure(run: str, task_name: str, seed=None, episodes: int = toy_metrics.EPISODES, lines: int = 20):
    """(figure, report): row 1 one panel per seed (the task's picture of its sampled episodes), row 2
    the same seed's 1,000 actions before tanh at the start and on the way, with the best k."""
    import matplotlib.pyplot as plt

    from nfsac_jax.runner import load_all

    program, params = load_all(run)
    env = program.eval_env.unwrapped
    rep = toy_metrics.seed_report(program, params, task_name, episodes, arrays=True)
    seeds = _chosen_seeds(seed, len(rep["best_k_per_seed"]))
    fig, axes = plt.subplots(2, len(seeds), figsize=(4.6 * len(seeds), 9.2), squeeze=False)
    for col, s in enumerate(seeds):
        trajs = toy_metrics.cut(rep["positions"][s], rep["alive"][s])
        top = axes[0, col]
        if task_name == "four_goals":
            draw_terminal_kde(top, env, toy_metrics.episode_ends(rep["positions"][s], rep["alive"][s]))
            _draw_trajectories(top, trajs[:lines], None)
            counts = "/".join(str(c) for c in rep["goal_counts"][s])
            top.set_title(f"seed {s}: {rep['goals_reached_per_seed'][s]} goals reached\n"
                          f"(episodes ending at each goal: {counts} of {episodes})", fontsize=9)
        else:
            shares = ", ".join(f"{o} {rep[f'{o}_share_per_seed'][s]:.0%}" for o in toy_metrics.PITFALL_OUTCOMES)
            render_reward_map(env, trajs[:lines], path=None, title=f"seed {s}: {shares}", ax=top)
            top.title.set_fontsize(9)
        draw_action_samples(axes[1, col], rep["action_samples"][s], _probe_labels(rep["probe_positions"][s]),
                                   _modes_title(rep["best_k_per_seed"][s]))
    return fig, rep, seeds


def _summary_line(run: str, task_name: str, rep: dict, seeds) -> str:
    label = f"{_label(run)} ({os.path.basename(os.path.normpath(run))})"
    start_k = [rep["best_k_per_seed"][s][0] for s in seeds]
    if task_name == "four_goals":
        goals = [rep["goals_reached_per_seed"][s] for s in seeds]
        text = f"goals reached per seed {goals}, mean {np.mean(goals):.1f} over {len(goals)} seed(s)"
    else:
        text = "; ".join(f"{o} share per seed {[round(rep[f'{o}_share_per_seed'][s], 2) for s in seeds]}"
                         for o in toy_metrics.PITFALL_OUTCOMES[:3])
    return f"{label}: {text}; best k at the start per seed {start_k}"


def _toy_figures(task_name: str, run_dirs, out_dir: str, seed=None) -> list[str]:
    import matplotlib.pyplot as plt

    paths = []
    for run in run_dirs:
        name = os.path.basename(os.path.normpath(run))
        fig, rep, seeds = _per_seed_figure(run, task_name, seed)
        line = _summary_line(run, task_name, rep, seeds)
        fig.text(0.5, 0.0, line, ha="center", va="top", fontsize=10, wrap=True)
        fig.suptitle(f"{_label(run)}: {name}, {rep['episodes_per_seed']} sampled episodes per seed")
        suffix = "" if seed is None else f"_seed{seed}"
        path = os.path.join(out_dir, f"{task_name}_{name}{suffix}.png")
        os.makedirs(out_dir, exist_ok=True)
        fig.savefig(path, dpi=100, bbox_inches="tight")
        plt.close(fig)
        print(line)
        paths.append(path)
    return paths


def four_goals(run_dirs, out_dir: str, seed=None) -> list[str]:
    """One PNG per run, one column per seed (or only `seed`): the KDE of its 100 sampled episodes'
    terminal states with the goals it reaches in the title, and its actions before tanh at the start
    and on the way with the gap statistic's best k; under the figure the goals reached per seed."""
    return _toy_figures("four_goals", run_dirs, out_dir, seed)


def pitfall(run_dirs, out_dir: str, seed=None) -> list[str]:
    """One PNG per run, one column per seed (or only `seed`): its sampled trajectories over the reward
    map with the goal / pit / strip shares of its 100 sampled episodes, and its actions before tanh."""
    return _toy_figures("pitfall", run_dirs, out_dir, seed)


def swept_fields(run_dir: str) -> list:
    """The swept fields of a run folder's config.json ([] for a plain run); their metrics.csv
    columns are `sweep.column(field)`."""
    with open(os.path.join(run_dir, "config.json")) as f:
        return list(json.load(f).get("sweep") or {})


def read_metrics_by_setting(run_dir: str) -> dict[str, dict[int, list[dict]]]:
    """{setting label ('alpha=0.05, lr_phi=0.0003'; '' for a plain run): {seed: rows}}, settings in
    the order they first appear (the agent order of the run)."""
    names = swept_fields(run_dir)
    if not names:
        return {"": read_metrics(run_dir)}
    from nfsac_jax.sweep import column, label

    out: dict = {}
    for seed, rows in read_metrics(run_dir, by_agent=True).items():
        for r in rows:
            point = {n: r[column(n)] for n in names}
            out.setdefault(label(point), defaultdict(list))[int(r["seed"])].append(r)
    return {k: dict(v) for k, v in out.items()}


def read_metrics(run_dir: str, by_agent: bool = False) -> dict[int, list[dict]]:
    """{seed: rows} of metrics.csv (floats; NaN for empty cells). A sweep's seeds repeat over its
    settings: read it with `read_metrics_by_setting` (by_agent: keyed by (setting values, seed))."""
    from nfsac_jax.sweep import column

    names = [column(n) for n in swept_fields(run_dir)] if by_agent else []
    by_seed = defaultdict(list)
    with open(os.path.join(run_dir, "metrics.csv")) as f:
        for row in csv.DictReader(f):
            try:
                # empty cells (e.g. kl_to_gaussian where it was not computed) read as NaN
                values = {k: float(v) if v != "" else float("nan") for k, v in row.items()}
                seed = int(row["seed"])
                if names:
                    seed = (tuple(float(row[n]) for n in names), seed)
            except (TypeError, ValueError):  # a line cut short by a killed process: skip it
                continue
            by_seed[seed].append(values)
    return by_seed


def smooth(y, window: int = 7):
    """Savitzky-Golay smoothing with window 7 (order 2), as in the paper's plots; window 1: none."""
    from scipy.signal import savgol_filter

    y = np.asarray(y, float)
    if window <= 1 or len(y) < window:
        return y
    return savgol_filter(y, window, 2)


def points(rows, column: str = "eval_return") -> list[tuple[float, float]]:
    """One seed's (step, value) of a metrics column, sorted, from the rows that carry a value
    (eval_mode overlap leaves some rows without an evaluation; kl_to_gaussian is set every
    analysis_every). eval_return is at the step of the evaluated policy (eval_env_steps; older runs
    lack the column: their env_steps), any other column at its row's env_steps."""
    if column == "eval_return":
        return sorted((r.get("eval_env_steps", r["env_steps"]), r[column]) for r in rows if np.isfinite(r[column]))
    return sorted((r["env_steps"], r[column]) for r in rows if np.isfinite(r.get(column, np.nan)))


def curve_series(run_dirs, window: int = 7, column: str = "eval_return") -> list[tuple]:
    """(legend label, x, smoothed mean, smoothed std) of a metrics column over seeds, per run, per
    setting of a sweep (settings are never averaged together), at the steps `points` gives; runs
    with no value of the column yet are left out."""
    series = []
    for run, setting, seeds in ((run, k, v) for run in run_dirs for k, v in read_metrics_by_setting(run).items()):
        by_seed = {seed: points(rows, column) for seed, rows in seeds.items()}
        n = min((len(v) for v in by_seed.values()), default=0)
        if n == 0:  # a run still compiling or before its first value: nothing to draw yet
            continue
        x = np.array([p[0] for p in next(iter(by_seed.values()))[:n]])
        ys = np.array([[p[1] for p in v[:n]] for v in by_seed.values()])
        mean, std = smooth(ys.mean(0), window), smooth(ys.std(0), window)
        unfinished = "" if os.path.isfile(os.path.join(run, "summary.json")) else f", unfinished: to {x[-1] / 1000:.0f}k"
        what = f", {setting}" if setting else ""
        series.append((f"{_label(run)} ({os.path.basename(os.path.normpath(run))}{what}{unfinished})", x, mean, std))
    return series


def _series_figure(series, ylabel: str, path: str, hline=None) -> list[str]:
    """One panel: a line per series (mean over seeds) with a +-1 std band."""
    import matplotlib.pyplot as plt

    if not series:
        return []
    fig, ax = plt.subplots(figsize=(7, 4.5))
    for label, x, mean, std in series:
        ax.plot(x, mean, label=label)
        ax.fill_between(x, mean - std, mean + std, alpha=0.2)
    if hline is not None:
        ax.axhline(hline, color="0.5", lw=0.8, ls="--")
    ax.set_xlabel("environment steps")
    ax.set_ylabel(ylabel)
    ax.legend(fontsize=8)
    os.makedirs(os.path.dirname(path) or ".", exist_ok=True)
    fig.savefig(path, dpi=120, bbox_inches="tight")
    plt.close(fig)
    return [path]


def curves(run_dirs, out_dir: str, window: int = 7) -> list[str]:
    """Learning curves: mean eval return over seeds (smoothed) with a +-1 std band, one line per run
    (per setting of a sweep)."""
    return _series_figure(curve_series(run_dirs, window), "evaluation return", os.path.join(out_dir, "curves.png"))


def kl(run_dirs, out_dir: str) -> list[str]:
    """The paper's figure of the KL during training: the in-training kl_to_gaussian column (the
    standardised policy against N(0, I), every analysis_every steps; nfsac_jax/shape.py), mean over
    seeds with a +-1 std band, unsmoothed, one line per run. A Gaussian SAC run beside it shows the
    estimator's floor (its true KL is 0). Runs without the column (analysis_every 0, or TD3) are left out."""
    return _series_figure(curve_series(run_dirs, window=1, column="kl_to_gaussian"),
                          "KL(standardised policy || N(0, I))", os.path.join(out_dir, "kl_to_gaussian.png"), hline=0.0)


def all_figures(roots, out_dir=None, seed=None) -> list[str]:
    """Scan folders for run folders; per parent folder, draw each task's figures and the curves."""
    groups = defaultdict(lambda: defaultdict(list))
    for root in roots:
        for folder, _, files in sorted(os.walk(root)):
            # curves need only metrics.csv, so a run still training (no policy.msgpack yet) is drawn
            # to its last evaluation; the trajectory figures need the trained policy
            if "config.json" in files and "metrics.csv" in files:
                with open(os.path.join(folder, "config.json")) as f:
                    env = json.load(f)["env"]
                groups[os.path.dirname(folder)][env].append(folder)
    paths = []
    for parent, by_env in sorted(groups.items()):
        for env, runs in sorted(by_env.items()):
            dest = out_dir or parent
            if env in ("four_goals", "pitfall"):
                trained = [r for r in runs if os.path.isfile(os.path.join(r, NEEDS[env]))]
                paths += FIGURES[env](trained, dest, seed) if trained else []
            paths += curves(runs, os.path.join(dest, f"curves_{env}"))
            paths += kl(runs, os.path.join(dest, f"curves_{env}"))  # where a run has the column
    return paths


FIGURES = {"four_goals": four_goals, "pitfall": pitfall, "curves": curves, "kl": kl, "all": all_figures}
# the file of a run folder each figure reads besides config.json: the curves and the KL draw from
# metrics.csv (a run still training has one), the trajectory figures sample the trained policy
NEEDS = {"four_goals": "policy.msgpack", "pitfall": "policy.msgpack", "curves": "metrics.csv", "kl": "metrics.csv"}
