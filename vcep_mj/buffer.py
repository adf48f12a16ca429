"""A replay buffer whose capacity can change at run time, and the paper's three capacity schedules.

Storage: transitions get consecutive logical indices 0, 1, 2, ...; the live ones are the window
`[lo, hi)` with `hi - lo <= capacity`. Rows live in fixed-size chunks (`chunk_rows` transitions
each, one float32 row per transition: obs | action | reward | next_obs | terminated), so

- a capacity change only moves `lo` (O(1), nothing copied). Shrinking drops the oldest; growing
  never lowers `lo`, so a dropped transition never comes back;
- chunks that fall wholly below `lo` are recycled for new transitions, so memory is bounded by the
  largest capacity reached (plus two chunks), never by a guessed maximum;
- sampling draws logical indices uniformly from `[lo, hi)` with a seeded `numpy.random.Generator`
  (returned in increasing index order: the loss of a minibatch does not depend on its order).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple, Protocol

import numpy as np
import torch

VARIANTS = ("nature", "other", "vcep")
PAPER_C0 = 2000
"""The paper's initial replay capacity C0."""
PAPER_CAPACITY_GAMMA = 0.9
"""The paper's gamma of the vcep law (its discount factor)."""


def check_variant(variant: str) -> str:
    """`variant` if it names a capacity variant, else ValueError listing them."""
    if variant not in VARIANTS:
        raise ValueError(f"unknown variant {variant!r}; allowed: {list(VARIANTS)}")
    return variant


# --------------------------------------------------------------------------------- schedules
class CapacitySchedule(Protocol):
    """Capacity (and batch size) of the replay buffer during training episode `episode` (1-based)."""

    def capacity_at(self, episode: int) -> int: ...

    def batch_size_at(self, episode: int, base_batch_size: int) -> int: ...


def _check_c0(c0: int) -> None:
    if int(c0) != c0 or c0 < 1:
        raise ValueError(f"initial capacity C0 must be an integer >= 1, got {c0!r}")


def _check_episode(episode: int) -> None:
    if int(episode) != episode or episode < 1:
        raise ValueError(f"episode must be an integer >= 1 (episodes count from 1), got {episode!r}")


@dataclass(frozen=True)
class FixedCapacity:
    """DDPG-nature: the capacity is C0 throughout."""

    c0: int = PAPER_C0

    def __post_init__(self) -> None:
        _check_c0(self.c0)

    def capacity_at(self, episode: int) -> int:
        _check_episode(episode)
        return int(self.c0)

    def batch_size_at(self, episode: int, base_batch_size: int) -> int:
        return base_batch_size


@dataclass(frozen=True)
class TwoPhaseCapacity:
    """DDPG-other: C0 before `switch_episode`, `capacity_factor * C0` from it on.

    Our reading of Zong et al. (2017), who split training into two periods and use larger samples in
    the second; their numbers were not found. The batch can grow by `batch_factor` in phase two.
    """

    c0: int = PAPER_C0
    switch_episode: int | None = None  # required: `make_schedule` puts it at half the budget
    capacity_factor: float = 2.0
    batch_factor: float = 1.0

    def __post_init__(self) -> None:
        _check_c0(self.c0)
        if self.switch_episode is None:
            raise ValueError("switch_episode is required (make_schedule puts it at half the episode budget)")
        _check_episode(self.switch_episode)
        if not self.capacity_factor >= 1.0:
            raise ValueError(f"capacity_factor must be >= 1, got {self.capacity_factor!r}")
        if not self.batch_factor >= 1.0:
            raise ValueError(f"batch_factor must be >= 1, got {self.batch_factor!r}")

    def capacity_at(self, episode: int) -> int:
        _check_episode(episode)
        return int(self.c0) if episode < self.switch_episode else int(round(self.c0 * self.capacity_factor))

    def batch_size_at(self, episode: int, base_batch_size: int) -> int:
        _check_episode(episode)
        return base_batch_size if episode < self.switch_episode else int(round(base_batch_size * self.batch_factor))


