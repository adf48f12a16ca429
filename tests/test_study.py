"""The study: its work plan, prefix sharing, failure handling, and the --quick command end to end."""

from __future__ import annotations

import csv
import dataclasses
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from vcep_mj.study import Job, LocalBackend, checkpoint_path, group_jobs, plan, run_job, run_study
from vcep_mj.study.references import sb3_version
from vcep_mj.study.results import assemble

ROOT = Path(__file__).resolve().parent.parent
TINY = {"max_episode_steps": 40, "learning_starts": 60, "eval_episodes": 2, "buffer_c0": 100, "batch_size": 16,
        "hidden_sizes": [16, 16], "eval_layouts": ["default", "heldout_mirror"], "video": False}  # fmt: skip


def test_plan_shares_prefixes():
    jobs = {j.job_id: j for j in plan(["nature", "other", "vcep"], [0], [100, 500, 1000, 1500, 2000], {}, Path("s"))}
    assert jobs["nature_seed0"].last_episode == 2000 and jobs["nature_seed0"].checkpoint_at == [50, 250, 500, 750, 1000]
    assert jobs["vcep_seed0"].eval_at == [100, 500, 1000, 1500, 2000]
    assert (jobs["other_b500_seed0"].first_episode, jobs["other_b500_seed0"].last_episode) == (251, 500)
    total = sum(j.last_episode - j.first_episode + 1 for j in jobs.values())
    assert total == 2000 + 2000 + (100 + 500 + 1000 + 1500 + 2000) // 2


def test_group_jobs_groups_jobs_of_the_same_episodes_whatever_their_variant():
    jobs = plan(["nature", "other", "vcep"], [0, 1, 2], [4, 8], {}, Path("s"))
    groups = group_jobs(jobs, 4)
    # the 6 chains (nature and vcep, episodes 1..8) in groups of 4 and 2; each budget's 3 branches in one
    assert sorted(len(g) for g in groups) == [2, 3, 3, 4]
    for g in groups:
        assert len({(j.first_episode, j.last_episode) for j in g}) == 1
    assert {j.variant for j in groups[0]} == {"nature", "vcep"}
    assert sorted(j.job_id for g in groups for j in g) == sorted(j.job_id for j in jobs)


def test_chains_are_spread_over_the_workers_and_branches_keep_their_groups():
    from vcep_mj.study.backends import plan_groups

    jobs = plan(["nature", "other", "vcep"], list(range(5)), [500, 1000, 2000], {}, Path("s"))
    groups = plan_groups(jobs, 10, workers=2)
    chains = [g for g in groups if g[0].start_checkpoint is None]
    # 10 chains (nature and vcep of 5 seeds) would be one group of 10: two of 5 use both workers
    assert sorted(len(g) for g in chains) == [5, 5]
    assert sorted(len(g) for g in groups if g not in chains) == [5, 5, 5]  # a budget's 5 branches each
    assert sorted(j.job_id for g in groups for j in g) == sorted(j.job_id for j in jobs)
    # enough chains for every worker already (the paper study's 10 seeds): the groups of group_jobs
    ten = plan(["nature", "other", "vcep"], list(range(10)), [500, 1000], {}, Path("s"))
    assert plan_groups(ten, 10, workers=2) == group_jobs(
        [j for j in ten if j.start_checkpoint is None], 10
    ) + group_jobs([j for j in ten if j.start_checkpoint is not None], 10)
    assert sorted(len(g) for g in plan_groups(jobs, 10, workers=1)) == [5, 5, 5, 10]


def test_a_group_of_mixed_variants_equals_each_job_alone(tmp_path):
    jobs = plan(["nature", "vcep"], [0, 1], [5], {**TINY, "buffer_c0": 60}, tmp_path)
    results, errors = run_study(tmp_path, jobs, LocalBackend(workers=1), log=lambda *_: None, group_size=4)
    assert not errors and len(results["vcep_seed1"]["group"]) == 4
    for job in jobs:
        alone = run_job(dataclasses.asdict(job), str(tmp_path / "alone"))
        assert results[job.job_id]["curve"] == alone["curve"], job.job_id
        assert results[job.job_id]["evals"] == alone["evals"], job.job_id


