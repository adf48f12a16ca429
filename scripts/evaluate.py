"""Evaluate a checkpoint (or the scripted baseline) with deterministic episodes, and record one.

    python scripts/evaluate.py runs/vcep0 --layout heldout_cluttered --episodes 20
    python scripts/evaluate.py runs/vcep0/checkpoints/episode_000100.pt --record-episode 3
    python scripts/evaluate.py --baseline --layout slalom
    python scripts/evaluate.py runs/random0 --layout random --episodes 100 --failures

Prints and saves (`--out`, default: the run folder's `evaluation/`) a summary per policy: success
rate, collisions, path length, SPL and return. With a checkpoint, the scripted baseline runs too
on the same episodes, unless `--no-baseline`; for a policy told the path bearing (`path_guidance`),
also the rules given that bearing (`rules_path`, `vcep_mj.baseline.GUIDED_SENSORS`). With
`--failures`, one line per failed episode of each policy: how it ended (the time limit, or a
collision with `collision="terminate"`), the collisions on the way, how close it came to the goal,
the grid's shortest path, and whether the oracle (`vcep_mj.planner`: a search over the env's own
physics with the whole map known) reaches the goal from that episode's start: a failure the oracle
shares is the layout's, not the policy's. Saved as `failures_<layout>.json`. For a checkpoint it
also gives `actor_at_minus1` and `actor_at_plus1`: the shares of the evaluation's states at which
the actor (the network that learns, not the average that acts) outputs exactly -1 or +1 in
float32, where its gradient through tanh, 1 - a^2, is exactly 0, and `actor_near_bound`, the share
within 0.001 of a bound (a gradient under 0.002). A learned policy may turn at full rate in many
states; an actor at one bound in nearly all of them is a constant that cannot move again, which is
how a seed that never learns looks (docs/FAILURES.md, session 14). Exit code 2 on bad input.
"""

from __future__ import annotations

import argparse
import functools
import sys
from pathlib import Path

import numpy as np

from vcep_mj.baseline import GUIDED_SENSORS, SENSORS, ScriptedPolicy
from vcep_mj.cli import ArgumentParser, fail
from vcep_mj.config import Config
from vcep_mj.ddpg import DDPG
from vcep_mj.fileio import atomic_write_json
from vcep_mj.layouts import layout_label
from vcep_mj.planner import plan_layout
from vcep_mj.recording import EpisodeRecorder, gl_available
from vcep_mj.training import episode_seed, make_env, run_episode, summarize


def _checkpoint_path(target: Path) -> Path:
    return target / "checkpoints" / "last.pt" if target.is_dir() else target


def actor_saturation(agent: DDPG, states: list[np.ndarray]) -> dict[str, float]:
    """The shares of `states` (and action components) at which `agent`'s actor outputs exactly -1
    and exactly +1, where the gradient through its tanh is exactly 0 in float32, and within 0.001
    of either bound, where that gradient is under 0.002."""
    x = np.asarray(states, dtype=np.float32).reshape(1, len(states), -1)
    a = agent.nets.actor.forward_numpy(x, 0)
    return {
        "actor_at_minus1": float(np.mean(a == -1.0)),
        "actor_at_plus1": float(np.mean(a == 1.0)),
        "actor_near_bound": float(np.mean(np.abs(a) > 0.999)),
    }


def evaluate_policy(name, act, reset, cfg, args, out: Path, video: bool, **env_args) -> tuple[dict, list[dict]]:
    """The summary of `args.episodes` deterministic episodes, and (with `--failures`) the failed ones."""
    env = make_env(cfg, layout=args.layout, render_mode="rgb_array" if video else None, **env_args)
    rows, layouts = [], []
    for i in range(args.episodes):
        reset()
        recorder = None
        if i == args.record_episode:
            recorder = EpisodeRecorder(out / f"{name}_{layout_label(args.layout)}_episode{i}", video=video, mcap=True)
        seed = episode_seed(args.seed, i, stream=1)
        if recorder is None:
            rows.append(run_episode(env, act, seed, spl=True))
        else:
            with recorder:
                rows.append(run_episode(env, act, seed, on_step=recorder, spl=True))
        layouts.append(env.unwrapped.layout)  # this episode's, its start pose jittered
    env.close()
    summary = {"policy": name, "layout": args.layout, **summarize(rows)}
    print(
        f"{name:>9} on {args.layout}: success {summary['success_rate']:.2f}, collisions "
        f"{summary['collisions']:.2f}, path {summary['path_length_m']:.2f} m, SPL {summary['spl']:.2f}, "
        f"closest to the goal {summary['closest_m']:.2f} m, "
        f"return {summary['return']:.1f} ({args.episodes} episodes)"
    )
    failures = []
    if args.failures:
        rays = {key: env_args.get(key, getattr(cfg, key)) for key in ("n_rays", "ray_angle_deg")}  # the oracle's
        for i, (row, layout) in enumerate(zip(rows, layouts, strict=True)):
            if not row.success:
                failures.append(_failure(i, row, layout, cfg, rays))
                f = failures[-1]
                print(
                    f"  {name} failed episode {i}: {f['ended']}, {f['collisions']} collisions, closest "
                    f"{f['closest_m']:.2f} m, shortest path {f['shortest_path_m']:.2f} m, oracle "
                    f"{'reaches the goal' if f['oracle_solves'] else 'finds no way either'}"
                )
        print(
            f"  {name}: {len(failures)} failed episodes, "
            f"{sum(not f['oracle_solves'] for f in failures)} of them unsolvable by the oracle too"
        )
    return summary, failures


