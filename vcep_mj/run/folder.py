"""A run folder on disk: what is in it, and every write to it (atomic, `vcep_mj.fileio`).

| path                             | written                          | content                                   |
|----------------------------------|----------------------------------|-------------------------------------------|
| `config.json`                    | at start (atomic)                | the full `Config`                         |
| `metrics.csv`                    | every episode (one fsynced line) | per-episode training metrics              |
| `eval.csv`                       | every evaluation                 | deterministic evaluation per layout       |
| `baseline.json`                  | at start                         | the scripted baseline on the eval layouts |
| `tb/`                            | every episode                    | TensorBoard events, the same scalars      |
| `checkpoints/last.pt`            | every `checkpoint_every` and end | everything to resume exactly (atomic)     |
| `checkpoints/episode_N.pt`       | same                             | a copy kept per checkpoint                |
| `videos/episode_N_<layout>.mcap` | every evaluation                 | first evaluation episode, for Foxglove    |
| `videos/episode_N_<layout>.mp4`  | evaluations at `video_every`     | the same episode rendered (10 fps)        |
| `summary.json`                   | at the end                       | final evaluation and timings              |
"""

from __future__ import annotations

import csv
import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

from vcep_mj.config import Config
from vcep_mj.errors import CheckpointError, RunFolderError
from vcep_mj.fileio import (
    append_csv_row,
    atomic_write_json,
    atomic_write_text,
    csv_lines_upto,
    remove_temp_files,
    temp_path,
)
from vcep_mj.layouts import layout_label
from vcep_mj.recording import clean_partials
from vcep_mj.training import EpisodeStats

METRIC_FIELDS = list(EpisodeStats.__dataclass_fields__)
EVAL_FIELDS = ["episode", "layout", "success_rate", "collisions", "path_length_m", "spl", "return", "steps", "episodes"]


