"""The cut tree of :mod:`perception.tree` grown and walked in compiled code: one call grows it, one
routes every point (the fit's per-object work without Python between the nodes).

The same tree, step for step, as :func:`perception.tree.grow_tree` and :func:`perception.tree.route`
(the reference, kept for the tests): the root is oriented by the minimum-area rectangle around the
sample's footprint, every piece keeps the root's frame (so its sort orders are its parent's,
restricted), each step cuts the leaf whose best cut (:func:`perception.cuts.cut_kernel`) saves the
most box volume (ties: the last such leaf) while the cut qualifies (:func:`perception.cuts.qualifies`),
a three-piece cut that would exceed ``max_parts`` is searched again as two pieces. A node is a
row of flat arrays: its cut (axis, thresholds) and its first child (children are consecutive rows).
Routing evaluates each point's coordinates in the root frame once, with the arithmetic of
:func:`perception.tree._partition`, and walks it down: each point lands in exactly one leaf, so
containment (over every point of each leaf) covers every point.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numpy.typing import NDArray

from perception.cuts import THREE_PIECE_GAIN, THREE_PIECE_RATIO, cut_kernel, qualifies
from perception.tree import axis_value, suborders

CUT_BINS = 32  # evenly spaced positions of the three-piece search (perception.cuts.best_cut's default)


@numba.njit(cache=True, nogil=True, inline="always")
def _box(local: NDArray[np.float64], orders: NDArray[np.intp], floor: float) -> float:
    """Box volume of a node from its sort orders (first and last along each axis), sides >= floor."""
    n = orders.shape[1]
    v = max(local[orders[0, n - 1], 0] - local[orders[0, 0], 0], floor)
    v *= max(local[orders[1, n - 1], 1] - local[orders[1, 0], 1], floor)
    return v * max(local[orders[2, n - 1], 2] - local[orders[2, 0], 2], floor)


@numba.njit(cache=True, nogil=True)
def _search(
    local: NDArray[np.float64],
    orders: NDArray[np.intp],
    k: int,
    bins: int,
    min_count: int,
    floor: float,
    min_extent: float,
    split_ratio: float,
    cutv: NDArray[np.float64],
    info: NDArray[np.int64],
    thr: NDArray[np.float64],
) -> None:
    """Node ``k``'s best cut (perception.cuts.cut_kernel) into its rows of the node arrays."""
    v, ax, t1, t2, nt = cut_kernel(
        local, orders, min_count, floor, min_extent, bins, split_ratio, THREE_PIECE_GAIN, THREE_PIECE_RATIO
    )
    cutv[k], info[k, 0], info[k, 1], thr[k, 0], thr[k, 1] = v, ax, nt, t1, t2


# long: the greedy growth of perception.tree.grow_tree over flat node arrays, in one compiled call
@numba.njit(cache=True, nogil=True)
def grow(
    local: NDArray[np.float64],
    orders: NDArray[np.intp],
    min_count: int,
    max_parts: int,
    floor: float,
    min_extent: float,
    split_ratio: float,
) -> tuple[NDArray[np.int64], NDArray[np.float64], NDArray[np.int64], float]:
    """The tree over the sample ``local`` (n, 3, the root's frame) with its sort orders (3, n).
    Returns per node (axis, thresholds count, first child, children count) (m, 4), thresholds (m,
    2), the leaves in depth-first order (the order of :func:`perception.tree.route`), and the root's
    box volume."""
    cap = 3 * max_parts + 1
    info = np.zeros((cap, 4), dtype=np.int64)
    thr = np.zeros((cap, 2))
    box = np.zeros(cap)
    cutv = np.full(cap, np.inf)
    locs = [local]
    ords = [orders]
    nodes = 1
    box[0] = _box(local, orders, floor)
    _search(local, orders, 0, CUT_BINS, min_count, floor, min_extent, split_ratio, cutv, info, thr)
    leaves = np.empty(max_parts + 2, dtype=np.int64)
    leaves[0] = 0
    nl = 1
    while nl < max_parts:
        best, bk = -np.inf, -1
        for k in range(nl):  # the largest saving; max over (saving, k): the last among equals
            nd = leaves[k]
            if qualifies(cutv[nd], box[nd], split_ratio) and box[nd] - cutv[nd] >= best:
                best, bk = box[nd] - cutv[nd], k
        if bk < 0:
            break
        nd = leaves[bk]
        nt = info[nd, 1]
        if nl + nt > max_parts:  # a three-piece cut would exceed the count: two pieces then
            _search(locs[nd], ords[nd], nd, 0, min_count, floor, min_extent, split_ratio, cutv, info, thr)
            continue
        ax = info[nd, 0]
        loc = locs[nd]
        n = loc.shape[0]
        piece = np.empty(n, dtype=np.int64)
        for i in range(n):  # the number of thresholds below (perception.tree._pieces)
            j = 0
            while j < nt and thr[nd, j] < loc[i, ax]:
                j += 1
            piece[i] = j
        for j in range(bk, nl - 1):  # the leaf leaves the list, its pieces join at the end
            leaves[j] = leaves[j + 1]
        nl -= 1
        info[nd, 2], info[nd, 3] = nodes, nt + 1
        for j in range(nt + 1):
            keep = piece == j
            locs.append(loc[keep])
            ords.append(suborders(ords[nd], keep))
            box[nodes] = _box(locs[nodes], ords[nodes], floor)
            _search(
                locs[nodes],
                ords[nodes],
                nodes,
                CUT_BINS,
                min_count,
                floor,
                min_extent,
                split_ratio,
                cutv,
                info,
                thr,
            )
            leaves[nl] = nodes
            nl += 1
            nodes += 1
    order = np.empty(nl, dtype=np.int64)  # depth first, children in order
    stack = np.empty(cap, dtype=np.int64)
    stack[0] = 0
    top, m = 1, 0
    while top:
        top -= 1
        nd = stack[top]
        if info[nd, 3] == 0:
            order[m] = nd
            m += 1
            continue
        for j in range(info[nd, 3] - 1, -1, -1):
            stack[top] = info[nd, 2] + j
            top += 1
    return info[:nodes], thr[:nodes], order, box[0]


