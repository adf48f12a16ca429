"""A training run on disk: config, metrics, TensorBoard, checkpoints, evaluations, videos, resume.

Run folder layout (`runs/<name>/`):

| path                         | written                          | content                                   |
|------------------------------|----------------------------------|-------------------------------------------|
| `config.json`                | at start (atomic)                | the full `Config`                         |
| `metrics.csv`                | every episode (one fsynced line) | per-episode training metrics              |
| `eval.csv`                   | every evaluation                 | deterministic evaluation per layout       |
| `baseline.json`              | at start                         | the scripted baseline on the eval layouts |
| `tb/`                        | every episode                    | TensorBoard events, the same scalars      |
| `checkpoints/last.pt`        | every `checkpoint_every` and end | everything to resume exactly (atomic)     |
| `checkpoints/episode_N.pt`   | same                             | a copy kept per checkpoint                |
| `videos/episode_N_<layout>.mcap` | every evaluation             | first evaluation episode, for Foxglove    |
| `videos/episode_N_<layout>.mp4`  | evaluations at `video_every` | the same episode rendered (10 fps)        |
| `summary.json`               | at the end                       | final evaluation and timings              |
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import signal
import time
from pathlib import Path
from typing import Any

import gymnasium as gym
import torch

from vcep_mj.baseline import ScriptedPolicy
from vcep_mj.cli import UsageError
from vcep_mj.config import Config
from vcep_mj.ddpg import DDPG
from vcep_mj.recording import EpisodeRecorder, clean_partials, gl_available
from vcep_mj.training import EpisodeStats, evaluate, make_env, train_episode

METRIC_FIELDS = list(EpisodeStats.__dataclass_fields__)
EVAL_FIELDS = ["episode", "layout", "success_rate", "collisions", "path_length_m", "spl", "return", "steps", "episodes"]


class Interrupted(Exception):
    """Raised inside an evaluation episode when SIGINT/SIGTERM arrived."""


def atomic_write_text(path: Path, text: str) -> None:
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    with open(tmp, "w") as f:
        f.write(text)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def append_csv_row(path: Path, fields: list[str], row: dict[str, Any]) -> None:
    """Append one row with a single write and fsync, writing the header first if the file is new."""
    if not path.exists():
        atomic_write_text(path, ",".join(fields) + "\n")
    buf = io.StringIO()
    csv.DictWriter(buf, fieldnames=fields, extrasaction="ignore").writerow(row)
    fd = os.open(path, os.O_WRONLY | os.O_APPEND)
    try:
        os.write(fd, buf.getvalue().encode())
        os.fsync(fd)
    finally:
        os.close(fd)


def truncate_csv(path: Path, last_episode: int) -> None:
    """Keep the header and rows with episode <= last_episode (drops what a killed run wrote after
    its last checkpoint, and any half-written last line)."""
    if not path.exists():
        return
    lines = path.read_text().splitlines(keepends=True)
    if not lines:
        return
    keep = [lines[0]]
    n_fields = lines[0].count(",") + 1
    for line in lines[1:]:
        if not line.endswith("\n"):
            break
        try:
            rows = list(csv.reader([line]))
            episode = int(rows[0][0])
        except (ValueError, IndexError):
            break
        if len(rows[0]) != n_fields:
            break
        if episode <= last_episode:
            keep.append(line)
    atomic_write_text(path, "".join(keep))


class Run:
    """Owns a run folder. `Run.create(...)` for a new run, `Run.resume(...)` to continue one."""

    def __init__(self, run_dir: Path, cfg: Config, agent: DDPG, env: gym.Env, start_episode: int, log=print) -> None:
        self.dir, self.cfg, self.agent, self.start_episode, self.log = run_dir, cfg, agent, start_episode, log
        self.ckpt_dir = run_dir / "checkpoints"
        self.video_dir = run_dir / "videos"
        self.stop_signal: str | None = None
        self._saved_episode = -1
        self.videos = cfg.video
        if self.videos:
            ok, reason = gl_available()
            if not ok:
                self.videos = False
                self.log(f"note: videos and MCAP camera frames are off: no OpenGL for offscreen rendering ({reason})")
        self.env = env  # the training env: `create` and `resume` make it (and read the agent's sizes from it)
        render = "rgb_array" if self.videos else None
        self.eval_envs = {
            layout: make_env(cfg, layout=layout, render_mode=render, width=cfg.video_width, height=cfg.video_height)
            for layout in cfg.eval_layouts
        }

    # ------------------------------------------------------------------------------ creation
    @classmethod
    def create(cls, run_dir: Path, cfg: Config, overwrite: bool = False, log=print) -> Run:
        run_dir = Path(run_dir)
        if run_dir.exists() and any(run_dir.iterdir()):
            if not overwrite:
                raise UsageError(f"run folder {str(run_dir)!r} exists; pass --resume {run_dir} or --overwrite")
            for sub in ("metrics.csv", "eval.csv", "summary.json", "baseline.json"):
                (run_dir / sub).unlink(missing_ok=True)
            for folder in ("checkpoints", "videos", "tb"):
                for p in sorted((run_dir / folder).rglob("*"), reverse=True) if (run_dir / folder).exists() else []:
                    p.unlink() if p.is_file() else p.rmdir()
        _make_writable(run_dir)
        atomic_write_text(run_dir / "config.json", json.dumps(cfg.to_dict(), indent=2) + "\n")
        torch.set_num_threads(max(1, cfg.torch_threads))
        env = make_env(cfg)  # the training env, also read for the agent's sizes
        agent = DDPG(env.observation_space.shape[0], env.action_space.shape[0], cfg)
        run = cls(run_dir, cfg, agent, env, start_episode=1, log=log)
        run._write_baseline()
        return run

    @classmethod
    def resume(cls, run_dir: Path, log=print) -> Run:
        run_dir = Path(run_dir)
        config_path, ckpt = run_dir / "config.json", run_dir / "checkpoints" / "last.pt"
        if not config_path.is_file():
            raise UsageError(f"{str(run_dir)!r} is not a run folder (no config.json)")
        if not ckpt.is_file():
            raise UsageError(f"run {str(run_dir)!r} has no checkpoint yet (checkpoints/last.pt); start it again")
        try:
            cfg = Config.from_dict(json.loads(config_path.read_text()))
        except (ValueError, TypeError) as err:
            raise UsageError(f"config.json of {str(run_dir)!r} is unreadable: {err}") from None
        _make_writable(run_dir)
        torch.set_num_threads(max(1, cfg.torch_threads))
        env = make_env(cfg)
        try:
            agent, _ = DDPG.load(ckpt, env.observation_space.shape[0], env.action_space.shape[0])
        except ValueError as err:
            raise UsageError(str(err)) from None
        done = agent.episode
        truncate_csv(run_dir / "metrics.csv", done)
        truncate_csv(run_dir / "eval.csv", done)
        for p in clean_partials(run_dir):
            log(f"removed half-written {p.name}")
        return cls(run_dir, cfg, agent, env, start_episode=done + 1, log=log)

    # ------------------------------------------------------------------------------ training
    def train(self, progress: bool = True) -> dict[str, Any]:
        from torch.utils.tensorboard import SummaryWriter
        from tqdm import tqdm

        cfg, agent = self.cfg, self.agent
        tb = SummaryWriter(str(self.dir / "tb"), purge_step=self.start_episode)
        previous = {s: signal.signal(s, self._on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
        t_start = time.perf_counter()
        steps_total = 0
        last_eval: dict[str, Any] = {}
        bar = tqdm(
            range(self.start_episode, cfg.episodes + 1),
            initial=self.start_episode - 1,
            total=cfg.episodes,
            disable=not progress,
            unit="ep",
            dynamic_ncols=True,
        )
        try:
            for episode in bar:
                stats = train_episode(self.env, agent, episode)
                steps_total += stats.steps
                append_csv_row(self.dir / "metrics.csv", METRIC_FIELDS, stats.as_row())
                self._tb_train(tb, stats)
                sps = steps_total / max(time.perf_counter() - t_start, 1e-9)
                bar.set_postfix(
                    ret=f"{stats.episode_return:.1f}",
                    ok=int(stats.success),
                    col=stats.collisions,
                    cap=stats.capacity,
                    buf=stats.buffer_size,
                    sps=f"{sps:.0f}",
                    refresh=False,
                )
                tb.add_scalar("speed/env_steps_per_s", sps, episode)
                last = episode == cfg.episodes
                if last or (cfg.eval_every and episode % cfg.eval_every == 0):
                    last_eval = self._evaluate(episode, tb)
                if last or (cfg.checkpoint_every and episode % cfg.checkpoint_every == 0) or self.stop_signal:
                    self._checkpoint(episode)
                if self.stop_signal:
                    raise Interrupted
        except Interrupted:
            bar.close()
            tb.close()
            if self._saved_episode != agent.episode:
                self._checkpoint(agent.episode)
            self.log(
                f"\n{self.stop_signal}: stopped after episode {agent.episode}; checkpoint saved. "
                f"Resume with: python scripts/train.py --resume {self.dir}"
            )
            raise
        finally:
            for s, h in previous.items():
                signal.signal(s, h)
            tb.close()
        wall = time.perf_counter() - t_start
        summary = {
            "episodes": cfg.episodes,
            "wall_s_this_session": wall,
            "env_steps_this_session": steps_total,
            "env_steps_per_s": steps_total / max(wall, 1e-9),
            "final_eval": last_eval,
        }
        atomic_write_text(self.dir / "summary.json", json.dumps(summary, indent=2) + "\n")
        return summary

    def _on_signal(self, signum, frame) -> None:
        self.stop_signal = signal.Signals(signum).name
        # A second Ctrl-C stops at once (the last checkpoint still stands).
        signal.signal(signum, signal.SIG_DFL if signum != signal.SIGINT else signal.default_int_handler)

    def _checkpoint(self, episode: int) -> None:
        self._saved_episode = episode
        self.ckpt_dir.mkdir(parents=True, exist_ok=True)
        self.agent.save(self.ckpt_dir / f"episode_{episode:06d}.pt")
        self.agent.save(self.ckpt_dir / "last.pt")

    def _tb_train(self, tb, s: EpisodeStats) -> None:
        ep = s.episode
        tb.add_scalar("train/return", s.episode_return, ep)
        tb.add_scalar("train/success", float(s.success), ep)
        tb.add_scalar("train/collisions", s.collisions, ep)
        tb.add_scalar("train/steps", s.steps, ep)
        tb.add_scalar("buffer/capacity", s.capacity, ep)
        tb.add_scalar("buffer/size", s.buffer_size, ep)
        if not math.isnan(s.critic_loss):
            tb.add_scalar("loss/critic", s.critic_loss, ep)
            tb.add_scalar("loss/actor", s.actor_loss, ep)

    def _evaluate(self, episode: int, tb) -> dict[str, Any]:
        results = {}
        every = self.cfg.video_every
        mp4 = self.videos and (every == 0 or episode % every == 0 or episode == self.cfg.episodes)
        for layout, env in self.eval_envs.items():
            stem = self.video_dir / f"episode_{episode:06d}_{layout}"
            self.video_dir.mkdir(parents=True, exist_ok=True)
            recorder = EpisodeRecorder(
                stem,
                video=mp4,
                mcap=self.cfg.video,
                mcap_images=self.cfg.mcap_images and self.videos,
                capacity=self.agent.buffer.capacity,
                buffer_size=len(self.agent.buffer),
            )

            def hook(env_, action, reward, info, _rec=recorder):
                if self.stop_signal:
                    raise Interrupted
                _rec(env_, action, reward, info)

            with recorder:
                summary = evaluate(env, self.agent.act, self.cfg.eval_episodes, self.cfg.seed, on_step_first=hook)
            row = {"episode": episode, "layout": layout, **summary}
            append_csv_row(self.dir / "eval.csv", EVAL_FIELDS, row)
            for key in ("success_rate", "collisions", "spl", "return", "path_length_m"):
                tb.add_scalar(f"eval/{layout}/{key}", summary[key], episode)
            results[layout] = summary
        return results

    def _write_baseline(self) -> None:
        policy = ScriptedPolicy()
        out = {}
        for layout, env in self.eval_envs.items():
            out[layout] = evaluate(env, policy, self.cfg.eval_episodes, self.cfg.seed, reset_policy=policy.reset)
        atomic_write_text(self.dir / "baseline.json", json.dumps(out, indent=2) + "\n")


def _make_writable(run_dir: Path) -> None:
    try:
        run_dir.mkdir(parents=True, exist_ok=True)
        probe = run_dir / f".write-test-{os.getpid()}"
        probe.write_text("ok")
        probe.unlink()
    except OSError as err:
        raise UsageError(f"cannot write to run folder {str(run_dir)!r}: {err.strerror or err}") from None
