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

import json
import os
from pathlib import Path
from typing import Any

from vcep_mj.config import Config
from vcep_mj.errors import RunFolderError
from vcep_mj.fileio import append_csv_row, atomic_write_json, remove_temp_files, truncate_csv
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

    # ------------------------------------------------------------------------------ lifecycle
    def create(self, cfg: Config, overwrite: bool = False) -> None:
        """Make the folder (emptying a run's files there with `overwrite`) and write config.json."""
        if self.path.exists() and not self.path.is_dir():
            raise RunFolderError(f"run folder {str(self.path)!r} is a file")
        if self.path.exists() and any(self.path.iterdir()):
            if not overwrite:
                raise RunFolderError(f"run folder {str(self.path)!r} exists; resume it or pass --overwrite")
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
            return Config.from_dict(json.loads(self.config_file.read_text()))
        except (ValueError, TypeError) as err:
            raise RunFolderError(f"config.json of {str(self.path)!r} is unreadable: {err}") from None

    def prepare_resume(self, episode: int) -> list[Path]:
        """Make the folder consistent with a checkpoint after `episode`: CSV rows up to it, no
        half-written recordings or temp files. Returns what was removed."""
        self.check_writable()
        truncate_csv(self.path / "metrics.csv", episode)
        truncate_csv(self.path / "eval.csv", episode)
        return clean_partials(self.path) + remove_temp_files([self.path, self.checkpoints])

    def check_writable(self) -> None:
        try:
            self.path.mkdir(parents=True, exist_ok=True)
            probe = self.path / f".write-test-{os.getpid()}"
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
        self.videos.mkdir(parents=True, exist_ok=True)
        return self.videos / f"episode_{episode:06d}_{layout}"

    def append_metrics(self, stats: EpisodeStats) -> None:
        append_csv_row(self.path / "metrics.csv", METRIC_FIELDS, stats.as_row())

    def append_eval(self, episode: int, layout: str, summary: dict[str, Any]) -> None:
        append_csv_row(self.path / "eval.csv", EVAL_FIELDS, {"episode": episode, "layout": layout, **summary})

    def write_json(self, name: str, obj: Any) -> None:
        atomic_write_json(self.path / name, obj)

    def read_json(self, name: str) -> Any:
        path = self.path / name
        return json.loads(path.read_text()) if path.exists() else None
