"""Every hyperparameter of a training run, in one dataclass (CleanRL's habit).

`scripts/train.py` turns each field into a command-line flag; its docstring becomes the flag's help.
The allowed names (variants, layouts, collision modes) and the capacity laws' defaults are written
once, where they are used (`vcep_mj.buffer`, `vcep_mj.layouts`, `vcep_mj.env`), and read from there.
"""

from __future__ import annotations

import dataclasses
import json
import math
import sys
from dataclasses import dataclass, field
from pathlib import Path

if sys.version_info >= (3, 11):
    from tomllib import loads as _toml_loads
else:  # pragma: no cover
    from tomli import loads as _toml_loads

from vcep_mj.buffer import (
    PAPER_C0,
    PAPER_CAPACITY_GAMMA,
    CapacitySchedule,
    LearningCurveCapacity,
    TwoPhaseCapacity,
    check_variant,
    make_schedule,
)
from vcep_mj.env import MAX_HISTORY, PROGRESS_METRICS, check_collision_mode
from vcep_mj.errors import ConfigError
from vcep_mj.layouts import RandomLayoutSpec, check_path_clearance, resolve_layout_name
from vcep_mj.scene import MAX_RAY_ANGLE_DEG, MAX_RAYS

NOISE_KINDS = ("gaussian", "ou")
_TUPLES = ("hidden_sizes", "eval_layouts", "random_boxes", "random_box_half_m", "random_walls", "random_wall_length_m")
MAX_COUNT = 10**9
"""Largest episode, step and batch count a config takes."""
MAX_CAPACITY = 10**8
"""Largest replay capacity (transitions): about 6 GB of rows at the default observation size."""
MAX_WIDTH = 16384
"""Widest hidden layer (units)."""


def _is_int(value: object) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _integer(cfg: object, name: str, low: int, high: int, prefix: str = "") -> None:
    value = getattr(cfg, name)
    if not _is_int(value) or not low <= value <= high:
        raise ValueError(f"{name} must be {prefix}an integer in [{low}, {high}], got {value!r}")


def _real(cfg: object, name: str, low: float, high: float, open_low: bool = True, open_high: bool = False) -> None:
    value = getattr(cfg, name)
    ok = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
    if ok:
        ok = (value > low if open_low else value >= low) and (value < high if open_high else value <= high)
    if not ok:
        interval = f"{'(' if open_low else '['}{low}, {high}{')' if open_high or high == math.inf else ']'}"
        raise ValueError(f"{name} must be a finite number in {interval}, got {value!r}")


