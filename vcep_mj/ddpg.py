"""DDPG (Lillicrap et al. 2016) with a run-time replay capacity: the nature, other and vcep variants.

The three variants share everything but the capacity schedule (`vcep_mj.buffer.make_schedule`).
Read top to bottom: the update (for K stacked agents; the agent here is K = 1), then the agent
(act, observe, update) and its checkpoints. The networks and Adam are in `vcep_mj.nets`.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import torch

from vcep_mj.buffer import Batch, ReplayBuffer, atomic_torch_save, make_schedule, safe_torch_load
from vcep_mj.config import Config
from vcep_mj.nets import Adam, StackedMLP

CHECKPOINT_FORMAT = "vcep-mj-checkpoint"
CHECKPOINT_VERSION = 1


def ddpg_update(
    actor: StackedMLP,
    critic: StackedMLP,
    actor_target: StackedMLP,
    critic_target: StackedMLP,
    actor_opt: Adam,
    critic_opt: Adam,
    batch: Batch,
    gamma: float,
    tau: float,
) -> tuple[torch.Tensor, torch.Tensor]:
    """One DDPG step for K stacked agents on a `(K, B, ...)` batch; returns per-agent critic and
    actor losses, shape (K,).

    critic: minimise mean (Q(s, a) - y)^2,  y = r + gamma * (1 - terminated) * Q'(s', mu'(s'))
    actor:  maximise mean Q(s, mu(s)) with the critic just updated
    targets: theta' <- tau * theta + (1 - tau) * theta'
    """
    n = batch.obs.shape[1]
    with torch.no_grad():
        next_q = critic_target(torch.cat([batch.next_obs, actor_target(batch.next_obs)], dim=2))
        # Bootstrap unless the episode really ended: a time-limit truncation is not an end.
        y = torch.addcmul(batch.rewards, next_q, batch.terminated.neg().add_(1.0), value=gamma)
        q, acts = critic.forward(torch.cat([batch.obs, batch.actions], dim=2))
        td = q - y
        critic_grad, _ = critic.backward(acts, (2.0 / n) * td)
        assert critic_grad is not None
        critic_opt.step(critic.flat, critic_grad)

        action, actor_acts = actor.forward(batch.obs)
        q_pi, critic_acts = critic.forward(torch.cat([batch.obs, action], dim=2))
        # d(-mean Q)/dQ = -1/n, carried back through the critic to its action input, then the actor.
        dq = torch.full_like(q_pi, -1.0 / n)
        _, grad_in = critic.backward(critic_acts, dq, input_grad=True, param_grad=False)
        assert grad_in is not None
        actor_grad, _ = actor.backward(actor_acts, grad_in[:, :, batch.obs.shape[2] :])
        assert actor_grad is not None
        actor_opt.step(actor.flat, actor_grad)

        critic_target.soft_update_from(critic, tau)
        actor_target.soft_update_from(actor, tau)
    return td, q_pi


def losses(td: torch.Tensor, q_pi: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Per-agent critic loss mean(td^2) and actor loss -mean(Q(s, mu(s))) from `ddpg_update`'s output."""
    return (td * td).mean(dim=(1, 2)), -q_pi.mean(dim=(1, 2))


