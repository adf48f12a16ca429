"""The errors vcep-mj raises for bad input; the scripts print them as one line and exit with code 2.

They subclass `ValueError` (or `OSError`) as well, so code that caught those before still does.
"""

from __future__ import annotations


class VcepError(Exception):
    """Base class: a problem the user can fix (a bad value, file or folder), never a bug."""


class ConfigError(VcepError, ValueError):
    """A configuration value outside what is allowed."""


class CheckpointError(VcepError, ValueError):
    """A checkpoint that is missing, corrupt, foreign, or for other shapes or settings."""


class RunFolderError(VcepError):
    """A run folder that cannot be created, written, resumed or overwritten as asked."""


class DivergedError(VcepError):
    """Training produced non-finite actions or parameters (a learning rate too high, say)."""


class RecordingError(VcepError):
    """A recording could not be finished (a full disk, a file-size limit); its file was deleted."""
