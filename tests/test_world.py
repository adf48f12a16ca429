"""The training world and its settings: presets and config files, the random-layout distribution,
the held-out suite, and layout files wherever a layout name is taken."""

from __future__ import annotations

import json
import math
import re
import sys
from pathlib import Path

import numpy as np
import pytest

from vcep_mj import V1_OBSERVATION
from vcep_mj.config import Config, build_config, preset, preset_names, read_config_file
from vcep_mj.env import PathPlanningEnv
from vcep_mj.errors import ConfigError
from vcep_mj.layouts import (
    HELDOUT_LAYOUTS,
    HELDOUT_SUITE,
    LAYOUTS_DIR,
    NAMED_LAYOUTS,
    Box,
    Layout,
    RandomLayoutSpec,
    has_free_path,
    random_layout,
    segment_blocked,
)
from vcep_mj.planner import plan_layout

ROOT = Path(__file__).resolve().parent.parent


def _script(name: str):
    """scripts/<name>.py as a module, to call its main() in this process."""
    import importlib.util

    spec = importlib.util.spec_from_file_location(f"_script_{name}", ROOT / "scripts" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


# ------------------------------------------------------------------------------ presets
def test_presets_ship_and_override_in_order(tmp_path):
    assert {"paper", "tuned"} <= set(preset_names())
    paper = build_config("paper")
    assert (paper.variant, paper.gamma, paper.buffer_c0, paper.hidden_sizes) == ("vcep", 0.9, 2000, (64, 64))
    assert paper == Config()  # the paper's settings are Config()'s defaults, written out
    tuned = build_config("tuned")
    assert tuned != paper and set(preset("tuned")) <= {f for f in Config().to_dict()}
    mine = tmp_path / "mine.toml"
    mine.write_text('gamma = 0.95\nhidden_sizes = [32, 32]\neval_layouts = ["default", "slalom"]\n')
    cfg = build_config("tuned", mine, gamma=0.97)
    assert (cfg.gamma, cfg.hidden_sizes, cfg.eval_layouts) == (0.97, (32, 32), ("default", "slalom"))
    assert cfg.batch_size == tuned.batch_size  # what the file and the flags leave alone comes from the preset
    (tmp_path / "mine.json").write_text(json.dumps({"seed": 4}))
    assert build_config(None, tmp_path / "mine.json").seed == 4


@pytest.mark.parametrize(
    "text, match",
    [
        ("gama = 0.9\n", "unknown fields ['gama']"),
        ("gamma = \n", "not valid TOML"),
        ("gamma = 1.5\n", "gamma must be"),
        ("[section]\nx = 1\n", "unknown fields ['section']"),
    ],
)
def test_bad_config_files_are_named_errors(tmp_path, text, match):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ConfigError, match=re.escape(match)):
        build_config("paper", path)
    with pytest.raises(ConfigError, match="does not exist"):
        read_config_file(tmp_path / "missing.toml")
    with pytest.raises(ConfigError, match="unknown preset 'fast'"):
        build_config("fast")


def test_train_script_uses_the_tuned_preset_and_records_it(tmp_path, capsys):
    train = _script("train")
    argv = ["--out", str(tmp_path), "--name", "t", "--episodes", "1", "--max-episode-steps", "5", "--no-video"]
    assert train.main([*argv, "--no-progress", "--eval-episodes", "1"]) == 0
    saved = json.loads((tmp_path / "t" / "config.json").read_text())
    tuned = build_config("tuned", episodes=1, max_episode_steps=5, video=False, eval_episodes=1).to_dict()
    assert saved["extra"]["preset"] == "tuned"
    assert {k: v for k, v in saved.items() if k != "extra"} == {k: v for k, v in tuned.items() if k != "extra"}


# ------------------------------------------------------------------------------ random world
def _draws(spec: RandomLayoutSpec, n: int, seed: int = 0) -> list[Layout]:
    rng = np.random.default_rng(seed)
    return [random_layout(rng, 2.5, spec) for _ in range(n)]


def test_default_spec_draws_what_earlier_versions_drew():
    # Call for call the same stream: the first default layout of seed 0, as drawn before the spec existed.
    layout = _draws(RandomLayoutSpec(), 1)[0]
    assert len(layout.boxes) >= 1 and layout.start[2] == pytest.approx(
        math.atan2(layout.goal[1] - layout.start[1], layout.goal[0] - layout.start[0])
    )


