"""A worker's job: train a group of jobs that differ only in seed as one stacked `DDPG`, evaluate
each at its budgets, and return one result per job. Part of the code fingerprint (`plan._CODE_FILES`).
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path

from vcep_mj.study.plan import Job, checkpoint_path, code_fingerprint, job_config


def run_job(job_dict: dict, study_dir: str) -> dict:
    """Train one job alone (a group of one)."""
    return run_group([job_dict], study_dir)[0]


def run_group(job_dicts: list[dict], study_dir: str) -> list[dict]:
    """Train a group of jobs over the same episodes (variants and seeds may differ), in lockstep,
    and evaluate each at its budgets; one result per job. Runs in a worker process."""

    import torch

    from vcep_mj.checkpoint import read_file
    from vcep_mj.ddpg import DDPG
    from vcep_mj.nets import StackedMLP
    from vcep_mj.training import env_dims, evaluate_policies, train_episodes, training_envs

    code = code_fingerprint()  # the code that runs, read before it runs
    jobs = [Job(**d) for d in job_dicts]
    first, last = jobs[0].first_episode, jobs[0].last_episode
    if any((j.first_episode, j.last_episode) != (first, last) for j in jobs):
        raise ValueError("a group's jobs must cover the same episodes")
    cfgs = [job_config(j) for j in jobs]
    t0 = time.perf_counter()
    envs = training_envs(cfgs)
    obs_dim, act_dim = env_dims(envs)
    agent = DDPG(obs_dim, act_dim, cfgs)  # the group's agents, stacked
    for k, job in enumerate(jobs):
        if job.start_checkpoint:
            agent.load_state_dict(read_file(job.start_checkpoint), k)  # nature's state, other's schedule
            if agent.members[k].episode != job.first_episode - 1:
                raise RuntimeError(
                    f"checkpoint {job.start_checkpoint} is at episode {agent.members[k].episode}, "
                    f"not {job.first_episode - 1}"
                )
    # Evaluations: a snapshot of the policy when an agent reaches the episode; all of them run
    # after training, stepped together (`evaluate_policies`: the numbers of evaluating then).
    snapshots: list[tuple[int, str, str, StackedMLP]] = []  # (job, "curve" or a layout, episode, policy)
    keys = ("episode", "return", "success", "collisions", "capacity", "steps")
    curves: list[dict[str, list]] = [{key: [] for key in keys} for _ in jobs]

    def on_episode(k: int, s) -> None:
        job = jobs[k]
        values = (s.episode, s.episode_return, int(s.success), s.collisions, s.capacity, s.steps)
        for key, value in zip(keys, values, strict=True):
            curves[k][key].append(value)
        if s.episode in job.checkpoint_at:
            path = checkpoint_path(Path(study_dir), job.variant, job.seed, s.episode)
            path.parent.mkdir(parents=True, exist_ok=True)
            agent.save(path, k=k)
        if s.episode in job.curve_at or s.episode in job.eval_at:
            policy = agent.policy_net.select(torch.tensor([k]))
            if s.episode in job.curve_at:
                snapshots.append((k, "curve", str(s.episode), policy))
            if s.episode in job.eval_at:
                snapshots.extend((k, layout, str(s.episode), policy) for layout in cfgs[k].eval_layouts)

    label = jobs[0].job_id if len(jobs) == 1 else f"{jobs[0].job_id} and {len(jobs) - 1} more jobs"

    def on_episode_with_progress(k: int, s) -> None:
        on_episode(k, s)
        if k == 0 and (s.episode % 100 == 0 or s.episode == last):
            print(f"  {label}: episode {s.episode} of {first}..{last}, {time.perf_counter() - t0:.0f} s", flush=True)

    train_episodes(envs, agent, first, last, on_episode_with_progress)
    curve_evals: list[dict[str, dict]] = [{} for _ in jobs]
    evals: list[dict[str, dict]] = [{} for _ in jobs]
    if snapshots:
        summaries = evaluate_policies(
            cfgs[0],
            StackedMLP.stack([policy for *_, policy in snapshots]),
            [cfgs[k].layout if where == "curve" else where for k, where, _, _ in snapshots],
            [cfgs[k].seed for k, *_ in snapshots],
            cfgs[0].eval_episodes,
        )
        for (k, where, episode, _), summary in zip(snapshots, summaries, strict=True):
            if where == "curve":
                curve_evals[k][episode] = summary
            else:
                evals[k].setdefault(episode, {})[where] = summary
    wall = time.perf_counter() - t0
    ids = [j.job_id for j in jobs]
    return [
        {
            "job": dataclasses.asdict(job),
            "code": code,
            "curve": curves[k],
            "evals": evals[k],
            "curve_evals": curve_evals[k],
            "wall_s": wall,  # the group's: its jobs ran together
            "group": ids,
            "env_steps": int(sum(curves[k]["steps"])),
        }
        for k, job in enumerate(jobs)
    ]
