"""The learning benchmark (a benchmark, not a test): does the default agent learn, stay learned,
and generalise? Seeds in lockstep, results kept in `<out>/jobs/`, report in docs/LEARNING.md.

    python scripts/bench_learning.py                 # both goals, 5 seeds
    python scripts/bench_learning.py --goal stable   # or: generalise
    python scripts/bench_learning.py --quick         # 2 seeds, short: a smoke run
    python scripts/bench_learning.py --goal ablation # what the policy sees, 3 seeds each

Goals (issue 11), with the `tuned` preset and no other setting:
- stable: on `default`, 1000 episodes, evaluation every 50 (20 deterministic episodes); once a seed
  first reaches success >= 0.95 it must not fall below 0.80 later; and at episode 200 (what
  `make train` runs) success >= 0.95 in at least 4 of 5 seeds.
- generalise: trained on `random` layouts only, 2000 episodes, then evaluated on the held-out suite
  (`vcep_mj.layouts.HELDOUT_SUITE`, 20 episodes each): success >= 0.90 on the suite and on
  `default` in at least 4 of 5 seeds, and above the scripted baseline on the same episodes.
  Beside it (`GUIDANCE_ROWS`, 5 seeds each), the same preset with what the policy is told of the
  known map (the path bearing, PathPlanning-v2, or not) and what the progress reward measures
  changed, on the same episodes, with the rules given the bearing as a second baseline where the
  policy is given it: measured, not used to choose.
- ablation (not a goal: how the observation was chosen): `generalise` for each observation in
  `OBSERVATIONS`, 3 seeds, evaluated also on `random` (20 fresh layouts of the training
  distribution, from the evaluation seed stream: a validation set). The choice uses that
  validation success only; the held-out suite is reported beside it, never used to choose.
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

from vcep_mj.cli import ArgumentParser
from vcep_mj.config import Config, build_config
from vcep_mj.fileio import atomic_write_text
from vcep_mj.layouts import HELDOUT_SUITE, layouts_digest
from vcep_mj.study.sweep import TUNED_3_RAYS, SweepJob, finished_jobs, run_sweep

# What the policy sees (env arguments, see PathPlanningEnv); the paper's three rays first; the last
# row adds a learner setting to the preset's sensors.
OBSERVATIONS = {
    "rays3": {"n_rays": 3, "ray_angle_deg": 45.0, "previous_action": False},
    "rays9": {"n_rays": 9, "ray_angle_deg": 90.0, "previous_action": False},
    "rays9_prev": {"n_rays": 9, "ray_angle_deg": 90.0, "previous_action": True},
    # not a sensor: v1's sensors with target-policy smoothing, the stability sweep's best-held row
    "rays9_prev_smooth": {"n_rays": 9, "ray_angle_deg": 90.0, "previous_action": True, "target_noise": 0.2},
}
# Beside the `generalise` job, 5 seeds each: the preset, but what the policy is told of the known map
# and what the progress reward measures (session 9's `guidance` sweep chose both for the preset, on
# validation layouts): measured on the suite, never used to choose.
GUIDANCE_ROWS = {
    # the preset of session 8: PathPlanning-v1's sensors only, the straight goal distance as progress
    "generalise_sensors_only": {"path_guidance": False, "progress_metric": "euclidean"},
    # told the path bearing, progress still the straight distance
    "generalise_path_guidance": {"path_guidance": True, "progress_metric": "euclidean"},
}
# The learner of the ablation: the `tuned` preset as it was when the ablation ran (written out, so
# that a later change of the preset does not orphan these jobs); its rows differ only in what the
# policy sees. A row whose settings equal the current `generalise` job's is read from that job.
ABLATION_BASE = TUNED_3_RAYS


def ablation_section(results: dict[str, dict]) -> list[str]:
    lines = [
        "## Ablation: what the policy sees (trained on `random`)",
        "",
        "Chosen by the validation success (`random`: 20 fresh layouts of the training distribution per seed, "
        "evaluation seed stream); the held-out suite is measured, not used to choose. The rows rays3, rays9 "
        "and rays9_prev_smooth (session 4) were measured on the suite before session 5, when "
        "`heldout_facing_away` and `heldout_g16` could not be solved from their starts (docs/HELDOUT.md), capping "
        "any policy there at 0 and about 0.2: 2 of 27 layouts, up to 0.07 of their suite means; rays9_prev "
        "(session 4's `generalise` job, overwritten when the preset changed) ran again in session 5, on "
        "today's suite, with code whose Adam rounds its last bits differently (one fused call, "
        "`nets.ROW_ALIGN`): how far its validation moved from session 4's (README) is the noise of 3 seeds.",
        "",
        "| observation | env arguments | seeds | validation (`random`) | held-out suite mean | `default` | "
        "validation per seed | suite per seed | wall (s) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for name in OBSERVATIONS:
        r = results.get(f"ablation_{name}")
        if r is None:
            continue
        final = [ev[-1] for ev in r["evals"]]
        val = [f["random"] for f in final]
        suite = [float(np.mean([f[lay] for lay in HELDOUT_SUITE])) for f in final]
        args = ", ".join(f"{k}={v}" for k, v in OBSERVATIONS[name].items())
        where = " (the `generalise` job)" if r["job"]["name"] == "generalise" else ""
        lines.append(
            f"| {name}{where} | {args} | {len(final)} | {np.mean(val):.2f} | {np.mean(suite):.2f} | "
            f"{np.mean([f['default'] for f in final]):.2f} | {' '.join(f'{v:.2f}' for v in val)} | "
            f"{' '.join(f'{v:.2f}' for v in suite)} | {r['wall_s']:.0f} |"
        )
    return [*lines, ""]


def baseline(layouts: tuple[str, ...], episodes: int, seeds: list[int], guided: bool = False) -> dict[str, float]:
    """The scripted rules' success per layout, on the evaluation episodes of each seed; `guided`:
    the rules turning toward the known map's path bearing instead of the goal's (`GUIDED_SENSORS`)."""
    from vcep_mj.baseline import GUIDED_SENSORS, SENSORS, ScriptedPolicy
    from vcep_mj.training import evaluate, make_env

    cfg = build_config("tuned")
    out = {}
    for layout in layouts:
        # the rules read the paper's three rays (and the path bearing, if guided)
        env = make_env(cfg, layout=layout, **(GUIDED_SENSORS if guided else SENSORS))
        rates = []
        for seed in seeds:
            policy = ScriptedPolicy()
            rates.append(evaluate(env, policy, episodes, seed, reset_policy=policy.reset)["success_rate"])
        out[layout] = float(np.mean(rates))
    return out


def stable_section(result: dict, base: dict[str, float], out: Path) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    lines = ["## Stable learning on `default`", ""]
    lines += [
        "| seed | first >= 0.95 (episode) | lowest after it | held >= 0.80 | success at 200 | at 1000 |",
        "|---|---|---|---|---|---|",
    ]
    fig, ax = plt.subplots(figsize=(7, 3.5))
    held, at200 = 0, []
    for k, evals in enumerate(result["evals"]):
        eps = [e["episode"] for e in evals]
        s = [e["default"] for e in evals]
        first = next((ep for ep, v in zip(eps, s, strict=True) if v >= 0.95), None)
        after = [v for ep, v in zip(eps, s, strict=True) if first is not None and ep > first]
        low = min(after, default=float("nan"))
        ok = first is not None and min(after, default=1.0) >= 0.80
        held += ok
        s200 = dict(zip(eps, s, strict=True)).get(200, float("nan"))
        at200.append(s200)
        seed = result["job"]["seeds"][k]
        lines.append(
            f"| {seed} | {first or 'never'} | {low:.2f} | {'yes' if ok else 'no'} | {s200:.2f} | {s[-1]:.2f} |"
        )
        ax.plot(eps, s, marker=".", label=f"seed {seed}")
    ax.axhline(base["default"], color="k", ls="--", lw=1, label="scripted baseline")
    ax.set_xlabel("training episode")
    ax.set_ylabel("success (20 deterministic episodes)")
    ax.set_ylim(-0.05, 1.05)
    ax.legend(fontsize=7, ncol=3)
    fig.tight_layout()
    fig.savefig(out / "learning_stable.png", dpi=100)
    plt.close(fig)
    n = len(result["evals"])
    lines += [
        "",
        f"Goal: every seed holds >= 0.80 after first reaching 0.95: **{held} of {n}**. "
        f"At episode 200 (`make train`), success >= 0.95 in **{sum(v >= 0.95 for v in at200)} of {n}** seeds "
        f"(goal: 4 of 5). Scripted baseline on the same episodes: {base['default']:.2f}.",
        "",
        "![success over training per seed](learning_figures/learning_stable.png)",
        "",
    ]
    return lines


def generalise_figure(
    final: list[dict], layouts: list[str], bases: dict[str, dict[str, float]], path: Path, title: str
) -> Path:
    """Held-out success per layout: each seed's dot, the mean over seeds as a bar, each baseline as a tick."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    x = np.arange(len(layouts))
    fig, ax = plt.subplots(figsize=(12, 4))
    ax.bar(
        x, [np.mean([f[lay] for f in final]) for lay in layouts], color="tab:green", alpha=0.4, label="mean over seeds"
    )
    for i, f in enumerate(final):
        ax.plot(
            x,
            [f[lay] for lay in layouts],
            "o",
            ms=3,
            color="tab:green",
            alpha=0.8,
            label="each seed" if i == 0 else None,
        )
    for (label, base), color in zip(bases.items(), ("k", "tab:orange"), strict=False):
        ax.plot(x, [base[lay] for lay in layouts], "_", ms=14, mew=2, color=color, label=label)
    ax.set_xticks(x, [lay.removeprefix("heldout_") for lay in layouts], rotation=60, fontsize=8)
    ax.set_ylabel("success rate (20 episodes)")
    ax.set_ylim(-0.05, 1.05)
    ax.set_title(title)
    ax.legend(fontsize=8, loc="lower left")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


