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
def _join(parent: NDArray[np.int32], a: int, b: int) -> int:
    """Merge the sets of provisional labels ``a`` and ``b``; the smaller root wins, so a root is
    its set's smallest label (the earliest in raster order). Returns that root."""
    ra, rb = _find(parent, a), _find(parent, b)
    if ra < rb:
        parent[rb] = ra
        return ra
    parent[ra] = rb
    return rb


@numba.njit(cache=True, nogil=True, inline="always")
def label_row(
    mask: NDArray[np.generic],
    want: int,
    depth: NDArray[np.float32],
    labels: NDArray[np.int32],
    parent: NDArray[np.int32],
    sizes: NDArray[np.int64],
    i: int,
    jump_abs: float,
    jump_rel: float,
    n_prov: int,
    flat: NDArray[np.int64],
    n_mask: int,
    lists: NDArray[np.int64],
    n_lists: NDArray[np.int64],
    codes: tuple[int, int],
    top: int,
) -> tuple[int, int]:
    """The raster labelling of row ``i``: each pixel whose ``mask`` value is ``want`` is labelled
    (:func:`_link`, flat ``labels``) and its flat index appended to ``flat``; the other pixels
    whose value is ``codes[0]`` or ``codes[1]`` are listed in ``lists[0]`` or ``lists[1]`` (their
    counts in ``n_lists``: on the way, no other sweep). Rows above ``top`` are not looked at (a
    block of rows labelled on its own: :func:`join_seam` links it to the block above).
    Returns the counts of provisional labels and of mask pixels. Inlined:
    :mod:`perception.classify` calls it on each row once it is classified."""
    w = mask.shape[1]
    for j in range(w):
        if mask[i, j] != want:
            m = mask[i, j]
            if m == codes[0] or m == codes[1]:
                r = 0 if m == codes[0] else 1
                lists[r, n_lists[r]] = i * w + j
                n_lists[r] += 1
            continue
        flat[n_mask] = i * w + j
        n_mask += 1
        n_prov = _link(mask, want, depth, labels, parent, sizes, i, j, jump_abs, jump_rel, n_prov, top)
    return n_prov, n_mask


@numba.njit(cache=True, nogil=True, inline="always")
def _link(
    mask: NDArray[np.generic],
    want: int,
    depth: NDArray[np.float32],
    labels: NDArray[np.int32],
    parent: NDArray[np.int32],
    sizes: NDArray[np.int64],
    i: int,
    j: int,
    jump_abs: float,
    jump_rel: float,
    n_prov: int,
    top: int,
) -> int:
    """The labelling's step for one pixel (i, j) whose ``mask`` value is ``want``: it takes the
    provisional label of its W, NW, N and NE neighbours (those on row ``top`` or below) within the
    depth jump (the threshold is the earlier pixel's), joining theirs, or a new one, counted in
    ``sizes``; returns the provisional label count. Inlined into :func:`label_row` (the raster sweep) and into
    :func:`_label`'s pass over given pixels (the leftovers of :func:`perception.grow.grow`)."""
    w = mask.shape[1]
    p = i * w + j
    zc = depth[i, j]
    lab = 0
    if j > 0 and mask[i, j - 1] == want:
        ze = depth[i, j - 1]
        if abs(zc - ze) < jump_abs + jump_rel * ze:
            lab = labels[p - 1]
    if i > top:
        for b in range(max(j - 1, 0), min(j + 2, w)):
            if mask[i - 1, b] != want:
                continue
            ze = depth[i - 1, b]
            if abs(zc - ze) < jump_abs + jump_rel * ze:
                le = labels[p - w + b - j]
                if lab == 0:
                    lab = le
                elif le != lab:
                    lab = _join(parent, lab, le)
    if lab == 0:
        n_prov += 1
        parent[n_prov] = n_prov
        sizes[n_prov] = 0
        lab = n_prov
    labels[p] = lab
    sizes[lab] += 1
    return n_prov


@numba.njit(cache=True, nogil=True)
def join_seam(
    mask: NDArray[np.generic],
    want: int,
    depth: NDArray[np.float32],
    labels: NDArray[np.int32],
    parent: NDArray[np.int32],
    i: int,
    jump_abs: float,
    jump_rel: float,
) -> None:
    """Join the provisional labels of row ``i`` (the first of a block labelled on its own) to
    those of row ``i - 1`` across the depth jump, as :func:`_link` would have (N, NW, NE; the
    threshold is the upper pixel's): the equivalences are then those of one raster pass."""
    w = mask.shape[1]
    for j in range(w):
        if mask[i, j] != want:
            continue
        p = i * w + j
        zc = depth[i, j]
        for b in range(max(j - 1, 0), min(j + 2, w)):
            if mask[i - 1, b] != want:
                continue
            ze = depth[i - 1, b]
            if abs(zc - ze) < jump_abs + jump_rel * ze:
                _join(parent, labels[p], labels[p - w + b - j])


