"""The training loop and the evaluation loop, shared by every script; nothing is written to disk here.

`train_episodes` trains the K agents of one `DDPG` (K = 1: a single run), agent k on env k (of a
vector env, `make_vector_env`, or of a list of single envs): each env step one batched forward pass
acts for all K and one stacked update trains all K.
`evaluate` runs deterministic episodes of one policy, `evaluate_policies` of many at once (the same
numbers, stepped together on a vector env).
"""

from __future__ import annotations

import contextlib
import math
import time
import warnings
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, replace
from typing import Any, NamedTuple

import gymnasium as gym
import numpy as np
import torch
from gymnasium.vector import AutoresetMode

from vcep_mj import ENV_ID
from vcep_mj.config import Config
from vcep_mj.ddpg import DDPG, Member
from vcep_mj.errors import ConfigError, DivergedError
from vcep_mj.layouts import shortest_path_length
from vcep_mj.nets import StackedMLP
from vcep_mj.vector_env import PathPlanningVectorEnv

Policy = Callable[[np.ndarray], np.ndarray]
# Called after reset (action None, reward 0) and after every env step: (env, action, reward, info).
StepHook = Callable[[gym.Env, np.ndarray, float, dict], None]


def env_args(cfg: Config) -> dict[str, Any]:
    """The env arguments of a run's settings, but its layout and time limit (`PathPlanningEnv`)."""
    return {
        "collision": cfg.collision,
        "start_noise_m": cfg.start_noise_m,
        "start_noise_yaw_deg": cfg.start_noise_yaw_deg,
        "random_spec": cfg.random_spec(),
        "n_rays": cfg.n_rays,
        "ray_angle_deg": cfg.ray_angle_deg,
        "previous_action": cfg.previous_action,
        "path_guidance": cfg.path_guidance,
        "history": cfg.history,
        "progress_metric": cfg.progress_metric,
        "path_clearance_m": cfg.path_clearance_m,
        "path_clearance_cost": cfg.path_clearance_cost,
    }


@contextlib.contextmanager
def _v0_is_meant():
    """v0 with the config's sensors is what is meant: gymnasium's "v1 exists" note is not news."""
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*is out of date. You should consider upgrading")
        yield


def make_env(cfg: Config, layout: str | None = None, **kwargs: Any) -> gym.Env:
    """The registered env with the run's layout, collision mode, time limit and sensors (`kwargs`
    override any env argument, e.g. `**vcep_mj.baseline.SENSORS` for the scripted rules)."""
    args = {"layout": layout or cfg.layout, "max_episode_steps": cfg.max_episode_steps, **env_args(cfg)}
    with _v0_is_meant():
        return gym.make(ENV_ID, **{**args, **kwargs})


def make_vector_env(cfgs: list[Config]) -> PathPlanningVectorEnv:
    """One vector env (`gymnasium.make_vec`) with env k the training env of `cfgs[k]`: its layout and
    time limit; every other env argument (`env_args`) must agree across the configs."""
    args = env_args(cfgs[0])
    for c in cfgs[1:]:
        for name, value in env_args(c).items():
            if value != args[name]:
                raise ConfigError(
                    f"the envs of one vector env must share {name}: {value!r} != {args[name]!r} "
                    "(train such agents in separate groups, or with a list of single envs)"
                )
    with _v0_is_meant():
        vec = gym.make_vec(
            ENV_ID,
            num_envs=len(cfgs),
            layout=[c.layout for c in cfgs],
            max_episode_steps=[c.max_episode_steps for c in cfgs],
            autoreset_mode=AutoresetMode.DISABLED,
            **args,
        )
    return vec.unwrapped


VECTOR_ENV_MIN_K = 10
"""From this many agents on, `training_envs` steps them in one vector env: its per-batch NumPy work
pays for itself with enough envs (`scripts/bench_env.py`: 1.02x and 1.13x the env steps/s of K single
envs at K = 10 and 30, 0.60x at K = 1)."""


