"""DDPG (Lillicrap et al. 2016) with a run-time replay capacity: the nature, other and vcep variants.

The three variants share everything but the capacity schedule (`vcep_mj.buffer.make_schedule`).
Read top to bottom: networks, noise, the agent (act, observe, update), checkpoints.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from vcep_mj.buffer import Batch, ReplayBuffer, atomic_torch_save, make_schedule, safe_torch_load
from vcep_mj.config import Config

CHECKPOINT_FORMAT = "vcep-mj-checkpoint"
CHECKPOINT_VERSION = 1


def mlp(sizes: list[int], out_activation: nn.Module | None = None) -> nn.Sequential:
    layers: list[nn.Module] = []
    for i in range(len(sizes) - 1):
        layers.append(nn.Linear(sizes[i], sizes[i + 1]))
        if i < len(sizes) - 2:
            layers.append(nn.ReLU())
    if out_activation is not None:
        layers.append(out_activation)
    return nn.Sequential(*layers)


class Actor(nn.Module):
    """mu(s): observation -> action in [-1, 1] (tanh output)."""

    def __init__(self, obs_dim: int, action_dim: int, hidden: tuple[int, ...]) -> None:
        super().__init__()
        self.net = mlp([obs_dim, *hidden, action_dim], nn.Tanh())

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.net(obs)


class Critic(nn.Module):
    """Q(s, a): observation and action -> scalar value."""

    def __init__(self, obs_dim: int, action_dim: int, hidden: tuple[int, ...]) -> None:
        super().__init__()
        self.net = mlp([obs_dim + action_dim, *hidden, 1])

    def forward(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        return self.net(torch.cat([obs, action], dim=-1))


@torch.no_grad()
def soft_update(target: nn.Module, online: nn.Module, tau: float) -> None:
    """target <- tau * online + (1 - tau) * target, in place."""
    t = list(target.parameters())
    torch._foreach_lerp_(t, list(online.parameters()), tau)


def _adam(params, lr: float) -> torch.optim.Adam:
    try:
        return torch.optim.Adam(params, lr=lr, fused=True)  # about 20% faster on small nets
    except (RuntimeError, TypeError):
        return torch.optim.Adam(params, lr=lr)


class DDPG:
    """The agent: networks, targets, optimisers, replay buffer with its capacity schedule, noise.

    Use: `begin_episode(i)` at the start of training episode i (sets capacity and batch size),
    `act(obs, explore=True)`, then `observe(...)` after each env step (stores, then learns).
    """

    def __init__(self, obs_dim: int, action_dim: int, cfg: Config) -> None:
        cfg.validate()
        self.cfg, self.obs_dim, self.action_dim = cfg, int(obs_dim), int(action_dim)
        torch.manual_seed(cfg.seed)
        hidden = tuple(cfg.hidden_sizes)
        self.actor = Actor(obs_dim, action_dim, hidden)
        self.critic = Critic(obs_dim, action_dim, hidden)
        self.actor_target = Actor(obs_dim, action_dim, hidden)
        self.critic_target = Critic(obs_dim, action_dim, hidden)
        self.actor_target.load_state_dict(self.actor.state_dict())
        self.critic_target.load_state_dict(self.critic.state_dict())
        for p in (*self.actor_target.parameters(), *self.critic_target.parameters()):
            p.requires_grad_(False)
        self.actor_opt = _adam(self.actor.parameters(), cfg.actor_lr)
        self.critic_opt = _adam(self.critic.parameters(), cfg.critic_lr)

        self.schedule = make_schedule(
            cfg.variant,
            c0=cfg.buffer_c0,
            episodes=cfg.episodes,
            gamma=cfg.capacity_gamma,
            k=cfg.capacity_k,
            ceiling=cfg.capacity_ceiling,
            switch_episode=cfg.other_switch_episode,
            capacity_factor=cfg.other_capacity_factor,
            batch_factor=cfg.other_batch_factor,
        )
        seeds = np.random.SeedSequence(cfg.seed).spawn(2)
        self.buffer = ReplayBuffer(obs_dim, action_dim, self.schedule.capacity_at(1), np.random.default_rng(seeds[0]))
        self.rng = np.random.default_rng(seeds[1])  # exploration noise and warm-up actions
        self.batch_size = cfg.batch_size
        self.noise_scale = cfg.noise_std
        self.ou_state = np.zeros(action_dim)
        self.episode = 0  # training episodes begun
        self.env_steps = 0
        self.updates = 0
        self.last_losses: dict[str, float] = {"critic_loss": math.nan, "actor_loss": math.nan}

    # ------------------------------------------------------------------------------ acting
    def begin_episode(self, episode: int) -> None:
        """Apply the schedule for training episode `episode` (1-based) and decay the noise."""
        self.episode = episode
        self.buffer.set_capacity(self.schedule.capacity_at(episode))
        self.batch_size = self.schedule.batch_size_at(episode, self.cfg.batch_size)
        self.noise_scale = max(self.cfg.noise_min_std, self.cfg.noise_std * self.cfg.noise_decay ** (episode - 1))
        self.ou_state[:] = 0.0

    @torch.no_grad()
    def act(self, obs: np.ndarray, explore: bool = False) -> np.ndarray:
        """The policy's action; with `explore`, noise is added (and before `learning_starts`, the
        action is uniform random). Deterministic evaluation uses `explore=False`."""
        if explore and self.env_steps < self.cfg.learning_starts:
            return self.rng.uniform(-1.0, 1.0, size=self.action_dim).astype(np.float32)
        action = self.actor(torch.as_tensor(obs, dtype=torch.float32)).numpy()
        if explore:
            if self.cfg.noise == "gaussian":
                noise = self.noise_scale * self.rng.standard_normal(self.action_dim)
            else:  # Ornstein-Uhlenbeck with unit time step
                self.ou_state += -self.cfg.ou_theta * self.ou_state + self.noise_scale * self.rng.standard_normal(
                    self.action_dim
                )
                noise = self.ou_state
            action = np.clip(action + noise, -1.0, 1.0)
        return action.astype(np.float32)

    def observe(
        self, obs: np.ndarray, action: np.ndarray, reward: float, next_obs: np.ndarray, terminated: bool
    ) -> dict[str, float] | None:
        """Store a transition and, once `learning_starts` steps are stored, do `gradient_steps` updates.

        `terminated` must be False on a time-limit truncation, so the target bootstraps through it.
        """
        self.buffer.add(obs, action, reward, next_obs, terminated)
        self.env_steps += 1
        if self.env_steps < self.cfg.learning_starts or len(self.buffer) < self.batch_size:
            return None
        for _ in range(self.cfg.gradient_steps):
            self.last_losses = self.update(self.buffer.sample(self.batch_size))
        return self.last_losses

    # ------------------------------------------------------------------------------ learning
    def update(self, batch: Batch) -> dict[str, float]:
        """One DDPG step on `batch`: critic to the bootstrapped target, actor up the critic, soft targets."""
        with torch.no_grad():
            next_q = self.critic_target(batch.next_obs, self.actor_target(batch.next_obs))
            # Bootstrap unless the episode really ended (a truncation is not an end).
            target = batch.rewards + self.cfg.gamma * (1.0 - batch.terminated) * next_q
        critic_loss = F.mse_loss(self.critic(batch.obs, batch.actions), target)
        self.critic_opt.zero_grad(set_to_none=True)
        critic_loss.backward()
        self.critic_opt.step()

        actor_loss = -self.critic(batch.obs, self.actor(batch.obs)).mean()
        self.actor_opt.zero_grad(set_to_none=True)
        actor_loss.backward()  # also fills the critic's grads; they are cleared before its next step
        self.actor_opt.step()

        soft_update(self.critic_target, self.critic, self.cfg.tau)
        soft_update(self.actor_target, self.actor, self.cfg.tau)
        self.updates += 1
        return {"critic_loss": critic_loss.item(), "actor_loss": actor_loss.item()}

    # ---------------------------------------------------------------------------- checkpoints
    def state_dict(self) -> dict:
        """Everything needed to continue exactly: networks, optimisers, buffer, RNGs, counters."""
        return {
            "format": CHECKPOINT_FORMAT,
            "version": CHECKPOINT_VERSION,
            "config": self.cfg.to_dict(),
            "obs_dim": self.obs_dim,
            "action_dim": self.action_dim,
            "actor": self.actor.state_dict(),
            "critic": self.critic.state_dict(),
            "actor_target": self.actor_target.state_dict(),
            "critic_target": self.critic_target.state_dict(),
            "actor_opt": self.actor_opt.state_dict(),
            "critic_opt": self.critic_opt.state_dict(),
            "buffer": self.buffer.state_dict(),
            "rng": self.rng.bit_generator.state,
            "torch_rng": torch.get_rng_state(),
            "ou_state": torch.from_numpy(self.ou_state.copy()),
            "noise_scale": self.noise_scale,
            "batch_size": self.batch_size,
            "counters": {"episode": self.episode, "env_steps": self.env_steps, "updates": self.updates},
        }

    def load_state_dict(self, state: dict) -> None:
        check_checkpoint(state, self.obs_dim, self.action_dim)
        try:
            self.actor.load_state_dict(state["actor"])
            self.critic.load_state_dict(state["critic"])
            self.actor_target.load_state_dict(state["actor_target"])
            self.critic_target.load_state_dict(state["critic_target"])
            self.actor_opt.load_state_dict(state["actor_opt"])
            self.critic_opt.load_state_dict(state["critic_opt"])
        except (RuntimeError, KeyError, ValueError) as err:
            raise ValueError(f"checkpoint networks do not fit this config ({self.cfg.hidden_sizes}): {err}") from None
        self.buffer.load_state_dict(state["buffer"])
        self.rng.bit_generator.state = state["rng"]
        torch.set_rng_state(state["torch_rng"])
        self.ou_state = state["ou_state"].numpy().copy()
        self.noise_scale = float(state["noise_scale"])
        self.batch_size = int(state["batch_size"])
        c = state["counters"]
        self.episode, self.env_steps, self.updates = int(c["episode"]), int(c["env_steps"]), int(c["updates"])

    def save(self, path: str | Path, extra: dict | None = None) -> None:
        """Write a checkpoint atomically (temp file, fsync, rename)."""
        state = self.state_dict()
        if extra:
            state["extra"] = extra
        atomic_torch_save(state, path)

    @classmethod
    def load(cls, path: str | Path, obs_dim: int | None = None, action_dim: int | None = None) -> tuple[DDPG, dict]:
        """Rebuild an agent from a checkpoint (loaded with `weights_only=True`); returns (agent, state)."""
        state = safe_torch_load(path)
        check_checkpoint(state, obs_dim, action_dim, path)
        cfg = Config.from_dict(state["config"])
        agent = cls(int(state["obs_dim"]), int(state["action_dim"]), cfg)
        agent.load_state_dict(state)
        return agent, state


def check_checkpoint(
    state: dict, obs_dim: int | None = None, action_dim: int | None = None, path: str | Path | None = None
) -> None:
    """ValueError unless `state` is a vcep-mj checkpoint for these observation and action sizes."""
    where = f"checkpoint {str(path)!r}" if path is not None else "checkpoint"
    if state.get("format") != CHECKPOINT_FORMAT:
        raise ValueError(f"{where} is not a vcep-mj checkpoint (format {state.get('format')!r})")
    if state.get("version") != CHECKPOINT_VERSION:
        raise ValueError(f"{where} has version {state.get('version')!r}; this vcep-mj reads {CHECKPOINT_VERSION}")
    if obs_dim is not None and state.get("obs_dim") != obs_dim:
        raise ValueError(f"{where} is for observations of size {state.get('obs_dim')}, the env has {obs_dim}")
    if action_dim is not None and state.get("action_dim") != action_dim:
        raise ValueError(f"{where} is for actions of size {state.get('action_dim')}, the env has {action_dim}")
