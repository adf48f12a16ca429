"""The paper's comparison as a study of many seeds.

| module     | what it holds                                                                  |
|------------|--------------------------------------------------------------------------------|
| `plan`     | the jobs (prefix sharing, `other` branches), groups, the code fingerprint       |
| `worker`   | one group of seeds trained as one stacked `DDPG`, evaluated at its budgets      |
| `backends` | local `spawn` processes or Ray tasks; `run_study` skips jobs already done       |
| `results`  | results by variant and budget                                                  |
| `stats`    | IQM, stratified bootstrap, probability of improvement, t-intervals             |
| `report`   | tables, verdicts, figures, `results.md`/`results.csv`                          |

`plan` and `worker` decide a job's numbers (the code fingerprint covers them); the others run
and read jobs. `scripts/compare.py` is the command.
"""

from vcep_mj.study.backends import LocalBackend, RayBackend, load_done, run_study
from vcep_mj.study.plan import (
    EVAL_LAYOUTS,
    PAPER_BUDGETS,
    Job,
    checkpoint_path,
    code_fingerprint,
    group_jobs,
    group_work,
    job_config,
    plan,
)
from vcep_mj.study.report import record_invocation, write_index, write_report
from vcep_mj.study.results import assemble
from vcep_mj.study.worker import run_group, run_job

__all__ = [
    "EVAL_LAYOUTS",
    "PAPER_BUDGETS",
    "Job",
    "LocalBackend",
    "RayBackend",
    "assemble",
    "checkpoint_path",
    "code_fingerprint",
    "group_jobs",
    "group_work",
    "job_config",
    "load_done",
    "plan",
    "record_invocation",
    "run_group",
    "run_job",
    "run_study",
    "write_index",
    "write_report",
]