def training_envs(cfgs: list[Config]) -> PathPlanningVectorEnv | list[gym.Env]:
    """The training envs of K agents for `train_episodes`: one vector env (`make_vector_env`) from
    `VECTOR_ENV_MIN_K` agents on, else K single envs (`make_env`). Both compute the same bits."""
    if len(cfgs) >= VECTOR_ENV_MIN_K:
        return make_vector_env(cfgs)
    return [make_env(c) for c in cfgs]


def env_dims(envs: PathPlanningVectorEnv | list[gym.Env]) -> tuple[int, int]:
    """(observation size, action size) of one env of `training_envs`' result."""
    if isinstance(envs, PathPlanningVectorEnv):
        return envs.single_observation_space.shape[0], envs.single_action_space.shape[0]
    return envs[0].observation_space.shape[0], envs[0].action_space.shape[0]


def episode_seed(seed: int, episode: int, stream: int = 0) -> int:
    """The env seed of one episode: a function of (run seed, episode, stream) only, so a resumed run
    sees the same episodes as an uninterrupted one. Stream 0 trains, 1 evaluates."""
    return int(np.random.SeedSequence([seed, episode, stream]).generate_state(1)[0])


@dataclass
class EpisodeStats:
    episode: int
    steps: int
    episode_return: float
    success: bool
    collisions: int
    path_length_m: float
    capacity: int = 0
    buffer_size: int = 0
    batch_size: int = 0
    critic_loss: float = math.nan
    actor_loss: float = math.nan
    shortest_path_m: float = math.nan
    spl: float = 0.0
    closest_m: float = math.nan  # the closest the robot came to the goal (evaluation episodes)
    wall_s: float = 0.0

    def as_row(self) -> dict[str, Any]:
        return asdict(self)


def _spl(success: bool, shortest: float, actual: float) -> float:
    """Success weighted by path length (Anderson et al. 2018): S * l / max(p, l)."""
    if not success or not math.isfinite(shortest):
        return 0.0
    return shortest / max(actual, shortest)


class _Tally:
    """What an episode adds up to, step by step (shared by `run_episode` and `train_episodes`)."""

    def __init__(self, position: tuple[float, float]) -> None:
        self.t0 = time.perf_counter()
        self.prev = position
        self.total, self.length, self.steps = 0.0, 0.0, 0

    def add(self, reward: float, position: tuple[float, float], collided: bool) -> None:
        if not collided:  # a respawn jump is not driven path
            self.length += math.hypot(position[0] - self.prev[0], position[1] - self.prev[1])
        self.prev = position
        self.total += reward
        self.steps += 1

    def stats(self, success: bool, collisions: int, episode: int, shortest: float = math.nan) -> EpisodeStats:
        success = bool(success)
        return EpisodeStats(
            episode=episode,
            steps=self.steps,
            episode_return=self.total,
            success=success,
            collisions=int(collisions),
            path_length_m=self.length,
            shortest_path_m=shortest,
            spl=_spl(success, shortest, self.length),
            wall_s=time.perf_counter() - self.t0,
        )


def run_episode(
    env: gym.Env,
    act: Callable[[np.ndarray], np.ndarray],
    seed: int | None,
    on_step: StepHook | None = None,
    episode: int = 0,
    spl: bool = False,
) -> EpisodeStats:
    """Run one episode with `act` (no learning); `on_step` sees every step (recordings use it).

    With `spl`, the layout's shortest collision-free path is computed (tens of ms: evaluation only).
    """
    obs, info = env.reset(seed=seed)
    base = env.unwrapped
    shortest = shortest_path_length(base.layout, base.arena_half_m) if spl else math.nan
    if on_step is not None:
        on_step(env, None, 0.0, info)
    tally = _Tally(info["position"])
    closest = info["goal_distance_m"]
    while True:
        action = act(obs)
        next_obs, reward, terminated, truncated, info = env.step(action)
        if on_step is not None:
            on_step(env, action, reward, info)
        tally.add(reward, info["position"], info["collided"])
        closest = min(closest, info["goal_distance_m"])
        obs = next_obs
        if terminated or truncated:
            break
    stats = tally.stats(info["is_success"], info["collisions"], episode, shortest)
    stats.closest_m = closest
    return stats


