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

Each job writes one JSON file into `<study>/jobs/` atomically; a study that is started again skips
the jobs already done. A job that fails is retried once, then reported with its error: the report
lists it, nothing is dropped silently.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from vcep_mj.config import Config

PAPER_BUDGETS = (100, 500, 1000, 1500, 2000)
# The files whose contents decide a job's numbers; a finished job is reused only under the same ones.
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
                start = None if half < 1 else str(_checkpoint_path(study_dir, "nature", seed, half))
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


def _checkpoint_path(study_dir: Path, variant: str, seed: int, episode: int) -> Path:
    return Path(study_dir) / "checkpoints" / f"{variant}_seed{seed}_episode{episode:06d}.pt"


def job_config(job: Job) -> Config:
    values = {**job.config, "variant": job.variant, "seed": job.seed}
    if job.variant == "other":
        values["episodes"] = job.budget  # the switch at half the budget follows from this
        values["other_switch_episode"] = None
    else:
        values["episodes"] = job.last_episode
    return Config.from_dict({**Config().to_dict(), **values})


def run_job(job_dict: dict, study_dir: str) -> dict:
    """Train one segment and evaluate it at its budgets. Runs in a worker process."""
    import torch

    from vcep_mj.ddpg import DDPG
    from vcep_mj.training import evaluate, make_env, train_episode

    job = Job(**job_dict)
    cfg = job_config(job)
    torch.set_num_threads(max(1, cfg.torch_threads))
    t0 = time.perf_counter()
    env = make_env(cfg)
    obs_dim, act_dim = env.observation_space.shape[0], env.action_space.shape[0]
    agent = DDPG(obs_dim, act_dim, cfg)
    if job.start_checkpoint:
        from vcep_mj.buffer import safe_torch_load

        state = safe_torch_load(job.start_checkpoint)
        agent.load_state_dict(state)  # the nature state; this agent's schedule is `other`'s
        if agent.episode != job.first_episode - 1:
            raise RuntimeError(
                f"checkpoint {job.start_checkpoint} is at episode {agent.episode}, not {job.first_episode - 1}"
            )
    eval_envs = {layout: make_env(cfg, layout=layout) for layout in cfg.eval_layouts}
    curve: dict[str, list] = {"episode": [], "return": [], "success": [], "collisions": [], "capacity": [], "steps": []}
    evals: dict[str, dict] = {}
    steps = 0
    for episode in range(job.first_episode, job.last_episode + 1):
        s = train_episode(env, agent, episode)
        steps += s.steps
        for key, value in (
            ("episode", episode),
            ("return", s.episode_return),
            ("success", int(s.success)),
            ("collisions", s.collisions),
            ("capacity", s.capacity),
            ("steps", s.steps),
        ):
            curve[key].append(value)
        if episode in job.checkpoint_at:
            path = _checkpoint_path(Path(study_dir), job.variant, job.seed, episode)
            path.parent.mkdir(parents=True, exist_ok=True)
            agent.save(path)
        if episode in job.eval_at:
            evals[str(episode)] = {
                layout: evaluate(e, agent.act, cfg.eval_episodes, cfg.seed) for layout, e in eval_envs.items()
            }
    return {
        "job": dataclasses.asdict(job),
        "code": code_fingerprint(),
        "curve": curve,
        "evals": evals,
        "wall_s": time.perf_counter() - t0,
        "env_steps": steps,
    }


def _write_json(path: Path, obj: Any) -> None:
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    tmp.write_text(json.dumps(obj, allow_nan=True))
    os.replace(tmp, path)


class LocalBackend:
    """`spawn` worker processes, one per core by default (MuJoCo's GL contexts must not be forked)."""

    def __init__(self, workers: int | None = None) -> None:
        self.workers = workers or os.cpu_count() or 1

    def run(self, jobs: list[Job], study_dir: Path, on_done: Callable[[str, dict | None, str | None], None]) -> None:
        import multiprocessing as mp
        from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait

        pending = {j.job_id: j for j in jobs}
        attempts: dict[str, int] = {}
        with ProcessPoolExecutor(self.workers, mp_context=mp.get_context("spawn")) as pool:
            running: dict[Any, str] = {}

            def ready(job: Job) -> bool:
                return job.start_checkpoint is None or Path(job.start_checkpoint).exists()

            def launch() -> None:
                for job_id, job in list(pending.items()):
                    if ready(job) and job_id not in running.values():
                        attempts[job_id] = attempts.get(job_id, 0) + 1
                        running[pool.submit(run_job, dataclasses.asdict(job), str(study_dir))] = job_id
                        del pending[job_id]

            launch()
            while running:
                done, _ = wait(list(running), return_when=FIRST_COMPLETED)
                for future in done:
                    job_id = running.pop(future)
                    try:
                        on_done(job_id, future.result(), None)
                    except Exception as err:  # retried once, then reported
                        message = "".join(traceback.format_exception_only(type(err), err)).strip()
                        if attempts[job_id] < 2:
                            pending[job_id] = next(j for j in jobs if j.job_id == job_id)
                        else:
                            on_done(job_id, None, message)
                launch()
            for job_id in pending:  # never started: their checkpoint never appeared
                on_done(job_id, None, "not run: the nature checkpoint it branches from was not written")


