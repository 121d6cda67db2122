"""Capsules enclosing link geometry: boxes by their corners, meshes by their vertices (trimesh reads them).

A capsule (segment [a, b], radius r) encloses a point set when every point is within r of the
segment. For an axis u through a centre c, with s_i = u.(x_i - c) and rho_i the distance of x_i from
the axis, a radius r >= max rho_i and the end parameters

    t_lo = min_i (s_i + sqrt(r^2 - rho_i^2)),   t_hi = max_i (s_i - sqrt(r^2 - rho_i^2))

put every point within r of [c + t_lo u, c + t_hi u] (a point beyond an end lies in that end's
ball by construction; if t_lo > t_hi any parameter between works: a sphere). The fit tries the
principal axes of the vertices, centres the axis on the 2-D enclosing circle of the projected
vertices, and picks the radius of least volume on a grid from max rho_i. Enclosing the vertices
encloses their convex hull, hence the mesh: clearances measured on the capsule are lower bounds.

:mod:`motion.robot.bundle` uses it to rebuild the bundled Panda and UR5 capsule files.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from motion.errors import RobotError


def box_corners(size: Sequence[float]) -> NDArray[np.float64]:
    """The 8 corners (8, 3) of a box of full ``size`` centred at the origin (their hull is the box)."""
    half = 0.5 * np.abs(np.asarray(size, dtype=float))
    signs = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], dtype=float)
    return signs * half


def mesh_vertices(path: Path, scale: Sequence[float] = (1.0, 1.0, 1.0)) -> NDArray[np.float64]:
    """Vertices (N, 3) of a mesh file (any format trimesh reads), scaled."""
    import trimesh

    try:
        mesh = trimesh.load(str(path), force="mesh")
    except Exception as exc:  # trimesh raises many kinds for unreadable files
        raise RobotError(f"{path}: cannot read the mesh: {exc}") from exc
    verts = np.asarray(getattr(mesh, "vertices", np.zeros((0, 3))), dtype=np.float64)  # a Trimesh
    if verts.size == 0:
        raise RobotError(f"{path}: the mesh has no vertices")
    return verts * np.asarray(scale, dtype=float)


def _enclosing_circle(pts: NDArray[np.float64]) -> tuple[NDArray[np.float64], float]:
    """Approximate smallest enclosing circle of 2-D points (Badoiu-Clarkson iterations), then
    grown to enclose every point exactly."""
    c = pts.mean(axis=0)
    for k in range(1, 200):
        far = pts[np.argmax(np.sum((pts - c) ** 2, axis=1))]
        c = c + (far - c) / (k + 1)
    return c, float(np.sqrt(np.max(np.sum((pts - c) ** 2, axis=1))))


def _capsule_on_axis(pts, u, c, r):
    s = (pts - c) @ u
    rho2 = np.sum((pts - c) ** 2, axis=1) - s**2
    slack = np.sqrt(np.maximum(r * r - rho2, 0.0))
    t_lo, t_hi = float(np.min(s + slack)), float(np.max(s - slack))
    if t_lo > t_hi:
        t_lo = t_hi = 0.5 * (t_lo + t_hi)
    return np.array([c + t_lo * u, c + t_hi * u]), t_hi - t_lo


def fit_capsule(points: NDArray[np.float64]) -> tuple[NDArray[np.float64], float]:
    """Least-volume capsule (ends (2, 3), radius (m)) found enclosing ``points`` (N, 3)."""
    pts = np.asarray(points, dtype=float)
    centre = pts.mean(axis=0)
    _, _, vt = np.linalg.svd(pts - centre, full_matrices=False)
    best: tuple[float, NDArray[np.float64], float] | None = None
    for u in list(vt) + list(np.eye(3)):
        u = u / np.linalg.norm(u)
        e1 = np.cross(u, [1.0, 0, 0] if abs(u[0]) < 0.9 else [0, 1.0, 0])
        e1 /= np.linalg.norm(e1)
        e2 = np.cross(u, e1)
        c2, r0 = _enclosing_circle(np.stack([(pts - centre) @ e1, (pts - centre) @ e2], axis=1))
        c = centre + c2[0] * e1 + c2[1] * e2
        for r in r0 * np.linspace(1.0, 1.6, 25):
            ends, length = _capsule_on_axis(pts, u, c, r)
            vol = math.pi * r * r * length + 4.0 / 3.0 * math.pi * r**3
            if best is None or vol < best[0]:
                best = (vol, ends, float(r))
    assert best is not None
    ends, r = best[1], best[2]
    # round-off: grow the radius to the farthest point's distance from the segment
    d = ends[1] - ends[0]
    dd = float(d @ d)
    t = np.clip(((pts - ends[0]) @ d) / dd, 0.0, 1.0) if dd > 0 else np.zeros(len(pts))
    far = float(np.sqrt(np.max(np.sum((pts - ends[0] - t[:, None] * d) ** 2, axis=1))))
    return ends, max(r, far)
