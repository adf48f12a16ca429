"""The study's report: tables, verdicts, figures and the Markdown/CSV files, from the job results.

`write_report(...)` is what `scripts/compare.py` calls after the jobs have run; every function here
is importable on its own (tests/test_report.py). Statistics: `vcep_mj.study.stats`; the results by
variant and budget: `vcep_mj.study.results.assemble`.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import platform
import re
import shutil
import time
from pathlib import Path

import numpy as np

from vcep_mj.fileio import append_line, atomic_write_json, atomic_write_text
from vcep_mj.study.plan import EVAL_LAYOUTS, code_fingerprint, fixed_capacity
from vcep_mj.study.results import (
    METRICS,
    assemble,
    first_goals,
    fmt_ci,
    score_matrix,
    steady_scores,
    unlearned_seeds,
)
from vcep_mj.study.stats import (
    iqm,
    mean_ci,
    mean_score,
    probability_of_improvement,
    smooth,
    stratified_bootstrap_ci,
    wilson_interval,
)

CAPACITY_HEADING = "## Replay capacity sweep: where does vcep land?"
"""The heading of a report's capacity sweep section (`capacity_sweep`), which the index quotes."""

COLORS = {"nature": "tab:blue", "other": "tab:orange", "vcep": "tab:green"}


def color(variant: str):
    """The variant's colour; fixed capacities from a colour map by log capacity."""
    if variant in COLORS:
        return COLORS[variant]
    import matplotlib

    capacity = fixed_capacity(variant) or 1
    return matplotlib.colormaps["viridis"](min(1.0, math.log10(capacity) / 6.0))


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
            ax.plot(x, mean, color=color(v), label=f"DDPG-{v} ({curves.shape[0]} seeds)")
            ax.fill_between(x, lo, hi, color=color(v), alpha=0.2)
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
            ax.plot(np.arange(1, caps.shape[1] + 1), caps[0], color=color(v), label=f"DDPG-{v}")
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