@dataclass
class Config:
    # ---- run
    variant: str = "vcep"
    """Replay-capacity variant: nature (fixed C0), other (two-phase) or vcep (learning curve)."""
    episodes: int = 200
    """Training episodes (the paper: 100, 500, 1000, 1500, 2000)."""
    seed: int = 0
    """Seed of everything: networks, noise, replay sampling, env."""
    # ---- environment
    layout: str = "default"
    """Training layout: default, random, or a name in vcep_mj.layouts.NAMED_LAYOUTS."""
    collision: str = "respawn"
    """respawn (the paper: penalty, back to start, episode goes on) or terminate."""
    max_episode_steps: int = 300
    """Time limit per episode in env steps (0.1 s each)."""
    start_noise_m: float = 0.1
    """Uniform jitter (m) of the start position per axis at each reset (0: the paper's fixed start)."""
    start_noise_yaw_deg: float = 10.0
    """Uniform jitter (degrees) of the start heading at each reset."""
    n_rays: int = 3
    """Rangefinder rays, evenly from +ray_angle_deg (left) to -ray_angle_deg (the paper: 3)."""
    ray_angle_deg: float = 45.0
    """Angle of the outermost rays from the heading, degrees in (0, 90] (the paper: 45)."""
    previous_action: bool = False
    """Append the previous action to the observation (the paper: no)."""
    path_guidance: bool = False
    """Append the bearing of the shortest path around the boxes (the known map's global plan; the
    paper: no): `PathPlanningEnv`'s `path_guidance`."""
    history: int = 1
    """Observations the policy sees at once: the last N env observations, newest first (1: the last only,
    as in the paper; a short memory for walls that are out of sight once passed)."""
    progress_metric: str = "euclidean"
    """What the progress reward measures: euclidean (the straight goal distance, the paper) or geodesic
    (the path length around the boxes, `layouts.GeodesicField`: a detour toward a gap pays)."""
    path_clearance_m: float = 0.0
    """Soft clearance (m) of the known map's path, the bearing of `path_guidance` and the geodesic
    progress: 0 (off, the plain shortest path, which passes 0.1 m from a box corner) or in (0.1, 1];
    within it of a box or an arena wall a metre of path costs up to `1 + path_clearance_cost`, so the
    path keeps away from boxes where there is room (`layouts.GeodesicField`)."""
    path_clearance_cost: float = 1.0
    """Extra cost of a metre of path at the 0.1 m hard margin, falling linearly to 0 at
    `path_clearance_m`, >= 0."""
    random_boxes: tuple[int, ...] = RandomLayoutSpec.boxes
    """Random layouts: number of boxes, (min, max)."""
    random_box_half_m: tuple[float, ...] = RandomLayoutSpec.box_half_m
    """Random layouts: half extent of a box side in metres, (min, max)."""
    random_walls: tuple[int, ...] = RandomLayoutSpec.walls
    """Random layouts: number of wall segments (0.1 m thick), (min, max)."""
    random_wall_length_m: tuple[float, ...] = RandomLayoutSpec.wall_length_m
    """Random layouts: wall length in metres, (min, max)."""
    random_blocked_share: float = RandomLayoutSpec.blocked_share
    """Random layouts: share whose straight start-goal line a box crosses."""
    random_heading: bool = RandomLayoutSpec.random_heading
    """Random layouts: start heading uniform (else facing the goal)."""
    random_turn_room: bool = RandomLayoutSpec.turn_room
    """Random layouts: only starts where a turning circle of the robot fits beside it
    (`layouts.has_turn_room`), the jittered start of each episode too: without it some starts face a
    wall too close to turn away from."""
    random_min_start_goal_m: float = RandomLayoutSpec.min_start_goal_m
    """Random layouts: least straight start-goal distance in metres, in [0, 6] (the arena's diagonal
    inside its 0.3 m margin is 6.2 m)."""
    random_blocked_by_wall_share: float = RandomLayoutSpec.blocked_by_wall_share
    """Random layouts: of those whose line is blocked, the share blocked by a wall segment across it
    (its length from `random_wall_length_m`; the gap is at one end or both) instead of a box."""
    # ---- networks and optimisation
    hidden_sizes: tuple[int, ...] = (64, 64)
    """Hidden layer widths of actor and critic (the paper: two layers)."""
    actor_lr: float = 1e-3
    """Adam learning rate of the actor."""
    critic_lr: float = 1e-3
    """Adam learning rate of the critic."""
    gamma: float = 0.9
    """Discount factor (the paper: 0.9)."""
    tau: float = 0.01
    """Soft target update rate: target <- tau * online + (1 - tau) * target."""
    batch_size: int = 64
    """Minibatch size (phase two of `other` may scale it by other_batch_factor)."""
    learning_starts: int = 500
    """Env steps of uniform-random actions before learning starts."""
    gradient_steps: int = 1
    """Gradient steps per env step once learning has started."""
    max_grad_norm: float | None = None
    """Clip each agent's critic and actor gradient to this L2 norm (a stabiliser; None: off, as in the paper)."""
    target_noise: float = 0.0
    """Target-policy smoothing (a stabiliser): std of the Gaussian noise added to mu'(s') in the critic's
    target (action units; 0: off, as in the paper; TD3 uses 0.2)."""
    target_noise_clip: float = 0.5
    """Clip of the target-policy smoothing noise (action units)."""
    policy_delay: int = 1
    """Step the actor and the targets every N critic updates (a stabiliser; 1: every update, as in the paper)."""
    actor_pre_tanh_penalty: float = 0.0
    """Weight of lambda * mean z^2 in the actor's loss, z its output before the tanh (a stabiliser; 0:
    off, as in the paper). Where tanh(z) rounds to +-1 the Q term's gradient is exactly 0 and the actor
    can never move again (docs/FAILURES.md, session 14: a seed frozen at a full turn); this term's
    gradient does not pass the tanh, so it pulls such an actor back."""
    policy_average_tau: float = 0.0
    """Act deterministically (evaluation, `DDPG.policy`) with a Polyak average of the actor,
    avg <- tau * actor + (1 - tau) * avg after every actor update, instead of the actor itself (a
    stabiliser: a few bad updates move the average little; 0: off, as in the paper). Exploration
    always acts with the actor."""
    autograd: bool = False
    """Compute updates with PyTorch autograd (the reference path: any new layer works at once) instead of
    the hand-written backward pass (the fast path, used when this torch has its private APIs)."""
    # ---- exploration
    noise: str = "gaussian"
    """Exploration noise: gaussian or ou (Ornstein-Uhlenbeck)."""
    noise_std: float = 0.3
    """Initial noise scale (action units, actions lie in [-1, 1])."""
    noise_decay: float = 0.99
    """Noise scale multiplier per episode."""
    noise_min_std: float = 0.05
    """Floor of the decayed noise scale."""
    ou_theta: float = 0.15
    """Mean reversion of the OU process."""
    # ---- replay capacity
    buffer_c0: int = PAPER_C0
    """Initial replay capacity C0 (the paper: 2000)."""
    capacity_gamma: float = PAPER_CAPACITY_GAMMA
    """gamma of the vcep law C_i = C0 (1/k) i^(-lg gamma / lg 2) (the paper: the discount, 0.9)."""
    capacity_k: float = LearningCurveCapacity.k
    """k of the vcep law (the paper: 1)."""
    capacity_ceiling: int | None = LearningCurveCapacity.ceiling
    """Optional upper bound on the vcep capacity."""
    other_switch_episode: int | None = None
    """Episode at which `other` switches to its second phase (default: half the episode budget)."""
    other_capacity_factor: float = TwoPhaseCapacity.capacity_factor
    """Capacity multiplier of `other`'s second phase."""
    other_batch_factor: float = TwoPhaseCapacity.batch_factor
    """Batch-size multiplier of `other`'s second phase."""
    # ---- logging, evaluation, checkpoints (used by scripts/train.py)
    eval_every: int = 50
    """Deterministic evaluation every N training episodes (0: only at the end)."""
    eval_episodes: int = 5
    """Episodes per evaluation."""
    eval_layouts: tuple[str, ...] = ("default",)
    """Layouts of the periodic evaluations."""
    checkpoint_every: int = 25
    """Checkpoint every N episodes (and at the end)."""
    video: bool = True
    """Record the first episode of evaluations: an MCAP every time, an mp4 as video_every says."""
    video_every: int = 100
    """Write the mp4 at evaluations whose episode is a multiple of this, and at the last (0: every
    evaluation). A 640x480 frame costs about 6.5 ms of software rendering (Mesa llvmpipe)."""
    mcap_images: bool = False
    """Also put the rendered camera frames (JPEG) in the MCAP, as foxglove.CompressedImage."""
    video_width: int = 320
    """Frame width of the videos (pixels)."""
    video_height: int = 240
    """Frame height of the videos (pixels)."""
    torch_threads: int = 1
    """torch intra-op threads, set by the learner (`DDPG`) when it is built: 1 is fastest for these small
    networks and lets one process per core share a machine; 0 leaves torch's own setting alone."""
    extra: dict = field(default_factory=dict)
    """Free-form notes stored with the run."""

    def __post_init__(self) -> None:
        self.validate()

    def validate(self) -> None:
        """Raise ConfigError (a ValueError) naming the first bad value and what is allowed."""
        try:
            self._validate()
        except ConfigError:
            raise
        except ValueError as err:
            raise ConfigError(str(err)) from None

    def _validate(self) -> None:
        check_variant(self.variant)
        if not isinstance(self.layout, str) or not isinstance(self.eval_layouts, tuple):
            raise ValueError(
                f"layout must be a name and eval_layouts a list of names, got {self.layout!r}, {self.eval_layouts!r}"
            )
        for layout in (self.layout, *self.eval_layouts):
            resolve_layout_name(layout)
        if not self.eval_layouts:
            raise ValueError("eval_layouts must name at least one layout")
        if self.noise not in NOISE_KINDS:
            raise ValueError(f"noise must be one of {list(NOISE_KINDS)}, got {self.noise!r}")
        check_collision_mode(self.collision)
        for name in ("episodes", "max_episode_steps", "batch_size", "gradient_steps", "eval_episodes"):
            _integer(self, name, 1, MAX_COUNT)
        _integer(self, "buffer_c0", 1, MAX_CAPACITY)
        for name in ("learning_starts", "eval_every", "checkpoint_every", "video_every"):
            _integer(self, name, 0, MAX_COUNT)
        _integer(self, "torch_threads", 0, 1024)
        _integer(self, "seed", 0, 2**63 - 1)
        _integer(self, "policy_delay", 1, 1000)
        _integer(self, "n_rays", 1, MAX_RAYS)
        _real(self, "ray_angle_deg", 0.0, MAX_RAY_ANGLE_DEG)
        _integer(self, "history", 1, MAX_HISTORY)
        if self.progress_metric not in PROGRESS_METRICS:
            raise ValueError(f"progress_metric must be one of {list(PROGRESS_METRICS)}, got {self.progress_metric!r}")
        for name in ("previous_action", "path_guidance"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"{name} must be true or false, got {getattr(self, name)!r}")
        check_path_clearance(self.path_clearance_m, self.path_clearance_cost)
        _real(self, "target_noise", 0.0, math.inf, open_low=False)
        _real(self, "target_noise_clip", 0.0, math.inf)
        _real(self, "policy_average_tau", 0.0, 1.0, open_low=False)
        _real(self, "actor_pre_tanh_penalty", 0.0, math.inf, open_low=False)
        if self.max_grad_norm is not None:
            _real(self, "max_grad_norm", 0.0, math.inf)
        for name in ("capacity_ceiling", "other_switch_episode"):
            if getattr(self, name) is not None:
                _integer(self, name, 1, MAX_COUNT, "None or ")
        _real(self, "gamma", 0.0, 1.0, open_high=True)
        _real(self, "capacity_gamma", 0.0, 1.0, open_high=True)
        _real(self, "tau", 0.0, 1.0)
        _real(self, "noise_decay", 0.0, 1.0)
        for name in ("actor_lr", "critic_lr", "capacity_k"):
            _real(self, name, 0.0, math.inf)
        for name in ("other_capacity_factor", "other_batch_factor"):
            _real(self, name, 1.0, math.inf, open_low=False)
        for name in ("noise_std", "noise_min_std", "ou_theta", "start_noise_m", "start_noise_yaw_deg"):
            _real(self, name, 0.0, math.inf, open_low=False)
        if not self.hidden_sizes or any(not _is_int(h) or not 1 <= h <= MAX_WIDTH for h in self.hidden_sizes):
            raise ValueError(
                f"hidden_sizes must be one or more integers in [1, {MAX_WIDTH}], got {self.hidden_sizes!r}"
            )
        for name in ("video_width", "video_height"):
            _integer(self, name, 16, 4096)
        if self.video_width % 16 or self.video_height % 16:
            raise ValueError(f"video size must be multiples of 16 pixels, got {self.video_width} x {self.video_height}")
        self._check_batch_fits_capacity()
        self.random_spec()

    def random_spec(self) -> RandomLayoutSpec:
        """The random-layout distribution of these settings (`layout="random"`)."""
        for name in ("random_boxes", "random_box_half_m", "random_walls", "random_wall_length_m"):
            if len(getattr(self, name)) != 2:
                raise ValueError(f"{name} must be two numbers (min, max), got {getattr(self, name)!r}")
        fields = {
            "boxes": "random_boxes",
            "box_half_m": "random_box_half_m",
            "walls": "random_walls",
            "wall_length_m": "random_wall_length_m",
            "blocked_share": "random_blocked_share",
            "blocked_by_wall_share": "random_blocked_by_wall_share",
            "min_start_goal_m": "random_min_start_goal_m",
        }
        try:
            return self._random_spec()
        except ValueError as err:
            message = str(err)
            for spec_name, field_name in sorted(fields.items(), key=lambda kv: -len(kv[0])):
                message = message.replace(f"random layout {spec_name} ", f"{field_name} ")
            raise ValueError(message) from None

    def _random_spec(self) -> RandomLayoutSpec:
        return RandomLayoutSpec(
            boxes=(int(self.random_boxes[0]), int(self.random_boxes[1])),
            box_half_m=(float(self.random_box_half_m[0]), float(self.random_box_half_m[1])),
            walls=(int(self.random_walls[0]), int(self.random_walls[1])),
            wall_length_m=(float(self.random_wall_length_m[0]), float(self.random_wall_length_m[1])),
            blocked_share=self.random_blocked_share,
            random_heading=self.random_heading,
            turn_room=self.random_turn_room,
            min_start_goal_m=float(self.random_min_start_goal_m),
            blocked_by_wall_share=float(self.random_blocked_by_wall_share),
        )

    def evaluates_at(self, episode: int) -> bool:
        """Whether training evaluates after `episode`: every `eval_every` episodes and at the last."""
        return episode == self.episodes or bool(self.eval_every and episode % self.eval_every == 0)

    def schedule(self) -> CapacitySchedule:
        """The replay-capacity schedule of these settings (`vcep_mj.buffer.make_schedule`)."""
        return make_schedule(
            self.variant,
            episodes=self.episodes,
            c0=self.buffer_c0,
            gamma=self.capacity_gamma,
            k=self.capacity_k,
            ceiling=self.capacity_ceiling,
            switch_episode=self.other_switch_episode,
            capacity_factor=self.other_capacity_factor,
            batch_factor=self.other_batch_factor,
        )

    def _check_batch_fits_capacity(self) -> None:
        """A batch larger than every capacity the schedule reaches would never be sampled: no learning."""
        schedule = self.schedule()
        # Every schedule's capacity (and batch) is largest at the last episode: check there.
        last = self.episodes
        batch, capacity = schedule.batch_size_at(last, self.batch_size), schedule.capacity_at(last)
        if capacity > MAX_CAPACITY:
            raise ValueError(f"the replay capacity reaches {capacity} at episode {last}; at most {MAX_CAPACITY}")
        if batch > capacity:
            raise ValueError(
                f"batch_size {batch} is larger than the replay capacity {capacity} at episode {last} "
                f"(variant {self.variant}, buffer_c0 {self.buffer_c0}): the buffer never holds a batch"
            )

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        for name in _TUPLES:
            d[name] = list(getattr(self, name))
        return d

    @classmethod
    def from_dict(cls, d: dict) -> Config:
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = set(d) - names
        if unknown:
            raise ConfigError(f"unknown config keys {sorted(unknown)}")
        d = dict(d)
        for name in _TUPLES:
            if name in d:
                if not isinstance(d[name], (list, tuple)):
                    raise ConfigError(f"{name} must be a list, got {d[name]!r}")
                d[name] = tuple(d[name])
        return cls(**d)


