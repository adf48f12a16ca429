"""The vector env: each env of the batch computes exactly what a single env computes, and it keeps
the promises `check_env` checks of a single env (spaces, types, seeding, fresh data)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

import vcep_mj
from vcep_mj.vector_env import PathPlanningVectorEnv

LAYOUTS = ["default", "random", "heldout_cluttered", "heldout_mirror"]


def _singles(n: int, layouts, **kwargs) -> list[gym.Env]:
    return [gym.make(vcep_mj.ENV_ID, layout=layouts[i], **kwargs) for i in range(n)]


def _steer(rng: np.random.Generator, n: int, obs: np.ndarray | None = None, n_rays: int = 3) -> np.ndarray:
    # Noisy turns, toward the goal when the observation is given: robots hit boxes and reach goals.
    turn = rng.normal(0.0, 0.6, (n, 1))
    if obs is not None:
        turn += 3.0 * obs[:, n_rays + 1 : n_rays + 2]
    return np.clip(turn, -1.2, 1.2).astype(np.float32)


@pytest.mark.parametrize(
    "kwargs",
    [
        {},
        {"collision": "terminate"},
        {"n_rays": 9, "ray_angle_deg": 90.0, "previous_action": True},
        {"progress_metric": "geodesic"},
        {"n_rays": 9, "ray_angle_deg": 90.0, "previous_action": True, "history": 3},
        {"n_rays": 9, "ray_angle_deg": 90.0, "previous_action": True, "path_guidance": True, "history": 2},
    ],
    ids=["respawn", "terminate", "v1-sensors", "geodesic", "history", "v2-path-guidance"],
)
def test_each_env_computes_what_a_single_env_computes(kwargs):
    n, limit = 4, 60
    vec = gym.make_vec(vcep_mj.ENV_ID, num_envs=n, layout=LAYOUTS, max_episode_steps=limit, **kwargs)
    singles = _singles(n, LAYOUTS, max_episode_steps=limit, **kwargs)
    obs, info = vec.reset(seed=11)
    for i, env in enumerate(singles):
        o, inf = env.reset(seed=11 + i)
        np.testing.assert_array_equal(obs[i], o)
        assert info["layout"][i] == inf["layout"]
    rng = np.random.default_rng(0)
    done = np.zeros(n, bool)
    seen = {"collided": 0, "is_success": 0, "truncated": 0, "reset": 0}
    for _ in range(400):
        actions = _steer(rng, n, obs, kwargs.get("n_rays", 3))
        obs, reward, terminated, truncated, info = vec.step(actions)
        assert obs.dtype == np.float32 and reward.dtype == np.float64 and terminated.dtype == bool
        for i, env in enumerate(singles):
            if done[i]:  # NEXT_STEP: this step reset env i
                o, inf = env.reset()
                r, te, tr = 0.0, False, False
                seen["reset"] += 1
                assert not info["_reward_terms"][i]
            else:
                o, r, te, tr, inf = env.step(actions[i])
                assert info["_reward_terms"][i]
                for term, value in inf["reward_terms"].items():
                    assert info["reward_terms"][term][i] == value, term
                seen["collided"] += inf["collided"]
                seen["is_success"] += inf["is_success"]
                seen["truncated"] += tr
            np.testing.assert_array_equal(obs[i], o)
            assert (reward[i], terminated[i], truncated[i]) == (r, te, tr)
            np.testing.assert_array_equal(info["ranges_m"][i], inf["ranges_m"])
            assert info["collisions"][i] == inf["collisions"] and info["collided"][i] == inf["collided"]
            assert tuple(info["position"][i]) == inf["position"] and info["layout"][i] == inf["layout"]
            assert info["yaw"][i] == pytest.approx(inf["yaw"], abs=1e-12)
        done = terminated | truncated
    # the run went through what it is meant to test
    assert seen["collided"] > 0 and seen["truncated"] > 0 and seen["reset"] > 0
    assert seen["is_success"] > 0 or kwargs.get("collision") == "terminate"


def test_make_vec_gives_the_native_vector_env_with_batched_spaces():
    vec = gym.make_vec(vcep_mj.ENV_V1_ID, num_envs=3)
    assert isinstance(vec.unwrapped, PathPlanningVectorEnv)
    assert vec.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP
    assert vec.single_observation_space == gym.make(vcep_mj.ENV_V1_ID).observation_space
    assert vec.observation_space.shape == (3, 13) and vec.action_space.shape == (3, 1)
    assert vec.unwrapped.max_episode_steps == vcep_mj.MAX_EPISODE_STEPS
    obs, _ = vec.reset(seed=0)
    assert vec.observation_space.contains(obs)
    obs, *_ = vec.step(vec.action_space.sample())
    assert vec.observation_space.contains(obs)


def test_seeding_is_deterministic_and_per_env():
    def rollout(seed):
        vec = PathPlanningVectorEnv(num_envs=3, layout="random", max_episode_steps=40)
        out = [vec.reset(seed=seed)[0]]
        rng = np.random.default_rng(1)
        for _ in range(50):
            out.append(vec.step(_steer(rng, 3))[0])
        return np.stack(out)

    a, b = rollout(5), rollout(5)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, rollout(6))
    # seed s: env i is seeded s + i, so env 1 of seed 5 starts as env 0 of seed 6
    np.testing.assert_array_equal(a[0, 1], rollout(6)[0, 0])
    vec = PathPlanningVectorEnv(num_envs=2, layout="random")
    obs, _ = vec.reset(seed=[9, 9])
    np.testing.assert_array_equal(obs[0], obs[1])


def test_returned_data_is_fresh_every_call():
    vec = PathPlanningVectorEnv(num_envs=2)
    obs0, _ = vec.reset(seed=0)
    obs1, r1, *_ = vec.step(np.zeros((2, 1), np.float32))
    assert not np.shares_memory(obs0, obs1)
    obs0[:] = -5.0  # a caller writing into what it got changes nothing inside: see the last check
    obs1[:] = -5.0
    obs2, r2, *_ = vec.step(np.zeros((2, 1), np.float32))
    assert not np.shares_memory(obs1, obs2) and not np.shares_memory(r1, r2)
    single = gym.make(vcep_mj.ENV_ID)
    single.reset(seed=0)
    np.testing.assert_array_equal(obs2[0], [single.step(np.zeros(1))[0] for _ in range(2)][-1])
    fresh, _ = vec.reset(seed=0, options={"reset_mask": np.array([False, True])})
    np.testing.assert_array_equal(fresh[0], obs2[0])  # the kept observation is its own copy


def test_same_step_autoreset_returns_the_final_observation():
    vec = PathPlanningVectorEnv(num_envs=2, max_episode_steps=5, autoreset_mode="SameStep")
    single = gym.make(vcep_mj.ENV_ID, max_episode_steps=5)
    vec.reset(seed=3)
    single.reset(seed=3)
    for _ in range(4):
        vec.step(np.zeros((2, 1)))
        single.step(np.zeros(1))
    obs, _, _, truncated, info = vec.step(np.zeros((2, 1)))
    last, _, _, tr, inf = single.step(np.zeros(1))
    assert truncated.all() and tr
    np.testing.assert_array_equal(info["final_obs"][0], last)
    assert info["final_info"]["goal_distance_m"][0] == inf["goal_distance_m"]  # batched, as Gymnasium does
    np.testing.assert_array_equal(obs[0], single.reset()[0])  # the next episode's first observation
    obs, _, _, truncated, _ = vec.step(np.zeros((2, 1)))
    assert not truncated.any()


def test_disabled_autoreset_resets_only_the_masked_envs():
    vec = PathPlanningVectorEnv(num_envs=3, max_episode_steps=3, autoreset_mode=AutoresetMode.DISABLED)
    vec.reset(seed=0)
    for _ in range(3):
        obs, *_, truncated, _ = vec.step(np.zeros((3, 1)))
    assert truncated.all()
    with pytest.raises(ValueError, match=r"envs \[0, 1, 2\] have ended.*reset_mask"):
        vec.step(np.zeros((3, 1)))
    mask = np.array([True, False, True])
    fresh, info = vec.reset(seed=[7, None, 8], options={"reset_mask": mask})
    np.testing.assert_array_equal(fresh[1], obs[1])  # env 1 kept its last observation
    single = gym.make(vcep_mj.ENV_ID)
    np.testing.assert_array_equal(fresh[2], single.reset(seed=8)[0])
    assert list(info["_layout"]) == [True, False, True]
    with pytest.raises(ValueError, match="reset_mask"):
        vec.reset(options={"reset_mask": np.array([1, 0, 1])})


@pytest.mark.parametrize(
    "actions, match",
    [
        (np.array([[0.1], [np.nan]]), r"finite; envs \[1\] got \[nan\]"),
        (np.zeros((3, 1)), r"shape \(2, 1\) or \(2,\) for 2 envs, got shape \(3, 1\)"),
        (np.array([["a"], ["b"]]), "real numbers"),
    ],
)
def test_bad_actions_are_rejected(actions, match):
    vec = PathPlanningVectorEnv(num_envs=2)
    vec.reset(seed=0)
    with pytest.raises(ValueError, match=match):
        vec.step(actions)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"num_envs": 0}, "num_envs must be an integer >= 1"),
        ({"num_envs": 2, "layout": ["default"] * 3}, "list of num_envs=2 layouts, got 3"),
        ({"autoreset_mode": "Sometimes"}, "autoreset_mode must be one of"),
        ({"max_episode_steps": 0}, "max_episode_steps"),
        ({"d_min": 2.0}, "d_min must be smaller than d_max"),
    ],
)
def test_bad_arguments_are_rejected(kwargs, match):
    with pytest.raises(ValueError, match=match):
        PathPlanningVectorEnv(**kwargs)


def test_step_before_reset_is_an_error():
    with pytest.raises(gym.error.ResetNeeded):
        PathPlanningVectorEnv(num_envs=2).step(np.zeros((2, 1)))


def test_render_gives_a_frame_per_env():
    pytest.importorskip("mujoco")
    vec = PathPlanningVectorEnv(num_envs=2, render_mode="rgb_array", width=64, height=48)
    vec.reset(seed=0)
    vec.step(np.zeros((2, 1)))
    frames = vec.render()
    assert len(frames) == 2 and all(f.shape == (48, 64, 3) and f.std() > 0 for f in frames)
    vec.close()


def test_sb3_make_vec_env_still_works_with_the_single_env():
    sb3 = pytest.importorskip("stable_baselines3")
    vec = sb3.common.env_util.make_vec_env(vcep_mj.ENV_ID, n_envs=2, seed=0)
    obs = vec.reset()
    assert obs.shape == (2, 6)
    obs, reward, done, info = vec.step(np.zeros((2, 1), np.float32))
    assert obs.shape == (2, 6) and reward.shape == (2,)
