"""Is every layout of the held-out suite solvable by this robot? A search over the env's own physics
(`vcep_mj.planner`) from each layout's start and from jittered starts like the evaluation's.

    python scripts/check_layouts.py                      # the suite, both sensor sets, 10 jittered starts
    python scripts/check_layouts.py --layouts default my_layout.json --starts 0
    python scripts/check_layouts.py --write docs/HELDOUT.md
    python scripts/check_layouts.py --random 40          # and 40 draws of the `tuned` training world
    python scripts/check_layouts.py --paths 400          # path lengths only: the suite against 400 draws
    python scripts/check_layouts.py --paths 400 --random-min-start-goal-m 4   # ...of another training world

A layout the search cannot solve from its start caps every policy's success there at 0, and a
share of jittered starts it cannot solve caps it at that share: a benchmark should not ask for it.
The sensors matter because any ray closer than `d_min` is a collision: the paper's three rays
(+-45 degrees) and PathPlanning-v1's nine (+-90 degrees, side rays too) are checked apart.

`--paths N` skips the search and compares how far each held-out layout makes the robot go with N
draws of the training world: the grid's shortest collision-free path (`layouts.shortest_path_length`)
and the detour ratio, that path over the straight start-goal distance. The training world is the
`tuned` preset's; the `--random-*` flags (the `Config` fields of the random world) change it.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

from vcep_mj.cli import ArgumentParser, UsageError, add_config_flags, config_from_args, given_flags
from vcep_mj.config import Config, build_config
from vcep_mj.env import PathPlanningEnv
from vcep_mj.fileio import atomic_write_text
from vcep_mj.layouts import HELDOUT_SUITE, layout_label, random_layout, resolve_layout_name, shortest_path_length
from vcep_mj.planner import SENSOR_SETS, plan_layout


def check(layout: str, sensors: dict, starts: int) -> dict:
    """Nominal start: found and plan length; jittered starts (the evaluation's start noise, reset
    seeds 0 .. starts-1): the share solvable."""
    nominal = plan_layout(layout, **sensors)
    cfg = Config()
    noise = {"start_noise_m": cfg.start_noise_m, "start_noise_yaw_deg": cfg.start_noise_yaw_deg}
    solved = [plan_layout(layout, seed=s, **sensors, **noise).found for s in range(starts)]
    return {
        "found": nominal.found,
        "steps": nominal.steps,
        "exhausted": nominal.exhausted,
        "jittered": sum(solved) / starts if starts else float("nan"),
    }


def training_world(n: int, cfg: Config | None = None) -> list:
    """n draws of the training world of `cfg` (default: the `tuned` preset), as an env draws them
    (seed stream 0 here)."""
    rng, spec = np.random.default_rng(0), (cfg or build_config("tuned")).random_spec()
    turn = PathPlanningEnv().turn_radius_m
    return [random_layout(rng, 2.5, spec, turn_radius_m=turn) for _ in range(n)]


def _path(layout) -> tuple[float, float]:
    """(shortest path m, detour ratio) of a layout from its nominal start."""
    length = shortest_path_length(layout, 2.5)
    return length, length / math.dist(layout.start[:2], layout.goal)


def paths(layouts: list[str], draws: int, cfg: Config) -> int:
    """How long the held-out paths are beside the training world's (`--paths`)."""
    world = np.array([_path(layout) for layout in training_world(draws, cfg)])
    world = world[np.isfinite(world[:, 0])]
    print("| layout | shortest path (m) | detour ratio | longer than this share of the training world's paths |")
    print("|---|---|---|---|")
    for name in layouts:
        env = PathPlanningEnv(layout=name)
        length, ratio = _path(env.layout)
        print(f"| {layout_label(name)} | {length:.2f} | {ratio:.2f} | {np.mean(world[:, 0] < length):.2f} |")
    q = np.percentile(world, [50, 90, 100], axis=0)
    print(
        f"Training world (`random`, {len(world)} draws with a path): shortest path median {q[0, 0]:.2f} m, "
        f"90th percentile {q[1, 0]:.2f} m, longest {q[2, 0]:.2f} m; detour ratio median {q[0, 1]:.2f}, 90th "
        f"percentile {q[1, 1]:.2f}; {np.mean(world[:, 1] > 1.5):.1%} of draws above 1.5."
    )
    return 0


