"""A frame's candidate pixels as clusters to fit: labelled, grown over the loose pixels, split
where their footprint falls apart, small ones boxed, bounded noise counted (docs/perception.md,
stage 3). The state the stages of :mod:`perception.perceive` share is :class:`FrameState`."""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import partial
from typing import Any

import numpy as np
from numpy.typing import NDArray

from motion.superellipsoid import Superellipsoid
from perception.classify import Labelled
from perception.cloud import flat_points, rays
from perception.fit_kernels import near_centres
from perception.footprint import split_components
from perception.frames import Intrinsics
from perception.geometry import in_convex_hull, invert
from perception.group_stats import stats
from perception.grow import grow, move_components, nearest_component
from perception.pool import run_ordered
from perception.segment import SegmentConfig, Segments, segment
from perception.table import Table
from perception.workspace import BAND, CANDIDATE, GRAZING, NOISE, OBJECT, SLAB, SUPPORT

COMPONENT_POINTS = 440  # points that cost what one component's fixed work does (groups' halves)


@dataclass(frozen=True)
class ClusterOptions:
    """What the clustering needs of the perception configuration (metres, pixels)."""

    segment: SegmentConfig
    small_points: int  # fewer points: one box (perception.fit.fit_box)
    rest_height: float  # a standing cluster lower than this is boxed down to the table
    noise_extent: float  # noise spans at most this
    noise_attach: float = 0.01  # m: a noise piece this close to a component's point joins it
    noise_cell: float = 0.015  # m: noise outside every obstacle gets one box per cube this size ...
    noise_boxes: int = 48  # ... at most this many boxes a frame (the cube doubles until they fit ...
    noise_cell_max: float = 0.12  # m ... up to this) ...
    noise_semi_axis: float = 0.002  # m, ... each at least this wide each way (one flying pixel: 4.5 mm)
    margin: float = 0.05  # the fit's margin: a joined noise point keeps it (level * (1 + margin) <= 1)
    flying_apart: float = 0.0  # m: a pixel with no valid neighbour this close in depth bridges nothing
    workers: int = 1  # threads for the points and splits of the components (perception.pool)


@dataclass
class FrameState:
    """The state one frame's stages share (grid, camera, support, frames, warnings)."""

    where: str
    z: NDArray[np.float32]
    valid: NDArray[np.bool_]
    intr: Intrinsics
    stride: int
    warnings: list[str]
    T_given: NDArray[np.float64] | None
    table: Table | None = None
    T_base_camera: NDArray[np.float64] = field(default_factory=lambda: np.eye(4))
    T_camera_fit: NDArray[np.float64] = field(default_factory=lambda: np.eye(4))  # fit frame, z up
    pose_source: str = "given"
    # the CANDIDATE components found by the classification's own pass (perception.workspace.
    # classify_segments), or None (labelled by components); consumed by components
    labelled: Labelled | None = None

    @property
    def area(self) -> int:
        return self.stride * self.stride  # full-resolution pixels per grid pixel


@dataclass
class Cluster:
    """A component to fit: its grid pixels, points (fit frame), centroid, whether it stands on the
    support, and for a small one the box it is fitted on."""

    pixels: NDArray[np.intp]
    points: NDArray[np.float32]  # fit frame
    mid: NDArray[np.float64]
    standing: bool
    box: tuple[NDArray[np.float64], NDArray[np.float64]] | None = None  # small: one box shape (fit_box)


