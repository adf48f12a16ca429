"""The environment against physics: rays, speeds, collisions, goal, layouts, bad input, rendering."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import vcep_mj
from vcep_mj.baseline import ScriptedPolicy
from vcep_mj.env import PathPlanningEnv
from vcep_mj.layouts import (
    HELDOUT_LAYOUTS,
    NAMED_LAYOUTS,
    Box,
    GeodesicField,
    Layout,
    descent_bearing,
    has_free_path,
    obstacle_distance,
    shortest_path_length,
)

EMPTY_CENTRE = {"boxes": [], "start": [0.0, 0.0, 0.0], "goal": [2.0, 2.0]}


def test_check_env_passes_for_registered_env():
    env = gym.make(vcep_mj.ENV_ID, render_mode="rgb_array")
    check_env(env.unwrapped)
    env.close()


def test_same_seed_gives_identical_trajectories():
    def rollout(seed):
        env = PathPlanningEnv(layout="random")
        obs, _ = env.reset(seed=seed)
        rng = np.random.default_rng(0)
        traj = [obs]
        for _ in range(60):
            obs, *_ = env.step(rng.uniform(-1, 1, size=1))
            traj.append(obs)
        return np.array(traj)

    np.testing.assert_array_equal(rollout(3), rollout(3))
    assert not np.array_equal(rollout(3), rollout(4))


@pytest.mark.parametrize("distance", [0.3, 0.75, 1.2])
def test_front_range_reads_distance_to_wall(distance):
    env = PathPlanningEnv()
    sensor_x = 0.12  # ray_front site in models/robot.xml, ahead of the robot centre
    wall_face = sensor_x + distance
    layout = {"boxes": [[wall_face + 0.1, 0.0, 0.1, 1.0]], "start": [0.0, 0.0, 0.0], "goal": [-2.0, -2.0]}
    obs, info = env.reset(options={"layout": layout})
    assert info["ranges_m"][1] == pytest.approx(distance, abs=0.01)
    assert obs[1] == pytest.approx(distance / env.d_max, abs=0.01 / env.d_max)


def test_side_rays_see_only_their_own_side():
    env = PathPlanningEnv()
    left_wall = {"boxes": [[0.5, 0.5, 0.3, 0.05]], "start": [0.0, 0.0, 0.0], "goal": [-2.0, -2.0]}
    obs, info = env.reset(options={"layout": left_wall})
    assert info["ranges_m"][0] < env.d_max and obs[0] < 1.0  # left sees it
    assert obs[1] == 1.0 and obs[2] == 1.0  # front and right miss
    right_wall = {"boxes": [[0.5, -0.5, 0.3, 0.05]], "start": [0.0, 0.0, 0.0], "goal": [-2.0, -2.0]}
    obs, info = env.reset(options={"layout": right_wall})
    assert obs[2] < 1.0 and obs[0] == 1.0 and obs[1] == 1.0


def test_ray_angle_is_configurable():
    env = PathPlanningEnv(ray_angle_deg=30.0)
    # A wall at x = 1 m ahead: a side ray at 30 deg from the mast at x = 0.12 reads 0.88 / cos(30).
    layout = {"boxes": [[1.1, 0.0, 0.1, 2.0]], "start": [0.0, 0.0, 0.0], "goal": [-2.0, -2.0]}
    _, info = env.reset(options={"layout": layout})
    assert info["ranges_m"][0] == pytest.approx(0.88 / math.cos(math.radians(30)), abs=0.01)


@pytest.mark.parametrize("n_rays, spread", [(9, 90.0), (5, 60.0), (4, 45.0)])
def test_n_rays_read_a_wall_at_their_own_angles(n_rays, spread):
    # A wall whose face is 0.8 m ahead of the mast (x = 0.12): ray i at angle a_i (left to right,
    # evenly over +-spread) reads 0.8 / cos(a_i) where that is within d_max, and misses otherwise.
    env = PathPlanningEnv(n_rays=n_rays, ray_angle_deg=spread)
    layout = {"boxes": [[1.02, 0.0, 0.1, 2.4]], "start": [0.0, 0.0, 0.0], "goal": [-2.0, -2.0]}
    obs, info = env.reset(options={"layout": layout})
    angles = np.linspace(spread, -spread, n_rays)
    expected = [0.8 / math.cos(math.radians(a)) if abs(a) < 89 else math.inf for a in angles]
    expected = np.minimum(expected, env.d_max)
    np.testing.assert_allclose(info["ranges_m"], expected, atol=0.01)
    assert obs.shape == (n_rays + 3,) == env.observation_space.shape
    np.testing.assert_allclose(obs[:n_rays], expected / env.d_max, atol=0.01)
    # the goal at (-2, -2) is behind-right: distance, then sin and cos of the bearing (-135 deg)
    assert obs[n_rays] == pytest.approx(math.hypot(2, 2) / env.arena_diagonal_m, abs=1e-3)
    assert obs[n_rays + 1] == pytest.approx(math.sin(math.radians(-135)), abs=1e-3)
    assert obs[n_rays + 2] == pytest.approx(math.cos(math.radians(-135)), abs=1e-3)


def test_three_rays_by_number_are_the_papers_rays():
    a, b = PathPlanningEnv(), PathPlanningEnv(n_rays=3, ray_angle_deg=45.0, previous_action=False)
    oa, _ = a.reset(seed=1)
    ob, _ = b.reset(seed=1)
    for _ in range(20):
        np.testing.assert_array_equal(oa, ob)
        oa, *_ = a.step(np.array([0.4]))
        ob, *_ = b.step(np.array([0.4]))


def test_previous_action_is_the_last_command_clipped():
    env = PathPlanningEnv(previous_action=True)
    obs, _ = env.reset(seed=0)
    assert obs.shape == (7,) and obs[6] == 0.0
    obs, *_ = env.step(np.array([0.25]))
    assert obs[6] == np.float32(0.25)
    obs, *_ = env.step(np.array([3.0]))
    assert obs[6] == 1.0
    obs, _ = env.reset()
    assert obs[6] == 0.0


def test_history_stacks_the_last_observations_newest_first():
    one = PathPlanningEnv(n_rays=9, ray_angle_deg=90.0, previous_action=True)
    three = PathPlanningEnv(n_rays=9, ray_angle_deg=90.0, previous_action=True, history=3)
    d = one.frame_size
    assert three.observation_space.shape == (3 * d,) and three.frame_size == d == 13
    frames = [one.reset(seed=5)[0]]
    stacked, _ = three.reset(seed=5)
    np.testing.assert_array_equal(stacked, np.tile(frames[0], 3))  # a reset fills every slot
    for t in range(12):
        action = np.array([0.8 if t % 4 < 2 else -0.8])
        frames.append(one.step(action)[0])
        stacked = three.step(action)[0]
        want = [frames[max(len(frames) - 1 - i, 0)] for i in range(3)]
        np.testing.assert_array_equal(stacked, np.concatenate(want))
        assert three.observation_space.contains(stacked)
    check_env(PathPlanningEnv(history=2), skip_render_check=True)


def test_v1_is_registered_with_more_rays_and_the_previous_action():
    env = gym.make(vcep_mj.ENV_V1_ID)
    assert env.observation_space.shape == (13,)
    assert env.unwrapped.n_rays == 9 and env.unwrapped.previous_action
    check_env(env.unwrapped)
    assert gym.make(vcep_mj.ENV_ID).observation_space.shape == (6,)  # v0 stays the paper's


def test_v2_adds_the_path_bearing_which_is_the_goal_bearing_in_the_open():
    env = gym.make(vcep_mj.ENV_V2_ID)
    assert env.observation_space.shape == (15,)
    assert env.unwrapped.path_guidance and env.unwrapped.n_rays == 9
    check_env(env.unwrapped)
    # No box: the shortest path is the straight line, so both bearings agree, to within what an
    # 8-connected grid's path lengths allow (their gradient takes one direction per 45-degree
    # sector: 22.5 degrees off at most), from anywhere, also with the goal behind the robot.
    errors = []
    for start in ((0.0, 0.0, 0.0), (-2.0, 1.0, 2.5), (1.5, -2.0, -1.0), (2.0, 0.5, 3.0), (-2.0, -2.0, 0.8)):
        obs, _ = env.reset(options={"layout": {**EMPTY_CENTRE, "start": list(start)}})
        goal = math.atan2(obs[10], obs[11])
        path = math.atan2(obs[13], obs[14])
        errors.append(abs(math.remainder(path - goal, 2 * math.pi)))
        assert errors[-1] < math.radians(22.5 + 1.0), start
        assert obs[13] ** 2 + obs[14] ** 2 == pytest.approx(1.0, abs=1e-6)
    assert min(errors) < math.radians(2)  # on a grid diagonal or axis it is exact


def test_the_path_bearing_points_at_the_gap_of_a_wall_across_the_way():
    # heldout_long_wall: the goal is straight ahead beyond a wall that meets the arena's left
    # side; the only way round is its right end, 4 m away. The path bearing turns right (more than
    # 45 degrees) where the goal's bearing says straight on; driving along it reaches the goal.
    env = PathPlanningEnv(layout="heldout_long_wall", max_yaw_rate=1.5, **vcep_mj.V2_OBSERVATION)
    obs, _ = env.reset(seed=0)
    assert abs(math.atan2(obs[10], obs[11])) < math.radians(5)
    assert math.atan2(obs[13], obs[14]) < -math.radians(45)
    for _ in range(300):
        action = np.clip(2.0 * math.atan2(obs[13], obs[14]), -1.0, 1.0)
        obs, _, terminated, _, info = env.step(np.array([action]))
        if terminated:
            break
    assert info["is_success"] and info["collisions"] == 0
    with pytest.raises(ValueError, match="path_guidance must be True or False, got 'yes'"):
        PathPlanningEnv(path_guidance="yes")


def test_the_scripted_rules_refuse_another_observation():
    with pytest.raises(ValueError, match=r"paper's observation of shape \(6,\).*got shape \(13,\)"):
        ScriptedPolicy()(np.zeros(13, np.float32))


def test_the_scripted_rules_with_the_path_bearing_pass_the_long_wall_that_stops_them_without():
    # heldout_long_wall: turning toward the goal, the rules drive into the dead end left of the
    # gap, again after every respawn; turning toward the path bearing they go round its right end.
    from vcep_mj.baseline import GUIDED_SENSORS, SENSORS

    for sensors, reached in ((SENSORS, False), (GUIDED_SENSORS, True)):
        env = PathPlanningEnv(layout="heldout_long_wall", **sensors)
        obs, _ = env.reset(seed=0)
        assert obs.shape == ((8,) if sensors is GUIDED_SENSORS else (6,))
        policy, info = ScriptedPolicy(), {}
        for _ in range(300):
            obs, _, terminated, _, info = env.step(policy(obs))
            if terminated:
                break
        assert info["is_success"] is reached, sensors


def _steady_state(env, action, steps=40, skip=15):
    env.reset(options={"layout": EMPTY_CENTRE})
    d, m = env.data, env.model
    vel, gyro = m.sensor("body_velocity").adr[0], m.sensor("body_gyro").adr[0]
    v, w = [], []
    for i in range(steps):
        env.step(np.array([action]))
        if i >= skip:
            v.append(d.sensordata[vel])
            w.append(d.sensordata[gyro + 2])
    return float(np.mean(v)), float(np.mean(w))


@pytest.mark.parametrize("action", [0.0, 0.5, -0.5, 1.0])
@pytest.mark.parametrize("speeds", [(0.5, 1.5), (0.5, 4.0), (0.8, 1.0)])  # the default; wheels at the env's bound
def test_measured_speed_and_yaw_rate_match_commands(action, speeds):
    env = PathPlanningEnv(collision="terminate", forward_speed=speeds[0], max_yaw_rate=speeds[1])
    # 2 s of steady state after 0.8 s (fewer steps at the higher speeds, which reach a wall sooner).
    v, w = _steady_state(env, action) if speeds == (0.5, 1.5) else _steady_state(env, action, steps=28, skip=8)
    assert v == pytest.approx(env.forward_speed, rel=0.05)
    if action == 0.0:
        assert abs(w) < 0.01
    else:
        assert w == pytest.approx(action * env.max_yaw_rate, rel=0.10)
    # never tips: the chassis z axis stays upright
    assert env.data.xmat[env.model.body("robot").id][8] > 0.99


def test_sensing_in_the_last_substep_only_changes_no_bit_of_the_physics():
    # The env's step (`_mj.step_sensing_last`) against plain `mj_step(nstep=10)` on a copy: the
    # same state, contacts and sensor readings after every step of a drive past the boxes.
    from vcep_mj._mj import mujoco, step_sensing_last

    env = PathPlanningEnv(n_rays=9, ray_angle_deg=90.0)
    env.reset(seed=0)
    m, a = env.model, env.data
    flags = m.opt.disableflags
    b = mujoco.MjData(m)
    mujoco.mj_copyData(b, m, a)
    rng = np.random.default_rng(0)
    for _ in range(60):
        a.ctrl[:] = b.ctrl[:] = rng.uniform(0, 20, size=m.nu)
        step_sensing_last(m, a, 10)
        mujoco.mj_step(m, b, nstep=10)
        for name in ("qpos", "qvel", "act", "sensordata", "qacc_warmstart"):
            np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
        assert a.ncon == b.ncon and a.time == b.time
    assert m.opt.disableflags == flags  # switched back on
    assert len(set(np.round(a.sensordata, 6))) > 3  # the rays saw something


def test_positive_action_turns_left():
    env = PathPlanningEnv()
    _, info = env.reset(options={"layout": EMPTY_CENTRE})
    for _ in range(5):
        _, _, _, _, info = env.step(np.array([0.8]))
    assert info["yaw"] > 0.3
    assert info["position"][1] > 0.0


def _drive_into_wall(collision):
    env = PathPlanningEnv(collision=collision)
    layout = {"boxes": [[1.0, 0.0, 0.1, 1.0]], "start": [0.0, 0.0, 0.0], "goal": [-2.0, -2.0]}
    _, info = env.reset(options={"layout": layout})
    for t in range(100):
        before = info["goal_distance_m"]
        obs, reward, terminated, truncated, info = env.step(np.array([0.0]))
        if info["collided"]:
            info["distance_before_m"] = before
            return env, t, obs, reward, terminated, info
    raise AssertionError("the robot never collided with the wall ahead")


def test_collision_respawns_robot_and_episode_goes_on():
    env, t, obs, reward, terminated, info = _drive_into_wall("respawn")
    assert not terminated
    assert info["position"] == pytest.approx((0.0, 0.0), abs=1e-6)
    assert info["collisions"] == 1
    assert info["reward_terms"]["collision"] == -env.weights.collision_penalty
    # The jump back to the start counts in the progress term (here the goal is behind the start).
    expected = env.weights.progress * (info["distance_before_m"] - info["goal_distance_m"])
    assert info["reward_terms"]["progress"] == pytest.approx(expected) and abs(expected) > 2.0
    # 1.0 - 0.1 (face) - 0.12 (mast) - d_min = 0.68 m at 0.05 m per step: about 14 steps
    assert 10 <= t <= 16


@pytest.mark.parametrize("metric", ["euclidean", "geodesic"])
def test_progress_terms_of_an_episode_telescope_so_crashing_cannot_pay(metric):
    env = PathPlanningEnv(collision="respawn", progress_metric=metric)
    layout = {"boxes": [[1.0, 0.0, 0.1, 1.0]], "start": [0.0, 0.0, 0.0], "goal": [2.0, 0.0]}
    _, info = env.reset(options={"layout": layout})
    d0, p0 = info["goal_distance_m"], env._prev_potential
    progress, collisions = 0.0, 0
    for _ in range(60):  # straight into the wall, again and again
        _, _, _, _, info = env.step(np.array([0.0]))
        progress += info["reward_terms"]["progress"]
        collisions += info["collided"]
    assert collisions >= 3
    assert progress == pytest.approx(env.weights.progress * (p0 - env._prev_potential), abs=1e-9)
    if metric == "euclidean":
        assert progress == pytest.approx(env.weights.progress * (d0 - info["goal_distance_m"]), abs=1e-9)
    else:  # the way to the goal leads around the wall's end: longer than the straight line
        assert p0 > d0 + 1.0


# A wall from the arena's west wall to x = 1.5 between the robot and the goal: the way around its east end.
LONG_WALL = Layout((Box(-0.5, 0.0, 2.0, 0.05),), (-1.0, -0.6, 0.0), (-2.0, 1.0), "long_wall_test")


def test_geodesic_field_of_an_empty_arena_is_the_straight_distance():
    field = GeodesicField.of(Layout((), (0.0, 0.0, 0.0), (2.0, 2.0)), 2.5)
    points = np.array([[-2.0, -2.0], [0.0, 0.0], [2.0, -2.0], [1.5, 2.0], [-2.3, 1.0]])
    straight = np.hypot(*(points - [2.0, 2.0]).T)
    # 8-connected grid paths are at most 8.3% longer than the straight line (22.5 degrees off a grid
    # axis); the goal and the points sit up to half a 0.1 m cell from the centres.
    value = field.at(points)
    assert np.all(value >= straight - 0.1) and np.all(value <= 1.083 * straight + 0.1)


def test_geodesic_field_goes_around_a_long_wall_and_keeps_its_sides_apart():
    field = GeodesicField.of(LONG_WALL, 2.5)
    # From (-2, -1) around the wall's end, grown by 0.1 m: (1.6, -0.15) and (1.6, 0.15), to (-2, 1).
    around = math.hypot(3.6, 0.85) + 0.3 + math.hypot(3.6, 0.85)
    value = field.at(np.array([[-2.0, -1.0]]))[0]
    assert around - 0.1 <= value <= 1.083 * around + 0.1
    # Inside the grown wall (|y| < 0.15) the field is that of the side the point is on.
    below, in_wall_below, in_wall_above, above = field.at(np.array([[-2.0, y] for y in (-0.3, -0.12, 0.12, 0.3)]))
    assert abs(in_wall_below - below) < 0.3 and abs(in_wall_above - above) < 0.3 and below - above > 5.0


def test_geodesic_progress_pays_the_detour_that_the_straight_distance_charges():
    progress = {}
    for metric in ("euclidean", "geodesic"):
        env = PathPlanningEnv(layout=LONG_WALL, progress_metric=metric)
        env.reset(seed=0)
        progress[metric] = 0.0
        for _ in range(20):  # 1 m east, toward the wall's end, away from the goal
            _, _, _, _, info = env.step(np.array([0.0]))
            assert not info["collided"]
            progress[metric] += info["reward_terms"]["progress"]
    # Straight: from 1.89 m to 2.56 m from the goal; around the wall: about 1 m nearer.
    assert progress["euclidean"] == pytest.approx(-5.0 * (math.hypot(2.0, 1.6) - math.hypot(1.0, 1.6)), abs=0.2)
    assert progress["geodesic"] == pytest.approx(5.0 * 1.0, abs=0.6)


def _trace_path_bearing(field: GeodesicField, layout: Layout, step_m: float = 0.02) -> tuple[float, bool]:
    """Follow the field's descent from the start in steps of `step_m`: (least distance to a box or
    the arena wall on the way, whether it reached the goal's 0.25 m)."""
    point, least = np.array(layout.start[:2], dtype=float), math.inf
    for _ in range(1000):
        sin, cos, _ = descent_bearing(
            field.values[None], field.origin_m, field.res_m, point[None], np.eye(2).reshape(1, 4)
        )
        point = point + step_m * np.array([cos[0], sin[0]])
        least = min(least, float(obstacle_distance(layout, 2.5, point)))
        if math.dist(point, layout.goal) < 0.25:
            return least, True
    return least, False


