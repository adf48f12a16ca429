"""DDPG (Lillicrap et al. 2016) with a run-time replay capacity: the nature, other and vcep variants.

One learner for one agent or many: a `DDPG` holds K agents whose networks and optimisers are
stacked (row k is agent k, `vcep_mj.nets`), so that one forward pass acts for all of them and one
update trains all of them, while each agent (a `Member`) keeps its own config, replay buffer,
capacity schedule, RNGs, noise and counters. One agent alone is K = 1; nothing else differs, and
agent k of a stack computes bit for bit what it computes alone (tests/test_training.py).

Read top to bottom: the update on a stacked batch (both paths: hand-written and autograd), one
agent's own state (`Member`), the learner (`DDPG`: act, store, learn, checkpoints). The three
variants share everything but the capacity schedule (`vcep_mj.buffer.make_schedule`).
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, fields
from pathlib import Path

import numpy as np
import torch

from vcep_mj import checkpoint
from vcep_mj.buffer import Batch, ReplayBuffer
from vcep_mj.config import Config
from vcep_mj.errors import ConfigError
from vcep_mj.nets import FAST_PATH_AVAILABLE, Adam, StackedMLP, denormals_flushed

# Kept for code that imported them from here.
CHECKPOINT_FORMAT, CHECKPOINT_VERSION = checkpoint.FORMAT, checkpoint.VERSION
check_checkpoint = checkpoint.check


@dataclass
class Networks:
    """The learned state of K stacked agents: networks, targets and optimisers, row k is agent k."""

    actor: StackedMLP
    critic: StackedMLP
    actor_target: StackedMLP
    critic_target: StackedMLP
    actor_opt: Adam
    critic_opt: Adam
    actor_average: StackedMLP  # the Polyak average that acts deterministically (`Config.policy_average_tau`)

    def select(self, index: torch.Tensor) -> Networks:
        """Copies of the rows `index` (to update some agents apart from the others)."""
        return Networks(*(getattr(self, f.name).select(index) for f in fields(self)))

    def assign_rows(self, index: torch.Tensor, part: Networks) -> None:
        """Write the rows of `part` (a `select` of these) back into rows `index`."""
        for f in fields(self):
            getattr(self, f.name).assign_rows(index, getattr(part, f.name))


def clip_rows_(grad: torch.Tensor, max_norm: float | None) -> torch.Tensor:
    """Scale each agent's gradient row down to L2 norm `max_norm` at most (None: unchanged), in place."""
    if max_norm is not None:
        norms = torch.linalg.vector_norm(grad, dim=1, keepdim=True)
        grad.mul_((max_norm / (norms + 1e-6)).clamp_(max=1.0))
    return grad


def target_actions(nets: Networks, next_obs: torch.Tensor, target_noise: torch.Tensor | None) -> torch.Tensor:
    """mu'(s'), plus the target-policy smoothing noise if given (already scaled and clipped), in [-1, 1]."""
    action = nets.actor_target(next_obs)
    return action if target_noise is None else action.add_(target_noise).clamp_(-1.0, 1.0)


