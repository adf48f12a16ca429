"""The paper's experiment as a study: three variants, several episode budgets, many seeds.

Work plan (only the work that is needed):
- `nature` and `vcep` do not depend on the budget, so one run per seed of the largest budget holds
  all the smaller ones as prefixes: it is evaluated when it passes each budget.
- `other` switches at half its budget, and before the switch it is `nature` exactly (same seed,
  same capacity C0, same batch, same noise, same episodes). So the `other` run of budget B starts
  from the `nature` checkpoint after B/2 episodes and trains only the remaining B/2 episodes with
  the doubled capacity. `tests/test_study.py` checks that this equals an `other` run from scratch.
Per seed that is 2 max(B) + sum(B)/2 episodes instead of 2 max(B) + 2 sum(B)... (3 x 5100 = 15,300
for the paper's budgets, against 6,550 here).

Jobs that differ only in their seed run as one group in one worker process (`group_jobs`): the
group's agents step their envs together and share one batched forward pass and one stacked update
per env step (`vcep_mj.training.train_lockstep`). On the default 64-64 networks that is 1.6x the
throughput of one seed at a time (`scripts/bench_lockstep.py`), and each agent computes exactly what
it would alone: `tests/test_training.py` checks that bit for bit.

This module is what decides a job's numbers, and is part of the code fingerprint stored with
every result; how jobs are run (local processes, Ray) is `vcep_mj.backends`, reading the results
is `vcep_mj.results`.
"""

from __future__ import annotations

import dataclasses
import json
import time
from dataclasses import dataclass, field
from pathlib import Path

from vcep_mj.config import Config

PAPER_BUDGETS = (100, 500, 1000, 1500, 2000)
# The files whose contents decide a job's numbers; a finished job is reused only under the same ones.
# (vcep_mj/backends.py and vcep_mj/results.py run and read jobs: they are not among them.)
_CODE_FILES = (
    "env.py",
    "layouts.py",
    "baseline.py",
    "buffer.py",
    "nets.py",
    "ddpg.py",
    "training.py",
    "config.py",
    "study.py",
)


def code_fingerprint() -> str:
    """SHA-256 over the training code and the MJCF models (stored with every job result)."""
    import hashlib

    root = Path(__file__).resolve().parent
    h = hashlib.sha256()
    for path in [root / name for name in _CODE_FILES] + sorted((root.parent / "models").glob("*.xml")):
        h.update(path.name.encode())
        h.update(path.read_bytes())
    return h.hexdigest()[:16]


EVAL_LAYOUTS = ("default", "heldout_cluttered", "heldout_mirror")


@dataclass
class Job:
    """One training segment: a chain (`nature`/`vcep` from scratch) or an `other` branch."""

    job_id: str
    variant: str
    seed: int
    first_episode: int  # 1 for a chain; B/2 + 1 for a branch
    last_episode: int
    eval_at: list[int]
    checkpoint_at: list[int] = field(default_factory=list)
    start_checkpoint: str | None = None  # branch: the nature checkpoint after first_episode - 1
    budget: int | None = None  # branch: its budget (sets the switch episode)
    config: dict = field(default_factory=dict)  # Config overrides shared by the study