def test_a_soft_path_clearance_keeps_the_path_away_from_a_box_corner():
    # A box on the diagonal between start and goal: the plain shortest path grazes its corner (within
    # the field's hard 0.1 m margin, where the robot's side rays read below d_min); with a soft
    # clearance it keeps most of that clearance from the corner, where the arena has room.
    layout = Layout((Box(0.0, 0.0, 0.4, 0.4),), (-2.0, -2.0, 0.0), (2.0, 2.0), "corner_test")
    least = {}
    for clearance in (0.0, 0.3, 0.5):
        least[clearance], reached = _trace_path_bearing(
            GeodesicField.of(layout, 2.5, path_clearance_m=clearance), layout
        )
        assert reached, clearance
    assert least[0.0] < 0.1 and least[0.3] > 0.2 and least[0.5] > 0.35


def test_a_soft_path_clearance_keeps_a_narrow_gap_open():
    # A wall from the arena's west side to x = 2.0: the only way is the 0.5 m gap at its east end,
    # inside a 0.5 m clearance everywhere; the path still takes it, through its middle.
    layout = Layout((Box(-0.25, 0.0, 2.25, 0.05),), (-1.0, -1.0, 0.0), (-1.0, 1.0), "narrow_gap_test")
    least, reached = _trace_path_bearing(GeodesicField.of(layout, 2.5, path_clearance_m=0.5), layout)
    assert reached and least > 0.15
    env = PathPlanningEnv(layout=layout, path_guidance=True, path_clearance_m=0.5, path_clearance_cost=2.0)
    env.reset(seed=0)
    assert (
        env._field is not None
        and env._field.at(np.array([[-1.0, -1.0]]))[0] > GeodesicField.of(layout, 2.5).at(np.array([[-1.0, -1.0]]))[0]
    )
    with pytest.raises(ValueError, match=r"path_clearance_m must be 0 \(off\) or in \(0.1, 1\] m, got 0.05"):
        PathPlanningEnv(path_clearance_m=0.05)
    with pytest.raises(ValueError, match="path_clearance_cost must be a finite number >= 0, got nan"):
        PathPlanningEnv(path_clearance_m=0.3, path_clearance_cost=float("nan"))


