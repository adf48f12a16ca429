"""Obstacle layouts: named, random and explicit, with feasibility and shortest-path checks.

A layout is pure data (boxes, start pose, goal); the env turns it into a MuJoCo model. All lengths
are in metres, angles in radians, in the arena frame (origin at the arena centre, x east, y north).

Boxes are axis-aligned. Free space is judged on an occupancy grid in which every box (and the arena
wall) is inflated by the robot's clearance radius, so "a free path" means the robot's bounding
circle can travel from start to goal without touching anything.
"""

from __future__ import annotations

import heapq
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

#: Radius (m) of a circle that holds the robot in every heading (chassis 0.24 x 0.16 m, wheels to
#: +-0.112 m): the inflation used by the free-path checks.
ROBOT_CLEARANCE_M = 0.15
#: Grid cell (m) of the free-space checks.
GRID_RESOLUTION_M = 0.05


@dataclass(frozen=True)
class Box:
    """An axis-aligned box obstacle: centre (x, y) and half extents, all in metres."""

    x: float
    y: float
    half_x: float
    half_y: float

    def __post_init__(self) -> None:
        for name in ("x", "y", "half_x", "half_y"):
            value = getattr(self, name)
            if not math.isfinite(value):
                raise ValueError(f"Box.{name} must be finite, got {value!r}")
        if self.half_x <= 0 or self.half_y <= 0:
            raise ValueError(f"Box half extents must be positive, got half_x={self.half_x}, half_y={self.half_y}")

    def contains(self, x: float, y: float, margin: float = 0.0) -> bool:
        """True if (x, y) lies inside the box grown by `margin` metres."""
        return abs(x - self.x) < self.half_x + margin and abs(y - self.y) < self.half_y + margin


@dataclass(frozen=True)
class Layout:
    """Obstacles, start pose (x, y, yaw) and goal (x, y) of one episode."""

    boxes: tuple[Box, ...]
    start: tuple[float, float, float]
    goal: tuple[float, float]
    name: str = field(default="custom", compare=False)

    @classmethod
    def from_dict(cls, spec: dict[str, Any] | Layout) -> Layout:
        """Build a layout from `{"boxes": [[x, y, hx, hy], ...], "start": [x, y, yaw], "goal": [x, y]}`."""
        if isinstance(spec, Layout):
            return spec
        if not isinstance(spec, dict):
            raise ValueError(f"a layout must be a Layout or a dict, got {type(spec).__name__}")
        unknown = set(spec) - {"boxes", "start", "goal", "name"}
        if unknown:
            raise ValueError(f"unknown layout keys {sorted(unknown)}; allowed: boxes, start, goal, name")
        try:
            boxes = tuple(b if isinstance(b, Box) else Box(*map(float, b)) for b in spec.get("boxes", ()))
            start = tuple(float(v) for v in spec["start"])
            goal = tuple(float(v) for v in spec["goal"])
        except KeyError as err:
            raise ValueError(f"layout dict lacks key {err}; it needs 'start' and 'goal'") from None
        except TypeError as err:
            raise ValueError(f"malformed layout {spec!r}: {err}") from None
        if len(start) != 3 or len(goal) != 2:
            raise ValueError(f"layout start must be (x, y, yaw) and goal (x, y), got {start}, {goal}")
        return cls(boxes, start, goal, spec.get("name", "custom"))  # type: ignore[arg-type]

    def to_dict(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "boxes": [[b.x, b.y, b.half_x, b.half_y] for b in self.boxes],
            "start": list(self.start),
            "goal": list(self.goal),
        }


def _deg(d: float) -> float:
    return math.radians(d)


