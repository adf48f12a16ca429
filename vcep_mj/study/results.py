"""Reading a study's results: training curves and evaluations per variant and budget."""

from __future__ import annotations

import math

import numpy as np


def assemble(results: dict[str, dict], variants: list[str], seeds: list[int], budgets: list[int]) -> dict:
    """Per (variant, budget): training curves (seeds x episodes) and final evaluations per seed."""
    out: dict[str, dict] = {}
    for variant in variants:
        for b in sorted(budgets):
            curves, capacities, evals = [], [], []
            for seed in seeds:
                if variant == "other":
                    branch = results.get(f"other_b{b}_seed{seed}")
                    chain = results.get(f"nature_seed{seed}")
                    if branch is None or (branch["job"]["first_episode"] > 1 and chain is None):
                        continue
                    prefix = b // 2 if branch["job"]["first_episode"] > 1 else 0
                    ret = (chain["curve"]["return"][:prefix] if prefix else []) + branch["curve"]["return"]
                    cap = (chain["curve"]["capacity"][:prefix] if prefix else []) + branch["curve"]["capacity"]
                    ev = branch["evals"][str(b)]
                else:
                    chain = results.get(f"{variant}_seed{seed}")
                    if chain is None:
                        continue
                    ret, cap = chain["curve"]["return"][:b], chain["curve"]["capacity"][:b]
                    ev = chain["evals"][str(b)]
                curves.append(ret)
                capacities.append(cap)
                evals.append({"seed": seed, **ev})
            out[f"{variant}/{b}"] = {"returns": np.array(curves), "capacity": np.array(capacities), "evals": evals}
    return out


METRICS = ("success_rate", "return", "collisions", "spl")


def score_matrix(evals: list[dict], layouts: tuple[str, ...], metric: str) -> np.ndarray:
    """(seeds, layouts) matrix of one evaluation metric."""
    return np.array([[e[layout][metric] for layout in layouts] for e in evals], dtype=np.float64)


def fmt_ci(est: float, lo: float, hi: float, digits: int = 2) -> str:
    if any(math.isnan(v) for v in (est, lo, hi)):
        return "n/a"
    return f"{est:.{digits}f} [{lo:.{digits}f}, {hi:.{digits}f}]"