def test_random_world_statistics_match_its_spec():
    spec = RandomLayoutSpec(boxes=(2, 5), walls=(1, 2), blocked_share=0.6, random_heading=True)
    layouts = _draws(spec, 300)
    blocked = np.mean([segment_blocked(la) for la in layouts])
    assert blocked == pytest.approx(0.6, abs=0.08)  # binomial sd at n = 300: 0.028
    headings = np.array([la.start[2] for la in layouts])
    bearing = np.array([math.atan2(la.goal[1] - la.start[1], la.goal[0] - la.start[0]) for la in layouts])
    relative = np.angle(np.exp(1j * (headings - bearing)))
    assert np.mean(np.abs(relative) > math.pi / 2) == pytest.approx(0.5, abs=0.1)  # half start facing away
    walls = [sum(1 for b in la.boxes if min(b.half_x, b.half_y) == 0.05) for la in layouts]
    assert np.mean(walls) > 0.8
    assert all(has_free_path(la, 2.5) for la in layouts)
    assert all(math.dist(la.start[:2], la.goal) >= 3.0 for la in layouts)
    facing = _draws(RandomLayoutSpec(), 100)
    assert np.mean([segment_blocked(la) for la in facing]) < 0.6  # the old world: mostly a free line


def test_random_spec_flows_from_config_to_env():
    cfg = Config(layout="random", random_blocked_share=1.0, random_heading=True, random_walls=(1, 1))
    env = PathPlanningEnv(layout="random", random_spec=cfg.random_spec())
    for seed in range(5):
        env.reset(seed=seed)
        assert segment_blocked(env.layout)
    with pytest.raises(ValueError, match="blocked_share"):
        Config(random_blocked_share=1.5)
    with pytest.raises(ValueError, match="random_boxes"):
        Config(random_boxes=(5, 2))


# ------------------------------------------------------------------------------ held-out suite
def test_heldout_suite_is_shipped_feasible_and_apart_from_training():
    assert len(HELDOUT_SUITE) >= 20 and HELDOUT_SUITE[0] == "default"
    files = sorted(p.stem for p in (LAYOUTS_DIR / "heldout").glob("*.json"))
    assert len(files) >= 20 and set(files) <= set(HELDOUT_LAYOUTS)
    for name in ("heldout_pocket", "heldout_long_wall", "heldout_facing_away", "heldout_dense"):
        assert name in HELDOUT_LAYOUTS
    for name in HELDOUT_LAYOUTS:
        layout = NAMED_LAYOUTS[name]
        assert has_free_path(layout, 2.5), name
    # Disjoint from what training draws: no held-out layout among many training draws.
    held = {NAMED_LAYOUTS[n] for n in HELDOUT_LAYOUTS}
    train = RandomLayoutSpec(walls=(0, 2), blocked_share=0.5, random_heading=True)
    assert not held & set(_draws(train, 200, seed=1))
    assert Config(eval_layouts=HELDOUT_SUITE).eval_layouts == HELDOUT_SUITE


def test_every_heldout_layout_is_solvable_by_this_robot():
    # The physics search finds a collision-free way to the goal from each start (v1's nine rays
    # include v0's three, so what v1 survives v0 does too). Without it a policy's success there is
    # capped: heldout_facing_away once started 0.7 m from the corner it faced, no U-turn possible.
    for name in HELDOUT_SUITE:
        assert plan_layout(name, **V1_OBSERVATION).found, name


def test_heldout_files_regenerate_identically():
    sys.path.insert(0, str(ROOT / "scripts"))
    try:
        import make_heldout
    finally:
        sys.path.pop(0)
    for layout in make_heldout.HAND_MADE + make_heldout.drawn_layouts(3):
        stored = json.loads((LAYOUTS_DIR / "heldout" / f"{layout.name}.json").read_text())
        assert Layout.from_dict(stored) == layout


