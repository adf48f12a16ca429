"""vcep-mj: replay-buffer capacity studies for DDPG path planning in MuJoCo.

Importing the package registers the Gymnasium environment ``vcep_mj/PathPlanning-v0``.
"""

import ctypes.util
import os

# Offscreen rendering through EGL by default (headless machines, CI); MuJoCo reads this when it is
# first imported. Without libEGL, rendering is disabled instead: `import mujoco` would fail outright.
if "MUJOCO_GL" not in os.environ:
    os.environ["MUJOCO_GL"] = "egl" if ctypes.util.find_library("EGL") else "disable"

import gymnasium as gym  # noqa: E402

__version__ = "0.1.0"

ENV_ID = "vcep_mj/PathPlanning-v0"
MAX_EPISODE_STEPS = 500

if ENV_ID not in gym.registry:
    gym.register(id=ENV_ID, entry_point="vcep_mj.env:PathPlanningEnv", max_episode_steps=MAX_EPISODE_STEPS)
