"""The containment scale of one part for every candidate exponent, in one numba pass.

A part's superellipsoid (table frame, rotated by ``yaw`` about z) has its centre and semi-axes
from the box around the part's hull vertices in that orientation. For exponent m its level,

    level_m(p) = (sum_j |r_j|^(2m))^(1/(2m)),   r = (R^T p - mid) / half,

with every ``|r_j| <= 1`` inside the box (so no rescaling against overflow), is evaluated at every
vertex for every candidate at once; for the usual exponents (2 m in :data:`POWERS`) the powers are
a few multiplications, so this beats sorting for the non-dominated vertices (:func:`maxima`, which
``level`` being monotone in each absolute coordinate would allow). Scaling the shape by the
maximum contains every vertex, hence (the sublevel sets are convex, the vertices' hull contains
the points) every point; the volume of the scaled shape is ``prod(2 half) * G(m) * worst_m^3`` with
the closed-form ``G(m) = Gamma(1 + 1/(2m))^3 / Gamma(1 + 3/(2m))``, so choosing the exponent (and,
:func:`best_shape`, the yaw among candidates) of the smallest containing shape is one compiled call.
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


POWERS = (2, 3, 4, 6, 8, 16)  # 2 m for the usual exponents: from a table of products, no pow


@numba.njit(cache=True, nogil=True)
def _powers(x: float, out: NDArray[np.float64]) -> None:
    """``x ** POWERS`` into ``out`` (six multiplications)."""
    x2 = x * x
    x3 = x2 * x
    x4 = x2 * x2
    x8 = x4 * x4
    out[0], out[1], out[2], out[3], out[4], out[5] = x2, x3, x4, x3 * x3, x8, x8 * x8


@numba.njit(cache=True, nogil=True)
def _part_levels(
    vertices: NDArray[np.float64], yaw: float, min_semi_axis: float, exponents: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], int]:
    """Kernel of :func:`part_levels`: (mid, half, worst level per exponent, vertices evaluated).

    Every vertex is evaluated: in the box frame each ``|r_j| <= 1`` (up to rounding), so ``level^(2m) = sum_j
    |r_j|^(2m)`` needs no rescaling against overflow, and for the usual exponents a few multiplications
    per coordinate (:data:`POWERS`; cheaper than sorting for :func:`maxima`); one root per exponent."""
    local, lo, hi = yawed(vertices, yaw)
    mid = 0.5 * (lo + hi)
    half = np.maximum(0.5 * (hi - lo), min_semi_axis)
    ne = len(exponents)
    p = 2.0 * exponents
    slot = np.full(ne, -1, dtype=np.int64)  # the table entry of each exponent's power, -1: pow
    for e in range(ne):
        for j in range(len(POWERS)):
            if p[e] == POWERS[j]:
                slot[e] = j
    top = np.zeros(ne)  # the largest level^(2m)
    if slot.min() >= 0:  # every exponent from the table: per power the largest sum, in registers
        m2 = m3 = m4 = m6 = m8 = m16 = 0.0
        for i in range(local.shape[0]):
            a = abs(local[i, 0] - mid[0]) / half[0]
            b = abs(local[i, 1] - mid[1]) / half[1]
            c = abs(local[i, 2] - mid[2]) / half[2]
            a2, b2, c2 = a * a, b * b, c * c
            a3, b3, c3 = a2 * a, b2 * b, c2 * c
            a4, b4, c4 = a2 * a2, b2 * b2, c2 * c2
            a8, b8, c8 = a4 * a4, b4 * b4, c4 * c4
            m2 = max(m2, a2 + b2 + c2)  # the sums of _powers' products, in the same order
            m3 = max(m3, a3 + b3 + c3)
            m4 = max(m4, a4 + b4 + c4)
            m6 = max(m6, a3 * a3 + b3 * b3 + c3 * c3)
            m8 = max(m8, a8 + b8 + c8)
            m16 = max(m16, a8 * a8 + b8 * b8 + c8 * c8)
        best = (m2, m3, m4, m6, m8, m16)
        worst = np.empty(ne)
        for e in range(ne):
            for j in range(len(POWERS)):
                if slot[e] == j:
                    worst[e] = best[j] ** (1.0 / p[e])
        return mid, half, worst, local.shape[0]
    table = np.empty((3, len(POWERS)))
    r = np.empty(3)
    for i in range(local.shape[0]):
        for k in range(3):
            r[k] = abs(local[i, k] - mid[k]) / half[k]
            _powers(r[k], table[k])
        for e in range(ne):
            j = slot[e]
            if j >= 0:
                total = table[0, j] + table[1, j] + table[2, j]
            else:
                total = r[0] ** p[e] + r[1] ** p[e] + r[2] ** p[e]
            top[e] = max(top[e], total)
    worst = np.empty(ne)
    for e in range(ne):
        worst[e] = top[e] ** (1.0 / p[e])
    return mid, half, worst, local.shape[0]


@numba.njit(cache=True, nogil=True)
def best_shape_kernel(
    vertices: NDArray[np.float64],
    yaws: NDArray[np.float64],
    min_semi_axis: float,
    exponents: NDArray[np.float64],
    factors: NDArray[np.float64],
) -> tuple[int, NDArray[np.float64], NDArray[np.float64], int, float, float]:
    """Kernel of :func:`best_shape`."""
    best = (0, np.zeros(3), np.ones(3), 0, 0.0, np.inf)
    for k in range(len(yaws)):
        mid, half, worst, _ = _part_levels(vertices, yaws[k], min_semi_axis, exponents)
        box = 8.0 * half[0] * half[1] * half[2]
        for e in range(len(exponents)):
            vol = box * factors[e] * worst[e] ** 3
            if vol < best[5]:
                best = (k, mid, half, e, worst[e], vol)
    return best


def best_shape(
    vertices: NDArray[np.float64],
    yaws: NDArray[np.float64],
    min_semi_axis: float,
    exponents: tuple[float, ...],
) -> tuple[int, NDArray[np.float64], NDArray[np.float64], int, float, float]:
    """Of the candidate ``yaws``, and the exponents, the smallest shape containing the vertices
    (:func:`part_levels` for each yaw; one compiled call): (yaw index, box centre and semi-axes in
    that yaw's frame, exponent index, largest level, volume of the scaled shape before the margin)."""
    return best_shape_kernel(
        np.ascontiguousarray(vertices, dtype=np.float64),
        np.ascontiguousarray(yaws, dtype=np.float64),
        float(min_semi_axis),
        np.asarray(exponents, dtype=np.float64),
        volume_factors(exponents),
    )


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
def mean_level_kernel(
    points: NDArray[np.floating],
    ids: NDArray[np.intp],
    centre: NDArray[np.float64],
    rotation: NDArray[np.float64],
    axes: NDArray[np.float64],
    p: float,
) -> float:
    total = 0.0
    r = np.empty(3)
    for q in range(len(ids)):
        i = ids[q]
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
                s += math.pow(r[k] / big, p)
            total += big * math.pow(s, 1.0 / p)
    return total / max(len(ids), 1)


def mean_level(points: NDArray[np.floating], ids: NDArray[np.intp], shape: Superellipsoid) -> float:
    """Mean level of ``points[ids]`` in ``shape`` (3-D; the tightness statistic of a part)."""
    return float(
        mean_level_kernel(
            np.ascontiguousarray(points),
            np.asarray(ids, dtype=np.intp),
            np.ascontiguousarray(shape.center, dtype=np.float64),
            np.ascontiguousarray(shape.rotation, dtype=np.float64),
            np.ascontiguousarray(shape.semi_axes, dtype=np.float64),
            2.0 * float(shape.exponent),
        )
    )


@numba.njit(cache=True, nogil=True)
def levels_kernel(
    points: NDArray[np.floating],
    ids: NDArray[np.intp],
    centre: NDArray[np.float64],
    rotation: NDArray[np.float64],
    axes: NDArray[np.float64],
    p: float,
) -> tuple[NDArray[np.float64], NDArray[np.intp]]:
    """Level of each of ``points[ids]`` and the side it lies on most (0..5: -x, +x, -y, +y, -z, +z
    of the shape's frame, by the largest normalised coordinate)."""
    out = np.empty(len(ids))
    side = np.empty(len(ids), dtype=np.intp)
    slot = -1
    for j in range(len(POWERS)):
        if p == POWERS[j]:
            slot = j
    table = np.empty(len(POWERS))
    r = np.empty(3)
    for q in range(len(ids)):
        i = ids[q]
        big, arg = 0.0, 0
        for k in range(3):
            v = 0.0
            for d in range(3):
                v += (np.float64(points[i, d]) - centre[d]) * rotation[d, k]
            r[k] = abs(v) / axes[k]
            if r[k] > big:
                big, arg = r[k], 2 * k + (1 if v > 0 else 0)
        side[q] = arg
        if big <= 0.0:
            out[q] = 0.0
            continue
        s = 0.0
        for k in range(3):  # normalised by the largest, so that far points cannot overflow
            if slot >= 0:
                _powers(r[k] / big, table)
                s += table[slot]
            else:
                s += math.pow(r[k] / big, p)
        out[q] = big * math.pow(s, 1.0 / p)
    return out, side


def levels(
    points: NDArray[np.floating], ids: NDArray[np.intp], shape: Superellipsoid
) -> tuple[NDArray[np.float64], NDArray[np.intp]]:
    """Levels of ``points[ids]`` in ``shape``, and the side of the shape each lies on (0..5: -x,
    +x, -y, +y, -z, +z of its frame)."""
    return levels_kernel(
        np.ascontiguousarray(points),
        np.asarray(ids, dtype=np.intp),
        np.ascontiguousarray(shape.center, dtype=np.float64),
        np.ascontiguousarray(shape.rotation, dtype=np.float64),
        np.ascontiguousarray(shape.semi_axes, dtype=np.float64),
        2.0 * float(shape.exponent),
    )
