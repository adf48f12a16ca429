"""Obstacle layouts: named, random and explicit, with feasibility and shortest-path checks.

A layout is pure data (boxes, start pose, goal); the env turns it into a MuJoCo model. All lengths
are in metres, angles in radians, in the arena frame (origin at the arena centre, x east, y north).

Boxes are axis-aligned. Free space is judged on an occupancy grid in which every box (and the arena
wall) is inflated by the robot's clearance radius, so "a free path" means the robot's bounding
circle can travel from start to goal without touching anything.
"""

from __future__ import annotations

import functools
import hashlib
import heapq
import json
import math
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

if sys.version_info >= (3, 11):
    from tomllib import loads as _toml_loads
else:  # pragma: no cover
    from tomli import loads as _toml_loads

LAYOUT_FILE_SUFFIXES = (".json", ".toml")
LAYOUTS_DIR = Path(__file__).resolve().parent.parent / "models" / "layouts"
"""The shipped layout files: `heldout/` (the held-out suite, see `HELDOUT_SUITE`)."""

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

    @classmethod
    def from_file(cls, path: str | Path) -> Layout:
        """A layout from a JSON or TOML file with the keys of `from_dict` (`boxes` as a list of
        `[x, y, half_x, half_y]`, `start` `[x, y, yaw]` with yaw in radians, `goal` `[x, y]`,
        optional `name`: else the file's stem). ValueError naming the file for any problem."""
        path = Path(path)
        if path.suffix not in LAYOUT_FILE_SUFFIXES:
            raise ValueError(f"layout file {str(path)!r} must end in .json or .toml")
        if not path.is_file():
            raise ValueError(f"layout file {str(path)!r} does not exist")
        try:
            text = path.read_text()
            spec = _toml_loads(text) if path.suffix == ".toml" else json.loads(text)
            if isinstance(spec, dict):
                spec = {"name": path.stem, **spec}
            return cls.from_dict(spec)
        except (ValueError, TypeError) as err:  # json/toml decode errors are ValueErrors
            raise ValueError(f"layout file {str(path)!r}: {err}") from None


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
# The held-out suite's other layouts are files (models/layouts/heldout/*.json, drawn by
# scripts/make_heldout.py or made by hand); they join the named layouts under their file names.
for _path in sorted((LAYOUTS_DIR / "heldout").glob("*.json")):
    NAMED_LAYOUTS[_path.stem] = Layout.from_file(_path)
HELDOUT_LAYOUTS: tuple[str, ...] = tuple(n for n in NAMED_LAYOUTS if n.startswith("heldout_"))
HELDOUT_SUITE: tuple[str, ...] = ("default", *HELDOUT_LAYOUTS)
"""The held-out suite: layouts never trained on by default (`default` included: the training
world is `random`), for measuring generalisation, never for choosing hyperparameters."""


def layouts_digest(names: tuple[str, ...] | list[str]) -> str:
    """A short SHA-256 of the boxes, starts and goals of the named layouts (`default` and `random`
    stand for themselves): stored with results measured on them, so that a changed layout file
    does not pass for the one they were measured on."""
    h = hashlib.sha256()
    for name in names:
        layout = NAMED_LAYOUTS.get(name)
        h.update(json.dumps(layout.to_dict() if layout is not None else name, sort_keys=True).encode())
    return h.hexdigest()[:16]


LAYOUT_NAMES: tuple[str, ...] = ("default", "random", *NAMED_LAYOUTS)
"""Every layout name the env, `Config` and the scripts take: the scene file's own (`default`), one
drawn at each reset (`random`), and the named layouts above. A path to a layout file (.json or
.toml, `Layout.from_file`) is taken wherever a name is."""


def is_layout_file(name: str) -> bool:
    return isinstance(name, str) and name.endswith(LAYOUT_FILE_SUFFIXES)


def layout_label(name: str) -> str:
    """A layout name fit for file names: a layout file by its stem, a name as it is."""
    return Path(name).stem if is_layout_file(name) else name