def components(
    f: FrameState, codes: NDArray[np.uint8], opts: ClusterOptions
) -> tuple[list[Cluster], int, float]:
    """Depth-connected components of the CANDIDATE pixels; the large ones grown over the small
    ones and the GRAZING pixels connected to them, and over the BAND pixels next to them (the
    rest of the band is support, exempt); then what is left (isolated small pieces and flying
    pixels) labelled on its own. Returns the clusters to fit and the noise (components
    of fewer than ``min_pixels`` pixels spanning at most ``noise_extent`` that touch nothing
    larger): its point count and largest span."""
    scfg = opts.segment
    pre, f.labelled = f.labelled, None  # its labels are grown in place: used once
    first = segment(codes == CANDIDATE, f.z, scfg) if pre is None else pre.segments
    listed = None if pre is None else (pre.grazing, pre.band)
    # the band pixels no object took become SUPPORT (exempt)
    small = small_labels(f, first, opts)
    segs, left, left_at = grow(
        first,
        small,
        codes,
        GRAZING,
        BAND,
        SUPPORT,
        f.z,
        listed=listed,
        label_code=CANDIDATE,
        valid=f.valid,
        lonely=opts.flying_apart,
    )
    rest = segment(left, f.z, scfg, left_at)
    segs, rest = attach_noise(f, codes, segs, rest, opts)
    clusters, n_noise, span = groups(f, codes, segs, opts)
    more, n_noise2, span2 = groups(f, codes, rest, opts)
    return clusters + more, n_noise + n_noise2, max(span, span2)


def attach_noise(
    f: FrameState, codes: NDArray[np.uint8], segs: Segments, rest: Segments, opts: ClusterOptions
) -> tuple[Segments, Segments]:
    """The pieces of ``rest`` that would be noise and lie within ``noise_attach`` of a point of a
    grown component of ``segs`` join the nearest such component as loose points (GRAZING: contained by
    its fit, no part in its shape search): a face seen edge-on leaves single pixels a few
    millimetres off its object, which are its points. The radius is half the 2 cm free gap the
    obstacles must leave between neighbours, so two neighbours cannot close a gap between them
    with such pieces, and a piece on one neighbour's face (>= the gap from the other) joins its own.
    Returns (segs with the pieces, rest without them)."""
    if opts.noise_attach <= 0 or len(rest.counts) <= 1 or len(segs.counts) <= 1:
        return segs, rest
    noisy = small_labels(f, rest, opts)
    if not noisy.any():
        return segs, rest
    fu, fv = rays(f.intr, f.stride)
    focal = max(f.intr.fx, f.intr.fy) / f.stride
    target = nearest_component(segs.labels, rest, noisy, f.z, fu, fv, focal, opts.noise_attach)
    if not (target > 0).any():
        return segs, rest
    moved = rest.order[np.repeat(target > 0, rest.counts[1:])]
    codes.reshape(-1)[moved] = GRAZING
    rest, segs = move_components(rest, segs, target)
    return segs, rest


def small_labels(f: FrameState, segs: Segments, opts: ClusterOptions) -> NDArray[np.bool_]:
    """(k,) which components are small enough to be noise (if nothing larger touches them)."""
    if len(segs.counts) <= 1:
        return np.zeros(0, dtype=bool)
    min_pixels = max(3, int(opts.segment.min_pixels / f.area))
    few = np.flatnonzero(segs.counts[1:] < min_pixels) + 1  # only these can be noise: their points only
    out = np.zeros(len(segs.counts) - 1, dtype=bool)
    if len(few) == 0:
        return out
    starts, counts = segs.starts[few], segs.counts[few]
    idx = np.repeat(starts - np.cumsum(np.r_[0, counts[:-1]]), counts) + np.arange(int(counts.sum()))
    pts = flat_points(f.z, segs.order[idx], f.intr, f.stride)  # camera frame: spans do not depend on it
    ends = np.cumsum(counts)
    lo, hi, _ = stats(pts, ends - counts, ends)
    out[few - 1] = np.linalg.norm(hi - lo, axis=1) <= opts.noise_extent
    return out


