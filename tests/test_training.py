"""Lockstep training: K agents stacked in one DDPG compute exactly what each computes alone."""

from __future__ import annotations

import pytest
import torch

from vcep_mj.config import Config
from vcep_mj.ddpg import DDPG
from vcep_mj.training import make_env, make_vector_env, train_episode, train_episodes

# Short episodes, the default 64-64 networks (so the stacked matrix products are the real ones).
SHORT = dict(max_episode_steps=30, learning_starts=40, batch_size=16, buffer_c0=100, start_noise_m=0.1)


def _alone(cfg: Config, episodes: int) -> tuple[DDPG, list]:
    env = make_env(cfg)
    agent = DDPG(6, 1, cfg)
    return agent, [train_episode(env, agent, e) for e in range(1, episodes + 1)]


def _together(cfgs: list[Config], episodes: int, vector: bool = True) -> tuple[DDPG, dict]:
    envs = make_vector_env(cfgs) if vector else [make_env(c) for c in cfgs]
    agent = DDPG(6, 1, cfgs)
    stats: dict[int, list] = {k: [] for k in range(len(cfgs))}
    train_episodes(envs, agent, 1, episodes, lambda k, s: stats[k].append(s))
    return agent, stats


def _same_agent(stack: DDPG, k: int, alone: DDPG) -> None:
    """Agent k of `stack` equals the K = 1 learner `alone`: rows, optimiser state, counters, RNGs, and
    the checkpoint it writes."""
    for net in ("actor", "critic", "actor_target", "critic_target", "actor_average"):
        assert torch.equal(getattr(stack, net).flat[k : k + 1], getattr(alone, net).flat), net
    for opt in ("actor_opt", "critic_opt"):
        a, b = getattr(stack, opt), getattr(alone, opt)
        assert torch.equal(a.m[k : k + 1], b.m) and torch.equal(a.v[k : k + 1], b.v) and a.steps[k] == b.steps[0]
    m, one = stack.members[k], alone.only
    assert (m.env_steps, m.updates, m.episode, len(m.buffer)) == (
        one.env_steps,
        one.updates,
        one.episode,
        len(one.buffer),
    )
    assert m.rng.bit_generator.state == one.rng.bit_generator.state
    a, b = stack.state_dict(k), alone.state_dict()
    assert a.keys() == b.keys()
    for key in ("actor", "critic", "actor_target", "critic_target"):
        assert torch.equal(a[key], b[key]), key
    assert torch.equal(a["buffer"]["rows"], b["buffer"]["rows"]) and a["counters"] == b["counters"]


def _rows(stats: list) -> list[tuple]:
    return [(s.episode, s.steps, s.episode_return, s.collisions, s.capacity, s.critic_loss) for s in stats]


@pytest.mark.parametrize(
    "stabilisers",
    [
        {},
        {"max_grad_norm": 0.5},
        {"target_noise": 0.2, "target_noise_clip": 0.3, "policy_delay": 2, "policy_average_tau": 0.05},
    ],
    ids=["plain", "clipped", "smoothed-delayed-averaged"],
)
@pytest.mark.parametrize("vector", [True, False], ids=["vector-env", "single-envs"])
def test_agents_in_lockstep_equal_agents_alone_bit_for_bit(stabilisers, vector):
    cfgs = [Config(variant="vcep", seed=s, **stabilisers, **SHORT) for s in (0, 1, 2)]
    together, stats = _together(cfgs, 5, vector)
    for k, cfg in enumerate(cfgs):
        agent, alone = _alone(cfg, 5)
        assert _rows(stats[k]) == _rows(alone), f"seed {cfg.seed}"
        _same_agent(together, k, agent)


@pytest.mark.parametrize("vector", [True, False], ids=["vector-env", "single-envs"])
def test_lockstep_with_uneven_episodes_batches_and_warmups(vector):
    # Different episode lengths (so agents leave the stack at different steps and switch to the larger
    # batch of `other` at different steps) and different warm-ups (so only some agents learn at first):
    # the sub-stack paths of DDPG._update (a group of rows updated apart, then written back).
    cfgs = [
        Config(
            variant="other",
            seed=s,
            episodes=4,
            other_batch_factor=2.0,
            policy_delay=3,  # agents that warmed up apart step their actors on different updates
            **{**SHORT, "learning_starts": warmup, "max_episode_steps": steps},
        )
        for s, warmup, steps in ((3, 40, 25), (4, 40, 35), (5, 71, 30))
    ]
    together, stats = _together(cfgs, 4, vector)
    for k, cfg in enumerate(cfgs):
        agent, alone = _alone(cfg, 4)
        assert [s.batch_size for s in alone] == [16, 16, 32, 32]
        assert _rows(stats[k]) == _rows(alone), f"seed {cfg.seed}"
        _same_agent(together, k, agent)


