"""The containment scale of one part for every candidate exponent, in one numba pass.

A part's superellipsoid (table frame, rotated by ``yaw`` about z) has its centre and semi-axes
from the box around the part's hull vertices in that orientation. For exponent m its level,

    level_m(p) = |r|_inf * (sum_j (|r_j| / |r|_inf)^(2m))^(1/(2m)),   r = (R^T p - mid) / half,

grows with each absolute local coordinate, so its maximum over the vertices is attained on the
vertices no other vertex dominates in all three absolute coordinates (:func:`maxima`). Scaling
the shape by that maximum contains every vertex, hence (the sublevel sets are convex, the
vertices' hull contains the points) every point; the volume of the scaled shape is
``prod(2 half) * G(m) * worst_m^3`` with the closed-form ``G(m) = Gamma(1 + 1/(2m))^3 /
Gamma(1 + 3/(2m))``, so choosing the exponent of the smallest containing shape costs one pass
over the non-dominated vertices for all candidates at once (no shape objects, no Python loop).
"""

from __future__ import annotations

import math
from functools import lru_cache

import numba
import numpy as np
from numpy.typing import NDArray

from motion.superellipsoid import Superellipsoid


@numba.njit(cache=True, nogil=True)
def yawed(
    points: NDArray[np.floating], yaw: float
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Points (k, 3) in the frame rotated by ``yaw`` about z, and their box there (lowest, highest)."""
    c, s = math.cos(yaw), math.sin(yaw)
    out = np.empty((points.shape[0], 3))
    lo = np.full(3, np.inf)
    hi = np.full(3, -np.inf)
    for i in range(points.shape[0]):
        x, y = np.float64(points[i, 0]), np.float64(points[i, 1])
        out[i, 0] = x * c + y * s
        out[i, 1] = -x * s + y * c
        out[i, 2] = points[i, 2]
        for k in range(3):
            lo[k] = min(lo[k], out[i, k])
            hi[k] = max(hi[k], out[i, k])
    return out, lo, hi


@numba.njit(cache=True, nogil=True)
def maxima(a: NDArray[np.float64], order: NDArray[np.intp]) -> NDArray[np.intp]:
    """Indices of the rows of ``a`` (k, 3), visited in ``order`` (decreasing first column), that no
    earlier row dominates (>= in every column): a superset of the maximal rows."""
    front = np.empty(len(order), dtype=np.intp)
    f = 0
    for q in range(len(order)):
        i = order[q]
        dominated = False
        for r in range(f):
            j = front[r]
            if a[j, 0] >= a[i, 0] and a[j, 1] >= a[i, 1] and a[j, 2] >= a[i, 2]:
                dominated = True
                break
        if not dominated:
            front[f] = i
            f += 1
    return front[:f]


@numba.njit(cache=True, nogil=True)
def _part_levels(
    vertices: NDArray[np.float64], yaw: float, min_semi_axis: float, exponents: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], int]:
    """Kernel of :func:`part_levels`: (mid, half, worst level per exponent, front size)."""
    local, lo, hi = yawed(vertices, yaw)
    mid = 0.5 * (lo + hi)
    half = np.maximum(0.5 * (hi - lo), min_semi_axis)
    n = local.shape[0]
    offset = np.empty((n, 3))
    for i in range(n):
        for k in range(3):
            offset[i, k] = abs(local[i, k] - mid[k])
    front = maxima(offset, np.argsort(-offset[:, 0]))
    ne = len(exponents)
    worst = np.zeros(ne)
    r = np.empty(3)
    for q in range(len(front)):
        i = front[q]
        big = 0.0
        for k in range(3):
            r[k] = offset[i, k] / half[k]
            big = max(big, r[k])
        if big <= 0.0:
            continue
        for e in range(ne):
            p = 2.0 * exponents[e]
            total = 0.0
            for k in range(3):
                total += (r[k] / big) ** p
            worst[e] = max(worst[e], big * total ** (1.0 / p))
    return mid, half, worst, len(front)


@lru_cache(maxsize=16)
def volume_factors(exponents: tuple[float, ...]) -> NDArray[np.float64]:
    """``G(m)`` per exponent: the volume of the superellipsoid over that of its bounding box."""
    return np.array([math.gamma(1 + 0.5 / m) ** 3 / math.gamma(1 + 1.5 / m) for m in exponents])


def part_levels(
    vertices: NDArray[np.float64], yaw: float, min_semi_axis: float, exponents: tuple[float, ...]
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Box centre ``mid`` and semi-axes ``half`` (frame rotated by ``yaw``; semi-axes at least
    ``min_semi_axis``) of the vertices (k, 3), and per candidate exponent the largest level of a
    vertex in the unscaled shape (exact: every non-dominated vertex is evaluated)."""
    mid, half, worst, _ = _part_levels(
        np.ascontiguousarray(vertices, dtype=np.float64),
        float(yaw),
        float(min_semi_axis),
        np.asarray(exponents, dtype=np.float64),
    )
    return mid, half, worst


@numba.njit(cache=True, nogil=True)
def _mean_level(
    points: NDArray[np.floating],
    ids: NDArray[np.intp],
    centre: NDArray[np.float64],
    rotation: NDArray[np.float64],
    axes: NDArray[np.float64],
    p: float,
) -> float:
    total = 0.0
    for q in range(len(ids)):
        i = ids[q]
        r = np.empty(3)
        big = 0.0
        for k in range(3):
            v = 0.0
            for d in range(3):
                v += (np.float64(points[i, d]) - centre[d]) * rotation[d, k]
            r[k] = abs(v) / axes[k]
            big = max(big, r[k])
        if big > 0.0:
            s = 0.0
            for k in range(3):
                s += (r[k] / big) ** p
            total += big * s ** (1.0 / p)
    return total / max(len(ids), 1)


def mean_level(points: NDArray[np.floating], ids: NDArray[np.intp], shape: Superellipsoid) -> float:
    """Mean level of ``points[ids]`` in ``shape`` (3-D; the tightness statistic of a part)."""
    return float(
        _mean_level(
            np.ascontiguousarray(points),
            np.asarray(ids, dtype=np.intp),
            np.ascontiguousarray(shape.center, dtype=np.float64),
            np.ascontiguousarray(shape.rotation, dtype=np.float64),
            np.ascontiguousarray(shape.semi_axes, dtype=np.float64),
            2.0 * float(shape.exponent),
        )
    )