class DDPG:
    """The agent: networks, targets, optimisers, replay buffer with its capacity schedule, noise.

    Use: `begin_episode(i)` at the start of training episode i (sets capacity and batch size),
    `act(obs, explore=True)`, then `observe(...)` after each env step (stores, then learns).
    """

    def __init__(self, obs_dim: int, action_dim: int, cfg: Config) -> None:
        cfg.validate()
        self.cfg, self.obs_dim, self.action_dim = cfg, int(obs_dim), int(action_dim)
        init = torch.Generator().manual_seed(cfg.seed)  # network initialisation only
        hidden = list(cfg.hidden_sizes)
        self.actor = StackedMLP([obs_dim, *hidden, action_dim], [init], tanh_output=True)
        self.critic = StackedMLP([obs_dim + action_dim, *hidden, 1], [init])
        self.actor_target = self.actor.copy()
        self.critic_target = self.critic.copy()
        self.actor_opt = Adam(self.actor.flat, cfg.actor_lr)
        self.critic_opt = Adam(self.critic.flat, cfg.critic_lr)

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
        self._last_update: tuple[torch.Tensor, torch.Tensor] | None = None

    # ------------------------------------------------------------------------------ acting
    def begin_episode(self, episode: int) -> None:
        """Apply the schedule for training episode `episode` (1-based) and decay the noise."""
        self.episode = episode
        self.buffer.set_capacity(self.schedule.capacity_at(episode))
        self.batch_size = self.schedule.batch_size_at(episode, self.cfg.batch_size)
        self.noise_scale = max(self.cfg.noise_min_std, self.cfg.noise_std * self.cfg.noise_decay ** (episode - 1))
        self.ou_state[:] = 0.0

    def act(self, obs: np.ndarray, explore: bool = False) -> np.ndarray:
        """The policy's action; with `explore`, noise is added (and before `learning_starts`, the
        action is uniform random). Deterministic evaluation uses `explore=False`."""
        if explore and self.warming_up:
            return self.random_action()
        x = np.asarray(obs, dtype=np.float32).reshape(1, 1, self.obs_dim)
        action = self.actor.forward_numpy(x).reshape(self.action_dim)
        return self.add_noise(action) if explore else action.astype(np.float32)

    @property
    def warming_up(self) -> bool:
        """True until `learning_starts` env steps are stored: actions are then uniform random."""
        return self.env_steps < self.cfg.learning_starts

    def random_action(self) -> np.ndarray:
        return self.rng.uniform(-1.0, 1.0, size=self.action_dim).astype(np.float32)

    def add_noise(self, action: np.ndarray) -> np.ndarray:
        """Exploration: the policy's action plus Gaussian or OU noise, clipped to [-1, 1]."""
        if self.cfg.noise == "gaussian":
            noise = self.noise_scale * self.rng.standard_normal(self.action_dim)
        else:  # Ornstein-Uhlenbeck with unit time step
            self.ou_state += -self.cfg.ou_theta * self.ou_state + self.noise_scale * self.rng.standard_normal(
                self.action_dim
            )
            noise = self.ou_state
        return np.clip(action + noise, -1.0, 1.0).astype(np.float32)

    def observe(
        self, obs: np.ndarray, action: np.ndarray, reward: float, next_obs: np.ndarray, terminated: bool
    ) -> bool:
        """Store a transition and, once `learning_starts` steps are stored, do `gradient_steps`
        updates; returns whether it learned. `terminated` must be False on a time-limit
        truncation, so the target bootstraps through it."""
        self.store(obs, action, reward, next_obs, terminated)
        if not self.ready_to_learn:
            return False
        for _ in range(self.cfg.gradient_steps):
            rows = torch.from_numpy(self.buffer.sample_rows(self.batch_size)).unsqueeze(0)
            self._update_stacked(self.buffer.split_rows(rows))
        return True

    def store(self, obs: np.ndarray, action: np.ndarray, reward: float, next_obs: np.ndarray, terminated: bool) -> None:
        """Store a transition (no learning): the first half of `observe`."""
        self.buffer.add(obs, action, reward, next_obs, terminated)
        self.env_steps += 1

    @property
    def ready_to_learn(self) -> bool:
        return self.env_steps >= self.cfg.learning_starts and len(self.buffer) >= self.batch_size

    # ------------------------------------------------------------------------------ learning
    def update(self, batch: Batch) -> None:
        """One DDPG step on a `(B, ...)` batch (see `ddpg_update`)."""
        self._update_stacked(Batch(*(t.unsqueeze(0) for t in batch)))

    def _update_stacked(self, stacked: Batch) -> None:
        self._last_update = ddpg_update(
            self.actor,
            self.critic,
            self.actor_target,
            self.critic_target,
            self.actor_opt,
            self.critic_opt,
            stacked,
            self.cfg.gamma,
            self.cfg.tau,
        )
        self.updates += 1

    @property
    def last_losses(self) -> dict[str, float]:
        """Critic and actor loss of the last update (NaN before the first), computed when asked."""
        if self._last_update is None:
            return {"critic_loss": math.nan, "actor_loss": math.nan}
        critic_loss, actor_loss = losses(*self._last_update)
        return {"critic_loss": float(critic_loss[0]), "actor_loss": float(actor_loss[0])}

    # ---------------------------------------------------------------------------- checkpoints
    def state_dict(self) -> dict:
        """Everything needed to continue exactly: networks, optimisers, buffer, RNGs, counters."""
        return {
            "format": CHECKPOINT_FORMAT,
            "version": CHECKPOINT_VERSION,
            "config": self.cfg.to_dict(),
            "obs_dim": self.obs_dim,
            "action_dim": self.action_dim,
            "actor": self.actor.flat[0].clone(),
            "critic": self.critic.flat[0].clone(),
            "actor_target": self.actor_target.flat[0].clone(),
            "critic_target": self.critic_target.flat[0].clone(),
            "actor_opt": self.actor_opt.state_dict(),
            "critic_opt": self.critic_opt.state_dict(),
            "buffer": self.buffer.state_dict(),
            "rng": self.rng.bit_generator.state,
            "ou_state": torch.from_numpy(self.ou_state.copy()),
            "noise_scale": self.noise_scale,
            "batch_size": self.batch_size,
            "counters": {"episode": self.episode, "env_steps": self.env_steps, "updates": self.updates},
        }

    def load_state_dict(self, state: dict) -> None:
        check_checkpoint(state, self.obs_dim, self.action_dim)
        try:
            self.actor.load_flat(state["actor"])
            self.critic.load_flat(state["critic"])
            self.actor_target.load_flat(state["actor_target"])
            self.critic_target.load_flat(state["critic_target"])
            self.actor_opt.load_state_dict(state["actor_opt"])
            self.critic_opt.load_state_dict(state["critic_opt"])
        except (RuntimeError, KeyError, ValueError, TypeError) as err:
            raise ValueError(f"checkpoint networks do not fit this config ({self.cfg.hidden_sizes}): {err}") from None
        self.buffer.load_state_dict(state["buffer"])
        self.rng.bit_generator.state = state["rng"]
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


