"""The table's visible region: the inlier patches of the support plane that are one surface.

Things standing on a table split its visible part into patches: a heap in a bin leaves the floor
seen in two or three pieces around it, a crowded table in many. Each patch is within the inlier
band of the plane, but a coplanar surface elsewhere (a second table, a chair seat) is too. The
rule: the patch with the most pixels is the table, and another patch is part of it when it has at
least ``JOIN_FRACTION`` of that patch's pixels and the two are connected through pixels *on or
above* the plane (the band or higher) without crossing a depth jump. What stands on a table joins
its patches (a bin's floor runs up into its walls, which ring the heap); a separate surface is
reached from the table only across what lies below the plane (the floor seen past the table's
edge), across nothing (invalid depth), or across an occluding edge (a chair seat seen past a tall
can on the table). The region's hull gives the slab and the rectangle inside which a point within
the support tolerance is support (perception.classify); every support point is inside the slab,
an obstacle, so a patch joined wrongly only over-covers, and a patch left out stays an obstacle of
its own.
"""

from __future__ import annotations

import numba
import numpy as np
from numpy.typing import NDArray

JOIN_FRACTION = 0.02  # a patch with this fraction of the largest patch's pixels may join it
BELOW, ON, ABOVE, EDGE = 0, 1, 2, 3  # plane_sides' codes (BELOW also for an invalid pixel; EDGE: mark_edges)
# m, and per m of depth: a depth step this large is an occluding edge. Coarser than the
# segmentation's 1 cm + 2 % (perception.segment): its neighbours are adjacent pixels, the region
# grid's are 2 or 3 pixels apart
JUMP, JUMP_RELATIVE = 0.02, 0.02


@numba.njit(cache=True, nogil=True)
def _plane_sides(
    z: NDArray[np.float32],
    valid: NDArray[np.bool_],
    fu: NDArray[np.float32],
    fv: NDArray[np.float32],
    g: int,
    n: NDArray[np.float32],
    offset: np.float32,
    thr: np.float32,
) -> NDArray[np.uint8]:
    h, w = (z.shape[0] + g - 1) // g, (z.shape[1] + g - 1) // g
    out = np.empty((h, w), dtype=np.uint8)
    col = np.empty(w, dtype=np.float32)
    for j in range(w):
        col[j] = n[0] * fu[j * g] + n[2]
    for i in range(h):
        r = n[1] * fv[i * g]
        for j in range(w):  # Plane.height_grid's float32 operations, in its order
            hgt = (r + col[j]) * z[i * g, j * g] + offset
            on, above = abs(hgt) < thr, hgt >= thr  # ON, ABOVE or BELOW without a branch
            out[i, j] = (np.uint8(on) + np.uint8(2) * np.uint8(above)) * np.uint8(valid[i * g, j * g])
    return out


def plane_sides(
    z: NDArray[np.float32],
    valid: NDArray[np.bool_],
    fu: NDArray[np.float32],
    fv: NDArray[np.float32],
    g: int,
    normal: NDArray[np.float64],
    offset: float,
    threshold: float,
) -> NDArray[np.uint8]:
    """Per valid pixel of every ``g``-th row and column of the grid depth ``z``: ON within
    ``threshold`` metres of the plane ``normal . x + offset = 0`` (its height as
    :meth:`perception.table.Plane.height_grid` computes it, in float32), ABOVE higher, BELOW lower
    or invalid (uint8): one compiled pass."""
    n = np.asarray(normal).astype(np.float32)
    return _plane_sides(z, valid, fu, fv, int(g), n, np.float32(offset), np.float32(threshold))


@numba.njit(cache=True, nogil=True, inline="always")
def _edge(sides: NDArray[np.uint8], i: int, j: int, a: int, b: int, d: float, e: float) -> None:
    """Mark ABOVE pixels (i, j) and (a, b), of depths d and e, EDGE if the step between them is a jump."""
    if abs(e - d) > JUMP + JUMP_RELATIVE * min(d, e):
        if sides[i, j] == ABOVE:
            sides[i, j] = EDGE
        if sides[a, b] == ABOVE:
            sides[a, b] = EDGE


