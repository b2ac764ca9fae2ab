"""Videos of a trained policy: `nfsac render RUN_DIR [--seed N] [--episodes K] [--steps T] [--out FILE]`.

MJX tasks are drawn by MuJoCo's own renderer (`mujoco.Renderer`) from the physics state of each step
(qpos/qvel copied into an `MjData`, then `mj_forward`), off screen: MUJOCO_GL=egl by default (the GPU
machine's EGL, or Mesa's software EGL on a CPU machine; osmesa also works where libOSMesa is
installed). Toy tasks are drawn as an animated trajectory figure (the task's reward map, the path so
far). The episode return so far is written on every frame. `.gif` is written with Pillow (always
there: matplotlib needs it); `.mp4` needs an ffmpeg binary (`imageio-ffmpeg` or the system's).

The rollout runs the run's own policy (deterministic, or sampled with `sample=True`) on the run's task
through the same time-limited env evaluation uses, one compiled step per environment step.
"""
from __future__ import annotations

import os
import shutil
from typing import Optional

import numpy as np

FORMATS = (".gif", ".mp4")


def _check(out: str, episodes: int, steps: Optional[int], size: tuple[int, int]) -> str:
    ext = os.path.splitext(out)[1].lower()
    if ext not in FORMATS:
        raise ValueError(f"out: {out!r} must end in {' or '.join(FORMATS)}")
    if ext == ".mp4" and _ffmpeg() is None:
        raise ValueError("out: .mp4 needs an ffmpeg binary (pip install imageio-ffmpeg, or apt install ffmpeg); "
                         "use a .gif path instead")
    if isinstance(episodes, bool) or not isinstance(episodes, int) or episodes < 1:
        raise ValueError(f"episodes: must be an integer >= 1, got {episodes!r}")
    if steps is not None and (isinstance(steps, bool) or not isinstance(steps, int) or steps < 1):
        raise ValueError(f"steps: must be an integer >= 1 or None (the task's episode length), got {steps!r}")
    w, h = size
    if not all(isinstance(v, int) and 16 <= v <= 2048 for v in (w, h)):
        raise ValueError(f"size: width and height must be integers in [16, 2048], got {size!r}")
    return ext


def _ffmpeg() -> Optional[str]:
    try:
        import imageio_ffmpeg

        return imageio_ffmpeg.get_ffmpeg_exe()
    except Exception:  # noqa: BLE001 - not installed or no binary: fall back to the system's
        return shutil.which("ffmpeg")


def rollout(agent, env, key, steps: int, sample: bool):
    """One episode of `agent` on `env` (time-limited, no auto-reset): per step the state, reward and
    done, up to `steps` steps or the episode's end."""
    import jax

    step = jax.jit(env.step)
    act = lambda obs, k: agent.act(obs, key=k, deterministic=not sample)  # noqa: E731
    k_reset, key = jax.random.split(key)
    state = jax.jit(env.reset)(k_reset)
    states, rewards = [state], []
    for _ in range(steps):
        key, k = jax.random.split(key)
        state = step(state, act(state.obs, k))
        states.append(state)
        rewards.append(float(state.reward))
        if float(state.done):
            break
    return states, rewards


def _label(frame: np.ndarray, text: str) -> np.ndarray:
    from PIL import Image, ImageDraw

    img = Image.fromarray(frame)
    draw = ImageDraw.Draw(img)
    draw.rectangle([0, 0, min(img.width, 8 + 7 * len(text)), 14], fill=(0, 0, 0))
    draw.text((4, 2), text, fill=(255, 255, 255))
    return np.asarray(img)


def mujoco_frames(task, states, rewards, size, episode: int) -> list[np.ndarray]:
    """Frames of an MJX task's episode from MuJoCo's renderer, a camera tracking the root body."""
    import mujoco  # (its OpenGL backend was chosen when envs was imported: envs._gl)

    model = task.sys.mj_model
    data = mujoco.MjData(model)
    w, h = size
    model.vis.global_.offwidth, model.vis.global_.offheight = max(w, 640), max(h, 480)
    renderer = mujoco.Renderer(model, height=h, width=w)
    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_TRACKING
    cam.trackbodyid, cam.distance, cam.elevation, cam.azimuth = 1, 3.5, -15.0, 90.0
    frames, ret = [], 0.0
    for t, state in enumerate(states):
        ps = state.pipeline_state
        data.qpos[:] = np.asarray(ps.qpos)
        data.qvel[:] = np.asarray(ps.qvel)
        mujoco.mj_forward(model, data)
        renderer.update_scene(data, camera=cam)
        ret += rewards[t - 1] if t > 0 else 0.0
        frames.append(_label(renderer.render(), f"episode {episode} step {t} return {ret:.1f}"))
    renderer.close()
    return frames


