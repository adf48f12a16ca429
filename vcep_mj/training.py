"""The training and evaluation loops that scripts share: one episode at a time, nothing written to disk."""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from typing import Any

import gymnasium as gym
import numpy as np

from vcep_mj import ENV_ID
from vcep_mj.config import Config
from vcep_mj.ddpg import DDPG, AgentStack
from vcep_mj.layouts import shortest_path_length

Policy = Callable[[np.ndarray], np.ndarray]
# Called after reset (action None, reward 0) and after every env step: (env, action, reward, info).
StepHook = Callable[[gym.Env, np.ndarray, float, dict], None]


def make_env(cfg: Config, layout: str | None = None, **kwargs: Any) -> gym.Env:
    """The registered env with the run's layout, collision mode and time limit."""
    return gym.make(
        ENV_ID,
        layout=layout or cfg.layout,
        collision=cfg.collision,
        max_episode_steps=cfg.max_episode_steps,
        start_noise_m=cfg.start_noise_m,
        start_noise_yaw_deg=cfg.start_noise_yaw_deg,
        **kwargs,
    )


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
    wall_s: float = 0.0

    def as_row(self) -> dict[str, Any]:
        return asdict(self)


def _spl(success: bool, shortest: float, actual: float) -> float:
    """Success weighted by path length (Anderson et al. 2018): S * l / max(p, l)."""
    if not success or not math.isfinite(shortest):
        return 0.0
    return shortest / max(actual, shortest)


class _Tally:
    """What an episode adds up to, step by step (shared by `run_episode` and `train_lockstep`)."""

    def __init__(self, info: dict) -> None:
        self.t0 = time.perf_counter()
        self.prev = info["position"]
        self.total, self.length, self.steps = 0.0, 0.0, 0

    def add(self, reward: float, info: dict) -> None:
        pos = info["position"]
        if not info["collided"]:  # a respawn jump is not driven path
            self.length += math.hypot(pos[0] - self.prev[0], pos[1] - self.prev[1])
        self.prev = pos
        self.total += reward
        self.steps += 1

    def stats(self, info: dict, episode: int, shortest: float = math.nan) -> EpisodeStats:
        success = bool(info["is_success"])
        return EpisodeStats(
            episode=episode,
            steps=self.steps,
            episode_return=self.total,
            success=success,
            collisions=int(info["collisions"]),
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
    on_transition: Callable[[np.ndarray, np.ndarray, float, np.ndarray, bool], None] | None = None,
    episode: int = 0,
    spl: bool = False,
) -> EpisodeStats:
    """Run one episode with `act`; `on_transition` sees (obs, action, reward, next_obs, terminated).

    With `spl`, the layout's shortest collision-free path is computed (tens of ms: evaluation only).
    """
    obs, info = env.reset(seed=seed)
    base = env.unwrapped
    shortest = shortest_path_length(base.layout, base.arena_half_m) if spl else math.nan
    if on_step is not None:
        on_step(env, None, 0.0, info)
    tally = _Tally(info)
    while True:
        action = act(obs)
        next_obs, reward, terminated, truncated, info = env.step(action)
        if on_transition is not None:
            on_transition(obs, action, reward, next_obs, terminated)
        if on_step is not None:
            on_step(env, action, reward, info)
        tally.add(reward, info)
        obs = next_obs
        if terminated or truncated:
            break
    return tally.stats(info, episode, shortest)


def _with_learner_stats(stats: EpisodeStats, agent: DDPG) -> EpisodeStats:
    stats.capacity = agent.buffer.capacity
    stats.buffer_size = len(agent.buffer)
    stats.batch_size = agent.batch_size
    stats.critic_loss = agent.last_losses["critic_loss"]
    stats.actor_loss = agent.last_losses["actor_loss"]
    return stats


