"""Lockstep training: K agents trained together compute exactly what each computes alone."""

from __future__ import annotations

import pytest
import torch

from vcep_mj.config import Config
from vcep_mj.ddpg import DDPG
from vcep_mj.training import make_env, train_episode, train_lockstep

# Short episodes, the default 64-64 networks (so the stacked matrix products are the real ones).
SHORT = dict(max_episode_steps=30, learning_starts=40, batch_size=16, buffer_c0=100, start_noise_m=0.1)


def _alone(cfg: Config, episodes: int) -> tuple[DDPG, list]:
    env = make_env(cfg)
    agent = DDPG(6, 1, cfg)
    return agent, [train_episode(env, agent, e) for e in range(1, episodes + 1)]


def _together(cfgs: list[Config], episodes: int) -> tuple[list[DDPG], dict]:
    envs = [make_env(c) for c in cfgs]
    agents = [DDPG(6, 1, c) for c in cfgs]
    stats: dict[int, list] = {k: [] for k in range(len(cfgs))}
    train_lockstep(envs, agents, 1, episodes, lambda k, s: stats[k].append(s))
    return agents, stats


def _same_agent(a: DDPG, b: DDPG) -> None:
    for net in ("actor", "critic", "actor_target", "critic_target"):
        assert torch.equal(getattr(a, net).flat, getattr(b, net).flat), net
    for opt in ("actor_opt", "critic_opt"):
        assert torch.equal(getattr(a, opt).m, getattr(b, opt).m) and getattr(a, opt).t == getattr(b, opt).t
    assert (a.env_steps, a.updates, a.episode, len(a.buffer)) == (b.env_steps, b.updates, b.episode, len(b.buffer))
    assert a.rng.bit_generator.state == b.rng.bit_generator.state


def _rows(stats: list) -> list[tuple]:
    return [(s.episode, s.steps, s.episode_return, s.collisions, s.capacity, s.critic_loss) for s in stats]


def test_agents_in_lockstep_equal_agents_alone_bit_for_bit():
    cfgs = [Config(variant="vcep", seed=s, **SHORT) for s in (0, 1, 2)]
    together, stats = _together(cfgs, 5)
    for k, cfg in enumerate(cfgs):
        agent, alone = _alone(cfg, 5)
        assert _rows(stats[k]) == _rows(alone), f"seed {cfg.seed}"
        _same_agent(together[k], agent)


def test_lockstep_with_uneven_episodes_batches_and_warmups():
    # Different episode lengths (so agents leave the stack at different steps and switch to the larger
    # batch of `other` at different steps) and different warm-ups (so only some agents learn at first):
    # the sub-stack paths of AgentStack.update.
    cfgs = [
        Config(
            variant="other",
            seed=s,
            episodes=4,
            other_batch_factor=2.0,
            **{**SHORT, "learning_starts": warmup, "max_episode_steps": steps},
        )
        for s, warmup, steps in ((3, 40, 25), (4, 40, 35), (5, 70, 30))
    ]
    together, stats = _together(cfgs, 4)
    for k, cfg in enumerate(cfgs):
        agent, alone = _alone(cfg, 4)
        assert [s.batch_size for s in alone] == [16, 16, 32, 32]
        assert _rows(stats[k]) == _rows(alone), f"seed {cfg.seed}"
        _same_agent(together[k], agent)


def test_lockstep_rejects_mismatched_inputs():
    cfgs = [Config(seed=0, **SHORT), Config(seed=1, **{**SHORT, "tau": 0.5})]
    with pytest.raises(ValueError, match="one env per agent"):
        train_lockstep([make_env(cfgs[0])], [DDPG(6, 1, c) for c in cfgs], 1, 2)
    with pytest.raises(ValueError, match="must share tau"):
        train_lockstep([make_env(c) for c in cfgs], [DDPG(6, 1, c) for c in cfgs], 1, 2)
