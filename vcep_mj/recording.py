"""Episode recordings: an mp4 (MuJoCo's offscreen renderer, imageio-ffmpeg) and an MCAP file that
Foxglove opens (JSON messages under the Foxglove schema names).

Both are written to a hidden temp file and renamed when the episode ends, so a file with the final
name is always complete; an interrupted recording leaves only a `.partial` file, which `clean_partials`
removes.

MCAP channels (all JSON, timestamps are simulation time from the episode start):

| topic           | schema                   | content                                            |
|-----------------|--------------------------|----------------------------------------------------|
| `/tf`           | `foxglove.FrameTransform`| `world` -> `robot` every step                      |
| `/robot/pose`   | `foxglove.PoseInFrame`   | robot pose in `world`                              |
| `/robot/scan`   | `foxglove.LaserScan`     | the three ranges (m), right to left, in `ray_mount`|
| `/scene`        | `foxglove.SceneUpdate`   | walls and obstacles (cubes) and the goal (cylinder)|
| `/agent`        | `vcep_mj.AgentStep`      | action, reward, reward terms, capacity, collisions |
| `/camera/image` | `foxglove.CompressedImage`| optional JPEG frames                              |
"""

from __future__ import annotations

import base64
import json
import math
import os
import queue
import struct
import threading
from pathlib import Path
from typing import Any

import imageio.v2 as imageio
import imageio.v3 as iio
import numpy as np
from mcap.writer import Writer

from vcep_mj.errors import RecordingError

PARTIAL = ".partial"

_TIME = {"type": "object", "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer"}}}
_VEC3 = {"type": "object", "properties": {k: {"type": "number"} for k in "xyz"}}
_QUAT = {"type": "object", "properties": {k: {"type": "number"} for k in "xyzw"}}
_POSE = {"type": "object", "properties": {"position": _VEC3, "orientation": _QUAT}}
_COLOR = {"type": "object", "properties": {k: {"type": "number"} for k in "rgba"}}
_PRIMITIVES = {
    "type": "array",
    "items": {"type": "object", "properties": {"pose": _POSE, "size": _VEC3, "color": _COLOR}},
}

_STR, _NUM, _INT, _BOOL = ({"type": t} for t in ("string", "number", "integer", "boolean"))
_NUMBERS = {"type": "array", "items": _NUM}


def _obj(**properties: Any) -> dict[str, Any]:
    return {"type": "object", "properties": properties}


def _framed(**properties: Any) -> dict[str, Any]:
    """A stamped message in a frame (most Foxglove schemas)."""
    return _obj(timestamp=_TIME, frame_id=_STR, **properties)


SCHEMAS: dict[str, dict[str, Any]] = {
    "foxglove.FrameTransform": _obj(
        timestamp=_TIME, parent_frame_id=_STR, child_frame_id=_STR, translation=_VEC3, rotation=_QUAT
    ),
    "foxglove.PoseInFrame": _framed(pose=_POSE),
    "foxglove.LaserScan": _framed(pose=_POSE, start_angle=_NUM, end_angle=_NUM, ranges=_NUMBERS, intensities=_NUMBERS),
    "foxglove.SceneUpdate": _obj(
        deletions={"type": "array", "items": {"type": "object"}},
        entities={
            "type": "array",
            "items": _framed(id=_STR, frame_locked=_BOOL, cubes=_PRIMITIVES, cylinders=_PRIMITIVES),
        },
    ),
    "foxglove.CompressedImage": _framed(data={"type": "string", "contentEncoding": "base64"}, format=_STR),
    "vcep_mj.AgentStep": _obj(
        timestamp=_TIME,
        step=_INT,
        action=_NUMBERS,
        reward=_NUM,
        reward_terms={"type": "object"},
        capacity=_INT,
        buffer_size=_INT,
        collided=_BOOL,
        collisions=_INT,
        goal_distance_m=_NUM,
    ),
}

TOPICS = {
    "/tf": "foxglove.FrameTransform",
    "/robot/pose": "foxglove.PoseInFrame",
    "/robot/scan": "foxglove.LaserScan",
    "/scene": "foxglove.SceneUpdate",
    "/agent": "vcep_mj.AgentStep",
    "/camera/image": "foxglove.CompressedImage",
}


