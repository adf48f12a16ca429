"""Is a layout solvable at all? A search over the env's own physics for an action sequence that
reaches the goal without a collision.

The robot cannot stop or turn on the spot: it rolls at `forward_speed` and turns on a circle of at
least `forward_speed / max_yaw_rate` (0.33 m with the defaults), and any ray closer than `d_min` is a
collision. A layout that a grid path search calls feasible (`layouts.check_layout`) can still be
impossible for this robot, for example a start facing a corner closer than one turning circle. This
search answers with the physics itself: it steps a `PathPlanningEnv` (`collision="terminate"`) from
the layout's start, tries `STEERING` commands held for `hold` control steps each, and keeps the
first state it reaches in each cell of (x, y, heading), expanding first the state with the least
path length to go (along the grid's collision-free paths, `layouts.path_distance_field`) plus
`PATH_WEIGHT` times the distance driven (weighted A*). Found: a sequence of commands that reaches
the goal in the same env, replayed to check it. Not found within `max_expansions`: the cells it
could reach were exhausted (`exhausted=True`: no sequence of these commands exists at this
resolution) or it gave up.

    from vcep_mj.planner import plan_layout
    result = plan_layout("heldout_pocket", n_rays=9, ray_angle_deg=90.0)
    result.found, result.steps   # True, 138 (this machine, mujoco 4.0.1)

It is an oracle for the benchmark, not a policy: it knows the whole map and the exact physics.
"""

from __future__ import annotations

import heapq
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from vcep_mj import V1_OBSERVATION
from vcep_mj._mj import mujoco
from vcep_mj.baseline import SENSORS
from vcep_mj.env import PathPlanningEnv
from vcep_mj.layouts import GRID_RESOLUTION_M, path_distance_field

SENSOR_SETS = {"v0": SENSORS, "v1": V1_OBSERVATION}
"""The sensors a layout is checked with (any ray closer than `d_min` is a collision, so side rays
make some passages impossible that the paper's three rays allow): PathPlanning-v0's and v1's."""
HEURISTIC_CLEARANCE_M = 0.08
"""Clearance (m) of the grid behind the search's heuristic (the robot's half width is 0.1 m)."""
PATH_WEIGHT = 0.5
"""Weight of the distance already driven in the search's priority (0: greedy; 1: A*, shortest plans)."""
STEERING = (-1.0, -0.5, 0.0, 0.5, 1.0)
"""The turn-rate commands the search tries (fractions of `max_yaw_rate`)."""


@dataclass
class PlanResult:
    """What the search found for one start pose."""

    found: bool
    actions: list[float] = field(default_factory=list)  # one command per control step
    expansions: int = 0
    exhausted: bool = False  # every reachable cell expanded: no plan at this resolution

    @property
    def steps(self) -> int:
        return len(self.actions)


def _cell(env: PathPlanningEnv, cell_m: float, cell_yaw: float) -> tuple[int, int, int]:
    p = env.data.xpos[env.scene.robot_body]  # type: ignore[union-attr]
    rot = env.data.xmat[env.scene.robot_body]  # type: ignore[union-attr]
    yaw = math.atan2(rot[3], rot[0])
    turns = round(2 * math.pi / cell_yaw)
    return int(math.floor(p[0] / cell_m)), int(math.floor(p[1] / cell_m)), round(yaw / cell_yaw) % turns


