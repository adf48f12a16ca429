"""Write the held-out suite's layout files and its picture.

    python scripts/make_heldout.py            # models/layouts/heldout/*.json, docs/heldout.png

The suite: `default` and the named `heldout_cluttered` and `heldout_mirror` (vcep_mj/layouts.py),
the hand-made layouts below (a pocketed goal, a long wall with a gap at one end, a start facing
away from the goal, dense clutter), and 20 layouts drawn from `HELDOUT_SPEC` with a seed stream of
their own (training draws from `SeedSequence([run seed, episode, 0])`; these from
`SeedSequence(HELDOUT_SEED)`), a wider distribution than training's: more and larger boxes, long
walls, the straight line mostly blocked, any start heading. Every layout must be solvable from its
start by the physics search of `vcep_mj.planner` with both env versions' sensors (a drawn layout
that is not is replaced by a later draw; `scripts/check_layouts.py` shows the check). Rerunning writes the same files.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

from vcep_mj.cli import ArgumentParser
from vcep_mj.fileio import atomic_write_json
from vcep_mj.layouts import HELDOUT_SEED, HELDOUT_SPEC, LAYOUTS_DIR, Box, Layout, check_layout, random_layout
from vcep_mj.planner import solvable

ARENA_HALF_M = 2.5
HELDOUT_DRAWN = 20
HAND_MADE = [
    Layout(  # the goal in a pocket open only at its top left: the straight line hits its walls
        (Box(1.1, 1.4, 0.1, 0.5), Box(1.8, 0.85, 0.7, 0.1), Box(-0.6, -0.4, 0.4, 0.3)),
        (-2.0, -2.0, math.radians(45)),
        (2.0, 1.6),
        "heldout_pocket",
    ),
    Layout(  # a wall across the arena with a 1 m gap at its east end
        (Box(-0.5, 0.3, 2.0, 0.1), Box(0.8, -1.3, 0.3, 0.3)),
        (-2.0, -2.0, math.radians(90)),
        (-2.0, 2.0),
        "heldout_long_wall",
    ),
    Layout(  # heldout_mirror's boxes, the robot starting with its back to the goal
        (
            Box(0.9, -0.9, 0.35, 0.25),
            Box(-0.1, 0.1, 0.5, 0.3),
            Box(-1.2, 1.1, 0.25, 0.45),
            Box(1.4, 0.9, 0.3, 0.4),
            Box(-1.0, -1.3, 0.45, 0.2),
        ),
        # 1.4 m from the corner it faces: room for a U-turn (from (2, -2), 0.7 m, there was none and
        # every episode crashed: scripts/check_layouts.py)
        (1.5, -1.5, math.radians(-45)),
        (-2.0, 2.0),
        "heldout_facing_away",
    ),
    Layout(  # dense clutter of small boxes
        tuple(
            Box(x, y, 0.15, 0.15)
            for x, y in [
                (-1.4, -0.6),
                (-0.6, -1.4),
                (-0.4, -0.2),
                (0.3, -0.9),
                (0.9, 0.1),
                (0.2, 0.8),
                (-1.1, 0.6),
                (1.3, -1.3),
                (-0.2, 1.6),
                (1.5, 1.0),
                (0.8, 1.7),
                (-1.7, 1.4),
            ]
        ),  # fmt: skip
        (-2.0, -2.0, math.radians(45)),
        (2.0, 2.0),
        "heldout_dense",
    ),
]


def drawn_layouts(count: int = HELDOUT_DRAWN, log=print) -> list[Layout]:
    """`HELDOUT_DRAWN` layouts of `HELDOUT_SPEC` from their own seed stream, `heldout_gNN` the NN-th
    draw; a draw the planner cannot solve from its start (with either env version's sensors) is
    replaced by the next draw after the first `HELDOUT_DRAWN` (so the other names keep their layouts).
    `count` < `HELDOUT_DRAWN`: only the first `count` of them."""
    rng = np.random.default_rng(np.random.SeedSequence(HELDOUT_SEED))
    draws = [random_layout(rng, ARENA_HALF_M, HELDOUT_SPEC) for _ in range(HELDOUT_DRAWN)]
    out = []
    for i, layout in enumerate(draws[:count]):
        while not solvable(layout):
            start = tuple(round(v, 2) for v in layout.start)
            log(f"g{i + 1:02d}: the planner cannot solve a draw (start {start}), redrawn")
            layout = random_layout(rng, ARENA_HALF_M, HELDOUT_SPEC)
        out.append(Layout(layout.boxes, layout.start, layout.goal, f"heldout_g{i + 1:02d}"))
    return out


def picture(layouts: list[Layout], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cols = 6
    rows = math.ceil(len(layouts) / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(2.2 * cols, 2.3 * rows))
    for ax, layout in zip(axes.flat, layouts, strict=False):
        ax.add_patch(plt.Rectangle((-2.5, -2.5), 5, 5, fill=False, lw=1.5, color="0.4"))
        for b in layout.boxes:
            ax.add_patch(plt.Rectangle((b.x - b.half_x, b.y - b.half_y), 2 * b.half_x, 2 * b.half_y, color="k"))
        (sx, sy, yaw), (gx, gy) = layout.start, layout.goal
        ax.add_patch(plt.Circle((gx, gy), 0.25, color="tab:red", alpha=0.8))
        ax.arrow(sx, sy, 0.45 * math.cos(yaw), 0.45 * math.sin(yaw), width=0.06, color="tab:blue")
        ax.set_xlim(-2.6, 2.6)
        ax.set_ylim(-2.6, 2.6)
        ax.set_aspect("equal")
        ax.set_xticks([])
        ax.set_yticks([])
        ax.set_title(layout.name.removeprefix("heldout_"), fontsize=8)
    for ax in list(axes.flat)[len(layouts) :]:
        ax.axis("off")
    fig.suptitle("The held-out suite (blue: start pose, red: goal)", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def main() -> int:
    p = ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--picture", type=Path, default=Path("docs/heldout.png"))
    args = p.parse_args()
    folder = LAYOUTS_DIR / "heldout"
    folder.mkdir(parents=True, exist_ok=True)
    layouts = HAND_MADE + drawn_layouts()
    for layout in layouts:
        check_layout(layout, ARENA_HALF_M, require_path=True)
        if layout in HAND_MADE and not solvable(layout):  # the drawn ones are solvable by construction
            raise SystemExit(f"{layout.name}: the planner cannot solve it from its start (scripts/check_layouts.py)")
        atomic_write_json(folder / f"{layout.name}.json", layout.to_dict())
    from vcep_mj.layouts import NAMED_LAYOUTS
    from vcep_mj.scene import SceneBuilder

    default = SceneBuilder().default_layout
    named = [NAMED_LAYOUTS[n] for n in ("heldout_cluttered", "heldout_mirror") if n in NAMED_LAYOUTS]
    picture([default, *named, *layouts], args.picture)
    print(f"wrote {len(layouts)} layouts to {folder} and {args.picture}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
