"""Objects above the table: depth-edge-aware connected components on the pixel grid.

Two neighbouring pixels (8-neighbourhood) of the above-table mask belong to the same object when
their depths differ by less than ``jump_abs + jump_rel * depth`` metres, so an object standing in
front of another is cut from it at the depth edge although they touch in the image. The mask
(:func:`object_mask`) and the labels (:func:`segment`: one raster pass with provisional labels
and a union-find over their equivalences, then a counting sort grouping each component's pixels)
are numba kernels, linear in the number of pixels; on this project's frames the whole stage is
two orders of magnitude faster than DBSCAN on the same points (``perception/bench.py``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np
from numpy.typing import NDArray

from perception.cloud import rays
from perception.frames import Intrinsics

CELL_POINTS = 3  # points that make a table cell part of a footprint (split_footprint)


@dataclass(frozen=True)
class SegmentConfig:
    """Segmentation parameters (metres; counts are pixels of the full-resolution image)."""

    min_height: float = 0.012  # m above the table plane: lower points are table (noise band)
    max_height: float = 1.0  # m above the table: higher points are not on the table
    jump_abs: float = 0.01  # m, neighbour depth difference allowed ...
    jump_rel: float = 0.02  # ... plus this fraction of the depth
    max_grazing_tan: float = 6.0  # drop points seen more edge-on than ~80 deg (flying pixels); 0 = keep all
    min_pixels: int = 60  # smaller components are noise (flying pixels, speckle); scaled by 1/stride^2
    support_margin: float = 0.03  # m, an object must stand on the table's region grown by this
    support_fraction: float = 0.2  # ... with at least this fraction of its footprint (or its centroid)
    footprint_cell: float = 0.01  # m, components whose footprints on the table are apart are split


@numba.njit(cache=True, nogil=True)
def _object_mask(
    z: NDArray[np.float32],
    valid: NDArray[np.bool_],
    fu: NDArray[np.float32],
    fv: NDArray[np.float32],
    normal: NDArray[np.float32],
    offset: np.float32,
    min_height: np.float32,
    max_height: np.float32,
    foot_u: np.float32,
    foot_v: np.float32,
    max_tan: np.float32,
) -> tuple[NDArray[np.bool_], int]:
    h, w = z.shape
    mask = np.zeros((h, w), dtype=np.bool_)
    grazing = 0
    for i in range(h):
        a = normal[1] * fv[i]
        for j in range(w):
            if not valid[i, j]:
                continue
            zc = z[i, j]
            hh = zc * (a + (normal[0] * fu[j] + normal[2])) + offset  # as Plane.height_grid, in float32
            if not (hh > min_height and hh < max_height):
                continue
            if max_tan > 0:
                if (
                    0 < j < w - 1
                    and valid[i, j - 1]
                    and valid[i, j + 1]
                    and abs(z[i, j + 1] - z[i, j - 1]) > max_tan * (zc * foot_u)
                ):
                    grazing += 1
                    continue
                if (
                    0 < i < h - 1
                    and valid[i - 1, j]
                    and valid[i + 1, j]
                    and abs(z[i + 1, j] - z[i - 1, j]) > max_tan * (zc * foot_v)
                ):
                    grazing += 1
                    continue
            mask[i, j] = True
    return mask, grazing


def object_mask(
    z: NDArray[np.float32],
    valid: NDArray[np.bool_],
    intr: Intrinsics,
    stride: int,
    normal: NDArray[np.floating],
    offset: float,
    config: SegmentConfig,
) -> tuple[NDArray[np.bool_], int]:
    """The above-table mask (h, w) of the grid depth ``z``: valid pixels whose point is between
    ``min_height`` and ``max_height`` above the plane ``normal . p + offset`` (camera frame), minus
    the pixels seen nearly edge-on; and how many of those were dropped. One pass, no point grid.

    Edge-on: the depth changes across the pixel (central difference along either image axis, both
    neighbours valid) by more than ``max_grazing_tan`` times two pixels' footprint (0 keeps all).
    These are mostly "flying pixels", the veil a depth sensor smears between a foreground edge and
    the background; they are not surfaces, and left in they glue separate objects together. They
    are looked for only among the pixels in the height band, a fraction of the image."""
    fu, fv = rays(intr, stride)
    f32 = np.float32
    return _object_mask(
        z,
        valid,
        fu,
        fv,
        np.asarray(normal, dtype=f32),
        f32(offset),
        f32(config.min_height),
        f32(config.max_height),
        f32(2.0 * stride / intr.fx),
        f32(2.0 * stride / intr.fy),
        f32(max(config.max_grazing_tan, 0.0)),
    )


@numba.njit(cache=True, nogil=True)
def _find(parent: NDArray[np.int32], i: int) -> int:
    while parent[i] != i:
        parent[i] = parent[parent[i]]  # path halving
        i = parent[i]
    return i


@numba.njit(cache=True, nogil=True)
def _join(parent: NDArray[np.int32], a: int, b: int) -> None:
    """Merge the sets of provisional labels ``a`` and ``b``; the smaller root wins, so a root is
    its set's smallest label (the earliest in raster order)."""
    ra, rb = _find(parent, a), _find(parent, b)
    if ra < rb:
        parent[rb] = ra
    elif rb < ra:
        parent[ra] = rb


