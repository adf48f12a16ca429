"""The paper's section II obstacle-avoidance rules as a scripted policy, plus turning to the goal.

The paper's rules, for a reading d of each ray (left-front, front, right-front):
  1) d < d_min: collision (the env handles it);
  2) d_min < d < d_max, the obstacle is seen:
     a) in front only: turn left or right (here: toward the goal's side);
     b) left-front or right-front only: go straight;
     c) left-front and front: turn right;
     d) right-front and front: turn left;
  3) d > d_max: ignored.
The paper does not say what to do with no obstacle in sight; we turn toward the goal. All three
rays seeing something is not covered either; we turn to the side with more room. Rule b) alone
drives the robot along a box corner into d_min, so below `side_margin_fraction` of d_max a side
reading turns the robot away from that side (our addition).

"Seen" uses `react_fraction` of the sensor range (default 0.6 of d_max): with the full range the
rules fire on walls that are still far away and the robot never gets to its goal.
"""

from __future__ import annotations

import math

import numpy as np

SENSORS = {"n_rays": 3, "ray_angle_deg": 45.0, "previous_action": False, "path_guidance": False, "history": 1}
"""The env arguments of the observation the rules read (the paper's: `PathPlanning-v0`); compare a
learned policy with other sensors against the rules on the same layouts and seeds with these."""
GUIDED_SENSORS = {**SENSORS, "path_guidance": True}
"""The paper's observation and the bearing of the known map's shortest path (`(8,)`): the rules
steer toward that bearing instead of the goal's, the baseline of a policy with `path_guidance`."""


class ScriptedPolicy:
    """`policy(obs) -> action` for `PathPlanningEnv` observations; deterministic.

    It keeps one bit of state: while the front ray stays blocked it keeps turning the way it chose
    first (without it, "turn toward the goal" flips sign every step and the robot drives into the
    box). Call `reset()` at the start of each episode.

    It reads the paper's observation (`SENSORS`, shape `(6,)`) or that with the path bearing
    (`GUIDED_SENSORS`, `(8,)`): then "turn toward the goal" turns toward the shortest path's
    bearing instead, and the rules follow the known map's plan around the walls.
    """

    def __init__(self, react_fraction: float = 0.6, side_margin_fraction: float = 0.25, goal_gain: float = 2.0) -> None:
        if not 0 < react_fraction <= 1:
            raise ValueError(f"react_fraction must be in (0, 1], got {react_fraction!r}")
        if not 0 <= side_margin_fraction <= react_fraction:
            raise ValueError(f"side_margin_fraction must be in [0, react_fraction], got {side_margin_fraction!r}")
        self.side_margin_fraction = side_margin_fraction
        self.react_fraction = react_fraction
        self.goal_gain = goal_gain
        self._avoid_turn = 0.0

    def reset(self) -> None:
        self._avoid_turn = 0.0

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        if np.shape(obs) not in ((6,), (8,)):
            raise ValueError(
                f"the scripted rules read the paper's observation of shape (6,) (3 rays, goal distance, "
                f"sin and cos of its bearing: env arguments {SENSORS}), or (8,) with the path bearing "
                f"({GUIDED_SENSORS}), got shape {np.shape(obs)}"
            )
        left, front, right = (float(v) < self.react_fraction for v in obs[:3])
        s, c = (obs[6], obs[7]) if len(obs) == 8 else (obs[4], obs[5])
        bearing = math.atan2(float(s), float(c))
        if front and left and right:
            turn = 1.0 if obs[0] > obs[2] else -1.0
        elif front and left:
            turn = -1.0
        elif front and right:
            turn = 1.0
        elif front:
            if self._avoid_turn == 0.0:
                if obs[0] != obs[2]:
                    self._avoid_turn = 1.0 if obs[0] > obs[2] else -1.0
                else:
                    self._avoid_turn = 1.0 if bearing >= 0 else -1.0
            turn = self._avoid_turn
        elif left or right:
            turn = 0.0
            if obs[0] < self.side_margin_fraction:
                turn = -1.0
            elif obs[2] < self.side_margin_fraction:
                turn = 1.0
        else:
            turn = float(np.clip(self.goal_gain * bearing, -1.0, 1.0))
        if not front:
            self._avoid_turn = 0.0
        return np.array([turn], dtype=np.float32)
