"""Replay-buffer speed against Stable-Baselines3's ReplayBuffer, in one run; capacity-change cost.

    pip install -e ".[bench]"; python scripts/bench_buffer.py

Add: one transition at a time (the DDPG loop's pattern). Sample: batches of 64 as torch tensors.
Capacity change: the time of one `set_capacity` call with 10^3 and 10^6 transitions stored.
"""

from __future__ import annotations

import argparse
import os
import platform
import timeit

import gymnasium as gym
import numpy as np

from vcep_mj.buffer import ReplayBuffer

OBS, ACT = 6, 1


def ours(capacity: int, n_add: int, n_sample: int) -> tuple[float, float]:
    buf = ReplayBuffer(OBS, ACT, capacity, seed=0)
    o = np.zeros(OBS, np.float32)
    a = np.zeros(ACT, np.float32)
    add = timeit.timeit(lambda: buf.add(o, a, 1.0, o, False), number=n_add) / n_add
    sample = timeit.timeit(lambda: buf.sample(64), number=n_sample) / n_sample
    return add, sample


def sb3(capacity: int, n_add: int, n_sample: int) -> tuple[float, float]:
    from stable_baselines3.common.buffers import ReplayBuffer as SB3Buffer

    buf = SB3Buffer(
        capacity,
        gym.spaces.Box(-1, 1, (OBS,)),
        gym.spaces.Box(-1, 1, (ACT,)),
        device="cpu",
        handle_timeout_termination=True,
    )
    o = np.zeros((1, OBS), np.float32)
    a = np.zeros((1, ACT), np.float32)
    r, d, infos = np.zeros(1), np.zeros(1), [{}]
    add = timeit.timeit(lambda: buf.add(o, o, a, r, d, infos), number=n_add) / n_add
    sample = timeit.timeit(lambda: buf.sample(64), number=n_sample) / n_sample
    return add, sample


def capacity_change(stored: int, repeats: int = 2000) -> float:
    buf = ReplayBuffer(OBS, ACT, stored, seed=0)
    rows = np.zeros(OBS, np.float32)
    for _ in range(stored):
        buf.add(rows, np.zeros(ACT, np.float32), 0.0, rows, False)
    caps = [stored + 1, stored]
    i = [0]

    def change() -> None:
        buf.set_capacity(caps[i[0] & 1])
        i[0] += 1

    return timeit.timeit(change, number=repeats) / repeats


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--adds", type=int, default=20000)
    p.add_argument("--samples", type=int, default=5000)
    args = p.parse_args()
    print(f"machine: {platform.machine()}, {os.cpu_count()} cores")
    print(
        f"{'capacity':>9} | {'add us ours':>11} {'add us SB3':>10} {'ratio':>6} | "
        f"{'sample us ours':>14} {'SB3':>6} {'ratio':>6}"
    )
    for capacity in (6350, 100_000):
        oa, os_ = ours(capacity, max(args.adds, capacity + 1), args.samples)
        sa, ss = sb3(capacity, max(args.adds, capacity + 1), args.samples)
        print(
            f"{capacity:>9} | {oa * 1e6:11.2f} {sa * 1e6:10.2f} {sa / oa:5.2f}x | "
            f"{os_ * 1e6:14.2f} {ss * 1e6:6.2f} {ss / os_:5.2f}x"
        )
    small, big = capacity_change(10**3), capacity_change(10**6)
    print(
        f"set_capacity with 10^3 stored: {small * 1e9:.0f} ns; with 10^6 stored: {big * 1e9:.0f} ns "
        f"(ratio {big / small:.2f})"
    )


if __name__ == "__main__":
    main()
