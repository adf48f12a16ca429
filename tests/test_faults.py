"""Faults and bad input: nothing lost, nothing silent, nothing half-written.

The default suite runs what takes seconds (in-process: a real SIGINT sent to this process in the
middle of an evaluation, corrupt and truncated files, bad values). `pytest -m faults` adds the
slow ones: real signals to training subprocesses at chosen moments, and a real full disk (a
size-limited tmpfs where this machine lets us mount one, else RLIMIT_FSIZE; each test says which).
"""

from __future__ import annotations

import csv
import importlib.util
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch

from vcep_mj.config import Config
from vcep_mj.ddpg import DDPG
from vcep_mj.env import PathPlanningEnv, RewardWeights
from vcep_mj.errors import CheckpointError, DivergedError
from vcep_mj.run import Interrupted, Run
from vcep_mj.run import trainer as trainer_module

ROOT = Path(__file__).resolve().parent.parent
TRAIN = [sys.executable, str(ROOT / "scripts" / "train.py")]
SMALL = dict(
    max_episode_steps=30,
    learning_starts=40,
    batch_size=16,
    hidden_sizes=(16, 16),
    eval_episodes=1,
    eval_layouts=("default", "slalom"),
    video_width=64,
    video_height=48,
)
SMALL_FLAGS = [
    "--max-episode-steps", "30", "--learning-starts", "40", "--batch-size", "16",
    "--hidden-sizes", "16", "16", "--eval-episodes", "1", "--no-progress",
]  # fmt: skip


