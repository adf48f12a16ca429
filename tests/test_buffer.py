"""Replay capacity laws and the run-time-capacity buffer."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from vcep_mj.buffer import (
    FixedCapacity,
    LearningCurveCapacity,
    ReplayBuffer,
    TwoPhaseCapacity,
    make_schedule,
)


@pytest.mark.parametrize(
    "episode, capacity", [(1, 2000), (100, 4028), (500, 5144), (1000, 5715), (1500, 6079), (2000, 6350)]
)
def test_vcep_capacity_follows_learning_curve(episode, capacity):
    assert LearningCurveCapacity(c0=2000, gamma=0.9).capacity_at(episode) == capacity


def test_vcep_capacity_grows_by_one_over_gamma_per_doubling():
    law = LearningCurveCapacity(c0=10**6, gamma=0.8)
    assert law.capacity_at(64) / law.capacity_at(32) == pytest.approx(1 / 0.8, rel=1e-5)


def test_vcep_k_and_ceiling():
    assert LearningCurveCapacity(c0=2000, k=2.0).capacity_at(1000) == 2858
    assert LearningCurveCapacity(c0=2000, ceiling=5000).capacity_at(1000) == 5000


def test_nature_is_fixed():
    law = FixedCapacity(2000)
    assert {law.capacity_at(i) for i in (1, 100, 2000)} == {2000}


def test_other_switches_at_half_the_budget():
    law = make_schedule("other", c0=2000, episodes=500)
    assert isinstance(law, TwoPhaseCapacity)
    assert law.capacity_at(250) == 2000
    assert law.capacity_at(251) == 4000
    big_batch = TwoPhaseCapacity(2000, switch_episode=10, batch_factor=2.0)
    assert big_batch.batch_size_at(9, 64) == 64 and big_batch.batch_size_at(10, 64) == 128


@pytest.mark.parametrize(
    "build, match",
    [
        (lambda: LearningCurveCapacity(c0=0), "C0"),
        (lambda: LearningCurveCapacity(c0=-5), "C0"),
        (lambda: LearningCurveCapacity(gamma=1.0), "gamma"),
        (lambda: LearningCurveCapacity(gamma=0.0), "gamma"),
        (lambda: LearningCurveCapacity(gamma=1.5), "gamma"),
        (lambda: LearningCurveCapacity(k=0.0), "k must"),
        (lambda: LearningCurveCapacity(k=-1.0), "k must"),
        (lambda: FixedCapacity(0), "C0"),
        (lambda: make_schedule("greedy"), "unknown variant"),
        (lambda: ReplayBuffer(3, 1, capacity=-1), "capacity"),
        (lambda: LearningCurveCapacity().capacity_at(0), "episode"),
    ],
)
def test_bad_schedule_and_capacity_values_are_rejected(build, match):
    with pytest.raises(ValueError, match=match):
        build()


def _fill(buf: ReplayBuffer, start: int, count: int) -> None:
    for i in range(start, start + count):
        buf.add(
            np.full(buf.obs_dim, i, np.float32), np.zeros(buf.action_dim), float(i), np.full(buf.obs_dim, i + 1), False
        )


def _live_ids(buf: ReplayBuffer) -> list[int]:
    return buf.live_rows()[:, 0].astype(int).tolist()


def test_fifo_eviction_keeps_the_newest():
    buf = ReplayBuffer(2, 1, capacity=5, chunk_rows=3)
    _fill(buf, 0, 12)
    assert len(buf) == 5
    assert _live_ids(buf) == [7, 8, 9, 10, 11]


def test_shrink_drops_oldest_and_grow_does_not_resurrect():
    buf = ReplayBuffer(2, 1, capacity=10, chunk_rows=4)
    _fill(buf, 0, 10)
    buf.set_capacity(4)
    assert _live_ids(buf) == [6, 7, 8, 9]
    buf.set_capacity(10)
    assert _live_ids(buf) == [6, 7, 8, 9]  # nothing comes back
    _fill(buf, 10, 3)
    assert _live_ids(buf) == [6, 7, 8, 9, 10, 11, 12]


def test_sampling_never_returns_a_dead_slot():
    buf = ReplayBuffer(2, 1, capacity=50, seed=0, chunk_rows=16)
    _fill(buf, 0, 200)
    buf.set_capacity(30)
    _fill(buf, 200, 7)  # recycles chunks that held dead rows
    for _ in range(50):
        ids = buf.sample(25).obs[:, 0].numpy()
        assert ids.min() >= 207 - 30 and ids.max() <= 206


def test_memory_bounded_by_largest_capacity_reached():
    buf = ReplayBuffer(2, 1, capacity=100, chunk_rows=32)
    _fill(buf, 0, 5000)
    assert buf.allocated_rows <= 100 + 2 * 32
    buf.set_capacity(300)
    _fill(buf, 5000, 5000)
    assert buf.allocated_rows <= 300 + 2 * 32
    buf.set_capacity(50)
    _fill(buf, 10000, 2000)
    assert buf.allocated_rows <= 300 + 2 * 32


def test_capacity_change_does_not_touch_stored_rows():
    buf = ReplayBuffer(2, 1, capacity=1000, chunk_rows=64)
    _fill(buf, 0, 1000)
    chunks_before = {k: id(v) for k, v in buf._chunks.items()}
    buf.set_capacity(10)
    buf.set_capacity(5000)
    assert {k: id(v) for k, v in buf._chunks.items()} == chunks_before


def test_sample_is_uniform_over_live_transitions():
    buf = ReplayBuffer(1, 1, capacity=10, seed=1, chunk_rows=4)
    _fill(buf, 0, 10)
    draws = np.concatenate([buf.sample(10).obs[:, 0].numpy() for _ in range(1000)]).astype(int)
    counts = np.bincount(draws, minlength=10)
    assert counts.min() > 850 and counts.max() < 1150


def test_sample_is_typed_and_reproducible():
    a, b = ReplayBuffer(3, 2, 100, seed=7), ReplayBuffer(3, 2, 100, seed=7)
    _fill(a, 0, 50)
    _fill(b, 0, 50)
    sa, sb = a.sample(8), b.sample(8)
    assert sa._fields == ("obs", "actions", "rewards", "next_obs", "terminated")
    assert sa.obs.shape == (8, 3) and sa.actions.shape == (8, 2) and sa.rewards.shape == (8, 1)
    assert sa.obs.dtype == torch.float32
    for x, y in zip(sa, sb, strict=True):
        assert torch.equal(x, y)
    torch.testing.assert_close(sa.next_obs[:, 0], sa.obs[:, 0] + 1)


def test_termination_is_stored_apart_from_truncation():
    buf = ReplayBuffer(1, 1, 10, seed=0)
    buf.add([0.0], [0.0], 0.0, [1.0], terminated=True)
    buf.add([1.0], [0.0], 0.0, [2.0], terminated=False)  # e.g. a time-limit truncation
    rows = buf.live_rows()
    assert rows[:, -1].tolist() == [1.0, 0.0]


def test_bad_batch_and_transition_are_rejected():
    buf = ReplayBuffer(3, 1, 10)
    _fill(buf, 0, 4)
    with pytest.raises(ValueError, match="larger than the 4 transitions stored"):
        buf.sample(5)
    with pytest.raises(ValueError, match=r"shape \(3,\)"):
        buf.add(np.zeros(4), np.zeros(1), 0.0, np.zeros(3), False)
    with pytest.raises(ValueError, match=r"action must have shape \(1,\)"):
        buf.add(np.zeros(3), np.zeros(2), 0.0, np.zeros(3), False)
    with pytest.raises(ValueError, match="reward must be finite"):
        buf.add(np.zeros(3), np.zeros(1), float("nan"), np.zeros(3), False)


def test_save_load_round_trip(tmp_path):
    buf = ReplayBuffer(2, 1, capacity=30, seed=3, chunk_rows=8)
    _fill(buf, 0, 77)
    buf.set_capacity(20)
    buf.save(tmp_path / "buf.pt")
    other = ReplayBuffer(2, 1, capacity=5, seed=99, chunk_rows=8)
    other.load(tmp_path / "buf.pt")
    assert len(other) == 20 and other.capacity == 20
    np.testing.assert_array_equal(other.live_rows(), buf.live_rows())
    for x, y in zip(other.sample(16), buf.sample(16), strict=True):  # RNG state restored too
        assert torch.equal(x, y)
    _fill(other, 77, 1)
    assert _live_ids(other)[-1] == 77 and len(other) == 20


def test_load_rejects_corrupt_or_foreign_files(tmp_path):
    buf = ReplayBuffer(2, 1, 10)
    (tmp_path / "junk.pt").write_bytes(b"not a checkpoint at all")
    with pytest.raises(ValueError, match="corrupt"):
        buf.load(tmp_path / "junk.pt")
    with pytest.raises(ValueError, match="does not exist"):
        buf.load(tmp_path / "missing.pt")
    ReplayBuffer(3, 1, 10).save(tmp_path / "other.pt")
    with pytest.raises(ValueError, match="obs/action dims"):
        buf.load(tmp_path / "other.pt")
