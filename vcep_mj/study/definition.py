"""Study definitions as TOML files: what a study trains and how it is evaluated.

A study file (shipped ones in `vcep_mj/study/definitions/`, or any path) holds:

| key             | meaning                                                         | default                 |
|-----------------|-----------------------------------------------------------------|-------------------------|
| `description`   | one line on what the study asks                                 | ""                      |
| `preset`        | the run preset of every job (`vcep_mj.config.preset_names()`)   | required                |
| `variants`      | replay variants: `nature`, `other`, `vcep`, and `fixed<N>`: a   | all three               |
|                 | fixed capacity of N transitions (the capacity sweep)            |                         |
| `budgets`       | training-episode budgets, each >= 1                             | required                |
| `seeds`         | a number of seeds (0..n-1) or a list of seeds                   | required, at least one  |
| `layout`        | training layout (a name, `random`, or a layout file)            | the preset's            |
| `eval_layouts`  | layouts of the final evaluations (`"heldout_suite"`: the suite) | the preset's            |
| `eval_episodes` | deterministic episodes per layout and evaluation                | 10                      |
| `curve_every`   | also evaluate on the training layout every N episodes (the      | 50                      |
|                 | steadier measures: last 20% of training, area under the curve)  |                         |
| `references`    | reference learners (`vcep_mj.study.references.REFERENCES`: SB3  | none                    |
|                 | TD3 and SAC), reported beside the variants                      |                         |
| `reference_seeds` | seeds of each reference (the first of `seeds`)                | 3                       |
| `reference_budgets` | the budgets the references train to and are reported at, a  | all of `budgets`        |
|                 | subset of `budgets` (SB3 steps slowly on a CPU: see the module  |                         |
|                 | of the references)                                              |                         |
| `[overrides]`   | any other `Config` fields, over the preset                      | none                    |

`load_study(name_or_path)` reads and checks one (a one-line `ConfigError` for a missing file, bad
TOML, an unknown key, an unknown preset or variant, no seeds, a bad budget or override).
`scripts/compare.py --study NAME|FILE` runs it.
"""

from __future__ import annotations

import dataclasses
import sys
from dataclasses import dataclass, field
from pathlib import Path

if sys.version_info >= (3, 11):
    from tomllib import loads as _toml_loads
else:  # pragma: no cover
    from tomli import loads as _toml_loads

from vcep_mj.buffer import VARIANTS
from vcep_mj.config import MAX_CAPACITY, build_config, preset_names
from vcep_mj.errors import ConfigError
from vcep_mj.layouts import HELDOUT_SUITE
from vcep_mj.study.plan import fixed_capacity
from vcep_mj.study.references import REFERENCES

DEFINITIONS_DIR = Path(__file__).resolve().parent / "definitions"
_KEYS = (
    "description",
    "preset",
    "variants",
    "budgets",
    "seeds",
    "layout",
    "eval_layouts",
    "eval_episodes",
    "curve_every",
    "references",
    "reference_seeds",
    "reference_budgets",
    "overrides",
)


@dataclass(frozen=True)
class StudyDefinition:
    """A study: `name` and the fields of its file (see the module docstring)."""

    name: str
    preset: str
    budgets: tuple[int, ...]
    seeds: tuple[int, ...]
    variants: tuple[str, ...] = tuple(VARIANTS)
    description: str = ""
    layout: str | None = None
    eval_layouts: tuple[str, ...] | None = None
    eval_episodes: int = 10
    curve_every: int = 50
    references: tuple[str, ...] = ()
    reference_seeds: int = 3
    reference_budgets: tuple[int, ...] | None = None
    overrides: dict = field(default_factory=dict)

    def run_overrides(self) -> dict:
        """The Config fields every job of the study shares (its preset, then the study's own)."""
        values = {"eval_episodes": self.eval_episodes, "video": False, **self.overrides}
        if self.layout is not None:
            values["layout"] = self.layout
        if self.eval_layouts is not None:
            values["eval_layouts"] = list(self.eval_layouts)
        cfg = build_config(self.preset, **values).to_dict()
        for per_job in ("variant", "seed", "episodes"):  # set per job by the plan
            cfg.pop(per_job)
        return cfg

    def training_layout(self) -> str:
        return self.run_overrides()["layout"]

    def evaluation_layouts(self) -> tuple[str, ...]:
        return tuple(self.run_overrides()["eval_layouts"])


def study_names() -> list[str]:
    return sorted(p.stem for p in DEFINITIONS_DIR.glob("*.toml"))