def main() -> int:
    p = ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--layouts", nargs="+", default=list(HELDOUT_SUITE), help="names or layout files")
    p.add_argument("--sensors", nargs="+", choices=list(SENSOR_SETS), default=list(SENSOR_SETS))
    p.add_argument("--starts", type=int, default=10, help="jittered starts per layout (0: only the nominal)")
    p.add_argument("--write", type=Path, default=None, help="also write the table to this Markdown file")
    p.add_argument(
        "--random", type=int, default=0, help="also this many draws of the `tuned` preset's training world (v1 sensors)"
    )
    p.add_argument(
        "--paths", type=int, default=0, help="only path lengths: the layouts against this many training-world draws"
    )
    world_fields = tuple(f.name for f in dataclasses.fields(Config) if not f.name.startswith("random_"))
    add_config_flags(p, skip=world_fields)
    args = p.parse_args()
    try:
        world = config_from_args(args, build_config("tuned"))
    except UsageError as err:
        p.error(str(err))
    if given_flags(args):
        print(f"Training world: `tuned` with {', '.join(f'{k}={getattr(world, k)}' for k in given_flags(args))}")
    if args.paths:
        return paths(args.layouts, args.paths, world)
    if args.starts < 0:
        p.error(f"--starts must be >= 0, got {args.starts}")
    for name in args.layouts:
        try:
            resolve_layout_name(name)
        except ValueError as err:
            p.error(f"--layouts: {err}")
    t0 = time.perf_counter()
    header = "| layout | " + " | ".join(
        f"{s}: solvable from start (plan steps) | {s}: jittered starts solvable" for s in args.sensors
    )
    lines = [header + " |", "|---|" + "---|---|" * len(args.sensors)]
    unsolvable = []
    for name in args.layouts:
        cells = []
        for s in args.sensors:
            r = check(name, SENSOR_SETS[s], args.starts)
            why = "exhausted" if r["exhausted"] else "gave up"
            found = f"yes ({r['steps']})" if r["found"] else f"**no** ({why})"
            cells += [found, f"{r['jittered']:.1f}" if args.starts else "-"]
            if not r["found"]:
                unsolvable.append(f"{layout_label(name)} ({s})")
        lines.append(f"| {layout_label(name)} | " + " | ".join(cells) + " |")
        print(lines[-1], flush=True)
    summary = f"Unsolvable from their start: {', '.join(unsolvable) if unsolvable else 'none'}."
    if args.random:
        draws = training_world(args.random, world)
        solved = sum(plan_layout(layout, **SENSOR_SETS["v1"]).found for layout in draws)
        which = "`tuned`" if not given_flags(args) else "`tuned` with the `--random-*` flags above"
        summary += f" Training world ({which}, `random`): {solved} of {args.random} draws solvable from their start."
    minutes = (time.perf_counter() - t0) / 60
    print(summary)
    if args.write:
        command = ("python scripts/check_layouts.py " + " ".join(sys.argv[1:])).strip()
        text = [
            "# Is every held-out layout solvable?",
            "",
            f"Generated by `{command}` on {platform.machine()}, {os.cpu_count()} cores ({minutes:.1f} min). A "
            "search over the env's own physics (`vcep_mj/planner.py`: steering commands held for 3 control "
            "steps, weighted A* on a path-length heuristic, within the 300-step time limit) from each layout's "
            f"start, and from {args.starts} jittered starts with the evaluation's start noise (reset seeds 0 .. "
            f"{max(args.starts - 1, 0)}). `exhausted`: no sequence of these commands reaches the goal. The "
            "search knows the map and the physics: it bounds what a policy can do, it is not one.",
            "",
            *lines,
            "",
            summary,
            "",
        ]
        atomic_write_text(args.write, "\n".join(text))
    return 0


if __name__ == "__main__":
    sys.exit(main())
