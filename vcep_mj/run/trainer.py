"""A training run: the loop of `vcep_mj.training` filling a `RunFolder`, with TensorBoard, a
progress bar, periodic evaluations (recorded to mp4 and MCAP), checkpoints, signals and resume.

`Run.create(path, cfg)` starts a run, `Run.resume(path)` continues one from its last checkpoint;
`run.train()` trains to the end of the budget. SIGINT or SIGTERM finishes the current episode,
saves a checkpoint and raises `Interrupted` (a second Ctrl-C stops at once; the last checkpoint
still stands). The resumed run equals the uninterrupted one (tests/test_train_script.py).

What can go wrong, and what happens (tests/test_faults.py):
- a signal during an evaluation: the checkpoint of that episode is saved, the half-made recording
  deleted, and the resumed run does that evaluation again before it trains on;
- `last.pt` unreadable (killed while it was written): resume from the newest `episode_N.pt`;
- `config.json` other than the checkpoint's, or CSVs that lack rows the checkpoint has done:
  `RunFolderError`, nothing changed;
- a run resumed after its end: `complete` is True and `train()` changes nothing;
- a learner that diverges (non-finite actions or parameters): `DivergedError`, and no checkpoint of
  the diverged state is written (the last good one stays);
- a full disk: `RunFolderError` naming the folder and its free space; the last complete
  checkpoint and CSV rows stay, and no recording gets a final name unless it is complete.
"""

from __future__ import annotations

import errno
import math
import shutil
import signal
import time
from pathlib import Path
from typing import Any

import gymnasium as gym
import torch

from vcep_mj.baseline import SENSORS, ScriptedPolicy
from vcep_mj.config import Config
from vcep_mj.ddpg import DDPG
from vcep_mj.errors import CheckpointError, DivergedError, RecordingError, RunFolderError
from vcep_mj.fileio import remove_temp_files
from vcep_mj.recording import EpisodeRecorder, gl_available
from vcep_mj.run.folder import RunFolder
from vcep_mj.training import EpisodeStats, evaluate, make_env, train_episodes


class Interrupted(Exception):
    """SIGINT or SIGTERM stopped the run; a checkpoint of the last finished episode was saved."""