def test_collision_terminates_when_configured():
    _, _, _, _, terminated, info = _drive_into_wall("terminate")
    assert terminated and not info["is_success"]


def test_contact_is_a_collision_even_without_a_short_ray():
    # With d_min = 0 only real contact counts: the chassis must still be stopped by the box.
    env = PathPlanningEnv(d_min=0.0, collision="terminate")
    layout = {"boxes": [[0.0, 0.6, 1.0, 0.1]], "start": [0.0, 0.0, math.pi / 2], "goal": [-2.0, -2.0]}
    env.reset(options={"layout": layout})
    for _ in range(30):
        _, _, terminated, _, info = env.step(np.array([0.0]))
        if terminated:
            break
    assert info["collided"] and terminated
    assert info["position"][1] < 0.5 - 0.08 + 0.02  # stopped at the box face, not through it


def test_reaching_goal_terminates_with_success():
    env = PathPlanningEnv()
    env.reset(options={"layout": {"boxes": [], "start": [0.0, 0.0, 0.0], "goal": [1.0, 0.0]}})
    for _ in range(40):
        _, reward, terminated, _, info = env.step(np.array([0.0]))
        if terminated:
            break
    assert terminated and info["is_success"]
    assert info["reward_terms"]["goal"] == env.weights.goal_bonus
    assert info["goal_distance_m"] < env.goal_radius