def toy_frames(env, states, rewards, size, episode: int) -> list[np.ndarray]:
    """Frames of a toy task's episode: the task's reward map and the path so far."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from nfsac_jax import plots

    w, h = size
    path = np.stack([np.asarray(s.pipeline_state) for s in states])
    fig, ax = plt.subplots(figsize=(w / 100, h / 100), dpi=100)
    plots.draw_env(env.unwrapped, ax)
    line, = ax.plot([], [], "-", color="white", lw=1.5)
    dot, = ax.plot([], [], "o", color="red", ms=4)
    frames, ret = [], 0.0
    for t in range(len(states)):
        line.set_data(path[: t + 1, 0], path[: t + 1, 1])
        dot.set_data(path[t : t + 1, 0], path[t : t + 1, 1])
        ret += rewards[t - 1] if t > 0 else 0.0
        fig.canvas.draw()
        img = np.asarray(fig.canvas.buffer_rgba())[..., :3].copy()
        frames.append(_label(img, f"episode {episode} step {t} return {ret:.1f}"))
    plt.close(fig)
    return frames


def write(frames: list[np.ndarray], out: str, fps: int) -> None:
    """frames (uint8 [H, W, 3]) -> a .gif (Pillow) or .mp4 (ffmpeg), written to a temporary name first."""
    ext = os.path.splitext(out)[1].lower()
    os.makedirs(os.path.dirname(os.path.abspath(out)), exist_ok=True)
    tmp = out + ".tmp" + ext
    if ext == ".gif":
        from PIL import Image

        imgs = [Image.fromarray(f) for f in frames]
        imgs[0].save(tmp, save_all=True, append_images=imgs[1:], duration=max(1, round(1000 / fps)), loop=0)
    else:
        import subprocess

        h, w = frames[0].shape[:2]
        cmd = [_ffmpeg(), "-y", "-loglevel", "error", "-f", "rawvideo", "-pix_fmt", "rgb24", "-s", f"{w}x{h}",
               "-r", str(fps), "-i", "-", "-an", "-vcodec", "libx264", "-pix_fmt", "yuv420p",
               "-vf", "pad=ceil(iw/2)*2:ceil(ih/2)*2", tmp]
        subprocess.run(cmd, input=b"".join(np.ascontiguousarray(f).tobytes() for f in frames), check=True)
    os.replace(tmp, out)


def render_run(run_dir: str, out: Optional[str] = None, seed: int = 0, episodes: int = 1,
               steps: Optional[int] = None, sample: bool = False, size=(320, 240), fps: int = 30,
               key: int = 0) -> dict:
    """Write a video of seed `seed` of a run; returns {"path", "frames", "returns"}."""
    import jax

    import envs
    from nfsac_jax.runner import run_config, load

    size = tuple(size)
    out = out or os.path.join(os.fspath(run_dir), f"seed{seed}.gif")
    _check(out, episodes, steps, size)
    cfg = run_config(run_dir)
    if envs.host.is_host(cfg.env):  # gymnasium draws its own scenes; not wired here
        raise ValueError(f"run_dir: {os.fspath(run_dir)!r} trained the host task {cfg.env!r}; nfsac render draws "
                         f"MJX and toy tasks only ({', '.join(envs.names())})")
    agent = load(run_dir, seed=seed)  # checks the folder and the seed
    env = envs.make(cfg.env, episode_length=cfg.episode_length)
    steps = steps or env.episode_length
    toy = cfg.env in envs.TOY_TASKS
    frames, returns = [], []
    for ep, k in enumerate(jax.random.split(jax.random.PRNGKey(key), episodes)):
        states, rewards = rollout(agent, env, k, steps, sample)
        draw = toy_frames if toy else mujoco_frames
        frames += draw(env if toy else env.unwrapped, states, rewards, size, ep)
        returns.append(float(np.sum(rewards)))
    write(frames, out, fps)
    return {"path": out, "frames": len(frames), "returns": returns}
