"""The path-planning world of the paper as a MuJoCo differential-drive Gymnasium environment."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from vcep_mj._mj import mujoco, step_sensing_last
from vcep_mj.layouts import (
    NAMED_LAYOUTS,
    GeodesicField,
    Layout,
    RandomLayoutSpec,
    check_layout,
    check_path_clearance,
    descent_bearing,
    has_turn_room,
    is_layout_file,
    is_real_number,
    random_layout,
    resolve_layout_name,
)
from vcep_mj.scene import (
    DEFAULT_SCENE,
    MAX_RAY_ANGLE_DEG,
    MODELS_DIR,
    RANGE_SENSORS,
    RAY_SITES,
    Scene,
    SceneBuilder,
    draw_rays,
)

__all__ = [
    "PathPlanningEnv",
    "RewardWeights",
    "COLLISION_MODES",
    "DEFAULT_SCENE",
    "MODELS_DIR",
    "RAY_SITES",
    "RANGE_SENSORS",
]

COLLISION_MODES = ("respawn", "terminate")
TRACKED_SHARE = 0.9
"""Share of a wheel servo's range (ctrlrange x wheel radius: 1 m/s) the env lets a wheel use; up to it
the tests measure forward speed within 5% and turn rate within 10% of the commands."""


MAX_HISTORY = 16
"""Most observations `history` stacks."""
PROGRESS_METRICS = ("euclidean", "geodesic")
"""What the progress reward measures: the straight goal distance (the paper's), or the path length
around the boxes (`layouts.GeodesicField`), which pays a detour that the straight distance charges."""


def check_collision_mode(mode: str) -> None:
    """ValueError unless `mode` is one of COLLISION_MODES."""
    if mode not in COLLISION_MODES:
        raise ValueError(f"collision must be one of {list(COLLISION_MODES)}, got {mode!r}")


@dataclass(frozen=True)
class RewardWeights:
    """Weights of the reward terms (see `PathPlanningEnv`); finite real numbers only."""

    progress: float = 5.0
    """Reward per metre of goal distance gained in a step."""
    goal_bonus: float = 10.0
    """Reward on reaching the goal."""
    collision_penalty: float = 5.0
    """Penalty (subtracted) on a collision."""
    step_cost: float = 0.01
    """Penalty (subtracted) every step."""

    def __post_init__(self) -> None:
        for name in ("progress", "goal_bonus", "collision_penalty", "step_cost"):
            value = getattr(self, name)
            if not (is_real_number(value) and math.isfinite(value)):
                raise ValueError(f"reward weight {name} must be a finite number, got {value!r}")


class PathPlanningEnv(gym.Env):
    """Reach a goal in a walled arena of box obstacles, steering a differential-drive robot.

    ## Description
    The world of "Path planning based on improved DDPG" rebuilt in MuJoCo. A two-wheeled robot with a
    passive ball caster drives at a constant forward speed; the policy only steers. It senses the
    obstacles through three MuJoCo `rangefinder` rays (left-front, front, right-front) of range
    `d_max`, and knows the goal's distance and bearing. A range below `d_min` is a collision, as is
    real contact between the robot and a box or wall. `PathPlanning-v1` sees more: 9 rays over
    +-90 degrees and its previous action (see Version History). Models: `models/robot.xml`,
    `models/scene.xml`.

    ## Action Space
    `Box(-1, 1, (1,), float32)`: the turn-rate command, as a fraction of `max_yaw_rate`. Positive
    turns left (counter-clockwise seen from above). Each wheel's velocity servo gets the rate of
    differential-drive kinematics, `v -/+ omega * track / 2` over the wheel radius, and the physics
    runs `frame_skip` steps. Values outside [-1, 1] are clipped; NaN, inf, a shape other than
    `(1,)` or `()`, or anything but real numbers (a string, bool, complex, None) raise `ValueError`.

    ## Observation Space
    `Box(float32, (n_rays + 3 [+ 1] [+ 2],))`; with the defaults (`PathPlanning-v0`, the paper) `(6,)`:

    | index | observation                                | min | max | unit                          |
    |-------|--------------------------------------------|-----|-----|-------------------------------|
    | 0     | left-front range (`+ray_angle_deg`)        | 0   | 1   | fraction of `d_max`; miss = 1 |
    | 1     | front range                                | 0   | 1   | fraction of `d_max`; miss = 1 |
    | 2     | right-front range (`-ray_angle_deg`)       | 0   | 1   | fraction of `d_max`; miss = 1 |
    | 3     | distance from robot centre to goal         | 0   | 1   | fraction of the arena diagonal|
    | 4     | sin of goal bearing in the robot frame     | -1  | 1   | (bearing > 0: goal on the left)|
    | 5     | cos of goal bearing in the robot frame     | -1  | 1   |                               |
    | 6     | the previous action (`previous_action=True`)| -1 | 1   | as the action; 0 after reset  |
    | last 2| sin, cos of the path bearing (`path_guidance=True`) | -1 | 1 | robot frame, as 4 and 5 |

    With `n_rays` = n other than 3, indices 0 .. n-1 are the n ranges from left to right, evenly
    spread from `+ray_angle_deg` to `-ray_angle_deg` (one ray: straight ahead), and the goal
    distance, sin and cos follow at n, n+1, n+2 (the previous action at n+3). With
    `path_guidance`, the last two values are the bearing of the shortest path around the boxes
    (the direction in which the layout's `GeodesicField` falls fastest at the robot,
    `layouts.descent_bearing`; the goal's own bearing where the field is flat, at the goal): the
    map-aware direction that a global planner on the known map hands a local controller, so that
    the policy needs no memory to leave a dead end (`PathPlanning-v2`). Ranges are measured
    from the sensor mast at the front of the chassis, at 0.1 m height. With `history` = H > 1 the
    observation is the last H such frames (`frame_size` values each), newest first: `(H *
    frame_size,)`; after a reset every slot holds the first frame.

    ## Rewards
    `r = progress * (d_prev - d) + goal_bonus * reached - collision_penalty * collided - step_cost`
    with `d` the goal distance in metres; with `progress_metric="geodesic"`, `d` is instead the length
    of the shortest path around the boxes from the robot to the goal (`layouts.GeodesicField`: a
    grid path, 0.1 m cells, boxes grown by 0.1 m), so that driving along a wall towards its gap earns
    what the straight distance would charge (the distance reward of PointNav in Habitat, Savva et al.
    2019). The observation keeps the straight distance. On a respawn, `d` is the distance after the
    jump back to the start, so the progress term charges the progress lost: over an episode the
    progress terms sum to `progress * (d_start - d_end)` (potential-based shaping, Ng et al. 1999),
    and driving toward the goal, crashing and driving again cannot earn more than reaching it. (An
    earlier draft that zeroed this term on a respawn was exploited exactly that way.) Each term is
    in `info["reward_terms"]`.

    ## Starting State
    The robot stands at the layout's start pose (x, y, yaw), already rolling at `forward_speed`.
    With `start_noise_m` / `start_noise_yaw_deg` > 0 the pose is moved by a uniform draw from
    `self.np_random` at each reset (at most that far in x, y and yaw); a respawn returns to the
    episode's pose.

    ## Episode End
    - Terminated with `info["is_success"] = True` when the robot centre is within `goal_radius` of
      the goal.
    - On a collision: `collision="respawn"` (the paper's behaviour) applies the penalty and puts the
      robot back at its start pose, and the episode goes on; `collision="terminate"` ends it.
    - Truncated by the time limit of the registration (`max_episode_steps`, 500 steps = 50 s).

    `info` also holds `collided`, `collisions` (count this episode), `ranges_m`, `goal_distance_m`,
    `position` (x, y), `yaw` and `layout` (name).

    ## Arguments
    | argument        | default     | meaning                                                        |
    |-----------------|-------------|----------------------------------------------------------------|
    | `layout`        | `"default"` | `"default"` (from the scene file), a name in `NAMED_LAYOUTS`,  |
    |                 |             | `"random"` (drawn at each reset), a `Layout`/dict, or a path   |
    |                 |             | to a .json/.toml layout file (`Layout.from_file`)              |
    | `random_spec`   | defaults    | `RandomLayoutSpec` (or its dict): what `"random"` draws        |
    | `collision`     | `"respawn"` | `"respawn"` or `"terminate"`                                  |
    | `forward_speed` | 0.5         | commanded forward speed (m/s), > 0                             |
    | `max_yaw_rate`  | 1.5         | turn rate (rad/s) at action 1, > 0; with `forward_speed`, a    |
    |                 |             | wheel's speed `v + omega * track / 2` must stay within 0.9 m/s |
    |                 |             | (90% of ctrlrange 25 rad/s x radius 0.04 m), what it tracks    |
    | `d_min`         | 0.1         | danger distance (m): a ray below it is a collision             |
    | `d_max`         | 1.5         | sensor range (m), > d_min                                      |
    | `ray_angle_deg` | 45          | angle of the outermost rays from the heading, in (0, 90]       |
    | `n_rays`        | 3           | rangefinder rays, 1 to 64 (3: the paper's left, front, right)  |
    | `previous_action` | False     | append the previous action to the observation                  |
    | `path_guidance` | False       | append the bearing of the shortest path around the boxes       |
    | `history`       | 1           | observations stacked, newest first, 1 to 16 (1: the last only)  |
    | `goal_radius`   | the scene's | success radius (m), > 0; default: the `goal` site's radius (0.25) |
    | `frame_skip`    | 10          | physics steps per action (timestep 0.01 s: control at 10 Hz)   |
    | `start_noise_m` | 0           | uniform start-position jitter (m) per axis at reset, >= 0      |
    | `start_noise_yaw_deg` | 0     | uniform start-yaw jitter (degrees) at reset, >= 0              |
    | `reward`        | defaults    | `RewardWeights`                                                |
    | `progress_metric` | `"euclidean"` | `"euclidean"` or `"geodesic"`: what the progress term measures |
    | `path_clearance_m` | 0          | soft clearance (m) of the path (bearing and geodesic progress):  |
    |                 |             | 0 (off) or in (0.1, 1]; within it of a box or wall, a metre of |
    |                 |             | path costs more (`GeodesicField`), so the path keeps away      |
    | `path_clearance_cost` | 1     | extra cost per metre at the hard 0.1 m margin, >= 0            |
    | `model_path`    | scene.xml   | MJCF scene; it must hold the robot, goal and sensors by name   |
    | `render_mode`   | None        | `"rgb_array"`                                                  |
    | `width/height`  | 320 x 240   | frame size in pixels                                           |
    | `camera`        | `"top"`     | `"top"`, `"follow"` or any camera of the scene                 |

    `reset(options={"layout": ..., "start": (x, y, yaw), "goal": (x, y)})` overrides the layout, the
    start pose or the goal for the episodes that follow (until another override). A layout given
    here or to the constructor is checked: start and goal inside the arena and clear of every box
    (by the robot's clearance), and joined by a collision-free path; else `ValueError`.

    ## Version History
    - v2: v1 and the bearing of the shortest path around the boxes (`path_guidance`, `(15,)`): the
      policy is told which way the known map's shortest path leaves, and steers and avoids on its
      own sensors (docs/LEARNING.md has the ablation). Physics, reward and ends as in v0.
    - v1: 9 rays evenly over +-90 degrees and the previous action in the observation (`(13,)`):
      the best of the sensors tried in the ablation of docs/LEARNING.md (success on fresh layouts of
      the training world 0.65, against 0.43 with v0's three rays). Physics, reward and ends as in
      v0 (a range below `d_min` on any ray is a collision).
    - v0: first version (the paper's observation).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(
        self,
        layout: str | Layout | dict[str, Any] = "default",
        collision: str = "respawn",
        forward_speed: float = 0.5,
        max_yaw_rate: float = 1.5,
        d_min: float = 0.1,
        d_max: float = 1.5,
        ray_angle_deg: float = 45.0,
        n_rays: int = 3,
        previous_action: bool = False,
        path_guidance: bool = False,
        history: int = 1,
        goal_radius: float | None = None,
        frame_skip: int = 10,
        start_noise_m: float = 0.0,
        start_noise_yaw_deg: float = 0.0,
        random_spec: RandomLayoutSpec | dict[str, Any] | None = None,
        reward: RewardWeights | None = None,
        progress_metric: str = "euclidean",
        path_clearance_m: float = 0.0,
        path_clearance_cost: float = 1.0,
        model_path: str | Path | None = None,
        render_mode: str | None = None,
        width: int = 320,
        height: int = 240,
        camera: str = "top",
    ) -> None:
        for name, value in (
            ("forward_speed", forward_speed),
            ("max_yaw_rate", max_yaw_rate),
            ("d_max", d_max),
            ("goal_radius", 1.0 if goal_radius is None else goal_radius),
        ):
            if not (is_real_number(value) and math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a finite number > 0, got {value!r}")
        if not (math.isfinite(d_min) and d_min >= 0):
            raise ValueError(f"d_min must be a finite number >= 0, got {d_min!r}")
        if d_min >= d_max:
            raise ValueError(f"d_min must be smaller than d_max, got d_min={d_min} >= d_max={d_max}")
        for name, value in (("start_noise_m", start_noise_m), ("start_noise_yaw_deg", start_noise_yaw_deg)):
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")
        if not (0 < ray_angle_deg <= MAX_RAY_ANGLE_DEG):
            raise ValueError(f"ray_angle_deg must be in (0, {MAX_RAY_ANGLE_DEG:g}], got {ray_angle_deg!r}")
        check_collision_mode(collision)
        if progress_metric not in PROGRESS_METRICS:
            raise ValueError(f"progress_metric must be one of {list(PROGRESS_METRICS)}, got {progress_metric!r}")
        if int(frame_skip) != frame_skip or frame_skip < 1:
            raise ValueError(f"frame_skip must be an integer >= 1, got {frame_skip!r}")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or one of {self.metadata['render_modes']}, got {render_mode!r}")
        if width < 16 or height < 16:
            raise ValueError(f"frame size must be at least 16 x 16 pixels, got {width} x {height}")

        self.collision = collision
        self.forward_speed = float(forward_speed)
        self.max_yaw_rate = float(max_yaw_rate)
        self.d_min = float(d_min)
        self.d_max = float(d_max)
        self.ray_angle_deg = float(ray_angle_deg)
        self.frame_skip = int(frame_skip)
        self.start_noise_m = float(start_noise_m)
        self.start_noise_yaw = math.radians(start_noise_yaw_deg)
        self.weights = reward or RewardWeights()
        self.progress_metric = progress_metric
        check_path_clearance(path_clearance_m, path_clearance_cost)
        self.path_clearance_m = float(path_clearance_m)
        self.path_clearance_cost = float(path_clearance_cost)
        self._field: GeodesicField | None = None  # geodesic progress or path guidance: per layout
        if isinstance(random_spec, dict):
            random_spec = RandomLayoutSpec(
                **{k: tuple(v) if isinstance(v, list) else v for k, v in random_spec.items()}
            )
        self.random_spec = random_spec or RandomLayoutSpec()
        self.render_mode = render_mode
        self.width, self.height, self.camera = int(width), int(height), camera

        if not isinstance(previous_action, (bool, np.bool_)):
            raise ValueError(f"previous_action must be True or False, got {previous_action!r}")
        self.previous_action = bool(previous_action)
        if not isinstance(path_guidance, (bool, np.bool_)):
            raise ValueError(f"path_guidance must be True or False, got {path_guidance!r}")
        self.path_guidance = bool(path_guidance)
        if isinstance(history, bool) or not isinstance(history, (int, np.integer)) or not 1 <= history <= MAX_HISTORY:
            raise ValueError(f"history must be an integer in [1, {MAX_HISTORY}], got {history!r}")
        self.history = int(history)
        self.builder = SceneBuilder(model_path, self.ray_angle_deg, n_rays)
        self.n_rays = len(self.builder.ray_angles_deg)
        self.model_path = self.builder.model_path
        wheel_limit = TRACKED_SHARE * self.builder.wheel_speed_limit_m_s
        needed = self.forward_speed + self.max_yaw_rate * self.builder.track_m / 2
        if needed > wheel_limit + 1e-9:
            raise ValueError(
                f"forward_speed + max_yaw_rate * track / 2 = {needed:.3g} m/s exceeds the {wheel_limit:.3g} m/s "
                f"a wheel servo follows ({TRACKED_SHARE:.0%} of its ctrlrange times the wheel radius, "
                f"{str(self.model_path)!r}): the robot could not track forward_speed={forward_speed!r}, "
                f"max_yaw_rate={max_yaw_rate!r}"
            )
        self.goal_radius = self.builder.goal_radius_m if goal_radius is None else float(goal_radius)
        self.turn_radius_m = self.forward_speed / self.max_yaw_rate  # the tightest turn (m)
        self.default_layout = self.builder.default_layout
        self.arena_half_m = self.builder.arena_half_m
        self.arena_diagonal_m = 2.0 * math.sqrt(2.0) * self.arena_half_m
        self.control_dt = self.builder.timestep * self.frame_skip
        self.metadata = {**self.metadata, "render_fps": round(1.0 / self.control_dt)}

        self._layout_arg = self._resolve_layout_arg(layout)
        self.scene: Scene | None = None
        self._renderer: mujoco.Renderer | None = None
        self._scene_option = mujoco.MjvOption()
        # The env draws its own rays (coloured by reading); MuJoCo's own ray lines would double them.
        self._scene_option.flags[mujoco.mjtVisFlag.mjVIS_RANGEFINDER] = False
        self._start_override: tuple[float, float, float] | None = None
        self._goal_override: tuple[float, float] | None = None
        first = self.default_layout if self._layout_arg == "random" else self._layout_arg
        self._set_layout(first)  # type: ignore[arg-type]

        self.action_space = spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32)
        low = np.array(
            [0.0] * self.n_rays + [0, -1, -1] + [-1] * self.previous_action + [-1, -1] * self.path_guidance,
            dtype=np.float32,
        )
        self.frame_size = len(low)  # one observation; `history` of them are stacked
        low = np.tile(low, self.history)
        self.observation_space = spaces.Box(low, np.ones(low.shape, dtype=np.float32), dtype=np.float32)
        self._frames = np.zeros(low.shape, dtype=np.float32)
        self._prev_potential = 0.0
        self._prev_action = 0.0
        self._collisions = 0

    @property
    def model(self) -> mujoco.MjModel:
        """The compiled model of the current layout (rebuilt when the boxes change)."""
        assert self.scene is not None
        return self.scene.model

    @property
    def data(self) -> mujoco.MjData:
        assert self.scene is not None
        return self.scene.data

    # ----------------------------------------------------------------------------- layouts
    def _resolve_layout_arg(self, layout: str | Layout | dict[str, Any]) -> Layout | str:
        if isinstance(layout, str):
            resolve_layout_name(layout)
            if layout == "random":
                return "random"
            if is_layout_file(layout):
                resolved = Layout.from_file(layout)
            else:
                resolved = self.default_layout if layout == "default" else NAMED_LAYOUTS[layout]
        else:
            resolved = Layout.from_dict(layout)
        check_layout(resolved, self.arena_half_m, require_path=True)
        return resolved

    def _set_layout(self, layout: Layout) -> None:
        """Make `layout` current, recompiling the model only if its boxes changed."""
        if self.scene is None or layout.boxes != self.scene.boxes:
            self.scene = self.builder.build(layout.boxes)
            if self._renderer is not None:  # a renderer is bound to its model
                self._renderer.close()
                self._renderer = None
        if (self.progress_metric == "geodesic" or self.path_guidance) and (
            self._field is None or (layout.boxes, layout.goal) != (self.layout.boxes, self.layout.goal)
        ):
            self._field = GeodesicField.of(
                layout,
                self.arena_half_m,
                path_clearance_m=self.path_clearance_m,
                path_clearance_cost=self.path_clearance_cost,
            )
        self.layout = layout
        self.scene.model.site_pos[self.scene.goal_site, :2] = layout.goal

    # ---------------------------------------------------------------------------------- gym API
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        options = dict(options or {})
        unknown = set(options) - {"layout", "start", "goal"}
        if unknown:
            raise ValueError(f"unknown reset options {sorted(unknown)}; allowed: layout, start, goal")
        if "layout" in options:
            self._layout_arg = self._resolve_layout_arg(options["layout"])
            self._start_override = self._goal_override = None
        if "start" in options:
            self._start_override = _pose(options["start"], 3, "start")
        if "goal" in options:
            self._goal_override = _pose(options["goal"], 2, "goal")  # type: ignore[assignment]

        if self._layout_arg == "random":
            spec, turn = self.random_spec, self.turn_radius_m
            layout = random_layout(self.np_random, self.arena_half_m, spec, turn_radius_m=turn)
        else:
            layout = self._layout_arg  # type: ignore[assignment]
        if self._start_override or self._goal_override:
            layout = Layout(
                layout.boxes, self._start_override or layout.start, self._goal_override or layout.goal, layout.name
            )
            check_layout(layout, self.arena_half_m, require_path=True)
        if self.start_noise_m or self.start_noise_yaw:
            layout = self._jitter_start(layout)
        self._set_layout(layout)

        mujoco.mj_resetData(self.model, self.data)
        self._place_robot()
        self._collisions = 0
        self._prev_action = 0.0
        self._prev_potential = self._potential(self._goal_distance())
        obs, ranges, distance = self._observe()
        self._frames = np.tile(obs, self.history)
        return self._frames.copy(), self._info(ranges, distance, collided=False)

    def _jitter_start(self, layout: Layout) -> Layout:
        """The start pose moved uniformly by up to start_noise_m in x and y and start_noise_yaw in
        yaw, redrawn until the robot clears every box (the respawn pose of this episode) and, for a
        `"random"` layout drawn with `turn_room`, until the moved start keeps its turn room."""
        x, y, yaw = layout.start
        turn_room = self._layout_arg == "random" and self.random_spec.turn_room
        for _ in range(100):
            dx, dy = self.np_random.uniform(-self.start_noise_m, self.start_noise_m, size=2)
            dyaw = self.np_random.uniform(-self.start_noise_yaw, self.start_noise_yaw)
            moved = Layout(layout.boxes, (x + dx, y + dy, yaw + dyaw), layout.goal, layout.name)
            try:
                check_layout(moved, self.arena_half_m)
            except ValueError:
                continue
            if turn_room and not has_turn_room(moved, self.arena_half_m, self.turn_radius_m):
                continue
            return moved
        return layout

    def step(self, action):
        command = self._validate_action(action)
        self._prev_action = command
        s = self.scene
        assert s is not None
        omega = command * self.max_yaw_rate
        half = 0.5 * omega * s.track
        s.data.ctrl[s.actuators[0]] = (self.forward_speed - half) / s.wheel_radius
        s.data.ctrl[s.actuators[1]] = (self.forward_speed + half) / s.wheel_radius
        step_sensing_last(s.model, s.data, self.frame_skip)

        ranges = self._read_ranges()
        distance = self._goal_distance()
        reached = distance < self.goal_radius
        collided = (not reached) and (bool(ranges.min() < self.d_min) or self._touching_solid())
        terminated = reached
        if collided:
            self._collisions += 1
            if self.collision == "respawn":
                self._place_robot()
                ranges = self._read_ranges()  # the sensors of the new pose
                distance = self._goal_distance()  # the progress term below charges the jump back
            else:
                terminated = True
        potential = self._potential(distance)
        terms = reward_terms(self.weights, self._prev_potential - potential, reached, collided)
        self._prev_potential = potential
        obs, ranges, distance = self._observe(ranges)
        if self.history > 1:  # newest first; the oldest drops out
            obs = np.concatenate([obs, self._frames[: -self.frame_size]])
        self._frames = obs
        info = self._info(ranges, distance, collided)
        info["reward_terms"] = terms
        info["is_success"] = reached
        return obs.copy(), float(sum(terms.values())), terminated, False, info

    def render(self):
        if self.render_mode is None:
            gym.logger.warn("render() called with render_mode=None; pass render_mode='rgb_array'")
            return None
        if self._renderer is None:
            # The offscreen buffer must hold the frame; the scene file's size is only a default.
            vis = self.model.vis.global_
            vis.offwidth, vis.offheight = max(vis.offwidth, self.width), max(vis.offheight, self.height)
            self._renderer = mujoco.Renderer(self.model, self.height, self.width)
        self._renderer.update_scene(self.data, camera=self.camera, scene_option=self._scene_option)
        assert self.scene is not None
        draw_rays(self._renderer.scene, self.data, self.scene.ray_sites, self._read_ranges(), self.d_min, self.d_max)
        return self._renderer.render()

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    # ------------------------------------------------------------------------------- internals
    def _validate_action(self, action: Any) -> float:
        """The command as a float in [-1, 1]: real numbers only (ints and floats, NumPy's too, or an
        array of one); strings, booleans, complex numbers, None and other shapes are a ValueError."""
        a = np.asarray(action)
        if a.dtype.kind not in "iuf" or isinstance(action, bool):
            raise ValueError(
                f"action must be a real number or an array of one (a turn-rate command in [-1, 1]), "
                f"got {action!r} of type {type(action).__name__}"
            )
        if a.shape not in ((1,), ()):
            raise ValueError(f"action must have shape (1,) (a turn-rate command in [-1, 1]), got shape {a.shape}")
        value = float(a.reshape(-1)[0])
        if not math.isfinite(value):
            raise ValueError(f"action must be finite (a turn-rate command in [-1, 1]), got {value}")
        return min(1.0, max(-1.0, value))

    def _place_robot(self) -> None:
        """Put the robot at the start pose, rolling straight at the forward speed."""
        s = self.scene
        assert s is not None
        d = s.data
        x, y, yaw = self.layout.start
        q, v = s.root_qpos, s.root_qvel
        d.qpos[q : q + 3] = (x, y, s.rest_height)
        d.qpos[q + 3 : q + 7] = (math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2))
        d.qvel[:] = 0.0
        d.qvel[v : v + 2] = (self.forward_speed * math.cos(yaw), self.forward_speed * math.sin(yaw))
        for jq, jv in zip(s.wheel_qpos, s.wheel_qvel, strict=True):
            d.qpos[jq] = 0.0
            d.qvel[jv] = self.forward_speed / s.wheel_radius
        d.qpos[s.caster_qpos : s.caster_qpos + 4] = (1.0, 0.0, 0.0, 0.0)
        d.qvel[s.caster_qvel + 1] = self.forward_speed / s.caster_radius  # rolling about its local y axis
        d.ctrl[s.actuators] = self.forward_speed / s.wheel_radius
        mujoco.mj_forward(s.model, d)  # sensors read 0 until the first forward pass

    def _read_ranges(self) -> np.ndarray:
        assert self.scene is not None
        raw = self.scene.data.sensordata[self.scene.range_adr]
        # A rangefinder reads -1 when its ray hits nothing: that is "beyond d_max".
        return np.where(raw < 0, self.d_max, np.minimum(raw, self.d_max))

    def _touching_solid(self) -> bool:
        s = self.scene
        assert s is not None
        d = s.data
        if d.ncon == 0:
            return False
        g = d.contact.geom[: d.ncon]
        hits = (s.robot_geom[g[:, 0]] & s.solid_geom[g[:, 1]]) | (s.robot_geom[g[:, 1]] & s.solid_geom[g[:, 0]])
        return bool(hits.any())

    def _goal_distance(self) -> float:
        assert self.scene is not None
        p = self.scene.data.xpos[self.scene.robot_body]
        dx, dy = self.layout.goal[0] - p[0], self.layout.goal[1] - p[1]
        return math.sqrt(dx * dx + dy * dy)

    def _potential(self, distance: float) -> float:
        """What the progress term measures (m): the goal `distance`, or the path length around the
        boxes (`progress_metric="geodesic"`)."""
        if self.progress_metric != "geodesic":
            return distance
        assert self._field is not None
        assert self.scene is not None
        return float(self._field.at(self.scene.data.xpos[self.scene.robot_body][None, :2])[0])

    def _observe(self, ranges: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, float]:
        """Observation, the clipped ranges (read unless given) and the goal distance (m)."""
        assert self.scene is not None
        if ranges is None:
            ranges = self._read_ranges()
        p = self.scene.data.xpos[self.scene.robot_body]
        rot = self.scene.data.xmat[self.scene.robot_body].reshape(3, 3)
        dx, dy = self.layout.goal[0] - p[0], self.layout.goal[1] - p[1]
        # Goal in the robot frame: project on the body's x (forward) and y (left) axes. Only +, *, /
        # and sqrt (correctly rounded everywhere): the vector env computes the same bits with NumPy.
        fx = rot[0, 0] * dx + rot[1, 0] * dy
        fy = rot[0, 1] * dx + rot[1, 1] * dy
        norm = math.sqrt(fx * fx + fy * fy)
        sin_b, cos_b = (fy / norm, fx / norm) if norm > 0 else (0.0, 1.0)
        distance = math.sqrt(dx * dx + dy * dy)
        n = self.n_rays
        obs = np.empty(self.frame_size, dtype=np.float32)  # fresh: never a view of sensordata
        obs[:n] = ranges / self.d_max
        obs[n] = min(distance / self.arena_diagonal_m, 1.0)
        obs[n + 1] = sin_b
        obs[n + 2] = cos_b
        if self.previous_action:
            obs[n + 3] = self._prev_action
        if self.path_guidance:
            assert self._field is not None
            f = self._field
            axes = np.array([[rot[0, 0], rot[1, 0], rot[0, 1], rot[1, 1]]])
            sin_p, cos_p, ok = descent_bearing(f.values[None], f.origin_m, f.res_m, p[None, :2], axes)
            obs[-2:] = (sin_p[0], cos_p[0]) if ok[0] else (sin_b, cos_b)
        return obs, ranges, distance

    def _info(self, ranges: np.ndarray, distance: float, collided: bool) -> dict[str, Any]:
        assert self.scene is not None
        p = self.scene.data.xpos[self.scene.robot_body]
        rot = self.scene.data.xmat[self.scene.robot_body]
        return {
            "collided": collided,
            "collisions": self._collisions,
            "ranges_m": ranges.copy(),
            "goal_distance_m": distance,
            "position": (float(p[0]), float(p[1])),
            "yaw": math.atan2(rot[3], rot[0]),
            "layout": self.layout.name,
            "is_success": False,
        }


def reward_terms(weights: RewardWeights, progress_m: float, reached: bool, collided: bool) -> dict[str, float]:
    """The reward of one step, term by term (their sum is the reward): `progress_m` is the goal
    distance (or, with `progress_metric="geodesic"`, path length) gained in the step (negative when
    it grew, as after a respawn)."""
    return {
        "progress": weights.progress * progress_m,
        "goal": weights.goal_bonus if reached else 0.0,
        "collision": -weights.collision_penalty if collided else 0.0,
        "step": -weights.step_cost,
    }


def _pose(value: Any, n: int, label: str) -> tuple[float, ...]:
    try:
        pose = tuple(float(v) for v in value)
    except (TypeError, ValueError):
        raise ValueError(f"reset option {label!r} must be {n} numbers, got {value!r}") from None
    if len(pose) != n or not all(math.isfinite(v) for v in pose):
        raise ValueError(f"reset option {label!r} must be {n} finite numbers, got {value!r}")
    return pose