def profile_figure(data: dict, variants: list[str], budget: int, layouts: tuple[str, ...], out: Path) -> Path | None:
    """A performance profile (Agarwal et al. 2021, rliable): for each success threshold tau, the
    fraction of runs (seed x layout) whose final success rate exceeds tau, per variant."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    taus = np.linspace(0.0, 1.0, 101)
    fig, ax = plt.subplots(figsize=(6, 4))
    drawn = False
    for v in variants:
        evals = data[f"{v}/{budget}"]["evals"]
        if not evals:
            continue
        scores = score_matrix(evals, layouts, "success_rate").ravel()
        ax.plot(taus, [(scores > t).mean() for t in taus], color=color(v), label=f"DDPG-{v} ({len(scores)} runs)")
        drawn = True
    if not drawn:
        plt.close(fig)
        return None
    ax.set_xlabel("success rate threshold tau")
    ax.set_ylabel("fraction of runs with success > tau")
    ax.set_title(f"Performance profile after {budget} episodes ({len(layouts)} layouts)")
    ax.legend()
    fig.tight_layout()
    path = out / f"profile_{budget}.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def capacity_sweep(
    data: dict, variants: list[str], budget: int, layouts: tuple[str, ...], reps: int, out: Path
) -> tuple[list[str], Path | None]:
    """The capacity sweep at one budget: final success (over `layouts`; its IQM and its plain mean
    over seeds, since a seed that never learns leaves an IQM of five seeds untouched), the area
    under the success curve where the study ran curve evaluations, the seeds that never learned
    (`unlearned_seeds`) and each seed's first training goal (`first_goals`), against the fixed
    capacity, with vcep and other beside it; Markdown lines and a figure. Empty without at least
    two fixed capacities."""
    fixed = sorted((fixed_capacity(v), v) for v in variants if fixed_capacity(v) is not None)
    if len(fixed) < 2:
        return [], None
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    def scores(v: str) -> dict:
        key = f"{v}/{budget}"
        final = score_matrix(data[key]["evals"], layouts, "success_rate")
        auc = steady_scores(data, key, budget)[1]
        curves = any(data[key]["success_curve"])
        return {
            "iqm": stratified_bootstrap_ci(final, iqm, reps=reps),
            "mean": stratified_bootstrap_ci(final, mean_score, reps=reps),
            "auc": stratified_bootstrap_ci(auc, iqm, reps=reps) if len(auc) else None,
            "lost": unlearned_seeds(data, key, budget) if curves else None,
            "seeds": len(data[key]["evals"]),
            "first": first_goals(data, key),
        }

    def row(v: str, capacity: str, s: dict) -> str:
        if s["lost"] is None:
            lost = "n/a"
        else:
            lo, hi = wilson_interval(len(s["lost"]), s["seeds"])
            lost = f"{len(s['lost'])} of {s['seeds']} [{lo:.2f}, {hi:.2f}]"
        auc = fmt_ci(*s["auc"]) if s["auc"] else "n/a"
        first = ", ".join("never" if e is None else str(e) for e in s["first"])
        return (
            f"| {v} | {capacity} | {s['seeds']} | {fmt_ci(*s['iqm'])} | {fmt_ci(*s['mean'])} | {auc} | {lost} "
            f"| {first} |"
        )

    lines = [
        f"After {budget} episodes: final success over {len(layouts)} layouts (IQM and mean over seeds), the area "
        "under the success curve (training layout, IQM), each [95% CI], and the seeds that never learned "
        "(success 0 in every evaluation of the last 20% of training; the rate's 95% Wilson interval); last, how "
        "soon each seed found the goal: its first training episode (exploration on) that reached it, in seed order.",
        "",
        "| replay | capacity (transitions) | seeds | final success, IQM | final success, mean "
        "| area under the success curve | seeds that never learned | first goal in training (episode, per seed) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    rows = {v: scores(v) for _, v in fixed if data[f"{v}/{budget}"]["evals"]}
    lines += [row(v, str(c), rows[v]) for c, v in fixed if v in rows]
    grown = {}
    for v in ("vcep", "other"):
        if v in variants and data[f"{v}/{budget}"]["evals"]:
            cap = data[f"{v}/{budget}"]["capacity"]
            grown[v] = (scores(v), int(cap[0, 0]), int(cap[0, -1]))
            lines.append(row(f"DDPG-{v}", f"{grown[v][1]} to {grown[v][2]}", grown[v][0]))
    fig, ax = plt.subplots(figsize=(7, 4))
    caps = [c for c, v in fixed if v in rows]
    curves = (("iqm", "final success, IQM", "o-", "k"), ("mean", "final success, mean", "^:", "k"))
    curves += (("auc", "area under the curve", "s--", "0.5"),)
    for stat, name, style, shade in curves:
        points = [rows[v][stat] for c, v in fixed if v in rows]
        if any(p is None for p in points):
            continue
        est = np.array([p[0] for p in points])
        err = np.array([[p[0] - p[1] for p in points], [p[2] - p[0] for p in points]])
        ax.errorbar(caps, est, yerr=err, fmt=style, color=shade, capsize=3, label=f"fixed: {name}")
    top = max((s["iqm"][0] for s in rows.values()), default=math.nan)
    best = [fv for fv in rows if rows[fv]["iqm"][0] == top]
    best_text = (
        f"the best fixed capacity: {best[0]} ({fmt_ci(*rows[best[0]]['iqm'])})"
        if len(best) == 1
        else f"the fixed capacities tied best at IQM {top:.2f}: {', '.join(best)}"
    )
    for v, (s, first, last) in grown.items():
        est, lo, hi = s["iqm"]
        ax.axhspan(lo, hi, color=color(v), alpha=0.15)
        ax.axhline(est, color=color(v), label=f"DDPG-{v}: final success, IQM (capacity {first} to {last})")
        near = [fv for fv in rows if rows[fv]["iqm"][1] <= hi and rows[fv]["iqm"][2] >= lo]
        lines += [
            "",
            f"- DDPG-{v} (capacity {first} growing to {last}): final success {fmt_ci(est, lo, hi)} (IQM), "
            f"{fmt_ci(*s['mean'])} (mean); the fixed capacities whose IQM intervals overlap it: "
            f"{', '.join(near) or 'none'}; {best_text}.",
        ]
    counted = {**rows, **{f"DDPG-{v}": g[0] for v, g in grown.items()}}
    if all(s["lost"] is not None for s in counted.values()):
        lost = [f"{name} {len(s['lost'])} of {s['seeds']}" for name, s in counted.items()]
        lines += ["", f"- Seeds that never learned (success 0 over the last 20% of training): {', '.join(lost)}."]
    ax.set_xscale("log")
    ax.set_xlabel("fixed replay capacity (transitions)")
    ax.set_ylabel("success rate")
    ax.set_ylim(-0.05, 1.05)
    ax.set_title(f"Replay capacity sweep, {budget} episodes")
    ax.legend(fontsize=8)
    fig.tight_layout()
    path = out / f"capacity_sweep_{budget}.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return lines, path


def reference_table(
    references: dict[str, list[dict]],
    budgets: list[int],
    trained_on: tuple,
    held_out: tuple,
    reps: int,
    data: dict,
    variants: list[str],
) -> list[str]:
    """Final success of each reference learner at each budget it reached, on the training and
    held-out layouts (IQM over seeds, and the mean over seeds and layouts, which an IQM of 1.00
    can hide a failing seed or layout behind), the study's own `variants` (from `data`, all its
    seeds, the same evaluation) beside them."""
    lines = [
        "| learner | budget | seeds | success, training layout (IQM) | success, held-out layouts (IQM) "
        "| success, held-out layouts (mean) | wall per run (s) |",
        "|---|---|---|---|---|---|---|",
    ]

    def cells(evals: list[dict]) -> list[str]:
        return [
            fmt_ci(*stratified_bootstrap_ci(score_matrix(evals, lays, "success_rate"), stat, reps=reps))
            if lays
            else "n/a"
            for lays, stat in ((trained_on, iqm), (held_out, iqm), (held_out, mean_score))
        ]

    reached = sorted({int(b) for runs in references.values() for r in runs for b in r["evals"]} & set(budgets))
    for b in reached:
        for v in variants:
            evals = data[f"{v}/{b}"]["evals"]
            if evals:
                c = cells(evals)
                lines.append(f"| DDPG-{v} (this study) | {b} | {len(evals)} | {' | '.join(c)} | (lockstep groups) |")
        for name, runs in references.items():
            evals = [{"seed": r["seed"], **r["evals"][str(b)]} for r in runs if str(b) in r["evals"]]
            if evals:
                c = cells(evals)
                wall = np.mean([r["wall_s"] for r in runs])
                lines.append(f"| {name} | {b} | {len(evals)} | {' | '.join(c)} | {wall:.0f} |")
    return lines


def steady_table(data: dict, variants: list[str], budgets: list[int], reps: int) -> list[str]:
    """The steadier measures per variant and budget: success over the last 20% of the budget's
    curve evaluations, and the area under the success curve (IQM over seeds, 95% CIs), and the
    seeds that have not learned: success 0 in every evaluation of the last 20% (`unlearned_seeds`),
    which an IQM drops with the worst quarter of the seeds."""
    lines = [
        "| variant | budget | seeds | success, last 20% of training | area under the success curve "
        "| seeds at 0 over the last 20% |",
        "|---|---|---|---|---|---|",
    ]
    for b in budgets:
        for v in variants:
            last, auc = steady_scores(data, f"{v}/{b}", b)
            if not len(last):
                continue
            cells = [fmt_ci(*stratified_bootstrap_ci(x, iqm, reps=reps)) for x in (last, auc)]
            lost = unlearned_seeds(data, f"{v}/{b}", b)
            named = f" (seed {', '.join(map(str, lost))})" if lost else ""
            lines.append(f"| DDPG-{v} | {b} | {len(last)} | {cells[0]} | {cells[1]} | {len(lost)}{named} |")
    return lines if len(lines) > 2 else []


def learner_line(overrides: dict, preset: str | None = None) -> str:
    """One line of the report: what every job's learner sees, earns and is (from its Config)."""
    from vcep_mj.config import Config

    c = Config.from_dict({**Config().to_dict(), **overrides})
    sees = f"{c.n_rays} rays over +-{c.ray_angle_deg:g} degrees, the goal's distance and bearing"
    sees += ", the previous action" if c.previous_action else ""
    sees += ", the known map's shortest-path bearing (PathPlanning-v2's `path_guidance`)" if c.path_guidance else ""
    sees += f", the last {c.history} frames" if c.history > 1 else ""
    return (
        f"- Learner: preset `{preset or 'none'}` with the study's overrides (every job's `Config` is in its "
        f"job file): it sees {sees}; progress reward `{c.progress_metric}`; gamma {c.gamma:g}, networks "
        f"{'-'.join(map(str, c.hidden_sizes))}, batch {c.batch_size}, learning rates {c.actor_lr:g} / "
        f"{c.critic_lr:g}, tau {c.tau:g}"
        + (
            f", evaluations act with a Polyak average of the actor (tau {c.policy_average_tau:g})"
            if c.policy_average_tau
            else ""
        )
        + (f", a pre-tanh penalty {c.actor_pre_tanh_penalty:g} on the actor" if c.actor_pre_tanh_penalty else "")
        + f"; replay C0 {c.buffer_c0} (the fixed capacity of nature), "
        f"capacity gamma {c.capacity_gamma:g}; trained on `{c.layout}`."
    )