def resolve_layout_name(name: str) -> str:
    """`name` if it is a layout name or a readable layout file, else ValueError saying what is allowed."""
    if is_layout_file(name):
        Layout.from_file(name)  # raises with the file's problem
        return name
    if name not in LAYOUT_NAMES:
        raise ValueError(f"unknown layout {name!r}; allowed: {list(LAYOUT_NAMES)} or a .json/.toml layout file")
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
    It reads the goal's distance field (`path_distance_field`) at the start's cell; the field of the
    last layouts' boxes and goals is kept, so evaluation episodes on one layout with different starts
    (start noise) search the grid once (~17 ms each time otherwise).
    """
    field = _goal_field(layout.boxes, layout.goal, arena_half_m, clearance_m, res_m)
    n = field.shape[0]
    return float(field[_cell(layout.start[0], arena_half_m, res_m, n), _cell(layout.start[1], arena_half_m, res_m, n)])


def path_distance_field(
    layout: Layout, arena_half_m: float, clearance_m: float = ROBOT_CLEARANCE_M, res_m: float = GRID_RESOLUTION_M
) -> np.ndarray:
    """The collision-free path length (m) from every cell of the inflated grid to the goal (inf
    where blocked or cut off): `field[_cell(x), _cell(y)]`, the same grid as `occupancy_grid`."""
    return _goal_field(layout.boxes, layout.goal, arena_half_m, clearance_m, res_m).copy()


@functools.lru_cache(maxsize=32)
def _goal_field(
    boxes: tuple[Box, ...], goal: tuple[float, float], arena_half_m: float, clearance_m: float, res_m: float
) -> np.ndarray:
    """`path_distance_field` of the boxes and goal, read-only (cached: callers must not write)."""
    blocked, _ = occupancy_grid(Layout(boxes, (0.0, 0.0, 0.0), goal), arena_half_m, clearance_m, res_m)
    n = blocked.shape[0]
    target = (_cell(goal[0], arena_half_m, res_m, n), _cell(goal[1], arena_half_m, res_m, n))
    field = np.full(blocked.shape, np.inf) if blocked[target] else _dijkstra(blocked, target) * res_m
    field.flags.writeable = False
    return field


def _dijkstra(
    blocked: np.ndarray,
    source: tuple[int, int],
    target: tuple[int, int] | None = None,
    weight: np.ndarray | None = None,
) -> np.ndarray:
    """Grid distances (in cells) from `source` on the 8-connected free cells; with `target`, it stops
    once the target's distance is final (the rest of the array is then partial). With `weight` (a
    cost per unit length for every cell, >= 1), a step between two cells costs its length times the
    mean of their weights."""
    n = blocked.shape[0]
    dist = np.full(blocked.shape, np.inf)
    dist[source] = 0.0
    heap = [(0.0, source)]
    steps = [(dx, dy, math.hypot(dx, dy)) for dx in (-1, 0, 1) for dy in (-1, 0, 1) if dx or dy]
    w = None if weight is None else weight.tolist()
    while heap:
        d, (i, j) = heapq.heappop(heap)
        if (i, j) == target:
            return dist
        if d > dist[i, j]:
            continue
        for dx, dy, cost in steps:
            a, b = i + dx, j + dy
            if 0 <= a < n and 0 <= b < n and not blocked[a, b]:
                if w is not None:
                    cost = cost * 0.5 * (w[i][j] + w[a][b])
                if d + cost < dist[a, b]:
                    dist[a, b] = d + cost
                    heapq.heappush(heap, (d + cost, (a, b)))
    return dist


def obstacle_distance(layout: Layout, arena_half_m: float, xy: np.ndarray) -> np.ndarray:
    """Distance (m) from the points `xy` `(..., 2)` to the nearest box surface or arena wall (0 inside
    a box), `(...)`."""
    x, y = xy[..., 0], xy[..., 1]
    dist = np.maximum(arena_half_m - np.maximum(np.abs(x), np.abs(y)), 0.0)
    for b in layout.boxes:
        dx = np.maximum(np.abs(x - b.x) - b.half_x, 0.0)
        dy = np.maximum(np.abs(y - b.y) - b.half_y, 0.0)
        dist = np.minimum(dist, np.hypot(dx, dy))
    return dist


GEODESIC_RESOLUTION_M = 0.1
"""Grid cell (m) of `GeodesicField` (a 50 x 50 grid in the 5 m arena: ~10 ms to build)."""
GEODESIC_CLEARANCE_M = 0.1
"""Inflation (m) of the boxes in `GeodesicField`: below the robot's clearance, so every gap that the
free-path check (0.15 m on a 0.05 m grid) lets through stays open on the coarser grid, and above
half a cell, so that no 0.1 m wall falls between cell centres."""
MAX_PATH_CLEARANCE_M = 1.0
"""Largest soft clearance (m) of `GeodesicField.of` (`path_clearance_m`)."""


def check_path_clearance(
    path_clearance_m: float, path_clearance_cost: float, clearance_m: float = GEODESIC_CLEARANCE_M
) -> None:
    """Raise ValueError unless `path_clearance_m` is 0 (off) or in (`clearance_m`,
    `MAX_PATH_CLEARANCE_M`] and `path_clearance_cost` is a finite number >= 0."""
    r = path_clearance_m
    if not (is_real_number(r) and (r == 0 or clearance_m < r <= MAX_PATH_CLEARANCE_M)):
        raise ValueError(
            f"path_clearance_m must be 0 (off) or in ({clearance_m:g}, {MAX_PATH_CLEARANCE_M:g}] m, got {r!r}"
        )
    if not (is_real_number(path_clearance_cost) and math.isfinite(path_clearance_cost) and path_clearance_cost >= 0):
        raise ValueError(f"path_clearance_cost must be a finite number >= 0, got {path_clearance_cost!r}")


def is_real_number(value: object) -> bool:
    """A Python or NumPy int or float, not a bool (finiteness is the caller's check)."""
    return isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool)


