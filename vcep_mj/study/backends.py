"""How a study's jobs run: local `spawn` processes or Ray tasks, and `run_study`, which skips the
jobs already done.

Each job writes one JSON file into `<study>/jobs/` atomically; a study that is started again skips
the jobs already done (under the same code fingerprint and job definition). A group that fails is
retried once, then each of its jobs is reported with the error: the report lists them, nothing is
dropped silently. Not part of the code fingerprint: nothing here changes a job's numbers.
"""

from __future__ import annotations

import dataclasses
import json
import os
import time
import traceback
from collections.abc import Callable
from pathlib import Path
from typing import Any

from vcep_mj.errors import VcepError
from vcep_mj.fileio import atomic_write_json
from vcep_mj.study.plan import Job, checkpoint_path, code_fingerprint, group_jobs, group_work
from vcep_mj.study.worker import run_group


class StudyLockedError(VcepError):
    """Another process holds the study folder's lock."""


class LocalBackend:
    """`spawn` worker processes, one per core by default (MuJoCo's GL contexts must not be forked)."""

    def __init__(self, workers: int | None = None) -> None:
        self.workers = workers or os.cpu_count() or 1

    def run(
        self, groups: list[list[Job]], study_dir: Path, on_done: Callable[[str, dict | None, str | None], None]
    ) -> None:
        import multiprocessing as mp
        from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait

        pending = dict(enumerate(groups))
        attempts: dict[int, int] = {}
        with ProcessPoolExecutor(self.workers, mp_context=mp.get_context("spawn")) as pool:
            running: dict[Any, int] = {}

            def launch() -> None:
                for g in sorted((g for g in pending if _ready(pending[g])), key=lambda g: -group_work(pending[g])):
                    attempts[g] = attempts.get(g, 0) + 1
                    group = [dataclasses.asdict(j) for j in pending.pop(g)]
                    running[pool.submit(run_group, group, str(study_dir))] = g

            launch()
            while running:
                # Not only when a group finishes: a branch group is ready as soon as the checkpoints
                # it starts from are written, which is part-way through its chains' group.
                done, _ = wait(list(running), timeout=READY_POLL_S, return_when=FIRST_COMPLETED)
                for future in done:
                    g = running.pop(future)
                    try:
                        for result in future.result():
                            on_done(result["job"]["job_id"], result, None)
                    except Exception as err:  # retried once, then reported
                        message = "".join(traceback.format_exception_only(type(err), err)).strip()
                        if attempts[g] < 2:
                            pending[g] = groups[g]
                        else:
                            for job in groups[g]:
                                on_done(job.job_id, None, message)
                launch()
            _never_started(pending, on_done)


READY_POLL_S = 5.0
"""How often a backend looks for branch groups whose start checkpoints have appeared while other
groups run (a study of 2000-episode chains waits at most this long, not for a whole group)."""


def _ready(group: list[Job]) -> bool:
    """Whether the nature checkpoints a group branches from exist yet."""
    return all(j.start_checkpoint is None or Path(j.start_checkpoint).exists() for j in group)


def _never_started(pending: dict[int, list[Job]], on_done) -> None:
    for group in pending.values():
        for job in group:
            on_done(job.job_id, None, "not run: the nature checkpoint it branches from was not written")


class RayBackend:
    """The same groups as Ray tasks on a cluster (`ray start --head`; `--address <head>:6379`)."""

    def __init__(self, address: str | None = None, num_cpus: int | None = None) -> None:
        self.address, self.num_cpus = address, num_cpus

    def run(self, groups: list[list[Job]], study_dir: Path, on_done) -> None:
        try:
            import ray
        except ImportError:
            raise RuntimeError("the ray backend needs Ray: pip install -e '.[ray]'") from None
        if not ray.is_initialized():
            if self.address:
                ray.init(address=self.address)
            else:
                ray.init(num_cpus=self.num_cpus)
        remote = ray.remote(num_cpus=1, max_retries=1, retry_exceptions=True)(run_group)
        pending = dict(enumerate(groups))
        running: dict[Any, int] = {}
        while pending or running:
            for g in sorted((g for g in pending if _ready(pending[g])), key=lambda g: -group_work(pending[g])):
                running[remote.remote([dataclasses.asdict(j) for j in pending.pop(g)], str(study_dir))] = g
            if not running:
                _never_started(pending, on_done)
                return
            done, _ = ray.wait(list(running), num_returns=1, timeout=READY_POLL_S)
            if not done:
                continue
            g = running.pop(done[0])
            try:
                for result in ray.get(done[0]):
                    on_done(result["job"]["job_id"], result, None)
            except Exception as err:
                for job in groups[g]:
                    on_done(job.job_id, None, f"{type(err).__name__}: {err}")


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
        try:
            result = json.loads(path.read_text())
            if not isinstance(result, dict) or not {"job", "code", "curve", "evals"} <= set(result):
                raise ValueError("not a job result")
        except ValueError as err:  # truncated, empty or malformed (json.JSONDecodeError is a ValueError)
            log(f"{job.job_id}: {path.name} is unreadable ({err}); it will be run again")
            continue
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
    group_size: int = 1,
) -> tuple[dict[str, dict], dict[str, str]]:
    """Run the jobs not already done, in groups of up to `group_size` seeds trained in lockstep;
    returns (results by job id, errors by job id)."""
    job_dir = Path(study_dir) / "jobs"
    job_dir.mkdir(parents=True, exist_ok=True)
    with StudyLock(Path(study_dir), log):
        return _run_study(study_dir, jobs, backend, log, group_size)


