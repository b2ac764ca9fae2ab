"""Figures of the toy tasks: reward maps with trajectories, and the four-goal KDE figure.

All drawing uses matplotlib's Agg backend (no display needed). Trajectories are numpy arrays
[n, T, 2] of positions (raw positions, not normalised observations), or a list of [T_i, 2] arrays
when the episodes have different lengths (e.g. some ended in the pit).
"""
from __future__ import annotations

import os
from typing import Optional, Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.colors import ListedColormap  # noqa: E402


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


def _pitfall_panel(env, ax):
    x0, x1, y0, y1 = _extent(env)
    res = 400
    xs = np.linspace(x0, x1, res)
    ys = np.linspace(y0, y1, res)
    gx, gy = np.meshgrid(xs, ys)
    grid = np.stack([gx, gy], axis=-1).astype(np.float32)
    rmap = np.asarray(env.reward_map(grid))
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
    res = 300
    xs = np.linspace(x0, x1, res)
    ys = np.linspace(y0, y1, res)
    gx, gy = np.meshgrid(xs, ys)
    grid = np.stack([gx, gy], axis=-1).astype(np.float32)
    rmap = np.asarray(env.reward_map(grid))
    cf = ax.contourf(gx, gy, rmap, levels=20, cmap="viridis")
    ax.contour(gx, gy, rmap, levels=10, colors="k", linewidths=0.4, alpha=0.5)
    plt.colorbar(cf, ax=ax, fraction=0.046, pad=0.04, label="reward")
    goals = np.asarray(env.goals)
    ax.plot(goals[:, 0], goals[:, 1], "X", color="gold", ms=13, mec="k", zorder=5, label="goals")
    start = np.asarray(env.start)
    ax.plot(start[0], start[1], "*", color="r", ms=14, mec="k", zorder=5, label="start")
    ax.set_aspect("equal")
    return start


def _draw_env(env, ax):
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
    base, start = _draw_env(env, ax)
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