def groups(
    f: FrameState,
    codes: NDArray[np.uint8],
    segs: Segments,
    opts: ClusterOptions,
) -> tuple[list[Cluster], int, float]:
    """The components of ``segs`` as clusters (see :func:`components`); those of fewer than
    ``min_pixels`` spanning at most ``noise_extent`` are noise, marked NOISE and counted. The
    points, boxes and footprint splits are computed in two halves of the components on the pool
    (each touches only its own components' ranges: the same arrays whatever the workers)."""
    if len(segs.counts) <= 1:
        return [], 0, 0.0
    k = len(segs.counts) - 1
    pts_all = np.empty((len(segs.order), 3), dtype=np.float32)  # grouped by component
    order = segs.order.copy()  # sorted by footprint group within each component that splits
    known = (segs.starts[1:-1], segs.starts[2:], np.zeros((k, 3)), np.zeros((k, 3)), np.zeros((k, 3)))
    noise = np.zeros(k, dtype=bool)
    span = np.zeros(k)
    # halves of equal cost: a component costs its points plus a fixed part (its split's set-up,
    # about as much as COMPONENT_POINTS points: measured at 1280x720, 14 ns a point, 6 us a component)
    cost = np.cumsum(segs.counts[1:] + COMPONENT_POINTS)
    half = min(max(int(np.searchsorted(cost, cost[-1] / 2)) + 1, 1), k)
    halves = [(0, half), (half, k)]
    sizes = [int(segs.starts[b + 1] - segs.starts[a + 1]) for a, b in halves]
    work = partial(_group_half, f, codes, segs, opts, pts_all, order, known, noise, span)
    cut_parts = run_ordered(work, halves, sizes, opts.workers, lambda: None)
    cuts = np.concatenate(cut_parts)
    counts = segs.counts[1:]
    codes.reshape(-1)[segs.order[np.repeat(noise, counts)]] = NOISE  # every noise pixel in one go
    n_noise = int(counts[noise].sum())
    noise_span = float(span[noise].max()) if noise.any() else 0.0
    kept = ~noise & (counts > 0)
    ends = segs.starts[2:][kept]
    starts = np.union1d(segs.starts[1:-1][kept], cuts) if len(cuts) else segs.starts[1:-1][kept]
    return parts(f, order, pts_all, starts, ends, opts, known), n_noise, noise_span


def _group_half(
    f: FrameState,
    codes: NDArray[np.uint8],
    segs: Segments,
    opts: ClusterOptions,
    pts_all: NDArray[np.float32],
    order: NDArray[np.intp],
    known: tuple[NDArray[Any], ...],
    noise: NDArray[np.bool_],
    span: NDArray[np.float64],
    labels: tuple[int, int],
) -> NDArray[np.intp]:
    """:func:`groups` for the components ``labels[0] + 1 .. labels[1]``: their points (fit frame)
    into ``pts_all``, their boxes and centroids into ``known``, the noise test into ``noise`` and
    ``span``, their footprint splits (``pts_all`` and ``order`` sorted in place); returns the cuts."""
    g0, g1 = labels
    if g1 <= g0:
        return np.zeros(0, dtype=np.intp)
    a, b = int(segs.starts[g0 + 1]), int(segs.starts[g1 + 1])
    T_fit_camera = invert(f.T_camera_fit)
    flat_points(f.z, segs.order[a:b], f.intr, f.stride, T_fit_camera, out=pts_all[a:b])
    # every component's box and centroid in one pass: the noise test's spans, the footprint
    # split's boxes, and the clusters that are whole components (most) need no other
    lo, hi, mid = stats(pts_all, segs.starts[g0 + 1 : g1 + 1], segs.starts[g0 + 2 : g1 + 2])
    known[2][g0:g1], known[3][g0:g1], known[4][g0:g1] = lo, hi, mid
    counts = segs.counts[g0 + 1 : g1 + 1]
    min_pixels = max(3, int(opts.segment.min_pixels / f.area))
    few = np.flatnonzero((counts > 0) & (counts < min_pixels))  # only these can be noise
    span[g0 + few] = np.linalg.norm(hi[few] - lo[few], axis=1)
    noise[g0 + few] = span[g0 + few] <= opts.noise_extent
    big = np.flatnonzero(~noise[g0:g1] & (counts >= opts.small_points))
    return split_components(
        pts_all,
        order,
        codes,
        CANDIDATE,
        segs.starts[g0 + 1 + big],
        segs.starts[g0 + 2 + big],
        opts.segment.footprint_cell,
        min_pixels,
        lo[big],
        hi[big],
    )


