"""The hollow cut of :mod:`perception.cuts`: a ring or a U in plan (a bin's walls) into its sides.

No single cut of a ring of walls saves volume: cutting one wall off leaves a U whose box is the
ring's. Three pieces along a horizontal axis (the two end walls and the middle) do, once the middle
(the two side walls, with nothing between them) is cut again along the other horizontal axis. So
the hollow cut is rated one step ahead: its volume is the two end pieces' boxes plus the middle's
box or, if smaller, the middle's best two-piece cut along the other axis. The tree then cuts the
middle on its own turn (its ordinary best cut is at least that good). Thresholds lie at ``bins``
evenly spaced positions along the axis (as the three stacked pieces of
:func:`perception.cuts.cut_kernel`); each piece keeps ``min_count`` points but, a wall being thin,
no extent along the axis: like the cut kernel's thin pieces, the cut is taken only when it halves
the box volume. O(bins^2 n): it is searched only when no other cut qualifies and the plan view
of a part at least ``HOLLOW_SPAN`` wide both ways has an empty cell inside (:func:`hollow`): a
solid object never pays for it, and a cup, a bowl or a lampshade stays whole (its inside is no
room for the arm, and its hidden sides are better held by one shape round it).
"""

from __future__ import annotations

import numba
import numpy as np
from numpy.typing import NDArray

HOLLOW_BINS = 16  # evenly spaced cut positions along the axis
HOLLOW_CELLS = 8  # plan cells per side of the emptiness test
HOLLOW_SPAN = 0.25  # m: only a part this wide both ways (a bin, a crate; not a cup or a lampshade)


@numba.njit(cache=True, nogil=True)
def hollow(local: NDArray[np.float64], cells: int, span: float) -> bool:
    """Is the points' plan box (x, y) at least ``span`` wide both ways, with a cell of the
    ``cells`` x ``cells`` grid over it that is not on its border free of points?"""
    n = local.shape[0]
    if n == 0 or cells < 3:
        return False
    x0, x1, y0, y1 = local[0, 0], local[0, 0], local[0, 1], local[0, 1]
    for i in range(n):
        x0, x1 = min(x0, local[i, 0]), max(x1, local[i, 0])
        y0, y1 = min(y0, local[i, 1]), max(y1, local[i, 1])
    if x1 - x0 < span or y1 - y0 < span:
        return False
    fx, fy = cells / (x1 - x0), cells / (y1 - y0)
    seen = np.zeros((cells, cells), dtype=np.bool_)
    for i in range(n):
        a, b = int((local[i, 0] - x0) * fx), int((local[i, 1] - y0) * fy)
        seen[min(a, cells - 1), min(b, cells - 1)] = True
    for a in range(1, cells - 1):
        for b in range(1, cells - 1):
            if not seen[a, b]:
                return True
    return False


@numba.njit(cache=True, nogil=True, inline="always")
def _grow(lo: NDArray[np.float64], hi: NDArray[np.float64], p: NDArray[np.float64], floor: float) -> float:
    """Grow the extents ``lo``, ``hi`` (3,) by the point ``p``; the box volume, sides >= floor."""
    for d in range(3):
        lo[d], hi[d] = min(lo[d], p[d]), max(hi[d], p[d])
    return max(hi[0] - lo[0], floor) * max(hi[1] - lo[1], floor) * max(hi[2] - lo[2], floor)


@numba.njit(cache=True, nogil=True)  # long: the pairs of positions and the middle's cut, one pass
def hollow_cut(
    local: NDArray[np.float64],
    orders: NDArray[np.intp],
    ax: int,
    min_count: int,
    floor: float,
    bins: int,
) -> tuple[float, float, float]:
    """The hollow cut along the horizontal axis ``ax`` (0 or 1) of the points ``local`` (n, 3) with
    their orders (3, n): (volume rated one step ahead, first threshold, second threshold); volume
    inf when no pair of positions qualifies (each piece keeps ``min_count`` points)."""
    n = local.shape[0]
    other = 1 - ax
    o, o2 = orders[ax], orders[other]
    rank = np.empty(n, dtype=np.int64)
    for q in range(n):
        rank[o[q]] = q
    left, right = np.empty(n), np.empty(n)  # box volumes of the first q + 1 and of the last n - q
    lo, hi = np.full(3, np.inf), np.full(3, -np.inf)
    for q in range(n):
        left[q] = _grow(lo, hi, local[o[q]], floor)
    lo[:], hi[:] = np.inf, -np.inf
    for q in range(n - 1, -1, -1):
        right[q] = _grow(lo, hi, local[o[q]], floor)
    a0, a1 = local[o[0], ax], local[o[n - 1], ax]
    best, t1, t2 = np.inf, 0.0, 0.0
    if a1 <= a0:
        return best, t1, t2
    edges = np.empty(bins + 1, dtype=np.int64)  # first point at or past each position
    nb, p = 0, 0
    for k in range(1, bins):
        v = a0 + (a1 - a0) * k / bins
        while p < n and local[o[p], ax] < v:
            p += 1
        if 0 < p < n and (nb == 0 or p != edges[nb - 1]):
            edges[nb] = p
            nb += 1
    sub = np.empty(n, dtype=np.int64)
    pre, suf = np.empty(n), np.empty(n)
    for bi in range(nb):
        ci = edges[bi]
        for bj in range(bi + 1, nb):
            cj = edges[bj]
            if ci < min_count or cj - ci < 2 * min_count or n - cj < min_count:
                continue
            ca, cb = local[o[ci - 1], ax], local[o[ci], ax]
            da, db = local[o[cj - 1], ax], local[o[cj], ax]
            outer = left[ci - 1] + right[cj]
            if outer >= best:
                continue
            m = 0  # the middle's points along the other axis
            for q in range(n):
                if ci <= rank[o2[q]] < cj:
                    sub[m] = o2[q]
                    m += 1
            lo[:], hi[:] = np.inf, -np.inf
            for q in range(m):
                pre[q] = _grow(lo, hi, local[sub[q]], floor)
            lo[:], hi[:] = np.inf, -np.inf
            for q in range(m - 1, -1, -1):
                suf[q] = _grow(lo, hi, local[sub[q]], floor)
            mid = pre[m - 1]
            for q in range(min_count - 1, m - min_count):
                if local[sub[q], other] < local[sub[q + 1], other]:
                    mid = min(mid, pre[q] + suf[q + 1])
            if outer + mid < best:
                best, t1, t2 = outer + mid, 0.5 * (ca + cb), 0.5 * (da + db)
    return best, t1, t2