def test_time_limit_truncates():
    env = gym.make(vcep_mj.ENV_ID, max_episode_steps=7)
    env.reset(seed=0, options={"layout": "empty"})
    for i in range(7):
        _, _, terminated, truncated, _ = env.step(np.array([1.0]))  # circles, never reaches the goal
        assert not terminated
        assert truncated == (i == 6)


def test_random_layouts_are_feasible_and_differ():
    env = PathPlanningEnv(layout="random")
    seen = set()
    for seed in range(20):
        env.reset(seed=seed)
        assert has_free_path(env.layout, env.arena_half_m)
        seen.add(env.layout.boxes)
    assert len(seen) == 20


def test_robot_cannot_drive_through_a_moved_box():
    env = PathPlanningEnv(layout="random", d_min=0.0, collision="terminate")
    # After a random layout, put a box straight ahead with an explicit layout and drive at it.
    env.reset(seed=1)
    env.reset(options={"layout": {"boxes": [[1.0, 0.0, 0.1, 1.0]], "start": [0.0, 0.0, 0.0], "goal": [-2, -2]}})
    for _ in range(40):
        _, _, terminated, _, info = env.step(np.array([0.0]))
        if terminated:
            break
    assert terminated and info["collided"]
    assert info["position"][0] < 0.9 - 0.12 + 0.02