# Named layouts for a 5 m x 5 m arena (inner half size 2.5 m). "default" is not here: it is read from
# models/scene.xml, the one place it is written.
NAMED_LAYOUTS: dict[str, Layout] = {
    "empty": Layout((), (-2.0, -2.0, _deg(45)), (2.0, 2.0), "empty"),
    "wall_gap": Layout(
        (Box(-0.9, 0.0, 1.6, 0.15), Box(1.85, 0.0, 0.65, 0.15)),
        (-2.0, -2.0, _deg(90)),
        (0.0, 2.0),
        "wall_gap",
    ),
    "slalom": Layout(
        (Box(-1.0, -0.9, 1.5, 0.12), Box(1.0, 0.9, 1.5, 0.12)),
        (-2.0, -2.0, _deg(0)),
        (-2.0, 2.0),
        "slalom",
    ),
    # Held out: never trained on by default, used to see whether a policy generalises.
    "heldout_cluttered": Layout(
        (
            Box(-1.2, -0.3, 0.3, 0.3),
            Box(0.0, -1.3, 0.35, 0.25),
            Box(0.2, 0.6, 0.25, 0.4),
            Box(1.4, -0.2, 0.3, 0.35),
            Box(-0.6, 1.5, 0.4, 0.2),
            Box(1.3, 1.6, 0.2, 0.25),
        ),
        (-2.0, -2.0, _deg(45)),
        (2.0, 2.0),
        "heldout_cluttered",
    ),
    "heldout_mirror": Layout(
        (
            Box(0.9, -0.9, 0.35, 0.25),
            Box(-0.1, 0.1, 0.5, 0.3),
            Box(-1.2, 1.1, 0.25, 0.45),
            Box(1.4, 0.9, 0.3, 0.4),
            Box(-1.0, -1.3, 0.45, 0.2),
        ),
        (2.0, -2.0, _deg(135)),
        (-2.0, 2.0),
        "heldout_mirror",
    ),
}
HELDOUT_LAYOUTS: tuple[str, ...] = tuple(n for n in NAMED_LAYOUTS if n.startswith("heldout_"))


LAYOUT_NAMES: tuple[str, ...] = ("default", "random", *NAMED_LAYOUTS)
"""Every layout name the env, `Config` and the scripts take: the scene file's own (`default`), one
drawn at each reset (`random`), and the named layouts above."""


def resolve_layout_name(name: str) -> str:
    """`name` if it is a layout name, else ValueError listing the allowed ones."""
    if name not in LAYOUT_NAMES:
        raise ValueError(f"unknown layout {name!r}; allowed: {list(LAYOUT_NAMES)}")
    return name


def occupancy_grid(
    layout: Layout, arena_half_m: float, clearance_m: float = ROBOT_CLEARANCE_M, res_m: float = GRID_RESOLUTION_M
) -> tuple[np.ndarray, np.ndarray]:
    """Blocked cells (True) of the arena with every box and wall inflated by `clearance_m`.

    Returns `(blocked, centres)` where `centres` are the cell-centre coordinates along one axis.
    """
    n = int(round(2 * arena_half_m / res_m))
    centres = -arena_half_m + res_m * (np.arange(n) + 0.5)
    xs, ys = np.meshgrid(centres, centres, indexing="ij")
    blocked = (np.abs(xs) > arena_half_m - clearance_m) | (np.abs(ys) > arena_half_m - clearance_m)
    for b in layout.boxes:
        blocked |= (np.abs(xs - b.x) < b.half_x + clearance_m) & (np.abs(ys - b.y) < b.half_y + clearance_m)
    return blocked, centres


