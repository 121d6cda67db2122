"""Components split where their footprint on the table falls apart (docs/perception.md, stage 3).

Objects that touch in the image only through perspective (a bowl in front of a drill) stand
apart on the table; objects that really touch stay together (the fitter splits them). A
component's points (table frame) fall into ``cell``-sized table cells; a cell is occupied by at
least ``CELL_POINTS`` of its core points (not flying pixels: a stray pixel in a gap is not a
surface, and every real face projects densely, a face seen edge-on into a thin row of cells); the
8-connected groups of occupied cells are its pieces, so a 2 cm free gap between neighbours is
never bridged by stray points. Numba kernels: one pass for the cells, a flood fill for the groups,
one pass to regroup; :func:`split_components` splits every component of a frame in one call.
"""

from __future__ import annotations

import numba
import numpy as np
from numpy.typing import NDArray

from perception.group_stats import stats

CELL_POINTS = 3  # points that make a table cell part of a footprint (split_footprint)


@numba.njit(cache=True, nogil=True)  # long: cells, their 8-connected groups and the regrouping, one pass each
def _footprint(
    pts: NDArray[np.floating],
    start: int,
    n: int,
    codes: NDArray[np.uint8],
    order: NDArray[np.intp],
    core_code: int,
    box: NDArray[np.floating],
    cell: float,
    need: int,
    min_points: int,
    max_cells: int,
) -> NDArray[np.int32]:
    """Kernel of :func:`split_footprint` for the points ``pts[start:start + n]`` (>= 2 columns;
    the whole array is passed, not a slice: numba reads a sliced one several times slower); point
    ``k`` is core when ``codes[order[start + k]]`` is ``core_code`` (read where it is counted:
    no array of the flags). ``box``: their lowest and highest x, y (4,), in their own dtype (the
    cells are computed as from the points' own minimum: the same rounding)."""
    lab = np.zeros(n, dtype=np.int32)
    if n == 0:
        return lab
    x0, y0, x1, y1 = box[0], box[1], box[2], box[3]
    inv = 1.0 / cell
    nx = int((x1 - x0) * inv) + 1  # >= 0: truncation is the floor
    ny = int((y1 - y0) * inv) + 1
    if nx * ny > max_cells:  # absurdly spread (noise): leave it whole
        return lab
    flat = np.empty(n, dtype=np.int64)
    grid = np.zeros(nx * ny, dtype=np.int32)  # core points per cell (saturating), then group ids
    for k in range(n):
        c = int((pts[start + k, 0] - x0) * inv) * ny + int((pts[start + k, 1] - y0) * inv)
        flat[k] = c
        if grid[c] < need and codes[order[start + k]] == core_code:
            grid[c] += 1
    for q in range(nx * ny):
        grid[q] = -1 if grid[q] >= need else 0  # -1: occupied, not grouped yet
    n_groups = 0
    stack = np.empty(nx * ny, dtype=np.int64)
    for q in range(nx * ny):  # 8-connected groups, numbered in raster order of their first cell
        if grid[q] != -1:
            continue
        n_groups += 1
        grid[q] = n_groups
        top = 1
        stack[0] = q
        while top > 0:
            top -= 1
            c = stack[top]
            ci, cj = c // ny, c % ny
            for a in range(max(ci - 1, 0), min(ci + 2, nx)):
                for b in range(max(cj - 1, 0), min(cj + 2, ny)):
                    if grid[a * ny + b] == -1:
                        grid[a * ny + b] = n_groups
                        stack[top] = a * ny + b
                        top += 1
    if n_groups <= 1:
        return np.zeros(n, dtype=np.int32)
    counts = np.zeros(n_groups + 1, dtype=np.int64)
    for k in range(n):
        g = grid[flat[k]]
        if g == 0:  # an unoccupied cell: the highest group of the 3x3 cells about it (0: none)
            ci, cj = flat[k] // ny, flat[k] % ny
            for a in range(max(ci - 1, 0), min(ci + 2, nx)):
                for b in range(max(cj - 1, 0), min(cj + 2, ny)):
                    g = max(g, grid[a * ny + b])
        lab[k] = g
        if g > 0:
            counts[g] += 1
    largest = 1
    for g in range(1, n_groups + 1):
        if counts[g] > counts[largest]:
            largest = g
    if counts[largest] < min_points:
        return np.zeros(n, dtype=np.int32)
    remap = np.zeros(n_groups + 1, dtype=np.int32)
    m = 0
    for g in range(1, n_groups + 1):
        if counts[g] >= min_points:
            remap[g] = m
            m += 1
    for g in range(1, n_groups + 1):
        if counts[g] < min_points:
            remap[g] = remap[largest]
    remap[0] = remap[largest]
    for k in range(n):
        lab[k] = remap[lab[k]]
    return lab


