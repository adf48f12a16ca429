"""Env speed against its own raw physics, in one run.

    python scripts/bench_env.py [--steps 20000]

Prints env steps/s (PathPlanningEnv.step with a random action, resets included) beside raw
`mujoco.mj_step` calls for the same number of physics substeps on the same compiled model, their
ratio, and rendered frames/s at 320x240 and 640x480 (MUJOCO_GL, default egl).
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import argparse  # noqa: E402
import platform  # noqa: E402
import time  # noqa: E402

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from vcep_mj.env import PathPlanningEnv  # noqa: E402


def bench_env(steps: int) -> float:
    env = PathPlanningEnv(layout="default")
    env.reset(seed=0)
    actions = np.random.default_rng(0).uniform(-1, 1, size=(steps, 1)).astype(np.float32)
    t0 = time.perf_counter()
    for a in actions:
        _, _, terminated, truncated, _ = env.step(a)
        if terminated or truncated:
            env.reset()
    return steps / (time.perf_counter() - t0)


def bench_raw(steps: int) -> float:
    env = PathPlanningEnv(layout="default")
    env.reset(seed=0)
    m, d, n = env.model, env.data, env.frame_skip
    d.ctrl[:] = 12.5
    t0 = time.perf_counter()
    for _ in range(steps):
        mujoco.mj_step(m, d, nstep=n)
    return steps / (time.perf_counter() - t0)


def bench_render(width: int, height: int, frames: int) -> float:
    env = PathPlanningEnv(render_mode="rgb_array", width=width, height=height)
    env.reset(seed=0)
    env.render()  # context creation is not counted
    t0 = time.perf_counter()
    for _ in range(frames):
        env.step(np.zeros(1, np.float32))
        env.render()
    return frames / (time.perf_counter() - t0)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--steps", type=int, default=20000)
    p.add_argument("--frames", type=int, default=200)
    p.add_argument("--repeats", type=int, default=3)
    args = p.parse_args()
    print(
        f"machine: {platform.machine()}, {os.cpu_count()} cores, {platform.processor() or 'cpu'}; "
        f"mujoco {mujoco.__version__}; MUJOCO_GL={os.environ['MUJOCO_GL']}"
    )
    env_sps = max(bench_env(args.steps) for _ in range(args.repeats))
    raw_sps = max(bench_raw(args.steps) for _ in range(args.repeats))
    print(f"env steps/s:              {env_sps:10.0f}   (10 physics steps each)")
    print(f"raw mj_step x10 per s:    {raw_sps:10.0f}")
    print(f"env cost / raw physics:   {raw_sps / env_sps:10.2f} x")
    for w, h in ((320, 240), (640, 480)):
        fps = max(bench_render(w, h, args.frames) for _ in range(args.repeats))
        print(f"rendered frames/s {w}x{h}: {fps:8.0f}   (step + render)")


if __name__ == "__main__":
    main()
