"""A hyperparameter sweep: configurations (overrides of one base `Config`) x seeds, each seed of a
configuration trained as one stacked `DDPG` (lockstep), evaluated every `eval_every` episodes.

Finished configurations are kept as `<out>/jobs/<name>.json` (atomic), so a stopped sweep loses
none of them and a rerun does only what is missing (same definition); `summarise` turns the jobs
into a table. Tuning is done on training layouts only: held-out layouts are for measuring.
"""

from __future__ import annotations

import dataclasses
import json
import time
from pathlib import Path

import numpy as np

from vcep_mj.fileio import atomic_write_json, atomic_write_text

TUNED_3_RAYS = {
    "variant": "nature",
    "gamma": 0.99,
    "buffer_c0": 20000,
    "random_blocked_share": 0.5,
    "random_heading": True,
    "random_walls": [0, 2],
}
"""The `tuned` preset before it took PathPlanning-v1's sensors (three rays), written out: the base of
the stability sweep and of the observation ablation, whose stored jobs keep this definition."""


@dataclasses.dataclass
class SweepJob:
    """One configuration: `overrides` of `Config()` (the base plus `varied`), for each of `seeds`."""

    name: str
    overrides: dict
    seeds: list[int]
    varied: dict = dataclasses.field(default_factory=dict)  # what differs from the sweep's base
    layouts: str | None = None  # `layouts.layouts_digest` of the evaluation layouts, where files may change
    validation: dict | None = None
    """Validation worlds shared by every row: name -> the `random_*` settings of a `"random"` world
    evaluated under that name instead of (or beside) `eval_layouts`, so that rows that train on
    different worlds are measured on the same layouts (same seeds: the same draws)."""

    def definition(self) -> dict:
        """What a stored result must have been run with to count as this job (`layouts` and
        `validation` only if set)."""
        out = dataclasses.asdict(self)
        for name in ("layouts", "validation"):
            if out[name] is None:
                del out[name]
        return out


def run_sweep_job(job: dict, out: str) -> dict:
    """Train the seeds of one configuration in lockstep; the success curve of each seed."""
    from vcep_mj.config import Config
    from vcep_mj.ddpg import DDPG
    from vcep_mj.training import env_dims, evaluate, make_env, train_episodes, training_envs

    cfgs = [Config.from_dict({**job["overrides"], "seed": s}) for s in job["seeds"]]
    envs = training_envs(cfgs)
    if job.get("validation"):
        eval_envs = {
            name: make_env(Config.from_dict({**job["overrides"], **world}), layout="random")
            for name, world in job["validation"].items()
        }
    else:
        eval_envs = {layout: make_env(cfgs[0], layout=layout) for layout in cfgs[0].eval_layouts}
    agent = DDPG(*env_dims(envs), cfgs)
    curves: list[dict[str, list]] = [{"episode": [], "success": [], "return": []} for _ in cfgs]
    evals: list[list] = [[] for _ in cfgs]
    t0 = time.perf_counter()

    def on_episode(k: int, s) -> None:
        c = cfgs[k]
        curves[k]["episode"].append(s.episode)
        curves[k]["success"].append(int(s.success))
        curves[k]["return"].append(s.episode_return)
        if c.evaluates_at(s.episode):
            policy = agent.policy(k)
            row = {"episode": s.episode}
            for layout, env in eval_envs.items():
                row[layout] = evaluate(env, policy, c.eval_episodes, c.seed)["success_rate"]
            evals[k].append(row)

    train_episodes(envs, agent, 1, cfgs[0].episodes, on_episode)
    result = {"job": job, "evals": evals, "train": curves, "wall_s": time.perf_counter() - t0}
    path = Path(out) / "jobs" / f"{job['name']}.json"
    atomic_write_json(path, result, indent=None)
    return result


def finished_jobs(jobs: list[SweepJob], out: Path) -> dict[str, dict]:
    """The results in `<out>/jobs` of those `jobs` that are done with this very definition, by name."""
    done: dict[str, dict] = {}
    for job in jobs:
        path = out / "jobs" / f"{job.name}.json"
        try:
            result = json.loads(path.read_text()) if path.exists() else None
        except ValueError:
            result = None
        if isinstance(result, dict) and _same_job(result.get("job"), job.definition()):
            done[job.name] = result
    return done