@numba.njit(cache=True, nogil=True)
def _mark_edges(sides: NDArray[np.uint8], z: NDArray[np.float32], ok: NDArray[np.bool_]) -> None:
    h, w = sides.shape
    for i in range(h):
        for j in range(w):
            if not ok[i, j]:
                continue
            d = z[i, j]
            if j + 1 < w and ok[i, j + 1]:
                _edge(sides, i, j, i, j + 1, d, z[i, j + 1])
            if i + 1 < h:
                if j > 0 and ok[i + 1, j - 1]:
                    _edge(sides, i, j, i + 1, j - 1, d, z[i + 1, j - 1])
                if ok[i + 1, j]:
                    _edge(sides, i, j, i + 1, j, d, z[i + 1, j])
                if j + 1 < w and ok[i + 1, j + 1]:
                    _edge(sides, i, j, i + 1, j + 1, d, z[i + 1, j + 1])


def mark_edges(sides: NDArray[np.uint8], z: NDArray[np.float32], valid: NDArray[np.bool_], g: int) -> None:
    """In place: an ABOVE pixel of ``sides`` (every ``g``-th pixel of ``z``) whose depth differs
    from a valid 8-neighbour's by more than ``JUMP + JUMP_RELATIVE * depth`` becomes EDGE (each
    pair of neighbours tested once, both marked)."""
    _mark_edges(sides, np.ascontiguousarray(z[::g, ::g]), np.ascontiguousarray(valid[::g, ::g]))


@numba.njit(cache=True, nogil=True)
def _surfaces(labels: NDArray[np.int32], reach: NDArray[np.int32], n_lab: int) -> NDArray[np.int32]:
    """Per patch of ``labels``, the component of ``reach`` it lies in (0 for the background)."""
    out = np.zeros(n_lab, dtype=np.int32)
    h, w = labels.shape
    for i in range(h):
        for j in range(w):
            k = labels[i, j]
            if k > 0 and out[k] == 0:
                out[k] = reach[i, j]
    return out


@numba.njit(cache=True, nogil=True)
def _select(labels: NDArray[np.int32], keep: NDArray[np.bool_]) -> NDArray[np.bool_]:
    """``keep[labels]`` in one pass."""
    h, w = labels.shape
    out = np.empty((h, w), dtype=np.bool_)
    for i in range(h):
        for j in range(w):
            out[i, j] = keep[labels[i, j]]
    return out


def table_region(
    sides: NDArray[np.uint8],
    z: NDArray[np.float32] | None = None,
    valid: NDArray[np.bool_] | None = None,
    g: int = 1,
) -> tuple[NDArray[np.bool_], int]:
    """The table's region among the ON pixels of ``sides`` (:func:`plane_sides`, h, w) and its
    pixel count (0: no ON pixel): the largest 8-connected ON patch and the patches joined to it
    (the module's rule). ``z``, ``valid``: the grid ``sides`` was taken on (every ``g``-th pixel),
    for the depth jumps (:func:`mark_edges`, on ``sides`` in place, only when a patch could join);
    None: ``sides`` is final."""
    import cv2

    n_lab, labels = cv2.connectedComponents((sides == ON).view(np.uint8), connectivity=8)
    if n_lab < 2:
        return np.zeros(sides.shape, dtype=bool), 0
    areas = np.bincount(labels.reshape(-1), minlength=n_lab)
    areas[0] = 0
    biggest = int(np.argmax(areas))
    join = areas >= JOIN_FRACTION * areas[biggest]
    join[0] = False
    if np.count_nonzero(join) > 1:  # candidates: are they one surface with the largest?
        if z is not None and valid is not None:
            mark_edges(sides, z, valid, int(g))
        _, reach = cv2.connectedComponents(((sides == ON) | (sides == ABOVE)).view(np.uint8), connectivity=8)
        surface = _surfaces(labels, reach, n_lab)
        join &= surface == surface[biggest]
        if np.count_nonzero(join) > 1:
            return _select(labels, join), int(areas[join].sum())
    return labels == biggest, int(areas[biggest])