@dataclass(frozen=True)
class LearningCurveCapacity:
    """DDPG-vcep: C_i = C0 * (1/k) * i^(-lg gamma / lg 2), i the training episode.

    Each doubling of i multiplies the capacity by 1/gamma. With C0 = 2000, gamma = 0.9, k = 1 it is
    4028, 5144, 5715, 6079, 6350 at episodes 100, 500, 1000, 1500, 2000. The paper's "C <- C (1/k)
    i^..." read as a multiplication at every step would overflow (C0 (n!)^0.152), so we read it as
    this absolute law. `ceiling` caps the capacity if given.
    """

    c0: int = PAPER_C0
    gamma: float = PAPER_CAPACITY_GAMMA
    k: float = 1.0
    ceiling: int | None = None

    def __post_init__(self) -> None:
        _check_c0(self.c0)
        if not (0.0 < self.gamma < 1.0):
            raise ValueError(f"gamma must be in the open interval (0, 1), got {self.gamma!r}")
        if not (math.isfinite(self.k) and self.k > 0):
            raise ValueError(f"k must be a finite number > 0, got {self.k!r}")
        if self.ceiling is not None and self.ceiling < 1:
            raise ValueError(f"ceiling must be None or an integer >= 1, got {self.ceiling!r}")

    @property
    def exponent(self) -> float:
        """-lg(gamma) / lg(2): 0.152 for gamma = 0.9."""
        return -math.log10(self.gamma) / math.log10(2.0)

    def capacity_at(self, episode: int) -> int:
        _check_episode(episode)
        capacity = max(1, int(round(self.c0 / self.k * episode**self.exponent)))
        return capacity if self.ceiling is None else min(capacity, int(self.ceiling))

    def batch_size_at(self, episode: int, base_batch_size: int) -> int:
        return base_batch_size