def _run_study(study_dir, jobs, backend, log, group_size):
    job_dir = Path(study_dir) / "jobs"
    results: dict[str, dict] = load_done(study_dir, jobs, log)
    errors: dict[str, str] = {}
    _redo_lost_checkpoints(jobs, results, log)
    todo = [job for job in jobs if job.job_id not in results]
    if results:
        log(f"{len(results)} jobs already done, {len(todo)} to run")
    # A job that runs again rewrites its checkpoints; until it does, older files of the same names
    # (from other code or an interrupted study) must not start the branches that wait for them.
    for job in todo:
        for episode in job.checkpoint_at:
            checkpoint_path(Path(study_dir), job.variant, job.seed, episode).unlink(missing_ok=True)
    t0 = time.perf_counter()

    def on_done(job_id: str, result: dict | None, error: str | None) -> None:
        if result is not None:
            atomic_write_json(job_dir / f"{job_id}.json", result, indent=None)
            results[job_id] = result
            log(
                f"[{len(results)}/{len(jobs)}] {job_id}: {result['wall_s']:.0f} s "
                f"(group of {len(result.get('group', [job_id]))}), "
                f"{result['env_steps']} steps ({time.perf_counter() - t0:.0f} s in all)"
            )
        else:
            errors[job_id] = error or "unknown error"
            log(f"FAILED {job_id}: {error}")

    if todo:
        backend.run(plan_groups(todo, group_size, getattr(backend, "workers", 1)), Path(study_dir), on_done)
    return results, errors


def plan_groups(jobs: list[Job], group_size: int, workers: int) -> list[list[Job]]:
    """`plan.group_jobs`, with the jobs that can start at once (the chains: no start checkpoint)
    spread over at least `workers` groups where groups of `group_size` would leave workers idle:
    5 seeds of nature and vcep chains make one group of 10 at the default size, which trains on one
    core while the branches wait for it; two groups of 5 use both. The branches keep `group_size`
    (each starts once the checkpoints it branches from are written). Grouping changes no job's
    numbers (lockstep agents compute what they would alone: tests/test_training.py)."""
    starters = [j for j in jobs if j.start_checkpoint is None]
    later = [j for j in jobs if j.start_checkpoint is not None]
    size = group_size
    if starters and len(group_jobs(starters, group_size)) < workers:
        size = min(group_size, max(1, -(-len(starters) // workers)))  # ceil(len / workers)
    return group_jobs(starters, size) + group_jobs(later, group_size)


def _redo_lost_checkpoints(jobs: list[Job], results: dict[str, dict], log: Callable[[str], None]) -> None:
    """A branch that still has to run needs its chain's checkpoint: where that file is missing or
    unreadable, the chain (deterministic) runs again to write it."""
    from vcep_mj.checkpoint import check, read_file
    from vcep_mj.errors import CheckpointError

    for job in jobs:
        if job.job_id in results or job.start_checkpoint is None:
            continue
        chain = f"nature_seed{job.seed}"
        if chain not in results:
            continue
        try:
            check(read_file(job.start_checkpoint))
        except CheckpointError as err:
            log(f"{job.job_id} needs {err}; {chain} runs again to write it")
            del results[chain]


class StudyLock:
    """One study folder, one `compare.py` at a time: `jobs/.lock` holds the holder's pid, host and
    start time. A second invocation gets a StudyLockedError; a lock whose process is gone (same
    host, pid not running) is taken over, with a note."""

    def __init__(self, study_dir: Path, log: Callable[[str], None] = print) -> None:
        self.path, self.log = Path(study_dir) / "jobs" / ".lock", log

    def __enter__(self) -> StudyLock:
        import socket

        me = {"pid": os.getpid(), "host": socket.gethostname(), "started": time.strftime("%Y-%m-%d %H:%M:%S")}
        for _ in range(2):
            try:
                fd = os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
            except FileExistsError:
                holder = self._holder()
                if holder.get("host") == me["host"] and not _alive(holder.get("pid")):
                    self.log(f"note: taking over the stale lock of pid {holder.get('pid')} (no longer running)")
                    self.path.unlink(missing_ok=True)
                    continue
                raise StudyLockedError(
                    f"study folder {str(self.path.parent.parent)!r} is in use by pid {holder.get('pid')} on "
                    f"{holder.get('host')} since {holder.get('started')}; wait for it to finish (or, if that "
                    f"process is gone, remove {str(self.path)!r})"
                ) from None
            with os.fdopen(fd, "w") as f:
                f.write(json.dumps(me))
            return self
        raise StudyLockedError(f"could not take the lock {str(self.path)!r}")

    def __exit__(self, *exc: object) -> None:
        self.path.unlink(missing_ok=True)

    def _holder(self) -> dict:
        try:
            holder = json.loads(self.path.read_text())
            return holder if isinstance(holder, dict) else {}
        except (OSError, ValueError):
            return {}  # half-written by a process killed at once: stale too, unless it is alive


def _alive(pid: object) -> bool:
    if not isinstance(pid, int) or pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True
