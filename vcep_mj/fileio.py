"""Atomic file writes, in one place: every file vcep-mj writes goes through these.

A reader sees the old content or the new, never half: the data goes to a hidden temp file beside
the target (`.<name>.tmp-<pid>`), is fsynced, and is renamed over the target. A CSV row is appended
with a single `write` and fsynced. A process killed mid-write leaves at most a temp file, which
`remove_temp_files` clears.
"""

from __future__ import annotations

import csv
import io
import json
import os
from collections.abc import Iterable
from pathlib import Path
from typing import Any

TEMP_MARK = ".tmp-"


def temp_path(path: Path) -> Path:
    """The temp file an atomic write of `path` uses."""
    return path.with_name(f".{path.name}{TEMP_MARK}{os.getpid()}")


def atomic_write_bytes(path: str | Path, data: bytes) -> None:
    path = Path(path)
    tmp = temp_path(path)
    try:
        with open(tmp, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def atomic_write_text(path: str | Path, text: str) -> None:
    atomic_write_bytes(path, text.encode())


def atomic_write_json(path: str | Path, obj: Any, indent: int | None = 2) -> None:
    """JSON with a final newline; NaN is written as `NaN` (Python's JSON reads it back)."""
    atomic_write_text(path, json.dumps(obj, indent=indent) + "\n")


def atomic_torch_save(obj: object, path: str | Path) -> None:
    """`torch.save` through the same temp-file-fsync-rename path."""
    import torch

    buf = io.BytesIO()
    torch.save(obj, buf)
    atomic_write_bytes(path, buf.getvalue())


def append_line(path: str | Path, line: str) -> None:
    """Append one line (newline added) with a single write, then fsync."""
    fd = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
    try:
        os.write(fd, (line.rstrip("\n") + "\n").encode())
        os.fsync(fd)
    finally:
        os.close(fd)


def append_csv_row(path: str | Path, fields: list[str], row: dict[str, Any]) -> None:
    """Append one CSV row, writing the header first (atomically) if the file is new."""
    path = Path(path)
    if not path.exists():
        atomic_write_text(path, ",".join(fields) + "\n")
    buf = io.StringIO()
    csv.DictWriter(buf, fieldnames=fields, extrasaction="ignore", lineterminator="\n").writerow(row)
    append_line(path, buf.getvalue())


def csv_lines_upto(path: str | Path, last_episode: int) -> list[str]:
    """The header and the complete rows whose first column (the episode) is <= `last_episode`, as
    the file's own lines (nothing is written): what a killed run wrote after its last checkpoint,
    and a half-written last line, are left out. [] for a missing or empty file."""
    path = Path(path)
    if not path.exists():
        return []
    with open(path, newline="") as f:
        lines = f.read().splitlines(keepends=True)
    if not lines:
        return []
    keep = [lines[0]]
    n_fields = lines[0].count(",") + 1
    for line in lines[1:]:
        if not line.endswith("\n"):
            break
        try:
            cells = next(csv.reader([line]))
            episode = int(cells[0])
        except (ValueError, IndexError, StopIteration):
            break
        if len(cells) != n_fields:
            break
        if episode <= last_episode:
            keep.append(line)
    return keep


def remove_temp_files(folders: Iterable[str | Path]) -> list[Path]:
    """Delete the temp files that killed atomic writes left in `folders` (not recursive)."""
    removed = []
    for folder in folders:
        folder = Path(folder)
        if not folder.is_dir():
            continue
        for p in folder.iterdir():
            if p.name.startswith(".") and TEMP_MARK in p.name and p.is_file():
                p.unlink(missing_ok=True)
                removed.append(p)
    return removed
