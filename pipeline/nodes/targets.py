"""Targets taken from what perception saw (``ppc run --target-above ID [HEIGHT]``, ``--target-near X Y Z``).

In a real cell the target usually comes from perception ("above that object"), so it is resolved
against the live obstacle set (robot base frame, metres), not given as coordinates in advance:

- above an object: the point ``HEIGHT`` (default 0.15 m) above the highest point of the object's
  superellipsoid, on the vertical through its centre; when the object is split into pieces
  (ids ``obj``, ``obj.1``...), above the highest of its pieces;
- near a point: above the object (not the table) whose surface is nearest to that point, measured
  by the level of the point (level is homogeneous of degree one about the centre, so a smaller
  level means nearer to the surface in the shape's own scale).

A target is refused (:class:`LaunchError` naming the id and what exists) when no such object
exists, and when the point above lies inside any obstacle of the set (an object on top of it): the
motion could never reach it, and the generator would refuse it anyway.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from pipeline.errors import LaunchError

DEFAULT_HEIGHT = 0.15  # m above the object's top
TABLE_ID = "table"
FREE_LEVEL = 1.05  # the target must be this far outside every obstacle (level, 1 = surface)


def _objects(obstacles: Sequence[Any]) -> list[Any]:
    return [o for o in obstacles if o.id != TABLE_ID]


def _top(shape: Any) -> float:
    """Highest z of a superellipsoid, m (from its surface mesh: exact at the mesh vertices)."""
    vertices, _ = shape.surface_mesh(24)
    return float(vertices[:, 2].max())


def above(obstacles: Sequence[Any], object_id: str, height: float = DEFAULT_HEIGHT) -> NDArray[np.float64]:
    """The free point ``height`` m above object ``object_id`` (or its pieces ``object_id.N``)."""
    if not np.isfinite(height) or height <= 0:
        raise LaunchError(f"--target-above {object_id} {height}: HEIGHT must be a positive number of metres")
    pieces = [o for o in _objects(obstacles) if o.id == object_id or o.id.startswith(f"{object_id}.")]
    if not pieces:
        seen = ", ".join(sorted(o.id for o in _objects(obstacles))) or "none"
        raise LaunchError(
            f"--target-above {object_id}: no object {object_id!r} in the obstacle set (objects: {seen})"
        )
    tops = [_top(o.shape) for o in pieces]
    highest = pieces[int(np.argmax(tops))]
    point = np.array([highest.shape.center[0], highest.shape.center[1], max(tops) + height])
    _check_free(obstacles, point, f"--target-above {object_id}")
    return point


def near(
    obstacles: Sequence[Any], point: Sequence[float], height: float = DEFAULT_HEIGHT
) -> tuple[str, NDArray[np.float64]]:
    """(id, target): the free point ``height`` m above the object nearest to ``point``."""
    p = np.asarray(point, dtype=float)
    where = "--target-near " + " ".join(f"{x:g}" for x in p)
    if p.shape != (3,) or not np.all(np.isfinite(p)):
        raise LaunchError(f"{where}: expected three finite coordinates, m")
    objects = _objects(obstacles)
    if not objects:
        raise LaunchError(f"{where}: the obstacle set has no object (only the table)")
    levels = [float(o.shape.level(p[None])[0]) for o in objects]
    nearest = objects[int(np.argmin(levels))]
    base = nearest.id.split(".", 1)[0]  # a piece "obj3.1" belongs to object "obj3"
    return base, above(obstacles, base, height)


def _check_free(obstacles: Sequence[Any], point: NDArray[np.float64], where: str) -> None:
    for o in obstacles:
        level = float(o.shape.level(point[None])[0])
        if level < FREE_LEVEL:
            raise LaunchError(
                f"{where}: the point [{', '.join(f'{x:.3f}' for x in point)}] m is inside or at obstacle "
                f"{o.id!r} (level {level:.3f}); choose another object or height"
            )


__all__ = ["DEFAULT_HEIGHT", "above", "near"]
