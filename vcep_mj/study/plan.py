"""The paper's experiment as a study: three variants, several episode budgets, many seeds.

Work plan (only the work that is needed):
- `nature` and `vcep` do not depend on the budget, so one run per seed of the largest budget holds
  all the smaller ones as prefixes: it is evaluated when it passes each budget.
- `other` switches at half its budget, and before the switch it is `nature` exactly (same seed,
  same capacity C0, same batch, same noise, same episodes). So the `other` run of budget B starts
  from the `nature` checkpoint after B/2 episodes and trains only the remaining B/2 episodes with
  the doubled capacity. `tests/test_study.py` checks that this equals an `other` run from scratch.
Per seed that is 2 max(B) + sum(B)/2 training episodes (nature and vcep chains of max(B) each,
and the second halves of the `other` runs), instead of 3 sum(B) when every run starts from scratch:
6,550 instead of 15,300 for the paper's budgets.

Jobs that train the same episodes (whatever their variant and seed) run as one group in one worker
process (`group_jobs`): the group's agents are one stacked `DDPG` that steps their envs together (one
vector env from `training.VECTOR_ENV_MIN_K` agents on), one batched forward pass and one stacked update per env step
(`vcep_mj.training.train_episodes`). On the default 64-64 networks
that is 1.77x the throughput of one seed at a time (`scripts/bench_lockstep.py`, README), and each
agent computes exactly what it would alone: `tests/test_training.py` checks that bit for bit.

This module and `vcep_mj.study.worker` decide a job's numbers, and are part of the code
fingerprint stored with every result; how jobs are run (local processes, Ray) is
`vcep_mj.study.backends`, reading the results `vcep_mj.study.results` and `vcep_mj.study.report`.
"""

from __future__ import annotations

import ast
import hashlib
import importlib.metadata
import json
import platform
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

from vcep_mj.config import Config

PAPER_BUDGETS = (100, 500, 1000, 1500, 2000)
# The files (under vcep_mj/) whose contents decide a job's numbers; a finished job is reused only
# under the same ones. (study/backends.py, results.py and report.py run and read jobs: not among them.)
_CODE_FILES = (
    "_mj.py",
    "env.py",
    "vector_env.py",
    "scene.py",
    "layouts.py",
    "baseline.py",
    "buffer.py",
    "nets.py",
    "ddpg.py",
    "checkpoint.py",
    "training.py",
    "config.py",
    "study/plan.py",
    "study/worker.py",
)
# What else decides the numbers (README, "Determinism"): the libraries' versions and the machine.
_VERSIONED = ("mujoco", "torch", "numpy", "gymnasium")


def normalised_python(source: str) -> str:
    """The code of a Python source without what cannot change a result: comments, formatting and
    docstrings (the normalised AST, `ast.dump`). Every bare string statement goes, wherever it
    stands: module, class and function docstrings, and the attribute docstrings after a field or
    a constant."""
    tree = ast.parse(source)
    for node in ast.walk(tree):
        for name in ("body", "orelse", "finalbody"):
            body = getattr(node, name, None)
            if isinstance(body, list) and body and isinstance(body[0], ast.stmt):
                kept = [s for s in body if not (isinstance(s, ast.Expr) and _is_string(s.value))]
                setattr(node, name, kept or [ast.Pass()])
    return ast.dump(tree, annotate_fields=False, include_attributes=False)


def _is_string(node: ast.expr) -> bool:
    return isinstance(node, ast.Constant) and isinstance(node.value, str)


def normalised_xml(text: str) -> str:
    """An MJCF file without comments and layout whitespace (canonical XML)."""
    return ET.canonicalize(text, strip_text=True, with_comments=False)


def code_fingerprint(package: Path | None = None, versions: dict[str, str] | None = None) -> str:
    """SHA-256 over what decides a job's numbers, stored with every job result: the normalised code
    of `_CODE_FILES` (a docstring or comment edit keeps it), the MJCF models without comments, the
    layout files (`models/layouts/`: the held-out suite, whatever their formatting), the versions of
    mujoco, torch, numpy and gymnasium, and the machine architecture."""
    package = Path(__file__).resolve().parent.parent if package is None else Path(package)
    if versions is None:
        versions = {name: importlib.metadata.version(name) for name in _VERSIONED}
        versions["machine"] = platform.machine()
    h = hashlib.sha256()
    for path in [package / name for name in _CODE_FILES]:
        h.update(path.name.encode())
        h.update(normalised_python(path.read_text()).encode())
    for path in sorted((package.parent / "models").glob("*.xml")):
        h.update(path.name.encode())
        h.update(normalised_xml(path.read_text()).encode())
    for path in sorted((package.parent / "models" / "layouts").rglob("*.json")):  # the held-out suite
        h.update(path.name.encode())
        h.update(json.dumps(json.loads(path.read_text()), sort_keys=True).encode())
    h.update(json.dumps(versions, sort_keys=True).encode())
    return h.hexdigest()[:16]


EVAL_LAYOUTS = ("default", "heldout_cluttered", "heldout_mirror")


