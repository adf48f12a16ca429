"""The paper's comparison, reproduced with many seeds: DDPG-nature, DDPG-other and DDPG-vcep at
100, 500, 1000, 1500 and 2000 training episodes, 10 seeds, confidence intervals.

    python scripts/compare.py                               # the full default study
    python scripts/compare.py --quick                       # a tiny study in a couple of minutes
    python scripts/compare.py --seeds 5 --budgets 100 500   # a smaller one
    python scripts/compare.py --backend ray --address HEAD:6379

Writes into the study folder (default `studies/default`, `studies/quick` with --quick): one figure
per budget (reward per episode, smoothed, mean and 95% t-interval over seeds), a capacity figure,
`results.md` and `results.csv` (final deterministic evaluation: IQM with stratified-bootstrap 95%
CIs, probability that vcep beats nature and other), the same for the held-out layouts, wall times,
machine, versions and the command. `--report docs/RESULTS.md` also writes the report there.
Started again, a study skips the jobs it has finished (`jobs/*.json`). Seeds of the same job train
together in one worker, `--group-size` at a time, in lockstep (`vcep_mj.training.train_lockstep`:
each seed computes what it would alone). See `vcep_mj.study` for the work plan.
"""

from __future__ import annotations

import vcep_mj  # noqa: F401  (first: it sets MUJOCO_GL before anything imports mujoco)

# isort: split
import argparse
import csv
import json
import os
import platform
import shlex
import shutil
import sys
import time
from pathlib import Path

import numpy as np

from vcep_mj.backends import LocalBackend, RayBackend, load_done, run_study
from vcep_mj.buffer import VARIANTS
from vcep_mj.results import METRICS, assemble, fmt_ci, score_matrix
from vcep_mj.stats import iqm, mean_ci, probability_of_improvement, smooth, stratified_bootstrap_ci
from vcep_mj.study import EVAL_LAYOUTS, PAPER_BUDGETS, code_fingerprint, plan

QUICK = {
    "seeds": 2,
    "budgets": [6, 12],
    # C0 = 200 so that the capacity matters within a few short episodes.
    "overrides": {"max_episode_steps": 60, "learning_starts": 100, "eval_episodes": 2, "buffer_c0": 200},
}
COLORS = {"nature": "tab:blue", "other": "tab:orange", "vcep": "tab:green"}


