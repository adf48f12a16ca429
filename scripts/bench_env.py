"""Env speed against its own raw physics, in one run.

    python scripts/bench_env.py [--steps 20000] [--vector-sizes 1 10 30]

Prints env steps/s (PathPlanningEnv.step with a random action, resets included) beside the raw
physics of the same run: the time spent in the env's own `mujoco.mj_step` calls (10 substeps each,
same model, same states), timed by wrapping `mj_step`. Their ratio is the env's overhead. Then the
vector env (`gymnasium.make_vec`) at each K: its env steps/s (summed over the K envs) beside K
single envs made by `gymnasium.make` stepped in a Python loop, and beside its own raw physics
(timed the same way). Also a free-running `mj_step` loop on the same model for reference, and
rendered frames/s at 320x240 and 640x480 (MUJOCO_GL, default egl). And the physics step itself:
`_mj.step_sensing_last` (the env's: sensors in the last of the 10 substeps only) against plain
`mj_step(nstep=10)`, the paper's 3 rays and PathPlanning-v1's 9, on the same driven states.
"""

from __future__ import annotations

import argparse
import os
import platform
import time

import numpy as np

from vcep_mj._mj import mujoco, step_sensing_last
from vcep_mj.env import PathPlanningEnv


def _physics_timer():
    """([seconds], a stand-in for mujoco.mj_step that adds its time there): set it as the module's
    `mujoco.mj_step` for a run, and put `mujoco.mj_step` back after."""
    physics = [0.0]
    real_step = mujoco.mj_step

    def timed_step(m, d, nstep=1):
        t = time.perf_counter()
        real_step(m, d, nstep=nstep)
        physics[0] += time.perf_counter() - t

    return physics, timed_step


def bench_env(steps: int) -> tuple[float, float]:
    """(env steps/s, physics-only steps/s) of one run; physics = time inside the env's mj_step calls."""
    import vcep_mj.env as env_module

    env = PathPlanningEnv(layout="default")
    env.reset(seed=0)
    actions = np.random.default_rng(0).uniform(-1, 1, size=(steps, 1)).astype(np.float32)
    physics, timed_step = _physics_timer()

    t0 = time.perf_counter()
    for a in actions:
        _, _, terminated, truncated, _ = env.step(a)
        if terminated or truncated:
            env.reset()
    plain = steps / (time.perf_counter() - t0)
    # The same steps again, timing only the physics (the wrapper's own cost lands in "env").
    env.reset(seed=0)
    real_step, env_module.mujoco.mj_step = mujoco.mj_step, timed_step
    try:
        for a in actions:
            _, _, terminated, truncated, _ = env.step(a)
            if terminated or truncated:
                env.reset()
    finally:
        env_module.mujoco.mj_step = real_step
    return plain, steps / physics[0]