def plan(
    env: PathPlanningEnv,
    hold: int = 3,
    max_steps: int = 300,
    max_expansions: int = 20_000,
    cell_m: float = 0.1,
    cell_yaw_deg: float = 15.0,
) -> PlanResult:
    """Search from the env's current state (call `env.reset` first; the env must have
    `collision="terminate"`). Leaves the env in an arbitrary state."""
    if env.collision != "terminate":
        raise ValueError(f"plan needs an env with collision='terminate', got collision={env.collision!r}")
    if hold < 1 or max_steps < 1 or max_expansions < 1:
        raise ValueError(f"hold, max_steps and max_expansions must be >= 1, got {hold}, {max_steps}, {max_expansions}")
    model, data = env.model, env.data
    spec = mujoco.mjtState.mjSTATE_INTEGRATION
    size = mujoco.mj_stateSize(model, spec)

    def save() -> np.ndarray:
        state = np.empty(size)
        mujoco.mj_getState(model, data, state, spec)
        return state

    def restore(state: np.ndarray, prev_potential: float) -> None:
        mujoco.mj_setState(model, data, state, spec)
        mujoco.mj_forward(model, data)
        env._prev_potential = prev_potential

    # The heuristic: path length to the goal around the boxes, grown by half the usual clearance
    # (the robot may pass closer than the grid allows); cells inside them cost their straight distance
    # plus the longest path.
    field = path_distance_field(env.layout, env.arena_half_m, clearance_m=HEURISTIC_CLEARANCE_M)
    far = float(np.max(field[np.isfinite(field)], initial=0.0))
    n = field.shape[0]

    def to_go() -> float:
        p = env.data.xpos[env.scene.robot_body]  # type: ignore[union-attr]
        i, j = (min(n - 1, max(0, int((v + env.arena_half_m) // GRID_RESOLUTION_M))) for v in p[:2])
        value = field[i, j]
        return float(value) if math.isfinite(value) else far + env._prev_potential

    cell_yaw = math.radians(cell_yaw_deg)
    seen = {_cell(env, cell_m, cell_yaw)}
    # (path length to go, tie-break, state, the env's progress potential, actions so far)
    frontier: list[tuple[float, int, np.ndarray, float, list[float]]] = [(to_go(), 0, save(), env._prev_potential, [])]
    counter = expansions = 0
    while frontier and expansions < max_expansions:
        _, _, state, prev_potential, actions = heapq.heappop(frontier)
        expansions += 1
        for command in STEERING:
            restore(state, prev_potential)
            taken = list(actions)
            ended = reached = False
            for _ in range(hold):
                if len(taken) >= max_steps:
                    ended = True
                    break
                _, _, terminated, _, info = env.step(np.array([command], dtype=np.float32))
                taken.append(command)
                if terminated:
                    ended, reached = True, bool(info["is_success"])
                    break
            if reached:
                return PlanResult(True, taken, expansions)
            if ended:
                continue
            key = _cell(env, cell_m, cell_yaw)
            if key in seen:
                continue
            seen.add(key)
            counter += 1
            travelled = len(taken) * env.forward_speed * env.control_dt
            heapq.heappush(frontier, (to_go() + PATH_WEIGHT * travelled, counter, save(), env._prev_potential, taken))
    return PlanResult(False, [], expansions, exhausted=not frontier)


def replay(env: PathPlanningEnv, actions: list[float], **reset_kwargs: Any) -> bool:
    """Reset `env` (with `reset_kwargs`) and play `actions`: True if the goal is reached."""
    env.reset(**reset_kwargs)
    for command in actions:
        _, _, terminated, _, info = env.step(np.array([command], dtype=np.float32))
        if terminated:
            return bool(info["is_success"])
    return False


def plan_layout(layout: Any, seed: int | None = None, **env_kwargs: Any) -> PlanResult:
    """`plan` from the start of `layout` (a name, file or `Layout`) in a fresh env with
    `env_kwargs` (sensors, start noise: the same as the evaluation's); the plan found is replayed
    from the same reset to check it."""
    env = PathPlanningEnv(layout=layout, collision="terminate", **env_kwargs)
    try:
        env.reset(seed=seed)
        result = plan(env)
        if result.found and not replay(env, result.actions, seed=seed):
            raise RuntimeError(f"the plan found for {layout!r} does not reach the goal when replayed")
        return result
    finally:
        env.close()


def solvable(layout: Any, sensor_sets: dict[str, dict] | None = None) -> bool:
    """True if `plan_layout` solves `layout` from its start with each of `sensor_sets` (default:
    `SENSOR_SETS`, both env versions)."""
    return all(plan_layout(layout, **sensors).found for sensors in (sensor_sets or SENSOR_SETS).values())