@dataclass(frozen=True)
class GeodesicField:
    """The path length (m) around the boxes from every point of the arena to a layout's goal: the
    potential of the env's `progress_metric="geodesic"` (the progress reward of a detour).

    `values[i, j]` is the 8-connected grid path length from the centre of cell (i, j) (x index,
    y index) to the goal's cell, on the grid of `occupancy_grid` with the boxes inflated by
    `GEODESIC_CLEARANCE_M`. A blocked cell (or one cut off from the goal) holds the value of the
    nearest reachable cell centre plus the straight distance to it, so the field is finite and
    continuous where the robot can be, and a wall's two sides never mix. `at` interpolates
    bilinearly between cell centres. Building one takes ~7 ms (this project's machine).

    With a soft clearance `path_clearance_m` > `GEODESIC_CLEARANCE_M` (0: none), a metre of path
    costs more near the boxes and the arena walls: `1 + path_clearance_cost * ramp` per metre, with
    `ramp` falling linearly from 1 at `GEODESIC_CLEARANCE_M` from the nearest surface to 0 at
    `path_clearance_m` (`obstacle_distance`). The field is then that cost to the goal (in metres of
    open floor), and its descent (`descent_bearing`) leads around a box corner with room to spare
    where there is room, and still through any gap the hard inflation leaves open. At 0 it is the
    plain path length, computed as before.

    `of` raises `ValueError` if the goal's own cell is blocked, which no layout that passes
    `check_layout` can make: its goal is at least `ROBOT_CLEARANCE_M` (0.15 m) from every box and
    arena wall on one axis, its cell centre at most half a cell (0.05 m) from it on each axis, and
    the boxes are grown by only 0.1 m here.
    """

    values: np.ndarray
    origin_m: float  # coordinate of the first cell centre, on both axes
    res_m: float

    @classmethod
    def of(
        cls,
        layout: Layout,
        arena_half_m: float,
        clearance_m: float = GEODESIC_CLEARANCE_M,
        res_m: float = GEODESIC_RESOLUTION_M,
        path_clearance_m: float = 0.0,
        path_clearance_cost: float = 1.0,
    ) -> GeodesicField:
        check_path_clearance(path_clearance_m, path_clearance_cost, clearance_m)
        blocked, centres = occupancy_grid(layout, arena_half_m, clearance_m, res_m)
        n = blocked.shape[0]
        goal = (_cell(layout.goal[0], arena_half_m, res_m, n), _cell(layout.goal[1], arena_half_m, res_m, n))
        if blocked[goal]:
            raise ValueError(
                f"the goal {layout.goal} of layout {layout.name!r} is inside a box grown by {clearance_m} m"
            )
        xs, ys = np.meshgrid(centres, centres, indexing="ij")
        weight = None
        if path_clearance_m > 0:
            gap = obstacle_distance(layout, arena_half_m, np.stack([xs, ys], axis=-1))
            ramp = np.clip((path_clearance_m - gap) / (path_clearance_m - clearance_m), 0.0, 1.0)
            weight = 1.0 + path_clearance_cost * ramp
        values = _dijkstra(blocked, goal, weight=weight) * res_m
        known = np.isfinite(values)
        if not known.all():
            # The nearest reachable centre of a blocked point lies on the rim of the reachable cells.
            padded = np.pad(~known, 1, constant_values=False)
            rim = known & (
                padded[:-2, 1:-1]
                | padded[2:, 1:-1]
                | padded[1:-1, :-2]
                | padded[1:-1, 2:]
                | padded[:-2, :-2]
                | padded[2:, 2:]
                | padded[:-2, 2:]
                | padded[2:, :-2]
            )
            good, bad = np.flatnonzero(rim), np.flatnonzero(~known)
            gx, gy, bx, by = xs.flat[good], ys.flat[good], xs.flat[bad], ys.flat[bad]
            gap = np.hypot(bx[:, None] - gx[None, :], by[:, None] - gy[None, :])
            nearest = np.argmin(gap, axis=1)
            values.flat[bad] = values.flat[good[nearest]] + gap[np.arange(len(bad)), nearest]
        return cls(values, float(centres[0]), res_m)

    def at(self, xy: np.ndarray) -> np.ndarray:
        """The field at the points `xy` `(m, 2)` (m), `(m,)`; see `interpolate`."""
        return interpolate(self.values[None], self.origin_m, self.res_m, xy[:, None, :])[:, 0]