def figures(data: dict, variants: list[str], budgets: list[int], out: Path) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    paths = []
    for b in budgets:
        fig, ax = plt.subplots(figsize=(7, 4))
        window = max(1, b // 20)
        for v in variants:
            curves = data[f"{v}/{b}"]["returns"]
            if curves.size == 0:
                continue
            mean, lo, hi = mean_ci(smooth(curves, window))
            x = np.arange(1, curves.shape[1] + 1)
            ax.plot(x, mean, color=COLORS[v], label=f"DDPG-{v} ({curves.shape[0]} seeds)")
            ax.fill_between(x, lo, hi, color=COLORS[v], alpha=0.2)
        ax.set_xlabel("training episode")
        ax.set_ylabel(f"episode reward (moving average of {window})")
        ax.set_title(f"Training {b} episodes: mean and 95% t-interval over seeds")
        ax.legend()
        fig.tight_layout()
        path = out / f"reward_{b}.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        paths.append(path)
    fig, ax = plt.subplots(figsize=(7, 4))
    top = max(budgets)
    for v in variants:
        caps = data[f"{v}/{top}"]["capacity"]
        if caps.size:
            ax.plot(np.arange(1, caps.shape[1] + 1), caps[0], color=COLORS[v], label=f"DDPG-{v}")
    ax.set_xlabel("training episode")
    ax.set_ylabel("replay capacity (transitions)")
    ax.set_title(f"Replay capacity over {top} episodes")
    ax.legend()
    fig.tight_layout()
    path = out / "capacity.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    paths.append(path)
    return paths


def baseline_evals(seeds: list[int], overrides: dict) -> list[dict]:
    """The scripted baseline (the paper's rules) under the same evaluation protocol, per seed."""
    from vcep_mj.baseline import ScriptedPolicy
    from vcep_mj.config import Config
    from vcep_mj.training import evaluate, make_env

    cfg = Config.from_dict({**Config().to_dict(), **overrides})
    envs = {layout: make_env(cfg, layout=layout) for layout in cfg.eval_layouts}
    out = []
    for seed in seeds:
        policy = ScriptedPolicy()
        out.append(
            {
                "seed": seed,
                **{
                    lay: evaluate(e, policy, cfg.eval_episodes, seed, reset_policy=policy.reset)
                    for lay, e in envs.items()
                },
            }
        )
    return out


def training_reward(data: dict, variant: str, budget: int) -> np.ndarray:
    """(seeds, 1): reward per training episode averaged over the budget's episodes, exploration
    noise included: the paper's cumulative reward (its Figs. 3 to 7), divided by the budget."""
    curves = data[f"{variant}/{budget}"]["returns"]
    return curves.mean(axis=1, keepdims=True) if curves.size else np.empty((0, 1))


def training_table(data: dict, variants: list[str], budgets: list[int], reps: int) -> tuple[dict, list[str]]:
    """The paper's measure per variant and budget: CSV columns by (variant, budget), Markdown lines."""
    columns: dict[tuple[str, int], dict] = {}
    lines = [
        "| variant | budget | seeds | reward per training episode | P(vcep > this), training reward |",
        "|---|---|---|---|---|",
    ]
    for b in budgets:
        vcep = training_reward(data, "vcep", b) if "vcep" in variants else np.empty((0, 1))
        for v in variants:
            scores = training_reward(data, v, b)
            if not len(scores):
                continue
            est, lo, hi = stratified_bootstrap_ci(scores, iqm, reps=reps)
            col = {"train_reward": est, "train_reward_lo": lo, "train_reward_hi": hi}
            poi = ""
            if v != "vcep" and len(vcep):
                p, plo, phi = probability_of_improvement(vcep, scores, reps=reps)
                col.update({"p_vcep_better_train": p, "p_vcep_better_train_lo": plo, "p_vcep_better_train_hi": phi})
                poi = fmt_ci(p, plo, phi)
            columns[(v, b)] = col
            lines.append(f"| DDPG-{v} | {b} | {len(scores)} | {fmt_ci(est, lo, hi)} | {poi} |")
    return columns, lines


def tables(
    data: dict, variants: list[str], budgets: list[int], layouts: tuple[str, ...], reps: int, baseline: list[dict]
):
    """Rows for the CSV and Markdown lines for one set of layouts."""
    rows, lines = [], []
    head = "| variant | budget | seeds | " + " | ".join(METRICS) + " | P(vcep > this), return |"
    lines += [head, "|" + "---|" * (len(METRICS) + 4)]
    cells, row = [], {"variant": "scripted_baseline", "budget": 0, "seeds": len(baseline), "layouts": " ".join(layouts)}
    for metric in METRICS:
        est, lo, hi = stratified_bootstrap_ci(score_matrix(baseline, layouts, metric), iqm, reps=reps)
        row.update({metric: est, f"{metric}_lo": lo, f"{metric}_hi": hi})
        cells.append(fmt_ci(est, lo, hi))
    lines.append(f"| scripted baseline | (none) | {len(baseline)} | " + " | ".join(cells) + " | |")
    rows.append(row)
    for b in budgets:
        vcep_return = score_matrix(data[f"vcep/{b}"]["evals"], layouts, "return") if "vcep" in variants else None
        for v in variants:
            evals = data[f"{v}/{b}"]["evals"]
            if not evals:
                lines.append(f"| DDPG-{v} | {b} | 0 | " + " | ".join("n/a" for _ in METRICS) + " | |")
                continue
            cells, row = [], {"variant": v, "budget": b, "seeds": len(evals), "layouts": " ".join(layouts)}
            for metric in METRICS:
                est, lo, hi = stratified_bootstrap_ci(score_matrix(evals, layouts, metric), iqm, reps=reps)
                row.update({metric: est, f"{metric}_lo": lo, f"{metric}_hi": hi})
                cells.append(fmt_ci(est, lo, hi))
            poi = ""
            if vcep_return is not None and v != "vcep" and len(vcep_return):
                p, lo, hi = probability_of_improvement(vcep_return, score_matrix(evals, layouts, "return"), reps=reps)
                row.update({"p_vcep_better": p, "p_vcep_better_lo": lo, "p_vcep_better_hi": hi})
                poi = fmt_ci(p, lo, hi)
            lines.append(f"| DDPG-{v} | {b} | {len(evals)} | " + " | ".join(cells) + f" | {poi} |")
            rows.append(row)
    return rows, lines


def verdict(data: dict, budgets: list[int], scores, reps: int) -> list[str]:
    """Plain sentences: does vcep beat each of the others, budget by budget? `scores(variant,
    budget)` gives a (seeds, tasks) matrix."""
    out = []
    for b in budgets:
        v = scores("vcep", b)
        for other in ("nature", "other"):
            o = scores(other, b)
            if not len(v) or not len(o):
                continue
            p, lo, hi = probability_of_improvement(v, o, reps=reps)
            if lo > 0.5:
                word = "better than"
            elif hi < 0.5:
                word = "worse than"
            else:
                word = "not distinguishable from"
            out.append(f"- {b} episodes: vcep is {word} {other} (P(vcep > {other}) = {fmt_ci(p, lo, hi)}).")
    return out


def result_groups(results: dict[str, dict]) -> dict[tuple, list[dict]]:
    """Results by the group of seeds that trained together (a job alone is a group of one); a
    group's jobs share its wall time."""
    groups: dict[tuple, list[dict]] = {}
    for job_id, r in results.items():
        groups.setdefault(tuple(r.get("group", [job_id])), []).append(r)
    return groups


def wall_table(groups: dict[tuple, list[dict]]) -> list[str]:
    """One row per group of seeds trained together."""
    lines = [
        "Seeds of one job trained together in one worker process share its wall time.",
        "",
        "| jobs | episodes each | env steps | wall time (s) |",
        "|---|---|---|---|",
    ]
    for ids, rs in sorted(groups.items(), key=lambda g: -g[1][0]["wall_s"]):
        job = rs[0]["job"]
        name = ids[0] if len(ids) == 1 else f"{ids[0]} ... {ids[-1]} ({len(ids)} seeds)"
        episodes = job["last_episode"] - job["first_episode"] + 1
        lines.append(f"| {name} | {episodes} | {sum(r['env_steps'] for r in rs):,} | {rs[0]['wall_s']:.0f} |")
    return lines


def invocation_lines(log_path: Path) -> list[str]:
    """The recorded invocations that computed jobs under the current code, one line each."""
    if not log_path.exists():
        return []
    code, out = code_fingerprint(), []
    for line in log_path.read_text().splitlines():
        r = json.loads(line)
        if r.get("code") != code:
            continue
        note = f" ({r['source']})" if r.get("source") else ""
        out.append(
            f"- Computed by: {r['date']}, `{r['command']}`: {r['jobs_run']} jobs in {r['wall_min']} min on "
            f"{r['workers']} workers, groups of up to {r['group_size']} seeds ({r['machine']}){note}."
        )
    return out


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--seeds", type=int, default=10, help="seeds per variant and budget (default: 10)")
    p.add_argument("--first-seed", type=int, default=0)
    p.add_argument("--budgets", type=int, nargs="+", default=list(PAPER_BUDGETS))
    p.add_argument("--variants", nargs="+", default=list(VARIANTS), choices=list(VARIANTS))
    p.add_argument("--out", type=Path, default=None, help="study folder (default: studies/default or studies/quick)")
    p.add_argument("--report", type=Path, default=None, help="also write the report here (e.g. docs/RESULTS.md)")
    p.add_argument("--quick", action="store_true", help="two seeds, budgets 6 and 12, short episodes, C0 = 200")
    p.add_argument("--workers", type=int, default=None, help="local worker processes (default: one per core)")
    p.add_argument(
        "--group-size", type=int, default=10, help="seeds trained in lockstep in one worker process (default: 10)"
    )
    p.add_argument("--backend", choices=["local", "ray"], default="local")
    p.add_argument("--address", default=None, help="Ray head address (with --backend ray)")
    p.add_argument("--bootstrap-reps", type=int, default=2000)
    p.add_argument("--report-only", action="store_true", help="run nothing; report the jobs already done")
    args = p.parse_args()
    overrides = {"eval_layouts": list(EVAL_LAYOUTS), "eval_episodes": 10, "video": False}
    if args.quick:
        args.seeds, args.budgets = QUICK["seeds"], QUICK["budgets"]
        overrides.update(QUICK["overrides"])
    if any(b < 1 for b in args.budgets) or args.seeds < 1:
        print(f"error: budgets and --seeds must be >= 1, got {args.budgets} and {args.seeds}", file=sys.stderr)
        return 2
    out = args.out or Path("studies") / ("quick" if args.quick else "default")
    out.mkdir(parents=True, exist_ok=True)
    seeds = list(range(args.first_seed, args.first_seed + args.seeds))
    budgets = sorted(set(args.budgets))
    jobs = plan(args.variants, seeds, budgets, overrides, out)
    n_episodes = sum(j.last_episode - j.first_episode + 1 for j in jobs)
    print(f"{len(jobs)} jobs, {n_episodes} training episodes in all, into {out}")
    backend = RayBackend(args.address) if args.backend == "ray" else LocalBackend(args.workers)
    already = len(load_done(out, jobs, log=lambda *_: None))
    t0 = time.perf_counter()
    if args.report_only:
        results, errors = run_study(out, [], backend)
        results.update(load_done(out, jobs, log=lambda *_: None))
        missing = [j.job_id for j in jobs if j.job_id not in results]
        if missing:
            errors = {job_id: "not run yet (--report-only)" for job_id in missing}
    else:
        results, errors = run_study(out, jobs, backend, group_size=args.group_size)
    wall = time.perf_counter() - t0
    command = "python scripts/compare.py " + " ".join(shlex.quote(a) for a in sys.argv[1:])
    log_path = out / "jobs" / "invocations.jsonl"
    if len(results) > already:  # this invocation computed jobs: record how long it took
        record = {
            "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
            "command": command.strip(),
            "jobs_run": len(results) - already,
            "wall_min": round(wall / 60, 1),
            "workers": getattr(backend, "workers", "Ray"),
            "group_size": args.group_size,
            "machine": f"{platform.machine()}, {os.cpu_count()} cores",
            "code": code_fingerprint(),
        }
        with open(log_path, "a") as f:
            f.write(json.dumps(record) + "\n")
            f.flush()
            os.fsync(f.fileno())

    data = assemble(results, args.variants, seeds, budgets)
    figs = figures(data, args.variants, budgets, out)
    held_out = tuple(lay for lay in EVAL_LAYOUTS if lay.startswith("heldout_"))
    baseline = baseline_evals(seeds, overrides)
    rows_train, md_train = tables(data, args.variants, budgets, ("default",), args.bootstrap_reps, baseline)
    curve_columns, md_curve = training_table(data, args.variants, budgets, args.bootstrap_reps)
    for row in rows_train:
        row.update(curve_columns.get((row["variant"], row["budget"]), {}))
    rows_held, md_held = tables(data, args.variants, budgets, held_out, args.bootstrap_reps, baseline)
    with open(out / "results.csv", "w", newline="") as f:
        fields = sorted(
            {k for r in rows_train + rows_held for k in r}, key=lambda k: (k not in ("variant", "budget"), k)
        )
        w = csv.DictWriter(f, fieldnames=fields)
        w.writeheader()
        w.writerows(rows_train + rows_held)

    import matplotlib
    import mujoco
    import torch

    groups = result_groups(results)
    group_walls = [rs[0]["wall_s"] for rs in groups.values()]  # each group's wall time once
    lines = [
        "# The paper's comparison, with seeds and confidence intervals",
        "",
        f"Generated by `{command.strip()}`. Every number below comes from that command.",
        "",
        f"- Machine: {platform.machine()}, {os.cpu_count()} cores, {platform.platform()}; Python "
        f"{platform.python_version()}, mujoco {mujoco.__version__}, torch {torch.__version__}, numpy "
        f"{np.__version__}, matplotlib {matplotlib.__version__}.",
        f"- Study: variants {', '.join(args.variants)}; budgets {', '.join(map(str, budgets))} episodes; "
        f"seeds {seeds[0]}..{seeds[-1]}; {len(jobs)} jobs, {n_episodes} training episodes "
        f"(prefix sharing: see `vcep_mj/study.py`).",
        f"- Wall time: this invocation ran {len(results) - already} jobs in {wall / 60:.1f} min on "
        f"{getattr(backend, 'workers', 'Ray')} workers, up to {args.group_size} seeds in lockstep per worker; "
        f"all {len(results)} finished jobs, in {len(group_walls)} groups, took {sum(group_walls) / 60:.1f} min "
        f"of worker time (per group {min(group_walls, default=0):.0f} to {max(group_walls, default=0):.0f} s), "
        f"{sum(group_walls) / 60 / (os.cpu_count() or 1):.1f} min on this machine's {os.cpu_count()} cores at best.",
        *invocation_lines(log_path),
        f"- Evaluation: after the last training episode of each budget, {overrides['eval_episodes']} "
        "deterministic episodes (no exploration noise, start pose jittered per episode) per layout. "
        "Entries: interquartile mean over seeds [stratified-bootstrap 95% CI]; the last column is "
        "the probability that a vcep seed beats a seed of that variant on evaluation return. The "
        "scripted baseline (the paper's section II rules plus turning to the goal) runs the same "
        "evaluation episodes.",
        "",
    ]
    if errors:
        lines += ["## Failed jobs", ""] + [f"- `{k}`: {v}" for k, v in sorted(errors.items())] + [""]

    def eval_return(v: str, b: int) -> np.ndarray:
        return score_matrix(data[f"{v}/{b}"]["evals"], ("default",), "return")

    none = ["- (needs vcep and another variant)"]
    lines += ["## Verdict on the paper's claim (training layout)", ""]
    lines += ["The paper's measure: reward earned over the budget's training episodes (exploration on).", ""]
    lines += verdict(data, budgets, lambda v, b: training_reward(data, v, b), args.bootstrap_reps) or none
    lines += ["", "What was learned: return of the final deterministic evaluation.", ""]
    lines += verdict(data, budgets, eval_return, args.bootstrap_reps) or none
    lines += ["", "## Reward during training (the paper's measure)", ""] + md_curve
    lines += ["", "## Training layout (`default`), final deterministic evaluation", ""] + md_train
    lines += ["", f"## Held-out layouts ({', '.join(held_out)}): does it generalise?", ""] + md_held
    lines += ["", "## Wall time per run", ""] + wall_table(groups)
    lines += ["", "## Figures", ""] + [f"![{f.stem}]({f.name})" for f in figs]
    report = "\n".join(lines) + "\n"
    (out / "results.md").write_text(report)
    print(report)
    if args.report:
        # The report and copies of its figures, side by side (studies/ is not under version control).
        fig_dir = args.report.parent / (args.report.stem.lower() + "_figures")
        fig_dir.mkdir(parents=True, exist_ok=True)
        for f in figs:
            shutil.copyfile(f, fig_dir / f.name)
        args.report.write_text(report.replace("](", f"]({fig_dir.name}/"))
        print(f"wrote {args.report} and {fig_dir}")
    return 1 if errors else 0


if __name__ == "__main__":
    sys.exit(main())