def bench_vector(k: int, steps: int) -> tuple[float, float, float]:
    """(vector env, K single envs in a loop, the vector env's physics alone): env steps/s over all
    K envs, `steps` env steps in all (resets included; NEXT_STEP autoreset for the vector env)."""
    import gymnasium as gym

    import vcep_mj
    import vcep_mj.vector_env as vector_module

    rounds = max(1, steps // k)
    actions = np.random.default_rng(0).uniform(-1, 1, size=(rounds, k, 1)).astype(np.float32)
    vec = gym.make_vec(vcep_mj.ENV_ID, num_envs=k)
    singles = [gym.make(vcep_mj.ENV_ID) for _ in range(k)]

    def run_vector() -> float:
        vec.reset(seed=0)
        t0 = time.perf_counter()
        for a in actions:
            vec.step(a)
        return time.perf_counter() - t0

    vector_s = run_vector()
    for i, env in enumerate(singles):
        env.reset(seed=i)
    t0 = time.perf_counter()
    for a in actions:
        for i, env in enumerate(singles):
            _, _, terminated, truncated, _ = env.step(a[i])
            if terminated or truncated:
                env.reset()
    singles_s = time.perf_counter() - t0
    physics, timed_step = _physics_timer()

    real_step, vector_module.mujoco.mj_step = mujoco.mj_step, timed_step
    try:
        run_vector()
    finally:
        vector_module.mujoco.mj_step = real_step
    n = rounds * k
    return n / vector_s, n / singles_s, n / physics[0]


def bench_raw(steps: int) -> float:
    env = PathPlanningEnv(layout="default")
    env.reset(seed=0)
    m, d, n = env.model, env.data, env.frame_skip
    d.ctrl[:] = 12.5
    t0 = time.perf_counter()
    for _ in range(steps):
        mujoco.mj_step(m, d, nstep=n)
    return steps / (time.perf_counter() - t0)


def bench_sensing(n_rays: int, spread_deg: float, steps: int) -> tuple[float, float]:
    """(plain mj_step x10, step_sensing_last) in microseconds per env step, over the same `steps`
    states of a drive with random wheel speeds (each timed from a copy of the same start)."""
    env = PathPlanningEnv(layout="default", n_rays=n_rays, ray_angle_deg=spread_deg)
    env.reset(seed=0)
    m = env.model
    ctrl = np.random.default_rng(0).uniform(4, 16, size=(steps, m.nu))
    times = []
    for step in (lambda d: mujoco.mj_step(m, d, nstep=10), lambda d: step_sensing_last(m, d, 10)):
        d = mujoco.MjData(m)
        mujoco.mj_copyData(d, m, env.data)
        t0 = time.perf_counter()
        for c in ctrl:
            d.ctrl[:] = c
            step(d)
        times.append((time.perf_counter() - t0) / steps * 1e6)
    return times[0], times[1]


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
    p.add_argument("--vector-sizes", type=int, nargs="+", default=[1, 10, 30])
    args = p.parse_args()
    print(
        f"machine: {platform.machine()}, {os.cpu_count()} cores, {platform.processor() or 'cpu'}; "
        f"mujoco {mujoco.__version__}; MUJOCO_GL={os.environ['MUJOCO_GL']}"
    )
    runs = [bench_env(args.steps) for _ in range(args.repeats)]
    env_sps, phys_sps = max(r[0] for r in runs), max(r[1] for r in runs)
    free_sps = max(bench_raw(args.steps) for _ in range(args.repeats))
    print(f"env steps/s:                       {env_sps:8.0f}   (10 physics steps each, resets included)")
    print(f"its physics alone (mj_step x10)/s: {phys_sps:8.0f}")
    print(f"env cost / its raw physics:        {phys_sps / env_sps:8.2f} x")
    print(f"free-running mj_step x10 per s:    {free_sps:8.0f}   (reference: robot pushing into a wall)")
    print("physics step, us per env step (best of the repeats): mj_step(nstep=10) vs sensors in the last substep only")
    for rays, spread in ((3, 45.0), (9, 90.0)):
        runs_s = [bench_sensing(rays, spread, args.steps // 4) for _ in range(args.repeats)]
        plain, last = min(r[0] for r in runs_s), min(r[1] for r in runs_s)
        print(f"  {rays} rays: {plain:6.1f} vs {last:6.1f}   ({plain / last:.2f}x faster)")
    print("vector env (make_vec), env steps/s summed over K envs; best of the repeats:")
    print("    K   vector   K singles   its physics   vector/singles   vector cost / its physics")
    for k in args.vector_sizes:
        runs_k = [bench_vector(k, args.steps) for _ in range(args.repeats)]
        vec_sps, single_sps, vphys_sps = (max(r[i] for r in runs_k) for i in range(3))
        print(
            f"  {k:3d} {vec_sps:8.0f} {single_sps:11.0f} {vphys_sps:13.0f} {vec_sps / single_sps:16.2f} x"
            f" {vphys_sps / vec_sps:21.2f} x"
        )
    for w, h in ((320, 240), (640, 480)):
        fps = max(bench_render(w, h, args.frames) for _ in range(args.repeats))
        print(f"rendered frames/s {w}x{h}: {fps:8.0f}   (step + render)")


if __name__ == "__main__":
    main()