@numba.njit(cache=True, nogil=True)  # long: connected components over the pixel grid in one compiled pass
def _label(
    mask: NDArray[np.bool_], depth: NDArray[np.float32], jump_abs: float, jump_rel: float
) -> tuple[NDArray[np.int32], NDArray[np.int64], NDArray[np.intp], NDArray[np.intp]]:
    """Labels (h, w), per-label counts (k + 1,), flat indices grouped by label and their slice
    bounds (k + 2,) (see :class:`Segments`): one raster pass with provisional labels and their
    equivalences (each pixel looks at its W, NW, N and NE neighbours, already labelled; the
    threshold is the earlier pixel's), then a pass over the mask pixels and a counting sort."""
    h, w = mask.shape
    labels = np.zeros(h * w, dtype=np.int32)
    parent = np.empty(h * w + 1, dtype=np.int32)  # provisional labels (only the used part is touched)
    parent[0] = 0
    flat = np.empty(h * w, dtype=np.intp)  # mask pixels in raster order
    n_prov = 0
    n_mask = 0
    for i in range(h):
        for j in range(w):
            if not mask[i, j]:
                continue
            p = i * w + j
            flat[n_mask] = p
            n_mask += 1
            zc = depth[i, j]
            lab = 0
            if j > 0 and mask[i, j - 1]:
                ze = depth[i, j - 1]
                if abs(zc - ze) < jump_abs + jump_rel * ze:
                    lab = labels[p - 1]
            if i > 0:
                for b in range(max(j - 1, 0), min(j + 2, w)):
                    if not mask[i - 1, b]:
                        continue
                    ze = depth[i - 1, b]
                    if abs(zc - ze) < jump_abs + jump_rel * ze:
                        le = labels[p - w + b - j]
                        if lab == 0:
                            lab = le
                        elif le != lab:
                            _join(parent, lab, le)
            if lab == 0:
                n_prov += 1
                parent[n_prov] = n_prov
                lab = n_prov
            labels[p] = lab
    # final ids in raster order of each component's first pixel, i.e. in the order of the roots
    # (a root is its set's smallest label and labels are made in raster order); parent[l] < l for
    # a non-root, so one increasing sweep resolves every label to its root's id
    ids = np.zeros(n_prov + 1, dtype=np.int32)
    k = 0
    for lab in range(1, n_prov + 1):
        r = parent[lab]
        if r == lab:
            k += 1
            ids[lab] = k
        else:
            r = parent[r]
            parent[lab] = r
            ids[lab] = ids[r]
    counts = np.zeros(k + 1, dtype=np.int64)
    for q in range(n_mask):
        p = flat[q]
        lab = ids[labels[p]]
        labels[p] = lab
        counts[lab] += 1
    starts = np.zeros(k + 2, dtype=np.intp)
    for lab in range(1, k + 1):
        starts[lab + 1] = starts[lab] + counts[lab]
    pos = starts.copy()
    order = np.empty(n_mask, dtype=np.intp)
    for q in range(n_mask):
        p = flat[q]
        lab = labels[p]
        order[pos[lab]] = p
        pos[lab] += 1
    return labels.reshape((h, w)), counts, order, starts


def label_grid(
    mask: NDArray[np.bool_], depth: NDArray[np.float32], jump_abs: float, jump_rel: float
) -> tuple[NDArray[np.int32], int]:
    """Labels (h, w) int32: 0 outside ``mask``, 1..k per depth-connected component (in raster order
    of their first pixel), and k."""
    labels, counts, _, _ = _label(mask, depth, float(jump_abs), float(jump_rel))
    return labels, len(counts) - 1


@dataclass
class Segments:
    """Components of the above-table mask: ``labels`` (h, w) 0 = none, 1..k; per component its
    pixel count; and the flat pixel indices of each component grouped (``order``/``starts``)."""

    labels: NDArray[np.int32]
    counts: NDArray[np.int64]  # (k + 1,), counts[0] unused
    order: NDArray[
        np.intp
    ]  # flat grid indices sorted by label (label 0 excluded), raster order within a label
    starts: NDArray[np.intp]  # (k + 2,) slice bounds into order per label

    def pixels(self, label: int) -> NDArray[np.intp]:
        """Flat grid indices of component ``label``."""
        return self.order[self.starts[label] : self.starts[label + 1]]