@functools.cache
def _oracle_solves(layout, n_rays: int, ray_angle_deg: float) -> bool:
    """Whether the oracle reaches the goal from the layout's start with these rays (asked once per
    episode even when both policies fail it with the same sensors)."""
    return plan_layout(
        layout, start_noise_m=0.0, start_noise_yaw_deg=0.0, n_rays=n_rays, ray_angle_deg=ray_angle_deg
    ).found


def _failure(i: int, row, layout, cfg: Config, rays: dict) -> dict:
    """One failed episode: how it ended, and whether the oracle solves its start."""
    timed_out = row.steps >= cfg.max_episode_steps
    return {
        "episode": i,
        "ended": "time limit" if timed_out else "collision",
        "steps": row.steps,
        "collisions": row.collisions,
        "closest_m": row.closest_m,
        "shortest_path_m": row.shortest_path_m,
        "oracle_solves": _oracle_solves(layout, **rays),
        "layout": layout.to_dict(),
    }


def main(argv: list[str] | None = None) -> int:
    p = ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("target", nargs="?", type=Path, help="a run folder or a checkpoint file")
    p.add_argument("--baseline", action="store_true", help="evaluate only the scripted baseline")
    p.add_argument("--no-baseline", action="store_true", help="do not run the scripted baseline beside it")
    p.add_argument("--layout", default="default", help="layout to evaluate on (default: default)")
    p.add_argument("--episodes", type=int, default=10, help="deterministic episodes (default: 10)")
    p.add_argument("--seed", type=int, default=0, help="seed of the episodes' start poses (default: 0)")
    p.add_argument("--max-episode-steps", type=int, default=None, help="time limit (default: the run's)")
    p.add_argument("--record-episode", type=int, default=0, help="episode to record as mp4 + MCAP (-1: none)")
    p.add_argument("--out", type=Path, default=None, help="output folder")
    p.add_argument("--failures", action="store_true", help="list the failed episodes, with the oracle's verdict")
    args = p.parse_args(argv)
    if args.episodes < 1:
        fail(f"--episodes must be >= 1, got {args.episodes}")
    if not 0 <= args.seed < 2**63:
        fail(f"--seed must be an integer in [0, 2**63), got {args.seed}")
    if args.target is None and not args.baseline:
        fail("give a run folder or checkpoint, or --baseline")
    try:
        Config(layout=args.layout)  # validates the name before anything is loaded
        if args.target is not None and not args.baseline:
            ckpt = _checkpoint_path(args.target)
            agent, _ = DDPG.load(ckpt)  # its sizes are checked against its own env below
            cfg = agent.cfg
            probe = make_env(cfg)
            if (agent.obs_dim, agent.action_dim) != (probe.observation_space.shape[0], probe.action_space.shape[0]):
                fail(
                    f"checkpoint {str(ckpt)!r} has obs_dim {agent.obs_dim}, action_dim {agent.action_dim}, but its "
                    f"config's env has {probe.observation_space.shape[0]} and {probe.action_space.shape[0]}"
                )
            out = args.out or (
                ckpt.parent.parent / "evaluation" if args.target.is_dir() else ckpt.parent / "evaluation"
            )
        else:
            agent, cfg = None, Config()
            out = args.out or Path("runs") / "baseline_evaluation"
        limit = {"max_episode_steps": args.max_episode_steps} if args.max_episode_steps is not None else {}
        cfg = Config.from_dict({**cfg.to_dict(), "layout": args.layout, **limit})
        out.mkdir(parents=True, exist_ok=True)
    except ValueError as err:
        fail(str(err))
    except OSError as err:
        fail(f"cannot write to {str(out)!r}: {err.strerror or err}")
    video, reason = gl_available()
    if not video:
        print(f"note: mp4 off, no OpenGL for offscreen rendering ({reason})")
    summaries, failures = [], {}
    if agent is not None:
        states: list[np.ndarray] = []
        policy = agent.policy()

        def act(obs: np.ndarray) -> np.ndarray:
            states.append(obs)
            return policy(obs)

        summary, failures["ddpg"] = evaluate_policy("ddpg", act, lambda: None, cfg, args, out, video)
        summary |= actor_saturation(agent, states)
        print(
            f"     ddpg: the actor outputs exactly -1 at {summary['actor_at_minus1']:.2f} and exactly +1 at "
            f"{summary['actor_at_plus1']:.2f} of the states (no gradient there), within 0.001 of a bound at "
            f"{summary['actor_near_bound']:.2f}"
        )
        summaries.append(summary)
    if agent is None or not args.no_baseline:
        policy = ScriptedPolicy()
        summary, failures["baseline"] = evaluate_policy(
            "baseline", policy, policy.reset, cfg, args, out, video, **SENSORS
        )
        summaries.append(summary)
    if agent is not None and cfg.path_guidance and not args.no_baseline:
        policy = ScriptedPolicy()
        summary, failures["rules_path"] = evaluate_policy(
            "rules_path", policy, policy.reset, cfg, args, out, video, **GUIDED_SENSORS
        )
        summaries.append(summary)
    path = out / f"summary_{layout_label(args.layout)}.json"
    atomic_write_json(path, summaries)
    print(f"wrote {path}")
    if args.failures:
        path = out / f"failures_{layout_label(args.layout)}.json"
        atomic_write_json(path, failures)
        print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