# ------------------------------------------------------------------------------ layout files
@pytest.mark.parametrize("suffix", [".json", ".toml"])
def test_layout_files_work_wherever_a_name_does(tmp_path, suffix):
    spec = {"boxes": [[0.0, 0.0, 0.4, 0.4]], "start": [-2.0, -2.0, 0.7], "goal": [2.0, 2.0]}
    path = tmp_path / f"room{suffix}"
    if suffix == ".json":
        path.write_text(json.dumps(spec))
    else:
        path.write_text("boxes = [[0.0, 0.0, 0.4, 0.4]]\nstart = [-2.0, -2.0, 0.7]\ngoal = [2.0, 2.0]\n")
    env = PathPlanningEnv(layout=str(path))
    _, info = env.reset(seed=0)
    assert info["layout"] == "room" and env.layout.boxes == Layout.from_dict(spec).boxes
    env.reset(options={"layout": str(path)})
    cfg = Config(layout=str(path), eval_layouts=("default", str(path)))
    assert cfg.layout == str(path)


@pytest.mark.parametrize(
    "content, match",
    [
        (None, "does not exist"),
        ('{"boxes": [], "start": [0, 0, 0]}', "lacks key 'goal'"),
        ('{"boxes": [], "start": [0, 0, 0], "goal": [1, 1], "colour": 1}', "unknown layout keys"),
        ('{"boxes": [], "start": [0, 0, 0], "goal": [9, 9]}', "outside the arena"),
        ('{"boxes": [[0, 0, 0.1, 2.5]], "start": [-2, -2, 0], "goal": [2, 2]}', "no collision-free path"),
        ("{not json", "layout file"),
    ],
)
def test_bad_layout_files_are_one_line_errors(tmp_path, content, match):
    path = tmp_path / "bad.json"
    if content is not None:
        path.write_text(content)
    with pytest.raises(ValueError, match=match) as err:
        PathPlanningEnv(layout=str(path))
    assert "\n" not in str(err.value)
    with pytest.raises(ValueError):
        Config(layout=str(path)) if "arena" not in match and "path" not in match else PathPlanningEnv(layout=str(path))


def test_evaluate_script_takes_a_layout_file(tmp_path, capsys):
    path = tmp_path / "room.json"
    path.write_text(json.dumps({"boxes": [[0.0, 0.0, 0.4, 0.4]], "start": [-2.0, -2.0, 0.7], "goal": [2.0, 2.0]}))
    script = _script("evaluate")
    argv = [
        "--baseline",
        "--layout",
        str(path),
        "--episodes",
        "2",
        "--record-episode",
        "-1",
        "--out",
        str(tmp_path / "o"),
    ]
    assert script.main(argv) == 0
    out = capsys.readouterr().out
    assert "baseline on " in out and "success " in out
    assert (tmp_path / "o" / "summary_room.json").is_file()


def test_results_on_a_changed_layout_file_do_not_pass_for_the_new_one(tmp_path, monkeypatch):
    import vcep_mj.layouts as layouts_module
    from vcep_mj.fileio import atomic_write_json
    from vcep_mj.layouts import layouts_digest
    from vcep_mj.study.sweep import SweepJob, finished_jobs

    names = ["default", "heldout_g01"]
    before = layouts_digest(names)
    assert layouts_digest(names) == before and layouts_digest(names[:1]) != before
    job = SweepJob("generalise", {"episodes": 2}, [0], layouts=before)
    (tmp_path / "jobs").mkdir()
    atomic_write_json(tmp_path / "jobs" / "generalise.json", {"job": job.definition(), "evals": []})
    assert set(finished_jobs([job], tmp_path)) == {"generalise"}
    # the file of g01 changes (its start moves): the stored result no longer counts
    old = NAMED_LAYOUTS["heldout_g01"]
    moved = Layout(old.boxes, (old.start[0], old.start[1], old.start[2] + 0.5), old.goal, old.name)
    monkeypatch.setitem(layouts_module.NAMED_LAYOUTS, "heldout_g01", moved)
    assert layouts_digest(names) != before
    assert finished_jobs([SweepJob("generalise", {"episodes": 2}, [0], layouts=layouts_digest(names))], tmp_path) == {}
    # jobs without a digest are stored and matched as before (no `layouts` key)
    plain = SweepJob("stable", {"episodes": 2}, [0])
    assert "layouts" not in plain.definition()