def interpolate(values: np.ndarray, origin_m: float, res_m: float, xy: np.ndarray) -> np.ndarray:
    """Bilinear interpolation of fields `values` `(K, n, n)` at points `xy` `(K, m, 2)`: `(K, m)`
    (field k at the points of row k; clamped to the outer cell centres). Elementwise NumPy only, so
    one point gives the same bits alone as in a batch (the single env and the vector env agree)."""
    n = values.shape[1]
    u = (xy[..., 0] - origin_m) / res_m
    v = (xy[..., 1] - origin_m) / res_m
    i = np.clip(np.floor(u), 0, n - 2).astype(np.int64)
    j = np.clip(np.floor(v), 0, n - 2).astype(np.int64)
    s = np.clip(u - i, 0.0, 1.0)
    t = np.clip(v - j, 0.0, 1.0)
    k = np.arange(values.shape[0])[:, None]
    v00, v10, v01, v11 = values[k, i, j], values[k, i + 1, j], values[k, i, j + 1], values[k, i + 1, j + 1]
    return (1 - s) * (1 - t) * v00 + s * (1 - t) * v10 + (1 - s) * t * v01 + s * t * v11


def descent_bearing(
    values: np.ndarray, origin_m: float, res_m: float, pos: np.ndarray, axes: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The direction in which fields `values` `(K, n, n)` fall fastest at points `pos` `(K, 2)`
    (m), in the robot frames `axes` `(K, 4)` (the body's x and y axes as `rot[0,0], rot[1,0],
    rot[0,1], rot[1,1]`): `(sin, cos, ok)` of that bearing, each `(K,)`, positive sin on the left.

    The gradient is the central difference of `interpolate` one grid cell to each side; `ok` is
    False where it vanishes (at the goal's cell, or on a ridge where two ways are equally short),
    and there the bearing is `(0, 1)` (straight ahead): the env falls back to the goal's own
    bearing. On a `GeodesicField` (8-connected grid path lengths, whose gradient takes one direction
    per 45-degree sector of the open floor) the bearing is within 22.5 degrees of the true shortest
    path's, exact along the grid's axes and diagonals: the first step of the shortest path around
    the boxes, what a global planner on the known map hands a local controller (the env's
    `path_guidance`). Elementwise NumPy, so one env alone and in a batch get the same bits."""
    offsets = np.array([[res_m, 0.0], [-res_m, 0.0], [0.0, res_m], [0.0, -res_m]])
    f = interpolate(values, origin_m, res_m, pos[:, None, :] + offsets[None])
    gx, gy = f[:, 1] - f[:, 0], f[:, 3] - f[:, 2]  # the descent direction, times 2 res_m
    fx = axes[:, 0] * gx + axes[:, 1] * gy
    fy = axes[:, 2] * gx + axes[:, 3] * gy
    norm = np.sqrt(fx * fx + fy * fy)
    ok = norm > 1e-9
    safe = np.where(ok, norm, 1.0)
    return np.where(ok, fy / safe, 0.0), np.where(ok, fx / safe, 1.0), ok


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


@dataclass(frozen=True)
class RandomLayoutSpec:
    """The distribution `random_layout` draws from (the training world `layout="random"`).

    | field             | default      | meaning                                                          |
    |-------------------|--------------|------------------------------------------------------------------|
    | `boxes`           | (3, 6)       | number of boxes, uniform in [min, max]                           |
    | `box_half_m`      | (0.15, 0.5)  | half extent of a box side (m), uniform, per side                 |
    | `walls`           | (0, 0)       | number of wall segments (0.1 m thick, along x or y)              |
    | `wall_length_m`   | (1.0, 3.0)   | wall length (m), uniform                                         |
    | `blocked_share`   | 0.0          | share of layouts whose straight start-goal line a box crosses    |
    | `random_heading`  | False        | start yaw uniform in [-pi, pi) (else: facing the goal)           |
    | `min_start_goal_m`| 3.0          | least start-goal distance (m), in [0, 6]                         |
    | `turn_room`       | False        | a turning circle fits beside the start (`has_turn_room`)         |
    | `blocked_by_wall_share` | 0.0    | of the blocked layouts, the share blocked by a wall across the   |
    |                   |              | line (length `wall_length_m`) instead of a box                   |

    Start and goal are uniform over the arena (0.3 m from its walls); boxes and walls keep 0.3 m
    beyond the robot clearance from both, and every layout has a collision-free path.
    """

    boxes: tuple[int, int] = (3, 6)
    box_half_m: tuple[float, float] = (0.15, 0.5)
    walls: tuple[int, int] = (0, 0)
    wall_length_m: tuple[float, float] = (1.0, 3.0)
    blocked_share: float = 0.0
    random_heading: bool = False
    min_start_goal_m: float = 3.0
    turn_room: bool = False
    blocked_by_wall_share: float = 0.0

    def __post_init__(self) -> None:
        for name in ("boxes", "walls", "box_half_m", "wall_length_m"):
            lo, hi = getattr(self, name)
            if not (math.isfinite(lo) and math.isfinite(hi) and 0 <= lo <= hi):
                raise ValueError(
                    f"random layout {name} must be a range (min, max) with 0 <= min <= max, got {(lo, hi)}"
                )
        if self.box_half_m[0] <= 0 or self.wall_length_m[0] <= 0:
            raise ValueError("random layout box and wall sizes must be > 0")
        for name in ("blocked_share", "blocked_by_wall_share"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"random layout {name} must be in [0, 1], got {getattr(self, name)!r}")
        if not (math.isfinite(self.min_start_goal_m) and 0 <= self.min_start_goal_m <= 6.0):
            raise ValueError(f"random layout min_start_goal_m must be in [0, 6], got {self.min_start_goal_m!r}")


HELDOUT_SEED = 20261213
"""Seed of the held-out suite's drawn layouts (`SeedSequence(HELDOUT_SEED)`; training draws from
`SeedSequence([run seed, episode, 0])`): `scripts/make_heldout.py` writes them to `LAYOUTS_DIR`."""
HELDOUT_SPEC = RandomLayoutSpec(
    boxes=(4, 8),
    box_half_m=(0.15, 0.6),
    walls=(1, 2),
    wall_length_m=(1.5, 3.5),
    blocked_share=0.8,
    random_heading=True,
)
"""The distribution of the held-out suite's drawn layouts, wider than the training world's: more and
larger boxes, long walls, the straight line mostly blocked, any start heading."""


def segment_blocked(layout: Layout, margin: float = 0.0) -> bool:
    """Whether the straight start-goal segment crosses a box (grown by `margin`)."""
    (sx, sy), (gx, gy) = layout.start[:2], layout.goal
    for b in layout.boxes:
        # Slab test of the segment against the grown box.
        t0, t1 = 0.0, 1.0
        for p, d, c, h in ((sx, gx - sx, b.x, b.half_x + margin), (sy, gy - sy, b.y, b.half_y + margin)):
            if abs(d) < 1e-12:
                if abs(p - c) > h:
                    break
                continue
            ta, tb = sorted(((c - h - p) / d, (c + h - p) / d))
            t0, t1 = max(t0, ta), min(t1, tb)
            if t0 > t1:
                break
        else:
            return True
    return False


TURN_MARGIN_M = 0.15
"""Room beyond the robot's turning circle that `has_turn_room` asks for: the chassis' half width and
the sensor mast ahead of the axle (0.1 m) plus `d_min` (0.1 m) of its outward ray, less overlap."""
TURN_CENTRE_AHEAD_M = 0.075
"""How far ahead of the start the centre of the robot's first full turn lies: starting from rest, the
wheels take a few steps to reach their turning speeds, so the circle it really drives is shifted
forward (measured: the chassis and the `d_min` points of nine rays over +-90 degrees stay within
0.465 m of this centre while circling from rest, against 0.528 m of the start's side point;
`test_a_start_with_turn_room_can_circle_without_collision`)."""


def has_turn_room(layout: Layout, arena_half_m: float, turn_radius_m: float) -> bool:
    """Whether the robot can circle at its start: the disc of radius `turn_radius_m + TURN_MARGIN_M`
    around the centre of its left or of its right tightest turn (`TURN_CENTRE_AHEAD_M` ahead of the
    start's side points) is free of walls and boxes. A robot
    that can neither stop nor turn on the spot has no way out of a start without it (facing a wall
    closer than a turning circle); with it, it can circle there and leave at any heading."""
    x, y, yaw = layout.start
    room = turn_radius_m + TURN_MARGIN_M
    x, y = x + TURN_CENTRE_AHEAD_M * math.cos(yaw), y + TURN_CENTRE_AHEAD_M * math.sin(yaw)
    for side in (1.0, -1.0):
        cx, cy = x - side * turn_radius_m * math.sin(yaw), y + side * turn_radius_m * math.cos(yaw)
        if abs(cx) + room > arena_half_m or abs(cy) + room > arena_half_m:
            continue
        if all(
            math.hypot(max(abs(cx - b.x) - b.half_x, 0.0), max(abs(cy - b.y) - b.half_y, 0.0)) >= room
            for b in layout.boxes
        ):
            return True
    return False


def _clear_of(box: Box, points: tuple[tuple[float, float], ...], margin_m: float) -> bool:
    """Whether `box` keeps `margin_m` from each of `points` (a random layout's start and goal)."""
    return not any(box.contains(x, y, margin_m) for x, y in points)


def random_layout(
    rng: np.random.Generator,
    arena_half_m: float,
    spec: RandomLayoutSpec | None = None,
    max_tries: int = 200,
    turn_radius_m: float = 0.0,
) -> Layout:
    """Draw a layout from `spec` (default `RandomLayoutSpec()`) with `rng` until it has a free
    start-to-goal path (see `RandomLayoutSpec`) and, with `spec.turn_room`, room at the start for a
    turn of `turn_radius_m` (`has_turn_room`; the env passes its own). With the default spec the
    draws are those of earlier versions, call for call."""
    spec = spec or RandomLayoutSpec()
    if spec.turn_room and not turn_radius_m > 0:
        raise ValueError(f"random layouts with turn_room need the robot's turn radius > 0, got {turn_radius_m!r}")
    limit = arena_half_m - 0.3
    keep_clear = ROBOT_CLEARANCE_M + 0.3
    # Blocked or not is decided once per layout (redrawing it with each try would favour the kind
    # that is rejected less often).
    want_blocked = spec.blocked_share > 0 and rng.random() < spec.blocked_share
    # Blocked by a wall (not a box) is decided once per layout too, and only drawn where asked for.
    wall_blocked = want_blocked and spec.blocked_by_wall_share > 0 and rng.random() < spec.blocked_by_wall_share
    for _ in range(max_tries):
        # Start and goal are redrawn until they are far enough apart, outside the count of tries: a
        # long least distance rejects most pairs, and a pair costs four numbers, not a layout.
        for _ in range(10_000):
            sx, sy, gx, gy = rng.uniform(-limit, limit, size=4)
            if math.hypot(gx - sx, gy - sy) >= spec.min_start_goal_m:
                break
        else:
            continue
        ends = ((sx, sy), (gx, gy))
        boxes = []
        for _ in range(int(rng.integers(spec.boxes[0], spec.boxes[1] + 1))):
            x, y = rng.uniform(-arena_half_m + 0.2, arena_half_m - 0.2, size=2)
            hx, hy = rng.uniform(*spec.box_half_m, size=2)
            box = Box(float(x), float(y), float(hx), float(hy))
            if _clear_of(box, ends, keep_clear):
                boxes.append(box)
        if spec.walls[1] > 0:
            for _ in range(int(rng.integers(spec.walls[0], spec.walls[1] + 1))):
                x, y = rng.uniform(-arena_half_m + 0.2, arena_half_m - 0.2, size=2)
                half_length = float(rng.uniform(*spec.wall_length_m)) / 2
                along_x = bool(rng.random() < 0.5)
                box = Box(float(x), float(y), half_length if along_x else 0.05, 0.05 if along_x else half_length)
                if _clear_of(box, ends, keep_clear):
                    boxes.append(box)
        if spec.random_heading:
            yaw = float(rng.uniform(-math.pi, math.pi))
        else:
            yaw = math.atan2(gy - sy, gx - sx)
        layout = Layout(tuple(boxes), (float(sx), float(sy), yaw), (float(gx), float(gy)), "random")
        if wall_blocked:
            # A wall across the line, somewhere in its middle, across its main direction and crossing
            # it anywhere along its own length (a gap may be left at either end, or none: then the
            # free-path test below redraws).
            t = float(rng.uniform(0.35, 0.65))
            half_length = float(rng.uniform(*spec.wall_length_m)) / 2
            offset = float(rng.uniform(-half_length, half_length))
            cx, cy = sx + t * (gx - sx), sy + t * (gy - sy)
            if abs(gx - sx) >= abs(gy - sy):  # the line runs mostly along x: the wall along y
                box = Box(float(cx), float(cy + offset), 0.05, half_length)
            else:
                box = Box(float(cx + offset), float(cy), half_length, 0.05)
            if not _clear_of(box, ends, keep_clear):
                continue
            layout = Layout((*boxes, box), layout.start, layout.goal, "random")
        elif spec.blocked_share > 0 and want_blocked != segment_blocked(layout):
            if not want_blocked:
                continue
            # Block the line with one more box across it, somewhere in its middle.
            t = float(rng.uniform(0.35, 0.65))
            hx, hy = rng.uniform(*spec.box_half_m, size=2)
            box = Box(float(sx + t * (gx - sx)), float(sy + t * (gy - sy)), float(hx), float(hy))
            if not _clear_of(box, ends, keep_clear):
                continue
            layout = Layout((*boxes, box), layout.start, layout.goal, "random")
        if spec.turn_room and not has_turn_room(layout, arena_half_m, turn_radius_m):
            continue
        if has_free_path(layout, arena_half_m):
            return layout
    raise RuntimeError(f"no feasible random layout in {max_tries} tries; loosen the box counts or sizes")
