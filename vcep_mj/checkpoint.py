"""The checkpoint format: one agent's complete training state in a file `torch.load(weights_only=True)`
reads (plain tensors, numbers, strings, lists and dicts: a checkpoint cannot run code).

| key                                     | content                                                 |
|-----------------------------------------|---------------------------------------------------------|
| `format`, `version`                     | `"vcep-mj-checkpoint"`, 1                               |
| `config`                                | the agent's `Config` as a dict                          |
| `obs_dim`, `action_dim`                 | sizes of the env it was trained on                      |
| `actor`, `critic`, `actor_target`, `critic_target` | flat parameter rows `(P,)`                   |
| `actor_average`                         | the actor's Polyak average `(P,)`; absent in older files: the actor |
| `actor_opt`, `critic_opt`               | Adam state: `m`, `v` `(P,)` and the step count `t`       |
| `buffer`                                | `ReplayBuffer.state_dict()`: live rows, window, its RNG |
| `rng`                                   | state of the agent's noise/warm-up generator            |
| `ou_state`, `noise_scale`, `batch_size` | exploration and schedule state                          |
| `counters`                              | `episode`, `env_steps`, `updates`                       |
| `extra`                                 | optional, free-form                                     |

A file holds one agent; agent k of a stack of K is saved as its row k and loads into any row of
any stack of the same sizes, so a checkpoint of a seed trained alone and of the same seed trained
with others are the same file. Files are written atomically (`vcep_mj.fileio`).
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import torch

from vcep_mj.errors import CheckpointError
from vcep_mj.fileio import atomic_torch_save

if TYPE_CHECKING:
    from vcep_mj.ddpg import DDPG

FORMAT = "vcep-mj-checkpoint"
VERSION = 1
_NETS = ("actor", "critic", "actor_target", "critic_target", "actor_average")


def read_file(path: str | Path) -> dict:
    """`torch.load(weights_only=True)`; CheckpointError for a missing, corrupt or foreign file."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"checkpoint {str(path)!r} does not exist")
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:
        first_line = (str(err).strip().splitlines() or [""])[0]
        raise CheckpointError(
            f"checkpoint {str(path)!r} is corrupt or not a vcep-mj file: {type(err).__name__}: {first_line}"
        ) from None
    if not isinstance(state, dict):
        raise CheckpointError(f"checkpoint {str(path)!r} holds a {type(state).__name__}, not a vcep-mj state dict")
    return state


def check(
    state: dict, obs_dim: int | None = None, action_dim: int | None = None, path: str | Path | None = None
) -> None:
    """CheckpointError unless `state` is a vcep-mj checkpoint for these observation and action sizes."""
    where = f"checkpoint {str(path)!r}" if path is not None else "checkpoint"
    if state.get("format") != FORMAT:
        raise CheckpointError(f"{where} is not a vcep-mj checkpoint (format {state.get('format')!r})")
    if state.get("version") != VERSION:
        raise CheckpointError(f"{where} has version {state.get('version')!r}; this vcep-mj reads {VERSION}")
    if obs_dim is not None and state.get("obs_dim") != obs_dim:
        raise CheckpointError(f"{where} is for observations of size {state.get('obs_dim')}, the env has {obs_dim}")
    if action_dim is not None and state.get("action_dim") != action_dim:
        raise CheckpointError(f"{where} is for actions of size {state.get('action_dim')}, the env has {action_dim}")


def agent_state(agent: DDPG, k: int = 0) -> dict:
    """The state of agent k of `agent` (a stack of K), in the format above."""
    member = agent.members[k]
    state: dict = {"format": FORMAT, "version": VERSION, "config": member.cfg.to_dict()}
    state.update(obs_dim=agent.obs_dim, action_dim=agent.action_dim)
    for name in _NETS:  # the parameters without the rows' padding (nets.ROW_ALIGN)
        net = getattr(agent, name)
        state[name] = net.flat[k, : net.n_params].clone()
    for name, net in (("actor_opt", agent.actor), ("critic_opt", agent.critic)):
        opt, n = getattr(agent, name), net.n_params
        state[name] = {"m": opt.m[k, :n].clone(), "v": opt.v[k, :n].clone(), "t": int(opt.steps[k])}
    state.update(member.state_dict())
    return state


def load_agent_state(agent: DDPG, state: dict, k: int = 0) -> None:
    """Load a checkpoint's state into agent k of `agent` (networks, optimisers, buffer, RNGs, counters)."""
    check(state, agent.obs_dim, agent.action_dim)
    try:
        state = {**state, "actor_average": state.get("actor_average", state.get("actor"))}  # older files
        for name in _NETS:
            net, row = getattr(agent, name), state[name]
            if not isinstance(row, torch.Tensor) or row.numel() != net.n_params:
                raise ValueError(f"{name} parameters of shape {tuple(getattr(row, 'shape', ()))}")
        rows = {name: state[name].reshape(-1) for name in _NETS}
        opts = {}
        for name, net in (("actor_opt", agent.actor), ("critic_opt", agent.critic)):
            s, width = state[name], net.n_params
            m, v, t = s["m"], s["v"], int(s["t"])
            if (
                not (isinstance(m, torch.Tensor) and isinstance(v, torch.Tensor))
                or m.numel() != width
                or v.numel() != width
            ):
                raise ValueError(f"{name} state does not fit")
            opts[name] = (m.reshape(-1), v.reshape(-1), t)
    except (KeyError, TypeError, ValueError, RuntimeError) as err:
        raise CheckpointError(
            f"checkpoint networks do not fit this config ({agent.members[k].cfg.hidden_sizes}): {err}"
        ) from None
    # The agent's own state first: if it is malformed, nothing of the agent has changed yet.
    member = agent.members[k]
    backup = member.state_dict()
    try:
        member.load_state_dict(state)
    except (KeyError, TypeError, ValueError, AttributeError, IndexError) as err:
        member.load_state_dict(backup)
        raise CheckpointError(f"checkpoint state is incomplete or malformed: {type(err).__name__}: {err}") from None
    for name, row in rows.items():
        getattr(agent, name).flat[k, : row.numel()].copy_(row)
    for name, (m, v, t) in opts.items():
        getattr(agent, name).set_row(k, m, v, t)


def save(agent: DDPG, path: str | Path, k: int = 0, extra: dict | None = None) -> None:
    """Write agent k's checkpoint atomically."""
    state = agent_state(agent, k)
    if extra:
        state["extra"] = extra
    atomic_torch_save(state, path)