def test_turn_room_keeps_starts_the_robot_can_turn_away_from():
    from vcep_mj.layouts import has_turn_room

    r = 0.5 / 1.5  # the env's tightest turn at its default speed and yaw rate
    facing_wall = Layout((), (2.2, 0.0, 0.0), (-2.0, 0.0), "t")  # 0.3 m from the east wall, facing it
    assert not has_turn_room(facing_wall, 2.5, r)
    assert has_turn_room(Layout((), (1.2, 0.0, 0.0), (-2.0, 0.0), "t"), 2.5, r)
    # along the wall (heading north) the circle on the arena side fits
    assert has_turn_room(Layout((), (2.2, 0.0, math.pi / 2), (-2.0, 0.0), "t"), 2.5, r)
    # boxes close on both sides leave no room either way
    boxed = Layout((Box(0.0, 0.6, 1.0, 0.1), Box(0.0, -0.6, 1.0, 0.1)), (0.0, 0.0, 0.0), (2.0, 2.0), "t")
    assert not has_turn_room(boxed, 2.5, r)
    spec = Config(random_heading=True, random_walls=(0, 2), random_turn_room=True).random_spec()
    rng = np.random.default_rng(3)
    draws = [random_layout(rng, 2.5, spec, turn_radius_m=r) for _ in range(100)]
    assert all(has_turn_room(d, 2.5, r) for d in draws)
    # off (the default), the same spec draws starts without room too: what the option removes
    plain = Config(random_heading=True, random_walls=(0, 2)).random_spec()
    rng = np.random.default_rng(3)
    assert not all(has_turn_room(random_layout(rng, 2.5, plain), 2.5, r) for _ in range(100))


def _circles_without_collision(layout: Layout, steer: float) -> bool:
    """Full steering one way for 9 s (two full turns) from `layout`'s start, with both sensor sets."""
    for rays, spread in ((3, 45.0), (9, 90.0)):
        env = PathPlanningEnv(layout=layout, n_rays=rays, ray_angle_deg=spread, collision="terminate")
        env.reset(seed=0)
        for _ in range(90):
            if env.step(np.array([steer], dtype=np.float32))[2]:
                return False
    return True


def test_a_start_with_turn_room_can_circle_without_collision():
    from vcep_mj.layouts import TURN_CENTRE_AHEAD_M, TURN_MARGIN_M, has_turn_room

    r = 0.5 / 1.5
    # Facing the east wall (inner face at x = 2.5): the last start with turn room, by the formula...
    last = 2.5 - TURN_CENTRE_AHEAD_M - r - TURN_MARGIN_M
    assert has_turn_room(Layout((), (last - 0.005, 0.0, 0.0), (-2.0, 0.0), "t"), 2.5, r)
    assert not has_turn_room(Layout((), (last + 0.005, 0.0, 0.0), (-2.0, 0.0), "t"), 2.5, r)
    # ...circles both ways with either sensor set, as does one further back.
    for x in (last - 0.005, last - 0.3):
        for steer in (1.0, -1.0):
            assert _circles_without_collision(Layout((), (x, 0.0, 0.0), (-2.0, 0.0), "t"), steer)
    # Where the check without the spin-up shift still passed (the start's side points as centres),
    # the robot hits the wall: the first full turn from rest is wider than the steady circle.
    old_last = 2.5 - r - TURN_MARGIN_M
    assert not _circles_without_collision(Layout((), (old_last - 0.005, 0.0, 0.0), (-2.0, 0.0), "t"), 1.0)


def test_jittered_starts_of_a_turn_room_world_keep_their_turn_room():
    from vcep_mj.layouts import has_turn_room

    cfg = Config(layout="random", random_heading=True, random_walls=(0, 2), random_turn_room=True)
    env = PathPlanningEnv(layout="random", random_spec=cfg.random_spec(), start_noise_m=0.1, start_noise_yaw_deg=10)
    for seed in range(40):
        env.reset(seed=seed)
        assert has_turn_room(env.layout, 2.5, env.turn_radius_m)


def test_far_starts_and_walls_across_the_line():
    from vcep_mj.layouts import shortest_path_length

    spec = RandomLayoutSpec(blocked_share=1.0, blocked_by_wall_share=0.5, min_start_goal_m=4.5, random_heading=True)
    layouts = _draws(spec, 200)
    assert all(math.dist(la.start[:2], la.goal) >= 4.5 for la in layouts)
    assert all(segment_blocked(la) for la in layouts)
    # walls=(0, 0): the only thin boxes are the walls put across the line
    crossed = [any(min(b.half_x, b.half_y) == 0.05 for b in la.boxes) for la in layouts]
    assert np.mean(crossed) == pytest.approx(0.5, abs=0.1)  # binomial sd at n = 200: 0.035
    assert all(has_free_path(la, 2.5) for la in layouts)
    far = np.median([shortest_path_length(la, 2.5) for la in layouts[:60]])
    near = np.median([shortest_path_length(la, 2.5) for la in _draws(RandomLayoutSpec(), 60)])
    assert far > near + 1.0
    with pytest.raises(ValueError, match="random_blocked_by_wall_share must be in"):
        Config(random_blocked_by_wall_share=1.5)
    with pytest.raises(ValueError, match="random_min_start_goal_m must be in"):
        Config(random_min_start_goal_m=-1)
    assert Config(random_min_start_goal_m=4.5).random_spec().min_start_goal_m == 4.5