@dataclass
class Job:
    """One training segment: a chain (`nature`/`vcep` from scratch) or an `other` branch."""

    job_id: str
    variant: str
    seed: int
    first_episode: int  # 1 for a chain; B/2 + 1 for a branch
    last_episode: int
    eval_at: list[int]
    checkpoint_at: list[int] = field(default_factory=list)
    start_checkpoint: str | None = None  # branch: the nature checkpoint after first_episode - 1
    budget: int | None = None  # branch: its budget (sets the switch episode)
    config: dict = field(default_factory=dict)  # Config overrides shared by the study
    curve_at: list[int] = field(default_factory=list)  # evaluations on the training layout only
    capacity: int | None = None  # a `fixed<N>` job: nature with a replay capacity of N transitions


def plan(
    variants: list[str],
    seeds: list[int],
    budgets: list[int],
    overrides: dict,
    study_dir: Path,
    curve_every: int = 0,
) -> list[Job]:
    """The jobs of a study; `other` jobs depend on the `nature` chain of their seed; a variant
    `fixed<N>` is a nature chain with capacity N (the capacity sweep), trained beside the others. With
    `curve_every`, every job also evaluates on the training layout every that many episodes (the
    success curve behind the steadier measures of the report); a branch does so for its own
    episodes, its chain for the ones before the switch."""
    budgets = sorted(set(budgets))
    top = budgets[-1]
    jobs = []
    need_nature = "nature" in variants or "other" in variants

    def curve(first: int, last: int) -> list[int]:
        return [e for e in range(curve_every, last + 1, curve_every) if e >= first] if curve_every else []

    for seed in seeds:
        if need_nature:
            branch_points = sorted({b // 2 for b in budgets if b // 2 >= 1}) if "other" in variants else []
            jobs.append(
                Job(
                    f"nature_seed{seed}",
                    "nature",
                    seed,
                    1,
                    top,
                    budgets if "nature" in variants else [],
                    checkpoint_at=branch_points,
                    config=overrides,
                    curve_at=curve(1, top) if "nature" in variants else [],
                )
            )
        if "vcep" in variants:
            jobs.append(
                Job(f"vcep_seed{seed}", "vcep", seed, 1, top, budgets, config=overrides, curve_at=curve(1, top))
            )
        for label in variants:
            capacity = fixed_capacity(label)
            if capacity is not None:
                jobs.append(
                    Job(
                        f"{label}_seed{seed}",
                        "nature",
                        seed,
                        1,
                        top,
                        budgets,
                        config=overrides,
                        curve_at=curve(1, top),
                        capacity=capacity,
                    )
                )
        if "other" in variants:
            for b in budgets:
                half = b // 2
                start = None if half < 1 else str(checkpoint_path(study_dir, "nature", seed, half))
                first = half + 1 if start else 1
                jobs.append(
                    Job(
                        f"other_b{b}_seed{seed}",
                        "other",
                        seed,
                        first,
                        b,
                        [b],
                        start_checkpoint=start,
                        budget=b,
                        config=overrides,
                        curve_at=curve(first, b),
                    )
                )
    return jobs


FIXED_PREFIX = "fixed"
"""A study variant `fixed<N>` (e.g. fixed8000) is nature with a fixed replay capacity of N."""


def fixed_capacity(label: str) -> int | None:
    """N of a `fixed<N>` variant label; None for nature, other and vcep."""
    if label.startswith(FIXED_PREFIX) and label[len(FIXED_PREFIX) :].isdigit():
        return int(label[len(FIXED_PREFIX) :])
    return None


def checkpoint_path(study_dir: Path, variant: str, seed: int, episode: int) -> Path:
    return Path(study_dir) / "checkpoints" / f"{variant}_seed{seed}_episode{episode:06d}.pt"


def job_config(job: Job) -> Config:
    values = {**job.config, "variant": job.variant, "seed": job.seed}
    if job.capacity is not None:
        values["buffer_c0"] = job.capacity
    if job.variant == "other":
        values["episodes"] = job.budget  # the switch at half the budget follows from this
        values["other_switch_episode"] = None
    else:
        values["episodes"] = job.last_episode
    return Config.from_dict({**Config().to_dict(), **values})


def group_jobs(jobs: list[Job], size: int) -> list[list[Job]]:
    """Jobs that train the same episodes under the same study settings, in groups of at most
    `size`: each group trains in one process, its agents stacked in lockstep
    (`vcep_mj.training.train_episodes`). Their variants and seeds may differ: the variants differ
    only in their replay buffers, which each agent keeps for itself, so nature and vcep chains of a
    seed range share one group (as do the `other` branches of one budget)."""
    if int(size) != size or size < 1:
        raise ValueError(f"group size must be an integer >= 1, got {size!r}")
    kinds: dict[str, list[Job]] = {}
    for job in jobs:
        key = {"episodes": [job.first_episode, job.last_episode], "config": job.config}
        kinds.setdefault(json.dumps(key, sort_keys=True), []).append(job)
    return [same[i : i + size] for same in kinds.values() for i in range(0, len(same), size)]


def group_work(group: list[Job]) -> int:
    """Training episodes of a group, to start the longest groups first."""
    return sum(j.last_episode - j.first_episode + 1 for j in group)
