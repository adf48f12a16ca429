"""vcep-mj: replay-buffer capacity studies for DDPG path planning in MuJoCo.

Importing the package registers the Gymnasium environment ``vcep_mj/PathPlanning-v0``; it imports
neither MuJoCo nor torch (modules that use MuJoCo choose its GL backend first: `vcep_mj._mj`).
"""

import gymnasium as gym

__version__ = "0.1.0"

ENV_ID = "vcep_mj/PathPlanning-v0"
MAX_EPISODE_STEPS = 500

if ENV_ID not in gym.registry:
    gym.register(id=ENV_ID, entry_point="vcep_mj.env:PathPlanningEnv", max_episode_steps=MAX_EPISODE_STEPS)