def test_other_branched_from_nature_equals_other_from_scratch(tmp_path):
    # Two seeds in lockstep groups: the branch of each seed equals that seed's run from scratch, alone.
    jobs = plan(["nature", "other"], [0, 1], [6], TINY, tmp_path, curve_every=2)
    for seed in (0, 1):  # left by an older study: must not start the branches before nature rewrites them
        stale = checkpoint_path(tmp_path, "nature", seed, 3)
        stale.parent.mkdir(parents=True, exist_ok=True)
        stale.write_bytes(b"an older checkpoint")
    # one worker: with two, `plan_groups` would give each chain a worker of its own
    results, errors = run_study(tmp_path, jobs, LocalBackend(workers=1), log=lambda *_: None, group_size=2)
    assert not errors and results["nature_seed0"]["group"] == ["nature_seed0", "nature_seed1"]
    branched = assemble(results, ["other"], [0, 1], [6])["other/6"]
    for i, seed in enumerate((0, 1)):
        scratch_job = Job("other_scratch", "other", seed, 1, 6, [6], budget=6, config=TINY, curve_at=[2, 4, 6])
        scratch = run_job(dataclasses.asdict(scratch_job), str(tmp_path))
        # the success curve of the branch: its chain's evaluation before the switch, then its own
        assert branched["success_curve"][i] == {int(e): v["success_rate"] for e, v in scratch["curve_evals"].items()}
        assert sorted(branched["success_curve"][i]) == [2, 4, 6]
        np.testing.assert_array_equal(branched["returns"][i], scratch["curve"]["return"])
        np.testing.assert_array_equal(branched["capacity"][i], scratch["curve"]["capacity"])
        assert branched["capacity"][i].tolist() == [100, 100, 100, 200, 200, 200]
        assert {k: v for k, v in branched["evals"][i].items() if k != "seed"} == scratch["evals"]["6"]


def test_failed_job_is_retried_then_reported(tmp_path):
    junk = tmp_path / "junk.pt"
    junk.write_bytes(b"not a checkpoint")
    bad = Job("other_b6_seed0", "other", 0, 4, 6, [6], start_checkpoint=str(junk), budget=6, config=TINY)
    messages = []
    results, errors = run_study(tmp_path, [bad], LocalBackend(workers=1), log=messages.append)
    assert not results and "corrupt" in errors["other_b6_seed0"]
    assert any("FAILED other_b6_seed0" in m for m in messages)


def test_quick_study_writes_figures_tables_and_report(tmp_path):
    env = {**os.environ, "MUJOCO_GL": "egl"}
    out = tmp_path / "quick"
    cmd = [
        sys.executable,
        str(ROOT / "scripts" / "compare.py"),
        "--quick",
        "--out",
        str(out),
        "--report",
        str(tmp_path / "R.md"),
        "--index",
        str(tmp_path / "INDEX.md"),
    ]
    r = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    for name in ("reward_6.png", "reward_12.png", "capacity.png", "profile_12.png", "results.md", "results.csv"):
        assert (out / name).stat().st_size > 0, name
    with open(out / "results.csv") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == (3 * 2 + 1) * 2  # (variants x budgets + baseline) x (training, held-out layouts)
    assert {r["variant"] for r in rows} == {"nature", "other", "vcep", "scripted_baseline"}
    report = (tmp_path / "R.md").read_text()
    assert "Verdict" in report and "(r_figures/reward_6.png)" in report and "cores" in report
    assert (tmp_path / "r_figures" / "capacity.png").stat().st_size > 0
    # The index links the report and carries its verdicts, word for word.
    index = (tmp_path / "INDEX.md").read_text()
    assert "## [R](R.md): Replay capacity" in index and index.count("## [") == 1
    verdicts = [line for line in report.splitlines() if line.startswith("- 12 episodes: vcep")]
    assert verdicts and all(line in index for line in verdicts)
    # Started again, the study does no work twice.
    assert "Reward during training (the paper's measure)" in report and "Computed by:" in report
    assert {"train_reward", "p_vcep_better_train"} <= set(rows[0])
    assert "success, last 20% of training" in report and "The steadier measure" in report
    again = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=600)
    assert again.returncode == 0 and "8 jobs already done, 0 to run" in again.stdout
    # Only the invocation that computed jobs is recorded, and the second report still names it.
    assert len((out / "jobs" / "invocations.jsonl").read_text().splitlines()) == 1
    second = (out / "results.md").read_text()
    assert "Computed by:" in second and "this invocation ran no job (it reports the stored ones" in second
    assert "this invocation ran 8 jobs in" in report