def test_lockstep_rejects_mismatched_inputs():
    cfgs = [Config(seed=0, **SHORT), Config(seed=1, **SHORT)]
    with pytest.raises(ValueError, match="one env per agent"):
        train_episodes([make_env(cfgs[0])], DDPG(6, 1, cfgs), 1, 2)
    with pytest.raises(ValueError, match="must share tau"):
        DDPG(6, 1, [cfgs[0], Config(seed=1, **{**SHORT, "tau": 0.5})])
    with pytest.raises(ValueError, match="one env per agent, got 2 envs for 3 agents"):
        train_episodes(make_vector_env(cfgs), DDPG(6, 1, [*cfgs, Config(seed=2, **SHORT)]), 1, 2)
    with pytest.raises(ValueError, match="must share collision: 'terminate' != 'respawn'"):
        make_vector_env([cfgs[0], Config(seed=1, collision="terminate", **SHORT)])


def test_a_stack_checkpoint_row_resumes_alone_exactly(tmp_path):
    # Agent 1 of a stack, saved after 3 episodes and resumed alone, continues as if it had been alone.
    cfgs = [Config(variant="vcep", seed=s, **SHORT) for s in (7, 8)]
    envs = [make_env(c) for c in cfgs]
    stack = DDPG(6, 1, cfgs)
    train_episodes(envs, stack, 1, 3)
    stack.save(tmp_path / "row1.pt", k=1)
    resumed, _ = DDPG.load(tmp_path / "row1.pt")
    rest = [train_episode(make_env(cfgs[1]), resumed, e) for e in (4, 5)]
    alone, rows = _alone(cfgs[1], 5)
    assert _rows(rest) == _rows(rows[3:])
    _same_agent(resumed, 0, alone)


def test_a_single_agent_view_refuses_a_stack():
    stack = DDPG(6, 1, [Config(seed=0), Config(seed=1)])
    with pytest.raises(ValueError, match="holds 2 agents"):
        _ = stack.buffer
    assert stack.k == 2 and stack.members[1].cfg.seed == 1


@pytest.mark.parametrize("average", [0.0, 0.01])
def test_policies_evaluated_together_equal_each_evaluated_alone(average):
    """`evaluate_policies` (M policies stepped together on a vector env, in chunks) gives each
    policy what `evaluate` gives it alone, on fixed and random layouts, with the acting net that
    `act(explore=False)` uses (the Polyak average when it is on)."""
    import numpy as np

    import vcep_mj.training as training
    from vcep_mj.nets import StackedMLP
    from vcep_mj.training import evaluate, evaluate_policies

    cfgs = [Config(seed=s, learning_starts=64, episodes=3, policy_average_tau=average) for s in range(3)]
    agent, _ = _together(cfgs, 3)  # trained a little, so the policies differ and move
    assert agent.policy_net is (agent.nets.actor_average if average else agent.nets.actor)
    requests = [(0, "default"), (1, "heldout_mirror"), (2, "random"), (1, "default"), (0, "random")]
    net = StackedMLP.stack([agent.policy_net.select(torch.tensor([k])) for k, _ in requests])
    seeds = [7, 8, 9, 7, 3]
    old = training.EVAL_BATCH_ENVS
    training.EVAL_BATCH_ENVS = 2  # three vector envs: chunks of 2, 2 and 1
    try:
        together = evaluate_policies(cfgs[0], net, [layout for _, layout in requests], seeds, episodes=3)
    finally:
        training.EVAL_BATCH_ENVS = old
    for (k, layout), seed, got in zip(requests, seeds, together, strict=True):
        alone = evaluate(make_env(cfgs[0], layout=layout), agent.policy(k), 3, seed)
        assert got == alone, (k, layout)
    assert len({r["return"] for r in together}) > 1  # not all the same episodes
    assert np.isfinite([r["spl"] for r in together]).all()
    with pytest.raises(ValueError, match="one layout and seed per policy"):
        evaluate_policies(cfgs[0], net, ["default"], [0], 1)


def test_flushing_subnormals_in_the_update_changes_no_learned_weight():
    """The update flushes subnormal floats (`vcep_mj.nets.denormals_flushed`); the moments it
    zeroes are far below what moves a weight, so training without the flush learns the same
    weights and returns bit for bit, while its Adam moments do hold subnormals."""
    import contextlib

    import vcep_mj.ddpg as ddpg_module

    cfgs = [Config(seed=s, learning_starts=64, episodes=10) for s in range(2)]
    flushed, flushed_stats = _together(cfgs, 10)
    real = ddpg_module.denormals_flushed
    ddpg_module.denormals_flushed = contextlib.nullcontext  # type: ignore[assignment]
    try:
        kept, kept_stats = _together(cfgs, 10)
    finally:
        ddpg_module.denormals_flushed = real
    m = kept.nets.actor_opt.m
    assert bool(((m != 0) & (m.abs() < torch.finfo(torch.float32).tiny)).any()), "no subnormals: nothing tested"
    fm = flushed.nets.actor_opt.m
    assert not bool(((fm != 0) & (fm.abs() < torch.finfo(torch.float32).tiny)).any())
    for name in ("actor", "critic", "actor_target", "critic_target"):
        assert torch.equal(getattr(kept.nets, name).flat, getattr(flushed.nets, name).flat), name
    assert _rows(kept_stats[0] + kept_stats[1]) == _rows(flushed_stats[0] + flushed_stats[1])
