"""Lockstep training throughput: K seeds in one process against one seed at a time, in one run.

    python scripts/bench_lockstep.py [--seeds 10 30] [--episodes 30]

Both sides train the default config (64-64 networks, batch 64, one gradient step per env step) on
the default layout for the same episodes of the same seeds, one torch thread. For each K: one seed
at a time (single env), the K seeds in lockstep on K single envs, and on the vector env
(`make_vector_env`), as env steps/s summed over agents, with ratios. Then, for the vector-env run,
the time per agent-step split into physics (`mj_step`), the rest of the env step, acting, sampling
the minibatches, and the update, by timing wrappers around those functions (their own cost, under
a microsecond a call, lands in the part that calls them), and the number of torch operator calls
per stacked update (torch.profiler, one update of K agents). `vcep_mj.study` trains lockstep
groups; tests/test_training.py checks that a seed in a group computes what it does alone.
"""

from __future__ import annotations

import argparse
import os
import platform
import time
from collections import defaultdict

import torch

import vcep_mj.ddpg as ddpg_module
import vcep_mj.vector_env as vector_module
from vcep_mj.buffer import ReplayBuffer
from vcep_mj.config import Config
from vcep_mj.ddpg import DDPG
from vcep_mj.training import make_env, make_vector_env, train_episodes


def alone(cfgs: list[Config], episodes: int) -> float:
    steps, t0 = 0, time.perf_counter()
    for cfg in cfgs:
        agent = DDPG(6, 1, cfg)
        train_episodes(make_env(cfg), agent, 1, episodes)
        steps += agent.env_steps
    return steps / (time.perf_counter() - t0)


def together(cfgs: list[Config], episodes: int, vector: bool) -> tuple[float, DDPG]:
    t0 = time.perf_counter()
    agent = DDPG(6, 1, cfgs)  # K agents, stacked
    envs = make_vector_env(cfgs) if vector else [make_env(cfg) for cfg in cfgs]
    train_episodes(envs, agent, 1, episodes)
    return sum(m.env_steps for m in agent.members) / (time.perf_counter() - t0), agent


def _timed(owner: object, name: str, totals: dict[str, float], label: str):
    real = getattr(owner, name)

    def wrapper(*args, **kwargs):
        t = time.perf_counter()
        try:
            return real(*args, **kwargs)
        finally:
            totals[label] += time.perf_counter() - t

    setattr(owner, name, wrapper)
    return real


def time_split(cfgs: list[Config], episodes: int) -> dict[str, float]:
    """Seconds per agent-step in each part of a vector-env lockstep run."""
    totals: dict[str, float] = defaultdict(float)
    patches = [
        (vector_module.mujoco, "mj_step", "physics"),
        (vector_module.PathPlanningVectorEnv, "step_envs", "env"),
        (DDPG, "act", "act"),
        (ReplayBuffer, "sample_rows", "sample"),
        (ReplayBuffer, "split_rows", "sample"),
        (ddpg_module, "ddpg_update", "update"),
    ]
    reals = [(owner, name, _timed(owner, name, totals, label)) for owner, name, label in patches]
    try:
        t0 = time.perf_counter()
        _, agent = together(cfgs, episodes, vector=True)
        total = time.perf_counter() - t0
    finally:
        for owner, name, real in reals:
            setattr(owner, name, real)
    steps = sum(m.env_steps for m in agent.members)
    split = {
        "physics": totals["physics"],
        "env (other)": totals["env"] - totals["physics"],
        "act": totals["act"],
        "sample": totals["sample"],
        "update": totals["update"],
    }
    split["rest (store, loop)"] = total - sum(split.values())
    return {part: s / steps for part, s in split.items()}


def torch_calls_per_update(k: int) -> int:
    """torch operator calls (top level) in one stacked update of K agents."""
    from torch.profiler import ProfilerActivity, profile

    cfgs = [Config(seed=s, learning_starts=64, episodes=2) for s in range(k)]
    agent = DDPG(6, 1, cfgs)
    train_episodes(make_vector_env(cfgs), agent, 1, 1)  # fill the buffers, warm up
    with profile(activities=[ProfilerActivity.CPU]) as prof:
        agent.learn()
    return sum(1 for e in prof.events() if e.cpu_parent is None)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--seeds", type=int, nargs="+", default=[10, 30], help="K: seeds in the lockstep group")
    p.add_argument("--episodes", type=int, default=30)
    p.add_argument("--variant", default="vcep")
    args = p.parse_args()
    torch.set_num_threads(1)
    print(f"machine: {platform.machine()}, {os.cpu_count()} cores; torch {torch.__version__}")
    for k in args.seeds:
        cfgs = [Config(variant=args.variant, seed=s) for s in range(k)]
        a = alone(cfgs, args.episodes)
        b, _ = together(cfgs, args.episodes, vector=False)
        c, _ = together(cfgs, args.episodes, vector=True)
        print(f"K = {k}:")
        print(f"  one seed at a time:           {a:8.0f} env steps/s")
        print(f"  lockstep, K single envs:      {b:8.0f} env steps/s   {b / a:5.2f} x")
        print(
            f"  lockstep, vector env:         {c:8.0f} env steps/s   {c / a:5.2f} x   ({1e3 / c:.3f} ms per agent-step)"
        )
        split = time_split(cfgs, args.episodes)
        total = sum(split.values())
        print(f"  per agent-step, vector env ({total * 1e3:.3f} ms with the timers):")
        for part, s in split.items():
            print(f"    {part:20s} {s * 1e3:7.3f} ms  {s / total:5.0%}")
        print(f"  torch operator calls per stacked update: {torch_calls_per_update(k)}")


if __name__ == "__main__":
    main()