def test_a_branch_starts_when_its_checkpoint_is_written_not_when_its_chains_group_ends(tmp_path, monkeypatch):
    """An `other` branch needs only its nature chain's checkpoint at half its budget: on two workers it
    trains (and finishes) while its chain is still training the rest of a much longer budget. The
    poll is made short so that the margin is the chain's 390 episodes against the branch's 10 and a
    worker's start, not the poll interval."""
    from vcep_mj.study import backends

    monkeypatch.setattr(backends, "READY_POLL_S", 0.2)
    jobs = {j.job_id: j for j in plan(["nature", "other"], [0], [20], TINY, tmp_path)}
    chain = dataclasses.replace(jobs["nature_seed0"], last_episode=400)  # checkpoint at 10 of 400
    order = []
    _, errors = run_study(tmp_path, [chain, jobs["other_b20_seed0"]], LocalBackend(workers=2), log=order.append)
    assert not errors, errors
    finished = [line.split()[1].rstrip(":") for line in order if line.startswith("[")]
    assert finished == ["other_b20_seed0", "nature_seed0"], order


def test_ray_backend_equals_local_backend(tmp_path):
    ray = __import__("pytest").importorskip("ray")
    from vcep_mj.study import RayBackend

    jobs_local = plan(["nature", "other", "vcep"], [0], [4], TINY, tmp_path / "local")
    local, errors = run_study(tmp_path / "local", jobs_local, LocalBackend(workers=2), log=lambda *_: None)
    assert not errors
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        jobs_ray = plan(["nature", "other", "vcep"], [0], [4], TINY, tmp_path / "ray")
        remote, errors = run_study(tmp_path / "ray", jobs_ray, RayBackend(), log=lambda *_: None)
    finally:
        ray.shutdown()
    assert not errors and set(remote) == set(local)
    for job_id in local:
        assert remote[job_id]["curve"] == local[job_id]["curve"], job_id
        assert remote[job_id]["evals"] == local[job_id]["evals"], job_id


def test_results_of_other_code_are_not_reused(tmp_path):
    jobs = plan(["vcep"], [0], [2], TINY, tmp_path)
    results, _ = run_study(tmp_path, jobs, LocalBackend(workers=1), log=lambda *_: None)
    path = tmp_path / "jobs" / "vcep_seed0.json"
    stale = json.loads(path.read_text())
    stale["code"] = "0000000000000000"
    path.write_text(json.dumps(stale))
    messages = []
    again, _ = run_study(tmp_path, jobs, LocalBackend(workers=1), log=messages.append)
    assert any("result from other code" in m for m in messages)
    assert json.loads(path.read_text())["code"] == results["vcep_seed0"]["code"]