PRESETS_DIR = Path(__file__).resolve().parent / "presets"
"""The shipped presets: `paper` (the paper's settings) and `tuned` (the project's best, the default
of scripts/train.py), one TOML file each."""


def preset_names() -> list[str]:
    return sorted(p.stem for p in PRESETS_DIR.glob("*.toml"))


def read_config_file(path: str | Path) -> dict:
    """The fields in a TOML (or JSON) config file: Config field names, values as in config.json.
    ConfigError naming the file for a missing file, bad syntax or an unknown field."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"config file {str(path)!r} does not exist")
    try:
        text = path.read_text()
        values = json.loads(text) if path.suffix == ".json" else _toml_loads(text)
    except ValueError as err:
        raise ConfigError(
            f"config file {str(path)!r} is not valid {path.suffix[1:].upper() or 'TOML'}: {err}"
        ) from None
    if not isinstance(values, dict):
        raise ConfigError(f"config file {str(path)!r} must hold a table of fields")
    unknown = sorted(set(values) - {f.name for f in dataclasses.fields(Config)})
    if unknown:
        raise ConfigError(f"config file {str(path)!r} has unknown fields {unknown}")
    return values


def preset(name: str) -> dict:
    """The fields a preset sets (`preset_names()`), read from its TOML file."""
    if name not in preset_names():
        raise ConfigError(f"unknown preset {name!r}; allowed: {preset_names()}")
    return read_config_file(PRESETS_DIR / f"{name}.toml")


def build_config(preset_name: str | None = None, config_file: str | Path | None = None, **fields) -> Config:
    """`Config()` with a preset's fields, then a config file's, then `fields` (each overriding the last)."""
    values = Config().to_dict()
    if preset_name is not None:
        values.update(preset(preset_name))
    if config_file is not None:
        values.update(read_config_file(config_file))
    values.update(fields)
    return Config.from_dict(values)