def test_named_layouts_are_feasible():
    env = PathPlanningEnv()
    for name in ["default", *NAMED_LAYOUTS]:
        env.reset(options={"layout": name})
        assert math.isfinite(shortest_path_length(env.layout, env.arena_half_m)), name
    assert HELDOUT_LAYOUTS


def test_default_layout_blocks_the_straight_line():
    env = PathPlanningEnv()
    lay = env.default_layout
    assert len(lay.boxes) >= 3
    ts = np.linspace(0, 1, 200)
    line = [
        (lay.start[0] + t * (lay.goal[0] - lay.start[0]), lay.start[1] + t * (lay.goal[1] - lay.start[1])) for t in ts
    ]
    assert any(b.contains(x, y) for b in lay.boxes for x, y in line)


def test_shortest_path_of_empty_arena_is_the_straight_line():
    lay = Layout((), (-2.0, -2.0, 0.0), (2.0, 2.0))
    assert shortest_path_length(lay, 2.5) == pytest.approx(4 * math.sqrt(2), rel=0.02)


def test_scripted_baseline_reaches_goal_on_default_layout():
    env = gym.make(vcep_mj.ENV_ID)
    policy = ScriptedPolicy()
    obs, _ = env.reset(seed=0)
    for _ in range(500):
        obs, _, terminated, truncated, info = env.step(policy(obs))
        if terminated or truncated:
            break
    assert info["is_success"] and info["collisions"] == 0