class Run:
    """One agent's training run in a folder. `Run.create(...)` for a new run, `Run.resume(...)` to continue one."""

    def __init__(
        self, folder: RunFolder, cfg: Config, agent: DDPG, env: gym.Env, start_episode: int, log=print
    ) -> None:
        self.folder, self.cfg, self.agent, self.env = folder, cfg, agent, env
        self.dir = folder.path
        self.start_episode, self.log = start_episode, log
        self.pending_eval: int | None = None  # an evaluation a resumed run must redo first
        self.stop_signal: str | None = None
        self._saved_episode = -1
        self.videos = cfg.video
        if self.videos:
            ok, reason = gl_available()
            if not ok:
                self.videos = False
                self.log(f"note: videos and MCAP camera frames are off: no OpenGL for offscreen rendering ({reason})")
        render = "rgb_array" if self.videos else None
        self.eval_envs = {
            layout: make_env(cfg, layout=layout, render_mode=render, width=cfg.video_width, height=cfg.video_height)
            for layout in cfg.eval_layouts
        }

    # ------------------------------------------------------------------------------ creation
    @classmethod
    def create(cls, run_dir: str | Path | RunFolder, cfg: Config, overwrite: bool = False, log=print) -> Run:
        """Check everything (config, folder, env, agent) before writing anything, then start the run."""
        folder = run_dir if isinstance(run_dir, RunFolder) else RunFolder(run_dir)
        cfg.validate()
        folder.check_can_create(overwrite)
        env = make_env(cfg)  # the training env, also read for the agent's sizes
        agent = DDPG(env.observation_space.shape[0], env.action_space.shape[0], cfg)
        with _disk_errors(folder):
            folder.create(cfg, overwrite=overwrite)
            run = cls(folder, cfg, agent, env, start_episode=1, log=log)
            run._write_baseline()
        return run

    @classmethod
    def resume(cls, run_dir: str | Path, log=print) -> Run:
        """Continue a run from its newest readable checkpoint (see the module docstring)."""
        folder = RunFolder(run_dir)
        cfg = folder.read_config()
        env = make_env(cfg)
        try:
            agent, _ = folder.load_checkpoint(env.observation_space.shape[0], env.action_space.shape[0], log)
        except CheckpointError as err:
            raise RunFolderError(str(err)) from None
        differ = [k for k, v in cfg.to_dict().items() if agent.cfg.to_dict().get(k) != v]
        if differ:
            shown = ", ".join(f"{k} ({getattr(cfg, k)!r} vs {getattr(agent.cfg, k)!r})" for k in differ[:4])
            raise RunFolderError(f"config.json of {str(folder.path)!r} differs from its checkpoint in {shown}")
        with _disk_errors(folder):
            removed, pending = folder.prepare_resume(cfg, agent.episode)
        for p in removed:
            log(f"removed half-written {p.name}")
        run = cls(folder, cfg, agent, env, start_episode=agent.episode + 1, log=log)
        run.pending_eval = pending
        return run

    @property
    def complete(self) -> bool:
        """True when the budget is trained, evaluated and summarised: `train()` would change nothing."""
        return self.start_episode > self.cfg.episodes and self.pending_eval is None

    # ------------------------------------------------------------------------------ training
    def train(self, progress: bool = True) -> dict[str, Any]:
        from torch.utils.tensorboard import SummaryWriter
        from tqdm import tqdm

        cfg = self.cfg
        if self.complete:
            return self.folder.read_json("summary.json") or {}
        tb = SummaryWriter(str(self.folder.tb), purge_step=self.pending_eval or self.start_episode)
        previous = {s: signal.signal(s, self._on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
        t_start = time.perf_counter()
        totals = {"steps": 0}
        last_eval: dict[str, Any] = {}
        bar = tqdm(
            initial=self.start_episode - 1, total=cfg.episodes, disable=not progress, unit="ep", dynamic_ncols=True
        )

        def on_episode(_k: int, stats: EpisodeStats) -> None:
            nonlocal last_eval
            episode = stats.episode
            totals["steps"] += stats.steps
            self.folder.append_metrics(stats)
            self._tb_train(tb, stats)
            sps = totals["steps"] / max(time.perf_counter() - t_start, 1e-9)
            bar.update(1)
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
            if cfg.evaluates_at(episode):
                last_eval = self._evaluate(episode, tb)
            if last or (cfg.checkpoint_every and episode % cfg.checkpoint_every == 0) or self.stop_signal:
                self._checkpoint(episode)
            if self.stop_signal:
                raise Interrupted

        try:
            with _disk_errors(self.folder):
                if self.pending_eval is not None:  # a resumed run first redoes the evaluation it lost
                    last_eval = self._evaluate(self.pending_eval, tb)
                    self._saved_episode = self.pending_eval
                    self.pending_eval = None
                    if self.stop_signal:
                        raise Interrupted
                train_episodes([self.env], self.agent, self.start_episode, cfg.episodes, on_episode)
        except Interrupted:
            with _disk_errors(self.folder):
                if self._saved_episode != self.agent.episode:
                    self._checkpoint(self.agent.episode)
            self.log(f"\n{self.stop_signal}: stopped after episode {self.agent.episode}; checkpoint saved.")
            raise
        finally:
            bar.close()
            for s, h in previous.items():
                signal.signal(s, h)
            tb.close()
        wall = time.perf_counter() - t_start
        summary = {
            "episodes": cfg.episodes,
            "wall_s_this_session": wall,
            "env_steps_this_session": totals["steps"],
            "env_steps_per_s": totals["steps"] / max(wall, 1e-9),
            "final_eval": last_eval,
        }
        with _disk_errors(self.folder):
            self.folder.write_json("summary.json", summary)
        remove_temp_files([self.folder.path, self.folder.checkpoints])
        return summary

    def _on_signal(self, signum, frame) -> None:
        self.stop_signal = signal.Signals(signum).name
        # A second Ctrl-C stops at once (the last checkpoint still stands).
        signal.signal(signum, signal.SIG_DFL if signum != signal.SIGINT else signal.default_int_handler)

    def _checkpoint(self, episode: int) -> None:
        nets = self.agent.nets
        if not all(bool(torch.isfinite(net.flat).all()) for net in (nets.actor, nets.critic)):
            raise DivergedError(
                f"training diverged by episode {episode}: the networks hold non-finite parameters; likely cause: "
                f"learning rates too high (actor_lr {self.cfg.actor_lr}, critic_lr {self.cfg.critic_lr}); "
                f"the last good checkpoint is kept (episode {max(self._saved_episode, self.start_episode - 1)})"
            )
        self._saved_episode = episode
        for path in self.folder.checkpoint_paths(episode):
            self.agent.save(path)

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
            recorder = EpisodeRecorder(
                self.folder.video_stem(episode, layout),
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
                summary = evaluate(env, self.agent.policy(), self.cfg.eval_episodes, self.cfg.seed, on_step_first=hook)
            self.folder.append_eval(episode, layout, summary)
            for key in ("success_rate", "collisions", "spl", "return", "path_length_m"):
                tb.add_scalar(f"eval/{layout}/{key}", summary[key], episode)
            results[layout] = summary
        return results

    def _write_baseline(self) -> None:
        policy = ScriptedPolicy()
        out = {}
        for layout in self.eval_envs:
            env = make_env(self.cfg, layout=layout, **SENSORS)  # the rules read the paper's three rays
            out[layout] = evaluate(env, policy, self.cfg.eval_episodes, self.cfg.seed, reset_policy=policy.reset)
            env.close()
        self.folder.write_json("baseline.json", out)


class _disk_errors:
    """Turn a full disk (or a file-size limit) into a RunFolderError naming the folder and its free space."""

    def __init__(self, folder: RunFolder) -> None:
        self.folder = folder

    def __enter__(self) -> None:
        return None

    def __exit__(self, exc_type, exc, tb) -> bool:
        full = isinstance(exc, OSError) and exc.errno in (errno.ENOSPC, errno.EDQUOT, errno.EFBIG)
        if full or isinstance(exc, RecordingError):
            try:
                free = f"{shutil.disk_usage(self.folder.path).free / 1e6:.1f} MB free"
            except OSError:
                free = "free space unknown"
            where = str(getattr(exc, "filename", None) or self.folder.path)
            why = exc.strerror if isinstance(exc, OSError) else str(exc)
            raise RunFolderError(
                f"no space to write in {where!r} ({why}; {free} there); the last complete checkpoint "
                "is kept: free some space, then resume the run"
            ) from None
        return False