@numba.njit(cache=True, nogil=True)
def resolve(
    labels: NDArray[np.int32],
    parent: NDArray[np.int32],
    sizes: NDArray[np.int64],
    blocks: NDArray[np.int64],
    flat: NDArray[np.int64],
    h: int,
    w: int,
) -> tuple[NDArray[np.int32], NDArray[np.int64], NDArray[np.intp], NDArray[np.intp]]:
    """The provisional labels (flat ``labels``, their union-find ``parent``, their pixel counts
    ``sizes``, overwritten) -> final labels (h, w), counts, order and starts (see :class:`Segments`).
    ``blocks`` (k, 4): per block of rows in raster order, its provisional labels ``(b0, b1]`` and
    its mask pixels ``flat[f0:f1]`` (raster order), as ``b0, b1, f0, f1``. A sweep over the
    labels, then one over the pixels relabelling them and placing them (a counting sort: the
    counts come from ``sizes``)."""
    # final ids in raster order of each component's first pixel, i.e. in the order of the roots
    # (a root is its set's smallest label, labels are made in raster order and a later block's
    # are larger); parent[l] < l for a non-root, so one increasing sweep resolves every label to
    # its root's id. A label's id is written over its size once counted (no label-sized array:
    # a later block's labels start at its first pixel's index)
    total = 0
    for k in range(len(blocks)):
        total += blocks[k, 1] - blocks[k, 0]
    counts = np.zeros(total + 1, dtype=np.int64)
    n = 0
    for k in range(len(blocks)):
        for lab in range(blocks[k, 0] + 1, blocks[k, 1] + 1):
            r = parent[lab]
            if r == lab:
                n += 1
                got = n
            else:
                r = parent[r]
                parent[lab] = r
                got = sizes[r]  # the root's id (counted before: r < lab)
            counts[got] += sizes[lab]
            sizes[lab] = got
    counts = counts[: n + 1]
    starts = np.zeros(n + 2, dtype=np.intp)
    for lab in range(1, n + 1):
        starts[lab + 1] = starts[lab] + counts[lab]
    pos = starts.copy()
    order = np.empty(starts[n + 1], dtype=np.intp)
    for k in range(len(blocks)):
        for q in range(blocks[k, 2], blocks[k, 3]):  # relabelled and placed in one pass
            p = flat[q]
            lab = sizes[labels[p]]
            labels[p] = lab
            order[pos[lab]] = p
            pos[lab] += 1
    return labels.reshape((h, w)), counts, order, starts


@numba.njit(cache=True, nogil=True)
def _label(
    mask: NDArray[np.bool_],
    depth: NDArray[np.float32],
    jump_abs: float,
    jump_rel: float,
    given: NDArray[np.int64],
) -> tuple[NDArray[np.int32], NDArray[np.int64], NDArray[np.intp], NDArray[np.intp]]:
    """Labels (h, w), per-label counts (k + 1,), flat indices grouped by label and their slice
    bounds (k + 2,) (see :class:`Segments`): one raster pass with provisional labels and their
    equivalences (:func:`label_row`), then :func:`resolve`. ``given``: the mask's flat indices in
    raster order when known (a few leftovers: the image is not swept), else empty."""
    h, w = mask.shape
    labels = np.zeros(h * w, dtype=np.int32)
    parent = np.empty(h * w + 1, dtype=np.int32)  # provisional labels (only the used part is touched)
    parent[0] = 0
    sizes = np.empty(h * w + 1, dtype=np.int64)  # pixels per provisional label
    n_prov = 0
    if len(given):
        flat = given
        n_mask = len(given)
        for q in range(n_mask):
            i = given[q] // w
            n_prov = _link(
                mask, True, depth, labels, parent, sizes, i, given[q] - i * w, jump_abs, jump_rel, n_prov, 0
            )
    else:
        flat = np.empty(h * w, dtype=np.int64)  # mask pixels in raster order
        n_mask = 0
        none = np.zeros((2, 0), dtype=np.int64)  # nothing else listed (a mask has no other value)
        n_none = np.zeros(2, dtype=np.int64)
        for i in range(h):
            n_prov, n_mask = label_row(
                mask,
                True,
                depth,
                labels,
                parent,
                sizes,
                i,
                jump_abs,
                jump_rel,
                n_prov,
                flat,
                n_mask,
                none,
                n_none,
                (2, 2),
                0,
            )
    blocks = np.array([[0, n_prov, 0, n_mask]], dtype=np.int64)
    return resolve(labels, parent, sizes, blocks, flat, h, w)


def label_grid(
    mask: NDArray[np.bool_], depth: NDArray[np.float32], jump_abs: float, jump_rel: float
) -> tuple[NDArray[np.int32], int]:
    """Labels (h, w) int32: 0 outside ``mask``, 1..k per depth-connected component (in raster order
    of their first pixel), and k."""
    labels, counts, _, _ = _label(mask, depth, float(jump_abs), float(jump_rel), np.zeros(0, np.int64))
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


def segment(
    mask: NDArray[np.bool_],
    depth: NDArray[np.float32],
    config: SegmentConfig,
    pixels: NDArray[np.int64] | None = None,
) -> Segments:
    """Label the mask (h, w) by depth-aware connectivity and group pixels per label. ``pixels``:
    the mask's flat indices in raster order when the caller has them (the few leftovers of
    :func:`perception.grow.grow`): only those are visited."""
    given = np.zeros(0, np.int64) if pixels is None else np.ascontiguousarray(pixels, dtype=np.int64)
    return Segments(*_label(mask, depth, float(config.jump_abs), float(config.jump_rel), given))
