"""Rerun recordings: the one place that knows entity paths, and the reader behind ``ppc inspect``.

Every process of a run logs into one recording (same application id and recording id) through a
:class:`Recording`. All 3-D entities live under ``world``, which is the robot base frame (metres,
z up). Two timelines: ``frame`` (sequence: index of the RGB-D frame the data belongs to) and
``time`` (duration, seconds since the start of the run). Entity paths are listed in
``docs/recording.md`` and defined here only (:data:`ENTITIES`).

``--rerun`` specs (:func:`open_recording`):
    ``save:PATH.rrd`` (or a bare ``PATH.rrd``)  write a file
    ``spawn``                                   start a viewer and stream to it
    ``connect:URL``                             stream to a running viewer (``rerun+http://...``)
    ``off`` / ``None``                          log nothing (every method returns at once)

Rerun's viewer sends usage analytics unless ``rerun analytics disable`` was run once on the machine
(the Makefile does); writing files, as the tests do, starts no viewer.
"""

from __future__ import annotations

import colorsys
import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from motion.superellipsoid import Superellipsoid
from pipeline.errors import RecordingError
from pipeline.recording.paths import (
    CAMERA,
    CLOUD,
    DEPTH,
    FRAME_TIMELINE,
    OBSTACLES,
    RGB,
    ROBOT,
    STATUS,
    SUMMARY,
    TIME_TIMELINE,
    WORLD,
    child,
)


def segment_colors(ids: ArrayLike) -> NDArray[np.uint8]:
    """A fixed colour (RGB uint8) per integer id: grey for negative ids, golden-ratio hues otherwise,
    so the same segment keeps its colour across frames and processes."""
    ids = np.asarray(ids, dtype=np.int64)
    hues = (ids * 0.618033988749895) % 1.0
    table = {h: colorsys.hsv_to_rgb(h, 0.65, 0.95) for h in np.unique(hues)}
    rgb = np.array([table[h] for h in hues.ravel()], dtype=float).reshape(ids.shape + (3,))
    out = np.round(rgb * 255).astype(np.uint8)
    out[ids < 0] = 128
    return out


def parse_spec(spec: str | None) -> tuple[str, str | None]:
    """``--rerun`` spec -> (kind, argument): ("save", path) | ("spawn", None) | ("connect", url|None) | ("off", None)."""
    if spec is None:
        return "off", None
    text = str(spec).strip()
    if text in ("", "off", "none"):
        return "off", None
    if text == "spawn":
        return "spawn", None
    if text.startswith("save:"):
        path = text[len("save:") :]
        if not path:
            raise RecordingError(f"--rerun {spec!r}: save needs a path, e.g. save:run.rrd")
        return "save", path
    if text == "connect" or text.startswith("connect:"):
        url = text[len("connect:") :] if text.startswith("connect:") else ""
        return "connect", url or None
    if text.endswith(".rrd"):
        return "save", text
    raise RecordingError(f"--rerun {spec!r}: expected save:PATH.rrd, PATH.rrd, spawn, connect:URL or off")


def open_recording(spec: str | None, app_id: str = "ppc", *, recording_id: str | None = None) -> Recording:
    """Open a recording from a ``--rerun`` spec (see the module docstring).

    Processes of one run pass the same ``recording_id`` so that a viewer merges their streams."""
    kind, arg = parse_spec(spec)
    if kind == "off":
        return Recording(None)
    import rerun as rr  # heavy; only when recording

    rec = rr.RecordingStream(app_id, recording_id=recording_id)
    path = None
    if kind == "save":
        path = Path(arg)  # type: ignore[arg-type]
        if path.parent and not path.parent.exists():
            raise RecordingError(f"--rerun save:{arg}: directory {path.parent} does not exist")
        rec.save(str(path))
    elif kind == "spawn":
        rec.spawn()
    else:
        rec.connect_grpc(arg)
    return Recording(rec, path=path)