class AgentStack:
    """The networks and optimisers of K `DDPG` agents stacked (row k is agent k), so that one
    forward pass acts for all of them and one `ddpg_update` trains all of them.

    Only the learned state moves into the stack; each agent keeps its buffer, RNGs, schedule, noise
    and counters, so agent k draws the same noise and minibatches as it would alone. While stacked,
    an agent's own networks are stale: `scatter(j)` copies row j back into its `DDPG` object (do it
    before evaluating or checkpointing that agent). Used by `vcep_mj.training.train_lockstep`.
    """

    _SHARED = ("hidden_sizes", "actor_lr", "critic_lr", "gamma", "tau", "gradient_steps")

    def __init__(self, agents: list[DDPG]) -> None:
        if not agents:
            raise ValueError("an AgentStack needs at least one agent")
        first = agents[0]
        for a in agents[1:]:
            if (a.obs_dim, a.action_dim) != (first.obs_dim, first.action_dim):
                raise ValueError("stacked agents must have the same observation and action sizes")
            for name in self._SHARED:
                if getattr(a.cfg, name) != getattr(first.cfg, name):
                    raise ValueError(
                        f"stacked agents must share {name}: {getattr(a.cfg, name)!r} != {getattr(first.cfg, name)!r}"
                    )
        self.agents = list(agents)
        self.actor = StackedMLP.stack([a.actor for a in agents])
        self.critic = StackedMLP.stack([a.critic for a in agents])
        self.actor_target = StackedMLP.stack([a.actor_target for a in agents])
        self.critic_target = StackedMLP.stack([a.critic_target for a in agents])
        self.actor_opt = Adam.stack([a.actor_opt for a in agents])
        self.critic_opt = Adam.stack([a.critic_opt for a in agents])

    def _parts(self, owner) -> list:
        return [owner.actor, owner.critic, owner.actor_target, owner.critic_target]

    def scatter(self, j: int) -> None:
        """Copy row j (networks, targets, optimiser state) into agent j's own objects."""
        a = self.agents[j]
        for mine, theirs in zip(self._parts(self), self._parts(a), strict=True):
            theirs.flat.copy_(mine.flat[j : j + 1])
        for mine, theirs in ((self.actor_opt, a.actor_opt), (self.critic_opt, a.critic_opt)):
            theirs.m.copy_(mine.m[j : j + 1])
            theirs.v.copy_(mine.v[j : j + 1])
            theirs.steps.copy_(mine.steps[j : j + 1])

    def subset(self, keep: list[int]) -> AgentStack:
        """A stack of the agents at positions `keep`, with their current rows (agents leave a stack
        when they finish; the others go on from where they are)."""
        other = object.__new__(AgentStack)
        other.agents = [self.agents[j] for j in keep]
        index = torch.tensor(keep, dtype=torch.long)
        other.actor, other.critic, other.actor_target, other.critic_target = (
            net.select(index) for net in self._parts(self)
        )
        other.actor_opt, other.critic_opt = self.actor_opt.select(index), self.critic_opt.select(index)
        return other

    def update(self, positions: list[int]) -> None:
        """One `ddpg_update` for the agents at `positions`, each on a minibatch from its own buffer.
        Agents whose batch sizes differ (`other` with a batch factor) are updated in separate groups."""
        groups: dict[int, list[int]] = {}
        for j in positions:
            groups.setdefault(self.agents[j].batch_size, []).append(j)
        for batch_size, group in groups.items():
            rows = np.stack([self.agents[j].buffer.sample_rows(batch_size) for j in group])
            batch = self.agents[group[0]].buffer.split_rows(torch.from_numpy(rows))
            whole = len(group) == len(self.agents)
            part = self if whole else self.subset(group)
            cfg = self.agents[0].cfg
            td, q_pi = ddpg_update(
                part.actor,
                part.critic,
                part.actor_target,
                part.critic_target,
                part.actor_opt,
                part.critic_opt,
                batch,
                cfg.gamma,
                cfg.tau,
            )
            if not whole:  # write the group's rows back
                index = torch.tensor(group, dtype=torch.long)
                for mine, theirs in zip(self._parts(self), self._parts(part), strict=True):
                    mine.flat[index] = theirs.flat
                for mine, theirs in ((self.actor_opt, part.actor_opt), (self.critic_opt, part.critic_opt)):
                    mine.m[index], mine.v[index], mine.steps[index] = theirs.m, theirs.v, theirs.steps
            for i, j in enumerate(group):
                agent = self.agents[j]
                agent._last_update = (td[i : i + 1], q_pi[i : i + 1])
                agent.updates += 1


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
