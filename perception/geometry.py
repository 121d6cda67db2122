"""Small geometric helpers shared by the table and the fitter: rigid transforms, yaw rotations,
oriented rectangles and convex-hull tests in the table plane."""

from __future__ import annotations

import math

import numba
import numpy as np
from numpy.typing import ArrayLike, NDArray


def transform(T: ArrayLike, points: ArrayLike) -> NDArray[np.floating]:
    """Apply a 4x4 rigid transform to points (..., 3); float32 stays float32."""
    T = np.asarray(T, dtype=float)
    p = np.asarray(points)
    if p.dtype != np.float32:
        return p @ T[:3, :3].T + T[:3, 3]
    # column by column: OpenBLAS's float32 (n, 3) x (3, 3) product is ~10x slower than this
    R = T[:3, :3].astype(np.float32)
    out = p[..., 0:1] * R[:, 0] + T[:3, 3].astype(np.float32)
    out += p[..., 1:2] * R[:, 1]
    out += p[..., 2:3] * R[:, 2]
    return out


@numba.njit(cache=True, nogil=True)
def _centroid(points: NDArray[np.floating]) -> NDArray[np.float64]:
    out = np.zeros(points.shape[1])
    for i in range(points.shape[0]):
        for j in range(points.shape[1]):
            out[j] += points[i, j]
    return out / max(points.shape[0], 1)


def centroid(points: NDArray[np.floating]) -> NDArray[np.float64]:
    """Mean (d,) of points (k, d), accumulated in float64 (numba: numpy's axis-0 mean over a narrow
    array is an order of magnitude slower)."""
    return _centroid(points)


def invert(T: ArrayLike) -> NDArray[np.float64]:
    """Inverse of a 4x4 rigid transform."""
    T = np.asarray(T, dtype=float)
    out = np.eye(4)
    out[:3, :3] = T[:3, :3].T
    out[:3, 3] = -T[:3, :3].T @ T[:3, 3]
    return out


def rot_z(angle: float) -> NDArray[np.float64]:
    """Rotation about z by ``angle`` radians."""
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def min_area_angle(xy: NDArray[np.floating]) -> float:
    """Yaw (radians) of the minimum-area rectangle around 2-D points (k, 2); 0 for < 3 points."""
    import cv2

    if len(xy) < 3:
        return 0.0
    (_, _), (_, _), deg = cv2.minAreaRect(np.ascontiguousarray(xy, dtype=np.float32))
    return math.radians(deg)