def baseline_evals(seeds: list[int], overrides: dict, guided: bool = False, cache: Path | None = None) -> list[dict]:
    """The scripted baseline (the paper's rules; with `guided`, the same rules steering to the known
    map's path bearing, `baseline.GUIDED_SENSORS`) under the same evaluation protocol, per seed.

    With `cache` (a JSON file, the study folder's `baselines.json`), a seed already evaluated under
    the same code fingerprint, study settings and sensors is read back instead of run again (the
    rules are deterministic: the same numbers, bit for bit; tests/test_study.py), and the new ones
    are added: a `--report-only` on a large suite then runs no episode (27 layouts x 20 episodes x
    5 seeds x 2 rule sets take minutes). A cache from other code is ignored and replaced."""
    from vcep_mj.baseline import GUIDED_SENSORS, SENSORS, ScriptedPolicy
    from vcep_mj.config import Config
    from vcep_mj.training import evaluate, make_env

    key = json.dumps({"overrides": overrides, "guided": guided}, sort_keys=True)
    code = code_fingerprint()
    stored: dict = {}
    if cache is not None and cache.exists():
        try:
            stored = json.loads(cache.read_text())
        except (OSError, ValueError):
            stored = {}  # unreadable: computed again and rewritten
        if not isinstance(stored, dict) or stored.get("code") != code or not isinstance(stored.get("runs"), dict):
            stored = {}
    done: dict = stored.get("runs", {}).get(key, {})
    cfg = Config.from_dict({**Config().to_dict(), **overrides})
    sensors = GUIDED_SENSORS if guided else SENSORS
    envs: dict = {}
    out = []
    for seed in seeds:
        if str(seed) in done:
            out.append(done[str(seed)])
            continue
        envs = envs or {layout: make_env(cfg, layout=layout, **sensors) for layout in cfg.eval_layouts}
        policy = ScriptedPolicy()
        row = {
            "seed": seed,
            **{lay: evaluate(e, policy, cfg.eval_episodes, seed, reset_policy=policy.reset) for lay, e in envs.items()},
        }
        done[str(seed)] = row
        out.append(row)
    if cache is not None and envs:  # something new was computed
        runs = {**stored.get("runs", {}), key: done}
        atomic_write_json(cache, {"code": code, "runs": runs}, indent=None)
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