def _with_learner_stats(stats: EpisodeStats, member: Member) -> EpisodeStats:
    stats.capacity = member.buffer.capacity
    stats.buffer_size = len(member.buffer)
    stats.batch_size = member.batch_size
    losses = member.last_losses
    stats.critic_loss, stats.actor_loss = losses["critic_loss"], losses["actor_loss"]
    return stats


class _Steps(NamedTuple):
    """What `_EnvSet.step` returns: one row (or item) per active agent."""

    obs: np.ndarray
    rewards: list[float]
    terminated: list[bool]
    truncated: list[bool]
    positions: list[tuple[float, float]]
    collided: list[bool]
    success: list[bool]
    collisions: list[int]
    goal_distances: list[float]


class _EnvSet:
    """The agents' training envs behind one interface: one vector env (env k for agent k), or a
    list of single envs. `reset(ks, seeds)` and `step(active, actions)` return per-agent arrays."""

    def __init__(self, envs: gym.Env | list[gym.Env] | PathPlanningVectorEnv, k: int) -> None:
        self.vector = envs if isinstance(envs, PathPlanningVectorEnv) else None
        self.singles = [] if self.vector is not None else ([envs] if isinstance(envs, gym.Env) else list(envs))
        n = self.vector.num_envs if self.vector is not None else len(self.singles)
        if n != k:
            raise ValueError(f"need one env per agent, got {n} envs for {k} agents")
        self.k = k

    def reset(self, ks: list[int], seeds: list[int], obs: np.ndarray) -> tuple[list, list[float]]:
        """Reset the envs of agents `ks` with `seeds` into rows of `obs`; their start positions and
        goal distances."""
        if self.vector is None:
            positions, distances = [], []
            for k, seed in zip(ks, seeds, strict=True):
                obs[k], info = self.singles[k].reset(seed=seed)
                positions.append(info["position"])
                distances.append(float(info["goal_distance_m"]))
            return positions, distances
        mask = np.zeros(self.k, dtype=bool)
        mask[ks] = True
        all_seeds: list[int | None] = [None] * self.k
        for k, seed in zip(ks, seeds, strict=True):
            all_seeds[k] = seed
        fresh, info = self.vector.reset(seed=all_seeds, options={"reset_mask": mask})
        obs[ks] = fresh[ks]
        return [tuple(info["position"][k]) for k in ks], [float(info["goal_distance_m"][k]) for k in ks]

    def layout(self, k: int) -> tuple[Any, float]:
        """Env k's current layout and arena half size (m)."""
        env = self.vector.envs[k] if self.vector is not None else self.singles[k].unwrapped
        return env.layout, env.arena_half_m

    def step(self, active: list[int], actions: np.ndarray) -> _Steps:
        """Step the envs of `active` (see `_Steps`)."""
        if self.vector is not None:
            idx = np.asarray(active)
            next_obs, reward, terminated, truncated, info = self.vector.step_envs(idx, actions)
            return _Steps(
                next_obs,
                reward.tolist(),
                terminated.tolist(),
                truncated.tolist(),
                [tuple(p) for p in info["position"][idx].tolist()],
                info["collided"][idx].tolist(),
                info["is_success"][idx].tolist(),
                info["collisions"][idx].tolist(),
                info["goal_distance_m"][idx].tolist(),
            )
        rows = [self.singles[k].step(actions[j]) for j, k in enumerate(active)]
        infos = [r[4] for r in rows]
        return _Steps(
            np.stack([r[0] for r in rows]),
            [r[1] for r in rows],
            [r[2] for r in rows],
            [r[3] for r in rows],
            [i["position"] for i in infos],
            [i["collided"] for i in infos],
            [i["is_success"] for i in infos],
            [i["collisions"] for i in infos],
            [float(i["goal_distance_m"]) for i in infos],
        )


