"""K path-planning envs stepped as one: a native Gymnasium `VectorEnv` (`gymnasium.make_vec`).

    envs = gymnasium.make_vec("vcep_mj/PathPlanning-v0", num_envs=8, layout="random")
    obs, info = envs.reset(seed=0)                   # env i is seeded seed + i
    obs, reward, terminated, truncated, info = envs.step(actions)   # actions (8, 1)

Each env of the batch computes exactly what one `PathPlanningEnv` (made by `gymnasium.make` with the
same arguments and reset with the same seed) computes: the same observations, rewards and ends, bit
for bit (tests/test_vector_env.py). What differs is where the work is done: the per-step Python work
(action checks, wheel commands, ray and pose reads, goal geometry, collisions, rewards, time limits,
infos) runs once for the batch in NumPy over K; the physics runs as one `mj_step(model, data,
nstep=frame_skip)` C call per env, back to back (see `step` for why not `mujoco.rollout`). Resets,
respawns and rendering (rare) go through each env's own `PathPlanningEnv` code.

| argument          | default       | meaning                                                        |
|-------------------|---------------|----------------------------------------------------------------|
| `num_envs`        | 1             | K, the number of envs                                          |
| `max_episode_steps` | 500 (the registration's) | time limit (truncation), >= 1; or a list of K  |
| `autoreset_mode`  | `NEXT_STEP`   | `gymnasium.vector.AutoresetMode` (or its value): `NEXT_STEP`    |
|                   |               | resets a finished env on the next `step`; `SAME_STEP` at once,  |
|                   |               | with `info["final_obs"]` / `info["final_info"]`; `DISABLED`: the |
|                   |               | caller resets with `reset(options={"reset_mask": mask})`        |
| `layout`          | `"default"`   | one layout for every env, or a list of K (one per env)          |
| any other         |               | a `PathPlanningEnv` argument, the same for every env            |

Spaces: `single_observation_space` / `single_action_space` are the env's; `observation_space` is
`Box(float32, (K, obs_dim))`, `action_space` `Box(-1, 1, (K, 1))`. Rewards are float64 `(K,)`, ends
bool `(K,)`. `info` holds the env's keys batched the Gymnasium way (`info[key]` an array over envs,
`info["_" + key]` which envs set it): `collided`, `collisions`, `ranges_m` `(K, n_rays)`,
`goal_distance_m`, `position` `(K, 2)`, `yaw`, `layout`, `is_success`, and `reward_terms` (a dict
of arrays; `info["_reward_terms"]` is False for envs that were reset in this call). Returned arrays
are fresh every call. `step_envs(index, actions)` steps only some envs (the training loop's call).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from vcep_mj import MAX_EPISODE_STEPS
from vcep_mj._mj import mujoco, step_sensing_last
from vcep_mj.env import PathPlanningEnv
from vcep_mj.layouts import descent_bearing, interpolate
from vcep_mj.scene import Scene

__all__ = ["PathPlanningVectorEnv"]


class PathPlanningVectorEnv(VectorEnv):
    """`num_envs` `PathPlanningEnv`s stepped together; see the module docstring."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10, "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(
        self,
        num_envs: int = 1,
        max_episode_steps: int = MAX_EPISODE_STEPS,
        autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
        layout: Any = "default",
        **env_kwargs: Any,
    ) -> None:
        if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
            raise ValueError(f"num_envs must be an integer >= 1, got {num_envs!r}")
        limits = list(max_episode_steps) if isinstance(max_episode_steps, (list, tuple)) else [max_episode_steps]
        for limit in limits:
            if isinstance(limit, bool) or not isinstance(limit, (int, np.integer)) or limit < 1:
                raise ValueError(
                    f"max_episode_steps must be an integer >= 1 or a list of them, got {max_episode_steps!r}"
                )
        try:
            self.autoreset_mode = AutoresetMode(autoreset_mode)
        except ValueError:
            allowed = [m.value for m in AutoresetMode]
            raise ValueError(f"autoreset_mode must be one of {allowed}, got {autoreset_mode!r}") from None
        k = int(num_envs)
        layouts = list(layout) if isinstance(layout, (list, tuple)) else [layout] * k
        if len(layouts) != k:
            raise ValueError(f"layout must be one layout or a list of num_envs={k} layouts, got {len(layouts)}")
        if len(limits) not in (1, k):
            raise ValueError(f"max_episode_steps must be one limit or a list of num_envs={k}, got {len(limits)}")
        self.num_envs = k
        self.max_episode_steps = int(limits[0]) if len(limits) == 1 else [int(v) for v in limits]
        self._limit = np.array(limits * (k if len(limits) == 1 else 1), dtype=np.int64)
        self.envs = [PathPlanningEnv(layout=lay, **env_kwargs) for lay in layouts]
        first = self.envs[0]
        self.render_mode = first.render_mode
        self.metadata = {
            **self.metadata,
            "render_fps": first.metadata["render_fps"],
            "autoreset_mode": self.autoreset_mode,
        }
        self.single_observation_space = first.observation_space
        self.single_action_space = first.action_space
        self.observation_space = batch_space(self.single_observation_space, k)
        self.action_space = batch_space(self.single_action_space, k)
        # Constants of the batch (the same for every env: one robot model, one set of arguments).
        self._n_rays = first.n_rays
        self._frame = first.frame_size  # one frame of a `history` stack
        self._elapsed = np.zeros(k, dtype=np.int64)
        self._prev_potential = np.zeros(k)
        self._geodesic = first.progress_metric == "geodesic"
        self._guided = first.path_guidance
        self._fields = np.zeros((k, 0, 0))  # each env's GeodesicField values (geodesic progress, guidance)
        self._collisions = np.zeros(k, dtype=np.int64)
        self._goal = np.zeros((k, 2))
        self._autoreset = np.zeros(k, dtype=bool)
        self._views: list[_Views] = [None] * k  # type: ignore[list-item]
        self._reset_done = False

    # ------------------------------------------------------------------------------ Gymnasium API
    def reset(self, *, seed: int | list[int | None] | None = None, options: dict[str, Any] | None = None):
        """Reset every env, or those of `options["reset_mask"]` (a bool array `(K,)`). `seed`: None,
        an int (env i gets seed + i) or a list of K (None: unseeded). Other options (`layout`,
        `start`, `goal`) go to each env reset, as `PathPlanningEnv.reset` takes them."""
        k = self.num_envs
        if seed is None:
            seeds: list[int | None] = [None] * k
        elif isinstance(seed, (int, np.integer)) and not isinstance(seed, bool):
            seeds = [int(seed) + i for i in range(k)]
        elif isinstance(seed, (list, tuple)) and len(seed) == k:
            seeds = list(seed)
        else:
            raise ValueError(f"seed must be None, an int or a list of num_envs={k} seeds, got {seed!r}")
        options = dict(options or {})
        mask = options.pop("reset_mask", None)
        if mask is None:
            mask = np.ones(k, dtype=bool)
        elif not (isinstance(mask, np.ndarray) and mask.dtype == np.bool_ and mask.shape == (k,) and mask.any()):
            raise ValueError(f"options['reset_mask'] must be a bool array of shape ({k},) with a True, got {mask!r}")
        elif not self._reset_done and not mask.all():
            raise ValueError("the first reset must reset every env (no reset_mask, or an all-True one)")
        infos: dict[str, Any] = {}
        obs = np.zeros(self.observation_space.shape, dtype=np.float32)
        for i in np.flatnonzero(mask):
            o, info = self._reset_one(int(i), seeds[i], options)
            obs[i] = o
            infos = self._add_info(infos, info, int(i))
        if self._reset_done:
            keep = ~mask
            obs[keep] = self._obs[keep]
        self._obs = obs
        self._autoreset[mask] = False
        self._reset_done = True
        return obs.copy(), infos

    def step(self, actions: Any):
        """Step every env (NEXT_STEP: an env that ended on the last step is reset instead, with
        reward 0 and no end). The physics is one `mj_step` call per env: `mujoco.rollout` steps
        several models in one call, but it hands back neither the contacts (collisions) nor each
        env's `MjData` in the state a single env leaves it (warm start, derived quantities), so the
        batch could not compute what a single env computes; its threads do not help on a machine
        whose cores already run one study worker each."""
        if not self._reset_done:
            raise gym.error.ResetNeeded("call reset() before step()")
        command = self._check_actions(actions)
        k = self.num_envs
        resetting = self._autoreset.copy() if self.autoreset_mode == AutoresetMode.NEXT_STEP else np.zeros(k, bool)
        if self.autoreset_mode == AutoresetMode.DISABLED and self._autoreset.any():
            raise ValueError(
                f"envs {np.flatnonzero(self._autoreset).tolist()} have ended: with autoreset_mode DISABLED, "
                "reset them with reset(options={'reset_mask': mask}) before the next step"
            )
        stepping = np.flatnonzero(~resetting)
        obs = np.zeros(self.observation_space.shape, dtype=np.float32)
        reward = np.zeros(k)
        terminated = np.zeros(k, dtype=bool)
        truncated = np.zeros(k, dtype=bool)
        infos: dict[str, Any] = {}
        if stepping.size:
            self._step_batch(stepping, command[stepping], obs, reward, terminated, truncated, infos)
        else:  # every env was reset: the terms are there, set for none of them
            none = np.zeros(0, dtype=np.int64)
            infos.update(self._reward_terms(none, {t: np.zeros(0) for t in ("progress", "goal", "collision", "step")}))
        for i in np.flatnonzero(resetting):
            obs[i], info = self._reset_one(int(i), None, {})
            infos = self._add_info(infos, info, int(i))
        done = terminated | truncated
        if self.autoreset_mode == AutoresetMode.SAME_STEP and done.any():
            step_infos = {key: value for key, value in infos.items() if not key.startswith("_")}
            for i in np.flatnonzero(done):
                final_info = {key: value[i] for key, value in step_infos.items() if key != "reward_terms"}
                final_info["reward_terms"] = {t: v[i] for t, v in infos["reward_terms"].items() if t[0] != "_"}
                infos = self._add_info(infos, {"final_obs": obs[i].copy(), "final_info": final_info}, int(i))
                obs[i], reset_info = self._reset_one(int(i), None, {})
                for key, value in reset_info.items():  # the reset's info replaces the step's
                    infos[key][i] = value
            done[:] = False
        self._autoreset = done
        self._obs = obs
        return obs.copy(), reward, terminated, truncated, infos

    def step_envs(self, index: np.ndarray, actions: np.ndarray):
        """Step only the envs `index` (ascending, none of them ended since its reset) with `actions`
        `(len(index), 1)`: the training loop's call, where agents past their budget stop stepping.
        Returns obs, reward, terminated, truncated for those envs (rows in `index` order) and the
        batched info over all K (set for `index`). No autoreset: reset ended envs with a reset_mask."""
        if not self._reset_done:
            raise gym.error.ResetNeeded("call reset() before step_envs()")
        index = np.asarray(index, dtype=np.int64)
        if self._autoreset[index].any():
            raise ValueError(f"envs {index[self._autoreset[index]].tolist()} have ended: reset them first")
        k = self.num_envs
        full = np.zeros(k)
        full[index] = self._check_actions(actions, len(index))
        obs = np.zeros(self.observation_space.shape, dtype=np.float32)
        reward, terminated, truncated = np.zeros(k), np.zeros(k, dtype=bool), np.zeros(k, dtype=bool)
        infos: dict[str, Any] = {}
        self._step_batch(index, full[index], obs, reward, terminated, truncated, infos)
        self._autoreset[index] = terminated[index] | truncated[index]
        self._obs[index] = obs[index]
        return obs[index], reward[index], terminated[index], truncated[index], infos

    def render(self) -> tuple[np.ndarray | None, ...] | None:
        """A frame per env (`render_mode="rgb_array"`), as `PathPlanningEnv.render` draws it."""
        if self.render_mode is None:
            gym.logger.warn("render() called with render_mode=None; pass render_mode='rgb_array'")
            return None
        for env in self.envs:
            assert env.scene is not None
            mujoco.mj_forward(env.scene.model, env.scene.data)  # derived quantities of the current state
        return tuple(env.render() for env in self.envs)

    def close_extras(self, **kwargs: Any) -> None:
        for env in self.envs:
            env.close()

    # ------------------------------------------------------------------------------- internals
    def _reset_one(self, i: int, seed: int | None, options: dict[str, Any]) -> tuple[np.ndarray, dict]:
        env = self.envs[i]
        obs, info = env.reset(seed=seed, options=options or None)
        assert env.scene is not None
        self._views[i] = _Views.of(env.scene)  # a reset may have built a new model (another layout)
        info["position"] = np.array(info["position"])  # batched as (K, 2), as step does
        self._elapsed[i] = 0
        self._prev_potential[i] = env._prev_potential
        if self._geodesic or self._guided:
            assert env._field is not None
            if self._fields.shape[1:] != env._field.values.shape:
                self._fields = np.zeros((self.num_envs, *env._field.values.shape))
            self._fields[i] = env._field.values
        self._collisions[i] = 0
        self._goal[i] = env.layout.goal
        return obs, info

    def _check_actions(self, actions: Any, k: int | None = None) -> np.ndarray:
        """The commands `(k,)` (default K) as float64 in [-1, 1]; an array `(k, 1)` or `(k,)` of real numbers."""
        a = np.asarray(actions)
        k = self.num_envs if k is None else k
        if a.dtype.kind not in "iuf":
            raise ValueError(f"actions must be real numbers (turn-rate commands in [-1, 1]), got dtype {a.dtype}")
        if a.shape not in ((k, 1), (k,)):
            raise ValueError(f"actions must have shape ({k}, 1) or ({k},) for {k} envs, got shape {a.shape}")
        a = a.reshape(k).astype(np.float64)
        bad = ~np.isfinite(a)
        if bad.any():
            raise ValueError(f"actions must be finite; envs {np.flatnonzero(bad).tolist()} got {a[bad].tolist()}")
        return np.clip(a, -1.0, 1.0)

    def _step_batch(self, idx, command, obs, reward, terminated, truncated, infos) -> None:
        """The single env's `step` for envs `idx`, with NumPy over the batch (the physics per env)."""
        envs = [self.envs[i] for i in idx]
        first = envs[0]
        scene0 = first.scene
        assert scene0 is not None
        omega = command * first.max_yaw_rate
        half = 0.5 * omega * scene0.track
        left = (first.forward_speed - half) / scene0.wheel_radius
        right = (first.forward_speed + half) / scene0.wheel_radius
        act_l, act_r = scene0.actuators
        body, frame_skip = scene0.robot_body, first.frame_skip
        n = len(idx)
        touching = np.zeros(n, dtype=bool)
        views = [self._views[i] for i in idx]
        for j, v in enumerate(views):
            v.ctrl[act_l] = left[j]
            v.ctrl[act_r] = right[j]
            step_sensing_last(v.model, v.data, frame_skip)
            ncon = v.data.ncon
            if ncon:
                # Python over the few contacts (wheels and caster on the floor, mostly): a few us
                # where NumPy's fancy indexing on such small arrays costs several times that.
                robot, solid = v.robot, v.solid
                for a, b in v.data.contact.geom[:ncon].tolist():
                    if (robot[a] and solid[b]) or (robot[b] and solid[a]):
                        touching[j] = True
                        break
        # One gather per quantity over the batch, from views into each env's MjData.
        raw = np.stack([v.sensordata for v in views])[:, scene0.range_adr]
        pos = np.stack([v.xpos for v in views])[:, :2]
        axes = np.stack([v.xmat for v in views])[:, (0, 3, 1, 4)]  # the body's x and y axes (rot[0,0], rot[1,0], ...)
        d_max, d_min = first.d_max, first.d_min
        ranges = np.where(raw < 0, d_max, np.minimum(raw, d_max))
        goal = self._goal[idx]
        distance = _distance(goal, pos)
        reached = distance < first.goal_radius
        collided = ~reached & ((ranges.min(axis=1) < d_min) | touching)
        term = reached.copy()
        self._collisions[idx] += collided
        respawned = np.flatnonzero(collided)
        if first.collision == "terminate":
            term |= collided
        else:
            for j in respawned:  # back to the start pose: its sensors and pose after the jump
                env = envs[j]
                env._place_robot()
                d = env.scene.data
                ranges[j] = env._read_ranges()
                pos[j] = d.xpos[body, :2]
                axes[j] = d.xmat[body, (0, 3, 1, 4)]
                distance[j] = _distance(goal[j : j + 1], pos[j : j + 1])[0]
        if self._geodesic:
            assert first._field is not None
            field = first._field
            potential = interpolate(self._fields[idx], field.origin_m, field.res_m, pos[:, None, :])[:, 0]
        else:
            potential = distance
        w = first.weights
        progress = w.progress * (self._prev_potential[idx] - potential)
        goal_term = np.where(reached, w.goal_bonus, 0.0)
        collision_term = np.where(collided, -w.collision_penalty, 0.0)
        step_term = np.full(n, -w.step_cost)
        # The single env sums its terms as Python floats left to right, starting from 0.
        reward[idx] = progress + goal_term + collision_term + step_term
        self._prev_potential[idx] = potential
        self._elapsed[idx] += 1
        terminated[idx] = term
        truncated[idx] = self._elapsed[idx] >= self._limit[idx]
        # The observation, as PathPlanningEnv._observe computes it.
        dx, dy = goal[:, 0] - pos[:, 0], goal[:, 1] - pos[:, 1]
        fx = axes[:, 0] * dx + axes[:, 1] * dy
        fy = axes[:, 2] * dx + axes[:, 3] * dy
        norm = np.sqrt(fx * fx + fy * fy)
        safe = np.where(norm > 0, norm, 1.0)
        k_rays = self._n_rays
        o = np.empty((n, self._frame), dtype=np.float32)
        o[:, :k_rays] = ranges / d_max
        o[:, k_rays] = np.minimum(distance / first.arena_diagonal_m, 1.0)
        o[:, k_rays + 1] = np.where(norm > 0, fy / safe, 0.0)
        o[:, k_rays + 2] = np.where(norm > 0, fx / safe, 1.0)
        if first.previous_action:
            o[:, k_rays + 3] = command
        if self._guided:
            assert first._field is not None
            field = first._field
            sin_p, cos_p, ok = descent_bearing(self._fields[idx], field.origin_m, field.res_m, pos, axes)
            o[:, -2] = np.where(ok, sin_p, o[:, k_rays + 1])
            o[:, -1] = np.where(ok, cos_p, o[:, k_rays + 2])
        if first.history > 1:  # newest first, as the single env stacks them
            o = np.concatenate([o, self._obs[idx, : -self._frame]], axis=1)
        obs[idx] = o
        infos.update(
            self._batched(
                idx,
                {
                    "collided": (collided, bool),
                    "collisions": (self._collisions[idx], np.int64),
                    "ranges_m": (ranges, np.float64),
                    "goal_distance_m": (distance, np.float64),
                    "position": (pos, np.float64),
                    "yaw": (np.arctan2(axes[:, 1], axes[:, 0]), np.float64),
                    "layout": (np.array([e.layout.name for e in envs], dtype=object), object),
                    "is_success": (reached, bool),
                },
            )
        )
        terms = {"progress": progress, "goal": goal_term, "collision": collision_term, "step": step_term}
        infos.update(self._reward_terms(idx, terms))

    def _reward_terms(self, idx: np.ndarray, terms: dict[str, np.ndarray]) -> dict[str, Any]:
        """`info["reward_terms"]` (a dict of arrays with their masks) and its mask, set for `idx`."""
        batched = self._batched(idx, {name: (value, np.float64) for name, value in terms.items()})
        mask = np.zeros(self.num_envs, dtype=bool)
        mask[idx] = True
        return {"reward_terms": batched, "_reward_terms": mask}

    def _batched(self, idx: np.ndarray, values: dict[str, tuple[np.ndarray, Any]]) -> dict[str, np.ndarray]:
        """Infos the Gymnasium way: for each key an array over all K envs holding `value` at `idx`
        (zeros, or None for objects, elsewhere) and `"_" + key`, which envs are set."""
        k = self.num_envs
        mask = np.zeros(k, dtype=bool)
        mask[idx] = True
        out = {}
        for key, (value, dtype) in values.items():
            full = np.zeros((k, *np.shape(value)[1:]), dtype=dtype)
            if dtype is object:
                full[:] = None
            full[idx] = value
            out[key], out[f"_{key}"] = full, mask.copy()
        return out


@dataclass
class _Views:
    """One env's model and data and NumPy views into its MjData (they track its state: read once)."""

    model: mujoco.MjModel
    data: mujoco.MjData
    ctrl: np.ndarray
    sensordata: np.ndarray
    xpos: np.ndarray  # the robot body's row
    xmat: np.ndarray  # the robot body's row (9)
    robot: list[bool]  # per geom: part of the robot
    solid: list[bool]  # per geom: a wall or obstacle

    @classmethod
    def of(cls, scene: Scene) -> _Views:
        d, b = scene.data, scene.robot_body
        robot, solid = scene.robot_geom.tolist(), scene.solid_geom.tolist()
        return cls(scene.model, d, d.ctrl, d.sensordata, d.xpos[b], d.xmat[b], robot, solid)


def _distance(goal: np.ndarray, pos: np.ndarray) -> np.ndarray:
    dx, dy = goal[:, 0] - pos[:, 0], goal[:, 1] - pos[:, 1]
    return np.sqrt(dx * dx + dy * dy)