BASELINE_LABELS = {
    "scripted_baseline": "scripted baseline",
    "scripted_baseline_path": "scripted baseline, path bearing",
}
"""The CSV name and the table label of each scripted baseline (`baseline_evals`)."""


def tables(
    data: dict,
    variants: list[str],
    budgets: list[int],
    layouts: tuple[str, ...],
    reps: int,
    baselines: dict[str, list[dict]],
):
    """Rows for the CSV and Markdown lines for one set of layouts; `baselines`: a scripted baseline's
    evaluations per seed under its CSV name (`BASELINE_LABELS`). Each metric is an IQM over seeds;
    the column `success, mean` (CSV `success_mean`) is the plain mean over seeds and layouts, which
    shows a failing seed or layout that an IQM of 1.00 drops with the worst quarter."""
    rows, lines = [], []
    head = "| variant | budget | seeds | " + " | ".join(METRICS) + " | success, mean | P(vcep > this), return |"
    lines += [head, "|" + "---|" * (len(METRICS) + 5)]

    def scores(evals: list[dict], row: dict) -> list[str]:
        cells = []
        stats = [(metric, metric, iqm) for metric in METRICS] + [("success_mean", "success_rate", mean_score)]
        for key, metric, stat in stats:
            est, lo, hi = stratified_bootstrap_ci(score_matrix(evals, layouts, metric), stat, reps=reps)
            row.update({key: est, f"{key}_lo": lo, f"{key}_hi": hi})
            cells.append(fmt_ci(est, lo, hi))
        return cells

    for name, baseline in baselines.items():
        row = {"variant": name, "budget": 0, "seeds": len(baseline), "layouts": " ".join(layouts)}
        cells = scores(baseline, row)
        lines.append(f"| {BASELINE_LABELS[name]} | (none) | {len(baseline)} | " + " | ".join(cells) + " | |")
        rows.append(row)
    for b in budgets:
        vcep_return = score_matrix(data[f"vcep/{b}"]["evals"], layouts, "return") if "vcep" in variants else None
        for v in variants:
            evals = data[f"{v}/{b}"]["evals"]
            if not evals:
                lines.append(f"| DDPG-{v} | {b} | 0 | " + " | ".join("n/a" for _ in range(len(METRICS) + 1)) + " | |")
                continue
            row = {"variant": v, "budget": b, "seeds": len(evals), "layouts": " ".join(layouts)}
            cells = scores(evals, row)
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
    present = {key.split("/")[0] for key in data}
    if "vcep" not in present:
        return out
    for b in budgets:
        v = scores("vcep", b)
        for other in ("nature", "other"):
            if other not in present:
                continue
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