def oriented_box(xy: NDArray[np.floating], angle: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Centre (2,) and half extents (2,) of the rectangle at yaw ``angle`` around points (k, 2)."""
    c, s = math.cos(angle), math.sin(angle)
    u = xy[:, 0] * c + xy[:, 1] * s
    v = -xy[:, 0] * s + xy[:, 1] * c
    lo = np.array([u.min(), v.min()], dtype=float)
    hi = np.array([u.max(), v.max()], dtype=float)
    mid = 0.5 * (lo + hi)
    return np.array([mid[0] * c - mid[1] * s, mid[0] * s + mid[1] * c]), 0.5 * (hi - lo)


@numba.njit(cache=True, nogil=True)
def monotone_chain(
    px: NDArray[np.float64], py: NDArray[np.float64], m: int, hx: NDArray[np.float64], hy: NDArray[np.float64]
) -> int:
    """Andrew's monotone chain over the first ``m`` points, sorted by (x, y): writes the convex hull
    counter-clockwise (y up) to ``hx``, ``hy`` (room for 2 m + 1) and returns its vertex count;
    collinear points are dropped."""
    if m <= 2:
        for i in range(m):
            hx[i], hy[i] = px[i], py[i]
        return m
    k = 0
    for i in range(m):  # lower hull, left to right
        while (
            k >= 2
            and (hx[k - 1] - hx[k - 2]) * (py[i] - hy[k - 2]) - (hy[k - 1] - hy[k - 2]) * (px[i] - hx[k - 2])
            <= 0
        ):
            k -= 1
        hx[k], hy[k] = px[i], py[i]
        k += 1
    lower = k + 1
    for i in range(m - 2, -1, -1):  # upper hull, right to left
        while (
            k >= lower
            and (hx[k - 1] - hx[k - 2]) * (py[i] - hy[k - 2]) - (hy[k - 1] - hy[k - 2]) * (px[i] - hx[k - 2])
            <= 0
        ):
            k -= 1
        hx[k], hy[k] = px[i], py[i]
        k += 1
    return max(k - 1, 1)  # the last point repeats the first


@numba.njit(cache=True, nogil=True)
def _lex_sorted(
    x: NDArray[np.float64], y: NDArray[np.float64], order: NDArray[np.intp]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The points in (x, y) order, from ``order`` sorting by x only (each run of equal x is then
    sorted by y: insertion, the runs are short)."""
    n = len(order)
    sx, sy = x[order], y[order]
    i = 0
    while i < n:
        j = i + 1
        while j < n and sx[j] == sx[i]:
            j += 1
        for a in range(i + 1, j):
            v = sy[a]
            b = a - 1
            while b >= i and sy[b] > v:
                sy[b + 1] = sy[b]
                b -= 1
            sy[b + 1] = v
        i = j
    return sx, sy


def convex_hull(xy: NDArray[np.floating]) -> NDArray[np.float64]:
    """Counter-clockwise convex hull vertices (k, 2) of 2-D points (collinear points dropped);
    Andrew's monotone chain (numba), several times faster than OpenCV's on a few thousand points."""
    pts = np.asarray(xy, dtype=np.float64)
    if len(pts) < 3:
        return pts.copy()
    x, y = np.ascontiguousarray(pts[:, 0]), np.ascontiguousarray(pts[:, 1])
    sx, sy = _lex_sorted(x, y, np.argsort(x))
    hx, hy = np.empty(2 * len(sx) + 1), np.empty(2 * len(sx) + 1)
    k = monotone_chain(sx, sy, len(sx), hx, hy)
    return np.stack([hx[:k], hy[:k]], axis=1)


@numba.njit(cache=True, nogil=True)
def _in_convex_hull(hull: NDArray[np.float64], xy: NDArray[np.floating], margin: float) -> NDArray[np.bool_]:
    m = len(hull)
    out = np.ones(len(xy), dtype=np.bool_)
    for e in range(m):
        ax, ay = hull[e, 0], hull[e, 1]
        ex, ey = hull[(e + 1) % m, 0] - ax, hull[(e + 1) % m, 1] - ay
        length = math.sqrt(ex * ex + ey * ey)
        if length <= 1e-12:
            continue
        for i in range(len(xy)):
            if (
                out[i] and ex * (xy[i, 1] - ay) - ey * (xy[i, 0] - ax) < -margin * length
            ):  # > 0 on the inner (left) side
                out[i] = False
    return out


def in_convex_hull(
    hull: NDArray[np.float64], xy: NDArray[np.floating], margin: float = 0.0
) -> NDArray[np.bool_]:
    """Which points (k, 2) lie inside the CCW convex polygon ``hull`` grown by ``margin`` metres
    (each edge moved outwards; corners become sharp, i.e. slightly more generous)."""
    if len(hull) < 3:
        return np.zeros(len(xy), dtype=bool)
    return _in_convex_hull(
        np.ascontiguousarray(hull, dtype=np.float64), np.ascontiguousarray(xy), float(margin)
    )


@numba.njit(cache=True, nogil=True)
def polygon_min_area_yaw(hull: NDArray[np.float64]) -> float:
    """Yaw (radians, in [0, pi/2)) of the minimum-area rectangle around a convex polygon (h, 2):
    one of its sides lies along an edge of the polygon, so each edge's direction is tried (O(h^2),
    h a few tens here); 0 for fewer than 3 vertices."""
    h = hull.shape[0]
    best, best_yaw = np.inf, 0.0
    if h < 3:
        return 0.0
    for e in range(h):
        dx = hull[(e + 1) % h, 0] - hull[e, 0]
        dy = hull[(e + 1) % h, 1] - hull[e, 1]
        length = math.sqrt(dx * dx + dy * dy)
        if length <= 1e-12:
            continue
        c, s = dx / length, dy / length
        ulo, uhi, vlo, vhi = np.inf, -np.inf, np.inf, -np.inf
        for i in range(h):
            u = hull[i, 0] * c + hull[i, 1] * s
            v = -hull[i, 0] * s + hull[i, 1] * c
            ulo, uhi, vlo, vhi = min(ulo, u), max(uhi, u), min(vlo, v), max(vhi, v)
        area = (uhi - ulo) * (vhi - vlo)
        if area < best:
            best, best_yaw = area, math.atan2(s, c)
    return best_yaw % (0.5 * math.pi)