class RunFolder:
    """The files of one run (see the module docstring); it knows nothing of training."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.checkpoints = self.path / "checkpoints"
        self.videos = self.path / "videos"
        self.tb = self.path / "tb"
        self.config_file = self.path / "config.json"
        self.last_checkpoint = self.checkpoints / "last.pt"

    @classmethod
    def child(cls, parent: str | Path, name: str) -> RunFolder:
        """The run folder `parent/name`; `name` must be one path component (no `/`, not `.` or `..`)."""
        if not name or name in (".", "..") or "/" in name or "\\" in name or "\0" in name:
            raise RunFolderError(f"run name must be a single folder name (no '/', not '.' or '..'), got {name!r}")
        return cls(Path(parent) / name)

    # ------------------------------------------------------------------------------ lifecycle
    def check_can_create(self, overwrite: bool = False) -> None:
        """RunFolderError if `create` would refuse; writes nothing."""
        for p in (self.path, *self.path.parents):
            if p.exists():
                if not p.is_dir():
                    raise RunFolderError(f"cannot write to run folder {str(self.path)!r}: {str(p)!r} is a file")
                break
        if self.path.is_dir() and any(self.path.iterdir()) and not overwrite:
            raise RunFolderError(f"run folder {str(self.path)!r} exists; resume it or pass --overwrite")

    def create(self, cfg: Config, overwrite: bool = False) -> None:
        """Make the folder (emptying a run's files there with `overwrite`) and write config.json."""
        self.check_can_create(overwrite)
        if self.path.exists() and any(self.path.iterdir()):
            for name in ("metrics.csv", "eval.csv", "summary.json", "baseline.json"):
                (self.path / name).unlink(missing_ok=True)
            for folder in (self.checkpoints, self.videos, self.tb):
                for p in sorted(folder.rglob("*"), reverse=True) if folder.exists() else []:
                    p.unlink() if p.is_file() else p.rmdir()
        self.check_writable()
        atomic_write_json(self.config_file, cfg.to_dict())

    def read_config(self) -> Config:
        if not self.config_file.is_file():
            raise RunFolderError(f"{str(self.path)!r} is not a run folder (no config.json)")
        if not self.last_checkpoint.is_file():
            raise RunFolderError(f"run {str(self.path)!r} has no checkpoint yet (checkpoints/last.pt); start it again")
        try:
            d = json.loads(self.config_file.read_text())
            if not isinstance(d, dict):
                raise ValueError(f"it holds a {type(d).__name__}, not an object")
            return Config.from_dict(d)
        except (ValueError, TypeError, OverflowError) as err:
            raise RunFolderError(f"config.json of {str(self.path)!r} is unreadable: {err}") from None

    def load_checkpoint(self, obs_dim: int, action_dim: int, log: Callable[[str], None] = print):
        """The agent of the newest readable checkpoint: `last.pt`, or where it is unreadable (killed
        while it was written, say), the newest `episode_N.pt`, with a note. Returns (agent, path)."""
        from vcep_mj.checkpoint import read_file
        from vcep_mj.ddpg import DDPG

        kept = sorted(self.checkpoints.glob("episode_*.pt"), reverse=True) if self.checkpoints.is_dir() else []
        problems = []
        for path in [self.last_checkpoint, *kept]:
            try:
                state = read_file(path)  # unreadable (cut by a kill, corrupt): try the next one
            except CheckpointError as err:
                problems.append(str(err))
                continue
            agent = DDPG.from_state(state, obs_dim, action_dim, path)  # readable but foreign: an error
            if problems:
                log(f"note: {problems[0]}; resuming from {path.name} (episode {agent.episode}) instead")
            return agent, path
        why = "; ".join(problems[:2])
        raise RunFolderError(
            f"run {str(self.path)!r} has no readable checkpoint ({why}); start it again with --overwrite"
        )

    def prepare_resume(self, cfg: Config, episode: int) -> tuple[list[Path], int | None]:
        """Make the folder consistent with a checkpoint after `episode`: CSV rows up to it, no
        half-written recordings or temp files. Returns (what was removed, the episode whose
        evaluation must be redone, if any). RunFolderError, with nothing changed, if a CSV lacks
        rows it must have."""
        self.check_writable()
        metrics, evals = self.path / "metrics.csv", self.path / "eval.csv"
        metric_lines = csv_lines_upto(metrics, episode)
        eval_lines = csv_lines_upto(evals, episode)
        rows = self._parse(metrics, metric_lines, METRIC_FIELDS, required=episode > 0)
        episodes = [int(r["episode"]) for r in rows]
        if episodes != list(range(1, episode + 1)):
            self._damaged(metrics, episode, f"it has rows for {_spans(episodes)}, not 1-{episode}")
        due = [e for e in range(1, episode + 1) if cfg.evaluates_at(e)]
        rows = self._parse(evals, eval_lines, EVAL_FIELDS, required=bool(due and due[0] < episode))
        have = [(int(r["episode"]), r["layout"]) for r in rows]
        want = [(e, layout) for e in due for layout in cfg.eval_layouts]
        pending = None
        last_due = bool(due) and due[-1] == episode
        unfinished = episode == cfg.episodes and self.read_json("summary.json") is None
        if last_due and (have != want or unfinished):
            # The evaluation after the checkpoint's episode did not finish (or the final summary was
            # not written): drop its rows, to be redone before training goes on.
            pending = episode
            n_have = len(have)
            have = [h for h in have if h[0] != episode]
            want = [w for w in want if w[0] != episode]
            eval_lines = eval_lines[: len(eval_lines) - (n_have - len(have))]
        if have != want:
            self._damaged(evals, episode, f"it has {len(have)} evaluation rows where {len(want)} are due")
        # Consistent: now write.
        removed = clean_partials(self.path) + remove_temp_files([self.path, self.checkpoints])
        for path, lines, fields in ((metrics, metric_lines, METRIC_FIELDS), (evals, eval_lines, EVAL_FIELDS)):
            text = "".join(lines) if lines else (",".join(fields) + "\n" if path.exists() else "")
            if text and (not path.exists() or path.read_bytes() != text.encode()):
                atomic_write_text(path, text)
        return removed, pending

    def _parse(self, path: Path, lines: list[str], fields: list[str], required: bool) -> list[dict[str, str]]:
        if not lines:
            if required:
                self._damaged(path, None, "it is missing" if not path.exists() else "its header is missing or cut")
            return []
        if lines[0].rstrip("\r\n").split(",") != fields:
            self._damaged(path, None, "its header is missing or cut")
        return list(csv.DictReader(lines))

    def _damaged(self, path: Path, episode: int | None, what: str) -> None:
        at = f" (the checkpoint is after episode {episode})" if episode is not None else ""
        raise RunFolderError(
            f"{path.name} of run {str(self.path)!r} does not match its checkpoint{at}: {what}; "
            "restore the file or start the run again with --overwrite"
        )

    def check_writable(self) -> None:
        try:
            self.path.mkdir(parents=True, exist_ok=True)
            probe = temp_path(self.path / "write-test")
            probe.write_text("ok")
            probe.unlink()
        except OSError as err:
            raise RunFolderError(f"cannot write to run folder {str(self.path)!r}: {err.strerror or err}") from None

    # ---------------------------------------------------------------------------------- files
    def checkpoint_paths(self, episode: int) -> tuple[Path, Path]:
        """The kept copy for `episode` and `last.pt` (the folder is made)."""
        self.checkpoints.mkdir(parents=True, exist_ok=True)
        return self.checkpoints / f"episode_{episode:06d}.pt", self.last_checkpoint

    def video_stem(self, episode: int, layout: str) -> Path:
        """`videos/episode_N_<layout>` (a layout file by its file name's stem)."""
        self.videos.mkdir(parents=True, exist_ok=True)
        return self.videos / f"episode_{episode:06d}_{layout_label(layout)}"

    def append_metrics(self, stats: EpisodeStats) -> None:
        append_csv_row(self.path / "metrics.csv", METRIC_FIELDS, stats.as_row())

    def append_eval(self, episode: int, layout: str, summary: dict[str, Any]) -> None:
        append_csv_row(self.path / "eval.csv", EVAL_FIELDS, {"episode": episode, "layout": layout, **summary})

    def write_json(self, name: str, obj: Any) -> None:
        atomic_write_json(self.path / name, obj)

    def read_json(self, name: str) -> Any:
        path = self.path / name
        return json.loads(path.read_text()) if path.exists() else None


def _spans(episodes: list[int]) -> str:
    """`[1, 2, 3, 7, 8]` -> `episodes 1-3, 7-8`."""
    if not episodes:
        return "no episodes"
    spans, start = [], episodes[0]
    for a, b in zip(episodes, [*episodes[1:], None], strict=True):
        if b != a + 1:
            spans.append(f"{start}-{a}" if a != start else f"{a}")
            start = b
    return "episodes " + ", ".join(spans)
