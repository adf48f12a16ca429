"""The scene builder: a layout in, a compiled MuJoCo model out, with the ids and masks a step needs.

`SceneBuilder(model_path, ray_angle_deg, n_rays)` reads and checks the MJCF scene once
(`models/scene.xml` by default, which includes `models/robot.xml`), and `build(boxes)` returns a
`Scene` for a set of box obstacles: the compiled model, fresh `MjData`, the rays turned to their
angles, and every id the env looks up per step. Three rays (the paper) are the scene's own sites
`ray_left`, `ray_front`, `ray_right`, the side ones turned to +-`ray_angle_deg`; any other number
`n_rays` adds sites `ray_0` ... `ray_{n-1}` (left to right, evenly from +`ray_angle_deg` to
-`ray_angle_deg`; one ray looks ahead) with a rangefinder each, on the robot body at the position
and default class of `ray_front`. Obstacles are new geoms of a freshly compiled model (MjSpec),
never moved geoms of an old one: moving a compiled geom leaves stale bounding volumes and the
robot drives through the box (see shared/DESIGN.md). The default layout's model is compiled once
and reused.

The scene file must hold, by name: sites `goal`, `ray_left`, `ray_front`, `ray_right`; rangefinder
sensors `range_left`, `range_front`, `range_right`; joints `robot_root`, `left_wheel`,
`right_wheel`, `caster`; actuators `left_wheel`, `right_wheel`; bodies `robot`, `left_wheel`,
`right_wheel`; geoms `floor`, `left_wheel`, `caster`. Obstacles are axis-aligned boxes named
`obstacle_*` directly under worldbody; the goal's success radius is the `goal` site's radius.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from vcep_mj._mj import mujoco
from vcep_mj.layouts import Box, Layout

MODELS_DIR = Path(__file__).resolve().parent.parent / "models"
DEFAULT_SCENE = MODELS_DIR / "scene.xml"
RAY_SITES = ("ray_left", "ray_front", "ray_right")
RANGE_SENSORS = ("range_left", "range_front", "range_right")
OBSTACLE_PREFIX = "obstacle_"
OBSTACLE_HEIGHT_M = 0.3
MAX_RAYS = 64
MAX_RAY_ANGLE_DEG = 90.0
"""The widest the outermost rays may point from the heading (degrees): a ray never looks back."""

_REQUIRED = {
    mujoco.mjtObj.mjOBJ_SITE: ("goal", *RAY_SITES),
    mujoco.mjtObj.mjOBJ_SENSOR: RANGE_SENSORS,
    mujoco.mjtObj.mjOBJ_JOINT: ("robot_root", "left_wheel", "right_wheel", "caster"),
    mujoco.mjtObj.mjOBJ_ACTUATOR: ("left_wheel", "right_wheel"),
    mujoco.mjtObj.mjOBJ_BODY: ("robot", "left_wheel", "right_wheel"),
    mujoco.mjtObj.mjOBJ_GEOM: ("floor", "left_wheel", "caster"),
}


@dataclass
class Scene:
    """A compiled model with its data and the ids a step uses (no name look-ups per step)."""

    model: mujoco.MjModel
    data: mujoco.MjData
    boxes: tuple[Box, ...]
    goal_site: int
    robot_body: int
    root_qpos: int
    root_qvel: int
    range_adr: np.ndarray  # sensordata addresses of the ranges, left to right
    ray_sites: np.ndarray
    wheel_radius: float
    track: float
    wheel_qpos: list[int]
    wheel_qvel: list[int]
    caster_qpos: int
    caster_qvel: int
    caster_radius: float
    actuators: list[int]
    robot_geom: np.ndarray  # bool mask over geoms: part of the robot
    solid_geom: np.ndarray  # bool mask over geoms: a wall or obstacle (world geoms but the floor)
    rest_height: float  # chassis height with the wheels on the floor


class SceneBuilder:
    """Reads a scene file once; `build(boxes)` compiles it with those obstacles (see module doc)."""

    def __init__(self, model_path: str | Path | None = None, ray_angle_deg: float = 45.0, n_rays: int = 3) -> None:
        self.model_path = Path(model_path) if model_path is not None else DEFAULT_SCENE
        self.ray_angle_deg = float(ray_angle_deg)
        self.ray_angles_deg = ray_angles(self.ray_angle_deg, n_rays)
        self._spec = _load_spec(self.model_path)
        _require_names(_compile(self._spec, self.model_path), self.model_path)
        if n_rays == 3:
            self.ray_sites, self.range_sensors = RAY_SITES, RANGE_SENSORS
        else:
            self.ray_sites, self.range_sensors = _add_rays(self._spec, n_rays)
        base = _compile(self._spec, self.model_path)
        self.default_layout = _layout_from_model(base)
        self.arena_half_m = float(base.geom("floor").size[0])
        self.goal_radius_m = float(base.site("goal").size[0])
        self.timestep = float(base.opt.timestep)
        self.track_m = float(abs(base.body("left_wheel").pos[1] - base.body("right_wheel").pos[1]))
        wheel_radius = float(base.geom("left_wheel").size[0])
        ranges = [base.actuator(n).ctrlrange for n in ("left_wheel", "right_wheel")]
        limited = all(base.actuator(n).ctrllimited for n in ("left_wheel", "right_wheel"))
        # The fastest wheel rim speed (m/s) a velocity servo is asked for and can follow.
        self.wheel_speed_limit_m_s = min(float(abs(r).min()) for r in ranges) * wheel_radius if limited else math.inf
        self._default_model = base  # the default layout never needs a recompile

    def build(self, boxes: tuple[Box, ...]) -> Scene:
        if boxes == self.default_layout.boxes:
            model = self._default_model
        else:
            spec = self._spec.copy()
            for geom in list(spec.worldbody.geoms):
                if geom.name.startswith(OBSTACLE_PREFIX):
                    spec.delete(geom)
            obstacle_class = spec.find_default("obstacle")
            for i, b in enumerate(boxes):
                spec.worldbody.add_geom(
                    name=f"{OBSTACLE_PREFIX}{i}",
                    type=mujoco.mjtGeom.mjGEOM_BOX,
                    size=[b.half_x, b.half_y, OBSTACLE_HEIGHT_M / 2],
                    pos=[b.x, b.y, OBSTACLE_HEIGHT_M / 2],
                    default=obstacle_class,
                )
            model = _compile(spec, self.model_path)
        set_ray_angles(model, self.ray_sites, self.ray_angles_deg)
        return _index(model, mujoco.MjData(model), boxes, self.ray_sites, self.range_sensors)


def ray_angles(ray_angle_deg: float, n_rays: int) -> tuple[float, ...]:
    """The rays' angles from the heading in degrees, left (+) to right (-): evenly from
    +ray_angle_deg to -ray_angle_deg; one ray looks ahead."""
    if isinstance(n_rays, bool) or int(n_rays) != n_rays or not 1 <= n_rays <= MAX_RAYS:
        raise ValueError(f"n_rays must be an integer in [1, {MAX_RAYS}], got {n_rays!r}")
    if n_rays == 1:
        return (0.0,)
    return tuple(float(a) for a in np.linspace(ray_angle_deg, -ray_angle_deg, int(n_rays)))


def set_ray_angles(model: mujoco.MjModel, sites: tuple[str, ...], angles_deg: tuple[float, ...]) -> None:
    """Turn each ray site to its angle from the heading, in the horizontal plane (a rangefinder
    looks along its site's +z). The paper's front ray (angle 0) keeps the scene file's direction."""
    for site, angle in zip(sites, angles_deg, strict=True):
        if site == "ray_front":
            continue
        i = model.site(site).id
        model.site_quat[i] = _ray_quat(angle)
        # A site compiled without a rotation shares its body's frame, and MuJoCo then skips its quat.
        model.site_sameframe[i] = 0


def _ray_quat(angle_deg: float) -> np.ndarray:
    """The site rotation that points its +z (a rangefinder's ray) `angle_deg` left of the heading."""
    yaw = math.radians(angle_deg)
    quat = np.zeros(4)
    mujoco.mju_quatZ2Vec(quat, np.array([math.cos(yaw), math.sin(yaw), 0.0]))
    return quat


def _add_rays(spec: mujoco.MjSpec, n: int) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """Add n ray sites (at `ray_front`'s position and class) and their rangefinders to the spec."""
    front = spec.site("ray_front")
    template = spec.sensor("range_front")  # its data spec and noise/cutoff settings
    body = front.parent
    sites, sensors = [], []
    for i in range(n):
        site = body.add_site(name=f"ray_{i}", pos=front.pos, size=front.size, group=front.group, rgba=front.rgba)
        site.type = front.type
        site.quat = _ray_quat(90.0)  # any rotation: the builder turns each ray to its angle
        sensor = spec.add_sensor(name=f"range_{i}", type=mujoco.mjtSensor.mjSENS_RANGEFINDER)
        sensor.objtype = mujoco.mjtObj.mjOBJ_SITE
        sensor.objname = site.name
        sensor.intprm = template.intprm
        sensor.cutoff = template.cutoff
        sites.append(site.name)
        sensors.append(sensor.name)
    return tuple(sites), tuple(sensors)


def _index(
    model: mujoco.MjModel,
    data: mujoco.MjData,
    boxes: tuple[Box, ...],
    ray_sites: tuple[str, ...] = RAY_SITES,
    range_sensors: tuple[str, ...] = RANGE_SENSORS,
) -> Scene:
    robot = model.body("robot").id
    robot_bodies = [b for b in range(model.nbody) if _is_descendant(model, b, robot)]
    floor = model.geom("floor").id
    wheels = [model.joint(n).id for n in ("left_wheel", "right_wheel")]
    caster = model.joint("caster").id
    wheel_radius = float(model.geom("left_wheel").size[0])
    root = model.joint("robot_root").id
    return Scene(
        model=model,
        data=data,
        boxes=boxes,
        goal_site=model.site("goal").id,
        robot_body=robot,
        root_qpos=int(model.jnt_qposadr[root]),
        root_qvel=int(model.jnt_dofadr[root]),
        range_adr=np.array([model.sensor_adr[model.sensor(s).id] for s in range_sensors]),
        ray_sites=np.array([model.site(s).id for s in ray_sites]),
        wheel_radius=wheel_radius,
        track=float(abs(model.body("left_wheel").pos[1] - model.body("right_wheel").pos[1])),
        wheel_qpos=[int(model.jnt_qposadr[j]) for j in wheels],
        wheel_qvel=[int(model.jnt_dofadr[j]) for j in wheels],
        caster_qpos=int(model.jnt_qposadr[caster]),
        caster_qvel=int(model.jnt_dofadr[caster]),
        caster_radius=float(model.geom("caster").size[0]),
        actuators=[model.actuator(n).id for n in ("left_wheel", "right_wheel")],
        robot_geom=np.isin(model.geom_bodyid, robot_bodies),
        solid_geom=(model.geom_bodyid == 0) & (np.arange(model.ngeom) != floor),
        rest_height=float(-model.body("left_wheel").pos[2] + wheel_radius),
    )


def draw_rays(
    scene: mujoco.MjvScene, data: mujoco.MjData, ray_sites: np.ndarray, ranges: np.ndarray, d_min: float, d_max: float
) -> None:
    """Add the rays to a render scene as capsules: green when clear, orange within d_max, red below d_min."""
    for site, r in zip(ray_sites, ranges, strict=True):
        if scene.ngeom >= scene.maxgeom:
            return
        start = data.site_xpos[site].copy()
        end = start + r * data.site_xmat[site].reshape(3, 3)[:, 2]
        if r < d_min:
            rgba = np.array([1.0, 0.0, 0.0, 1.0], dtype=np.float32)
        elif r < d_max:
            rgba = np.array([1.0, 0.55, 0.0, 1.0], dtype=np.float32)
        else:
            rgba = np.array([0.1, 0.8, 0.1, 1.0], dtype=np.float32)
        geom = scene.geoms[scene.ngeom]
        mujoco.mjv_initGeom(geom, mujoco.mjtGeom.mjGEOM_CAPSULE, np.zeros(3), np.zeros(3), np.zeros(9), rgba)
        mujoco.mjv_connector(geom, mujoco.mjtGeom.mjGEOM_CAPSULE, 0.012, start, end)
        scene.ngeom += 1


def _load_spec(path: Path) -> mujoco.MjSpec:
    if not path.is_file():
        raise ValueError(f"MJCF file {str(path)!r} does not exist")
    try:
        return mujoco.MjSpec.from_file(str(path))
    except Exception as err:  # mujoco raises ValueError with the parser's message
        raise ValueError(f"malformed MJCF file {str(path)!r}: {err}") from None


def _compile(spec: mujoco.MjSpec, path: Path) -> mujoco.MjModel:
    try:
        return spec.compile()
    except Exception as err:
        raise ValueError(f"MJCF file {str(path)!r} does not compile: {err}") from None


def _require_names(model: mujoco.MjModel, path: Path) -> None:
    missing = [
        f"{mujoco.mjtObj(kind).name[6:].lower()} {name!r}"
        for kind, names in _REQUIRED.items()
        for name in names
        if mujoco.mj_name2id(model, kind, name) < 0
    ]
    if missing:
        raise ValueError(f"MJCF file {str(path)!r} lacks what the env needs: {', '.join(missing)}")


def _layout_from_model(model: mujoco.MjModel) -> Layout:
    """The default layout from the scene: obstacle_* boxes, the robot's pose and the goal site."""
    boxes = []
    for g in range(model.ngeom):
        if model.geom(g).name.startswith(OBSTACLE_PREFIX):
            if model.geom_type[g] != mujoco.mjtGeom.mjGEOM_BOX or model.geom_bodyid[g] != 0:
                raise ValueError(f"obstacle geom {model.geom(g).name!r} must be a box directly under worldbody")
            if abs(abs(model.geom_quat[g][0]) - 1.0) > 1e-9:
                raise ValueError(f"obstacle geom {model.geom(g).name!r} must be axis-aligned (no rotation)")
            x, y = model.geom_pos[g, :2]
            hx, hy = model.geom_size[g, :2]
            boxes.append(Box(float(x), float(y), float(hx), float(hy)))
    robot = model.body("robot")
    w, _, _, z = robot.quat
    start = (float(robot.pos[0]), float(robot.pos[1]), 2.0 * math.atan2(z, w))
    goal = model.site("goal").pos
    return Layout(tuple(boxes), start, (float(goal[0]), float(goal[1])), "default")


def _is_descendant(model: mujoco.MjModel, body: int, ancestor: int) -> bool:
    while body > 0:
        if body == ancestor:
            return True
        body = int(model.body_parentid[body])
    return False
