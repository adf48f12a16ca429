"""Reading a study's results: training curves and evaluations per variant and budget."""

from __future__ import annotations

import math

import numpy as np


def assemble(results: dict[str, dict], variants: list[str], seeds: list[int], budgets: list[int]) -> dict:
    """Per (variant, budget): training curves (seeds x episodes: return, capacity, goal reached)
    and final evaluations per seed."""
    out: dict[str, dict] = {}
    for variant in variants:
        for b in sorted(budgets):
            curves, capacities, evals, success_curves, goals = [], [], [], [], []
            for seed in seeds:
                if variant == "other":
                    branch = results.get(f"other_b{b}_seed{seed}")
                    chain = results.get(f"nature_seed{seed}")
                    if branch is None or (branch["job"]["first_episode"] > 1 and chain is None):
                        continue
                    prefix = b // 2 if branch["job"]["first_episode"] > 1 else 0
                    ret = (chain["curve"]["return"][:prefix] if prefix else []) + branch["curve"]["return"]
                    cap = (chain["curve"]["capacity"][:prefix] if prefix else []) + branch["curve"]["capacity"]
                    won = (chain["curve"]["success"][:prefix] if prefix else []) + branch["curve"]["success"]
                    ev = branch["evals"][str(b)]
                    points = {**(_curve(chain, prefix) if prefix else {}), **_curve(branch, b)}
                else:
                    chain = results.get(f"{variant}_seed{seed}")
                    if chain is None:
                        continue
                    ret, cap = chain["curve"]["return"][:b], chain["curve"]["capacity"][:b]
                    won = chain["curve"]["success"][:b]
                    ev = chain["evals"][str(b)]
                    points = _curve(chain, b)
                curves.append(ret)
                goals.append(won)
                success_curves.append(points)
                capacities.append(cap)
                evals.append({"seed": seed, **ev})
            out[f"{variant}/{b}"] = {
                "returns": np.array(curves),
                "capacity": np.array(capacities),
                "goals": np.array(goals, dtype=bool),  # seeds x episodes: the training episode reached the goal
                "evals": evals,
                "success_curve": success_curves,  # per seed: {episode: success rate on the training layout}
            }
    return out


def _curve(result: dict, last: int) -> dict[int, float]:
    """A job's success on the training layout at its curve evaluations up to episode `last`."""
    return {int(e): s["success_rate"] for e, s in result.get("curve_evals", {}).items() if int(e) <= last}


def steady_scores(data: dict, key: str, budget: int, tail: float = 0.2) -> tuple[np.ndarray, np.ndarray]:
    """Per seed `(seeds, 1)`: the mean success of the evaluations in the last `tail` of the budget
    (episode > (1 - tail) budget), and the area under the success curve (the mean of all its
    evaluations up to the budget). Empty when the study ran no curve evaluations."""
    last, auc = [], []
    for points in data[key]["success_curve"]:
        if not points:
            continue
        last.append(float(np.mean(tail_points(points, budget, tail))))
        auc.append(float(np.mean(list(points.values()))))
    return np.array(last).reshape(-1, 1), np.array(auc).reshape(-1, 1)


def tail_points(points: dict[int, float], budget: int, tail: float = 0.2) -> list[float]:
    """A seed's curve evaluations (`{episode: success}`, not empty) in the last `tail` of the budget
    (episode > (1 - tail) budget), or its last one when none falls there."""
    return [v for e, v in points.items() if e > (1 - tail) * budget] or [points[max(points)]]


def unlearned_seeds(data: dict, key: str, budget: int, tail: float = 0.2) -> list[int]:
    """The seeds of `key` ("variant/budget") whose success on the training layout is 0 in every
    curve evaluation of the last `tail` of the budget (`tail_points`, as `steady_scores` takes
    them): they have not learned, whatever an IQM over seeds says."""
    return [
        e["seed"]
        for e, points in zip(data[key]["evals"], data[key]["success_curve"], strict=True)
        if points and max(tail_points(points, budget, tail)) == 0
    ]


def first_goals(data: dict, key: str) -> list[int | None]:
    """Per seed of `key` ("variant/budget"): the first training episode (1-based) that reached the
    goal, exploration on, or None if none of the budget's did; how soon a learner finds the goal."""
    return [int(np.argmax(row)) + 1 if row.any() else None for row in data[key]["goals"]]


METRICS = ("success_rate", "return", "collisions", "spl")


def score_matrix(evals: list[dict], layouts: tuple[str, ...], metric: str) -> np.ndarray:
    """(seeds, layouts) matrix of one evaluation metric."""
    return np.array([[e[layout][metric] for layout in layouts] for e in evals], dtype=np.float64)


def fmt_ci(est: float, lo: float, hi: float, digits: int = 2) -> str:
    if any(math.isnan(v) for v in (est, lo, hi)):
        return "n/a"
    return f"{est:.{digits}f} [{lo:.{digits}f}, {hi:.{digits}f}]"
