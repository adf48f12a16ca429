"""Training speed: our DDPG against Stable-Baselines3 DDPG with the same settings, on the same env,
in one run; and the cost of evaluation videos and MCAP.

    pip install -e ".[bench]"; python scripts/bench_train.py

Both learners: actor and critic 64-64, batch 64, one gradient step per env step, Gaussian noise,
gamma 0.9, capacity 2000 (fixed, the nature variant), `learning_starts` steps of warm-up, one torch
thread. Reported: env steps/s over the steps after warm-up, and the ratio.

The recording cost: `scripts/train.py`-style runs (vcep variant) with evaluations every
`--eval-every` episodes, once with mp4 + MCAP on and once with them off; the ratio of wall times.
"""

from __future__ import annotations

import argparse
import os
import platform
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from vcep_mj.config import Config
from vcep_mj.ddpg import DDPG
from vcep_mj.training import make_env, train_episode


def ours(steps: int, warmup: int) -> float:
    cfg = Config(variant="nature", seed=0, learning_starts=warmup, batch_size=64, hidden_sizes=(64, 64))
    env = make_env(cfg)
    agent = DDPG(6, 1, cfg)
    episode = 0
    t0 = None
    while agent.env_steps < warmup + steps:
        episode += 1
        if t0 is None and agent.env_steps >= warmup:
            t0, s0 = time.perf_counter(), agent.env_steps
        train_episode(env, agent, episode)
    if t0 is None:
        raise RuntimeError("warm-up longer than the run")
    return (agent.env_steps - s0) / (time.perf_counter() - t0)


def sb3(steps: int, warmup: int) -> float:
    from stable_baselines3 import DDPG as SB3DDPG
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.noise import NormalActionNoise

    class Clock(BaseCallback):
        def _on_step(self) -> bool:
            if self.num_timesteps == warmup:
                self.t0 = time.perf_counter()
            return True

    cfg = Config()
    env = make_env(cfg)
    model = SB3DDPG(
        "MlpPolicy",
        env,
        learning_rate=1e-3,
        buffer_size=2000,
        learning_starts=warmup,
        batch_size=64,
        tau=0.01,
        gamma=0.9,
        train_freq=1,
        gradient_steps=1,
        action_noise=NormalActionNoise(np.zeros(1), 0.3 * np.ones(1)),
        policy_kwargs={"net_arch": [64, 64]},
        seed=0,
        device="cpu",
        verbose=0,
    )
    clock = Clock()
    model.learn(total_timesteps=warmup + steps, callback=clock)
    return steps / (time.perf_counter() - clock.t0)


def recording_cost(episodes: int, eval_every: int) -> tuple[float, float]:
    from vcep_mj.run import Run

    times = []
    for video in (False, True):
        with tempfile.TemporaryDirectory() as tmp:
            cfg = Config(episodes=episodes, eval_every=eval_every, video=video, seed=0)
            t0 = time.perf_counter()
            run = Run.create(Path(tmp) / "r", cfg, log=lambda *_: None)
            if not video:
                # The MCAP is written either way; "off" means neither mp4 nor MCAP.
                run._evaluate = _eval_without_recording(run)
            run.train(progress=False)
            times.append(time.perf_counter() - t0)
    return times[0], times[1]


def _eval_without_recording(run):
    from vcep_mj.training import evaluate

    def _evaluate(episode, tb):
        out = {}
        for layout, env in run.eval_envs.items():
            s = evaluate(env, run.agent.policy(), run.cfg.eval_episodes, run.cfg.seed)
            run.folder.append_eval(episode, layout, s)
            out[layout] = s
        return out

    return _evaluate


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--steps", type=int, default=5000, help="timed env steps after warm-up")
    p.add_argument("--warmup", type=int, default=500)
    p.add_argument("--episodes", type=int, default=Config().episodes, help="episodes of the recording-cost runs")
    p.add_argument("--eval-every", type=int, default=Config().eval_every)
    p.add_argument("--rounds", type=int, default=3, help="alternating rounds of ours and SB3 (this VM is noisy)")
    p.add_argument("--skip-sb3", action="store_true")
    p.add_argument("--skip-recording", action="store_true")
    args = p.parse_args()
    torch.set_num_threads(1)
    print(f"machine: {platform.machine()}, {os.cpu_count()} cores; torch {torch.__version__}")
    ratios = []
    for r in range(1, args.rounds + 1):
        ours_sps = ours(args.steps, args.warmup)
        line = f"round {r}: vcep-mj DDPG {ours_sps:6.0f} env steps/s"
        if not args.skip_sb3:
            sb3_sps = sb3(args.steps, args.warmup)
            ratios.append(ours_sps / sb3_sps)
            line += f", SB3 DDPG {sb3_sps:6.0f} env steps/s, ratio {ratios[-1]:.2f} x"
        print(line, flush=True)
    if ratios:
        spread = f"min {min(ratios):.2f}, max {max(ratios):.2f}"
        print(f"ratio over {len(ratios)} rounds: median {np.median(ratios):.2f} x ({spread})")
    if args.skip_recording:
        return
    off, on = recording_cost(args.episodes, args.eval_every)
    print(
        f"{args.episodes} episodes, evaluation every {args.eval_every}: {off:.1f} s without recordings, "
        f"{on:.1f} s with mp4 + MCAP: {on / off:.3f} x"
    )


if __name__ == "__main__":
    main()
