"""The table's visible region: the inlier patches of the support plane that are one surface.

Things standing on a table split its visible part into patches: a heap in a bin leaves the floor
seen in two or three pieces around it, a crowded table in many. Each patch is within the inlier
band of the plane, but a coplanar surface elsewhere (a second table, a chair seat) is too. The
rule: the patch with the most pixels is the table, and another patch is part of it when it has at
least ``JOIN_FRACTION`` of that patch's pixels and the two are connected through pixels *on or
above* the plane (the band or higher) without crossing a depth jump. What stands on a table joins its patches (a
bin's floor runs up into its walls, which ring the heap); a separate surface is reached from the
table only across what lies below the plane (the floor seen past the table's edge), across
nothing (invalid depth), or across an occluding edge (a chair seat seen past a tall can on the
table). The region's hull gives the slab and the
rectangle inside which a point within the support tolerance is support (perception.classify), so
a patch left out stays an obstacle: the rule can only give away an obstacle over a surface that
is coplanar with the table and joined to it by what stands on it.
"""

from __future__ import annotations

import numba
import numpy as np
from numpy.typing import NDArray

JOIN_FRACTION = 0.02  # a patch with this fraction of the largest patch's pixels may join it
BELOW, ON, ABOVE, EDGE = 0, 1, 2, 3  # plane_sides' codes (BELOW also for an invalid pixel)
JUMP, JUMP_RELATIVE = 0.02, 0.02  # m, and per m of depth: a depth step this large is an occluding edge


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
            side = ON if abs(hgt) < thr else (ABOVE if hgt > 0 else BELOW)
            out[i, j] = side if valid[i * g, j * g] else BELOW
    for i in range(h):  # ABOVE pixels at a depth jump to any neighbour: an occluding edge
        for j in range(w):
            if out[i, j] != ABOVE:
                continue
            d = z[i * g, j * g]
            step = JUMP + JUMP_RELATIVE * d
            for a in range(max(i - 1, 0), min(i + 2, h)):
                for b in range(max(j - 1, 0), min(j + 2, w)):
                    if valid[a * g, b * g] and abs(z[a * g, b * g] - d) > step:
                        out[i, j] = EDGE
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
    :meth:`perception.table.Plane.height_grid` computes it, in float32), ABOVE higher, EDGE higher and at a depth jump to a neighbour of the grid, BELOW lower
    or invalid (uint8): compiled passes."""
    n = np.asarray(normal).astype(np.float32)
    return _plane_sides(z, valid, fu, fv, int(g), n, np.float32(offset), np.float32(threshold))


def table_region(sides: NDArray[np.uint8]) -> tuple[NDArray[np.bool_], int]:
    """The table's region among the ON pixels of ``sides`` (:func:`plane_sides`, h, w) and its
    pixel count (0: no ON pixel): the largest 8-connected ON patch and the patches joined to it
    (the module's rule)."""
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
        _, reach = cv2.connectedComponents(((sides == ON) | (sides == ABOVE)).view(np.uint8), connectivity=8)
        surface = np.zeros(n_lab, dtype=np.int32)
        surface[labels.reshape(-1)] = reach.reshape(-1)  # a patch lies in one such component
        join &= surface == surface[biggest]
    else:
        join[biggest] = True
    return join[labels], int(areas[join].sum())