def train_episode(env: gym.Env, agent: DDPG, episode: int, on_step: StepHook | None = None) -> EpisodeStats:
    """One training episode (1-based `episode`): schedule, explore, store, learn."""
    agent.begin_episode(episode)
    stats = run_episode(
        env,
        lambda o: agent.act(o, explore=True),
        seed=episode_seed(agent.cfg.seed, episode),
        on_step=on_step,
        on_transition=agent.observe,
        episode=episode,
    )
    return _with_learner_stats(stats, agent)


def train_lockstep(
    envs: list[gym.Env],
    agents: list[DDPG],
    first_episode: int,
    last_episode: int,
    on_episode: Callable[[int, EpisodeStats], None] | None = None,
) -> None:
    """Train K agents, agent k on `envs[k]`, over episodes first..last, in lockstep: each env step
    one batched forward pass acts for all K and one stacked update (`AgentStack`) trains all K.

    Agent k goes through exactly the steps of `train_episode` alone, in the same order, with its own
    RNGs and buffer: the same episodes, noise and minibatches. Only floating-point rounding in the
    batched matrix products could differ, and `StackedMLP` computes its one-output layers so that
    it does not: tests/test_training.py checks that agents in lockstep equal agents alone bit for
    bit (a BLAS that blocks batched products by K could break that). Episodes end at
    different steps: an agent whose episode ends starts its next one at once; one past
    `last_episode` leaves the stack. `on_episode(k, stats)` is called at the end of each episode
    of agent k, with agent k's own networks up to date (so it may evaluate or checkpoint it).
    """
    if len(envs) != len(agents) or not agents:
        raise ValueError(f"need one env per agent, got {len(envs)} envs for {len(agents)} agents")
    if last_episode < first_episode:
        return
    episode = [first_episode] * len(agents)
    obs: list[np.ndarray] = [np.empty(0)] * len(agents)
    tallies: list[_Tally | None] = [None] * len(agents)

    def start(k: int) -> None:
        agents[k].begin_episode(episode[k])
        obs[k], info = envs[k].reset(seed=episode_seed(agents[k].cfg.seed, episode[k]))
        tallies[k] = _Tally(info)

    for k in range(len(agents)):
        start(k)
    stack = AgentStack(agents)
    active = list(range(len(agents)))  # agent index of each stack row
    gradient_steps = agents[0].cfg.gradient_steps
    while active:
        policy = stack.actor.forward_numpy(np.stack([obs[k] for k in active])[:, None, :])
        learners, ended = [], []
        for j, k in enumerate(active):
            agent = agents[k]
            action = agent.random_action() if agent.warming_up else agent.add_noise(policy[j, 0])
            next_obs, reward, terminated, truncated, info = envs[k].step(action)
            agent.store(obs[k], action, reward, next_obs, terminated)
            tallies[k].add(reward, info)
            obs[k] = next_obs
            if agent.ready_to_learn:
                learners.append(j)
            if terminated or truncated:
                ended.append((j, info))
        for _ in range(gradient_steps):
            if learners:
                stack.update(learners)
        leaving = []
        for j, info in ended:
            k = active[j]
            stack.scatter(j)
            stats = _with_learner_stats(tallies[k].stats(info, episode[k]), agents[k])
            if on_episode is not None:
                on_episode(k, stats)
            episode[k] += 1
            if episode[k] > last_episode:
                leaving.append(j)
            else:
                start(k)
        if leaving:
            keep = [j for j in range(len(active)) if j not in leaving]
            active = [active[j] for j in keep]
            if keep:
                stack = stack.subset(keep)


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


def summarize(rows: list[EpisodeStats]) -> dict[str, float]:
    return {
        "episodes": len(rows),
        "success_rate": float(np.mean([r.success for r in rows])),
        "collisions": float(np.mean([r.collisions for r in rows])),
        "path_length_m": float(np.mean([r.path_length_m for r in rows])),
        "spl": float(np.mean([r.spl for r in rows])),
        "return": float(np.mean([r.episode_return for r in rows])),
        "steps": float(np.mean([r.steps for r in rows])),
    }
