"""`import mujoco`, with the offscreen GL backend chosen first. Every vcep-mj module that needs
MuJoCo imports it from here (`from vcep_mj._mj import mujoco`).

MuJoCo reads `MUJOCO_GL` once, when it is first imported. Unless the user set it, vcep-mj uses EGL
(headless machines, CI; Mesa renders in software where there is no GPU), or, without libEGL,
`disable` (rendering off: `import mujoco` would otherwise fail outright). Nothing happens at
`import vcep_mj`: only when a module that uses MuJoCo is imported.
"""

from __future__ import annotations

import ctypes.util
import os


def default_gl_backend() -> str:
    """`egl` where libEGL is installed, else `disable`."""
    return "egl" if ctypes.util.find_library("EGL") else "disable"


if "MUJOCO_GL" not in os.environ:
    os.environ["MUJOCO_GL"] = default_gl_backend()

import mujoco  # noqa: E402

__all__ = ["mujoco", "default_gl_backend"]