GOAL = 0.90
"""The generalisation goal's success on the suite and on `default`."""


def meets_goal(suite: float, default: float, baseline: float) -> bool:
    """Suite mean and `default` at least `GOAL`, the suite above `baseline`. Success rates are
    multiples of 1/540 here (27 layouts x 20 episodes), so a mean that is exactly 0.9 counts: the
    float sum may land a rounding error below it."""
    return suite >= GOAL - 1e-9 and default >= GOAL - 1e-9 and suite > baseline


def generalise_section(result: dict, bases: dict[str, dict[str, float]], figure: Path, title: str) -> list[str]:
    """The held-out suite table of one job trained on `random`, with `bases` (the scripted rules,
    and the rules given the path bearing where the policy is given it) beside: the goal asks the
    suite mean and `default` >= 0.90, above the best of them."""
    final = [ev[-1] for ev in result["evals"]]
    layouts = [lay for lay in HELDOUT_SUITE if lay in final[0]]
    seeds = result["job"]["seeds"]
    lines = [f"## {title}", ""]
    lines += ["| layout | " + " | ".join(f"seed {s}" for s in seeds) + " | " + " | ".join(bases) + " |"]
    lines += ["|---|" + "---|" * (len(seeds) + len(bases))]
    for lay in layouts:
        cells = [f"{f[lay]:.2f}" for f in final] + [f"{b[lay]:.2f}" for b in bases.values()]
        lines.append(f"| {lay} | " + " | ".join(cells) + " |")
    suite = [float(np.mean([f[lay] for lay in layouts])) for f in final]
    b_suites = [float(np.mean([b[lay] for lay in layouts])) for b in bases.values()]
    lines.append("| **suite mean** | " + " | ".join(f"**{v:.3f}**" for v in suite + b_suites) + " |")
    best = max(b_suites)
    ok = sum(meets_goal(v, f["default"], best) for v, f in zip(suite, final, strict=True))
    against = "the better baseline" if len(bases) > 1 else "the baseline"
    lines += [
        "",
        f"Goal (suite and `default` >= 0.90, above {against}): **{ok} of {len(seeds)}** seeds (goal: 4 of 5).",
        "",
        f"![held-out success per layout]({figure.parent.name}/"
        f"{generalise_figure(final, layouts, bases, figure, title).name})",
        "",
    ]
    return lines


