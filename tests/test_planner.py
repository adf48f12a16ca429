"""The solvability search (vcep_mj.planner) against the robot's kinematics: it cannot turn on the
spot, so a start facing a wall closer than one turning circle (forward_speed / max_yaw_rate =
0.33 m, plus the chassis and d_min) has no way out, and one farther away has."""

from __future__ import annotations

import math

import numpy as np
import pytest

from vcep_mj.env import PathPlanningEnv
from vcep_mj.layouts import Layout, path_distance_field, shortest_path_length
from vcep_mj.planner import plan, plan_layout, replay


def open_arena(start: tuple[float, float, float], goal: tuple[float, float] = (-2.0, 0.0)) -> Layout:
    return Layout((), start, goal, "open")


def test_default_layout_is_solvable_and_the_plan_replays():
    result = plan_layout("default", n_rays=9, ray_angle_deg=90.0)
    assert result.found and 0 < result.steps <= 300
    env = PathPlanningEnv(layout="default", collision="terminate", n_rays=9, ray_angle_deg=90.0)
    assert replay(env, result.actions)
    # one command fewer at the end falls short of the goal: the plan is what reaches it
    assert not replay(env, result.actions[:-1])


def test_a_start_facing_a_wall_closer_than_a_turning_circle_is_unsolvable():
    # east wall's inner face at x = 2.5; robot centre 0.3 m from it, facing it
    result = plan_layout(open_arena((2.2, 0.0, 0.0)))
    assert not result.found and result.exhausted
    # with room for a U-turn (1.2 m) the same robot gets out and reaches the goal behind it
    assert plan_layout(open_arena((1.3, 0.0, 0.0))).found


def test_facing_a_corner_no_turn_command_avoids_the_walls():
    # the search's verdict agrees with the plain physics: full left and full right both collide
    layout = open_arena((2.0, -2.0, math.radians(-45)), goal=(-2.0, 2.0))
    assert not plan_layout(layout).found
    for command in (-1.0, 1.0):
        env = PathPlanningEnv(layout=layout, collision="terminate")
        env.reset()
        for _ in range(30):
            _, _, terminated, _, info = env.step(np.array([command], dtype=np.float32))
            if terminated:
                break
        assert terminated and info["collided"]


def test_plan_needs_a_terminating_env():
    env = PathPlanningEnv()
    env.reset()
    with pytest.raises(ValueError, match="collision='terminate'"):
        plan(env)


def test_path_distance_field_measures_paths_around_boxes():
    layout = Layout.from_dict({"boxes": [[0.0, 0.0, 0.1, 1.5]], "start": [-1.5, 0.0, 0.0], "goal": [1.5, 0.0]})
    field = path_distance_field(layout, 2.5)
    n = field.shape[0]

    def at(x: float, y: float) -> float:
        return float(field[int((x + 2.5) // 0.05), int((y + 2.5) // 0.05)])

    assert at(1.5, 0.0) == 0.0
    assert math.isinf(at(0.0, 0.0))  # inside the box
    # around the 3 m wall: longer than the straight 3 m, and the grid's start-to-goal length
    assert at(-1.5, 0.0) > 3.5
    assert at(-1.5, 0.0) == pytest.approx(shortest_path_length(layout, 2.5), rel=1e-9)
    assert n == 100


def test_shortest_path_length_in_an_open_arena_is_the_8_connected_grid_metric():
    """Start and goal 2 m apart in x and 1 m in y on the 0.05 m grid: 20 diagonal cells and 20
    straight ones, (20 sqrt 2 + 20) x 0.05 m, from every start of the episode stream (the goal's
    field is reused), and a write to a returned field changes no later answer."""
    for x in (-1.525, -1.475):  # neighbouring cells: a reused field must still see the start move
        layout = Layout((), (x, -0.475, 0.0), (x + 2.0, 0.525), "open")
        assert shortest_path_length(layout, 2.5) == pytest.approx((20 * math.sqrt(2) + 20) * 0.05, rel=1e-12)
        path_distance_field(layout, 2.5)[:] = 0.0  # the caller's copy
        assert shortest_path_length(layout, 2.5) > 2.0
    moved = Layout((), (-1.525 + 0.3, -0.475, 0.0), (0.475, 0.525), "open")  # same goal, start 6 cells on
    assert shortest_path_length(moved, 2.5) == pytest.approx((20 * math.sqrt(2) + 14) * 0.05, rel=1e-12)