def parts(
    f: FrameState,
    order: NDArray[np.intp],
    pts: NDArray[np.float32],
    starts: NDArray[np.intp],
    ends: NDArray[np.intp],
    opts: ClusterOptions,
    known: tuple[NDArray[Any], ...] | None = None,
) -> list[Cluster]:
    """The clusters ``order[a:b]`` (pixels) with points ``pts[a:b]`` (fit frame), ``a`` in ``starts``
    (increasing), each ending at the next start or at the end of its component (``ends``): its
    centroid, box and whether it stands on the support computed for all at once; one of fewer
    than ``small_points`` points is boxed (its box contains its points: no search is worth its
    cost there), down to the support when it stands on it lower than ``rest_height``.
    ``known``: the groups' starts, stops, lowest and highest points and centroids
    (:func:`perception.group_stats.stats`) computed before any group was reordered: reused for the
    clusters that are one of those groups whole."""
    if len(starts) == 0:
        return []
    stops = np.minimum(np.r_[starts[1:], np.iinfo(np.intp).max], ends[np.searchsorted(ends, starts, "right")])
    sizes = stops - starts
    lo, hi, mids = np.zeros((3, len(starts), 3))
    todo = np.ones(len(starts), dtype=bool)
    if known is not None and len(known[0]):  # a whole group keeps its order: the same figures
        at = np.minimum(np.searchsorted(known[0], starts), len(known[0]) - 1)
        todo = (known[0][at] != starts) | (known[1][at] != stops)
        whole = at[~todo]
        lo[~todo], hi[~todo], mids[~todo] = known[2][whole], known[3][whole], known[4][whole]
    if todo.any():
        lo[todo], hi[todo], mids[todo] = stats(pts, starts[todo], stops[todo])
    standing = standing_parts(f, pts, starts, sizes, mids, lo[:, 2], opts.segment)
    out = []
    for k in range(len(starts)):
        a, b = int(starts[k]), int(stops[k])
        if b - a < opts.small_points:
            low = lo[k].copy()
            if standing[k] and low[2] < opts.rest_height:
                low[2] = min(low[2], 0.0)
            out.append(Cluster(order[a:b], pts[a:b], mids[k], bool(standing[k]), (low, hi[k])))
        else:
            out.append(Cluster(order[a:b], pts[a:b], mids[k], bool(standing[k])))
    return out


