"""The hyperparameter sweeps behind the `tuned` preset: one factor at a time around a base, seeds in
lockstep, on the training layout only (held-out layouts are never used to choose).

    python scripts/sweep.py                        # the tuning sweep, into studies/sweep_tuning
    python scripts/sweep.py --sweep stability      # stabilisers around `tuned` (3 rays), into studies/sweep_stability
    python scripts/sweep.py --sweep generalise     # the learner on `random`, into studies/sweep_generalise_tuning
    python scripts/sweep.py --sweep averaging      # a Polyak-averaged policy (5 seeds), into studies/sweep_averaging
    python scripts/sweep.py --sweep generalise5    # reward and memory on `random` (5 seeds), studies/sweep_generalise5
    python scripts/sweep.py --sweep world          # the random world itself (5 seeds), into studies/sweep_world
    python scripts/sweep.py --sweep guidance       # the known map's path bearing (5 seeds), studies/sweep_guidance
    python scripts/sweep.py --sweep learner        # capacity, width of the preset (5 seeds), studies/sweep_learner
    python scripts/sweep.py --sweep clearance      # a path kept clear of the boxes (5 seeds), studies/sweep_clearance
    python scripts/sweep.py --sweep clearance_suite  # the same, with a validation world like the suite's, 5 seeds
    python scripts/sweep.py --sweep clearance_replicate  # clearance_suite on seeds 5 to 9
    python scripts/sweep.py --seeds 2 --episodes 200 --out studies/sweep_small

`tuning` (around the paper's learner with gamma 0.99 and a 100k buffer, 400 episodes, 10 evaluation
episodes) chose the `tuned` preset; `stability` (around `tuned`, 1000 episodes, 20 evaluation episodes:
the stable-learning goal's measure) tries the stabilisers. Each configuration trains on `default` and is
evaluated (deterministic) every 50 episodes; the table gives the final success (mean of the last 3
evaluations), the area under the success curve, when a seed first reached 0.95 and whether it then
stayed >= 0.80. `generalise` (around `tuned`, 2000 episodes on `random`, validated every 250
episodes on 20 fresh `random` layouts) asks what the random world needs. Finished configurations
are kept in `<out>/jobs/`: a stopped sweep is resumed by running it again. docs/TUNING.md gets a
section per sweep whose jobs exist.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

from vcep_mj.cli import ArgumentParser
from vcep_mj.layouts import HELDOUT_SPEC
from vcep_mj.study.sweep import (
    TUNED_3_RAYS,
    SweepJob,
    finished_jobs,
    run_sweep,
    seed_scores,
    summarise,
    write_table,
)

# tuning: the paper's learner with a long horizon and a replay buffer that keeps everything
# (DESIGN.md section 7: the learner works there); each row changes one thing.
TUNING_BASE = {"variant": "nature", "gamma": 0.99, "buffer_c0": 100_000}
TUNING = {
    "base": {},
    "paper": {"gamma": 0.9, "buffer_c0": 2000},
    "gamma0.9": {"gamma": 0.9},
    "gamma0.95": {"gamma": 0.95},
    "c0_2k": {"buffer_c0": 2000},
    "c0_20k": {"buffer_c0": 20_000},
    "lr3e-4": {"actor_lr": 3e-4, "critic_lr": 3e-4},
    "tau0.005": {"tau": 0.005},
    "batch256": {"batch_size": 256},
    "noise0.1": {"noise_std": 0.1},
    "hidden256": {"hidden_sizes": [256, 256]},
}
# stability: the stabilisers that keep the algorithm DDPG (and what the policy sees), around the
# tuned preset as it was when this sweep ran (written out: the preset has since taken v1's sensors
# from this sweep, and its jobs must keep their definitions).
STABILITY_BASE = TUNED_3_RAYS
STABILITY = {
    "tuned": {},
    "smooth": {"target_noise": 0.2},
    "delay2": {"policy_delay": 2},
    "smooth_delay2": {"target_noise": 0.2, "policy_delay": 2},
    "actor_lr1e-4": {"actor_lr": 1e-4},
    "clip1": {"max_grad_norm": 1.0},
    "noise_floor0.1": {"noise_min_std": 0.1},
    # What the policy sees (PathPlanning-v1's sensors): side rays see the box corners it clips.
    "rays9_prev": {"n_rays": 9, "ray_angle_deg": 90.0, "previous_action": True},
    "rays9_prev_smooth": {"n_rays": 9, "ray_angle_deg": 90.0, "previous_action": True, "target_noise": 0.2},
}
# generalise: the learner around the `tuned` preset as it is now (v1's sensors, written out), trained
# on `random` for the generalisation goal's 2000 episodes and validated on `random` (fresh layouts of
# the training distribution from the evaluation seed stream): the held-out suite is never used here.
GENERALISE_BASE = {**TUNED_3_RAYS, "n_rays": 9, "ray_angle_deg": 90.0, "previous_action": True}
GENERALISE = {
    "tuned": {},
    "noise_floor0.15": {"noise_min_std": 0.15},  # keeps exploring a world that keeps changing
    "updates2": {"gradient_steps": 2},  # the random world is learned to only 0.56-0.74 in 2000 episodes
    "c0_100k": {"buffer_c0": 100_000},  # the last ~500 episodes' layouts instead of ~100
    "hidden128": {"hidden_sizes": [128, 128]},
    "gamma0.995": {"gamma": 0.995},  # detours around a long wall last longer than 100 steps
}


# averaging: the tuned preset as it was when this sweep ran (written out: the preset has since taken
# the averaged policy from it), with and without a Polyak-averaged actor acting in the evaluations;
# on `default` with the stable-learning goal's measure (5 seeds).
AVERAGING_BASE = {**GENERALISE_BASE, "buffer_c0": 100_000, "random_turn_room": True}
AVERAGING = {
    "tuned": {},
    "average0.001": {"policy_average_tau": 0.001},  # ~1000 updates, 5 to 10 episodes
    # Slower averages (session 6; rule written before they ran: the one that holds the most seeds
    # without a lower AUC than average0.001 replaces it, a tie keeps 0.001).
    "average3e-4": {"policy_average_tau": 3e-4},  # ~3300 updates, 15 to 30 episodes
    "average1e-4": {"policy_average_tau": 1e-4},  # ~10000 updates, 50 to 100 episodes
}

# generalise5: the `tuned` preset as it is now (written out), on `random` with the generalisation
# goal's 2000 episodes and 5 seeds, validated on fresh `random` layouts: what the progress reward
# measures, and a short memory of what the policy saw.
GENERALISE5_BASE = {**AVERAGING_BASE, "policy_average_tau": 0.001}
GENERALISE5 = {
    "tuned": {},
    # The progress reward as path length around the boxes: a detour toward a wall's gap pays
    # instead of costing (the held-out long wall and pocket need one; docs/LEARNING.md).
    "geodesic": {"progress_metric": "geodesic"},
    # The last 2 or 4 observations (0.2 s, 0.4 s): a wall just passed is still in view.
    "history2": {"history": 2},
    "history4": {"history": 4},
}

# world (session 8): what the random training world asks of the `tuned` preset as it is now (written
# out), 5 seeds x 2000 episodes. docs/FAILURES.md: the held-out layouts the policies fail on have
# longer paths than nearly any training draw (a wall across the way, start and goal far apart).
# Rows train on different worlds, so all are validated on the same two worlds (fresh draws from the
# evaluation seed stream, never the held-out suite): the tuned world, and a wide one with both changes.
WORLD_BASE = {**GENERALISE5_BASE}
TUNED_WORLD = {
    "random_boxes": [3, 6],
    "random_box_half_m": [0.15, 0.5],
    "random_walls": [0, 2],
    "random_wall_length_m": [1.0, 3.0],
    "random_blocked_share": 0.5,
    "random_heading": True,
    "random_turn_room": True,
    "random_min_start_goal_m": 3.0,
    "random_blocked_by_wall_share": 0.0,
}
FAR = {"random_min_start_goal_m": 4.0}  # straight lines of 4 to 6.2 m: paths like the suite's longest
WALL_ACROSS = {"random_blocked_by_wall_share": 0.5, "random_wall_length_m": [1.5, 4.0]}  # a long wall in the way
WORLD_VALIDATION = {"val_tuned": TUNED_WORLD, "val_wide": {**TUNED_WORLD, **FAR, **WALL_ACROSS}}
WORLD = {
    "tuned": {},
    "far4": FAR,
    "wall_across": WALL_ACROSS,
    "far4_wall_across": {**FAR, **WALL_ACROSS},
    # Added after the four rows above had run (same rule, written before these ran): the progress
    # reward measured along the shortest path, so that the detour around a wall pays instead of
    # costing, alone and with the walls across the line that ask for such detours.
    "geodesic": {"progress_metric": "geodesic"},
    "geodesic_wall_across": {"progress_metric": "geodesic", **WALL_ACROSS},
    # Added after those (same rule, written before these ran): a slower average of the actor acting
    # in the evaluations (training is the `tuned` row's, step for step: only what acts differs). On
    # `default` 1e-4 held 5 of 5 seeds at an AUC of 0.979 against 0.001's 0.985 (sweep `averaging`).
    "average3e-4": {"policy_average_tau": 3e-4},
    "average1e-4": {"policy_average_tau": 1e-4},
}

# guidance (session 9): every reactive row above plateaus at ~0.89 validation, and the held-out layouts
# it fails need the robot to leave the goal's direction for metres (a wall that meets the arena's side,
# docs/FAILURES.md), which a memoryless policy cannot keep up. Here the policy is told the bearing of
# the known map's shortest path (`path_guidance`, PathPlanning-v2: the global plan a local controller
# gets), alone and with the progress reward measured along that path. Rule (written before it ran):
# `world`'s, on the same two validation worlds: a row joins the preset if its final validation success
# beats `tuned`'s (rerun here, same code) by at least 0.05 without a lower AUC; of several, the highest final.
GUIDANCE = {
    "tuned": {},
    "guided": {"path_guidance": True},
    "guided_geodesic": {"path_guidance": True, "progress_metric": "geodesic"},
}

# learner (session 11): the `tuned` preset as it is now (written out) misses the generalisation goal by a
# little (suite 0.88-0.92 per seed, 3 of 5 seeds >= 0.90; docs/LEARNING.md), and two of its settings
# were last chosen before the policy was told the path bearing: the replay capacity (100k, sweep
# `generalise`, session 4) and the network width (64-64, sweep `tuning`, on `default`). The smaller
# capacities are here because the `generalise` study (held-out suite, a measurement) scored its
# small-buffer variants (2k to 6k transitions) at 0.93-0.99: that suggested the rows, it decides
# nothing; the rule below, on the validation worlds only, does. Rule (written before it ran): `world`'s
# validation worlds, `tuned` rerun beside on the same code; a row joins the preset if its final
# validation success beats `tuned`'s by at least 0.03 (the validation is at 0.94: 0.05 would ask for
# 0.99) without a lower AUC; of several, the highest final.
LEARNER_BASE = {**WORLD_BASE, **GUIDANCE["guided_geodesic"]}  # what `guidance` chose: the preset now
LEARNER = {
    "tuned": {},
    "c0_4k": {"buffer_c0": 4000},  # the last ~7 episodes (about 600 steps each on `random`)
    "c0_16k": {"buffer_c0": 16_000},  # the last ~27 episodes
    "hidden128": {"hidden_sizes": [128, 128]},  # a 15-number observation, a world of many layouts
}

# clearance (session 12): the preset's failures on the held-out suite are crashes beside box corners
# (docs/LEARNING.md, `g18`, `g16`, `mirror`, `g05`), and the path bearing the policy follows was the
# plain shortest path of the grid with the boxes grown by 0.1 m: a robot centre 0.1 m from a box,
# where its side rays read below d_min (a collision). Traced along its bearing from the start, that
# path passes 0.08 m from a box on `g18` and `g16`, 0.13 on `mirror`; with a soft clearance of 0.3 m
# (`path_clearance_m`, a metre of path costing up to twice as much near boxes and walls) 0.28 to 0.29
# m. These rows tell the policy (and pay its progress along) that path. The layouts were looked at to
# choose the rows; the rule decides on the validation worlds only. Rule (written before it ran):
# `learner`'s, on the same validation worlds: a row joins the preset if its final validation success
# beats `tuned`'s by at least 0.03 without a lower AUC; of several, the highest final. `tuned`'s job is
# the `learner` sweep's (copied, same definition): with `path_clearance_m` 0 this code trains it bit
# for bit as before (checked on its 5 seeds' first 60 episodes).
CLEARANCE = {
    "tuned": {},
    "clear03": {"path_clearance_m": 0.3},
    "clear05": {"path_clearance_m": 0.5},
}

# clearance_suite (session 12, after `clearance`): both clearance rows came out better than `tuned` in
# final validation (+0.020, +0.015) and AUC (+0.026, +0.021), short of the rule's +0.03, with the
# validation at 0.95-0.96 on the one world and 0.92-0.95 on the other: near their ceiling, these two
# worlds can hardly tell rows apart any more. So a third validation world is added, drawn like the
# held-out suite's generated layouts (`layouts.HELDOUT_SPEC`: more and larger boxes, one or two
# long walls, the line blocked in 80%), with turn room, from the evaluation seed stream: fresh layouts
# of the suite's distribution, never the suite's own (those come from `layouts.HELDOUT_SEED`).
# `tuned` and the better clearance row (0.3 m, by final and AUC) train again, step for step as in
# `clearance` (evaluations do not touch training), validated on all three worlds. Rule (written before
# it ran): `clear03` joins the preset if its final validation success, the mean of the three worlds,
# beats `tuned`'s by at least 0.03 without a lower AUC.
SUITE_LIKE_WORLD = {
    **TUNED_WORLD,
    "random_boxes": list(HELDOUT_SPEC.boxes),
    "random_box_half_m": list(HELDOUT_SPEC.box_half_m),
    "random_walls": list(HELDOUT_SPEC.walls),
    "random_wall_length_m": list(HELDOUT_SPEC.wall_length_m),
    "random_blocked_share": HELDOUT_SPEC.blocked_share,
    "random_heading": HELDOUT_SPEC.random_heading,
    "random_min_start_goal_m": HELDOUT_SPEC.min_start_goal_m,
    "random_blocked_by_wall_share": HELDOUT_SPEC.blocked_by_wall_share,
}
SUITE_VALIDATION = {**WORLD_VALIDATION, "val_suite_like": SUITE_LIKE_WORLD}
CLEARANCE_SUITE = {"tuned": {}, "clear03": CLEARANCE["clear03"]}

# clearance_replicate (written in session 12, before it ran): `clearance_suite` again on
# five fresh seeds (5 to 9, never trained before), to see whether its +0.022 holds on new data
# rather than asking one more time for a margin it fell short of. Rule (written before it ran):
# `clear03` joins the preset if, on seeds 5-9, its final validation success (the mean of the three
# worlds) beats `tuned`'s by at least 0.015 (about 2/3 of the effect seeds 0-4 measured, which
# on new seeds is the replication's question) without a lower AUC.


# saturation (session 14, docs/FAILURES.md): at the studies' capacity (C0 2000) one seed in five to
# ten never learns `default`, and its actor sits at tanh(z) = -1 in float32 from episode 50 on, where
# the Q term passes no gradient; a penalty lambda mean z^2 on the pre-tanh output
# (`actor_pre_tanh_penalty`) has a gradient that does not pass the tanh. Seed 4 alone, 150 episodes:
# frozen without it, learned by episode 50 with lambda 0.01 and with 0.001. This asks it on 10 seeds,
# at 2,000 and at the preset's own 100,000, on the training layout only. Rule (written before it ran):
# a penalty joins the `tuned` preset if at C0 2000 it leaves fewer seeds at final success 0 than
# `c2000`, and at 100k its final success and AUC are each at most 0.02 below `c100k`'s; of the two
# penalties, the one that loses fewer seeds at 2000, a tie to the higher AUC at 2000. (0.01 is the one
# row at 100k, so if only 0.001 passes at 2000 it joins only after its own 100k row has run.)
SATURATION_BASE = {**LEARNER_BASE, **CLEARANCE["clear03"], "buffer_c0": 2000, "capacity_gamma": 0.9}
SATURATION = {
    "c2000": {},
    "c2000_pretanh0.001": {"actor_pre_tanh_penalty": 0.001},
    "c2000_pretanh0.01": {"actor_pre_tanh_penalty": 0.01},
    "c100k": {"buffer_c0": 100_000},
    "c100k_pretanh0.01": {"buffer_c0": 100_000, "actor_pre_tanh_penalty": 0.01},
    # Added while the rows above ran (after c2000_pretanh0.001 had finished, 10 of 10 seeds learned),
    # as the rule's note says: 0.001's own 100k row.
    "c100k_pretanh0.001": {"buffer_c0": 100_000, "actor_pre_tanh_penalty": 0.001},
}

# saturation_world (session 15): the penalty joined the preset on `default` alone (sweep `saturation`),
# and the preset's main use is the random world, where it was never checked. Here the preset as it is
# (`pretanh0.001`) beside the same preset without the penalty (`no_penalty`, trained again on this code:
# its definition is `clearance_suite`'s `clear03`, so the two runs' curves should agree bit for bit) and
# with 0.01, on `clearance_suite`'s three validation worlds, seeds 0-4, 2000 episodes. Rule (written
# before it ran): the preset keeps 0.001 if its final validation success (the mean of the three worlds)
# and its AUC are each at most 0.02 below `no_penalty`'s (the tolerance of `saturation`'s rule at 100k);
# if 0.001 falls short and 0.01 passes, 0.01 replaces it; if neither passes, the penalty leaves the preset.
SATURATION_WORLD = {
    "no_penalty": {},
    "pretanh0.001": {"actor_pre_tanh_penalty": 0.001},
    "pretanh0.01": {"actor_pre_tanh_penalty": 0.01},
    # Added while the rows above ran, before any had finished: the `generalise` study (held-out suite, a
    # measurement) rerun with the penalty scored its C0 2000 variants lower at 1000 and 2000 episodes
    # than session 13's run without it (0.82-0.98 against 0.99-1.00). That suggested these rows; the
    # rule decides on the validation worlds only. At the studies' capacity on the random world: a second
    # condition (written before these ran): the preset keeps a penalty only if here, too, its final
    # validation success and AUC are each at most 0.02 below `c2000_no_penalty`'s.
    "c2000_no_penalty": {"buffer_c0": 2000, "capacity_gamma": 0.9},
    "c2000_pretanh0.001": {"buffer_c0": 2000, "capacity_gamma": 0.9, "actor_pre_tanh_penalty": 0.001},
}


@dataclasses.dataclass(frozen=True)
class Sweep:
    """One sweep: `rows` (overrides) around `base`, trained on `layout`, evaluated on `eval_layout`."""

    base: dict
    rows: dict
    episodes: int
    eval_episodes: int
    out: Path
    layout: str = "default"
    eval_layout: str = "default"
    eval_every: int = 50
    seeds: int = 3
    validation: dict | None = None  # shared validation worlds (`SweepJob.validation`), else `eval_layout`
    first_seed: int = 0  # seeds first_seed .. first_seed + seeds - 1 (a replication on fresh seeds)

    def scored_on(self) -> str | list[str]:
        return list(self.validation) if self.validation else self.eval_layout


SWEEPS = {
    "tuning": Sweep(TUNING_BASE, TUNING, 400, 10, Path("studies/sweep_tuning")),
    "stability": Sweep(STABILITY_BASE, STABILITY, 1000, 20, Path("studies/sweep_stability")),
    "generalise": Sweep(
        GENERALISE_BASE, GENERALISE, 2000, 20, Path("studies/sweep_generalise_tuning"), "random", "random", 250
    ),
    "averaging": Sweep(AVERAGING_BASE, AVERAGING, 1000, 20, Path("studies/sweep_averaging"), seeds=5),
    "generalise5": Sweep(
        GENERALISE5_BASE, GENERALISE5, 2000, 20, Path("studies/sweep_generalise5"), "random", "random", 250, 5
    ),
    "world": Sweep(
        WORLD_BASE, WORLD, 2000, 20, Path("studies/sweep_world"), "random", "random", 250, 5, WORLD_VALIDATION
    ),
    "guidance": Sweep(
        WORLD_BASE, GUIDANCE, 2000, 20, Path("studies/sweep_guidance"), "random", "random", 250, 5, WORLD_VALIDATION
    ),
    "learner": Sweep(
        LEARNER_BASE, LEARNER, 2000, 20, Path("studies/sweep_learner"), "random", "random", 250, 5, WORLD_VALIDATION
    ),
    "clearance": Sweep(
        LEARNER_BASE, CLEARANCE, 2000, 20, Path("studies/sweep_clearance"), "random", "random", 250, 5, WORLD_VALIDATION
    ),
    "clearance_suite": Sweep(
        LEARNER_BASE,
        CLEARANCE_SUITE,
        2000,
        20,
        Path("studies/sweep_clearance_suite"),
        "random",
        "random",
        250,
        5,
        SUITE_VALIDATION,
    ),
}
SWEEPS["clearance_replicate"] = dataclasses.replace(
    SWEEPS["clearance_suite"], out=Path("studies/sweep_clearance_replicate"), first_seed=5
)
SWEEPS["saturation"] = Sweep(SATURATION_BASE, SATURATION, 500, 10, Path("studies/sweep_saturation"), seeds=10)
SWEEPS["saturation_world"] = dataclasses.replace(
    SWEEPS["clearance_suite"],
    base={**LEARNER_BASE, **CLEARANCE["clear03"]},
    rows=SATURATION_WORLD,
    out=Path("studies/sweep_saturation_world"),
)


def sweep_jobs(
    name: str, seeds: int | None = None, episodes: int | None = None, only: list[str] | None = None
) -> list[SweepJob]:
    sweep = SWEEPS[name]
    seeds = seeds or sweep.seeds
    common = {
        "episodes": episodes or sweep.episodes,
        "eval_every": sweep.eval_every,
        "eval_episodes": sweep.eval_episodes,
        "eval_layouts": [sweep.eval_layout],
        "video": False,
    }
    if sweep.layout != "default":
        common["layout"] = sweep.layout
    return [
        SweepJob(
            row,
            {**common, **sweep.base, **sweep.rows[row]},
            list(range(sweep.first_seed, sweep.first_seed + seeds)),
            sweep.rows[row],
            validation=sweep.validation,
        )
        for row in only or sweep.rows
    ]


def section(
    name: str, results: dict, jobs: list[SweepJob], out: Path, command: str, minutes: float | None
) -> list[str]:
    """The TUNING.md section of one sweep; `minutes`: this invocation's wall time, if it ran this sweep."""
    sweep = SWEEPS[name]
    job = jobs[0].overrides
    worker_min = sum(r["wall_s"] for r in results.values()) / 60
    base_text = ", ".join(f"{k}={v}" for k, v in sweep.base.items())
    if sweep.validation:
        worlds = "; ".join(
            f"`{name}`: " + ", ".join(f"{k.removeprefix('random_')}={v}" for k, v in world.items())
            for name, world in sweep.validation.items()
        )
        where = (
            f"Training on `{sweep.layout}` (each row's own world), validation on the same fresh `random` layouts "
            f"for every row, from {len(sweep.validation)} worlds ({worlds}; evaluation seed stream, the score "
            "their mean); no held-out layout is used."
        )
    elif sweep.layout == "default":
        where = "Training and evaluation on the `default` layout only."
    else:
        where = (
            f"Training on `{sweep.layout}`, validation on `{sweep.eval_layout}` (fresh layouts of the training "
            "distribution, evaluation seed stream); no held-out layout is used."
        )
    header = [
        f"## Sweep `{name}`",
        "",
        f"Generated by `{command}` on {platform.machine()}, {os.cpu_count()} cores ("
        + (f"{minutes:.1f} min this invocation, which reuses finished jobs; " if minutes is not None else "")
        + f"the {len(results)} configurations took "
        f"{worker_min:.0f} min of worker time in all, "
        f"jobs in `{out}/jobs`). {where}",
        "",
        f"Base: {base_text}, the rest `Config()`; {job['episodes']} episodes, evaluation every {sweep.eval_every} "
        f"({job['eval_episodes']} deterministic episodes), {len(jobs[0].seeds)} seeds each"
        + (f" ({jobs[0].seeds[0]} to {jobs[0].seeds[-1]})." if jobs[0].seeds[0] else "."),
        "",
    ]
    lines = summarise(results, [j.name for j in jobs], sweep.scored_on())
    if sweep.validation:
        first = jobs[0].name  # the row the rule compares with (`tuned`)
        lines += ["", f"Final success per validation world (mean over seeds), and each row against `{first}`:", ""]
        lines += [
            "| configuration | " + " | ".join(sweep.validation) + f" | final - {first} | AUC - {first} |",
            "|---|" + "---|" * (len(sweep.validation) + 2),
        ]
        scored = sweep.scored_on()
        means = {
            job.name: [np.mean([s[k] for s in seed_scores(results[job.name], scored)]) for k in ("final", "auc")]
            for job in jobs
            if job.name in results
        }
        for job in jobs:
            if job.name in results:
                finals = [np.mean([s["final"] for s in seed_scores(results[job.name], n)]) for n in sweep.validation]
                delta = [f"{means[job.name][i] - means[first][i]:+.3f}" for i in (0, 1)] if first in means else ["", ""]
                lines.append(
                    f"| {job.name} | " + " | ".join(f"{f:.2f}" for f in finals) + " | " + " | ".join(delta) + " |"
                )
    return header + lines + [""]