def guidance_section(results: list[dict], bases: dict[str, dict[str, float]]) -> list[str]:
    """The preset against its guidance rows on the suite (5 seeds each, the same episodes)."""
    layouts = list(HELDOUT_SUITE)
    b_suite = {label: float(np.mean([b[lay] for lay in layouts])) for label, b in bases.items()}
    lines = [
        "## What the policy is told of the map (trained on `random`, held-out suite)",
        "",
        "The preset (`generalise` above) and the same preset with what the policy is told and what the "
        "progress reward measures changed (`GUIDANCE_ROWS`); measured on the suite, never used to choose "
        "(the `guidance` sweep chose on validation layouts, docs/TUNING.md). Baselines on the same episodes: "
        + ", ".join(f"{label} {v:.2f}" for label, v in b_suite.items())
        + ". The goal counts a seed whose suite mean and `default` are >= 0.90 and above every baseline its "
        "policy is compared with (the rules given the path bearing only where the policy is given it).",
        "",
        "| job | path bearing | progress reward | suite mean | suite per seed | `default` per seed | goal |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in results:
        cfg = Config.from_dict(r["job"]["overrides"])
        final = [ev[-1] for ev in r["evals"]]
        suite = [float(np.mean([f[lay] for lay in layouts])) for f in final]
        best = max(b_suite.values()) if cfg.path_guidance else b_suite["scripted baseline"]
        ok = sum(meets_goal(v, f["default"], best) for v, f in zip(suite, final, strict=True))
        default = " ".join(f"{f['default']:.2f}" for f in final)
        lines.append(
            f"| {r['job']['name']} | {'yes' if cfg.path_guidance else 'no'} | {cfg.progress_metric} | "
            f"{np.mean(suite):.3f} | {' '.join(f'{v:.3f}' for v in suite)} | {default} | {ok} of {len(final)} |"
        )
    return [*lines, ""]


def all_jobs(quick: bool, seeds: list[int]) -> dict[str, list[SweepJob]]:
    """The jobs of each goal (with the `tuned` preset as it is now) and of the ablation."""
    tuned = build_config("tuned").to_dict()
    stable = {"episodes": 100 if quick else 1000, "eval_every": 50, "eval_episodes": 20, "eval_layouts": ["default"]}
    episodes = 200 if quick else 2000
    # Evaluated on the held-out suite (measured) and on `random` (validation: what the ablation chooses by).
    generalise = {"layout": "random", "episodes": episodes, "eval_every": episodes, "eval_episodes": 20}
    generalise["eval_layouts"] = ["random", *HELDOUT_SUITE]
    ablation_base = build_config(**ABLATION_BASE).to_dict()
    # The held-out files changed once (session 5: two unsolvable layouts fixed): the generalise job
    # records the suite it was measured on. The ablation's stored rows predate that (see its section).
    suite = layouts_digest(HELDOUT_SUITE)
    # The preset's guidance rows (GUIDANCE_ROWS), but one that is the preset itself.
    rows = [
        SweepJob(name, {**tuned, **generalise, **row, "video": False}, seeds, {**generalise, **row}, suite)
        for name, row in GUIDANCE_ROWS.items()
        if any(tuned[k] != v for k, v in row.items())
    ]
    return {
        "stable": [SweepJob("stable", {**tuned, **stable, "video": False}, seeds, stable)],
        "generalise": [
            SweepJob("generalise", {**tuned, **generalise, "video": False}, seeds, generalise, suite),
            *rows,
        ],
        "ablation": [
            SweepJob(f"ablation_{name}", {**ablation_base, **generalise, **sensors, "video": False}, seeds[:3], sensors)
            for name, sensors in OBSERVATIONS.items()
        ],
    }


def ablation_rows(jobs: dict[str, list[SweepJob]], results: dict[str, dict]) -> dict[str, dict]:
    """The ablation's results by row; a row not run as its own job whose settings are the
    `generalise` job's (the tuned preset's sensors) is that job, its seeds cut to the ablation's."""
    gen_job, rows = jobs["generalise"][0], {}
    for job in jobs["ablation"]:
        if job.name in results:
            rows[job.name] = results[job.name]
        elif gen_job.name in results and job.overrides == gen_job.overrides:  # on the suite of the generalise job
            r = results[gen_job.name]
            n = len(job.seeds)
            rows[job.name] = {**r, "evals": r["evals"][:n], "job": {**r["job"], "name": "generalise"}}
    return rows


def main() -> int:
    p = ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--goal", choices=["stable", "generalise", "both", "ablation"], default="both")
    p.add_argument("--seeds", type=int, default=5)
    p.add_argument("--quick", action="store_true", help="2 seeds, 100 / 200 episodes")
    p.add_argument("--out", type=Path, default=Path("studies/learning"))
    p.add_argument("--report", type=Path, default=Path("docs/LEARNING.md"))
    p.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    p.add_argument("--only", nargs="+", metavar="JOB", help="run only these jobs of the goal (by name)")
    args = p.parse_args()
    seeds = list(range(2 if args.quick else args.seeds))
    jobs = all_jobs(args.quick, seeds)
    run = jobs["stable"] + jobs["generalise"] if args.goal == "both" else jobs[args.goal]
    if args.only:
        unknown = set(args.only) - {j.name for j in run}
        if unknown:
            p.error(f"--only: no such job of --goal {args.goal}: {sorted(unknown)}; there are {[j.name for j in run]}")
        run = [j for j in run if j.name in args.only]
    if args.goal == "ablation":  # a row with the tuned sensors is the generalise job: not run twice
        run = [j for j in run if j.overrides != jobs["generalise"][0].overrides]
    t0 = time.perf_counter()
    run_sweep(run, args.out, workers=args.workers)
    # The report has a section for every job of the current definitions found on disk.
    results = finished_jobs([j for js in jobs.values() for j in js], args.out)
    fig_dir = args.report.parent / "learning_figures"
    fig_dir.mkdir(parents=True, exist_ok=True)
    command = "python scripts/bench_learning.py " + " ".join(sys.argv[1:])
    walls = ", ".join(f"{name} {r['wall_s'] / 60:.0f} min" for name, r in results.items())
    lines = [
        "# Does the default agent learn, stay learned, and generalise?",
        "",
        f"Generated by `{command.strip()}` on {platform.machine()}, {os.cpu_count()} cores "
        f"({(time.perf_counter() - t0) / 60:.1f} min this invocation; worker time per job: {walls}; jobs kept "
        f"in `{args.out}/jobs`). The `tuned` preset, no other setting (the ablation varies what the policy "
        "sees); every seed run is reported. Worker times depend on how many processes shared the 2 cores "
        "(the ablation rows of session 4 ran beside four others, this invocation's jobs beside each other): "
        "they are not speed measurements.",
        "",
    ]
    if "stable" in results:
        lines += stable_section(results["stable"], baseline(("default",), 20, seeds), fig_dir)
    gen = [job for job in jobs["generalise"] if job.name in results]
    guided = any(Config.from_dict(job.overrides).path_guidance for job in gen)
    if gen:
        rules = {g: baseline(HELDOUT_SUITE, 20, seeds, guided=g) for g in (False, True)[: 1 + guided]}
        bases = {"scripted baseline": rules[False], **({"rules + path bearing": rules[True]} if guided else {})}
    if "generalise" in results:
        preset_guided = build_config("tuned").path_guidance
        shown = bases if preset_guided else {"scripted baseline": rules[False]}
        title = "Generalisation: trained on `random`, evaluated on the held-out suite"
        lines += generalise_section(results["generalise"], shown, fig_dir / "learning_heldout.png", title)
    if len(gen) > 1:
        lines += guidance_section([results[job.name] for job in gen], bases)
    rows = ablation_rows(jobs, results)
    if rows:
        lines += ablation_section(rows)
    atomic_write_text(args.report, "\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