def standing_parts(
    f: FrameState,
    pts: NDArray[np.float32],
    starts: NDArray[np.intp],
    sizes: NDArray[np.intp],
    mids: NDArray[np.float64],
    low: NDArray[np.float64],
    scfg: SegmentConfig,
) -> NDArray[np.bool_]:
    """Whether each cluster ``pts[a:a + n]`` rests on the support's region (its footprint, probed
    by about 64 of its points, or its centroid over the hull grown by ``support_margin``; nothing
    under the plane): then its hidden bottom and back are filled by the fit."""
    if f.table is None:
        return np.zeros(len(starts), dtype=bool)
    step = np.maximum(1, sizes // 64)
    n_probe = -(-sizes // step)
    first = np.r_[0, np.cumsum(n_probe)[:-1]]
    idx = np.repeat(starts, n_probe) + (
        np.arange(int(n_probe.sum())) - np.repeat(first, n_probe)
    ) * np.repeat(step, n_probe)
    inside = in_convex_hull(f.table.hull, np.ascontiguousarray(pts[idx, :2]), scfg.support_margin)
    frac = np.add.reduceat(inside.astype(np.float64), first) / n_probe
    centre_in = in_convex_hull(f.table.hull, np.ascontiguousarray(mids[:, :2]), scfg.support_margin)
    return (low >= -2.0 * scfg.min_height) & ((frac >= scfg.support_fraction) | centre_in)


def cover_noise(
    f: FrameState,
    codes: NDArray[np.uint8],
    clusters: list[Cluster],
    shapes: list[tuple[int, Superellipsoid]],
    opts: ClusterOptions,
) -> list[Cluster]:
    """The noise left after the fit, covered where it can be at a small cost: a NOISE point inside
    an obstacle (within the fit's margin for an object) joins it (its cluster takes the pixel:
    OBJECT, or SLAB for the table, owner 0); the others are boxed, one box per ``noise_cell`` cube
    of the fit frame they fall in (so that no box spans a 2 cm gap between neighbours, and a few
    isolated pixels of one surface share one; doubled, up to ``noise_cell_max``, while more than
    ``noise_boxes`` cubes are occupied), at most ``noise_boxes`` boxes, the cubes with most points
    first. Returns the
    box clusters (to fit with :func:`perception.fit.fit_box`); what is not boxed stays NOISE.
    ``shapes``: (owner, shape) pairs, owner the 1-based cluster index or 0 for the table, base frame
    (the obstacles as reported: the test is the one verification repeats)."""
    flat_codes = codes.reshape(-1)
    pix = np.flatnonzero(flat_codes == NOISE)
    if len(pix) == 0:
        return []
    pts = flat_points(f.z, pix, f.intr, f.stride, invert(f.T_camera_fit))  # fit frame
    # the test verification repeats (perception.result.verify_coverage): base frame, float64
    base = flat_points(f.z, pix, f.intr, f.stride, f.T_base_camera).astype(np.float64)
    owner = np.full(len(pix), -1, dtype=np.int64)
    # a shape lies inside the box of its semi-axes, so inside their norm of its centre: one
    # distance matrix finds the few (point, shape) pairs worth the exact test
    centres = np.array([sh.center for _, sh in shapes]).reshape(-1, 3)
    reach = (np.array([sh.semi_axes for _, sh in shapes]).reshape(-1, 3) ** 2).sum(axis=1) * 1.001
    near_any = near_centres(base, centres, reach)  # (points, shapes), compiled: no (n, s) temporaries
    for s_idx in np.flatnonzero(near_any.any(axis=0)).tolist():
        k, shape = shapes[s_idx]
        near = np.flatnonzero(near_any[:, s_idx] & (owner < 0))
        if len(near):  # an object's points keep the fit's margin; the table's need only be inside
            inside = shape.level(base[near]) * (1.0 + (opts.margin if k else 0.0)) <= 1.0
            owner[near[inside]] = k
    for k in np.unique(owner[owner > 0]).tolist():
        c = clusters[k - 1]
        c.pixels = np.concatenate([c.pixels, pix[owner == k]])
        c.points = np.concatenate([c.points, pts[owner == k]])
    flat_codes[pix[owner > 0]] = OBJECT
    flat_codes[pix[owner == 0]] = SLAB
    left = np.flatnonzero(owner < 0)
    if len(left) == 0 or opts.noise_boxes <= 0:
        return []
    return cube_boxes(pix[left], pts[left], opts.noise_cell, opts.noise_boxes, opts.noise_cell_max)


def cube_boxes(
    pix: NDArray[np.intp], pts: NDArray[np.float32], cell: float, limit: int, coarsest: float | None = None
) -> list[Cluster]:
    """Points ``pts`` (k, 3, fit frame) of the pixels ``pix`` grouped by the ``cell`` cube they fall
    in, one box cluster per cube (its points' box: :func:`perception.fit.fit_box` contains them), at
    most ``limit`` of them, the cubes with most points first (in cube order). When more cubes are
    occupied the cube doubles, up to ``coarsest`` (None: ``cell``): a frame with more flying pixels
    than fine boxes gets coarser ones, not points left out."""
    if len(pix) == 0 or limit <= 0:
        return []
    top = cell if coarsest is None else max(coarsest, cell)
    while True:
        cell_idx = np.floor(pts.astype(np.float64) / cell).astype(np.int64) + (1 << 20)
        key = (cell_idx[:, 0] << 42) | (cell_idx[:, 1] << 21) | cell_idx[:, 2]  # cubes within +-15 km
        _, which, counts = np.unique(key, return_inverse=True, return_counts=True)
        if len(counts) <= limit or 2.0 * cell > top * (1.0 + 1e-9):
            break
        cell *= 2.0
    srt = np.argsort(which, kind="stable")  # the points cube by cube, then one pass for their boxes
    sel, q = pix[srt], np.ascontiguousarray(pts[srt])
    ends = np.cumsum(counts)
    lo, hi, mid = stats(q, ends - counts, ends)
    keep = np.sort(np.argsort(-counts, kind="stable")[:limit]).tolist()
    return [
        Cluster(
            sel[ends[g] - counts[g] : ends[g]],
            q[ends[g] - counts[g] : ends[g]],
            mid[g],
            False,
            (lo[g], hi[g]),
        )
        for g in keep
    ]
