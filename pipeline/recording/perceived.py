"""Logging one perceived frame: camera, images, the cloud cropped to the workspace, the obstacles."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from pipeline.recording.colors import segment_colors
from pipeline.recording.paths import CLOUD, DEPTH, OBSTACLES, RGB, WORKSPACE_HIGH, WORKSPACE_LOW
from pipeline.recording.writer import Recording

MAX_LOGGED_POINTS = 100_000  # per frame (the cloud is decimated beyond this)


def log_perception(
    rec: Recording,
    frame: Any,
    result: Any,
    T: ArrayLike | None = None,
    obstacles: Sequence[Any] | None = None,
) -> None:
    """One perceived frame: camera pose and intrinsics, colour, depth, the cloud coloured by object
    (0 table, -1 other) and cropped to the workspace, and the obstacle meshes at ``OBSTACLES/<id>`` (coloured by object).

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
    # keep the workspace (a camera sees the room out to 9 m)
    keep = np.all((points >= WORKSPACE_LOW) & (points <= WORKSPACE_HIGH), axis=1)
    points, labels = points[keep], labels[keep]
    if len(points) > MAX_LOGGED_POINTS:
        step = -(-len(points) // MAX_LOGGED_POINTS)
        points, labels = points[::step], labels[::step]
    rec.log_points(CLOUD, points, class_ids=labels)
    shown = result.obstacles if obstacles is None else obstacles
    colors = segment_colors(np.asarray([o.object_id or 0 for o in result.obstacles]))
    rec.log_superellipsoids(OBSTACLES, [o.shape for o in shown], labels=[o.id for o in shown], colors=colors)


__all__ = ["MAX_LOGGED_POINTS", "log_perception"]
