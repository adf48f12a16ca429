"""vcep-mj: replay-buffer capacity studies for DDPG path planning in MuJoCo.

Importing the package registers the Gymnasium environments ``vcep_mj/PathPlanning-v0`` (the paper's
observation) and ``vcep_mj/PathPlanning-v1`` (9 rays over +-90 degrees and the previous action); it imports
neither MuJoCo nor torch (modules that use MuJoCo choose its GL backend first: `vcep_mj._mj`).
"""

import gymnasium as gym

__version__ = "0.1.0"

ENV_ID = "vcep_mj/PathPlanning-v0"
ENV_V1_ID = "vcep_mj/PathPlanning-v1"
V1_OBSERVATION = {"n_rays": 9, "ray_angle_deg": 90.0, "previous_action": True}
"""What v1 sees beyond v0 (env arguments)."""
MAX_EPISODE_STEPS = 500

if ENV_ID not in gym.registry:
    gym.register(id=ENV_ID, entry_point="vcep_mj.env:PathPlanningEnv", max_episode_steps=MAX_EPISODE_STEPS)
if ENV_V1_ID not in gym.registry:
    gym.register(
        id=ENV_V1_ID,
        entry_point="vcep_mj.env:PathPlanningEnv",
        max_episode_steps=MAX_EPISODE_STEPS,
        kwargs=V1_OBSERVATION,
    )