def invocation_lines(log_path: Path, n_jobs: int | None = None) -> list[str]:
    """The recorded invocations that computed jobs under the current code, one line each. With
    `n_jobs` (the finished jobs reported), the newest invocations that together computed that many
    are listed and older ones summarised: each invocation computes only the jobs missing then, so
    those older ones' jobs were all computed again since (a study rerun under new settings)."""
    if not log_path.exists():
        return []
    code, records, bad = code_fingerprint(), [], 0
    for line in log_path.read_text().splitlines():
        try:
            r = json.loads(line)
            if not isinstance(r, dict):
                raise ValueError
        except ValueError:  # a line cut by a killed process
            bad += bool(line.strip())
            continue
        if r.get("code") == code:
            records.append(r)
    superseded = 0
    if n_jobs is not None:
        computed = 0
        for i in range(len(records) - 1, -1, -1):
            jobs_run = records[i].get("jobs_run")
            computed += jobs_run if isinstance(jobs_run, int) else 0
            if computed >= n_jobs:
                superseded, records = i, records[i:]
                break
    out = []
    for r in records:
        note = f" ({r['source']})" if r.get("source") else ""
        out.append(
            f"- Computed by: {r.get('date')}, `{r.get('command')}`: {r.get('jobs_run')} jobs in "
            f"{r.get('wall_min')} min on "
            f"{r.get('workers')} workers, groups of up to {r.get('group_size')} seeds "
            f"({r.get('machine')}){note}."
        )
    if superseded:
        out.append(
            f"- ({superseded} earlier invocation(s) under this code computed jobs that were all computed again since.)"
        )
    if bad:
        out.append(f"- ({bad} unreadable line(s) of {log_path.name} skipped.)")
    return out


def machine() -> str:
    """The machine that runs this process, as reports name it: architecture, cores, the CPU's model
    (`/proc/cpuinfo` where there is one) and torch's CPU capability (the SIMD its kernels use). Two
    hosts of one architecture can round differently, so the code fingerprint, which names only the
    architecture, cannot tell their results apart (README, Determinism); this line can."""
    import torch

    name = ""
    try:
        with open("/proc/cpuinfo") as f:
            name = next((line.split(":", 1)[1].strip() for line in f if line.startswith("model name")), "")
    except OSError:
        pass
    name = name or platform.processor() or "CPU unknown"
    return (
        f"{platform.machine()}, {os.cpu_count()} cores, {name}, "
        f"torch CPU capability {torch.backends.cpu.get_cpu_capability()}"
    )


