"""Lockstep training throughput: K seeds in one process against one seed at a time, in one run.

    python scripts/bench_lockstep.py [--seeds 10] [--episodes 30]

Both sides train the default config (64-64 networks, batch 64, one gradient step per env step) on
the default layout for the same episodes of the same seeds, one torch thread. Reported: env steps/s
summed over agents, and the ratio. `vcep_mj.study` trains lockstep groups (`--group-size` of
scripts/compare.py); tests/test_training.py checks that a seed in a group computes what it does alone.
"""

from __future__ import annotations

import argparse
import os
import platform
import time

import torch

from vcep_mj.config import Config
from vcep_mj.ddpg import DDPG
from vcep_mj.training import make_env, train_episodes


def alone(cfgs: list[Config], episodes: int) -> float:
    steps, t0 = 0, time.perf_counter()
    for cfg in cfgs:
        agent = DDPG(6, 1, cfg)
        train_episodes(make_env(cfg), agent, 1, episodes)
        steps += agent.env_steps
    return steps / (time.perf_counter() - t0)


def together(cfgs: list[Config], episodes: int) -> float:
    t0 = time.perf_counter()
    agent = DDPG(6, 1, cfgs)  # K agents, stacked
    train_episodes([make_env(cfg) for cfg in cfgs], agent, 1, episodes)
    return sum(m.env_steps for m in agent.members) / (time.perf_counter() - t0)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--seeds", type=int, default=10, help="K: seeds in the lockstep group")
    p.add_argument("--episodes", type=int, default=30)
    p.add_argument("--variant", default="vcep")
    args = p.parse_args()
    torch.set_num_threads(1)
    print(f"machine: {platform.machine()}, {os.cpu_count()} cores; torch {torch.__version__}")
    cfgs = [Config(variant=args.variant, seed=s) for s in range(args.seeds)]
    a = alone(cfgs, args.episodes)
    print(f"one seed at a time:        {a:8.0f} env steps/s")
    b = together(cfgs, args.episodes)
    print(f"{args.seeds} seeds in lockstep:     {b:8.0f} env steps/s")
    print(f"ratio:                     {b / a:8.2f} x")


if __name__ == "__main__":
    main()