def main() -> int:
    p = ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--sweep", choices=list(SWEEPS), default="tuning")
    p.add_argument(
        "--seeds", type=int, default=None, help="N seeds from the sweep's first seed (default: the sweep's, 3 or 5)"
    )
    p.add_argument("--episodes", type=int, default=None, help="default: the sweep's (400 tuning, 1000 stability)")
    p.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    p.add_argument("--only", nargs="+", default=None, help="run these rows only")
    p.add_argument("--out", type=Path, default=None, help="default: the sweep's folder under studies/")
    p.add_argument("--table", type=Path, default=Path("docs/TUNING.md"))
    args = p.parse_args()
    rows = SWEEPS[args.sweep].rows
    bad = sorted(set(args.only or []) - set(rows))
    if bad:
        p.error(f"--only: {bad} are not rows of the {args.sweep} sweep; allowed: {list(rows)}")
    out = args.out or SWEEPS[args.sweep].out
    t0 = time.perf_counter()
    run_sweep(sweep_jobs(args.sweep, args.seeds, args.episodes, args.only), out, workers=args.workers)
    minutes = (time.perf_counter() - t0) / 60
    command = ("python scripts/sweep.py " + " ".join(sys.argv[1:])).strip()
    lines = [
        "# The sweeps behind the `tuned` preset",
        "",
        "Tuning is done on the training layout only: no held-out layout was used to choose. Choice rule for "
        "`tuning`: the row with the highest AUC (mean success over all evaluations), ties broken by the final "
        "success; it became `vcep_mj/presets/tuned.toml`. For `stability`: a stabiliser joins the preset if it "
        "holds more seeds at >= 0.80 after first reaching 0.95 (the stable-learning goal) without a lower AUC. "
        "For `generalise` (written before its last rows finished): a row joins the preset if its final validation "
        "success (fresh `random` layouts, mean of the evaluations at 1500, 1750 and 2000 episodes) beats `tuned`'s "
        "by at least 0.05 without a lower AUC; of several, the highest final. For `averaging` (written before it "
        "ran): the averaged policy joins the preset if it holds more seeds than `tuned` without a lower AUC; "
        "of the slower averages (written before they ran), the one that holds the most seeds without a lower AUC "
        "than `average0.001` replaces it, a tie keeps 0.001. "
        "For `generalise5` (written before each row ran): a row joins the preset by `generalise`'s rule (final "
        "validation success at least 0.05 above `tuned`'s without a lower AUC), here over 5 seeds; of several, the "
        "highest final. "
        "For `world` (written before it ran): a row's world replaces the preset's if its final validation success "
        "(the mean of its two shared validation worlds) beats `tuned`'s by at least 0.05 without a lower AUC; of "
        "several, the highest final. For `guidance` (written before it ran): `world`'s rule, with `tuned` rerun "
        "beside the rows on the same code. For `learner` (written before it ran): `guidance`'s, with a margin of 0.03 "
        "instead of 0.05 (the validation success is at 0.94). For `clearance` (written before it ran): `learner`'s. "
        "For `clearance_suite` (written before it ran): `learner`'s, the score the mean of three validation worlds. "
        "For `clearance_replicate` (written before it ran): `clearance_suite`'s on seeds 5 to 9, with a margin of "
        "0.015. "
        "For `saturation` (written before it ran): a pre-tanh penalty joins the preset if at C0 2000 it leaves "
        "fewer seeds at final success 0 than `c2000`, and at 100k its final and AUC are each at most 0.02 below "
        "`c100k`'s; of two, the one that loses fewer seeds, a tie to the higher AUC at 2000. "
        "For `saturation_world` (written before it ran): the preset keeps its penalty of 0.001 if on the random "
        "world its final validation success (the mean of three worlds) and AUC are each at most 0.02 below "
        "`no_penalty`'s; if it falls short and 0.01 passes, 0.01 replaces it; if neither passes, the penalty leaves; "
        "and (added before its C0 2000 rows ran) only if at C0 2000 its final and AUC are each at most 0.02 below "
        "`c2000_no_penalty`'s. "
        "With 3 seeds, differences of 0.1 are within the noise: this ranks, it does not prove. "
        "`held >= 0.80 after` counts the seeds that, once at 0.95, never fell below 0.80 later. `wall (s)` is "
        "the worker's wall time, which depends on how many jobs shared the 2 cores at the time (the "
        "stability rows ran beside 2 to 5 other processes): it is not a speed measurement.",
        "",
    ]
    for name, sweep in SWEEPS.items():
        # The other sweeps' sections show their own runs (their own folder, seeds and episodes).
        ran = name == args.sweep
        sweep_out = out if ran else sweep.out
        jobs = sweep_jobs(name, args.seeds if ran else None, args.episodes if ran else None)
        results = finished_jobs(jobs, sweep_out)
        if results:
            lines += section(
                name,
                results,
                jobs,
                sweep_out,
                command if ran else f"python scripts/sweep.py --sweep {name}",
                minutes if ran else None,
            )
    write_table(args.table, [], lines)
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