def ddpg_update(
    nets: Networks,
    batch: Batch,
    gamma: float,
    tau: float,
    max_grad_norm: float | None = None,
    target_noise: torch.Tensor | None = None,
    update_actor: bool = True,
    pre_tanh_penalty: float = 0.0,
) -> tuple[torch.Tensor, torch.Tensor | None]:
    """One DDPG step for K stacked agents on a `(K, B, ...)` batch; returns the TD errors
    `(K, B, 1)` and Q(s, mu(s)) `(K, B, 1)` (`losses` turns them into per-agent losses; None when
    the actor was not updated).

    critic: minimise mean (Q(s, a) - y)^2,  y = r + gamma * (1 - terminated) * Q'(s', mu'(s') + eps)
    actor:  maximise mean Q(s, mu(s)) - pre_tanh_penalty * mean z(s)^2 with the critic just updated,
            z the actor's output before its tanh, mu = tanh(z) (only if `update_actor`)
    targets: theta' <- tau * theta + (1 - tau) * theta' (only if `update_actor`)

    Two stabilisers that keep the algorithm DDPG (Fujimoto et al. 2018 add them in TD3, with a
    second critic that this does not): `target_noise` eps `(K, B, action_dim)` smooths the target
    policy (None: eps = 0, DDPG), and skipping `update_actor` on some steps delays the policy.
    `pre_tanh_penalty` > 0 keeps the actor out of its tanh's flat ends: where mu = +-1 in float32
    the Q term passes no gradient at all, the penalty's gradient does (0: off, DDPG).
    """
    actor, critic, critic_target = nets.actor, nets.critic, nets.critic_target
    n = batch.obs.shape[1]
    with torch.no_grad():
        next_q = critic_target(torch.cat([batch.next_obs, target_actions(nets, batch.next_obs, target_noise)], dim=2))
        # Bootstrap unless the episode really ended: a time-limit truncation is not an end.
        y = torch.addcmul(batch.rewards, next_q, batch.terminated.neg().add_(1.0), value=gamma)
        q, acts = critic.forward(torch.cat([batch.obs, batch.actions], dim=2))
        td = q - y
        critic_grad, _ = critic.backward(acts, (2.0 / n) * td)
        assert critic_grad is not None
        nets.critic_opt.step(critic.flat, clip_rows_(critic_grad, max_grad_norm))
        if not update_actor:
            return td, None

        action, actor_acts = actor.forward(batch.obs)
        q_pi, critic_acts = critic.forward(torch.cat([batch.obs, action], dim=2))
        # d(-mean Q)/dQ = -1/n, carried back through the critic to its action input, then the actor.
        dq = torch.full_like(q_pi, -1.0 / n)
        _, grad_in = critic.backward(critic_acts, dq, input_grad=True, param_grad=False)
        assert grad_in is not None
        pre_grad = None
        if pre_tanh_penalty > 0:  # d(penalty * mean z^2)/dz, the mean over the batch and action components
            z = actor_acts[-2]
            pre_grad = z * (2.0 * pre_tanh_penalty / (n * z.shape[2]))
        actor_grad, _ = actor.backward(actor_acts, grad_in[:, :, batch.obs.shape[2] :], pre_tanh_grad=pre_grad)
        assert actor_grad is not None
        nets.actor_opt.step(actor.flat, clip_rows_(actor_grad, max_grad_norm))

        critic_target.soft_update_from(critic, tau)
        nets.actor_target.soft_update_from(actor, tau)
    return td, q_pi


def ddpg_update_autograd(
    nets: Networks,
    batch: Batch,
    gamma: float,
    tau: float,
    max_grad_norm: float | None = None,
    target_noise: torch.Tensor | None = None,
    update_actor: bool = True,
    pre_tanh_penalty: float = 0.0,
    fused_adam: bool = FAST_PATH_AVAILABLE,
) -> tuple[torch.Tensor, torch.Tensor | None]:
    """`ddpg_update` on the reference path: the same losses, differentiated by PyTorch's autograd
    through `StackedMLP.apply`. Agents are independent, so the gradient of the sum of their losses
    is each agent's own gradient in its row. Equals `ddpg_update` to float rounding (tested)."""
    actor, critic, actor_target, critic_target = nets.actor, nets.critic, nets.actor_target, nets.critic_target
    with torch.no_grad():
        next_action = target_actions(nets, batch.next_obs, target_noise)
        next_q = critic_target.apply(critic_target.flat, torch.cat([batch.next_obs, next_action], 2))
        y = batch.rewards + gamma * (1.0 - batch.terminated) * next_q
    critic_flat = critic.flat.detach().requires_grad_()
    q = critic.apply(critic_flat, torch.cat([batch.obs, batch.actions], dim=2))
    td = q - y
    (grad,) = torch.autograd.grad((td * td).mean(dim=(1, 2)).sum(), critic_flat)
    with torch.no_grad():
        nets.critic_opt.step(critic.flat, clip_rows_(grad, max_grad_norm), fused=fused_adam)
    if not update_actor:
        return td.detach(), None
    actor_flat = actor.flat.detach().requires_grad_()
    z = actor.apply(actor_flat, batch.obs, pre_tanh=True)
    q_pi = critic.apply(critic.flat.detach(), torch.cat([batch.obs, torch.tanh(z)], dim=2))
    loss = -q_pi.mean(dim=(1, 2))
    if pre_tanh_penalty > 0:
        loss = loss + pre_tanh_penalty * (z * z).mean(dim=(1, 2))
    (grad,) = torch.autograd.grad(loss.sum(), actor_flat)
    with torch.no_grad():
        nets.actor_opt.step(actor.flat, clip_rows_(grad, max_grad_norm), fused=fused_adam)
        critic_target.soft_update_from(critic, tau)
        actor_target.soft_update_from(actor, tau)
    return td.detach(), q_pi.detach()


