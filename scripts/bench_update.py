"""The stacked update with subnormal floats flushed to zero against kept, on a trained state.

    python scripts/bench_update.py [--preset paper] [--seeds 10] [--warm-episodes 100]

Trains K seeds of a preset in lockstep (vector env, default layout) for `--warm-episodes` twice:
with the library's update (`vcep_mj.nets.denormals_flushed` around its arithmetic) and with
subnormals kept (the flush replaced by a no-op, as before it existed). It reports the wall time of
each, how many Adam moments have decayed below 1.2e-38 (subnormal: the moments of weights whose
gradient stays exactly zero, as a saturated tanh output gives) and whether the two trained the same
weights bit for bit, then times `--updates` stacked
updates (`DDPG.learn`, sampling included) of each trained state, from a fresh copy each round,
alternating the two sides for `--rounds` rounds. One torch thread. A benchmark, not a test.
"""

from __future__ import annotations

import argparse
import contextlib
import copy
import os
import platform
import statistics
import time

import torch

import vcep_mj.ddpg as ddpg_module
from vcep_mj.config import build_config
from vcep_mj.ddpg import DDPG
from vcep_mj.training import env_dims, train_episodes, training_envs

NETS = ("actor", "critic", "actor_target", "critic_target", "actor_average")


def subnormal_share(t: torch.Tensor) -> float:
    return float(((t != 0) & (t.abs() < torch.finfo(t.dtype).tiny)).float().mean())


@contextlib.contextmanager
def subnormals(keep: bool):
    """The library's update (keep False), or the same with subnormals kept."""
    real = ddpg_module.denormals_flushed
    if keep:
        ddpg_module.denormals_flushed = contextlib.nullcontext  # type: ignore[assignment]
    try:
        yield
    finally:
        ddpg_module.denormals_flushed = real


def warm_up(cfgs: list, episodes: int, keep: bool) -> tuple[DDPG, float]:
    envs = training_envs(cfgs)
    agent = DDPG(*env_dims(envs), cfgs)
    t0 = time.perf_counter()
    with subnormals(keep):
        train_episodes(envs, agent, 1, episodes)
    return agent, time.perf_counter() - t0


def time_updates(agent: DDPG, updates: int, keep: bool) -> float:
    """ms per stacked update of a copy of `agent`."""
    agent = copy.deepcopy(agent)
    with subnormals(keep):
        t0 = time.perf_counter()
        for _ in range(updates):
            agent.learn()
        return (time.perf_counter() - t0) / updates * 1e3


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--preset", default="paper")
    p.add_argument("--seeds", type=int, default=10, help="K: agents in the stack")
    p.add_argument("--warm-episodes", type=int, default=100)
    p.add_argument("--updates", type=int, default=300)
    p.add_argument("--rounds", type=int, default=3)
    args = p.parse_args()
    torch.set_num_threads(1)
    print(f"machine: {platform.machine()}, {os.cpu_count()} cores; torch {torch.__version__}")
    cfgs = [build_config(args.preset, seed=s, variant="vcep", layout="default") for s in range(args.seeds)]
    print(f"{args.preset}, K = {args.seeds}, {args.warm_episodes} training episodes:")
    states = {}
    for keep, label in ((True, "subnormals kept"), (False, "flushed")):
        states[keep], wall = warm_up(cfgs, args.warm_episodes, keep)
        shares = [subnormal_share(getattr(states[keep].nets, n).m) for n in ("actor_opt", "critic_opt")]
        print(f"  {label:15s} {wall:6.1f} s; subnormal Adam m: actor {shares[0]:.0%}, critic {shares[1]:.0%}")
    same = all(torch.equal(getattr(states[True].nets, n).flat, getattr(states[False].nets, n).flat) for n in NETS)
    print(f"  the same networks bit for bit: {same}")
    kept, flushed = [], []
    for r in range(args.rounds):
        kept.append(time_updates(states[True], args.updates, keep=True))
        flushed.append(time_updates(states[False], args.updates, keep=False))
        print(f"  round {r + 1}: subnormals kept {kept[-1]:.3f} ms, flushed {flushed[-1]:.3f} ms per update")
    ratio = statistics.median(k / f for k, f in zip(kept, flushed, strict=True))
    print(f"  median: flushed is {ratio:.2f}x faster ({statistics.median(flushed) / args.seeds:.3f} ms per agent)")


if __name__ == "__main__":
    main()
