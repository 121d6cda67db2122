"""The cut search of :mod:`perception.fit`: where to split a part along one axis of its frame
into two pieces (or three stacked ones: a lamp's base, pole and shade) so that the pieces' boxes
take the least total volume. Prefix/suffix extents of the sorted coordinates: O(n log n) per axis.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numpy.typing import NDArray

from perception.hollow import HOLLOW_BINS, HOLLOW_CELLS, HOLLOW_SPAN, hollow, hollow_cut

THREE_PIECE_GAIN = 0.85  # a three-piece cut must beat the best two-piece cut by 15 % ...
THREE_PIECE_RATIO = 0.5  # ... and halve the part's box volume
SAVING = 0.002  # m^3: a cut saving this much box volume qualifies whatever its ratio (a heap, a wall)


def box_volume(lo: NDArray[np.float64], hi: NDArray[np.float64], floor: float) -> float:
    """Volume of the box [lo, hi], each side at least ``floor``."""
    return math.prod(max(float(b - a), floor) for a, b in zip(lo, hi))


@numba.njit(cache=True, nogil=True, inline="always")
def qualifies(cut: float, box: float, split_ratio: float) -> bool:
    """Is a cut whose pieces' boxes take ``cut`` (m^3) of a part's box ``box`` worth making: under
    ``split_ratio`` of it (the rule for a small object), or saving ``SAVING`` (a large part)?"""
    return cut < split_ratio * box or box - cut >= SAVING


@numba.njit(cache=True, nogil=True)
def _box(lo: NDArray[np.float64], hi: NDArray[np.float64], i: int, floor: float) -> float:
    """Volume of the box of row ``i`` of the running extents, each side at least ``floor``."""
    return max(hi[i, 0] - lo[i, 0], floor) * max(hi[i, 1] - lo[i, 1], floor) * max(hi[i, 2] - lo[i, 2], floor)


@numba.njit(cache=True, nogil=True)  # long: the cut search over axes and positions in one compiled pass
def cut_kernel(
    local: NDArray[np.float64],
    orders: NDArray[np.intp],
    min_count: int,
    floor: float,
    min_extent: float,
    bins: int,
    split_ratio: float,
    gain3: float,
    ratio3: float,
) -> tuple[float, int, float, float, int]:
    """Kernel of :func:`best_cut` (callable from compiled code: perception.cut_tree): (volume, axis, first threshold, second threshold, thresholds).
    ``orders`` (3, n): the points' order along each axis (any order among equal coordinates gives
    the same result: a cut never separates equal coordinates)."""
    n = local.shape[0]
    best, best_ax, best_t = np.inf, -1, 0.0
    if n < 2 * min_count:
        return best, best_ax, best_t, 0.0, 0
    b3, b3_ax, b3_t1, b3_t2 = np.inf, -1, 0.0, 0.0
    s = np.empty((n, 3))
    left = np.empty(n)  # box volume of s[: i + 1]
    right = np.empty(n)  # box volume of s[i:]
    whole = 0.0
    for ax in range(3):
        order = orders[ax]
        for i in range(n):
            for d in range(3):
                s[i, d] = local[order[i], d]
        # prefix and suffix extents, running (as _box of their rows: the same products)
        x0 = x1 = s[0, 0]
        y0 = y1 = s[0, 1]
        z0 = z1 = s[0, 2]
        for i in range(n):
            x0, x1 = min(x0, s[i, 0]), max(x1, s[i, 0])
            y0, y1 = min(y0, s[i, 1]), max(y1, s[i, 1])
            z0, z1 = min(z0, s[i, 2]), max(z1, s[i, 2])
            left[i] = max(x1 - x0, floor) * max(y1 - y0, floor) * max(z1 - z0, floor)
        x0 = x1 = s[n - 1, 0]
        y0 = y1 = s[n - 1, 1]
        z0 = z1 = s[n - 1, 2]
        for i in range(n - 1, -1, -1):
            x0, x1 = min(x0, s[i, 0]), max(x1, s[i, 0])
            y0, y1 = min(y0, s[i, 1]), max(y1, s[i, 1])
            z0, z1 = min(z0, s[i, 2]), max(z1, s[i, 2])
            right[i] = max(x1 - x0, floor) * max(y1 - y0, floor) * max(z1 - z0, floor)
        whole = left[n - 1]
        a0, a1 = s[0, ax], s[n - 1, ax]
        # two pieces: the left holds s[: i + 1]; each side needs enough points and extent
        for i in range(min_count - 1, n - min_count):
            if not s[i, ax] < s[i + 1, ax]:
                continue
            total = left[i] + right[i + 1]
            thin = s[i, ax] - a0 < min_extent or a1 - s[i + 1, ax] < min_extent
            if thin and not total < ratio3 * whole:
                continue  # a thin piece only for a strong gain (a bin's wall, seen edge-on)
            if total < best:
                best, best_ax, best_t = total, ax, 0.5 * (s[i, ax] + s[i + 1, ax])
        if ax != 2 or bins < 3 or n < 3 * min_count or best < split_ratio * whole:
            continue  # three pieces only stacked (base, pole, shade); not needed when two do
        # three pieces: cuts at ``bins`` evenly spaced positions (not quantiles, so that a flat
        # face full of equal coordinates cannot hide a cut); the middle piece's box from per-bin
        # extents, all (first, second) cut pairs
        span = a1 - a0
        if span <= 0:
            continue
        edges = np.empty(bins + 1, dtype=np.int64)
        edges[0] = 0
        nb = 1
        p = 0
        for k in range(1, bins):
            v = a0 + span * k / bins
            while p < n and s[p, ax] < v:  # searchsorted, side="left"
                p += 1
            if 0 < p < n and p != edges[nb - 1]:
                edges[nb] = p
                nb += 1
        edges[nb] = n
        if nb < 3:
            continue
        blo = np.empty((nb, 3))
        bhi = np.empty((nb, 3))
        for b in range(nb):
            for d in range(3):
                blo[b, d] = np.inf
                bhi[b, d] = -np.inf
            for i in range(edges[b], edges[b + 1]):
                for d in range(3):
                    blo[b, d] = min(blo[b, d], s[i, d])
                    bhi[b, d] = max(bhi[b, d], s[i, d])
        mlo = np.empty((1, 3))
        mhi = np.empty((1, 3))
        for bi in range(1, nb - 1):  # left [0, ci), middle [ci, cj), right [cj, n)
            ci = edges[bi]
            for d in range(3):
                mlo[0, d] = np.inf
                mhi[0, d] = -np.inf
            for bj in range(bi + 1, nb):
                for d in range(3):  # the middle piece grows by bin bj - 1
                    mlo[0, d] = min(mlo[0, d], blo[bj - 1, d])
                    mhi[0, d] = max(mhi[0, d], bhi[bj - 1, d])
                cj = edges[bj]
                if ci < min_count or cj - ci < min_count or n - cj < min_count:
                    continue
                if (
                    s[ci - 1, ax] - a0 < min_extent
                    or s[cj - 1, ax] - s[ci, ax] < min_extent
                    or a1 - s[cj, ax] < min_extent
                ):
                    continue
                total = left[ci - 1] + _box(mlo, mhi, 0, floor) + right[cj]
                if total < b3:
                    b3, b3_ax = total, ax
                    b3_t1 = 0.5 * (s[ci - 1, ax] + s[ci, ax])
                    b3_t2 = 0.5 * (s[cj - 1, ax] + s[cj, ax])
    # three pieces only for a strong gain: they also fit the shell-and-shadow point sets of plain
    # boxes and cans a little better than one box, and fewer, larger parts are preferred
    if b3 < gain3 * best and b3 < ratio3 * whole:
        return b3, b3_ax, b3_t1, b3_t2, 2
    if (
        bins >= 3
        and n >= 4 * min_count
        and not best < split_ratio * whole
        and hollow(local, HOLLOW_CELLS, HOLLOW_SPAN)
    ):
        for ax in range(2):  # a ring or a U in plan (perception.hollow), held to the same strong gain
            v, t1, t2 = hollow_cut(local, orders, ax, min_count, floor, HOLLOW_BINS)
            if v < b3:
                b3, b3_ax, b3_t1, b3_t2 = v, ax, t1, t2
        if b3 < ratio3 * whole:
            return b3, b3_ax, b3_t1, b3_t2, 2
    return best, best_ax, best_t, 0.0, 0 if best_ax < 0 else 1


def best_cut(
    local: NDArray[np.float64],
    min_count: int,
    floor: float,
    min_extent: float = 0.0,
    bins: int = 32,
    split_ratio: float = 0.7,
    orders: NDArray[np.intp] | None = None,
) -> tuple[float, int, tuple[float, ...]]:
    """The cut of a part (in its frame) along one axis into two or three pieces minimising the
    pieces' total box volume: (total volume, axis, thresholds). Two pieces: every split point of
    the sorted coordinates; three pieces, along z only (a lamp: base, pole, shade; no single cut
    helps there): pairs of ``bins`` evenly spaced positions, tried when two pieces save less than
    ``split_ratio`` and taken when 15 % better than two and under half the part's box. Each piece
    keeps ``min_count`` points and ``min_extent`` metres along the axis (a thinner piece, a wall
    seen edge-on, only when the cut halves the box); a ring or a U in plan, wider than
    ``HOLLOW_SPAN``, is cut into its sides (:mod:`perception.hollow`); volume is inf when no cut
    qualifies. O(n log n + bins^2) per axis (numba: it runs once per tree node, on a few hundred
    points, where numpy's per-call overhead dominated). ``orders``: the points' order along each
    axis (3, n), if known (a piece's, from its parent's)."""
    local = np.ascontiguousarray(local, dtype=np.float64)
    if orders is None:
        orders = np.argsort(local.T, axis=1)  # numpy's SIMD sort beats numba's several times
    v, ax, t1, t2, k = cut_kernel(
        local,
        orders,
        int(min_count),
        float(floor),
        float(min_extent),
        int(bins),
        float(split_ratio),
        THREE_PIECE_GAIN,
        THREE_PIECE_RATIO,
    )
    return float(v), int(ax), (t1, t2)[:k]
