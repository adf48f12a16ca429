"""scripts/train.py end to end, as a user runs it: files, recordings, signals, resume, bad input."""

from __future__ import annotations

import collections
import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import imageio.v2 as imageio
import pytest
from mcap.reader import make_reader

ROOT = Path(__file__).resolve().parent.parent
TRAIN = [sys.executable, str(ROOT / "scripts" / "train.py")]
TINY = [
    "--preset", "paper", "--max-episode-steps", "30", "--learning-starts", "40", "--batch-size", "16",
    "--hidden-sizes", "16", "16", "--eval-episodes", "1", "--no-progress",
]  # fmt: skip


def _run(args, **kw):
    env = {**os.environ, "MUJOCO_GL": "egl"}
    return subprocess.run(TRAIN + args, capture_output=True, text=True, env=env, timeout=300, **kw)


def _rows(path: Path) -> list[dict[str, str]]:
    with open(path) as f:
        return list(csv.DictReader(f))


def test_tiny_run_writes_every_output(tmp_path):
    r = _run(
        [
            "--out",
            str(tmp_path),
            "--name",
            "tiny",
            "--episodes",
            "4",
            "--eval-every",
            "2",
            "--video-every",
            "0",
            "--mcap-images",
            "--checkpoint-every",
            "2",
            *TINY,
        ]
    )
    assert r.returncode == 0, r.stderr
    run = tmp_path / "tiny"
    cfg = json.loads((run / "config.json").read_text())
    assert cfg["episodes"] == 4 and cfg["hidden_sizes"] == [16, 16]
    rows = _rows(run / "metrics.csv")
    assert [int(x["episode"]) for x in rows] == [1, 2, 3, 4]
    assert {
        "steps",
        "episode_return",
        "success",
        "collisions",
        "capacity",
        "buffer_size",
        "critic_loss",
        "actor_loss",
        "wall_s",
    } <= set(rows[0])
    assert int(rows[-1]["capacity"]) == round(2000 * 4**0.15200309344504997)
    assert list((run / "tb").glob("events.out.tfevents.*"))
    assert (run / "checkpoints" / "last.pt").is_file() and (run / "checkpoints" / "episode_000002.pt").is_file()

    evals = _rows(run / "eval.csv")
    assert [int(e["episode"]) for e in evals] == [2, 4]
    steps = int(float(evals[0]["steps"]))
    reader = imageio.get_reader(run / "videos" / "episode_000002_default.mp4")
    assert reader.get_meta_data()["fps"] == pytest.approx(10.0)
    assert reader.count_frames() == steps + 1  # the reset frame and one per step
    frame = reader.get_data(0)
    assert frame.shape == (240, 320, 3) and frame.std() > 10
    reader.close()

    with open(run / "videos" / "episode_000002_default.mcap", "rb") as f:
        counts, schemas, decoded = {}, {}, collections.defaultdict(list)
        for schema, channel, message in make_reader(f).iter_messages():
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
            schemas[channel.topic] = schema.name
            assert channel.message_encoding == "json" and schema.encoding == "jsonschema"
            decoded[channel.topic].append(json.loads(message.data))
    assert schemas == {
        "/tf": "foxglove.FrameTransform",
        "/robot/pose": "foxglove.PoseInFrame",
        "/robot/scan": "foxglove.LaserScan",
        "/scene": "foxglove.SceneUpdate",
        "/agent": "vcep_mj.AgentStep",
        "/camera/image": "foxglove.CompressedImage",
    }
    assert counts["/scene"] == 1
    obstacles = decoded["/scene"][0]["entities"][0]["cubes"]
    assert len(obstacles) == 4 + 5  # the walls and the default layout's boxes
    scan = decoded["/robot/scan"][0]
    assert len(scan["ranges"]) == 3 and scan["start_angle"] < 0 < scan["end_angle"]
    assert all(0 < r <= 1.5 for r in scan["ranges"])
    assert decoded["/tf"][-1]["timestamp"]["sec"] * 10**9 + decoded["/tf"][-1]["timestamp"]["nsec"] == steps * 10**8
    assert counts["/tf"] == counts["/robot/scan"] == counts["/agent"] == counts["/camera/image"] == steps + 1


def _wait_for(predicate, timeout=120.0):
    t0 = time.time()
    while time.time() - t0 < timeout:
        if predicate():
            return
        time.sleep(0.05)
    raise AssertionError("timed out")


def _popen(args):
    env = {**os.environ, "MUJOCO_GL": "egl"}
    return subprocess.Popen(TRAIN + args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)


