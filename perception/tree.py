"""The cut tree of :mod:`perception.fit`: a part split greedily into pieces, and every point routed
to its piece.

The tree grows on a sample of the object's points (and virtual points), in table coordinates: the
root is oriented by the minimum-area rectangle around the sample's footprint; each step takes the
leaf whose best cut (:func:`perception.cuts.best_cut`: two pieces on any axis, three stacked on z)
saves the most box volume, when its pieces' boxes take less than ``split_ratio`` of its own or it
saves ``perception.cuts.SAVING`` (:func:`perception.cuts.qualifies`), until ``max_parts`` leaves. A piece keeps its parent's frame, so its sort orders carry over (no sort
per node); each final part tries its own footprint's orientation too (perception.fit). Then every
point goes down the cuts (:func:`route`) with the same arithmetic as the search, so each lands in
exactly one leaf.

The fit runs its compiled twin (:mod:`perception.cut_tree`: the same tree, one call to grow it and
one to route); this one is the reference the tests hold it to.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np
from numpy.typing import NDArray

from perception.cuts import best_cut, box_volume, qualifies
from perception.hulls import footprint_yaw
from perception.scaling import yawed

FOOTPRINT_CELL = 0.002  # m: column width of the footprint hulls that orient the cut search


@dataclass(frozen=True)
class Splitting:
    """When to cut (metres): see the module docstring and :class:`perception.fit.FitConfig`."""

    min_count: int  # points of the sample each piece keeps at least
    max_parts: int
    floor: float  # box sides count at least this
    min_extent: float  # each piece spans at least this along the cut axis
    split_ratio: float


def _local(points: NDArray[np.floating], yaw: float) -> NDArray[np.float64]:
    """Points (k, 3) in a frame rotated by ``yaw`` about z."""
    return yawed(points, yaw)[0]


@dataclass
class _Node:
    idx: NDArray[np.intp]  # search-sample indices in this part
    yaw: float
    box: float
    cut: tuple[float, int, tuple[float, ...]]
    local: NDArray[np.float64]  # the part's search points in its frame (rotated by yaw)
    orders: NDArray[np.intp]  # (3, n): their order along each axis
    children: list[_Node] | None = None


def _node(
    idx: NDArray[np.intp],
    yaw: float,
    local: NDArray[np.float64],
    orders: NDArray[np.intp],
    split: Splitting,
) -> _Node:
    # the box from the sort orders (first and last along each axis): no reductions over the points
    axes = np.arange(3)
    lo, hi = local[orders[:, 0], axes], local[orders[:, -1], axes]
    cut = best_cut(
        local, split.min_count, split.floor, split.min_extent, split_ratio=split.split_ratio, orders=orders
    )
    return _Node(idx, yaw, box_volume(lo, hi, split.floor), cut, local, orders)


def _make_node(search: NDArray[np.float64], idx: NDArray[np.intp], split: Splitting) -> _Node:
    """The root: oriented by the minimum-area rectangle around its footprint."""
    pts = search[idx]
    yaw = footprint_yaw(pts, FOOTPRINT_CELL)
    local = yawed(pts, yaw)[0]
    return _node(idx, yaw, local, np.argsort(local.T, axis=1), split)


@numba.njit(cache=True, nogil=True)
def suborders(orders: NDArray[np.intp], keep: NDArray[np.bool_]) -> NDArray[np.intp]:
    """The orders (3, n) restricted to the rows where ``keep``, renumbered 0..k-1 (O(n), no sort)."""
    n = len(keep)
    new = np.full(n, -1, dtype=np.intp)
    k = 0
    for i in range(n):
        if keep[i]:
            new[i] = k
            k += 1
    out = np.empty((3, k), dtype=np.intp)
    for ax in range(3):
        m = 0
        for q in range(n):
            j = new[orders[ax, q]]
            if j >= 0:
                out[ax, m] = j
                m += 1
    return out


def _child(parent: _Node, keep: NDArray[np.bool_], split: Splitting) -> _Node:
    """A piece of ``parent``, in its frame (its yaw; each final part also tries its own footprint's)
    so that the sort orders carry over."""
    return _node(parent.idx[keep], parent.yaw, parent.local[keep], suborders(parent.orders, keep), split)


def _pieces(local_axis: NDArray[np.float64], thresholds: tuple[float, ...]) -> NDArray[np.intp]:
    """Index of the piece (0, 1, 2) each coordinate falls in."""
    return np.searchsorted(np.asarray(thresholds), local_axis, side="left")


@numba.njit(cache=True, nogil=True, inline="always")
def axis_value(points: NDArray[np.floating], i: int, ax: int, c: float, s: float) -> float:
    """Coordinate ``ax`` of point ``i`` in the frame rotated about z by the yaw of cosine ``c`` and
    sine ``s`` (the arithmetic of :func:`perception.scaling.yawed`): where the cuts route it."""
    if ax == 0:
        return points[i, 0] * c + points[i, 1] * s
    if ax == 1:
        return -points[i, 0] * s + points[i, 1] * c
    return points[i, 2]


@numba.njit(cache=True, nogil=True)
def _partition(
    points: NDArray[np.floating], ids: NDArray[np.intp], yaw: float, ax: int, thresholds: NDArray[np.float64]
) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
    """``ids`` reordered by piece (stable) and the pieces' slice bounds: the piece of a point is the
    number of thresholds below its coordinate along ``ax`` of the frame rotated by ``yaw`` (the
    same arithmetic as :func:`_local` and :func:`_pieces`)."""
    c, s = math.cos(yaw), math.sin(yaw)
    n, nt = len(ids), len(thresholds)
    piece = np.empty(n, dtype=np.int64)
    bounds = np.zeros(nt + 2, dtype=np.intp)
    for q in range(n):
        v = axis_value(points, ids[q], ax, c, s)
        k = 0
        while k < nt and thresholds[k] < v:
            k += 1
        piece[q] = k
        bounds[k + 1] += 1
    for k in range(nt + 1):
        bounds[k + 1] += bounds[k]
    pos = bounds[:-1].copy()
    out = np.empty(n, dtype=np.intp)
    for q in range(n):
        out[pos[piece[q]]] = ids[q]
        pos[piece[q]] += 1
    return out, bounds


def _route(
    node: _Node,
    points: NDArray[np.floating],
    ids: NDArray[np.intp],
    out: list[tuple[_Node, NDArray[np.intp]]],
) -> None:
    """Every point down the cuts of the tree to its leaf: (leaf, ids in increasing order)."""
    if node.children is None:
        out.append((node, ids))
        return
    _, ax, thr = node.cut
    order, bounds = _partition(points, ids, node.yaw, ax, np.asarray(thr, dtype=np.float64))
    for k, child in enumerate(node.children):
        _route(child, points, order[bounds[k] : bounds[k + 1]], out)


def grow_tree(search: NDArray[np.float64], split: Splitting) -> _Node:
    """The tree over the sample ``search`` (k, 3), grown greedily (module docstring)."""
    root = _make_node(search, np.arange(len(search)), split)
    leaves = [root]
    while len(leaves) < split.max_parts:
        # the leaf whose best cut saves the most volume, if it saves enough
        gains = [
            (lf.box - lf.cut[0], k)
            for k, lf in enumerate(leaves)
            if qualifies(lf.cut[0], lf.box, split.split_ratio)
        ]
        if not gains:
            break
        _, k = max(gains)
        if len(leaves) + len(leaves[k].cut[2]) > split.max_parts:  # a three-piece cut would exceed the count
            leaves[k].cut = best_cut(
                leaves[k].local,
                split.min_count,
                split.floor,
                split.min_extent,
                bins=0,
                orders=leaves[k].orders,
            )
            continue
        leaf = leaves.pop(k)
        _, ax, thr = leaf.cut
        piece = _pieces(leaf.local[:, ax], thr)
        leaf.children = [_child(leaf, piece == j, split) for j in range(len(thr) + 1)]
        leaves += leaf.children
    return root


def route(root: _Node, points: NDArray[np.floating]) -> list[tuple[_Node, NDArray[np.intp]]]:
    """Every one of ``points`` (n, 3) down the cuts to its leaf: (leaf, ids in increasing order)."""
    out: list[tuple[_Node, NDArray[np.intp]]] = []
    _route(root, points, np.arange(len(points)), out)
    return out