def record_invocation(log_path: Path, command: str, jobs_run: int, wall_s: float, workers, group_size: int) -> None:
    """Append one line to `jobs/invocations.jsonl`: an invocation that computed jobs, and how long it took."""
    record = {
        "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
        "command": command,
        "jobs_run": jobs_run,
        "wall_min": round(wall_s / 60, 1),
        "workers": workers,
        "group_size": group_size,
        "machine": machine(),
        "code": code_fingerprint(),
    }
    append_line(log_path, json.dumps(record))


CODE_LINE = "- Code fingerprint: "
"""How a report's line naming its jobs' code begins; the index reads it to flag a stale report."""


def code_line(results: dict[str, dict]) -> str:
    """The report's line naming the code fingerprint its jobs were computed under
    (`plan.code_fingerprint`: what decides a job's numbers)."""
    codes = sorted({r.get("code", "?") for r in results.values()})
    return (
        f"{CODE_LINE}{', '.join(f'`{c}`' for c in codes) or 'none (no job finished)'} "
        "(`vcep_mj.study.plan.code_fingerprint`: the normalised code, models, layouts, library versions "
        "and machine that decide a job's numbers)."
    )


def stale_note(report_lines: list[str], code: str) -> list[str]:
    """A warning for the index when a report's jobs were not all computed under `code` (today's);
    empty when they were."""
    found = [line for line in report_lines if line.startswith(CODE_LINE)]
    named = re.findall(r"`([0-9a-f]{16})`", found[0]) if found else []
    if named == [code]:
        return []
    was = f"code {', '.join(named)}" if named else "code that the report does not name"
    return [
        f"> **Stale**: this report's jobs were computed under {was}; today's code fingerprint is "
        f"`{code}`. Its numbers describe that code; rerun the study (its command below, without "
        "`--report-only`) to compute them again.",
        "",
    ]


def settings_note(report_lines: list[str], study: str) -> list[str]:
    """A warning for the index when a shipped study's report names another learner than its study
    file gives today (its preset or overrides changed after the run; the code fingerprint does not
    see a preset file); empty when they agree, or for a report of no shipped study."""
    from vcep_mj.study.definition import load_study, study_names

    if study not in study_names():
        return []
    definition = load_study(study)
    today = learner_line(definition.run_overrides(), definition.preset)
    found = [line for line in report_lines if line.startswith("- Learner:")]
    if found == [today]:
        return []
    return [
        f"> **Stale settings**: this report's learner is not the one `{study}`'s study file gives today "
        f"(its preset or overrides changed since it ran). Today's: {today.removeprefix('- Learner: ')} "
        "Rerun the study (its command below, without `--report-only`) to compute it.",
        "",
    ]


def csv_text(rows: list[dict]) -> str:
    fields = sorted({k for r in rows for k in r}, key=lambda k: (k not in ("variant", "budget"), k))
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=fields)
    w.writeheader()
    w.writerows(rows)
    return buf.getvalue()


