"""Training runs on disk: `RunFolder` (the files) and `Run` (the loop that fills them)."""

from vcep_mj.run.folder import EVAL_FIELDS, METRIC_FIELDS, RunFolder
from vcep_mj.run.trainer import Interrupted, Run

__all__ = ["EVAL_FIELDS", "METRIC_FIELDS", "Interrupted", "Run", "RunFolder"]