@numba.njit(cache=True, nogil=True)
def route_all(
    points: NDArray[np.floating],
    yaw: float,
    info: NDArray[np.int64],
    thr: NDArray[np.float64],
    order: NDArray[np.int64],
) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
    """Every one of ``points`` (n, 3) down the cuts to its leaf: the ids grouped by leaf (in the
    order ``order``, increasing within a leaf) and the leaves' bounds (len(order) + 1)."""
    n = points.shape[0]
    if info.shape[0] == 1:  # not split: every point in the one leaf
        return np.arange(n), np.array([0, n], dtype=np.intp)
    c, s = math.cos(yaw), math.sin(yaw)
    rank = np.full(info.shape[0], -1, dtype=np.int64)
    for k in range(len(order)):
        rank[order[k]] = k
    leaf = np.empty(n, dtype=np.int64)
    bounds = np.zeros(len(order) + 1, dtype=np.intp)
    for i in range(n):
        nd = 0
        while info[nd, 3]:
            ax, nt = info[nd, 0], info[nd, 1]
            v = axis_value(points, i, ax, c, s)
            j = 0
            while j < nt and thr[nd, j] < v:
                j += 1
            nd = info[nd, 2] + j
        leaf[i] = rank[nd]
        bounds[rank[nd] + 1] += 1
    for k in range(len(order)):
        bounds[k + 1] += bounds[k]
    pos = bounds[:-1].copy()
    out = np.empty(n, dtype=np.intp)
    for i in range(n):
        out[pos[leaf[i]]] = i
        pos[leaf[i]] += 1
    return out, bounds


@numba.njit(cache=True, nogil=True)
def _packed(local: NDArray[np.float64], bits: int) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Per axis, each coordinate's order-preserving integer key (the float's bits, the negative
    ones' magnitude bits flipped: signed integer order is then the floats' order) and the key with
    its low ``bits`` replaced by the row index (3, n): sorting those sorts by the key's high bits."""
    n = local.shape[0]
    keys = np.empty((3, n), dtype=np.int64)
    packed = np.empty((3, n), dtype=np.int64)
    flat = local.reshape(-1).view(np.int64)
    low = (np.int64(1) << bits) - 1
    for i in range(n):
        for d in range(3):
            k = flat[3 * i + d]
            if k < 0:
                k ^= np.int64(0x7FFFFFFFFFFFFFFF)
            keys[d, i] = k
            packed[d, i] = (k & ~low) | i
    return keys, packed


@numba.njit(cache=True, nogil=True)
def _unpacked(packed: NDArray[np.int64], keys: NDArray[np.int64], bits: int) -> NDArray[np.intp]:
    """The row order of sorted ``packed`` keys, put in order of the full keys where only their
    dropped low bits differ (insertion: such rows are next to each other, and rare)."""
    low = (np.int64(1) << bits) - 1
    n = keys.shape[1]
    out = np.empty((3, n), dtype=np.intp)
    for d in range(3):
        for i in range(n):
            j = packed[d, i] & low
            p = i
            while p > 0 and keys[d, out[d, p - 1]] > keys[d, j]:
                out[d, p] = out[d, p - 1]
                p -= 1
            out[d, p] = j
    return out


def sort_orders(local: NDArray[np.float64]) -> NDArray[np.intp]:
    """The rows' order along each axis (3, n) of ``local`` (n, 3, float64, C order), as
    ``np.argsort(local.T, axis=1)`` up to the order among equal coordinates (which no cut depends
    on): numpy's integer sort of the keys with the row in their low bits, about twice as fast."""
    bits = max(1, (len(local) - 1).bit_length())
    keys, packed = _packed(np.ascontiguousarray(local, dtype=np.float64), bits)
    packed.sort(axis=1)
    return _unpacked(packed, keys, bits)


def split_and_route(
    local: NDArray[np.float64],
    yaw: float,
    points: NDArray[np.floating],
    min_count: int,
    max_parts: int,
    floor: float,
    min_extent: float,
    split_ratio: float,
) -> tuple[NDArray[np.intp], NDArray[np.intp], float]:
    """The tree over the cut search's sample ``local`` (its root frame, rotated by ``yaw``) and
    every one of ``points`` routed down it: (ids grouped by leaf, the leaves' bounds, the root's
    box volume). The root's sort orders: :func:`sort_orders`."""
    local = np.ascontiguousarray(local, dtype=np.float64)  # (grow's node list holds C-order arrays)
    orders = sort_orders(local)
    info, thr, order, box = grow(local, orders, min_count, max_parts, floor, min_extent, split_ratio)
    grouped, bounds = route_all(points, yaw, info, thr, order)
    return grouped, bounds, float(box)
