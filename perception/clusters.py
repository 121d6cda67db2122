"""A frame's candidate pixels as clusters to fit: labelled, grown over the loose pixels, split
where their footprint falls apart, small ones boxed, bounded noise counted (docs/perception.md,
stage 3). The state the stages of :mod:`perception.perceive` share is :class:`FrameState`."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from perception.cloud import flat_points
from perception.frames import Intrinsics
from perception.geometry import centroid, in_convex_hull, invert
from perception.grow import boxes, grow
from perception.segment import SegmentConfig, Segments, segment, split_footprint
from perception.table import Table
from perception.workspace import BAND, CANDIDATE, GRAZING, NOISE, SUPPORT


@dataclass(frozen=True)
class ClusterOptions:
    """What the clustering needs of the perception configuration (metres, pixels)."""

    segment: SegmentConfig
    small_points: int  # fewer points: one box (perception.fit.fit_box)
    rest_height: float  # a standing cluster lower than this is boxed down to the table
    noise_extent: float  # noise spans at most this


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
    first = segment(codes == CANDIDATE, f.z, scfg)
    # the band pixels no object took become SUPPORT (exempt)
    segs, left = grow(first, small_labels(f, first, opts), codes, GRAZING, BAND, SUPPORT, f.z)
    clusters, n_noise, span = groups(f, codes, segs, opts)
    more, n_noise2, span2 = groups(f, codes, segment(left, f.z, scfg), opts)
    return clusters + more, n_noise + n_noise2, max(span, span2)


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
    lo, hi = boxes(pts, np.r_[0, np.cumsum(counts)])
    out[few - 1] = np.linalg.norm(hi - lo, axis=1) <= opts.noise_extent
    return out


def groups(
    f: FrameState,
    codes: NDArray[np.uint8],
    segs: Segments,
    opts: ClusterOptions,
) -> tuple[list[Cluster], int, float]:
    """The components of ``segs`` as clusters (see :func:`components`); those of fewer than
    ``min_pixels`` spanning at most ``noise_extent`` are noise, marked NOISE and counted."""
    scfg = opts.segment
    if len(segs.counts) <= 1:
        return [], 0, 0.0
    T_fit_camera = invert(f.T_camera_fit)
    pts_all = flat_points(f.z, segs.order, f.intr, f.stride, T_fit_camera)  # grouped by component
    lo, hi = boxes(pts_all, segs.starts[1:])
    span = np.linalg.norm(hi - lo, axis=1)
    min_pixels = max(3, int(scfg.min_pixels / f.area))
    counts = segs.counts[1:]
    noise = (counts > 0) & (counts < min_pixels) & (span <= opts.noise_extent)
    flat_codes = codes.reshape(-1)
    flat_codes[segs.order[np.repeat(noise, counts)]] = NOISE  # every noise pixel in one go
    n_noise = int(counts[noise].sum())
    noise_span = float(span[noise].max()) if noise.any() else 0.0
    clusters: list[Cluster] = []
    for label in (np.flatnonzero(~noise & (counts > 0)) + 1).tolist():
        count = int(segs.counts[label])
        pix = segs.pixels(label)
        pts = pts_all[segs.starts[label] : segs.starts[label + 1]]
        if count < opts.small_points:
            clusters.append(small_cluster(f, pix, pts, lo[label - 1].copy(), hi[label - 1], opts))
        else:
            clusters += split_cluster(f, pix, pts, opts, min_pixels, flat_codes[pix] == CANDIDATE)
    return clusters, n_noise, noise_span


def standing_on(
    f: FrameState, pts: NDArray[np.float32], mid: NDArray[np.float64], scfg: SegmentConfig
) -> bool:
    """Whether a cluster rests on the support's region (its footprint or centroid over the hull,
    nothing under the plane): then its hidden bottom and back are filled by the fit."""
    if f.table is None or float(pts[:, 2].min()) < -2.0 * scfg.min_height:
        return False
    probe = pts[:: max(1, len(pts) // 64), :2]
    inside = in_convex_hull(f.table.hull, probe, scfg.support_margin)
    centre_in = in_convex_hull(f.table.hull, mid[None, :2], scfg.support_margin)[0]
    return bool(inside.mean() >= scfg.support_fraction or centre_in)


def small_cluster(
    f: FrameState,
    pix: NDArray[np.intp],
    pts: NDArray[np.float32],
    lo: NDArray[np.float64],
    hi: NDArray[np.float64],
    opts: ClusterOptions,
) -> Cluster:
    """A small cluster: its box (down to the support when it stands on it) for :func:`fit_box`."""
    mid = centroid(pts)
    standing = standing_on(f, pts, mid, opts.segment)
    if standing and lo[2] < opts.rest_height:
        lo[2] = min(lo[2], 0.0)
    return Cluster(pix, pts, mid, standing, (lo, hi))


def split_cluster(
    f: FrameState,
    pix: NDArray[np.intp],
    pts: NDArray[np.float32],
    opts: ClusterOptions,
    min_pixels: int,
    core: NDArray[np.bool_],
) -> list[Cluster]:
    """One component as clusters: split where its footprint falls apart; each marked standing or
    not; a piece of fewer than ``small_points`` points boxed like a small component (its box
    contains its points: no search is worth its cost there)."""
    scfg = opts.segment
    groups = split_footprint(pts, scfg.footprint_cell, min_pixels, core)
    parts = [(pix, pts)]
    if groups.max() > 0:  # one stable sort, then slices (not a mask per group)
        order = np.argsort(groups, kind="stable")
        bounds = np.searchsorted(groups[order], np.arange(int(groups.max()) + 2))
        parts = [(pix[order[a:b]], pts[order[a:b]]) for a, b in zip(bounds[:-1], bounds[1:])]
    out = []
    for p, q in parts:
        if len(parts) > 1 and len(q) < opts.small_points:
            out.append(small_cluster(f, p, q, q.min(axis=0).astype(np.float64), q.max(axis=0), opts))
            continue
        mid = centroid(q)
        out.append(Cluster(p, q, mid, standing_on(f, q, mid, scfg)))
    return out