def train_episodes(
    envs: gym.Env | list[gym.Env] | PathPlanningVectorEnv,
    agent: DDPG,
    first_episode: int,
    last_episode: int,
    on_episode: Callable[[int, EpisodeStats], None] | None = None,
) -> None:
    """Train the K agents of `agent` over episodes first..last, agent k on env k of `envs` (a
    `PathPlanningVectorEnv` from `make_vector_env`, a list of K single envs, or one env for K = 1),
    in lockstep: each env step one batched forward pass acts for all K and one stacked update
    trains all K (`DDPG.learn`). The vector env and single envs give the same numbers (tested).

    Agent k goes through the steps of a run alone, in the same order, with its own RNGs and buffer:
    schedule (`begin_episode`), reset with the episode's seed, act with noise, store, learn. Only
    floating-point rounding of the batched products could differ, and `StackedMLP` computes its
    one-output layers so that it does not: tests/test_training.py checks that agents trained
    together equal agents alone bit for bit (a BLAS that blocks batched products by K could break
    that). Episodes end at different steps: an agent whose episode ends starts its next one at once;
    one past `last_episode` stops acting and learning. `on_episode(k, stats)` is called at the end
    of each episode of agent k (it may evaluate or checkpoint agent k, or raise to stop).
    """
    env_set = _EnvSet(envs, agent.k)
    if last_episode < first_episode:
        return
    episode = [first_episode] * agent.k
    obs = np.zeros((agent.k, agent.obs_dim), dtype=np.float32)  # row k: agent k's observation
    tallies: list[_Tally] = [None] * agent.k  # type: ignore[list-item]

    def start(ks: list[int]) -> None:
        for k in ks:
            agent.begin_episode(episode[k], k)
        seeds = [episode_seed(agent.members[k].cfg.seed, episode[k]) for k in ks]
        for k, position in zip(ks, env_set.reset(ks, seeds, obs)[0], strict=True):
            tallies[k] = _Tally(position)

    start(list(range(agent.k)))
    active = list(range(agent.k))  # the agents still training
    while active:
        actions = agent.act(obs if len(active) == agent.k else obs[active], explore=True, agents=active)
        if not math.isfinite(float(actions.sum())):
            k = active[int(np.flatnonzero(~np.isfinite(actions).all(axis=1))[0])]
            cfg = agent.members[k].cfg
            raise DivergedError(
                f"training diverged in episode {episode[k]} (seed {cfg.seed}): the policy's action is not finite; "
                f"likely cause: learning rates too high (actor_lr {cfg.actor_lr}, critic_lr {cfg.critic_lr})"
            )
        next_obs, rewards, terms, truncs, positions, collided, success, collisions, _ = env_set.step(active, actions)
        ended = []
        for j, k in enumerate(active):
            agent.store(k, obs[k], actions[j], rewards[j], next_obs[j], terms[j])
            tallies[k].add(rewards[j], positions[j], collided[j])
            obs[k] = next_obs[j]
            if terms[j] or truncs[j]:
                ended.append((k, success[j], collisions[j]))
        agent.learn(active)
        again = []
        for k, succeeded, count in ended:
            stats = _with_learner_stats(tallies[k].stats(succeeded, count, episode[k]), agent.members[k])
            if on_episode is not None:
                on_episode(k, stats)
            episode[k] += 1
            if episode[k] > last_episode:
                active.remove(k)
            else:
                again.append(k)
        if again:
            start(again)


def train_episode(env: gym.Env, agent: DDPG, episode: int) -> EpisodeStats:
    """One training episode (1-based `episode`) of a K = 1 learner: `train_episodes` for one episode."""
    out: list[EpisodeStats] = []
    train_episodes([env], agent, episode, episode, lambda _k, s: out.append(s))
    return out[0]


def evaluate(
    env: gym.Env,
    act: Callable[[np.ndarray], np.ndarray],
    episodes: int,
    seed: int,
    reset_policy: Callable[[], None] | None = None,
    on_step_first: StepHook | None = None,
) -> dict[str, float]:
    """Deterministic evaluation: mean success rate, collisions, path length, SPL and return."""
    rows = []
    for i in range(episodes):
        if reset_policy is not None:
            reset_policy()
        hook = on_step_first if i == 0 else None
        rows.append(run_episode(env, act, episode_seed(seed, i, stream=1), hook, spl=True))
    return summarize(rows)


EVAL_BATCH_ENVS = 64
"""Most envs in one vector env of `evaluate_policies` (made in ~6 ms per env)."""