def _episodes_logged(run: Path) -> int:
    p = run / "metrics.csv"
    return max(0, len(p.read_text().splitlines()) - 1) if p.exists() else 0


@pytest.mark.parametrize("signum, code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_signal_saves_checkpoint_and_resume_completes(tmp_path, signum, code):
    run = tmp_path / "sig"
    args = [
        "--out",
        str(tmp_path),
        "--name",
        "sig",
        "--episodes",
        "40",
        "--eval-every",
        "0",
        "--checkpoint-every",
        "100",
        *TINY,
    ]
    proc = _popen(args)
    _wait_for(lambda: _episodes_logged(run) >= 3)
    proc.send_signal(signum)
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == code, err
    assert "--resume" in out + err
    done = _episodes_logged(run)
    assert 3 <= done < 40
    assert (run / "checkpoints" / "last.pt").is_file()

    r = _run(["--resume", str(run), "--no-progress"])
    assert r.returncode == 0, r.stderr
    assert [int(x["episode"]) for x in _rows(run / "metrics.csv")] == list(range(1, 41))


def test_kill_9_then_resume_completes_with_no_corrupt_file(tmp_path):
    run = tmp_path / "k9"
    args = [
        "--out",
        str(tmp_path),
        "--name",
        "k9",
        "--episodes",
        "40",
        "--eval-every",
        "5",
        "--checkpoint-every",
        "3",
        *TINY,
    ]
    proc = _popen(args)
    _wait_for(lambda: (run / "checkpoints" / "episode_000006.pt").exists())
    proc.kill()
    proc.wait(timeout=30)
    r = _run(["--resume", str(run), "--no-progress"])
    assert r.returncode == 0, r.stderr
    assert [int(x["episode"]) for x in _rows(run / "metrics.csv")] == list(range(1, 41))
    assert [int(e["episode"]) for e in _rows(run / "eval.csv")] == list(range(5, 41, 5))
    assert not list(run.rglob("*.partial*")) and not list(run.rglob("*.tmp-*"))
    for mp4 in (run / "videos").glob("*.mp4"):
        assert imageio.get_reader(mp4).count_frames() > 0


def test_resume_equals_uninterrupted_run(tmp_path):
    common = ["--episodes", "6", "--eval-every", "0", "--checkpoint-every", "3", "--no-video", *TINY]
    assert _run(["--out", str(tmp_path), "--name", "full", *common]).returncode == 0
    assert _run(["--out", str(tmp_path), "--name", "part", *common]).returncode == 0
    part = tmp_path / "part"
    # Pretend the run died after episode 3: keep that checkpoint as the last one, then resume.
    os.replace(part / "checkpoints" / "episode_000003.pt", part / "checkpoints" / "last.pt")
    r = _run(["--resume", str(part), "--no-progress"])
    assert r.returncode == 0, r.stderr
    keys = ("episode", "steps", "episode_return", "capacity", "buffer_size", "critic_loss")
    full_rows = [{k: x[k] for k in keys} for x in _rows(tmp_path / "full" / "metrics.csv")]
    part_rows = [{k: x[k] for k in keys} for x in _rows(part / "metrics.csv")]
    assert part_rows == full_rows


@pytest.mark.parametrize(
    "args, message",
    [
        (["--variant", "fancy"], "variant"),
        (["--gamma", "1.5"], "gamma"),
        (["--buffer-c0", "-3"], "buffer_c0"),
        (["--layout", "atlantis"], "unknown layout 'atlantis'"),
        (["--resume", "/nonexistent/run"], "not a run folder"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(tmp_path, args, message):
    r = _run(args if args[0] == "--resume" else ["--out", str(tmp_path), "--episodes", "1", *args])
    assert r.returncode == 2, (r.returncode, r.stderr[-2000:])
    assert message in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1


def test_existing_folder_is_not_overwritten_and_corrupt_checkpoint_is_reported(tmp_path):
    common = ["--out", str(tmp_path), "--name", "x", "--episodes", "1", "--no-video", *TINY]
    assert _run(common).returncode == 0
    before = (tmp_path / "x" / "metrics.csv").read_text()
    r = _run(common)
    assert r.returncode == 2 and "exists" in r.stderr and "--overwrite" in r.stderr
    assert (tmp_path / "x" / "metrics.csv").read_text() == before
    for ckpt in (tmp_path / "x" / "checkpoints").glob("*.pt"):  # last.pt and the kept episode_N.pt
        ckpt.write_bytes(b"garbage")
    r = _run(["--resume", str(tmp_path / "x")])
    assert r.returncode == 2 and "corrupt" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1


def test_unwritable_output_folder_is_reported(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    r = _run(["--out", str(blocker), "--episodes", "1"])
    assert r.returncode == 2 and "cannot write" in r.stderr


EVALUATE = [sys.executable, str(ROOT / "scripts" / "evaluate.py")]


def test_evaluate_script_runs_checkpoint_and_baseline_and_records(tmp_path):
    assert _run(["--out", str(tmp_path), "--name", "e", "--episodes", "2", "--no-video", *TINY]).returncode == 0
    env = {**os.environ, "MUJOCO_GL": "egl"}
    args = [str(tmp_path / "e"), "--layout", "heldout_mirror", "--episodes", "2", "--record-episode", "1"]
    r = subprocess.run(EVALUATE + args, capture_output=True, text=True, env=env, timeout=300)
    assert r.returncode == 0, r.stderr
    out = tmp_path / "e" / "evaluation"
    summaries = json.loads((out / "summary_heldout_mirror.json").read_text())
    assert [s["policy"] for s in summaries] == ["ddpg", "baseline"]
    for s in summaries:
        assert s["episodes"] == 2 and 0.0 <= s["success_rate"] <= 1.0 and s["layout"] == "heldout_mirror"
        assert {"collisions", "path_length_m", "spl", "return"} <= set(s)
    for name in ("ddpg", "baseline"):
        assert imageio.get_reader(out / f"{name}_heldout_mirror_episode1.mp4").count_frames() > 1
        assert (out / f"{name}_heldout_mirror_episode1.mcap").stat().st_size > 0
    bad = subprocess.run(
        EVALUATE + [str(tmp_path / "e"), "--layout", "atlantis"], capture_output=True, text=True, env=env
    )
    assert bad.returncode == 2 and "unknown layout 'atlantis'" in bad.stderr
    (tmp_path / "junk.pt").write_bytes(b"junk")
    bad = subprocess.run(EVALUATE + [str(tmp_path / "junk.pt")], capture_output=True, text=True, env=env)
    assert bad.returncode == 2 and "corrupt" in bad.stderr


def test_evaluate_adds_the_rules_with_the_path_bearing_for_a_guided_policy(tmp_path):
    # A policy told the path bearing (PathPlanning-v2) is compared with the rules given it too.
    args = ["--out", str(tmp_path), "--name", "g", "--episodes", "1", "--no-video", "--path-guidance", *TINY]
    assert _run(args).returncode == 0
    cmd = [str(tmp_path / "g"), "--layout", "heldout_long_wall", "--episodes", "1", "--max-episode-steps", "300"]
    r = subprocess.run(EVALUATE + cmd, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    summaries = json.loads((tmp_path / "g" / "evaluation" / "summary_heldout_long_wall.json").read_text())
    assert [s["policy"] for s in summaries] == ["ddpg", "baseline", "rules_path"]
    assert "rules_path on heldout_long_wall: success " in r.stdout


def test_evaluate_tells_an_actor_stuck_at_a_bound_from_one_that_can_learn(tmp_path):
    # A seed that never learns has an actor at -1 in nearly every state, where tanh passes no gradient
    # (docs/FAILURES.md, session 14): evaluate.py measures it on the states it visits.
    import torch

    from vcep_mj.ddpg import DDPG

    assert _run(["--out", str(tmp_path), "--name", "s", "--episodes", "1", "--no-video", *TINY]).returncode == 0
    agent, _ = DDPG.load(tmp_path / "s" / "checkpoints" / "last.pt")
    with torch.no_grad():
        agent.nets.actor.params[-1].fill_(-100.0)  # the output bias: tanh(-100 + ...) is -1 in float32
    agent.save(tmp_path / "stuck.pt")
    shares = {}
    for name, path in (("fresh", tmp_path / "s" / "checkpoints" / "last.pt"), ("stuck", tmp_path / "stuck.pt")):
        cmd = [str(path), "--episodes", "1", "--no-baseline", "--max-episode-steps", "30", "--record-episode", "-1"]
        cmd += ["--out", str(tmp_path / name)]
        r = subprocess.run(EVALUATE + cmd, capture_output=True, text=True, timeout=300)
        assert r.returncode == 0, r.stderr
        shares[name] = json.loads((tmp_path / name / "summary_default.json").read_text())[0]
        assert "ddpg: the actor outputs exactly -1 at " in r.stdout
    assert shares["stuck"]["actor_at_minus1"] == 1.0 and shares["stuck"]["actor_near_bound"] == 1.0
    assert shares["stuck"]["actor_at_plus1"] == 0.0 and shares["fresh"]["actor_near_bound"] < 0.5


def test_training_runs_without_gl_and_says_so_once(tmp_path):
    env = {**os.environ, "MUJOCO_GL": "disable"}  # what vcep_mj chooses where libEGL is missing
    args = [
        "--out",
        str(tmp_path),
        "--name",
        "nogl",
        "--episodes",
        "2",
        "--eval-every",
        "1",
        "--video-every",
        "0",
        *TINY,
    ]
    r = subprocess.run(TRAIN + args, capture_output=True, text=True, env=env, timeout=300)
    assert r.returncode == 0, r.stderr
    assert (r.stdout + r.stderr).count("videos and MCAP camera frames are off") == 1
    videos = tmp_path / "nogl" / "videos"
    assert not list(videos.glob("*.mp4"))
    assert len(list(videos.glob("*.mcap"))) == 2  # the MCAP needs no GL


def test_resume_with_checkpoint_of_other_shapes_is_refused(tmp_path):
    from vcep_mj.config import Config
    from vcep_mj.ddpg import DDPG

    assert _run(["--out", str(tmp_path), "--name", "s", "--episodes", "1", "--no-video", *TINY]).returncode == 0
    DDPG(8, 2, Config(seed=0)).save(tmp_path / "s" / "checkpoints" / "last.pt")
    r = _run(["--resume", str(tmp_path / "s")])
    assert r.returncode == 2 and "observations of size 8, the env has 6" in r.stderr


def test_background_video_writer_keeps_order_and_reports_errors(tmp_path):
    import numpy as np

    from vcep_mj.recording import _BackgroundWriter

    frames = [np.full((32, 48, 3), 40 * i, dtype=np.uint8) for i in range(6)]
    writer = _BackgroundWriter(imageio.get_writer(tmp_path / "ok.mp4", fps=10, macro_block_size=16), max_frames=2)
    for f in frames:
        writer.append_data(f)
    writer.close()
    written = [float(f.mean()) for f in imageio.get_reader(tmp_path / "ok.mp4")]
    assert len(written) == 6 and written == sorted(written)  # all frames, in order (brightness rises)
    # A frame the encoder refuses (another size) fails in the thread and is raised in the caller,
    # exactly once, whether the thread reaches it before the caller's next frame or only at close.
    for wait_for_thread in (False, True):
        bad = _BackgroundWriter(imageio.get_writer(tmp_path / "bad.mp4", fps=10, macro_block_size=16))
        bad.append_data(frames[0])
        bad.append_data(np.zeros((16, 16, 3), dtype=np.uint8))
        if wait_for_thread:  # the error is in before the next append_data: that call raises it
            while bad._error is None:
                time.sleep(0.01)
        with pytest.raises(Exception, match="size"):
            for f in frames:
                bad.append_data(f)
            bad.close()
        bad.close()  # idempotent, and it does not raise the same error again


def test_evaluate_failures_say_how_each_ended_and_whether_the_oracle_solves_it(tmp_path):
    """A start 0.3 m from a wall, facing it (less than one turning circle): every episode collides
    (and respawns, the default) until the time limit, and the oracle finds no way either. The
    default layout with a 5-step limit: the rules run out of time on a layout the oracle solves."""
    trapped = tmp_path / "trapped.json"
    trapped.write_text(json.dumps({"boxes": [], "start": [2.2, 0.0, 0.0], "goal": [-2.0, 0.0], "name": "trapped"}))
    runs = [
        ([str(trapped)], "trapped", False),
        (["default", "--max-episode-steps", "5"], "default", True),
    ]
    for layout_args, label, solvable in runs:
        out = tmp_path / label
        args = ["--baseline", "--episodes", "2", "--record-episode", "-1", "--failures", "--out", str(out)]
        r = subprocess.run(EVALUATE + args + ["--layout", *layout_args], capture_output=True, text=True, timeout=300)
        assert r.returncode == 0, r.stderr
        failures = json.loads((out / f"failures_{label}.json").read_text())["baseline"]
        assert [f["episode"] for f in failures] == [0, 1]
        assert all(f["oracle_solves"] is solvable for f in failures)
        assert all(f["ended"] == "time limit" and (f["collisions"] == 0) is solvable for f in failures)
        verdict = "reaches the goal" if solvable else "finds no way either"
        assert r.stdout.count(verdict) == 2 and f"2 failed episodes, {0 if solvable else 2} of them" in r.stdout