def _load_script(name: str):
    spec = importlib.util.spec_from_file_location(f"_script_{name}", ROOT / "scripts" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _main(script: str, argv: list[str], capsys) -> tuple[int, str]:
    """Run a script's main() in this process; (exit code, stderr)."""
    try:
        code = _load_script(script).main(argv)
    except SystemExit as stop:
        code = stop.code
    return int(code or 0), capsys.readouterr().err


def _rows(path: Path) -> list[dict[str, str]]:
    with open(path) as f:
        return list(csv.DictReader(f))


def _without_wall(rows):
    return [{k: v for k, v in r.items() if k != "wall_s"} for r in rows]


def _quiet(*_):
    return None


def _finished(tmp_path: Path, name: str, **kw) -> Path:
    cfg = Config(seed=3, **{**SMALL, **kw})
    Run.create(tmp_path / name, cfg, log=_quiet).train(progress=False)
    return tmp_path / name


# ------------------------------------------------------------------------------ signals, resume
def test_sigint_during_an_evaluation_is_redone_on_resume(tmp_path, monkeypatch):
    """A real SIGINT arrives while the second layout of the episode-4 evaluation runs: that
    evaluation is redone on resume, no partial recording keeps a final name, and the resumed run's
    CSVs equal an uninterrupted run's."""
    cfg = Config(seed=3, episodes=6, eval_every=2, checkpoint_every=100, **SMALL)
    reference = tmp_path / "ref"
    Run.create(reference, cfg, log=_quiet).train(progress=False)

    real_evaluate = trainer_module.evaluate
    calls = {"n": 0}

    def evaluate_then_signal(env, act, *args, **kw):
        calls["n"] += 1
        if calls["n"] == 4:  # episode 4, layout 2 (calls 1, 2: episode 2)
            os.kill(os.getpid(), signal.SIGINT)  # the handler only sets a flag; the hook raises
        return real_evaluate(env, act, *args, **kw)

    run_dir = tmp_path / "cut"
    run = Run.create(run_dir, cfg, log=_quiet)  # (its baseline evaluations are not counted)
    monkeypatch.setattr(trainer_module, "evaluate", evaluate_then_signal)
    with pytest.raises(Interrupted):
        run.train(progress=False)
    assert run.stop_signal == "SIGINT"
    assert [r["episode"] for r in _rows(run_dir / "eval.csv")] == ["2", "2", "4"]  # layout 2 of 4 was cut
    videos = sorted(p.name for p in (run_dir / "videos").iterdir())
    assert "episode_000004_slalom.mcap" not in videos and not [v for v in videos if "partial" in v]
    monkeypatch.setattr(trainer_module, "evaluate", real_evaluate)

    resumed = Run.resume(run_dir, log=_quiet)
    assert resumed.pending_eval == 4 and resumed.start_episode == 5
    summary = resumed.train(progress=False)
    assert set(summary["final_eval"]) == {"default", "slalom"}
    assert _rows(run_dir / "eval.csv") == _rows(reference / "eval.csv")
    assert _without_wall(_rows(run_dir / "metrics.csv")) == _without_wall(_rows(reference / "metrics.csv"))
    assert (run_dir / "videos" / "episode_000004_slalom.mcap").is_file()


def test_sigint_in_the_last_evaluation_leaves_no_empty_summary(tmp_path, monkeypatch):
    cfg = Config(seed=3, episodes=2, eval_every=0, **SMALL)
    real_evaluate = trainer_module.evaluate

    def evaluate_then_signal(env, act, *args, **kw):
        os.kill(os.getpid(), signal.SIGINT)
        return real_evaluate(env, act, *args, **kw)

    run = Run.create(tmp_path / "r", cfg, log=_quiet)
    monkeypatch.setattr(trainer_module, "evaluate", evaluate_then_signal)
    with pytest.raises(Interrupted):
        run.train(progress=False)
    assert not (tmp_path / "r" / "summary.json").exists()
    monkeypatch.setattr(trainer_module, "evaluate", real_evaluate)
    resumed = Run.resume(tmp_path / "r", log=_quiet)
    assert not resumed.complete and resumed.pending_eval == 2
    assert set(resumed.train(progress=False)["final_eval"]) == {"default", "slalom"}


def test_resume_of_a_finished_run_changes_nothing(tmp_path, capsys):
    run_dir = _finished(tmp_path, "done", episodes=2)
    before = {p: p.read_bytes() for p in run_dir.rglob("*") if p.is_file()}
    code, err = _main("train", ["--resume", str(run_dir), "--no-progress"], capsys)
    assert code == 0, err
    assert {p: p.read_bytes() for p in run_dir.rglob("*") if p.is_file()} == before
    assert Run.resume(run_dir, log=_quiet).complete


def test_temp_files_are_removed_on_resume_and_at_a_clean_end(tmp_path):
    run_dir = _finished(tmp_path, "t", episodes=2, checkpoint_every=1)
    (run_dir / "summary.json").unlink()  # so that the resume has an evaluation to redo
    planted = [
        run_dir / "checkpoints" / ".last.pt.tmp-4242",
        run_dir / ".summary.json.tmp-17",
        run_dir / ".write-test.tmp-99",
    ]
    for p in planted:
        p.write_bytes(b"x" * 1000)
    run = Run.resume(run_dir, log=_quiet)
    assert not any(p.exists() for p in planted)
    run.train(progress=False)
    assert not [p for p in run_dir.rglob(".*tmp-*")]


def test_a_half_written_last_checkpoint_falls_back_to_the_newest_complete_one(tmp_path):
    run_dir = _finished(tmp_path, "half", episodes=4, checkpoint_every=2)
    (run_dir / "summary.json").unlink()
    last = run_dir / "checkpoints" / "last.pt"
    last.write_bytes(last.read_bytes()[:5000])  # killed while it was being written
    (run_dir / "checkpoints" / "episode_000004.pt").unlink()
    notes = []
    run = Run.resume(run_dir, log=notes.append)
    assert run.start_episode == 3 and any("resuming from episode_000002.pt" in n for n in notes)
    run.train(progress=False)
    assert [int(r["episode"]) for r in _rows(run_dir / "metrics.csv")] == [1, 2, 3, 4]


@pytest.mark.parametrize(
    "config, match",
    [
        ({}, "differs from its checkpoint"),
        ({"variant": "nature"}, "variant ('nature' vs 'vcep')"),
        ({"hidden_sizes": [32]}, "hidden_sizes"),
        ({"episodes": 1e400}, "episodes must be an integer"),
        ([1, 2], "not an object"),
    ],
)
def test_a_config_json_other_than_the_checkpoints_is_refused(tmp_path, capsys, config, match):
    run_dir = _finished(tmp_path, "c", episodes=2)
    saved = json.loads((run_dir / "config.json").read_text())
    if isinstance(config, dict) and config:
        config = {**saved, **config}
    (run_dir / "config.json").write_text(json.dumps(config).replace("Infinity", "1e400"))
    code, err = _main("train", ["--resume", str(run_dir)], capsys)
    assert code == 2 and match in err and len(err.strip().splitlines()) == 1, err


def test_a_foreign_checkpoint_in_the_run_is_refused(tmp_path, capsys):
    run_dir = _finished(tmp_path, "f", episodes=2)
    DDPG(6, 1, Config(variant="nature", seed=7, hidden_sizes=(16, 16))).save(run_dir / "checkpoints" / "last.pt")
    code, err = _main("train", ["--resume", str(run_dir)], capsys)
    assert code == 2 and "differs from its checkpoint" in err and "variant" in err


@pytest.mark.parametrize(
    "damage, match",
    [
        (
            lambda text: text[: text.index("\n4,") + 5] + text[text.index("\n9,") :],
            "episodes 1-3,",
        ),  # the cut row 4 ends what is readable
        (lambda text: text[:10], "header is missing or cut"),
        (lambda text: "", "header is missing or cut"),
    ],
)
def test_a_metrics_csv_cut_before_the_checkpoint_is_refused(tmp_path, capsys, damage, match):
    run_dir = tmp_path / "m"
    Run.create(run_dir, Config(seed=1, episodes=12, checkpoint_every=12, eval_every=0, **SMALL), log=_quiet).train(
        progress=False
    )
    path = run_dir / "metrics.csv"
    path.write_text(damage(path.read_text()))
    before = path.read_bytes()
    code, err = _main("train", ["--resume", str(run_dir)], capsys)
    assert code == 2 and "metrics.csv" in err and match in err and len(err.strip().splitlines()) == 1, err
    assert path.read_bytes() == before


@pytest.mark.parametrize(
    "edit, match",
    [
        (lambda s: s.pop("counters"), "incomplete or malformed"),
        (lambda s: s.__setitem__("rng", {"garbage": 1}), "incomplete or malformed"),
        (lambda s: s.pop("config"), "unusable config"),
        (lambda s: s.__setitem__("actor", torch.zeros(3)), "do not fit"),
    ],
)
def test_a_checkpoint_with_the_marker_but_bad_content_is_a_one_line_error(tmp_path, edit, match):
    agent = DDPG(6, 1, Config(seed=0))
    state = agent.state_dict()
    edit(state)
    torch.save(state, tmp_path / "bad.pt")
    with pytest.raises(CheckpointError, match=match) as err:
        DDPG.load(tmp_path / "bad.pt")
    assert "\n" not in str(err.value)


# ------------------------------------------------------------------------------ bad values
@pytest.mark.parametrize(
    "flags, match",
    [
        (["--capacity-ceiling", "0"], "capacity_ceiling"),
        (["--capacity-ceiling", "-5"], "capacity_ceiling"),
        (["--other-switch-episode", "0"], "other_switch_episode"),
        (["--other-capacity-factor", "0.5"], "other_capacity_factor"),
        (["--other-capacity-factor", "nan"], "other_capacity_factor"),
        (["--other-batch-factor", "nan"], "other_batch_factor"),
        (["--path-clearance-m", "0.05"], "path_clearance_m must be 0 (off) or in (0.1, 1] m, got 0.05"),
        (["--path-clearance-cost", "-1"], "path_clearance_cost must be a finite number >= 0, got -1.0"),
        (["--seed", "-1"], "seed"),
        (["--seed", str(2**64 + 1)], "seed"),
        (["--hidden-sizes", "10000000", "10000000"], "hidden_sizes"),
        (["--buffer-c0", str(10**15)], "buffer_c0"),
        (["--batch-size", str(10**12)], "batch_size"),
        (["--capacity-k", "1e300"], "larger than the replay capacity"),
        (["--batch-size", "5000"], "larger than the replay capacity"),
        (["--name", "../../escape"], "single folder name"),
        (["--episodes", "ten"], "invalid int value"),
    ],
)
def test_a_bad_flag_is_one_line_and_writes_nothing(tmp_path, capsys, flags, match):
    out = tmp_path / "runs"
    code, err = _main("train", ["--out", str(out), "--name", "r", "--preset", "paper", *flags, "--no-progress"], capsys)
    assert code == 2, err
    assert match in err and len(err.strip().splitlines()) == 1, err
    assert not out.exists() or not any(out.rglob("*"))
    assert not (tmp_path / "escape").exists()


def test_a_file_where_the_run_folder_should_be(tmp_path, capsys):
    (tmp_path / "runs").write_text("not a folder")
    code, err = _main("train", ["--out", str(tmp_path / "runs"), "--name", "r"], capsys)
    assert code == 2 and "is a file" in err
    assert (tmp_path / "runs").read_text() == "not a folder"


def test_evaluate_script_rejects_a_negative_seed(capsys):
    code, err = _main("evaluate", ["--baseline", "--seed", "-1"], capsys)
    assert code == 2 and "--seed" in err and len(err.strip().splitlines()) == 1


def test_argparse_errors_are_one_line(capsys):
    code, err = _main("train", ["--no-such-flag"], capsys)
    assert code == 2 and "unrecognized arguments" in err and "see" in err and len(err.strip().splitlines()) == 1


def test_a_diverging_learner_stops_clearly_and_keeps_its_last_good_checkpoint(tmp_path):
    cfg = Config(seed=0, episodes=40, checkpoint_every=1, eval_every=0, actor_lr=1e30, critic_lr=1e30, **SMALL)
    run = Run.create(tmp_path / "d", cfg, log=_quiet)
    with pytest.raises(DivergedError, match="learning rates too high"):
        run.train(progress=False)
    agent, _ = DDPG.load(tmp_path / "d" / "checkpoints" / "last.pt")
    assert all(bool(torch.isfinite(getattr(agent, n).flat).all()) for n in ("actor", "critic"))


# ------------------------------------------------------------------------------ env API
@pytest.mark.parametrize("action", ["0.5", 0.5j, True, None, [0.1, 0.2], np.array(["a"])])
def test_env_accepts_real_numbers_only(action):
    env = PathPlanningEnv()
    env.reset(seed=0)
    with pytest.raises(ValueError, match="action must"):
        env.step(action)
    for ok in (0.3, np.float32(-0.2), np.array([1]), [0.5], 1):
        env.step(ok)


def test_env_rejects_a_layout_with_no_path_and_bounds_its_speeds():
    wall = {"boxes": [[0.0, 0.0, 0.1, 2.5]], "start": [-2.0, -2.0, 0.0], "goal": [2.0, 2.0]}
    with pytest.raises(ValueError, match="no collision-free path"):
        PathPlanningEnv(layout=wall)
    env = PathPlanningEnv()
    with pytest.raises(ValueError, match="no collision-free path"):
        env.reset(options={"layout": wall})
    with pytest.raises(ValueError, match="exceeds the 0.9 m/s a wheel servo follows"):
        PathPlanningEnv(forward_speed=1e6)
    with pytest.raises(ValueError, match="exceeds the 0.9 m/s"):
        PathPlanningEnv(forward_speed=0.5, max_yaw_rate=5.0)  # the outer wheel would need 1.0 m/s
    with pytest.raises(ValueError, match="reward weight progress"):
        RewardWeights(progress=float("nan"))


# ------------------------------------------------------------------------------ slow: subprocesses
def _popen(args, **kw):
    env = {**os.environ, "MUJOCO_GL": "egl"}
    return subprocess.Popen(TRAIN + args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env, **kw)


def _wait_for(predicate, timeout=180.0):
    t0 = time.time()
    while time.time() - t0 < timeout:
        if predicate():
            return
        time.sleep(0.02)
    raise AssertionError("timed out")


@pytest.mark.faults
@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_signal_to_a_training_process_during_an_evaluation(tmp_path, signum):
    """A real signal, sent when the episode-4 evaluation's recording has begun (its partial MCAP
    exists): the resumed run redoes that evaluation and ends with the uninterrupted run's CSVs."""
    flags = ["--episodes", "6", "--eval-every", "2", "--eval-episodes", "3", "--video-every", "0", *SMALL_FLAGS[:-3]]
    ref = subprocess.run([*TRAIN, "--out", str(tmp_path), "--name", "ref", *flags, "--no-progress"], timeout=300)
    assert ref.returncode == 0
    proc = _popen(["--out", str(tmp_path), "--name", "cut", *flags, "--no-progress"])
    videos = tmp_path / "cut" / "videos"
    _wait_for(lambda: videos.is_dir() and any(videos.glob(".episode_000004_default.partial.*")))
    proc.send_signal(signum)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode in (130, 143), err
    assert not list(videos.glob("episode_000004_*"))  # nothing half-made under a final name
    r = subprocess.run([*TRAIN, "--resume", str(tmp_path / "cut"), "--no-progress"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert _rows(tmp_path / "cut" / "eval.csv") == _rows(tmp_path / "ref" / "eval.csv")
    assert not list((tmp_path / "cut").rglob(".*partial*")) and not list((tmp_path / "cut").rglob(".*tmp-*"))


@pytest.mark.faults
def test_kill_during_a_checkpoint_write_then_resume(tmp_path):
    """SIGKILL at random moments of a run that checkpoints every episode (so some kills land in a
    checkpoint write): every resume succeeds and the run ends with rows 1..N, once each."""
    flags = ["--out", str(tmp_path), "--name", "k", "--episodes", "30", "--eval-every", "0",
             "--checkpoint-every", "1", *SMALL_FLAGS]  # fmt: skip
    rng = np.random.default_rng(0)
    proc = _popen(flags)
    for _ in range(3):
        time.sleep(float(rng.uniform(2.5, 4.0)))
        proc.kill()
        proc.communicate()
        if (tmp_path / "k" / "checkpoints").is_dir():
            proc = _popen(["--resume", str(tmp_path / "k"), "--no-progress"])
        else:
            proc = _popen([*flags, "--overwrite"])
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == 0, err
    assert [int(r["episode"]) for r in _rows(tmp_path / "k" / "metrics.csv")] == list(range(1, 31))


def _mount_tmpfs(path: Path, size: str) -> bool:
    path.mkdir(exist_ok=True)
    return (
        subprocess.run(
            ["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(path)], capture_output=True
        ).returncode
        == 0
    )


@pytest.mark.faults
@pytest.mark.parametrize("limit", ["tmpfs", "rlimit"])
def test_a_full_disk_is_a_one_line_error_and_loses_nothing(tmp_path, limit):
    """A real full disk: a 600 KB tmpfs (skipped where this machine does not let us mount one); and
    RLIMIT_FSIZE (45 KB per file, SIGXFSZ ignored), which works everywhere and stands in for a disk
    that fills during one large write: there the first mp4 (about 60 KB, written by ffmpeg) cannot
    be finished, after checkpoints of every episode. Then space is freed and the run resumes to its end."""
    import resource

    import imageio_ffmpeg

    every = "5" if limit == "tmpfs" else "1"
    flags = ["--episodes", "40", "--eval-every", "5", "--video-every", "0", "--checkpoint-every", every, *SMALL_FLAGS]
    out, preexec = tmp_path / "disk", None
    if limit == "tmpfs":
        if not _mount_tmpfs(out, "600k"):
            pytest.skip("cannot mount a tmpfs here (not root?); the rlimit case covers a full disk")
    else:

        def preexec():
            signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
            resource.setrlimit(resource.RLIMIT_FSIZE, (45_000, 45_000))

    try:
        env = {**os.environ, "MUJOCO_GL": "egl"}
        cmd = [*TRAIN, "--out", str(out), "--name", "full", *flags]
        r = subprocess.run(cmd, capture_output=True, text=True, timeout=600, preexec_fn=preexec, env=env)
        assert r.returncode == 2, r.stderr[-3000:]
        assert "no space to write in" in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr[-3000:]
        run_dir = out / "full"
        for mp4 in run_dir.glob("videos/*.mp4"):  # every mp4 under a final name plays to its end
            assert imageio_ffmpeg.count_frames_and_secs(str(mp4))[0] == 31  # 30 steps and the first frame
        assert not list(run_dir.rglob(".*partial*"))
        agent, _ = DDPG.load(run_dir / "checkpoints" / "last.pt")  # the last complete checkpoint loads
        assert int(_rows(run_dir / "metrics.csv")[-1]["episode"]) >= agent.episode
        if limit == "tmpfs":  # free space: the resumed run ends as if nothing had happened
            subprocess.run(["mount", "-o", "remount,size=64m", str(out)], check=True)
        r = subprocess.run([*TRAIN, "--resume", str(run_dir), "--no-progress"], capture_output=True, text=True, env=env)
        assert r.returncode == 0, r.stderr[-3000:]
        assert [int(x["episode"]) for x in _rows(run_dir / "metrics.csv")] == list(range(1, 41))
    finally:
        if limit == "tmpfs":
            subprocess.run(["umount", "-l", str(out)], capture_output=True)
