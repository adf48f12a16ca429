"""vcep-mj: replay-buffer capacity studies for DDPG path planning in MuJoCo.

Importing the package registers the Gymnasium environments ``vcep_mj/PathPlanning-v0`` (the paper's
observation), ``vcep_mj/PathPlanning-v1`` (9 rays over +-90 degrees and the previous action) and
``vcep_mj/PathPlanning-v2`` (v1 and the bearing of the shortest path around the boxes), each with
its native vector env for `gymnasium.make_vec(id, num_envs=K)` (`vcep_mj.vector_env`: K envs stepped
as one). It imports neither MuJoCo nor torch (modules that use MuJoCo choose its GL backend
first: `vcep_mj._mj`).
"""

import gymnasium as gym

__version__ = "0.1.0"

ENV_ID = "vcep_mj/PathPlanning-v0"
ENV_V1_ID = "vcep_mj/PathPlanning-v1"
V1_OBSERVATION = {"n_rays": 9, "ray_angle_deg": 90.0, "previous_action": True}
"""What v1 sees beyond v0 (env arguments)."""
ENV_V2_ID = "vcep_mj/PathPlanning-v2"
V2_OBSERVATION = {**V1_OBSERVATION, "path_guidance": True}
"""What v2 sees beyond v0: v1's sensors and the known map's path bearing (env arguments)."""
MAX_EPISODE_STEPS = 500

for _id, _kwargs in ((ENV_ID, {}), (ENV_V1_ID, V1_OBSERVATION), (ENV_V2_ID, V2_OBSERVATION)):
    if _id not in gym.registry:
        gym.register(
            id=_id,
            entry_point="vcep_mj.env:PathPlanningEnv",
            vector_entry_point="vcep_mj.vector_env:PathPlanningVectorEnv",
            max_episode_steps=MAX_EPISODE_STEPS,
            kwargs=_kwargs,
        )