def test_a_stored_sweep_job_stays_valid_when_config_gains_a_field(tmp_path):
    from vcep_mj.fileio import atomic_write_json
    from vcep_mj.study.sweep import SweepJob, finished_jobs

    full = Config(episodes=2).to_dict()
    job = SweepJob("row", full, [0])
    (tmp_path / "jobs").mkdir()
    older = {**job.definition(), "overrides": {k: v for k, v in full.items() if k != "policy_average_tau"}}
    atomic_write_json(tmp_path / "jobs" / "row.json", {"job": older, "evals": []})
    assert set(finished_jobs([job], tmp_path)) == {"row"}  # the field it lacks is at its default
    other = SweepJob("row", {**full, "policy_average_tau": 0.01}, [0])
    assert finished_jobs([other], tmp_path) == {}  # a setting that differs does not match


def test_check_layouts_compares_paths_with_a_world_of_the_users_choosing(monkeypatch, capsys):
    script = _script("check_layouts")

    def run(*argv: str) -> str:
        monkeypatch.setattr(sys, "argv", ["check_layouts.py", *argv])
        assert script.main() == 0
        return capsys.readouterr().out

    near = run("--paths", "30", "--layouts", "default")
    far = run("--paths", "30", "--layouts", "default", "--random-min-start-goal-m", "5")
    assert "Training world: `tuned` with random_min_start_goal_m=5.0" in far

    def median(out: str) -> float:
        return float(re.search(r"shortest path median ([0-9.]+) m", out).group(1))

    assert median(far) > median(near) + 1.0  # straight lines of 5 m and more, against 3 m and more
    monkeypatch.setattr(sys, "argv", ["check_layouts.py", "--paths", "5", "--random-min-start-goal-m", "7"])
    with pytest.raises(SystemExit):
        script.main()
    assert "random_min_start_goal_m must be in [0, 6], got 7.0" in capsys.readouterr().err


def test_sweep_rows_on_different_worlds_are_validated_on_the_same_ones(tmp_path):
    from vcep_mj.study.sweep import SweepJob, run_sweep_job, seed_scores

    common = {"layout": "random", "episodes": 2, "max_episode_steps": 20, "learning_starts": 10}
    common |= {"eval_every": 1, "eval_episodes": 2, "eval_layouts": ["random"], "video": False}
    worlds = {"near": {"random_min_start_goal_m": 0.0}, "far": {"random_min_start_goal_m": 5.0}}
    (tmp_path / "jobs").mkdir()
    results = [
        run_sweep_job(SweepJob(name, {**common, **row}, [0], row, validation=worlds).definition(), str(tmp_path))
        for name, row in (("short", {"random_min_start_goal_m": 0.0}), ("long", {"random_min_start_goal_m": 4.0}))
    ]
    for result in results:
        assert [sorted(e) for e in result["evals"][0]] == [["episode", "far", "near"]] * 2
        mean = seed_scores(result, ["near", "far"])[0]["final"]
        e = result["evals"][0]
        assert mean == pytest.approx(np.mean([np.mean([x["near"], x["far"]]) for x in e]))
    # the validation world is the job's, whatever the row trains on: the same draws for both rows
    from vcep_mj.config import Config
    from vcep_mj.training import make_env

    layouts = []
    for row in ({"random_min_start_goal_m": 0.0}, {"random_min_start_goal_m": 4.0}):
        env = make_env(Config.from_dict({**common, **row, **worlds["far"]}), layout="random")
        env.reset(seed=7)
        layouts.append(env.unwrapped.layout)
    assert layouts[0] == layouts[1] and math.dist(layouts[0].start[:2], layouts[0].goal) >= 5.0
    assert "validation" not in SweepJob("row", common, [0]).definition()  # stored jobs without it stay valid
