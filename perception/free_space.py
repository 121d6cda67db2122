"""Free table the camera saw, and how much of it the obstacles take: a measure of over-covering on
any frame, without ground truth.

A ray from the camera to a point it observed on the support surface crossed free space: nothing
stood in front of that point. So the ray's points ``h`` above the support (1, 2 and 4 cm) are free
space over the table that the camera saw; the gaps between neighbours and the table around an
object are made of them. An object's obstacle (or a noise box) that holds such a point fills free
table. :func:`seen_free_taken` samples them: for every ``step``-th pixel on the support (SUPPORT
or SLAB), the point of its ray at each height, in the base frame, tested against every obstacle but
the table's slab. Safety does not depend on it (obstacles may hold free space; they must hold every
observed point); it tells how much of the free table a person could reach into is given away.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from motion.superellipsoid import Superellipsoid
from perception.cloud import flat_points
from perception.fit_kernels import near_centres
from perception.result import PerceptionResult
from perception.workspace import SLAB, SUPPORT

__all__ = ["SeenFree", "inside_any", "seen_free_points", "seen_free_taken"]


@dataclass
class SeenFree:
    """Per height above the support (m): how many seen-through points were sampled and the
    fraction of them inside an object's obstacle or a noise box."""

    heights: tuple[float, ...]
    samples: list[int]
    taken: list[float]  # fraction, 0..1


def _support_rays(
    result: PerceptionResult, step: int
) -> tuple[NDArray[np.float64], NDArray[np.float64]] | None:
    """Camera-frame points (k, 3) of every ``step``-th support pixel of ``result.grid`` and their
    heights above the support plane (k,); None without a trusted support."""
    g = result.grid
    if result.plane is None or g is None:
        return None
    codes = g.codes.reshape(-1)
    pix = np.flatnonzero((codes == SUPPORT) | (codes == SLAB))[:: max(1, int(step))]
    cam = flat_points(g.depth, pix, g.intrinsics, g.stride).astype(np.float64)
    return cam, cam @ result.plane.normal + float(result.plane.offset)


def _at_height(
    result: PerceptionResult, rays: tuple[NDArray[np.float64], NDArray[np.float64]] | None, height: float
) -> NDArray[np.float64]:
    """Base-frame points of ``rays`` (:func:`_support_rays`) where each is ``height`` above the plane."""
    if rays is None or result.plane is None:
        return np.zeros((0, 3))
    cam, own = rays
    off = float(result.plane.offset)  # height = n . x + off: the camera's own height
    ok = own < height  # the ray reaches the height before its point (the camera is higher)
    lam = (off - height) / (off - own[ok])  # lam * P lies ``height`` above the plane, in front of P
    q = cam[ok] * lam[:, None]
    return q @ result.T_base_camera[:3, :3].T + result.T_base_camera[:3, 3]


def seen_free_points(result: PerceptionResult, height: float, step: int = 4) -> NDArray[np.float64]:
    """Base-frame points (k, 3) of the rays from the camera to every ``step``-th support pixel of
    ``result.grid``, each where its ray is ``height`` (m) above the support plane (a ray whose
    point lies that high already has none). No support trusted: none."""
    return _at_height(result, _support_rays(result, step), height)


def seen_free_taken(
    result: PerceptionResult, heights: Sequence[float] = (0.01, 0.02, 0.04), step: int = 4
) -> SeenFree:
    """The free table the camera saw and the obstacles take (module docstring): the points of
    :func:`seen_free_points` at each of ``heights`` (m) tested against every object's obstacle and
    noise box (not the table's slab)."""
    hs = tuple(float(h) for h in heights)
    shapes = [o.shape for o in result.objects + result.noise]
    rays = _support_rays(result, step)  # the support points once, every height from them
    samples, taken = [], []
    for h in hs:
        pts = _at_height(result, rays, h)
        samples.append(len(pts))
        taken.append(float(inside_any(shapes, pts).mean()) if len(pts) else 0.0)
    return SeenFree(hs, samples, taken)


def inside_any(shapes: Sequence[Superellipsoid], points: NDArray[np.float64]) -> NDArray[np.bool_]:
    """Which points (k, 3) lie inside at least one of ``shapes`` (each tested on the points within
    its bounding sphere only)."""
    inside = np.zeros(len(points), dtype=bool)
    if not shapes or len(points) == 0:
        return inside
    centres = np.array([s.center for s in shapes])
    reach = (np.array([s.semi_axes for s in shapes]) ** 2).sum(axis=1) * 1.001
    near = near_centres(points, centres, reach)
    for k in np.flatnonzero(near.any(axis=0)).tolist():
        idx = np.flatnonzero(near[:, k] & ~inside)
        if len(idx):
            inside[idx[shapes[k].contains(points[idx])]] = True
    return inside