def losses(td: torch.Tensor, q_pi: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Per-agent critic loss mean(td^2) and actor loss -mean(Q(s, mu(s))) from `ddpg_update`'s output."""
    return (td * td).mean(dim=(1, 2)), -q_pi.mean(dim=(1, 2))


def _row_mean(t: torch.Tensor, i: int, square: bool = False) -> float:
    """The mean of row i of a stacked `(K, B, 1)` output (of its square with `square`)."""
    row = t[i : i + 1]
    return float((row * row if square else row).mean())


class Member:
    """One agent's own state inside a `DDPG`: its config, replay buffer and capacity schedule, its
    noise/warm-up generator, exploration noise and counters. Everything learned (networks,
    optimisers) is the agent's row of the `DDPG`'s stacked tensors."""

    def __init__(self, obs_dim: int, action_dim: int, cfg: Config) -> None:
        self.cfg, self.action_dim = cfg, int(action_dim)
        self.schedule = cfg.schedule()
        seeds = np.random.SeedSequence(cfg.seed).spawn(2)
        self.buffer = ReplayBuffer(obs_dim, action_dim, self.schedule.capacity_at(1), np.random.default_rng(seeds[0]))
        self.rng = np.random.default_rng(seeds[1])  # exploration noise and warm-up actions
        self.batch_size = cfg.batch_size
        self.noise_scale = cfg.noise_std
        self.ou_state = np.zeros(action_dim)
        self.episode = 0  # training episodes begun
        self.env_steps = 0
        self.updates = 0
        # (tensor, row) of its last critic and actor updates: the stacked TD errors and Q(s, mu(s)) and
        # its row in them (sliced when read).
        self.last_td: tuple[torch.Tensor, int] | None = None
        self.last_q_pi: tuple[torch.Tensor, int] | None = None

    def begin_episode(self, episode: int) -> None:
        """Apply the schedule for training episode `episode` (1-based) and decay the noise."""
        self.episode = episode
        self.buffer.set_capacity(self.schedule.capacity_at(episode))
        self.batch_size = self.schedule.batch_size_at(episode, self.cfg.batch_size)
        self.noise_scale = max(self.cfg.noise_min_std, self.cfg.noise_std * self.cfg.noise_decay ** (episode - 1))
        self.ou_state[:] = 0.0

    @property
    def warming_up(self) -> bool:
        """True until `learning_starts` env steps are stored: actions are then uniform random."""
        return self.env_steps < self.cfg.learning_starts

    @property
    def ready_to_learn(self) -> bool:
        return self.env_steps >= self.cfg.learning_starts and len(self.buffer) >= self.batch_size

    def explore(self, policy_action: np.ndarray) -> np.ndarray:
        """The training action: uniform random while warming up, else the policy's plus noise."""
        return self.random_action() if self.warming_up else self.add_noise(policy_action)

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

    def store(self, obs: np.ndarray, action: np.ndarray, reward: float, next_obs: np.ndarray, terminated: bool) -> None:
        """Store a transition; `terminated` must be False on a time-limit truncation, so the target
        bootstraps through it."""
        self.buffer.add(obs, action, reward, next_obs, terminated)
        self.env_steps += 1

    @property
    def last_losses(self) -> dict[str, float]:
        """Critic and actor loss of the last update (NaN before the first), computed when asked."""
        critic = math.nan if self.last_td is None else _row_mean(*self.last_td, square=True)
        actor = math.nan if self.last_q_pi is None else -_row_mean(*self.last_q_pi)
        return {"critic_loss": critic, "actor_loss": actor}

    @property
    def updates_actor(self) -> bool:
        """Whether its next update also steps the actor and the targets (every `policy_delay`-th)."""
        return self.updates % self.cfg.policy_delay == 0

    def target_noise(self, batch_size: int) -> np.ndarray | None:
        """Target-policy smoothing noise for one update, `(batch_size, action_dim)`, drawn from its
        generator: N(0, target_noise^2) clipped to +-target_noise_clip (None when off)."""
        std = self.cfg.target_noise
        if std == 0:
            return None
        eps = std * self.rng.standard_normal((batch_size, self.action_dim))
        clip = self.cfg.target_noise_clip
        return np.clip(eps, -clip, clip).astype(np.float32)

    def state_dict(self) -> dict:
        """Its part of a checkpoint (`vcep_mj.checkpoint`)."""
        return {
            "buffer": self.buffer.state_dict(),
            "rng": self.rng.bit_generator.state,
            "ou_state": torch.from_numpy(self.ou_state.copy()),
            "noise_scale": self.noise_scale,
            "batch_size": self.batch_size,
            "counters": {"episode": self.episode, "env_steps": self.env_steps, "updates": self.updates},
        }

    def load_state_dict(self, state: dict) -> None:
        self.buffer.load_state_dict(state["buffer"])
        self.rng.bit_generator.state = state["rng"]
        self.ou_state = state["ou_state"].numpy().copy()
        self.noise_scale = float(state["noise_scale"])
        self.batch_size = int(state["batch_size"])
        c = state["counters"]
        self.episode, self.env_steps, self.updates = int(c["episode"]), int(c["env_steps"]), int(c["updates"])


class DDPG:
    """K DDPG agents with stacked networks (K = 1: one agent). See the module docstring.

    Use, one agent: `begin_episode(i)` at the start of training episode i (sets capacity and batch
    size), `act(obs, explore=True)`, then `observe(obs, action, reward, next_obs, terminated)` after
    each env step (stores, then learns). K agents (`DDPG(obs_dim, action_dim, [cfg0, cfg1, ...])`):
    the same per agent with `k=`, or batched: `act(obs of shape (n, obs_dim), agents=[...])`,
    `store(k, ...)` for each, then one `learn(agents)` per env step (`vcep_mj.training` does this).
    The agents must share the network and update settings (`SHARED`); variants, seeds, capacities,
    batch sizes, noise and budgets may differ.

    Threads: building a `DDPG` sets torch's intra-op thread count (process-wide,
    `torch.set_num_threads`) to the config's `torch_threads`, 1 by default. Measured on a 2-core
    machine: two processes each training with torch's default threads ran about 20x slower than
    with one thread each (the threads of small matrix products fight over the cores). Set
    `torch_threads = 0` to keep the thread count the process already has.
    """

    SHARED = (
        "hidden_sizes",
        "actor_lr",
        "critic_lr",
        "gamma",
        "tau",
        "gradient_steps",
        "autograd",
        "max_grad_norm",
    ) + ("target_noise", "target_noise_clip", "policy_delay", "policy_average_tau", "actor_pre_tanh_penalty")

    def __init__(self, obs_dim: int, action_dim: int, cfg: Config | Sequence[Config]) -> None:
        cfgs = [cfg] if isinstance(cfg, Config) else list(cfg)
        if not cfgs:
            raise ConfigError("a DDPG needs at least one agent's config")
        for c in cfgs:
            c.validate()
        first = cfgs[0]
        for c in cfgs[1:]:
            for name in self.SHARED:
                if getattr(c, name) != getattr(first, name):
                    raise ConfigError(
                        f"stacked agents must share {name}: {getattr(c, name)!r} != {getattr(first, name)!r}"
                    )
        if first.torch_threads > 0 and torch.get_num_threads() != first.torch_threads:
            torch.set_num_threads(first.torch_threads)
        self.obs_dim, self.action_dim = int(obs_dim), int(action_dim)
        self.members = [Member(obs_dim, action_dim, c) for c in cfgs]
        # Agent k's networks come from its own generator, in this order, as if it were alone.
        inits = [torch.Generator().manual_seed(c.seed) for c in cfgs]
        hidden = list(first.hidden_sizes)
        actor = StackedMLP([obs_dim, *hidden, action_dim], inits, tanh_output=True)
        critic = StackedMLP([obs_dim + action_dim, *hidden, 1], inits)
        self.nets = Networks(
            actor,
            critic,
            actor.copy(),
            critic.copy(),
            Adam(actor.flat, first.actor_lr),
            Adam(critic.flat, first.critic_lr),
            actor.copy(),
        )
        self.autograd = first.autograd or not FAST_PATH_AVAILABLE
        if not first.autograd and not FAST_PATH_AVAILABLE:
            warnings.warn(
                f"torch {torch.__version__} lacks a private API of the fast update path "
                "(torch._fused_adam_, aten.tanh_backward or aten.threshold_backward); "
                "using the autograd reference path (same results to float rounding, slower)",
                RuntimeWarning,
                stacklevel=2,
            )

    @property
    def k(self) -> int:
        """Number of agents."""
        return len(self.members)

    # ------------------------------------------------------------------ one agent (K = 1) views
    @property
    def only(self) -> Member:
        """The agent of a K = 1 learner (an error for K > 1: name the agent there)."""
        if len(self.members) != 1:
            raise ValueError(f"this DDPG holds {len(self.members)} agents; use .members[k] or pass k=")
        return self.members[0]

    _NETS = frozenset(f.name for f in fields(Networks))
    _ONE_AGENT = frozenset(
        ("cfg", "buffer", "schedule", "rng", "episode", "env_steps", "updates", "batch_size", "noise_scale")
        + ("warming_up", "ready_to_learn", "last_losses")
    )

    def __getattr__(self, name: str):
        """`agent.actor` etc. are the stacked networks (`self.nets`); for K = 1, `agent.buffer`,
        `agent.episode`, ... (`_ONE_AGENT`) are the one agent's (`self.only`)."""
        if name in DDPG._NETS and "nets" in self.__dict__:
            return getattr(self.__dict__["nets"], name)
        if name in DDPG._ONE_AGENT:
            return getattr(self.only, name)
        raise AttributeError(f"{type(self).__name__!r} object has no attribute {name!r}")

    # ------------------------------------------------------------------------------ acting
    def begin_episode(self, episode: int, k: int = 0) -> None:
        """Apply agent k's schedule for training episode `episode` (1-based) and decay its noise."""
        self.members[k].begin_episode(episode)

    def act(self, obs: np.ndarray, explore: bool = False, agents: list[int] | None = None) -> np.ndarray:
        """Actions of the agents `agents` (default: all) for observations `(n, obs_dim)`, one row
        each; for one agent also `(obs_dim,)` -> `(action_dim,)`. With `explore`, each agent adds
        its noise (before its `learning_starts`, it acts uniformly at random). Deterministic
        evaluation uses `explore=False`."""
        agents = list(range(len(self.members))) if agents is None else agents
        obs = np.asarray(obs, dtype=np.float32)
        single = obs.ndim == 1
        if single and len(agents) != 1:
            raise ValueError(f"one observation of shape {obs.shape} for {len(agents)} agents")
        members = [self.members[k] for k in agents]
        out = np.empty((len(agents), self.action_dim), dtype=np.float32)
        if explore and all(m.warming_up for m in members):
            for j, m in enumerate(members):
                out[j] = m.random_action()
        else:
            rows = None if len(agents) == len(self.members) else (agents[0] if len(agents) == 1 else agents)
            net = self.nets.actor if explore else self.policy_net
            policy = net.forward_numpy(obs.reshape(len(agents), 1, self.obs_dim), rows)[:, 0, :]
            if explore:
                for j, m in enumerate(members):
                    out[j] = m.explore(policy[j])
            else:
                out[:] = policy
        return out[0] if single else out

    @property
    def policy_net(self) -> StackedMLP:
        """The stack that acts deterministically (`act(explore=False)`, evaluation): the Polyak
        average of the actor with `policy_average_tau` > 0, else the actor itself; row k is agent
        k's policy. `policy_net.select(torch.tensor([k]))` is a snapshot of it (for
        `vcep_mj.training.evaluate_policies`)."""
        return self.nets.actor_average if self.members[0].cfg.policy_average_tau > 0 else self.nets.actor

    def policy(self, k: int = 0) -> Callable[[np.ndarray], np.ndarray]:
        """Agent k's deterministic policy, `obs (obs_dim,) -> action (action_dim,)` (for evaluation)."""
        return lambda obs: self.act(obs, agents=[k])

    # ------------------------------------------------------------------------------ learning
    def observe(
        self, obs: np.ndarray, action: np.ndarray, reward: float, next_obs: np.ndarray, terminated: bool, k: int = 0
    ) -> bool:
        """Store agent k's transition and let it learn (`learn([k])`); returns whether it learned."""
        self.store(k, obs, action, reward, next_obs, terminated)
        return bool(self.learn([k]))

    def store(
        self, k: int, obs: np.ndarray, action: np.ndarray, reward: float, next_obs: np.ndarray, terminated: bool
    ) -> None:
        """Store a transition of agent k (no learning)."""
        self.members[k].store(obs, action, reward, next_obs, terminated)

    def learn(self, agents: list[int] | None = None) -> list[int]:
        """`gradient_steps` updates for those of `agents` (default: all) that are ready to learn
        (`learning_starts` steps stored and a batch's worth in the buffer); returns them."""
        agents = list(range(len(self.members))) if agents is None else agents
        ready = [k for k in agents if self.members[k].ready_to_learn]
        if ready:
            for _ in range(self.members[0].cfg.gradient_steps):
                self._update(ready)
        return ready

    def update(self, batch: Batch) -> None:
        """One DDPG step of a K = 1 learner on a `(B, ...)` batch (see `ddpg_update`)."""
        self._apply_update(self.nets, Batch(*(t.unsqueeze(0) for t in batch)), [self.only])

    def _update(self, agents: list[int]) -> None:
        """One update for `agents`, each on a minibatch from its own buffer. Agents whose batch sizes
        differ (`other` with a batch factor), or of which only some step their actor this time
        (`policy_delay` with different update counts), are updated in separate groups; a group that
        is not the whole stack is updated on a copy of its rows, which are then written back."""
        groups: dict[tuple[int, bool], list[int]] = {}
        for k in agents:
            m = self.members[k]
            groups.setdefault((m.batch_size, m.updates_actor), []).append(k)
        for (batch_size, _), group in groups.items():
            members = [self.members[k] for k in group]
            samples = [m.buffer.sample_rows(batch_size) for m in members]
            rows = samples[0][None] if len(samples) == 1 else np.stack(samples)
            batch = members[0].buffer.split_rows(torch.from_numpy(rows))
            if len(group) == len(self.members):
                self._apply_update(self.nets, batch, members)
                continue
            index = torch.tensor(group, dtype=torch.long)
            part = self.nets.select(index)
            self._apply_update(part, batch, members)
            self.nets.assign_rows(index, part)

    def _apply_update(self, nets: Networks, batch: Batch, members: list[Member]) -> None:
        """The update of `members` (rows of `nets`); its arithmetic runs with subnormal floats
        flushed to zero (`vcep_mj.nets.denormals_flushed`)."""
        cfg = members[0].cfg
        n = batch.obs.shape[1]
        noise = [m.target_noise(n) for m in members]
        target_noise = None if noise[0] is None else torch.from_numpy(np.stack(noise))  # type: ignore[arg-type]
        step = ddpg_update_autograd if self.autograd else ddpg_update
        with denormals_flushed():
            td, q_pi = step(
                nets,
                batch,
                cfg.gamma,
                cfg.tau,
                cfg.max_grad_norm,
                target_noise,
                members[0].updates_actor,
                cfg.actor_pre_tanh_penalty,
            )
            if q_pi is not None and cfg.policy_average_tau > 0:
                nets.actor_average.soft_update_from(nets.actor, cfg.policy_average_tau)
        for i, m in enumerate(members):
            m.last_td = (td, i)
            if q_pi is not None:
                m.last_q_pi = (q_pi, i)
            m.updates += 1

    # ---------------------------------------------------------------------------- checkpoints
    def state_dict(self, k: int = 0) -> dict:
        """Agent k's complete state, in the checkpoint format (`vcep_mj.checkpoint`)."""
        return checkpoint.agent_state(self, k)

    def load_state_dict(self, state: dict, k: int = 0) -> None:
        """Load a checkpoint's state into agent k (it must fit this learner's sizes)."""
        checkpoint.load_agent_state(self, state, k)

    def save(self, path: str | Path, extra: dict | None = None, k: int = 0) -> None:
        """Write agent k's checkpoint atomically (temp file, fsync, rename)."""
        checkpoint.save(self, path, k, extra)

    @classmethod
    def load(cls, path: str | Path, obs_dim: int | None = None, action_dim: int | None = None) -> tuple[DDPG, dict]:
        """A K = 1 learner from a checkpoint (loaded with `weights_only=True`); returns (agent, state)."""
        state = checkpoint.read_file(path)
        return cls.from_state(state, obs_dim, action_dim, path), state

    @classmethod
    def from_state(
        cls, state: dict, obs_dim: int | None = None, action_dim: int | None = None, path: str | Path | None = None
    ) -> DDPG:
        """A K = 1 learner from a checkpoint's state (as `checkpoint.read_file` returns it)."""
        checkpoint.check(state, obs_dim, action_dim, path)
        try:
            cfg = Config.from_dict(state["config"])
            agent = cls(int(state["obs_dim"]), int(state["action_dim"]), cfg)
        except (KeyError, TypeError, ValueError) as err:
            where = f"checkpoint {str(path)!r}" if path is not None else "checkpoint"
            raise checkpoint.CheckpointError(f"{where} has an unusable config: {err}") from None
        agent.load_state_dict(state)
        return agent