def plan(variants: list[str], seeds: list[int], budgets: list[int], overrides: dict, study_dir: Path) -> list[Job]:
    """The jobs of a study; `other` jobs depend on the `nature` chain of their seed."""
    budgets = sorted(set(budgets))
    top = budgets[-1]
    jobs = []
    need_nature = "nature" in variants or "other" in variants
    for seed in seeds:
        if need_nature:
            branch_points = sorted({b // 2 for b in budgets if b // 2 >= 1}) if "other" in variants else []
            jobs.append(
                Job(
                    f"nature_seed{seed}",
                    "nature",
                    seed,
                    1,
                    top,
                    budgets if "nature" in variants else [],
                    checkpoint_at=branch_points,
                    config=overrides,
                )
            )
        if "vcep" in variants:
            jobs.append(Job(f"vcep_seed{seed}", "vcep", seed, 1, top, budgets, config=overrides))
        if "other" in variants:
            for b in budgets:
                half = b // 2
                start = None if half < 1 else str(checkpoint_path(study_dir, "nature", seed, half))
                jobs.append(
                    Job(
                        f"other_b{b}_seed{seed}",
                        "other",
                        seed,
                        half + 1 if start else 1,
                        b,
                        [b],
                        start_checkpoint=start,
                        budget=b,
                        config=overrides,
                    )
                )
    return jobs


def checkpoint_path(study_dir: Path, variant: str, seed: int, episode: int) -> Path:
    return Path(study_dir) / "checkpoints" / f"{variant}_seed{seed}_episode{episode:06d}.pt"


def job_config(job: Job) -> Config:
    values = {**job.config, "variant": job.variant, "seed": job.seed}
    if job.variant == "other":
        values["episodes"] = job.budget  # the switch at half the budget follows from this
        values["other_switch_episode"] = None
    else:
        values["episodes"] = job.last_episode
    return Config.from_dict({**Config().to_dict(), **values})


def group_jobs(jobs: list[Job], size: int) -> list[list[Job]]:
    """Jobs that differ only in their seed, in groups of at most `size`: each group trains in one
    process, its agents in lockstep (`vcep_mj.training.train_lockstep`)."""
    if int(size) != size or size < 1:
        raise ValueError(f"group size must be an integer >= 1, got {size!r}")
    kinds: dict[str, list[Job]] = {}
    for job in jobs:
        key = {k: v for k, v in dataclasses.asdict(job).items() if k not in ("job_id", "seed", "start_checkpoint")}
        kinds.setdefault(json.dumps(key, sort_keys=True), []).append(job)
    return [same[i : i + size] for same in kinds.values() for i in range(0, len(same), size)]


def group_work(group: list[Job]) -> int:
    """Training episodes of a group, to start the longest groups first."""
    return sum(j.last_episode - j.first_episode + 1 for j in group)


def run_job(job_dict: dict, study_dir: str) -> dict:
    """Train one job alone (a group of one)."""
    return run_group([job_dict], study_dir)[0]


def run_group(job_dicts: list[dict], study_dir: str) -> list[dict]:
    """Train a group of jobs that differ only in seed, in lockstep, and evaluate each at its
    budgets; one result per job. Runs in a worker process."""
    import torch

    from vcep_mj.buffer import safe_torch_load
    from vcep_mj.ddpg import DDPG
    from vcep_mj.training import evaluate, make_env, train_lockstep

    code = code_fingerprint()  # the code that runs, read before it runs
    jobs = [Job(**d) for d in job_dicts]
    first, last = jobs[0].first_episode, jobs[0].last_episode
    if any((j.first_episode, j.last_episode) != (first, last) for j in jobs):
        raise ValueError("a group's jobs must cover the same episodes")
    cfgs = [job_config(j) for j in jobs]
    torch.set_num_threads(max(1, cfgs[0].torch_threads))
    t0 = time.perf_counter()
    envs = [make_env(cfg) for cfg in cfgs]
    obs_dim, act_dim = envs[0].observation_space.shape[0], envs[0].action_space.shape[0]
    agents = [DDPG(obs_dim, act_dim, cfg) for cfg in cfgs]
    for job, agent in zip(jobs, agents, strict=True):
        if job.start_checkpoint:
            agent.load_state_dict(safe_torch_load(job.start_checkpoint))  # nature's state, other's schedule
            if agent.episode != job.first_episode - 1:
                raise RuntimeError(
                    f"checkpoint {job.start_checkpoint} is at episode {agent.episode}, not {job.first_episode - 1}"
                )
    # Evaluation resets every episode from its own seed, so the group can share these envs.
    eval_envs = {layout: make_env(cfgs[0], layout=layout) for layout in cfgs[0].eval_layouts}
    keys = ("episode", "return", "success", "collisions", "capacity", "steps")
    curves: list[dict[str, list]] = [{key: [] for key in keys} for _ in jobs]
    evals: list[dict[str, dict]] = [{} for _ in jobs]

    def on_episode(k: int, s) -> None:
        job, agent = jobs[k], agents[k]
        values = (s.episode, s.episode_return, int(s.success), s.collisions, s.capacity, s.steps)
        for key, value in zip(keys, values, strict=True):
            curves[k][key].append(value)
        if s.episode in job.checkpoint_at:
            path = checkpoint_path(Path(study_dir), job.variant, job.seed, s.episode)
            path.parent.mkdir(parents=True, exist_ok=True)
            agent.save(path)
        if s.episode in job.eval_at:
            evals[k][str(s.episode)] = {
                layout: evaluate(e, agent.act, cfgs[k].eval_episodes, cfgs[k].seed) for layout, e in eval_envs.items()
            }

    label = jobs[0].job_id if len(jobs) == 1 else f"{jobs[0].job_id} and {len(jobs) - 1} more seeds"

    def on_episode_with_progress(k: int, s) -> None:
        on_episode(k, s)
        if k == 0 and (s.episode % 100 == 0 or s.episode == last):
            print(f"  {label}: episode {s.episode} of {first}..{last}, {time.perf_counter() - t0:.0f} s", flush=True)

    train_lockstep(envs, agents, first, last, on_episode_with_progress)
    wall = time.perf_counter() - t0
    ids = [j.job_id for j in jobs]
    return [
        {
            "job": dataclasses.asdict(job),
            "code": code,
            "curve": curves[k],
            "evals": evals[k],
            "wall_s": wall,  # the group's: its jobs ran together
            "group": ids,
            "env_steps": int(sum(curves[k]["steps"])),
        }
        for k, job in enumerate(jobs)
    ]