def write_report(
    out: Path,
    results: dict[str, dict],
    errors: dict[str, str],
    *,
    variants: list[str],
    seeds: list[int],
    budgets: list[int],
    overrides: dict,
    n_jobs: int,
    n_episodes: int,
    jobs_run: int,
    wall: float,
    workers,
    group_size: int,
    command: str,
    reps: int,
    report_path: Path | None = None,
    title: str = "the paper's comparison",
    references: dict[str, list[dict]] | None = None,
    reference_note: str | None = None,
    preset: str | None = None,
) -> str:
    """Figures, `results.csv` and `results.md` in the study folder `out` (and with `report_path`,
    the report and copies of its figures there too); returns the report's Markdown."""
    import matplotlib
    import torch

    from vcep_mj._mj import mujoco

    data = assemble(results, variants, seeds, budgets)
    figs = figures(data, variants, budgets, out)
    profile = profile_figure(data, variants, max(budgets), tuple(overrides.get("eval_layouts", EVAL_LAYOUTS)), out)
    figs += [profile] if profile is not None else []
    train_layout = overrides.get("layout", "default")
    eval_layouts = tuple(overrides.get("eval_layouts", EVAL_LAYOUTS))
    trained_on = tuple(lay for lay in eval_layouts if lay == train_layout)
    held_out = tuple(lay for lay in eval_layouts if lay != train_layout)
    cache = out / "baselines.json"  # the rules' evaluations, kept for the next report of this study
    baselines = {"scripted_baseline": baseline_evals(seeds, overrides, cache=cache)}
    if overrides.get("path_guidance"):  # the learner is told the path: so are these rules
        baselines["scripted_baseline_path"] = baseline_evals(seeds, overrides, guided=True, cache=cache)
    rows_train, md_train = tables(data, variants, budgets, trained_on, reps, baselines) if trained_on else ([], [])
    curve_columns, md_curve = training_table(data, variants, budgets, reps)
    for row in rows_train:
        row.update(curve_columns.get((row["variant"], row["budget"]), {}))
    rows_held, md_held = tables(data, variants, budgets, held_out, reps, baselines)
    atomic_write_text(out / "results.csv", csv_text(rows_train + rows_held))

    groups = result_groups(results)
    group_walls = [rs[0]["wall_s"] for rs in groups.values()]  # each group's wall time once
    lines = [
        f"# Replay capacity: {title}, with seeds and confidence intervals",
        "",
        f"Generated by `{command}`. Every number below comes from that command.",
        "",
        f"- Machine: {machine()}, {platform.platform()}; Python "
        f"{platform.python_version()}, mujoco {mujoco.__version__}, torch {torch.__version__}, numpy "
        f"{np.__version__}, matplotlib {matplotlib.__version__}.",
        f"- Study: variants {', '.join(variants)}; budgets {', '.join(map(str, budgets))} episodes; "
        f"seeds {seeds[0]}..{seeds[-1]}; {n_jobs} jobs, {n_episodes} training episodes "
        f"(prefix sharing: see `vcep_mj/study/plan.py`).",
        "- Wall time: "
        + (
            f"this invocation ran {jobs_run} jobs in {wall / 60:.1f} min on {workers} workers, up to "
            f"{group_size} seeds in lockstep per worker; "
            if jobs_run
            else "this invocation ran no job (it reports the stored ones; the runs that computed them: "
            "`Computed by`, below); "
        )
        + f"all {len(results)} finished jobs, in {len(group_walls)} groups, took {sum(group_walls) / 60:.1f} min "
        f"of worker time (per group {min(group_walls, default=0):.0f} to {max(group_walls, default=0):.0f} s), "
        f"{sum(group_walls) / 60 / (os.cpu_count() or 1):.1f} min on this machine's {os.cpu_count()} cores at best.",
        *invocation_lines(out / "jobs" / "invocations.jsonl", len(results)),
        code_line(results),
        f"- Evaluation: after the last training episode of each budget, {overrides['eval_episodes']} "
        "deterministic episodes (no exploration noise, start pose jittered per episode) per layout. "
        "Entries: interquartile mean over seeds [stratified-bootstrap 95% CI]; the last column is "
        "the probability that a vcep seed beats a seed of that variant on evaluation return. The "
        "scripted baseline (the paper's section II rules plus turning to the goal) runs the same "
        "evaluation episodes"
        + (
            "; so do the same rules turning to the path bearing instead (`baseline.GUIDED_SENSORS`), "
            "which the learner is told too."
            if "scripted_baseline_path" in baselines
            else "."
        ),
        learner_line(overrides, preset),
        "",
    ]
    if errors:
        lines += ["## Failed jobs", ""] + [f"- `{k}`: {v}" for k, v in sorted(errors.items())] + [""]

    def eval_return(v: str, b: int) -> np.ndarray:
        return score_matrix(data[f"{v}/{b}"]["evals"], trained_on or held_out, "return")

    none = ["- (needs vcep and another variant)"]
    lines += [f"## Verdict on the paper's claim ({'training layout' if trained_on else 'held-out layouts'})", ""]
    lines += ["The paper's measure: reward earned over the budget's training episodes (exploration on).", ""]
    lines += verdict(data, budgets, lambda v, b: training_reward(data, v, b), reps) or none
    lines += ["", "What was learned: return of the final deterministic evaluation.", ""]
    lines += verdict(data, budgets, eval_return, reps) or none
    steady = steady_table(data, variants, budgets, reps)
    if steady:
        lines += [
            "",
            "The steadier measure: success on the training layout over the last 20% of the budget (the mean "
            "of the evaluations there), not one snapshot. A seed at 0 there has not learned; the IQM drops it "
            "with the worst quarter of the seeds, so the steadier table below counts such seeds.",
            "",
        ]
        lines += verdict(data, budgets, lambda v, b: steady_scores(data, f"{v}/{b}", b)[0], reps) or none
    lines += ["", "## Reward during training (the paper's measure)", ""] + md_curve
    if steady:
        lines += ["", "## Steadier measures: success over training on the training layout", ""] + steady
    if trained_on:
        lines += ["", f"## Training layout (`{train_layout}`), final deterministic evaluation", ""] + md_train
    lines += ["", f"## Held-out layouts ({', '.join(held_out)}): does it generalise?", ""] + md_held
    sweep_lines, sweep_fig = capacity_sweep(data, variants, max(budgets), eval_layouts, reps, out)
    if sweep_lines:
        lines += ["", CAPACITY_HEADING, ""] + sweep_lines
        figs.append(sweep_fig)
    if references or reference_note:
        lines += ["", "## Reference learners (Stable-Baselines3; their own buffers, not in the verdict)", ""]
        if references:
            lines += reference_table(references, budgets, trained_on, held_out, reps, data, variants)
        lines += [f"- {reference_note}"] if reference_note else []
    lines += ["", "## Wall time per run", ""] + wall_table(groups)
    lines += ["", "## Figures", ""] + [f"![{f.stem}]({f.name})" for f in figs]
    report = "\n".join(lines) + "\n"
    atomic_write_text(out / "results.md", report)
    if report_path is not None:
        # The report and copies of its figures, side by side.
        fig_dir = report_path.parent / (report_path.stem.lower() + "_figures")
        fig_dir.mkdir(parents=True, exist_ok=True)
        for f in figs:
            shutil.copyfile(f, fig_dir / f.name)
        atomic_write_text(report_path, report.replace("](", f"]({fig_dir.name}/"))
    return report


