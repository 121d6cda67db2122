"""A part's orientation about the table normal: which yaw its superellipsoid takes.

The containing shape of a part is the box around its hull vertices in some yaw, scaled until it
holds them (perception.scaling). Two yaws come from the part itself: the cut search's (the
minimum-area rectangle of the search points) and the footprint's (of the part's own footprint,
hidden side filled); the smaller shape wins. Around a disc (a can) every square has the same
area, so that choice says nothing about where the corners go: one turned 45 degrees reaches 41 %
of the radius further into a gap. With neighbours' points nearby, the shape facing the nearest
of them is a third candidate, and of the candidates at most ``tie`` larger than the smallest the
one leaving the widest gap to the neighbours' points (:func:`clearance`, up to ``CLEARANCE_CAP``)
wins, the smaller on a tie. Facing the nearest point alone had turned a corner towards a second
neighbour. Containment does not depend on the choice: whatever the yaw, the shape is scaled over
every vertex (perception.fit).
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numpy.typing import NDArray

from perception.scaling import best_shape_kernel

__all__ = ["CLEARANCE_CAP", "choose_yaw", "clearance"]

CLEARANCE_CAP = 0.02  # m: gaps to neighbours this wide or wider are as good as any (a 2 cm gap's width)


@numba.njit(cache=True, nogil=True)
def _same_yaw(a: float, b: float, same_yaw: float) -> bool:
    turn = abs(a - b) % (0.5 * math.pi)  # the same rectangle turned by 90 deg: the same box
    return min(turn, 0.5 * math.pi - turn) < same_yaw


@numba.njit(cache=True, nogil=True)
def clearance(
    near: NDArray[np.float64], yaw: float, mid: NDArray[np.float64], axes: NDArray[np.float64], m: float
) -> float:
    """The smallest horizontal gap (metres, along the ray from the centre; capped at
    ``CLEARANCE_CAP``) between the footprint superellipse of a shape (yaw, box centre ``mid`` in its
    frame, semi-axes ``axes``, exponent ``m``) and the points ``near`` (k, 2); negative inside."""
    c, s = math.cos(yaw), math.sin(yaw)
    cx, cy = c * mid[0] - s * mid[1], s * mid[0] + c * mid[1]
    extent = math.sqrt(axes[0] * axes[0] + axes[1] * axes[1])
    e = 2.0 * m
    k = int(e)
    whole = float(k) == e  # the exponents in use (2 m = 2 ... 16) are whole: products, not pow
    best = CLEARANCE_CAP
    for i in range(near.shape[0]):
        dx, dy = near[i, 0] - cx, near[i, 1] - cy
        r2 = dx * dx + dy * dy
        reach = extent + best  # a point farther than this from the centre is farther from the shape
        if r2 >= reach * reach or r2 == 0.0:  # (at the centre: inside, whatever the yaw)
            continue
        u, v = abs(c * dx + s * dy) / axes[0], abs(-s * dx + c * dy) / axes[1]
        big = max(u, v)
        r = math.sqrt(r2)
        if r * (1.0 - 1.0 / big) >= best:  # level >= big: its gap is at least this
            continue
        a, b = u / big, v / big
        total = a**k + b**k if whole else a**e + b**e
        best = min(best, r * (1.0 - 1.0 / (big * total ** (1.0 / e))))
    return best


@numba.njit(cache=True, nogil=True)
def _within(near: NDArray[np.float64], cx: float, cy: float, radius: float) -> NDArray[np.float64]:
    """The points of ``near`` (k, 2) within ``radius`` of (cx, cy)."""
    keep = np.empty(near.shape[0], dtype=np.bool_)
    r2 = radius * radius
    for i in range(near.shape[0]):
        keep[i] = (near[i, 0] - cx) ** 2 + (near[i, 1] - cy) ** 2 < r2
    return near[keep]


@numba.njit(cache=True, nogil=True)
def choose_yaw(
    vertices: NDArray[np.float64],
    yaw: float,
    other: float,
    near: NDArray[np.float64],
    tie: float,
    same_yaw: float,
    min_semi_axis: float,
    exps: NDArray[np.float64],
    factors: NDArray[np.float64],
) -> tuple[float, NDArray[np.float64], NDArray[np.float64], int, float]:
    """A part's orientation (perception.fit's docstring): of the cut search's ``yaw`` and the
    footprint's ``other`` the smaller shape; with neighbours' points ``near`` (k, 2), of those two
    and the shape facing the nearest of them, the one leaving the widest gap to them
    (:func:`clearance`) among those at most ``1 + tie`` times the smallest (the smaller on a
    tie). Returns (yaw, box centre and semi-axes in its frame, exponent index, largest level):
    :func:`perception.scaling.best_shape_kernel`'s, at the yaw chosen."""
    yaws = [yaw] if _same_yaw(other, yaw, same_yaw) else [yaw, other]
    shapes, vols = [], []
    for y in yaws:  # each yaw on its own: the facing candidates below are compared with both
        _, mid, half, e, worst, vol = best_shape_kernel(vertices, np.array([y]), min_semi_axis, exps, factors)
        shapes.append((y, mid, half, e, worst))
        vols.append(vol)
    k = 1 if len(vols) == 2 and vols[1] < vols[0] else 0  # the first on a tie, as best_shape_kernel
    best, vol = shapes[k], vols[k]
    if near.shape[0] == 0:
        return best
    mid = best[1]
    c, s = math.cos(best[0]), math.sin(best[0])
    cx, cy = c * mid[0] - s * mid[1], s * mid[0] + c * mid[1]
    extent = math.hypot(best[2][0] * best[4], best[2][1] * best[4])
    # the points that can decide, in one pass: a candidate's shape, about the same points, lies
    # within twice the best's extent of its centre
    close = _within(near, cx, cy, 2.0 * extent + CLEARANCE_CAP)
    if close.shape[0] == 0:
        return best
    gap0 = clearance(close, best[0], mid, best[2][:2] * best[4], exps[best[3]])
    if gap0 >= CLEARANCE_CAP:  # no neighbour within the cap: nothing to gain by turning
        return best
    j = np.argmin((close[:, 0] - cx) ** 2 + (close[:, 1] - cy) ** 2)
    toward = math.atan2(close[j, 1] - cy, close[j, 0] - cx)
    cands = [best]
    cvols = [vol]
    if len(vols) == 2 and vols[1 - k] <= vol * (1.0 + tie):
        cands.append(shapes[1 - k])
        cvols.append(vols[1 - k])
    seen = False
    for y in yaws:
        seen = seen or _same_yaw(toward, y, same_yaw)
    if not seen:
        _, mid2, half2, e2, worst2, vol2 = best_shape_kernel(
            vertices, np.array([toward]), min_semi_axis, exps, factors
        )
        if vol2 <= vol * (1.0 + tie):
            cands.append((toward, mid2, half2, e2, worst2))
            cvols.append(vol2)
    if len(cands) == 1:
        return best
    pick, widest = 0, -np.inf
    for q in range(len(cands)):
        y, m_, h_, e_, w_ = cands[q]
        gap = gap0 if q == 0 else clearance(close, y, m_, h_[:2] * w_, exps[e_])
        if gap > widest + 1e-6 or (gap > widest - 1e-6 and cvols[q] < cvols[pick]):
            pick, widest = q, max(gap, widest)
    return cands[pick]