def evaluate_policies(
    cfg: Config, net: StackedMLP, layouts: Sequence[str], seeds: Sequence[int], episodes: int
) -> list[dict[str, float]]:
    """Deterministic evaluation of M policies at once: policy i, row i of `net` (a stack of
    `DDPG.policy_net` rows, e.g. snapshots taken during training), on `layouts[i]` for `episodes`
    episodes seeded from `seeds[i]`. Policy i gets what `evaluate(make_env(cfg, layouts[i]),
    policy_i, episodes, seeds[i])` gives, bit for bit (tests/test_training.py), but the M envs step
    together on vector envs of up to `EVAL_BATCH_ENVS` envs, with one batched forward pass acting
    for all; an env whose episode ends starts its next one at once. `cfg` gives the env arguments
    and time limit (not the layout)."""
    if not (net.k == len(layouts) == len(seeds)):
        raise ValueError(
            f"need one layout and seed per policy: {net.k} policies, {len(layouts)} layouts, {len(seeds)} seeds"
        )
    out: list[dict[str, float]] = []
    for lo in range(0, net.k, EVAL_BATCH_ENVS):
        idx = list(range(lo, min(net.k, lo + EVAL_BATCH_ENVS)))
        part = net if len(idx) == net.k else net.select(torch.tensor(idx))
        out += _evaluate_together(cfg, part, [layouts[i] for i in idx], [seeds[i] for i in idx], episodes)
    return out


def _evaluate_together(
    cfg: Config, net: StackedMLP, layouts: list[str], seeds: list[int], episodes: int
) -> list[dict[str, float]]:
    """`evaluate_policies` on one vector env (env i: policy i)."""
    k = net.k
    vec = make_vector_env([replace(cfg, layout=layout) for layout in layouts])
    env_set = _EnvSet(vec, k)
    obs = np.zeros((k, vec.single_observation_space.shape[0]), dtype=np.float32)
    rows: list[list[EpisodeStats]] = [[] for _ in range(k)]
    tallies: list[_Tally] = [None] * k  # type: ignore[list-item]
    closest, shortest = [math.nan] * k, [math.nan] * k

    def start(ks: list[int]) -> None:
        seeds_now = [episode_seed(seeds[i], len(rows[i]), stream=1) for i in ks]
        positions, distances = env_set.reset(ks, seeds_now, obs)
        for i, position, distance in zip(ks, positions, distances, strict=True):
            tallies[i] = _Tally(position)
            closest[i] = distance
            shortest[i] = shortest_path_length(*env_set.layout(i))

    start(list(range(k)))
    active = list(range(k))
    while active:
        x = obs if len(active) == k else obs[active]
        actions = net.forward_numpy(x.reshape(len(active), 1, -1), None if len(active) == k else active)[:, 0, :]
        next_obs, rewards, terms, truncs, positions, collided, success, collisions, distances = env_set.step(
            active, actions
        )
        ended = []
        for j, i in enumerate(active):
            tallies[i].add(rewards[j], positions[j], collided[j])
            closest[i] = min(closest[i], distances[j])
            obs[i] = next_obs[j]
            if terms[j] or truncs[j]:
                stats = tallies[i].stats(success[j], collisions[j], 0, shortest[i])
                stats.closest_m = closest[i]
                rows[i].append(stats)
                ended.append(i)
        active = [i for i in active if len(rows[i]) < episodes]
        again = [i for i in ended if len(rows[i]) < episodes]
        if again:
            start(again)
    vec.close()
    return [summarize(r) for r in rows]


def summarize(rows: list[EpisodeStats]) -> dict[str, float]:
    return {
        "episodes": len(rows),
        "success_rate": float(np.mean([r.success for r in rows])),
        "collisions": float(np.mean([r.collisions for r in rows])),
        "path_length_m": float(np.mean([r.path_length_m for r in rows])),
        "spl": float(np.mean([r.spl for r in rows])),
        "closest_m": float(np.mean([r.closest_m for r in rows])),
        "return": float(np.mean([r.episode_return for r in rows])),
        "steps": float(np.mean([r.steps for r in rows])),
    }
