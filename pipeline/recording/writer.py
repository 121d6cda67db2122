"""Rerun recordings: the one place that knows entity paths, and the reader behind ``ppc inspect``.

Every process of a run logs into one recording (same application id and recording id) through a
:class:`Recording`. All 3-D entities live under ``world``, which is the robot base frame (metres,
z up). Two timelines: ``frame`` (sequence: index of the RGB-D frame the data belongs to) and
``time`` (duration, seconds since the start of the run). Entity paths are listed in
``docs/recording.md`` and defined here only (:data:`ENTITIES`).

``--rerun`` specs, sinks and merging live in :mod:`.sinks`; the viewer layout in :mod:`.blueprint`.

Rerun's viewer sends usage analytics unless ``rerun analytics disable`` was run once on the machine
(the Makefile does); writing files, as the tests do, starts no viewer.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from motion.superellipsoid import Superellipsoid
from pipeline.errors import RecordingError
from pipeline.recording.colors import OBSTACLE_ALPHA, PATH_RADIUS, TABLE_ID, TABLE_RGBA, segment_colors
from pipeline.recording.paths import (
    CAMERA,
    FRAME_TIMELINE,
    LABELS,
    OBSTACLES,
    ROBOT,
    STATUS,
    SUMMARY,
    TIME_TIMELINE,
    WORLD,
    child,
)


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
        tops = []
        for shape, label, color in zip(shapes, labels, rgb):
            vertices, faces = shape.surface_mesh(resolution)
            # translucent, so the cloud and the path stay visible; the table slab more so, and grey
            rgba = TABLE_RGBA if label == TABLE_ID else np.append(color[:3], OBSTACLE_ALPHA).astype(np.uint8)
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
            tops.append(vertices[np.argmax(vertices[:, -1])] if label != TABLE_ID else None)
        previous = self._shown.get(entity, set())
        for gone in sorted(previous - set(labels)):
            self._log(child(entity, gone), rr.Clear(recursive=True))
        self._shown[entity] = set(labels)
        if entity == OBSTACLES and shapes and shapes[0].dim == 3:
            self._log_labels(
                [t for t in tops if t is not None], [x for x, t in zip(labels, tops) if t is not None]
            )

    def _log_labels(self, points: list[Any], labels: list[str]) -> None:
        """Each object's id once, above its highest piece (pieces ``obj3.1`` belong to ``obj3``);
        the table is not labelled."""
        import rerun as rr

        best: dict[str, Any] = {}
        for p, label in zip(points, labels):
            base = label.split(".", 1)[0]
            if base not in best or p[-1] > best[base][-1]:
                best[base] = p
        pts = np.asarray(list(best.values()), dtype=np.float32).reshape(-1, 3) + np.array(
            [0.0, 0.0, 0.015], np.float32
        )
        self._log(
            LABELS,
            rr.Points3D(pts, labels=list(best), radii=0.003, colors=[60, 60, 60], show_labels=True),
        )

    def name_series(self, entity: str, name: str, color: ArrayLike | None = None) -> None:
        """The legend name (and colour) of a plot's line (static)."""
        if self._rec is None:
            return
        import rerun as rr

        self._log(entity, rr.SeriesLines(names=name, colors=color, widths=1.5), static=True)

    def log_path(self, entity: str, points: ArrayLike, color: ArrayLike | None = None) -> None:
        """A polyline (k, 3), e.g. the end-effector path so far."""
        if self._rec is None:
            return
        import rerun as rr

        self._log(
            entity,
            rr.LineStrips3D(
                [np.asarray(points, dtype=np.float32).reshape(-1, 3)], colors=color, radii=PATH_RADIUS
            ),
        )

    def log_point(
        self,
        entity: str,
        p: ArrayLike,
        color: ArrayLike | None = None,
        radius: float = 0.01,
        *,
        static: bool = False,
    ) -> None:
        """One point (3,), e.g. the end effector, the target or (static) the start."""
        if self._rec is None:
            return
        import rerun as rr

        points = rr.Points3D(np.asarray(p, dtype=np.float32).reshape(1, 3), colors=color, radii=radius)
        self._log(entity, points, static=static)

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

    # (H8: a free TextLog line, e.g. perception's warnings in the motion node's recording)
    def log_text(self, entity: str, text: str, level: str = "INFO") -> None:
        """One TextLog line at ``entity`` (level ``INFO``, ``WARN``, ...)."""
        if self._rec is None:
            return
        import rerun as rr

        self._log(entity, rr.TextLog(text, level=level))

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
        try:
            rec.flush(timeout_sec=30.0)
        except RuntimeError as exc:  # a viewer that went away: Rerun raises a bare RuntimeError
            raise RecordingError(f"recording {self.path or 'stream'}: {exc}") from None
        finally:
            rec.disconnect()

    def __enter__(self) -> Recording:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _jsonable(x: Any) -> Any:
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, np.generic):
        return x.item()
    return str(x)