@pytest.mark.parametrize(
    "action, match",
    [
        (np.array([np.nan]), "finite"),
        (np.array([np.inf]), "finite"),
        (np.array([0.1, 0.2]), "shape"),
        (np.zeros((1, 1)), "shape"),
    ],
)
def test_bad_action_is_rejected(action, match):
    env = PathPlanningEnv()
    env.reset(seed=0)
    with pytest.raises(ValueError, match=match):
        env.step(action)


def test_out_of_range_action_is_clipped():
    a, b = PathPlanningEnv(), PathPlanningEnv()
    a.reset(seed=0)
    b.reset(seed=0)
    oa, *_ = a.step(np.array([5.0]))
    ob, *_ = b.step(np.array([1.0]))
    np.testing.assert_array_equal(oa, ob)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"d_min": 1.5, "d_max": 1.0}, "d_min must be smaller than d_max"),
        ({"d_min": 1.0, "d_max": 1.0}, "d_min must be smaller than d_max"),
        ({"forward_speed": 0.0}, "forward_speed"),
        ({"forward_speed": -1.0}, "forward_speed"),
        ({"d_max": -1.0}, "d_max"),
        ({"layout": "nowhere"}, "unknown layout 'nowhere'"),
        ({"collision": "bounce"}, "collision"),
        ({"layout": {"boxes": [[-2.0, -2.0, 0.3, 0.3]], "start": [-2.0, -2.0, 0.0], "goal": [2, 2]}}, "infeasible"),
        ({"layout": {"boxes": [[2.0, 2.0, 0.3, 0.3]], "start": [-2.0, -2.0, 0.0], "goal": [2, 2]}}, "goal"),
        ({"model_path": "/nonexistent/scene.xml"}, "does not exist"),
        ({"n_rays": 0}, r"n_rays must be an integer in \[1, 64\], got 0"),
        ({"n_rays": 2.5}, "n_rays"),
        ({"previous_action": "yes"}, "previous_action must be True or False"),
        ({"history": 0}, r"history must be an integer in \[1, 16\], got 0"),
        ({"history": 2.0}, "history must be an integer"),
        ({"progress_metric": "manhattan"}, r"progress_metric must be one of \['euclidean', 'geodesic'\]"),
    ],
)
def test_bad_arguments_are_rejected(kwargs, match):
    with pytest.raises(ValueError, match=match):
        PathPlanningEnv(**kwargs)