def segment(mask: NDArray[np.bool_], depth: NDArray[np.float32], config: SegmentConfig) -> Segments:
    """Label the mask (h, w) by depth-aware connectivity and group pixels per label. A mask
    covering a small part of the image (the leftovers labelled after the main pass) is labelled
    on its bounding box only, and its flat indices mapped back."""
    h, w = mask.shape
    rows = np.flatnonzero(mask.any(axis=1))
    if len(rows) == 0:
        return Segments(
            np.zeros((h, w), np.int32), np.zeros(1, np.int64), np.zeros(0, np.intp), np.zeros(2, np.intp)
        )
    cols = np.flatnonzero(mask.any(axis=0))
    r0, r1, c0, c1 = int(rows[0]), int(rows[-1]) + 1, int(cols[0]), int(cols[-1]) + 1
    if (r1 - r0) * (c1 - c0) > 0.5 * h * w:
        return Segments(*_label(mask, depth, float(config.jump_abs), float(config.jump_rel)))
    sub = np.ascontiguousarray(mask[r0:r1, c0:c1])
    labels, counts, order, starts = _label(
        sub, np.ascontiguousarray(depth[r0:r1, c0:c1]), float(config.jump_abs), float(config.jump_rel)
    )
    full = np.zeros((h, w), np.int32)
    full[r0:r1, c0:c1] = labels
    sw = c1 - c0
    order = (order // sw + r0) * w + (order % sw + c0)
    return Segments(full, counts, order.astype(np.intp), starts)


@numba.njit(cache=True, nogil=True)
def _cells(
    xy: NDArray[np.floating], cell: np.float32, max_cells: int, core: NDArray[np.bool_], need: int
) -> tuple[NDArray[np.int64], NDArray[np.uint8]]:
    """Flat index of each point's ``cell``-sized table cell and the occupancy grid: 1 where at
    least ``need`` (< 255) of the ``core`` points fall (empty when it would have more than
    ``max_cells`` cells)."""
    n = xy.shape[0]
    x0, y0 = xy[:, 0].min(), xy[:, 1].min()
    ci = np.empty(n, dtype=np.int64)
    cj = np.empty(n, dtype=np.int64)
    nx = ny = 0
    for k in range(n):
        ci[k] = int(np.floor((xy[k, 0] - x0) / cell))
        cj[k] = int(np.floor((xy[k, 1] - y0) / cell))
        nx = max(nx, ci[k] + 1)
        ny = max(ny, cj[k] + 1)
    if nx * ny > max_cells:
        return ci[:0], np.zeros((0, 0), dtype=np.uint8)
    grid = np.zeros((nx, ny), dtype=np.uint8)
    for k in range(n):
        if core[k] and grid[ci[k], cj[k]] < need:  # counts saturate at need: bytes suffice
            grid[ci[k], cj[k]] += 1
        ci[k] = ci[k] * ny + cj[k]
    flat = grid.reshape(-1)
    for q in range(len(flat)):
        flat[q] = 1 if flat[q] >= need else 0
    return ci, grid


def split_footprint(
    xy: NDArray[np.floating], cell: float, min_points: int, core: NDArray[np.bool_] | None = None
) -> NDArray[np.int32]:
    """Split one component by its footprint on the table: labels (k,) 0.. of the 8-connected
    groups of ``cell``-sized table cells occupied by ``CELL_POINTS`` of the ``core`` points (default
    all) under the points (k, >= 2; x and y used), table frame, metres.

    Objects that touch in the image only through perspective (a bowl in front of a drill) stand
    apart on the table; objects that really touch stay together (the fitter splits them). The
    non-core points (flying pixels attached to the component) and stray points do not occupy
    cells, so they cannot bridge a gap; each takes the group of an occupied cell next to its own,
    else the largest group.
    Groups with fewer than ``min_points`` points join the largest group (no point is dropped)."""
    import cv2

    if len(xy) == 0:
        return np.zeros(0, dtype=np.int32)
    # a cell is occupied by at least CELL_POINTS core points: a stray flying pixel in a gap is not
    # a surface (every real face projects densely: a face seen edge-on falls into a thin row of cells)
    mask = np.ones(len(xy), dtype=np.bool_) if core is None else np.ascontiguousarray(core, dtype=np.bool_)
    flat, grid = _cells(xy, np.float32(cell), 4_000_000, mask, CELL_POINTS)
    if grid.size == 0:  # absurdly spread (noise): leave it whole
        return np.zeros(len(xy), dtype=np.int32)
    n, cc = cv2.connectedComponents(grid, connectivity=8)
    if n <= 2:
        return np.zeros(len(xy), dtype=np.int32)
    lab = cc.reshape(-1)[flat] - 1
    if (lab < 0).any():
        near = cv2.dilate(cc.astype(np.float32), np.ones((3, 3), np.uint8)).astype(np.int64)
        lab = np.where(lab < 0, near.reshape(-1)[flat] - 1, lab)
    counts = np.bincount(lab[lab >= 0], minlength=n - 1)
    big = counts >= min_points
    if not big.any():
        return np.zeros(len(xy), dtype=np.int32)
    remap = np.cumsum(big) - 1
    remap[~big] = remap[int(np.argmax(counts))]
    lab = np.where(lab < 0, int(np.argmax(counts)), lab)
    return remap[lab].astype(np.int32)