def write_index(reports_dir: Path, index_path: Path) -> str:
    """`index_path` (docs/RESULTS.md): one section per study report `reports_dir/*.md` (as
    `--report` writes them), with its title, its wall-time and provenance lines, its verdicts and,
    for a capacity sweep, where vcep lands on it, linking to the report. Returns the Markdown."""
    order = {"paper": 0, "tuned": 1, "generalise": 2, "sweep": 3, "sweep_generalise": 4, "generalise_scaled": 5}
    found = [p for p in Path(reports_dir).glob("*.md") if p.resolve() != Path(index_path).resolve()]
    reports = sorted(found, key=lambda p: (order.get(p.stem, len(order)), p.stem))
    lines = [
        "# Results: the replay-capacity studies",
        "",
        "One report per study (`python scripts/compare.py --study NAME --report docs/results/NAME.md "
        "--index docs/RESULTS.md`, which also rewrites this index); below, each report's provenance and "
        "verdicts, copied from it.",
        "",
    ]
    code = code_fingerprint()
    for path in reports:
        text = path.read_text().splitlines()
        title = text[0].lstrip("# ").strip() if text else path.stem
        rel = os.path.relpath(path, index_path.parent)
        lines += [f"## [{path.stem}]({rel}): {title}", ""]
        lines += stale_note(text, code) + settings_note(text, path.stem)
        lines += [line for line in text if line.startswith(("Generated by", "- Wall time", "- Computed by", CODE_LINE))]
        verdicts, inside = [], None
        for line in text:
            if line.startswith("## "):
                inside = "verdict" if line.startswith("## Verdict") else None
                if line.startswith(CAPACITY_HEADING):
                    inside = "capacity"
                    while verdicts and not verdicts[-1].strip():
                        verdicts.pop()
                    verdicts += ["", "Where vcep lands on the capacity sweep (every capacity: the report's table):", ""]
                continue
            if inside == "verdict" or (inside == "capacity" and line.startswith("- ")):
                verdicts.append(line)
        while verdicts and not verdicts[0].strip():
            verdicts.pop(0)
        lines += ["", *verdicts, ""] if verdicts else [""]
    index = "\n".join(lines).rstrip() + "\n"
    atomic_write_text(index_path, index)
    return index