def test_malformed_mjcf_is_rejected(tmp_path):
    bad = tmp_path / "bad.xml"
    bad.write_text("<mujoco><worldbody><geom type='box' size='1 1'</worldbody></mujoco>")
    with pytest.raises(ValueError, match="malformed MJCF"):
        PathPlanningEnv(model_path=bad)
    lacking = tmp_path / "lacking.xml"
    lacking.write_text("<mujoco><worldbody><geom name='floor' type='plane' size='1 1 1'/></worldbody></mujoco>")
    with pytest.raises(ValueError, match="lacks what the env needs"):
        PathPlanningEnv(model_path=lacking)


def test_infeasible_explicit_layout_in_reset_is_rejected():
    env = PathPlanningEnv()
    with pytest.raises(ValueError, match="infeasible"):
        env.reset(options={"layout": {"boxes": [[0, 0, 0.5, 0.5]], "start": [0.1, 0.1, 0.0], "goal": [2, 2]}})
    with pytest.raises(ValueError, match="Box half extents"):
        Box(0, 0, -1, 1)


def test_render_fps_equals_control_rate():
    env = PathPlanningEnv(frame_skip=5)
    assert env.metadata["render_fps"] == round(1 / (env.model.opt.timestep * 5))


def test_rendered_frame_is_not_blank_and_shows_robot_and_rays():
    env = PathPlanningEnv(render_mode="rgb_array", width=320, height=240)
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (240, 320, 3) and frame.dtype == np.uint8
    assert frame.std() > 10
    # The robot is the only blue thing. Where it appears must match the top camera's projection of
    # its position (pinhole camera looking straight down, vertical field of view cam_fovy).
    blue = (frame[..., 2].astype(int) - frame[..., 0] > 80) & (frame[..., 2] > 150)
    assert blue.sum() > 20
    rows, cols = np.nonzero(blue)
    cam = env.model.camera("top")
    half_view_m = cam.pos[2] * math.tan(math.radians(env.model.cam_fovy[cam.id] / 2))
    px_per_m = 120 / half_view_m
    x, y = env.layout.start[:2]
    assert cols.mean() == pytest.approx(160 + x * px_per_m, abs=4)
    assert rows.mean() == pytest.approx(120 - y * px_per_m, abs=4)
    # The rays are drawn: orange where they see something, green where they miss.
    orange = (frame[..., 0] > 200) & (frame[..., 1] > 80) & (frame[..., 1] < 180) & (frame[..., 2] < 60)
    green = (frame[..., 1] > 150) & (frame[..., 0] < 90) & (frame[..., 2] < 90)
    assert orange.sum() + green.sum() > 20
    env.close()
