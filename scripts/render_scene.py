"""Render the README picture: the default scene from the top and from the chase camera.

python scripts/render_scene.py --out docs/scene.png
"""

from __future__ import annotations

import argparse
from pathlib import Path

import imageio.v2 as imageio
import numpy as np

from vcep_mj.baseline import ScriptedPolicy
from vcep_mj.env import PathPlanningEnv


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--out", type=Path, default=Path("docs/scene.png"))
    p.add_argument("--steps", type=int, default=45, help="steps of the scripted baseline before the picture")
    args = p.parse_args()
    env = PathPlanningEnv(render_mode="rgb_array", width=480, height=480)
    policy = ScriptedPolicy()
    obs, _ = env.reset(seed=0)
    for _ in range(args.steps):
        obs, *_ = env.step(policy(obs))
    top = env.render()
    env.camera = "follow"
    chase = env.render()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    imageio.imwrite(args.out, np.concatenate([top, chase], axis=1))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