@dataclass
class Recording:
    """Logging front end. Positions are metres in the robot base frame (``world``).

    A ``Recording(None)`` logs nothing. Time set by :meth:`set_frame` / :meth:`set_time` applies to the
    calling thread's later log calls (Rerun keeps time per thread)."""

    _rec: Any
    path: Path | None = None
    _shown: dict[str, set[str]] = field(default_factory=dict)  # parent entity -> child labels on screen
    _urdf: Any = None
    _joints: list[Any] = field(default_factory=list)
    _world_logged: bool = False

    @property
    def enabled(self) -> bool:
        return self._rec is not None

    @property
    def recording_id(self) -> str | None:
        return None if self._rec is None else str(self._rec.get_recording_id())

    def _log(self, entity: str, *archetypes: Any, static: bool = False) -> None:
        import rerun as rr

        if not self._world_logged:
            # z up in the base frame; logged once, before anything else
            self._world_logged = True
            self._rec.log(WORLD, rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        self._rec.log(entity, *archetypes, static=static)

    # -- time ------------------------------------------------------------------------------------
    def set_frame(self, i: int) -> None:
        """Index of the RGB-D frame the following data belongs to (timeline ``frame``)."""
        if self._rec is not None:
            self._rec.set_time(FRAME_TIMELINE, sequence=int(i))

    def set_time(self, seconds: float) -> None:
        """Seconds since the start of the run (timeline ``time``)."""
        if self._rec is not None:
            self._rec.set_time(TIME_TIMELINE, duration=float(seconds))

    # -- camera ----------------------------------------------------------------------------------
    def log_camera(
        self,
        fx: float,
        fy: float,
        cx: float,
        cy: float,
        width: int,
        height: int,
        T_base_camera: ArrayLike | None = None,
        entity: str = CAMERA,
    ) -> None:
        """Camera pose (4x4, camera frame to base frame; identity if None) and pinhole intrinsics (pixels).

        The camera frame is x right, y down, z forward (OpenCV)."""
        if self._rec is None:
            return
        import rerun as rr

        T = np.eye(4) if T_base_camera is None else np.asarray(T_base_camera, dtype=float)
        self._log(entity, rr.Transform3D(translation=T[:3, 3], mat3x3=T[:3, :3]))
        K = np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
        self._log(
            f"{entity}/image",
            rr.Pinhole(
                image_from_camera=K, resolution=[int(width), int(height)], camera_xyz=rr.ViewCoordinates.RDF
            ),
        )

    def log_image(self, entity: str, rgb: ArrayLike, jpeg_quality: int | None = None) -> None:
        """Colour image (H, W, 3) uint8; ``jpeg_quality`` compresses it in the file."""
        if self._rec is None:
            return
        import rerun as rr

        image = rr.Image(np.asarray(rgb))
        self._log(entity, image.compress(jpeg_quality) if jpeg_quality else image)

    def log_depth(self, entity: str, depth_m: ArrayLike) -> None:
        """Depth image (H, W) in metres (0 = no reading)."""
        if self._rec is None:
            return
        import rerun as rr

        self._log(entity, rr.DepthImage(np.asarray(depth_m, dtype=np.float32), meter=1.0))

    # -- geometry --------------------------------------------------------------------------------
    def log_points(
        self,
        entity: str,
        points: ArrayLike,
        colors: ArrayLike | None = None,
        class_ids: ArrayLike | None = None,
        radii: float | ArrayLike | None = None,
    ) -> None:
        """Points (k, 3); coloured by ``colors`` (k, 3|4) uint8, else by ``class_ids`` (segment ids)."""
        if self._rec is None:
            return
        import rerun as rr

        pts = np.asarray(points, dtype=np.float32).reshape(-1, 3)
        ids = None if class_ids is None else np.asarray(class_ids, dtype=np.int64).reshape(-1)
        if colors is None and ids is not None:
            colors = segment_colors(ids)
        self._log(
            entity,
            rr.Points3D(
                pts,
                colors=colors,
                # Rerun class ids are uint16; negative ids ("no segment") keep their grey colour only
                class_ids=None if ids is None else np.clip(ids, 0, 65535).astype(np.uint16),
                radii=radii,
            ),
        )

    def log_superellipsoids(
        self,
        entity: str,
        shapes: Sequence[Superellipsoid],
        labels: Sequence[str] | None = None,
        colors: ArrayLike | None = None,
        resolution: int = 16,
    ) -> None:
        """The current set of 3-D shapes as meshes at ``entity/<label>`` (labels default to 0, 1, ...).

        Each child also carries the shape's parameters (``center``, ``semi_axes``, ``m``, ``quaternion``
        [w, x, y, z]) so a reader can recover it. Children logged before and absent now are cleared."""
        if self._rec is None:
            return
        import rerun as rr

        labels = [str(i) for i in range(len(shapes))] if labels is None else [str(x) for x in labels]
        if len(labels) != len(shapes):
            raise ValueError(f"log_superellipsoids: {len(shapes)} shapes but {len(labels)} labels")
        if colors is None:
            rgb = segment_colors(np.arange(len(shapes)) + 1)
        else:
            rgb = np.asarray(colors, dtype=np.uint8).reshape(len(shapes), -1)
        for shape, label, color in zip(shapes, labels, rgb):
            vertices, faces = shape.surface_mesh(resolution)
            rgba = np.append(color[:3], 160).astype(np.uint8)  # translucent: the cloud stays visible
            self._log(
                child(entity, label),
                rr.Mesh3D(
                    vertex_positions=vertices.astype(np.float32),
                    triangle_indices=faces.astype(np.uint32),
                    albedo_factor=rgba,
                ),
                rr.AnyValues(
                    center=shape.center.astype(float),
                    semi_axes=shape.semi_axes.astype(float),
                    m=float(shape.exponent),
                    quaternion=shape.quaternion.astype(float),
                ),
            )
        previous = self._shown.get(entity, set())
        for gone in sorted(previous - set(labels)):
            self._log(child(entity, gone), rr.Clear(recursive=True))
        self._shown[entity] = set(labels)

    def log_path(self, entity: str, points: ArrayLike, color: ArrayLike | None = None) -> None:
        """A polyline (k, 3), e.g. the end-effector path so far."""
        if self._rec is None:
            return
        import rerun as rr

        self._log(
            entity, rr.LineStrips3D([np.asarray(points, dtype=np.float32).reshape(-1, 3)], colors=color)
        )

    def log_point(
        self, entity: str, p: ArrayLike, color: ArrayLike | None = None, radius: float = 0.01
    ) -> None:
        """One point (3,), e.g. the end effector or the target."""
        if self._rec is None:
            return
        import rerun as rr

        self._log(
            entity, rr.Points3D(np.asarray(p, dtype=np.float32).reshape(1, 3), colors=color, radii=radius)
        )

    def log_scalar(self, entity: str, value: float) -> None:
        """One sample of a time series (plots/...)."""
        if self._rec is None:
            return
        import rerun as rr

        self._log(entity, rr.Scalars(float(value)))

    # -- robot -----------------------------------------------------------------------------------
    def log_robot_model(self, urdf_path: str | Path, entity: str = ROBOT) -> list[str]:
        """Log the URDF (geometry and fixed transforms, static) under ``entity`` and attach its root
        link to ``world``. Returns the names of its movable joints in URDF order (the order
        :meth:`log_robot` expects)."""
        if self._rec is None:
            return []
        import rerun as rr
        from rerun.urdf import UrdfTree

        urdf_path = Path(urdf_path)
        if not urdf_path.is_file():
            raise RecordingError(f"{urdf_path}: URDF file not found")
        self._urdf = UrdfTree.from_file_path(urdf_path)
        self._joints = [
            j for j in self._urdf.joints() if j.joint_type in ("revolute", "continuous", "prismatic")
        ]
        self._joint_entity = f"{entity}/joints"
        self._rec.log_file_from_path(urdf_path, entity_path_prefix=entity, static=True)
        # URDF frames are named frames; tie the root link to the implicit frame of the world entity
        self._log(
            f"{entity}/mount",
            rr.Transform3D(parent_frame=f"tf#/{WORLD}", child_frame=self._urdf.root_link().name),
            static=True,
        )
        return [j.name for j in self._joints]

    def log_robot(self, joint_positions: ArrayLike) -> None:
        """Joint positions (radians / metres) of the movable joints, in the order returned by
        :meth:`log_robot_model`; one transform per joint at ``ROBOT/joints/<name>``."""
        if self._rec is None:
            return
        if self._urdf is None:
            raise RecordingError("log_robot: call log_robot_model(urdf) first")
        q = np.asarray(joint_positions, dtype=float).reshape(-1)
        if q.size != len(self._joints):
            raise ValueError(f"log_robot: expected {len(self._joints)} joint positions, got {q.size}")
        for joint, value in zip(self._joints, q):
            self._log(
                child(self._joint_entity, joint.name), joint.compute_transform(float(value), clamp=False)
            )

    # -- series (columnar: many samples in one call, for the 1 kHz loop's recorder) ---------------
    def _columns(self, entity: str, times: ArrayLike, frames: ArrayLike | None, columns: Any) -> None:
        import rerun as rr

        t = np.asarray(times, dtype=float).reshape(-1)
        indexes = [rr.TimeColumn(TIME_TIMELINE, duration=t)]
        if frames is not None:
            indexes.append(
                rr.TimeColumn(FRAME_TIMELINE, sequence=np.asarray(frames, dtype=np.int64).reshape(-1))
            )
        if not self._world_logged:
            self._world_logged = True
            self._rec.log(WORLD, rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        self._rec.send_columns(entity, indexes=indexes, columns=columns)

    def log_scalar_series(
        self, entity: str, times: ArrayLike, values: ArrayLike, frames: ArrayLike | None = None
    ) -> None:
        """Samples ``values`` (k,) at ``times`` (k,) s (and optionally ``frames``) of one plot."""
        if self._rec is None or np.size(times) == 0:
            return
        import rerun as rr

        self._columns(
            entity, times, frames, rr.Scalars.columns(scalars=np.asarray(values, dtype=float).reshape(-1))
        )

    def log_point_series(
        self, entity: str, times: ArrayLike, points: ArrayLike, frames: ArrayLike | None = None
    ) -> None:
        """One point per sample: ``points`` (k, 3) at ``times`` (k,) s."""
        if self._rec is None or np.size(times) == 0:
            return
        import rerun as rr

        pts = np.asarray(points, dtype=np.float32).reshape(-1, 3)
        self._columns(
            entity,
            times,
            frames,
            rr.Points3D.columns(positions=pts).partition(np.ones(len(pts), dtype=np.int32)),
        )

    def log_robot_series(
        self, times: ArrayLike, joint_positions: ArrayLike, frames: ArrayLike | None = None
    ) -> None:
        """Joint positions (k, n) at ``times`` (k,) s; see :meth:`log_robot`."""
        if self._rec is None or np.size(times) == 0:
            return
        if self._urdf is None:
            raise RecordingError("log_robot_series: call log_robot_model(urdf) first")
        q = np.asarray(joint_positions, dtype=float).reshape(np.size(times), -1)
        if q.shape[1] != len(self._joints):
            raise ValueError(
                f"log_robot_series: expected {len(self._joints)} joint positions per sample, got {q.shape[1]}"
            )
        for j, joint in enumerate(self._joints):
            self._columns(
                child(self._joint_entity, joint.name),
                times,
                frames,
                joint.compute_transform_columns(q[:, j].tolist(), clamp=False),
            )

    # -- text ------------------------------------------------------------------------------------
    def log_status(self, status: str, detail: str | None = None) -> None:
        """Motion status (``moving``, ``reached``, ``holding``, ``stopped``, ``error`` ...); the text is
        the status word, optionally followed by ``": detail"``."""
        if self._rec is None:
            return
        import rerun as rr

        level = "WARN" if status in ("holding", "stopped", "error", "escaping") else "INFO"
        self._log(STATUS, rr.TextLog(status if not detail else f"{status}: {detail}", level=level))

    def log_summary(self, summary: Mapping[str, Any]) -> None:
        """The run's summary as a JSON text document (static)."""
        if self._rec is None:
            return
        import rerun as rr

        self._log(
            SUMMARY,
            rr.TextDocument(json.dumps(summary, indent=2, default=_jsonable), media_type="text/plain"),
            static=True,
        )

    def close(self) -> None:
        """Flush everything and close the sink (the file is complete when this returns)."""
        if self._rec is None:
            return
        rec, self._rec = self._rec, None
        rec.flush(timeout_sec=30.0)
        rec.disconnect()

    def __enter__(self) -> Recording:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


MAX_LOGGED_POINTS = 100_000  # per frame (the cloud is decimated beyond this)


def log_perception(
    rec: Recording,
    frame: Any,
    result: Any,
    T: ArrayLike | None = None,
    obstacles: Sequence[Any] | None = None,
) -> None:
    """One perceived frame: camera pose and intrinsics, colour, depth, the cloud coloured by object
    (0 table, -1 other), and the obstacle meshes at ``OBSTACLES/<id>`` (coloured by object).

    ``frame`` is a ``perception.frames.RGBDFrame``, ``result`` its ``PerceptionResult``; ``T`` (4x4),
    when given, maps perception's base frame to the robot base frame (a placement of the robot) and
    ``obstacles`` are then the obstacles already expressed in it (anything with ``id``, ``shape``).
    Time: the caller sets it (``set_time``); the frame index goes on the ``frame`` timeline."""
    if not rec.enabled:
        return
    T = None if T is None else np.asarray(T, dtype=float)
    rec.set_frame(int(frame.index))
    intr = frame.intrinsics
    T_base_camera = result.T_base_camera if T is None else T @ result.T_base_camera
    rec.log_camera(intr.fx, intr.fy, intr.cx, intr.cy, intr.width, intr.height, T_base_camera)
    if frame.color is not None:
        rec.log_image(RGB, frame.color)
    rec.log_depth(DEPTH, np.nan_to_num(frame.depth))
    points, labels = result.cloud()
    if T is not None:
        points = (points.astype(np.float64) @ T[:3, :3].T + T[:3, 3]).astype(np.float32)
    if len(points) > MAX_LOGGED_POINTS:
        step = -(-len(points) // MAX_LOGGED_POINTS)
        points, labels = points[::step], labels[::step]
    rec.log_points(CLOUD, points, class_ids=labels)
    shown = result.obstacles if obstacles is None else obstacles
    colors = segment_colors(np.asarray([o.object_id or 0 for o in result.obstacles]))
    rec.log_superellipsoids(OBSTACLES, [o.shape for o in shown], labels=[o.id for o in shown], colors=colors)


def _jsonable(x: Any) -> Any:
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, np.generic):
        return x.item()
    return str(x)


def merge_recordings(parts: Sequence[str | Path], out: str | Path, *, delete_parts: bool = True) -> Path:
    """Merge the files written by the processes of one run (same recording id) into ``out``."""
    from rerun.chunk import LazyChunkStream, RrdReader

    readers = [RrdReader(p) for p in parts if Path(p).is_file()]
    if not readers:
        raise RecordingError(f"merge_recordings: none of {[str(p) for p in parts]} exists")
    store = readers[0].recordings()
    if not store:
        raise RecordingError(f"{parts[0]}: no recording in the file")
    stream = LazyChunkStream.merge(*(r.stream() for r in readers))
    out = Path(out)
    stream.write_rrd(out, application_id=store[0].application_id, recording_id=store[0].recording_id)
    if delete_parts:
        for p in parts:
            if Path(p).resolve() != out.resolve():
                Path(p).unlink(missing_ok=True)
    return out