def split_footprint(
    xy: NDArray[np.floating], cell: float, min_points: int, core: NDArray[np.bool_] | None = None
) -> NDArray[np.int32]:
    """Split one component by its footprint on the table: labels (k,) 0.. of the 8-connected
    groups of ``cell``-sized table cells occupied by ``CELL_POINTS`` of the ``core`` points (default
    all) under the points (k, >= 2; x and y used), table frame, metres.

    Objects that touch in the image only through perspective (a bowl in front of a drill) stand
    apart on the table; objects that really touch stay together (the fitter splits them). The
    non-core points (flying pixels attached to the component) and stray points do not occupy
    cells, so they cannot bridge a gap; each takes the group of an occupied cell next to its own
    (the highest numbered), else the largest group.
    Groups with fewer than ``min_points`` points join the largest group (no point is dropped).
    One compiled pass per step (cells, groups by a flood fill, regrouping): no image library
    call, no temporary the size of the points beyond the labels."""
    # a cell is occupied by at least CELL_POINTS core points: a stray flying pixel in a gap is not
    # a surface (every real face projects densely: a face seen edge-on falls into a thin row of cells)
    flags = np.ones(len(xy), np.uint8) if core is None else np.ascontiguousarray(core, dtype=np.uint8)
    ids = np.arange(len(xy), dtype=np.intp)
    box = np.r_[xy[:, :2].min(axis=0), xy[:, :2].max(axis=0)] if len(xy) else np.zeros(4, xy.dtype)
    args = (flags, ids, 1, box.astype(xy.dtype), float(cell), CELL_POINTS, int(min_points), 4_000_000)
    return _footprint(xy, 0, len(xy), *args)


@numba.njit(cache=True, nogil=True)  # long: the footprint split of every component in one call
def _split_all(
    pts: NDArray[np.float32],
    order: NDArray[np.intp],
    codes: NDArray[np.uint8],
    core_code: int,
    starts: NDArray[np.intp],
    ends: NDArray[np.intp],
    boxes: NDArray[np.float32],
    cell: float,
    min_points: int,
) -> NDArray[np.intp]:
    """Kernel of :func:`split_components`."""
    cuts = np.empty(len(pts), dtype=np.intp)
    n_cuts = 0
    for g in range(len(starts)):
        a, b = starts[g], ends[g]
        lab = _footprint(
            pts, a, b - a, codes, order, core_code, boxes[g], cell, CELL_POINTS, min_points, 4_000_000
        )
        m = lab.max() + 1
        if m <= 1:
            continue
        first = np.zeros(m + 1, dtype=np.int64)  # a stable counting sort by group
        for k in range(b - a):
            first[lab[k] + 1] += 1
        for q in range(m):
            first[q + 1] += first[q]
        old_pts = pts[a:b].copy()
        old_order = order[a:b].copy()
        for k in range(b - a):
            t = a + first[lab[k]]
            first[lab[k]] += 1
            order[t] = old_order[k]
            for d in range(3):
                pts[t, d] = old_pts[k, d]
        for q in range(m - 1):  # first[q] is now the end of group q
            cuts[n_cuts] = a + first[q]
            n_cuts += 1
    return cuts[:n_cuts].copy()


def split_components(
    pts: NDArray[np.float32],
    order: NDArray[np.intp],
    codes: NDArray[np.uint8],
    core_code: int,
    starts: NDArray[np.intp],
    ends: NDArray[np.intp],
    cell: float,
    min_points: int,
    lo: NDArray[np.floating] | None = None,
    hi: NDArray[np.floating] | None = None,
) -> NDArray[np.intp]:
    """:func:`split_footprint` for every component ``pts[a:b]`` (table frame; ``a``, ``b`` from
    ``starts``, ``ends``; its flat pixel indices ``order[a:b]``, the core points those whose
    ``codes`` are ``core_code``), in one compiled call: a component that splits is sorted in
    place (``pts`` and ``order``, stably by group). ``lo``, ``hi``: the components' lowest and
    highest coordinates (k, >= 2) when known (:func:`perception.group_stats.stats`: one pass less), else
    computed. Returns where its groups after the first start (increasing)."""
    if lo is None or hi is None:
        lo, hi, _ = stats(pts, np.asarray(starts, dtype=np.intp), np.asarray(ends, dtype=np.intp))
    boxes = np.ascontiguousarray(np.c_[lo[:, :2], hi[:, :2]], dtype=pts.dtype).reshape(-1, 4)
    return _split_all(
        pts,
        order,
        codes.reshape(-1),
        int(core_code),
        np.ascontiguousarray(starts, dtype=np.intp),
        np.ascontiguousarray(ends, dtype=np.intp),
        boxes,
        float(cell),
        int(min_points),
    )