class RayBackend:
    """The same jobs as Ray tasks on a cluster (`ray start --head`; `--address <head>:6379`)."""

    def __init__(self, address: str | None = None, num_cpus: int | None = None) -> None:
        self.address, self.num_cpus = address, num_cpus

    def run(self, jobs: list[Job], study_dir: Path, on_done) -> None:
        try:
            import ray
        except ImportError:
            raise RuntimeError("the ray backend needs Ray: pip install -e '.[ray]'") from None
        if not ray.is_initialized():
            if self.address:
                ray.init(address=self.address)
            else:
                ray.init(num_cpus=self.num_cpus)
        remote = ray.remote(num_cpus=1, max_retries=1, retry_exceptions=True)(run_job)
        pending = {j.job_id: j for j in jobs}
        running: dict[Any, str] = {}
        while pending or running:
            for job_id, job in list(pending.items()):
                if job.start_checkpoint is None or Path(job.start_checkpoint).exists():
                    running[remote.remote(dataclasses.asdict(job), str(study_dir))] = job_id
                    del pending[job_id]
            if not running:
                for job_id in pending:
                    on_done(job_id, None, "not run: the nature checkpoint it branches from was not written")
                return
            done, _ = ray.wait(list(running), num_returns=1)
            job_id = running.pop(done[0])
            try:
                on_done(job_id, ray.get(done[0]), None)
            except Exception as err:
                on_done(job_id, None, f"{type(err).__name__}: {err}")


def _definition(job: dict) -> dict:
    """What decides a job's numbers (not where its start checkpoint happens to be stored)."""
    return {k: v for k, v in job.items() if k != "start_checkpoint"}


def _definition(job: dict) -> dict:
    """What decides a job's numbers (not where its start checkpoint happens to be stored)."""
    return {k: v for k, v in job.items() if k != "start_checkpoint"}


def load_done(study_dir: Path, jobs: list[Job], log: Callable[[str], None] = print) -> dict[str, dict]:
    """Results of the jobs that have finished under the current code and the same job definition;
    a result from other code or another definition is reported and not used."""
    job_dir = Path(study_dir) / "jobs"
    code = code_fingerprint()
    done = {}
    for job in jobs:
        path = job_dir / f"{job.job_id}.json"
        if not path.exists():
            continue
        result = json.loads(path.read_text())
        if result.get("code") != code:
            log(f"{job.job_id}: result from other code ({result.get('code')} != {code}); it will be run again")
        elif _definition(result["job"]) != _definition(dataclasses.asdict(job)):
            log(f"{job.job_id}: result of another job definition (other overrides?); it will be run again")
        else:
            done[job.job_id] = result
    return done


def run_study(
    study_dir: Path,
    jobs: list[Job],
    backend,
    log: Callable[[str], None] = print,
) -> tuple[dict[str, dict], dict[str, str]]:
    """Run the jobs not already done; returns (results by job id, errors by job id)."""
    job_dir = Path(study_dir) / "jobs"
    job_dir.mkdir(parents=True, exist_ok=True)
    results: dict[str, dict] = load_done(study_dir, jobs, log)
    errors: dict[str, str] = {}
    todo = [job for job in jobs if job.job_id not in results]
    if results:
        log(f"{len(results)} jobs already done, {len(todo)} to run")
    t0 = time.perf_counter()

    def on_done(job_id: str, result: dict | None, error: str | None) -> None:
        if result is not None:
            _write_json(job_dir / f"{job_id}.json", result)
            results[job_id] = result
            log(
                f"[{len(results)}/{len(jobs)}] {job_id}: {result['wall_s']:.0f} s, "
                f"{result['env_steps']} steps ({time.perf_counter() - t0:.0f} s in all)"
            )
        else:
            errors[job_id] = error or "unknown error"
            log(f"FAILED {job_id}: {error}")

    if todo:
        backend.run(todo, Path(study_dir), on_done)
    return results, errors


# ----------------------------------------------------------------------------------- analysis
def assemble(results: dict[str, dict], variants: list[str], seeds: list[int], budgets: list[int]) -> dict:
    """Per (variant, budget): training curves (seeds x episodes) and final evaluations per seed."""
    out: dict[str, dict] = {}
    for variant in variants:
        for b in sorted(budgets):
            curves, capacities, evals = [], [], []
            for seed in seeds:
                if variant == "other":
                    branch = results.get(f"other_b{b}_seed{seed}")
                    chain = results.get(f"nature_seed{seed}")
                    if branch is None or (branch["job"]["first_episode"] > 1 and chain is None):
                        continue
                    prefix = b // 2 if branch["job"]["first_episode"] > 1 else 0
                    ret = (chain["curve"]["return"][:prefix] if prefix else []) + branch["curve"]["return"]
                    cap = (chain["curve"]["capacity"][:prefix] if prefix else []) + branch["curve"]["capacity"]
                    ev = branch["evals"][str(b)]
                else:
                    chain = results.get(f"{variant}_seed{seed}")
                    if chain is None:
                        continue
                    ret, cap = chain["curve"]["return"][:b], chain["curve"]["capacity"][:b]
                    ev = chain["evals"][str(b)]
                curves.append(ret)
                capacities.append(cap)
                evals.append({"seed": seed, **ev})
            out[f"{variant}/{b}"] = {"returns": np.array(curves), "capacity": np.array(capacities), "evals": evals}
    return out


METRICS = ("success_rate", "return", "collisions", "spl")


def score_matrix(evals: list[dict], layouts: tuple[str, ...], metric: str) -> np.ndarray:
    """(seeds, layouts) matrix of one evaluation metric."""
    return np.array([[e[layout][metric] for layout in layouts] for e in evals], dtype=np.float64)


def fmt_ci(est: float, lo: float, hi: float, digits: int = 2) -> str:
    if any(math.isnan(v) for v in (est, lo, hi)):
        return "n/a"
    return f"{est:.{digits}f} [{lo:.{digits}f}, {hi:.{digits}f}]"