def _time(t_ns: int) -> dict[str, int]:
    return {"sec": t_ns // 1_000_000_000, "nsec": t_ns % 1_000_000_000}


def _quat_yaw(yaw: float) -> dict[str, float]:
    return {"x": 0.0, "y": 0.0, "z": math.sin(yaw / 2), "w": math.cos(yaw / 2)}


def _partial(path: Path) -> Path:
    return path.with_name(f".{path.stem}{PARTIAL}{path.suffix}")  # ffmpeg picks the format by suffix


def clean_partials(folder: str | Path) -> list[Path]:
    """Remove recordings left half-written by a killed run; returns what was removed."""
    removed = []
    for p in Path(folder).rglob(f".*{PARTIAL}.*"):
        p.unlink(missing_ok=True)
        removed.append(p)
    return removed


class _BackgroundWriter:
    """An imageio writer fed by a thread. The ffmpeg pipe takes a frame (0.9 MB at 640x480) only as
    fast as the encoder reads it; written from the training thread, each frame would wait for it.
    Frames are queued (at most `max_frames`, so memory stays bounded) and written in order; an
    error in the thread is raised once: by the next `append_data`, or else by `close`."""

    def __init__(self, writer: Any, max_frames: int = 32) -> None:
        self._writer = writer
        self._queue: queue.Queue = queue.Queue(maxsize=max_frames)
        self._error: BaseException | None = None
        self._raised = False
        self._thread = threading.Thread(target=self._run, name="mp4-writer", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while (frame := self._queue.get()) is not None:
            if self._error is None:
                try:
                    self._writer.append_data(frame)
                except BaseException as err:  # handed to the recording thread
                    self._error = err

    def append_data(self, frame: np.ndarray) -> None:
        if self._error is not None:
            self._raised = True
            raise self._error
        self._queue.put(frame)  # the renderer returns a new array per frame: no copy needed

    def close(self) -> None:
        """Write what is queued and close the writer (idempotent); raise the thread's error if
        `append_data` has not raised it yet."""
        if not self._thread.is_alive():
            return
        self._queue.put(None)
        self._thread.join()
        try:
            self._writer.close()
        except Exception:
            if self._error is None:
                raise  # after a failed frame the encoder's own complaint adds nothing
        if self._error is not None and not self._raised:
            self._raised = True
            raise self._error


class EpisodeRecorder:
    """Records one episode to `<stem>.mp4` and/or `<stem>.mcap`; use as the env step hook.

    `recorder(env, action, reward, info)` is called once after reset (action None) and after every
    step; `close()` (or leaving the `with` block) finishes both files and renames them into place.
    `capacity` and `buffer_size` go to the `/agent` channel.
    """

    def __init__(
        self,
        stem: str | Path,
        video: bool = True,
        mcap: bool = True,
        mcap_images: bool = False,
        capacity: int = 0,
        buffer_size: int = 0,
    ) -> None:
        self.stem = Path(stem)
        self.video_path = self.stem.with_suffix(".mp4") if video else None
        self.mcap_path = self.stem.with_suffix(".mcap") if mcap else None
        self.mcap_images = mcap_images
        self.capacity, self.buffer_size = int(capacity), int(buffer_size)
        self._video = None
        self._mcap_file = None
        self._mcap: Writer | None = None
        self._channels: dict[str, int] = {}
        self._step = 0
        self._dt_ns = 0
        self.frames = 0
        self.messages: dict[str, int] = {}

    # -- context manager
    def __enter__(self) -> EpisodeRecorder:
        return self

    def __exit__(self, exc_type: object, *exc: object) -> None:
        self.close(keep=exc_type is None)

    def __call__(self, env: Any, action: np.ndarray | None, reward: float, info: dict) -> None:
        base = env.unwrapped
        if action is None:
            self._open(base)
        t_ns = self._step * self._dt_ns
        frame = None
        if self.video_path is not None or self.mcap_images:
            frame = base.render()
        if self._video is not None and frame is not None:
            self._video.append_data(frame)
            self.frames += 1
        if self._mcap is not None:
            self._log_step(base, action, reward, info, t_ns, frame)
        self._step += 1

    # -- internals
    def _open(self, base: Any) -> None:
        self._dt_ns = int(round(base.control_dt * 1e9))
        if self.video_path is not None:
            self._video = _BackgroundWriter(
                imageio.get_writer(
                    _partial(self.video_path),
                    format="FFMPEG",
                    fps=base.metadata["render_fps"],
                    codec="libx264",
                    pixelformat="yuv420p",
                    macro_block_size=16,
                    quality=7,
                    ffmpeg_params=["-preset", "ultrafast"],
                )
            )
        if self.mcap_path is not None:
            self._mcap_file = open(_partial(self.mcap_path), "wb")  # noqa: SIM115 (closed in close())
            self._mcap = Writer(self._mcap_file)
            self._mcap.start(profile="", library="vcep-mj")
            for topic, schema_name in TOPICS.items():
                if topic == "/camera/image" and not self.mcap_images:
                    continue
                sid = self._mcap.register_schema(
                    name=schema_name, encoding="jsonschema", data=json.dumps(SCHEMAS[schema_name]).encode()
                )
                self._channels[topic] = self._mcap.register_channel(topic=topic, message_encoding="json", schema_id=sid)
            self._write("/scene", 0, scene_update(base))

    def _write(self, topic: str, t_ns: int, msg: dict) -> None:
        assert self._mcap is not None
        data = json.dumps(msg, allow_nan=False).encode()
        self._mcap.add_message(self._channels[topic], log_time=t_ns, publish_time=t_ns, data=data, sequence=self._step)
        self.messages[topic] = self.messages.get(topic, 0) + 1

    def _log_step(self, base: Any, action, reward: float, info: dict, t_ns: int, frame) -> None:
        x, y = info["position"]
        yaw = float(info["yaw"])
        stamp = _time(t_ns)
        pose = {"position": {"x": x, "y": y, "z": 0.0}, "orientation": _quat_yaw(yaw)}
        self._write(
            "/tf",
            t_ns,
            {
                "timestamp": stamp,
                "parent_frame_id": "world",
                "child_frame_id": "robot",
                "translation": pose["position"],
                "rotation": pose["orientation"],
            },
        )
        self._write("/robot/pose", t_ns, {"timestamp": stamp, "frame_id": "world", "pose": pose})
        angle = math.radians(base.ray_angle_deg)
        ranges = [float(v) for v in info["ranges_m"]]  # left, front, right
        mount = base.model.site("ray_front").pos
        self._write(
            "/robot/scan",
            t_ns,
            {
                "timestamp": stamp,
                "frame_id": "robot",
                "pose": {
                    "position": {"x": float(mount[0]), "y": float(mount[1]), "z": float(mount[2])},
                    "orientation": _quat_yaw(0.0),
                },
                "start_angle": -angle,
                "end_angle": angle,
                "ranges": ranges[::-1],  # LaserScan runs from start_angle (right) to end_angle (left)
                "intensities": [],
            },
        )
        terms = {k: float(v) for k, v in info.get("reward_terms", {}).items()}
        self._write(
            "/agent",
            t_ns,
            {
                "timestamp": stamp,
                "step": self._step,
                "action": [] if action is None else [float(a) for a in np.asarray(action).reshape(-1)],
                "reward": float(reward),
                "reward_terms": terms,
                "capacity": self.capacity,
                "buffer_size": self.buffer_size,
                "collided": bool(info["collided"]),
                "collisions": int(info["collisions"]),
                "goal_distance_m": float(info["goal_distance_m"]),
            },
        )
        if self.mcap_images and frame is not None:
            jpeg = iio.imwrite("<bytes>", frame, extension=".jpg")
            self._write(
                "/camera/image",
                t_ns,
                {"timestamp": stamp, "frame_id": "camera", "format": "jpeg", "data": base64.b64encode(jpeg).decode()},
            )

    def close(self, keep: bool = True) -> None:
        """Finish the files and move them to their final names (idempotent). With `keep=False` (the
        episode did not finish: leaving the `with` block by an exception), or where finishing a file
        fails (a full disk), its half-written file is deleted instead and the error raised: a file
        under a final name is always complete and playable."""
        error: BaseException | None = None
        if self._video is not None:
            video, self._video = self._video, None
            error = _finish(video.close, _partial(self.video_path), self.video_path, keep)  # type: ignore[arg-type]
        if self._mcap is not None:
            writer, file, self._mcap, self._mcap_file = self._mcap, self._mcap_file, None, None
            assert file is not None

            def finish_mcap() -> None:
                try:
                    writer.finish()
                    file.flush()
                    os.fsync(file.fileno())
                finally:
                    file.close()

            error = _finish(finish_mcap, _partial(self.mcap_path), self.mcap_path, keep) or error  # type: ignore[arg-type]
        if error is not None:
            raise error


def _finish(close: Any, partial: Path, final: Path, keep: bool) -> BaseException | None:
    """Close one recording; rename it into place if `keep` and closing worked (and an mp4 is whole),
    else delete it."""
    try:
        close()
        if keep and final.suffix == ".mp4" and not mp4_complete(partial):
            raise RecordingError(
                f"the video encoder could not finish {final.name} (a full disk or a file-size limit?); "
                "its partial file was deleted"
            )
    except Exception as err:
        partial.unlink(missing_ok=True)
        return None if not keep else err
    if keep:
        os.replace(partial, final)
    else:
        partial.unlink(missing_ok=True)
    return None


def mp4_complete(path: str | Path) -> bool:
    """Whether an MP4 file is whole: its top-level boxes tile the file and include `moov` (the index
    ffmpeg writes last; without it no player opens the file) and `mdat`."""
    path = Path(path)
    try:
        size = path.stat().st_size
        types, pos = set(), 0
        with open(path, "rb") as f:
            while pos < size:
                f.seek(pos)
                header = f.read(8)
                if len(header) < 8:
                    return False
                n, kind = struct.unpack(">I4s", header)
                if n == 1:
                    n = struct.unpack(">Q", f.read(8))[0]
                elif n == 0:
                    n = size - pos
                if n < 8:
                    return False
                types.add(kind)
                pos += n
        return pos == size and {b"moov", b"mdat"} <= types
    except (OSError, struct.error):
        return False


def scene_update(base: Any) -> dict:
    """Walls, obstacles and goal of the env's current layout as one `foxglove.SceneUpdate`."""
    m = base.model
    cubes = []
    for g in range(m.ngeom):
        name = m.geom(g).name
        if m.geom_bodyid[g] == 0 and (name.startswith("obstacle_") or name.startswith("wall_")):
            size = m.geom_size[g]
            pos = m.geom_pos[g]
            shade = 0.05 if name.startswith("obstacle_") else 0.45
            cubes.append(
                {
                    "pose": {
                        "position": {"x": float(pos[0]), "y": float(pos[1]), "z": float(pos[2])},
                        "orientation": _quat_yaw(0.0),
                    },
                    "size": {"x": 2 * float(size[0]), "y": 2 * float(size[1]), "z": 2 * float(size[2])},
                    "color": {"r": shade, "g": shade, "b": shade, "a": 1.0},
                }
            )
    gx, gy = base.layout.goal
    goal = {
        "pose": {"position": {"x": gx, "y": gy, "z": 0.01}, "orientation": _quat_yaw(0.0)},
        "size": {"x": 2 * base.goal_radius, "y": 2 * base.goal_radius, "z": 0.02},
        "color": {"r": 0.9, "g": 0.1, "b": 0.1, "a": 0.8},
    }
    entity = {"timestamp": _time(0), "frame_id": "world", "frame_locked": False}
    return {
        "deletions": [],
        "entities": [
            {**entity, "id": "obstacles", "cubes": cubes, "cylinders": []},
            {**entity, "id": "goal", "cubes": [], "cylinders": [goal]},
        ],
    }


def gl_available(width: int = 64, height: int = 64) -> tuple[bool, str]:
    """Can MuJoCo render offscreen here? Returns (ok, reason)."""
    try:
        from vcep_mj._mj import mujoco

        model = mujoco.MjModel.from_xml_string("<mujoco><worldbody><geom size='1'/></worldbody></mujoco>")
        with mujoco.Renderer(model, height, width) as renderer:
            renderer.update_scene(mujoco.MjData(model))
            renderer.render()
        return True, ""
    except Exception as err:  # no EGL/OSMesa/GLFW: any of several errors
        return False, f"{type(err).__name__}: {err} (MUJOCO_GL={os.environ.get('MUJOCO_GL', '')!r})"
