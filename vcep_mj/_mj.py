"""`import mujoco`, with the offscreen GL backend chosen first. Every vcep-mj module that needs
MuJoCo imports it from here (`from vcep_mj._mj import mujoco`).

`step_sensing_last` is the env's physics step: `frame_skip` substeps with the sensors computed in
the last one only.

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

_NO_SENSORS = int(mujoco.mjtDisableBit.mjDSBL_SENSOR)


def step_sensing_last(model: mujoco.MjModel, data: mujoco.MjData, nstep: int) -> None:
    """`mujoco.mj_step(model, data, nstep)` with the sensor stage switched off in all but the last
    substep: the state it leaves is the same bit for bit (no sensor feeds back into the dynamics),
    and so is `data.sensordata`, which is all the env reads and only after the last substep. The
    rangefinders cast one ray per sensor against every geom in each substep they run: a small share
    of this scene's physics (`scripts/bench_env.py`: this step is 2% faster at 3 rays, 4% at 9)."""
    if nstep > 1:
        flags = model.opt.disableflags
        model.opt.disableflags = flags | _NO_SENSORS
        try:
            mujoco.mj_step(model, data, nstep - 1)
        finally:
            model.opt.disableflags = flags
    mujoco.mj_step(model, data)


__all__ = ["mujoco", "default_gl_backend", "step_sensing_last"]
