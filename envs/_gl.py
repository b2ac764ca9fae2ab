"""MuJoCo's OpenGL backend, chosen before MuJoCo is first imported (it reads MUJOCO_GL then)."""
from __future__ import annotations

import ctypes.util
import os


def default_mujoco_gl(find_library=ctypes.util.find_library) -> str | None:
    """Set MUJOCO_GL=egl (off-screen rendering, so `nfsac render` works without a display) unless the
    user chose a backend or the machine has no EGL library; return the value in force (None: unset).
    Without libEGL, MUJOCO_GL=egl would make `import mujoco` itself fail (PyOpenGL raises an
    AttributeError that MuJoCo does not catch), and with it every MJX task and training run: unset,
    MuJoCo imports with its default backend and only rendering needs one chosen (e.g. osmesa)."""
    if "MUJOCO_GL" not in os.environ and find_library("EGL"):
        os.environ["MUJOCO_GL"] = "egl"
    return os.environ.get("MUJOCO_GL")