def make_schedule(variant: str, episodes: int | None = None, **params) -> CapacitySchedule:
    """The schedule of a variant: `nature` (FixedCapacity), `other` (TwoPhaseCapacity) or `vcep`
    (LearningCurveCapacity). `params` are the fields of that class (`c0`, `gamma`, `k`, `ceiling`;
    `switch_episode`, `capacity_factor`, `batch_factor`); the ones not given keep the class's
    defaults, which are the only place those defaults are written. `other` switches at
    `episodes // 2 + 1` (half the budget) unless `switch_episode` is given."""
    check_variant(variant)
    if variant == "nature":
        return FixedCapacity(**{k: v for k, v in params.items() if k == "c0"})
    if variant == "vcep":
        return LearningCurveCapacity(**{k: v for k, v in params.items() if k in ("c0", "gamma", "k", "ceiling")})
    keep = {k: v for k, v in params.items() if k in ("c0", "switch_episode", "capacity_factor", "batch_factor")}
    if keep.get("switch_episode") is None:
        if episodes is None:
            raise ValueError("the other variant needs the episode budget (episodes) or a switch_episode")
        keep["switch_episode"] = max(1, int(episodes) // 2 + 1)
    return TwoPhaseCapacity(**keep)


# ------------------------------------------------------------------------------------ buffer
class Batch(NamedTuple):
    """A sampled minibatch, float32 tensors with a leading batch dimension."""

    obs: torch.Tensor
    actions: torch.Tensor
    rewards: torch.Tensor  # (B, 1)
    next_obs: torch.Tensor
    terminated: torch.Tensor  # (B, 1): 1 where the episode really ended (no bootstrap), not on truncation


class ReplayBuffer:
    """FIFO replay of (obs, action, reward, next_obs, terminated) with a run-time capacity."""

    def __init__(
        self,
        obs_dim: int,
        action_dim: int,
        capacity: int,
        seed: int | np.random.Generator | None = None,
        chunk_rows: int | None = None,
    ) -> None:
        if obs_dim < 1 or action_dim < 1:
            raise ValueError(f"obs_dim and action_dim must be >= 1, got {obs_dim}, {action_dim}")
        if int(capacity) != capacity or capacity < 1:
            raise ValueError(f"capacity must be an integer >= 1, got {capacity!r}")
        if chunk_rows is None:
            # About an eighth of the initial capacity (at least 1024 rows): few chunks to gather from,
            # and at most two chunks of memory beyond the live window.
            chunk_rows = max(1024, 1 << max(0, int(capacity) // 8 - 1).bit_length())
        if chunk_rows < 1:
            raise ValueError(f"chunk_rows must be >= 1, got {chunk_rows}")
        self.obs_dim, self.action_dim, self.chunk_rows = int(obs_dim), int(action_dim), int(chunk_rows)
        o, a = self.obs_dim, self.action_dim
        # Column layout of a row.
        self._cols = {
            "obs": slice(0, o),
            "actions": slice(o, o + a),
            "rewards": slice(o + a, o + a + 1),
            "next_obs": slice(o + a + 1, 2 * o + a + 1),
            "terminated": slice(2 * o + a + 1, 2 * o + a + 2),
        }
        self._widths = [c.stop - c.start for c in self._cols.values()]
        self.row_width = 2 * o + a + 2
        self.rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
        self._chunks: dict[int, np.ndarray] = {}  # chunk number -> (chunk_rows, row_width)
        self._lo = 0  # oldest live logical index
        self._hi = 0  # next logical index to write
        self._capacity = 0
        self.max_capacity_reached = 0
        self.set_capacity(capacity)

    # -- capacity
    @property
    def capacity(self) -> int:
        return self._capacity

    def set_capacity(self, capacity: int) -> None:
        """Change the capacity in O(1): shrinking drops the oldest; growing brings nothing back."""
        if int(capacity) != capacity or capacity < 1:
            raise ValueError(f"capacity must be an integer >= 1, got {capacity!r}")
        self._capacity = int(capacity)
        self.max_capacity_reached = max(self.max_capacity_reached, self._capacity)
        self._lo = max(self._lo, self._hi - self._capacity)

    def __len__(self) -> int:
        return self._hi - self._lo

    @property
    def allocated_rows(self) -> int:
        """Rows held in memory (live or awaiting reuse)."""
        return len(self._chunks) * self.chunk_rows

    # -- add
    def add(
        self,
        obs: np.ndarray,
        action: np.ndarray,
        reward: float,
        next_obs: np.ndarray,
        terminated: bool,
    ) -> None:
        """Store one transition; `terminated` is True only for a real end, not a time-limit truncation."""
        obs = np.asarray(obs, dtype=np.float32)
        action = np.asarray(action, dtype=np.float32)
        next_obs = np.asarray(next_obs, dtype=np.float32)
        if obs.shape != (self.obs_dim,) or next_obs.shape != (self.obs_dim,):
            raise ValueError(
                f"obs and next_obs must have shape ({self.obs_dim},), got {obs.shape} and {next_obs.shape}"
            )
        if action.shape != (self.action_dim,):
            raise ValueError(f"action must have shape ({self.action_dim},), got {action.shape}")
        if not math.isfinite(float(reward)):
            raise ValueError(f"reward must be finite, got {reward!r}")
        row = self._row_for(self._hi)
        o, a = self.obs_dim, self.action_dim
        row[:o] = obs
        row[o : o + a] = action
        row[o + a] = reward
        row[o + a + 1 : 2 * o + a + 1] = next_obs
        row[-1] = 1.0 if terminated else 0.0
        self._hi += 1
        self._lo = max(self._lo, self._hi - self._capacity)

    def _row_for(self, index: int) -> np.ndarray:
        number, offset = divmod(index, self.chunk_rows)
        chunk = self._chunks.get(number)
        if chunk is None:
            chunk = self._new_chunk()
            self._chunks[number] = chunk
        return chunk[offset]

    def _new_chunk(self) -> np.ndarray:
        """Recycle the oldest dead chunk if there is one (O(1)), else allocate."""
        oldest = min(self._chunks) if self._chunks else None
        if oldest is not None and (oldest + 1) * self.chunk_rows <= self._lo:
            chunk = self._chunks.pop(oldest)
            # Release a second dead chunk too, so that after a shrink memory falls back toward the
            # live window instead of staying at its old size.
            nxt = oldest + 1
            if nxt in self._chunks and (nxt + 1) * self.chunk_rows <= self._lo:
                del self._chunks[nxt]
            return chunk
        return np.empty((self.chunk_rows, self.row_width), dtype=np.float32)

    # -- sample
    def sample(self, batch_size: int) -> Batch:
        """Uniform sample of live transitions (with replacement)."""
        return self.split_rows(torch.from_numpy(self.sample_rows(batch_size)))

    def sample_rows(self, batch_size: int) -> np.ndarray:
        """The same sample as packed rows, `(batch_size, row_width)`: obs, action, reward, next_obs,
        terminated side by side (`split_rows` unpacks them; K agents' rows stack into one batch)."""
        if int(batch_size) != batch_size or batch_size < 1:
            raise ValueError(f"batch_size must be an integer >= 1, got {batch_size!r}")
        if batch_size > len(self):
            raise ValueError(f"batch_size {batch_size} is larger than the {len(self)} transitions stored")
        # Same law as rng.integers(lo, hi) (floor of a uniform float, exact for counts below 2**53),
        # at a fifth of its per-call cost.
        index = self._lo + (self.rng.random(batch_size) * len(self)).astype(np.int64)
        # Sorted, so that each chunk's rows are gathered in one call; a minibatch's order is immaterial.
        index.sort()
        return self._gather(index)

    def split_rows(self, rows: torch.Tensor) -> Batch:
        """Views of packed rows `(..., row_width)` as a Batch of `(..., width)` tensors."""
        return Batch(*rows.split(self._widths, dim=-1))

    def _gather(self, index: np.ndarray) -> np.ndarray:
        """Rows of sorted logical indices: each chunk's draws are one contiguous run of `index`."""
        numbers, offsets = np.divmod(index, self.chunk_rows)
        first, last = int(numbers[0]), int(numbers[-1])
        if first == last:
            return self._chunks[first][offsets]
        out = np.empty((len(index), self.row_width), dtype=np.float32)
        bounds = np.searchsorted(numbers, np.arange(first + 1, last + 1)).tolist()
        for number, start, end in zip(range(first, last + 1), [0, *bounds], [*bounds, len(index)], strict=True):
            if end > start:
                np.take(self._chunks[number], offsets[start:end], axis=0, out=out[start:end])
        return out

    def live_rows(self) -> np.ndarray:
        """All live transitions, oldest first, as one (len, row_width) array (a copy)."""
        if len(self) == 0:
            return np.empty((0, self.row_width), dtype=np.float32)
        return self._gather(np.arange(self._lo, self._hi))

    # -- persistence
    def state_dict(self) -> dict:
        """Plain tensors and numbers only, so it loads with `torch.load(weights_only=True)`."""
        return {
            "obs_dim": self.obs_dim,
            "action_dim": self.action_dim,
            "chunk_rows": self.chunk_rows,
            "capacity": self._capacity,
            "max_capacity_reached": self.max_capacity_reached,
            "lo": self._lo,
            "hi": self._hi,
            "rows": torch.from_numpy(self.live_rows()),
            "rng": self.rng.bit_generator.state,
        }

    def load_state_dict(self, state: dict) -> None:
        try:
            obs_dim, action_dim = int(state["obs_dim"]), int(state["action_dim"])
            rows = state["rows"].numpy()
            lo, hi = int(state["lo"]), int(state["hi"])
            capacity = int(state["capacity"])
        except (KeyError, AttributeError, TypeError) as err:
            raise ValueError(f"not a replay-buffer state: {err!r}") from None
        if (obs_dim, action_dim) != (self.obs_dim, self.action_dim):
            raise ValueError(
                f"buffer state has obs/action dims ({obs_dim}, {action_dim}), "
                f"this buffer has ({self.obs_dim}, {self.action_dim})"
            )
        if rows.shape != (hi - lo, self.row_width) or hi - lo > capacity:
            raise ValueError(f"inconsistent buffer state: rows {rows.shape}, lo={lo}, hi={hi}, capacity={capacity}")
        self._chunks = {}
        self._lo, self._hi = lo, lo
        self._capacity = capacity
        for i in range(rows.shape[0]):
            self._row_for(lo + i)[:] = rows[i]
        self._hi = hi
        self.max_capacity_reached = int(state.get("max_capacity_reached", capacity))
        self.rng.bit_generator.state = state["rng"]

    def save(self, path: str | Path) -> None:
        """Write the buffer to `path` atomically (temp file, fsync, rename)."""
        from vcep_mj.fileio import atomic_torch_save

        atomic_torch_save(self.state_dict(), path)

    def load(self, path: str | Path) -> None:
        from vcep_mj.checkpoint import read_file

        self.load_state_dict(read_file(path))