def _cell(v: float, arena_half_m: float, res_m: float, n: int) -> int:
    return int(np.clip((v + arena_half_m) // res_m, 0, n - 1))


def check_layout(
    layout: Layout, arena_half_m: float, clearance_m: float = ROBOT_CLEARANCE_M, require_path: bool = False
) -> None:
    """Raise ValueError if the start or goal lies inside a box or outside the arena (with clearance),
    and with `require_path` also if no collision-free path joins them (`has_free_path`)."""
    for label, (x, y) in (("start", layout.start[:2]), ("goal", layout.goal)):
        if not (math.isfinite(x) and math.isfinite(y)):
            raise ValueError(f"layout {label} must be finite, got ({x}, {y})")
        limit = arena_half_m - clearance_m
        if abs(x) > limit or abs(y) > limit:
            raise ValueError(
                f"layout {label} ({x:.3f}, {y:.3f}) is outside the arena: |x|, |y| must be <= {limit:.3f} m"
            )
        for i, b in enumerate(layout.boxes):
            if b.contains(x, y, clearance_m):
                raise ValueError(
                    f"infeasible layout: {label} ({x:.3f}, {y:.3f}) is inside box {i} {b} "
                    f"(grown by the robot clearance {clearance_m} m)"
                )
    if not math.isfinite(layout.start[2]):
        raise ValueError(f"layout start yaw must be finite, got {layout.start[2]}")
    if require_path and not has_free_path(layout, arena_half_m, clearance_m):
        raise ValueError(
            f"infeasible layout {layout.name!r}: no collision-free path from start {layout.start[:2]} to goal "
            f"{layout.goal} (boxes grown by the robot clearance {clearance_m} m)"
        )


def shortest_path_length(
    layout: Layout, arena_half_m: float, clearance_m: float = ROBOT_CLEARANCE_M, res_m: float = GRID_RESOLUTION_M
) -> float:
    """Length (m) of the shortest collision-free start-to-goal path, or inf if there is none.

    Dijkstra on the 8-connected inflated occupancy grid; the grid path overestimates the true
    Euclidean shortest path by at most about 8% (the 8-connected metric), which the SPL metric inherits.
    """
    blocked, _ = occupancy_grid(layout, arena_half_m, clearance_m, res_m)
    n = blocked.shape[0]
    start = (_cell(layout.start[0], arena_half_m, res_m, n), _cell(layout.start[1], arena_half_m, res_m, n))
    goal = (_cell(layout.goal[0], arena_half_m, res_m, n), _cell(layout.goal[1], arena_half_m, res_m, n))
    if blocked[start] or blocked[goal]:
        return math.inf
    dist = np.full(blocked.shape, np.inf)
    dist[start] = 0.0
    heap = [(0.0, start)]
    steps = [(dx, dy, math.hypot(dx, dy)) for dx in (-1, 0, 1) for dy in (-1, 0, 1) if dx or dy]
    while heap:
        d, (i, j) = heapq.heappop(heap)
        if (i, j) == goal:
            return d * res_m
        if d > dist[i, j]:
            continue
        for dx, dy, cost in steps:
            a, b = i + dx, j + dy
            if 0 <= a < n and 0 <= b < n and not blocked[a, b] and d + cost < dist[a, b]:
                dist[a, b] = d + cost
                heapq.heappush(heap, (d + cost, (a, b)))
    return math.inf


def has_free_path(
    layout: Layout, arena_half_m: float, clearance_m: float = ROBOT_CLEARANCE_M, res_m: float = GRID_RESOLUTION_M
) -> bool:
    """True if the inflated grid connects start and goal (4-connected flood fill in numpy)."""
    blocked, _ = occupancy_grid(layout, arena_half_m, clearance_m, res_m)
    n = blocked.shape[0]
    start = (_cell(layout.start[0], arena_half_m, res_m, n), _cell(layout.start[1], arena_half_m, res_m, n))
    goal = (_cell(layout.goal[0], arena_half_m, res_m, n), _cell(layout.goal[1], arena_half_m, res_m, n))
    if blocked[start] or blocked[goal]:
        return False
    free = ~blocked
    reach = np.zeros_like(free)
    reach[start] = True
    while True:
        grown = reach.copy()
        grown[1:] |= reach[:-1]
        grown[:-1] |= reach[1:]
        grown[:, 1:] |= reach[:, :-1]
        grown[:, :-1] |= reach[:, 1:]
        grown &= free
        if grown[goal]:
            return True
        if np.array_equal(grown, reach):
            return False
        reach = grown


def random_layout(
    rng: np.random.Generator,
    arena_half_m: float,
    n_boxes: tuple[int, int] = (3, 6),
    half_extent_m: tuple[float, float] = (0.15, 0.5),
    min_start_goal_m: float = 3.0,
    max_tries: int = 200,
) -> Layout:
    """Draw boxes, start and goal from `rng` until the layout has a free start-to-goal path.

    Start and goal are at least `min_start_goal_m` apart; the start yaw points at the goal. Boxes keep
    0.3 m clear of start and goal beyond the robot clearance, so the robot never spawns touching one.
    """
    limit = arena_half_m - 0.3
    for _ in range(max_tries):
        sx, sy, gx, gy = rng.uniform(-limit, limit, size=4)
        if math.hypot(gx - sx, gy - sy) < min_start_goal_m:
            continue
        boxes = []
        for _ in range(int(rng.integers(n_boxes[0], n_boxes[1] + 1))):
            x, y = rng.uniform(-arena_half_m + 0.2, arena_half_m - 0.2, size=2)
            hx, hy = rng.uniform(*half_extent_m, size=2)
            box = Box(float(x), float(y), float(hx), float(hy))
            if not (box.contains(sx, sy, ROBOT_CLEARANCE_M + 0.3) or box.contains(gx, gy, ROBOT_CLEARANCE_M + 0.3)):
                boxes.append(box)
        yaw = math.atan2(gy - sy, gx - sx)
        layout = Layout(tuple(boxes), (float(sx), float(sy), yaw), (float(gx), float(gy)), "random")
        if has_free_path(layout, arena_half_m):
            return layout
    raise RuntimeError(f"no feasible random layout in {max_tries} tries; loosen the box counts or sizes")