def test_damaged_study_files_are_recomputed_not_fatal(tmp_path):
    """A truncated job result, an empty one, a cut invocations line and a corrupt nature checkpoint
    that an `other` branch still needs: each is reported and recomputed, and the results equal a
    clean study's."""
    from vcep_mj.study.report import invocation_lines, record_invocation

    jobs = plan(["nature", "other"], [0], [6], TINY, tmp_path)
    clean, errors = run_study(tmp_path, jobs, LocalBackend(workers=1), log=lambda *_: None)
    assert not errors
    job_dir = tmp_path / "jobs"
    text = (job_dir / "nature_seed0.json").read_text()
    (job_dir / "nature_seed0.json").write_text(text[: len(text) // 2])  # truncated
    (job_dir / "other_b6_seed0.json").write_text("")  # empty: the branch must run again...
    checkpoint_path(tmp_path, "nature", 0, 3).write_bytes(b"garbage")  # ...from a checkpoint that is corrupt
    record_invocation(job_dir / "invocations.jsonl", "python scripts/compare.py", 2, 60.0, 1, 1)
    with open(job_dir / "invocations.jsonl", "a") as f:
        f.write('{"date": "2026-12-13", "comm')  # killed mid-line
    messages = []
    again, errors = run_study(tmp_path, jobs, LocalBackend(workers=1), log=messages.append)
    assert not errors, errors
    assert any("nature_seed0.json is unreadable" in m for m in messages)
    assert any("other_b6_seed0.json is unreadable" in m for m in messages)
    for job_id in ("nature_seed0", "other_b6_seed0"):
        assert again[job_id]["curve"] == clean[job_id]["curve"] and again[job_id]["evals"] == clean[job_id]["evals"]
    lines = invocation_lines(job_dir / "invocations.jsonl")
    assert len(lines) == 2 and "1 unreadable line(s)" in lines[-1]


def test_invocations_whose_jobs_were_all_computed_again_are_summarised(tmp_path):
    # A study of 6 jobs run, then rerun in full under new settings (same code), then 2 jobs more:
    # the report names the last two invocations (6 + 2 >= 8 jobs) and counts the first as superseded.
    from vcep_mj.study.report import invocation_lines, record_invocation

    log = tmp_path / "invocations.jsonl"
    for command, jobs_run in (("first", 6), ("rerun", 6), ("more seeds", 2)):
        record_invocation(log, command, jobs_run, 60.0, 2, 10)
    lines = invocation_lines(log, 8)
    assert [line.split("`")[1] for line in lines[:2]] == ["rerun", "more seeds"]
    assert lines[2] == "- (1 earlier invocation(s) under this code computed jobs that were all computed again since.)"
    assert len(invocation_lines(log)) == 3 and len(invocation_lines(log, 100)) == 3  # none summarised


def test_an_invocation_names_the_cpu_that_computed_it(tmp_path):
    # Two x86_64 hosts can round differently (README, Determinism), so the record names the CPU and
    # the SIMD torch dispatches to, and the report's `Computed by` line carries it.
    import platform

    import torch

    from vcep_mj.study.report import invocation_lines, machine, record_invocation

    log = tmp_path / "invocations.jsonl"
    record_invocation(log, "python scripts/compare.py", 3, 90.0, 2, 10)
    record = json.loads(log.read_text())
    capability = torch.backends.cpu.get_cpu_capability()
    assert record["machine"] == machine()
    assert record["machine"].startswith(f"{platform.machine()}, {os.cpu_count()} cores, ")
    assert record["machine"].endswith(f"torch CPU capability {capability}")
    assert f"torch CPU capability {capability}" in invocation_lines(log)[0]


def test_the_rules_evaluations_are_cached_per_code_and_equal_a_fresh_run(tmp_path):
    # The report's scripted-baseline rows: read back from the study folder's cache when the code,
    # settings and sensors are the same (no episode run), computed again when the code differs.
    import vcep_mj.study.report as report

    overrides = {**TINY, "eval_layouts": ["default"]}
    cache = tmp_path / "baselines.json"
    fresh = report.baseline_evals([0, 1], overrides)
    first = report.baseline_evals([0], overrides, cache=cache)
    both = report.baseline_evals([0, 1], overrides, cache=cache)  # seed 0 read back, seed 1 added
    assert first == fresh[:1] and both == fresh
    guided = report.baseline_evals([0], overrides, guided=True, cache=cache)  # its own entry
    assert guided == report.baseline_evals([0], overrides, guided=True)
    stored = json.loads(cache.read_text())
    assert len(stored["runs"]) == 2 and stored["code"] == report.code_fingerprint()

    stored["runs"] = {k: {s: {**row, "default": {**row["default"], "success_rate": -1.0}} for s, row in v.items()}
                      for k, v in stored["runs"].items()}  # fmt: skip
    cache.write_text(json.dumps(stored))  # a tampered cache under this code is what is returned...
    assert report.baseline_evals([0], overrides, cache=cache)[0]["default"]["success_rate"] == -1.0
    cache.write_text(json.dumps({**stored, "code": "other code"}))  # ...but not under other code
    assert report.baseline_evals([0], overrides, cache=cache) == fresh[:1]
    cache.write_text("{not json")  # damaged: computed again and rewritten
    assert report.baseline_evals([1], overrides, cache=cache) == fresh[1:]
    assert json.loads(cache.read_text())["code"] == report.code_fingerprint()


def test_a_corrupt_chain_checkpoint_reruns_the_chain(tmp_path):
    jobs = plan(["nature", "other"], [0], [6], TINY, tmp_path)
    clean, _ = run_study(tmp_path, jobs, LocalBackend(workers=1), log=lambda *_: None)
    (tmp_path / "jobs" / "other_b6_seed0.json").unlink()
    checkpoint_path(tmp_path, "nature", 0, 3).write_bytes(b"garbage")
    messages = []
    again, errors = run_study(tmp_path, jobs, LocalBackend(workers=1), log=messages.append)
    assert not errors and any("nature_seed0 runs again" in m for m in messages)
    assert again["other_b6_seed0"]["curve"] == clean["other_b6_seed0"]["curve"]


def test_the_study_folder_is_locked(tmp_path):
    import socket

    import pytest

    from vcep_mj.study.backends import StudyLock, StudyLockedError

    (tmp_path / "jobs").mkdir()
    with (
        StudyLock(tmp_path),
        pytest.raises(StudyLockedError, match=f"in use by pid {os.getpid()}"),
        StudyLock(tmp_path),
    ):
        pass  # the second lock of the same folder is refused while the first is held
    assert not (tmp_path / "jobs" / ".lock").exists()
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    stale = {"pid": int(dead.stdout), "host": socket.gethostname(), "started": "earlier"}
    (tmp_path / "jobs" / ".lock").write_text(json.dumps(stale))
    notes = []
    with StudyLock(tmp_path, notes.append):
        assert json.loads((tmp_path / "jobs" / ".lock").read_text())["pid"] == os.getpid()
    assert any("stale lock" in n for n in notes)


def test_the_code_fingerprint_ignores_docstrings_and_comments_not_code_or_versions(tmp_path):
    import shutil

    from vcep_mj.study.plan import code_fingerprint

    root = Path(__file__).resolve().parent.parent
    shutil.copytree(root / "vcep_mj", tmp_path / "vcep_mj", ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copytree(root / "models", tmp_path / "models")
    versions = {"mujoco": "4.0.1", "torch": "2.13.0", "numpy": "2.0", "gymnasium": "1.4.0", "machine": "x86_64"}
    package = tmp_path / "vcep_mj"
    base = code_fingerprint(package, versions)
    assert code_fingerprint(package, versions) == base

    def edit(path: Path, old: str, new: str) -> None:
        text = path.read_text()
        assert old in text
        path.write_text(text.replace(old, new, 1))

    ddpg = package / "ddpg.py"
    edit(ddpg, '"""DDPG (Lillicrap et al. 2016)', '"""DDPG -- a reworded module docstring (Lillicrap et al. 2016)')
    edit(ddpg, "def clip_rows_(", "# a new comment\n\n\ndef clip_rows_(")
    edit(ddpg, '"""Scale each agent', '"""Reworded. Scale each agent')
    config = package / "config.py"
    edit(config, '"""Seed of everything', '"""Reworded. Seed of everything')  # an attribute docstring
    scene = tmp_path / "models" / "robot.xml"
    edit(scene, "<mujoco", "<!-- a new comment -->\n<mujoco")
    assert code_fingerprint(package, versions) == base  # nothing that decides a number changed
    assert code_fingerprint(package, {**versions, "torch": "2.14.0"}) != base
    assert code_fingerprint(package, {**versions, "machine": "aarch64"}) != base
    edit(ddpg, "(norms + 1e-6)", "(norms + 1e-7)")
    changed = code_fingerprint(package, versions)
    assert changed != base
    edit(scene, 'pos="-2 -2 0.045"', 'pos="-2 -2 0.05"')
    assert code_fingerprint(package, versions) != changed
    changed = code_fingerprint(package, versions)
    layout = tmp_path / "models" / "layouts" / "heldout" / "heldout_pocket.json"
    layout.write_text(json.dumps(json.loads(layout.read_text())))  # formatting only
    assert code_fingerprint(package, versions) == changed
    moved = json.loads(layout.read_text())
    moved["start"][0] += 0.1  # a held-out start moves: results measured on it no longer count
    layout.write_text(json.dumps(moved))
    assert code_fingerprint(package, versions) != changed


def test_generalise_scaled_repeats_two_sweep_generalise_jobs_exactly():
    """`generalise_scaled`'s file says its nature chain is `sweep_generalise`'s fixed32000 and its
    fixed128000 that study's fixed128000: the same Config, evaluations and curve, so the same numbers."""
    from vcep_mj.study.definition import load_study
    from vcep_mj.study.plan import job_config

    def jobs(name, tmp):
        study = load_study(name)
        planned = plan(list(study.variants), list(study.seeds), list(study.budgets), study.run_overrides(), tmp)
        return {j.job_id: j for j in planned}

    scaled, swept = jobs("generalise_scaled", Path("a")), jobs("sweep_generalise", Path("b"))
    for mine, theirs in (("nature", "fixed32000"), ("fixed128000", "fixed128000")):
        a, b = scaled[f"{mine}_seed3"], swept[f"{theirs}_seed3"]
        assert job_config(a) == job_config(b)
        assert (a.eval_at, a.curve_at, a.first_episode, a.last_episode) == (
            b.eval_at,
            b.curve_at,
            b.first_episode,
            b.last_episode,
        )
    assert job_config(scaled["vcep_seed0"]).buffer_c0 == 32000


def test_shipped_study_files_load():
    from vcep_mj.layouts import HELDOUT_SUITE
    from vcep_mj.study.definition import load_study, study_names

    assert {"paper", "tuned", "generalise", "sweep", "sweep_generalise"} <= set(study_names())
    sweep = load_study("sweep_generalise")
    assert sweep.training_layout() == "random" and "fixed512000" in sweep.variants
    paper = load_study("paper")
    assert paper.budgets == (100, 500, 1000, 1500, 2000) and paper.seeds == tuple(range(10))
    o = paper.run_overrides()
    assert (o["gamma"], o["buffer_c0"], o["capacity_gamma"], o["layout"]) == (0.9, 2000, 0.9, "default")
    tuned = load_study("tuned").run_overrides()
    assert (tuned["gamma"], tuned["buffer_c0"], tuned["capacity_gamma"]) == (0.99, 2000, 0.9)
    gen = load_study("generalise")
    assert gen.training_layout() == "random" and gen.evaluation_layouts() == tuple(HELDOUT_SUITE)


@pytest.mark.parametrize(
    "text, match",
    [
        ('preset = "paper"\nbudgets = [10]\nseeds = 2\nbudget = 3\n', r"unknown keys \['budget'\]; allowed"),
        ('preset = "fancy"\nbudgets = [10]\nseeds = 2\n', r"unknown preset 'fancy'; allowed: \["),
        ('preset = "paper"\nbudgets = [10]\nseeds = []\n', "seeds must be a number >= 1 or a non-empty list"),
        ('preset = "paper"\nbudgets = [0]\nseeds = 2\n', "budgets must be a non-empty list of integers >= 1"),
        ('preset = "paper"\nbudgets = [10]\n', "lacks 'seeds'"),
        ('preset = "paper"\nbudgets = [10]\nseeds = 2\nvariants = ["fifo"]\n', "variants must be"),
        ('preset = "paper"\nbudgets = [10]\nseeds = 2\n[overrides]\ngamma = 1.5\n', "gamma must be"),
        ('preset = "paper"\nbudgets = [10]\nseeds = 2\nlayout = "nowhere"\n', "unknown layout 'nowhere'"),
        (
            'preset = "paper"\nbudgets = [10, 20]\nseeds = 2\nreference_budgets = [15]\n',
            r"reference_budgets must "
            r"be a non-empty list of the study's budgets \[10, 20\], got \[15\]",
        ),
        ("preset = = 1\n", "is not valid TOML"),
    ],
)
def test_a_bad_study_file_is_one_line_error(tmp_path, text, match):
    from vcep_mj.errors import ConfigError
    from vcep_mj.study.definition import load_study

    path = tmp_path / "mine.toml"
    path.write_text(text)
    with pytest.raises(ConfigError, match=match) as err:
        load_study(path)
    assert "\n" not in str(err.value) and str(path) in str(err.value)
    with pytest.raises(ConfigError, match="unknown study 'nope'"):
        load_study("nope")


def test_a_capacity_sweep_trains_the_fixed_capacities_it_names_and_reports_the_curve(tmp_path):
    from vcep_mj.study import write_report

    variants = ["vcep", "fixed40", "fixed150"]
    jobs = plan(variants, [0, 1], [4], {**TINY, "buffer_c0": 60}, tmp_path, curve_every=2)
    results, errors = run_study(tmp_path, jobs, LocalBackend(workers=1), log=lambda *_: None, group_size=6)
    assert not errors and len(results["fixed40_seed1"]["group"]) == 6  # all variants in one lockstep group
    for seed in (0, 1):
        assert set(results[f"fixed40_seed{seed}"]["curve"]["capacity"]) == {40}
        assert set(results[f"fixed150_seed{seed}"]["curve"]["capacity"]) == {150}
        assert results[f"vcep_seed{seed}"]["curve"]["capacity"][0] == 60
    report = write_report(
        tmp_path, results, errors, variants=variants, seeds=[0, 1], budgets=[4], overrides={**TINY, "buffer_c0": 60},
        n_jobs=len(jobs), n_episodes=16, jobs_run=len(jobs), wall=1.0, workers=1, group_size=6, command="test",
        reps=50,
    )  # fmt: skip
    assert "## Replay capacity sweep: where does vcep land?" in report and "| fixed150 | 150 | 2 |" in report
    assert "DDPG-vcep (capacity 60 growing to" in report and (tmp_path / "capacity_sweep_4.png").stat().st_size > 0


def test_reference_rows_are_skipped_cleanly_without_sb3(tmp_path, monkeypatch):
    from vcep_mj.study.references import reference_results

    monkeypatch.setitem(sys.modules, "stable_baselines3", None)  # import fails as if not installed
    refs, note = reference_results(tmp_path, ["sb3_td3"], [0], [2], TINY, "code")
    assert refs == {} and "not installed" in note and "reference rows skipped" in note


def test_a_reference_learner_trains_and_is_evaluated_like_a_job(tmp_path):
    pytest.importorskip("stable_baselines3")
    from vcep_mj.study.references import reference_results

    overrides = {**TINY, "eval_layouts": ["default"]}
    refs, note = reference_results(tmp_path, ["sb3_td3_64"], [0], [2, 3], overrides, "code", log=lambda *_: None)
    run = refs["sb3_td3_64"][0]
    assert note is None and run["curve"]["episode"] == [1, 2, 3] and set(run["evals"]) == {"2", "3"}
    assert run["evals"]["3"]["default"]["episodes"] == 2
    again, _ = reference_results(tmp_path, ["sb3_td3_64"], [0], [2, 3], overrides, "code", log=print)
    assert again["sb3_td3_64"][0]["wall_s"] == run["wall_s"]  # reused, not retrained
    # Seed 1 is missing: --report-only leaves it out; two worker processes train what is missing,
    # and give what one process gives (each run is seeded and single-threaded).
    only, note = reference_results(tmp_path, ["sb3_td3_64"], [0, 1], [2, 3], overrides, "code", run_missing=False)
    assert [r["seed"] for r in only["sb3_td3_64"]] == [0] and "not run yet: sb3_td3_64 seed 1" in note
    (tmp_path / "jobs" / "ref_sb3_td3_64_seed0.json").unlink()
    both, _ = reference_results(tmp_path, ["sb3_td3_64"], [0, 1], [2, 3], overrides, "code", workers=2)
    assert [r["seed"] for r in both["sb3_td3_64"]] == [0, 1]
    assert both["sb3_td3_64"][0]["curve"] == run["curve"] and both["sb3_td3_64"][0]["evals"] == run["evals"]


def test_study_file_keys_reach_the_definition(tmp_path):
    from vcep_mj.study.definition import load_study

    path = tmp_path / "mine.toml"
    path.write_text(
        'preset = "paper"\nbudgets = [10]\nseeds = [3, 4]\ncurve_every = 5\n'
        'references = ["sb3_sac"]\nreference_seeds = 1\nvariants = ["vcep", "fixed900"]\n'
        "reference_budgets = [10]\n"
    )
    study = load_study(path)
    assert (study.curve_every, study.references, study.reference_seeds) == (5, ("sb3_sac",), 1)
    assert study.reference_budgets == (10,) and load_study("paper").reference_budgets is None
    assert study.seeds == (3, 4) and study.variants == ("vcep", "fixed900")


@pytest.mark.parametrize("study", ["tuned", "generalise", "sweep"])
def test_quick_version_of_each_shipped_study_runs_and_reports(tmp_path, study):
    env = {**os.environ, "MUJOCO_GL": "egl"}
    out = tmp_path / study
    cmd = [sys.executable, str(ROOT / "scripts" / "compare.py"), "--study", study, "--quick", "--out", str(out)]
    if study == "generalise":
        cmd.append("--no-references")  # the jobs train, the reference does not (tuned trains its one)
    r = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    report = (out / "results.md").read_text()
    assert "Steadier measures" in report and (out / "profile_12.png").stat().st_size > 0
    if study == "sweep":
        assert "## Replay capacity sweep: where does vcep land?" in report
        assert (out / "capacity_sweep_12.png").stat().st_size > 0
    if study in ("tuned", "generalise"):
        assert "## Reference learners" in report  # SB3 rows, or the note that it is not installed
    if study == "tuned" and sb3_version() is not None:  # its one reference trained: beside the variants
        assert "| sb3_td3 | " in report and "| DDPG-vcep (this study) | " in report
    # Every shipped study but `paper` takes the tuned preset, told the path: so are the second rules.
    assert "- Learner: preset `tuned`" in report and "| scripted baseline, path bearing | (none) | 2 |" in report
    if study == "generalise":
        assert "## Training layout" not in report and "heldout_cluttered" in report
        assert not list((out / "jobs").glob("ref_*.json"))
        assert "reference runs not run yet" in report or "not installed" in report


def test_every_committed_sweep_job_matches_its_sweeps_definition():
    """docs/TUNING.md is rebuilt from the stored jobs of every sweep: each must still be found under
    its sweep's own definition (seeds, episodes, base), whichever sweep the script runs."""
    import importlib.util

    from vcep_mj.study.sweep import finished_jobs

    spec = importlib.util.spec_from_file_location("sweep_script", ROOT / "scripts" / "sweep.py")
    script = importlib.util.module_from_spec(spec)
    sys.modules["sweep_script"] = script  # dataclasses look their module up there
    spec.loader.exec_module(script)
    for name, sweep in script.SWEEPS.items():
        stored = {p.stem for p in (ROOT / sweep.out / "jobs").glob("*.json")} & set(sweep.rows)
        found = finished_jobs(script.sweep_jobs(name), ROOT / sweep.out)
        assert set(found) == stored, name
        assert all(len(r["job"]["seeds"]) == sweep.seeds for r in found.values()), name


def test_check_rerun_retrains_a_commits_chains_and_finds_the_episode_that_differs(tmp_path):
    """`check_rerun.py --retrain N` trains the stored chains' first N episodes again: the code that
    computed them on this machine gives their returns bit for bit; a stored return changed by hand
    is named with the episode where it differs."""
    jobs = plan(["nature", "vcep"], [0, 1], [4], TINY, tmp_path / "studies" / "t")
    _, errors = run_study(tmp_path / "studies" / "t", jobs, LocalBackend(workers=1), log=lambda *_: None)
    assert not errors

    def commit(message):
        git = ["git", "-C", str(tmp_path), "-c", "user.name=t", "-c", "user.email=t@t"]
        subprocess.run([*git, "add", "studies/t/jobs"], check=True, capture_output=True)
        subprocess.run([*git, "commit", "-qm", message], check=True, capture_output=True)
        return subprocess.run([*git, "rev-parse", "HEAD"], check=True, capture_output=True, text=True).stdout.strip()

    def check(rev):
        cmd = [sys.executable, str(ROOT / "scripts" / "check_rerun.py"), "t", rev, "--retrain", "3"]
        r = subprocess.run(cmd, capture_output=True, text=True, cwd=tmp_path, timeout=300)
        assert r.returncode == 0, r.stderr[-3000:]
        return r.stdout

    subprocess.run(["git", "init", "-q", str(tmp_path)], check=True)
    first = commit("jobs")
    assert "retrained: 4 of 4 chains equal the stored returns over episodes 1..3" in check(first)
    path = tmp_path / "studies" / "t" / "jobs" / "vcep_seed1.json"
    result = json.loads(path.read_text())
    result["curve"]["return"][1] += 1e-12  # episode 2, one part in 1e13
    path.write_text(json.dumps(result))
    out = check(commit("a return changed"))
    assert "vcep_seed1.json: retrained return differs from episode 2" in out
    assert "retrained: 3 of 4 chains equal" in out


def test_report_only_without_a_stored_job_says_why_and_keeps_the_report(tmp_path):
    """--report-only on a folder whose jobs are missing or from other code would write a report of
    nothing over the one on disk; it stops with one line naming why, and the report is untouched."""
    out, report = tmp_path / "study", tmp_path / "report.md"
    report.write_text("the report of an earlier run\n")
    cmd = [sys.executable, str(ROOT / "scripts" / "compare.py"), "--study", "tuned", "--quick", "--out", str(out)]
    cmd += ["--report-only", "--report", str(report)]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert r.returncode == 2 and "none of the study's" in r.stderr and "no job files" in r.stderr
    (out / "jobs").mkdir(parents=True)
    stale = {"job": {}, "code": "0123456789abcdef", "curve": {}, "evals": {}}
    (out / "jobs" / "vcep_seed0.json").write_text(json.dumps(stale))
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert r.returncode == 2 and "vcep_seed0: result from other code (0123456789abcdef" in r.stderr
    assert report.read_text() == "the report of an earlier run\n" and len(r.stderr.strip().splitlines()) == 1