def load_study(name_or_path: str | Path) -> StudyDefinition:
    """A shipped study by name, or a study file by path; checked (see the module docstring)."""
    path = Path(name_or_path)
    if str(name_or_path) in study_names():
        path = DEFINITIONS_DIR / f"{name_or_path}.toml"
    elif not path.suffix:
        raise ConfigError(f"unknown study {str(name_or_path)!r}; shipped: {study_names()}, or give a .toml file")
    if not path.is_file():
        raise ConfigError(f"study file {str(path)!r} does not exist")
    try:
        values = _toml_loads(path.read_text())
    except ValueError as err:
        raise ConfigError(f"study file {str(path)!r} is not valid TOML: {err}") from None
    where = f"study file {str(path)!r}"
    unknown = sorted(set(values) - set(_KEYS))
    if unknown:
        raise ConfigError(f"{where} has unknown keys {unknown}; allowed: {list(_KEYS)}")
    for required in ("preset", "budgets", "seeds"):
        if required not in values:
            raise ConfigError(f"{where} lacks {required!r}")
    if values["preset"] not in preset_names():
        raise ConfigError(f"{where}: unknown preset {values['preset']!r}; allowed: {preset_names()}")
    seeds = values["seeds"]
    if isinstance(seeds, int) and not isinstance(seeds, bool):
        seeds = list(range(seeds))
    if not isinstance(seeds, list) or not seeds or not all(_natural(s, 0) for s in seeds):
        raise ConfigError(f"{where}: seeds must be a number >= 1 or a non-empty list of integers >= 0, got {seeds!r}")
    budgets = values["budgets"]
    if not isinstance(budgets, list) or not budgets or not all(_natural(b, 1) for b in budgets):
        raise ConfigError(f"{where}: budgets must be a non-empty list of integers >= 1, got {budgets!r}")
    variants = values.get("variants", list(VARIANTS))
    if not isinstance(variants, list) or not variants or not all(is_variant(v) for v in variants):
        raise ConfigError(
            f"{where}: variants must be a non-empty list of {list(VARIANTS)} or fixed<N> (a fixed capacity of "
            f"N transitions, 1 <= N <= {MAX_CAPACITY}), got {variants!r}"
        )
    curve_every = values.get("curve_every", 50)
    if not _natural(curve_every, 0):
        raise ConfigError(f"{where}: curve_every must be an integer >= 0 (0: no curve), got {curve_every!r}")
    references = values.get("references", [])
    if not isinstance(references, list) or not set(references) <= set(REFERENCES):
        raise ConfigError(f"{where}: references must be a list of {list(REFERENCES)}, got {references!r}")
    reference_seeds = values.get("reference_seeds", 3)
    if not _natural(reference_seeds, 1):
        raise ConfigError(f"{where}: reference_seeds must be an integer >= 1, got {reference_seeds!r}")
    reference_budgets = values.get("reference_budgets")
    if reference_budgets is not None and (
        not isinstance(reference_budgets, list) or not reference_budgets or not set(reference_budgets) <= set(budgets)
    ):
        raise ConfigError(
            f"{where}: reference_budgets must be a non-empty list of the study's budgets {sorted(set(budgets))}, "
            f"got {reference_budgets!r}"
        )
    overrides = values.get("overrides", {})
    if not isinstance(overrides, dict):
        raise ConfigError(f"{where}: [overrides] must be a table of Config fields")
    eval_layouts = values.get("eval_layouts")
    if eval_layouts == "heldout_suite":
        eval_layouts = list(HELDOUT_SUITE)
    study = StudyDefinition(
        name=path.stem,
        preset=values["preset"],
        budgets=tuple(sorted(set(budgets))),
        seeds=tuple(seeds),
        variants=tuple(
            [v for v in VARIANTS if v in variants] + sorted(set(variants) - set(VARIANTS), key=fixed_capacity)
        ),
        description=str(values.get("description", "")),
        layout=values.get("layout"),
        eval_layouts=tuple(eval_layouts) if eval_layouts is not None else None,
        eval_episodes=values.get("eval_episodes", 10),
        curve_every=curve_every,
        references=tuple(references),
        reference_seeds=reference_seeds,
        reference_budgets=tuple(sorted(set(reference_budgets))) if reference_budgets is not None else None,
        overrides=overrides,
    )
    try:
        study.run_overrides()  # every field through Config's own checks
    except (ConfigError, ValueError, TypeError) as err:
        raise ConfigError(f"{where}: {err}") from None
    return study


def with_changes(study: StudyDefinition, **changes) -> StudyDefinition:
    """The study with some fields replaced (command-line flags over the file)."""
    return dataclasses.replace(study, **{k: v for k, v in changes.items() if v is not None})


def is_variant(label: object) -> bool:
    """nature, other, vcep, or fixed<N> with a capacity N in [1, MAX_CAPACITY]."""
    if label in VARIANTS:
        return True
    capacity = fixed_capacity(label) if isinstance(label, str) else None
    return capacity is not None and 1 <= capacity <= MAX_CAPACITY


def _natural(value: object, low: int) -> bool:
    return isinstance(value, int) and not isinstance(value, bool) and value >= low
