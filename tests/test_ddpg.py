"""DDPG: the update's formulas, checkpoints, determinism, resume, and learning a tiny task."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium import spaces

from vcep_mj.buffer import Batch
from vcep_mj.config import Config
from vcep_mj.ddpg import DDPG
from vcep_mj.nets import FAST_PATH_AVAILABLE, StackedMLP
from vcep_mj.training import make_env, train_episode

TINY = dict(episodes=6, max_episode_steps=25, learning_starts=40, batch_size=16, hidden_sizes=(16, 16), buffer_c0=60)


def _batch(n=32, obs_dim=6, seed=0) -> Batch:
    g = torch.Generator().manual_seed(seed)
    return Batch(
        torch.rand(n, obs_dim, generator=g),
        torch.rand(n, 1, generator=g) * 2 - 1,
        torch.rand(n, 1, generator=g),
        torch.rand(n, obs_dim, generator=g),
        (torch.rand(n, 1, generator=g) < 0.2).float(),
    )


def test_critic_loss_falls_on_a_fixed_batch():
    agent = DDPG(6, 1, Config(seed=0))
    batch = _batch()
    losses = []
    for _ in range(200):
        agent.update(batch)
        losses.append(agent.last_losses["critic_loss"])
    assert losses[-1] < 0.2 * losses[0]


def test_soft_update_matches_formula():
    a = StackedMLP([3, 4, 2], [torch.Generator().manual_seed(0)])
    b = StackedMLP([3, 4, 2], [torch.Generator().manual_seed(1)])
    before = [p.clone() for p in a.params]
    a.soft_update_from(b, 0.1)
    for t, old, o in zip(a.params, before, b.params, strict=True):  # every layer, through the flat views
        torch.testing.assert_close(t, 0.1 * o + 0.9 * old)


def test_critic_target_uses_termination_not_truncation():
    agent = DDPG(6, 1, Config(seed=0, gamma=0.5))
    batch = _batch()
    with torch.no_grad():
        nxt = batch.next_obs.unsqueeze(0)
        next_q = agent.critic_target(torch.cat([nxt, agent.actor_target(nxt)], dim=2))[0]
        expected = batch.rewards + 0.5 * (1 - batch.terminated) * next_q
        q = agent.critic(torch.cat([batch.obs, batch.actions], dim=1).unsqueeze(0))[0]
    agent.update(batch)
    loss = agent.last_losses["critic_loss"]
    assert loss == pytest.approx(float(((q - expected) ** 2).mean()), rel=1e-5)
    # The terminated rows really do drop the bootstrap: with gamma = 0.5 the two targets differ.
    assert batch.terminated.sum() > 0 and (next_q.abs() > 0).all()


def test_variant_sets_capacity_schedule():
    for variant, cap in (("nature", 2000), ("other", 4000), ("vcep", 5715)):
        agent = DDPG(6, 1, Config(variant=variant, episodes=1000, seed=0))
        agent.begin_episode(1000)
        assert agent.buffer.capacity == cap


def test_checkpoint_round_trip_gives_identical_actions(tmp_path):
    cfg = Config(seed=1, **TINY)
    env = make_env(cfg)
    agent = DDPG(6, 1, cfg)
    for ep in (1, 2, 3):
        train_episode(env, agent, ep)
    agent.save(tmp_path / "ckpt.pt")
    loaded, _ = DDPG.load(tmp_path / "ckpt.pt", obs_dim=6, action_dim=1)
    obs = np.random.default_rng(0).uniform(0, 1, size=(20, 6)).astype(np.float32)
    for o in obs:
        np.testing.assert_array_equal(agent.act(o), loaded.act(o))
    assert len(loaded.buffer) == len(agent.buffer) and loaded.env_steps == agent.env_steps


def test_checkpoint_keeps_the_policy_average_and_older_files_load_without_it(tmp_path):
    cfg = Config(seed=1, policy_average_tau=0.1, **TINY)
    agent = DDPG(6, 1, cfg)
    for ep in (1, 2, 3):
        train_episode(make_env(cfg), agent, ep)
    agent.save(tmp_path / "ckpt.pt")
    loaded, _ = DDPG.load(tmp_path / "ckpt.pt")
    assert torch.equal(loaded.actor_average.flat, agent.actor_average.flat)
    assert not torch.equal(agent.actor_average.flat, agent.actor.flat)
    state = torch.load(tmp_path / "ckpt.pt", weights_only=True)
    del state["actor_average"]  # as written before the average existed
    torch.save(state, tmp_path / "old.pt")
    old, _ = DDPG.load(tmp_path / "old.pt")
    assert torch.equal(old.actor_average.flat, agent.actor.flat)


def _train(cfg, episodes, agent=None, start=1):
    env = make_env(cfg)
    agent = agent or DDPG(6, 1, cfg)
    rows = [train_episode(env, agent, ep).episode_return for ep in range(start, episodes + 1)]
    return agent, rows


def test_same_seed_same_run_and_resume_equals_uninterrupted(tmp_path):
    cfg = Config(seed=3, **TINY)
    full, full_returns = _train(cfg, 6)
    again, again_returns = _train(cfg, 6)
    assert full_returns == again_returns

    half, first = _train(cfg, 3)
    half.save(tmp_path / "half.pt")
    del half
    resumed, _ = DDPG.load(tmp_path / "half.pt")
    resumed, second = _train(cfg, 6, agent=resumed, start=4)
    assert first + second == full_returns
    for p, q in zip(full.actor.params, resumed.actor.params, strict=True):
        assert torch.equal(p, q)


def test_corrupt_or_foreign_checkpoint_is_rejected(tmp_path):
    (tmp_path / "bad.pt").write_bytes(b"\x00garbage")
    with pytest.raises(ValueError, match="corrupt"):
        DDPG.load(tmp_path / "bad.pt")
    torch.save({"hello": torch.zeros(1)}, tmp_path / "foreign.pt")
    with pytest.raises(ValueError, match="not a vcep-mj checkpoint"):
        DDPG.load(tmp_path / "foreign.pt")
    DDPG(6, 1, Config(seed=0)).save(tmp_path / "ok.pt")
    with pytest.raises(ValueError, match="observations of size 6, the env has 8"):
        DDPG.load(tmp_path / "ok.pt", obs_dim=8)


def test_checkpoint_loads_with_weights_only(tmp_path):
    DDPG(6, 1, Config(seed=0)).save(tmp_path / "ok.pt")
    state = torch.load(tmp_path / "ok.pt", weights_only=True)
    assert state["format"] == "vcep-mj-checkpoint"


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"gamma": 1.0}, "gamma"),
        ({"capacity_gamma": 0.0}, "capacity_gamma"),
        ({"buffer_c0": 0}, "buffer_c0"),
        ({"variant": "fancy"}, "variant"),
        ({"tau": 0.0}, "tau"),
        ({"hidden_sizes": ()}, "hidden_sizes"),
        ({"target_noise": -0.1}, "target_noise must be a finite number in \\[0.0"),
        ({"target_noise_clip": 0.0}, "target_noise_clip"),
        ({"policy_delay": 0}, "policy_delay must be an integer in \\[1, 1000\\], got 0"),
        ({"policy_average_tau": 1.5}, "policy_average_tau must be a finite number in \\[0.0, 1.0\\], got 1.5"),
        ({"progress_metric": "l1"}, "progress_metric must be one of \\['euclidean', 'geodesic'\\], got 'l1'"),
    ],
)
def test_bad_config_is_rejected(kwargs, match):
    with pytest.raises(ValueError, match=match):
        Config(**kwargs)


class PointTo0(gym.Env):
    """1-D: x' = x + 0.2 a, reward -|x|; the optimal policy drives x to 0."""

    observation_space = spaces.Box(-2, 2, (1,), np.float32)
    action_space = spaces.Box(-1, 1, (1,), np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.x = self.np_random.uniform(-1, 1)
        return np.array([self.x], np.float32), {}

    def step(self, action):
        self.x = float(np.clip(self.x + 0.2 * float(action[0]), -2, 2))
        return np.array([self.x], np.float32), -(self.x**2), False, False, {}


def test_ddpg_solves_a_small_1d_control_task():
    cfg = Config(seed=0, learning_starts=200, batch_size=32, hidden_sizes=(32, 32), noise_std=0.3, gamma=0.9)
    agent = DDPG(1, 1, cfg)
    env = gym.wrappers.TimeLimit(PointTo0(), 30)
    for ep in range(1, 61):
        agent.begin_episode(ep)
        obs, _ = env.reset(seed=ep)
        done = False
        while not done:
            a = agent.act(obs, explore=True)
            nxt, r, term, trunc, _ = env.step(a)
            agent.observe(obs, a, r, nxt, term)
            obs, done = nxt, term or trunc
    for x0 in (-0.9, -0.4, 0.5, 0.9):
        env.unwrapped.x = x0
        obs = np.array([x0], np.float32)
        for _ in range(15):
            obs, *_ = env.step(agent.act(obs))
        assert abs(obs[0]) < 0.1, x0


def test_policy_delay_steps_actor_and_targets_every_nth_update():
    agent = DDPG(6, 1, Config(seed=0, policy_delay=3))
    nets = ("actor", "critic", "actor_target", "critic_target")
    for i in range(7):
        before = {n: getattr(agent, n).flat.clone() for n in nets}
        agent.update(_batch(seed=i))
        changed = {n: not torch.equal(before[n], getattr(agent, n).flat) for n in nets}
        stepped = i % 3 == 0
        assert changed == {"actor": stepped, "critic": True, "actor_target": stepped, "critic_target": stepped}, i
        assert agent.actor_opt.steps[0] == i // 3 + 1 and agent.critic_opt.steps[0] == i + 1


def test_policy_average_follows_the_actor_by_polyak_steps_and_acts_deterministically():
    agent = DDPG(6, 1, Config(seed=0, policy_average_tau=0.25, policy_delay=2, learning_starts=0))
    plain = DDPG(6, 1, Config(seed=0))
    expected = agent.actor_average.flat.clone()
    for i in range(4):
        agent.update(_batch(seed=i))
        plain.update(_batch(seed=i))
        if i % 2 == 0:  # the actor stepped (policy_delay 2): avg <- 0.25 actor + 0.75 avg
            expected = expected.lerp(agent.actor.flat, 0.25)
        assert torch.equal(agent.actor_average.flat, expected), i
    assert not torch.equal(agent.actor_average.flat, agent.actor.flat)
    obs = np.linspace(0.1, 0.9, 6, dtype=np.float32)
    avg = agent.actor_average.forward_numpy(obs.reshape(1, 1, 6))[0, 0]
    online = agent.actor.forward_numpy(obs.reshape(1, 1, 6))[0, 0]
    assert np.array_equal(agent.policy()(obs), avg) and not np.array_equal(avg, online)
    # off (the default): the average is never stepped and the actor acts
    assert torch.equal(plain.actor_average.flat, DDPG(6, 1, Config(seed=0)).actor.flat)
    assert np.array_equal(plain.policy()(obs), plain.actor.forward_numpy(obs.reshape(1, 1, 6))[0, 0])


@pytest.mark.parametrize("path", ["fast", "autograd"])
def test_target_policy_smoothing_enters_the_critic_target(path):
    # y = r + gamma (1 - d) Q'(s', clip(mu'(s') + eps, -1, 1)): noise of +5 saturates the target action
    # at +1, so the TD error is Q(s, a) - r - gamma (1 - d) Q'(s', 1), computed here by hand.
    if path == "fast" and not FAST_PATH_AVAILABLE:
        pytest.skip("no fast path in this torch")
    from vcep_mj.ddpg import ddpg_update, ddpg_update_autograd

    agent = DDPG(6, 1, Config(seed=3))
    b = Batch(*(t.unsqueeze(0) for t in _batch(seed=4)))
    with torch.no_grad():
        q = agent.critic(torch.cat([b.obs, b.actions], 2))
        q_next = agent.critic_target(torch.cat([b.next_obs, torch.ones_like(b.actions)], 2))
        expected = q - (b.rewards + 0.9 * (1 - b.terminated) * q_next)
    step = ddpg_update if path == "fast" else ddpg_update_autograd
    td, _ = step(agent.nets, b, 0.9, 0.01, None, torch.full_like(b.actions, 5.0))
    torch.testing.assert_close(td, expected, rtol=1e-5, atol=1e-6)


def test_target_noise_is_clipped_gaussian_from_the_agents_generator():
    agent = DDPG(6, 1, Config(seed=0, target_noise=0.2, target_noise_clip=0.3))
    eps = agent.only.target_noise(20000)
    assert eps.shape == (20000, 1) and eps.dtype == np.float32
    assert np.abs(eps).max() <= 0.3 + 1e-7 and (np.abs(eps) == np.float32(0.3)).mean() > 0.1  # P(|z| > 1.5) = 13%
    assert abs(float(np.std(np.clip(np.random.default_rng(1).normal(0, 0.2, 20000), -0.3, 0.3))) - eps.std()) < 0.01
    assert DDPG(6, 1, Config(seed=0)).only.target_noise(4) is None


@pytest.mark.parametrize(
    "stabilisers",
    [{}, {"target_noise": 0.2, "policy_delay": 2}, {"actor_pre_tanh_penalty": 0.1}],
    ids=["plain", "smoothed", "pre-tanh penalty"],
)
def test_autograd_reference_path_matches_the_fast_path(stabilisers):
    # The same agent on the same batches, one with the hand-written backward pass and fused Adam,
    # one with autograd and plain-tensor Adam: equal to float rounding after many updates.
    fast = DDPG(6, 1, Config(seed=2, **stabilisers))
    ref = DDPG(6, 1, Config(seed=2, autograd=True, **stabilisers))
    assert ref.autograd and (fast.autograd == (not FAST_PATH_AVAILABLE))
    for i in range(30):
        batch = _batch(seed=i)
        fast.update(batch)
        ref.update(batch)
        for name in ("critic_loss", "actor_loss"):
            assert ref.last_losses[name] == pytest.approx(fast.last_losses[name], rel=1e-4, abs=1e-6)
    for net in ("actor", "critic", "actor_target", "critic_target"):
        torch.testing.assert_close(getattr(ref, net).flat, getattr(fast, net).flat, rtol=1e-4, atol=1e-5)


@pytest.mark.parametrize("path", ["fast", "autograd"])
def test_an_actor_stuck_at_a_bound_moves_only_with_the_pre_tanh_penalty(path):
    # An actor whose output bias is -100 outputs tanh(z) = -1 in float32 for every state, where the
    # Q term's gradient 1 - tanh^2 is exactly 0: without the penalty no update can move it (the seed
    # that never learns, docs/FAILURES.md session 14); lambda mean z^2 has the gradient 2 lambda z at
    # z, which pulls the bias up (Adam's first step moves it by the learning rate).
    if path == "fast" and not FAST_PATH_AVAILABLE:
        pytest.skip("no fast path in this torch")
    moved = {}
    for penalty in (0.0, 0.01):
        agent = DDPG(6, 1, Config(seed=3, autograd=path == "autograd", actor_pre_tanh_penalty=penalty))
        with torch.no_grad():
            agent.actor.params[-1].fill_(-100.0)
        before = agent.actor.flat.clone()
        out = agent.actor(_batch(seed=1).obs[None])
        assert bool((out == -1.0).all())
        for i in range(3):
            agent.update(_batch(seed=i))
        moved[penalty] = agent.actor.flat - before
    assert torch.count_nonzero(moved[0.0]) == 0  # frozen: exactly
    bias = agent.actor.params[-1]
    assert float(moved[0.01].abs().max()) > 0 and float(bias.flatten()[0]) > -100.0  # pulled toward z = 0


def test_pre_tanh_penalty_must_be_a_non_negative_number():
    with pytest.raises(ValueError, match=r"actor_pre_tanh_penalty must be a finite number in \[0.0, inf\), got -0.1"):
        Config(actor_pre_tanh_penalty=-0.1).validate()


def test_autograd_path_trains_through_the_loop():
    cfg = Config(seed=1, autograd=True, **TINY)
    agent = DDPG(6, 1, cfg)
    env = make_env(cfg)
    rows = [train_episode(env, agent, ep) for ep in range(1, 4)]
    assert agent.updates > 0 and np.isfinite(rows[-1].critic_loss)


def test_without_the_private_torch_apis_the_reference_path_is_used(monkeypatch):
    import vcep_mj.ddpg as ddpg_module

    monkeypatch.setattr(ddpg_module, "FAST_PATH_AVAILABLE", False)
    with pytest.warns(RuntimeWarning, match="autograd reference path"):
        agent = ddpg_module.DDPG(6, 1, Config(seed=0))
    assert agent.autograd
    agent.update(_batch())
    assert np.isfinite(agent.last_losses["critic_loss"])


def test_the_learner_sets_torchs_thread_count_unless_told_not_to():
    before = torch.get_num_threads()
    try:
        torch.set_num_threads(2)
        DDPG(6, 1, Config(seed=0))
        assert torch.get_num_threads() == 1  # the default torch_threads
        torch.set_num_threads(2)
        DDPG(6, 1, Config(seed=0, torch_threads=0))
        assert torch.get_num_threads() == 2
    finally:
        torch.set_num_threads(before)


def test_gradient_clipping_bounds_each_agents_step():
    from vcep_mj.ddpg import clip_rows_

    grad = torch.tensor([[3.0, 4.0], [0.3, 0.4]])
    clip_rows_(grad, 1.0)
    torch.testing.assert_close(torch.linalg.vector_norm(grad, dim=1), torch.tensor([1.0, 0.5]))
    # Clipped and unclipped agents differ after one update on the same batch; the clipped critic
    # moves less.
    free, clipped = DDPG(6, 1, Config(seed=0)), DDPG(6, 1, Config(seed=0, max_grad_norm=1e-3))
    before = free.critic.flat.clone()
    batch = _batch()
    free.update(batch)
    clipped.update(batch)
    assert (clipped.critic.flat - before).abs().sum() < (free.critic.flat - before).abs().sum()