def _same_job(stored: object, wanted: dict) -> bool:
    """Whether a stored job definition is `wanted`: the same fields, and overrides that make the same
    `Config` (a field added to `Config` later, at its default, leaves stored jobs valid: new settings
    are off by default)."""
    from vcep_mj.config import Config

    if not isinstance(stored, dict) or set(stored) != set(wanted):
        return False
    if any(stored[k] != wanted[k] for k in wanted if k != "overrides"):
        return False
    try:
        return Config.from_dict(stored["overrides"]).to_dict() == Config.from_dict(wanted["overrides"]).to_dict()
    except (ValueError, TypeError):
        return False


def run_sweep(jobs: list[SweepJob], out: Path, workers: int = 2, log=print) -> dict[str, dict]:
    """Run the jobs not already done (`spawn` workers); results by name."""
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor, as_completed

    (out / "jobs").mkdir(parents=True, exist_ok=True)
    done = finished_jobs(jobs, out)
    todo = [job for job in jobs if job.name not in done]
    log(f"{len(done)} configurations done, {len(todo)} to run")
    with ProcessPoolExecutor(workers, mp_context=mp.get_context("spawn")) as pool:
        futures = {pool.submit(run_sweep_job, j.definition(), str(out)): j.name for j in todo}
        for future in as_completed(futures):
            name = futures[future]
            done[name] = future.result()
            log(f"{name}: {done[name]['wall_s']:.0f} s")
    return done


def seed_scores(result: dict, layout: str | list[str] = "default", last: int = 3) -> list[dict]:
    """Per seed: final success (mean of the last `last` evaluations), area under the success curve
    (mean over all evaluations), the first episode at >= 0.95, and whether it fell below 0.80 after.
    Several layouts (validation worlds): an evaluation's success is their mean."""
    names = [layout] if isinstance(layout, str) else list(layout)
    out = []
    for evals in result["evals"]:
        episodes = [e["episode"] for e in evals]
        success = [float(np.mean([e[n] for n in names])) for e in evals]
        first = next((ep for ep, s in zip(episodes, success, strict=True) if s >= 0.95), None)
        after = [s for ep, s in zip(episodes, success, strict=True) if first is not None and ep > first]
        out.append(
            {
                "final": float(np.mean(success[-last:])),
                "auc": float(np.mean(success)),
                "first_095": first,
                "held": first is not None and min(after, default=1.0) >= 0.80,
            }
        )
    return out


def summarise(results: dict[str, dict], order: list[str], layout: str | list[str] = "default") -> list[str]:
    """A Markdown table: one row per configuration, means over seeds and each seed's final success."""
    lines = [
        "| configuration | overrides | seeds | final success | AUC | first >= 0.95 (episode) | held >= 0.80 after | "
        "final per seed | wall (s) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for name in order:
        if name not in results:
            continue
        r = results[name]
        scores = seed_scores(r, layout)
        firsts = [s["first_095"] for s in scores if s["first_095"] is not None]
        first = f"{np.median(firsts):.0f} ({len(firsts)}/{len(scores)} seeds)" if firsts else "never"
        overrides = ", ".join(f"{k}={v}" for k, v in r["job"].get("varied", {}).items())
        per_seed = " ".join(f"{s['final']:.2f}" for s in scores)
        lines.append(
            f"| {name} | {overrides or '(base)'} | {len(scores)} | {np.mean([s['final'] for s in scores]):.2f} | "
            f"{np.mean([s['auc'] for s in scores]):.2f} | {first} | "
            f"{sum(s['held'] for s in scores)}/{len(firsts) if firsts else 0} | "
            f"{per_seed} | {r['wall_s']:.0f} |"
        )
    return lines


def write_table(path: Path, header: list[str], lines: list[str]) -> None:
    atomic_write_text(path, "\n".join([*header, *lines]) + "\n")
