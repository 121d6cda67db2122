"""Superellipsoids around one object's points, with guaranteed containment and splitting.

Points are in the table frame (metres; z up along the table normal, the table at z = 0). Each part
is a superellipsoid rotated about z only (objects stand on the table), with

* orientation: the yaw of the minimum-area rectangle around the part's footprint;
* centre and semi-axes: the box around the part's points in that orientation;
* exponent m: the candidate (``FitConfig.exponents``) whose shape, once scaled to contain the
  points, has the smallest volume (boxes pick large m, round things m near 1);
* containment, by construction: the shape is scaled about its centre by
  ``k = max_i level(p_i) * (1 + margin)``. ``level`` is homogeneous of degree one in the offset from
  the centre, so after scaling every point has ``level <= 1 / (1 + margin)``: the point pushed out
  from the centre by the margin is still inside. Every observed point is routed to exactly one part
  and each part is scaled over all of its points, so each observed point is inside its part.

What the camera cannot see is filled in with virtual points (contained like the observed ones),
then *carved*: a virtual point is dropped when the camera saw through it (the depth measured along
its pixel's ray is beyond it), so only space that is occluded or unobserved is assumed solid.

* the bottom: under a sample of the points of an object resting on the table (lowest point within
  ``rest_height``), columns of points down to z = 0. Under a can's top the columns are hidden
  behind its front and stay; under a lamp's shade the camera sees the table, so they go, and the
  lamp can be split;
* the back: if an object looks shallower along the horizontal viewing direction than it is wide (a
  can shows only its front half), the sample is also copied away from the camera by up to the
  difference (at most ``hidden_max``), assuming a footprint about as deep as it is wide.

Containment is checked on few points, exactly: the part's points are cut into horizontal slabs and
replaced by the vertices of each slab's 2-D convex hull at the slab's lowest and highest z. Every
point lies in the convex hull of those vertices, and ``level`` is convex (a 2m-norm of a linear
map, m >= 1), so its maximum over the points is at most its maximum over the vertices. ``level``
also grows with each absolute coordinate in the shape's frame, so of the vertices only those that
no other vertex dominates in all three (|x|, |y|, |z|) about the centre can hold the maximum, and
only those are evaluated. The scale carries a factor 1 + 1e-9 so that floating-point rounding (in
these steps and in the later change to the base frame) cannot leave a point outside.

Splitting (non-convex objects: a lamp, an L-shape, two touching objects): a part is cut in two along
one axis of its frame where the two boxes around the halves have the smallest total volume; the cut
is kept when they take less than ``split_ratio`` of the part's box and each half spans at least
``min_part_extent`` along the cut, greedily up to ``max_parts``. The cut search runs on a subsample
of the observed and virtual points (prefix/suffix extents of sorted coordinates: O(n log n) per
axis); every point is then routed down the same cuts.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numba
import numpy as np
from numpy.typing import NDArray

from motion.superellipsoid import Superellipsoid, levels
from perception.errors import ConfigError, PerceptionError
from perception.geometry import min_area_angle, monotone_chain, rot_z


@dataclass(frozen=True)
class FitConfig:
    """Fitting parameters (metres unless stated)."""

    margin: float = 0.05  # relative: every point p of the object has level(p) * (1 + margin) <= 1
    max_parts: int = 6
    split_ratio: float = 0.7  # keep a cut when the halves' boxes take less than this of the parent's
    min_part_extent: float = 0.02  # each half spans at least this along the cut axis
    exponents: tuple[float, ...] = (1.0, 2.0, 4.0)  # candidates for m (each costs a shape evaluation)
    min_semi_axis: float = 0.005
    extend_to_table: bool = True
    rest_height: float = 0.08  # only objects whose lowest point is this close to the table rest on it
    virtual_samples: int = 200  # observed points that seed the virtual columns and back copies
    column_levels: int = 4  # virtual points per column (z = 0 included)
    hidden_depth: bool = True
    hidden_max: float = 0.08
    search_points: int = 800  # subsample size (observed and virtual points) for the cut search
    exponent_points: int = 300  # at most this many (non-dominated) hull vertices choose the exponent
    slab: float = 0.004  # minimum slab thickness of the containment hulls
    min_part_fraction: float = 0.05  # a part keeps at least this fraction of the search points
    seed: int = 0

    def __post_init__(self) -> None:
        # the fitter builds its shapes unchecked (Superellipsoid.trusted): these keep them valid
        checks = {
            "margin": math.isfinite(self.margin) and self.margin >= 0,
            "max_parts": self.max_parts >= 1,
            "exponents": len(self.exponents) > 0 and all(math.isfinite(m) and m >= 1 for m in self.exponents),
            "min_semi_axis": math.isfinite(self.min_semi_axis) and self.min_semi_axis > 0,
            "slab": math.isfinite(self.slab) and self.slab > 0,
            "search_points": self.search_points >= 2,
            "exponent_points": self.exponent_points >= 1,
            "column_levels": self.column_levels >= 1,
        }
        bad = [name for name, ok in checks.items() if not ok]
        if bad:
            raise ConfigError(
                f"FitConfig: out of range: {', '.join(f'{n}={getattr(self, n)!r}' for n in bad)}"
            )


@dataclass
class FittedPart:
    """One superellipsoid of an object (table frame) and its statistics."""

    shape: Superellipsoid
    points: int  # observed points routed to it
    support: int  # hull vertices (with the unseen bottom and back) it was scaled to contain
    scale: float  # containment factor applied to the box-fitted shape
    mean_level: float  # mean level of its observed points (closer to 1/(1+margin) = tighter)


@dataclass
class ObjectFit:
    parts: list[FittedPart]
    volume: float  # sum of the parts' volumes (m^3; overlaps counted twice)
    box_volume: float  # volume of the single box around all support points (for tightness)
    ms: float  # fitting time, milliseconds
    stats: dict[str, float] = field(default_factory=dict)


@numba.njit(cache=True, nogil=True)
def _yawed(
    points: NDArray[np.floating], yaw: float
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Points (k, 3) in the frame rotated by ``yaw`` about z, and their box there (lowest, highest)."""
    c, s = math.cos(yaw), math.sin(yaw)
    out = np.empty((points.shape[0], 3))
    lo = np.full(3, np.inf)
    hi = np.full(3, -np.inf)
    for i in range(points.shape[0]):
        x, y = np.float64(points[i, 0]), np.float64(points[i, 1])
        out[i, 0] = x * c + y * s
        out[i, 1] = -x * s + y * c
        out[i, 2] = points[i, 2]
        for k in range(3):
            lo[k] = min(lo[k], out[i, k])
            hi[k] = max(hi[k], out[i, k])
    return out, lo, hi


def _local(points: NDArray[np.floating], yaw: float) -> NDArray[np.float64]:
    """Points (k, 3) in a frame rotated by ``yaw`` about z."""
    return _yawed(points, yaw)[0]


@numba.njit(cache=True, nogil=True)
def _slab_hulls(
    points: NDArray[np.floating], ids: NDArray[np.intp], slab: float, nslab: int, w: float
) -> NDArray[np.float64]:
    """For the points ``points[ids]``: per horizontal slab (at most ``nslab``, at least ``slab``
    thick), the 2-D hull vertices of the slab's points reduced to ``w``-wide columns, at the slab's
    lowest and highest z (see hull_vertices)."""
    xmin, xmax = np.inf, -np.inf
    zmin, zmax = np.inf, -np.inf
    for q in range(len(ids)):
        i = ids[q]
        xmin = min(xmin, points[i, 0])
        xmax = max(xmax, points[i, 0])
        zmin = min(zmin, points[i, 2])
        zmax = max(zmax, points[i, 2])
    g = max(slab, (zmax - zmin) / nslab)
    ncell = int((xmax - xmin) / w) + 1
    ext = np.empty((nslab, ncell, 2))  # per slab and column: (-min y, max y), together for locality
    ext[:] = -np.inf
    zlo = np.full(nslab, np.inf)
    zhi = np.full(nslab, -np.inf)
    # products, not quotients: a point may then fall an ulp outside its column [x, x + w] (so may
    # it with a quotient); the containment scale's 1e-9 slack covers that
    inv_g, inv_w = 1.0 / g, 1.0 / w
    for q in range(len(ids)):
        i = ids[q]
        z = np.float64(points[i, 2])
        y = np.float64(points[i, 1])
        s = min(int((z - zmin) * inv_g), nslab - 1)
        c = min(int((points[i, 0] - xmin) * inv_w), ncell - 1)
        ext[s, c, 0] = max(ext[s, c, 0], -y)  # min/max, not branches: these are unpredictable
        ext[s, c, 1] = max(ext[s, c, 1], y)
        zlo[s] = min(zlo[s], z)
        zhi[s] = max(zhi[s], z)
    px = np.empty(2 * ncell + 2)
    py = np.empty(2 * ncell + 2)
    hx = np.empty(4 * ncell + 5)
    hy = np.empty(4 * ncell + 5)
    out = np.empty((16 * nslab, 3))  # grown by doubling: a bound from ncell would be large to allocate
    total = 0
    for s in range(nslab):
        if zlo[s] > zhi[s]:
            continue
        # the corners of each occupied column's rectangle [x, x + w] x [ylo, yhi] contain its
        # points; on each grid line x = xmin + k w only the lowest and highest corner can be a hull
        # vertex, and the lines come in x order, so the hull needs no sort
        m = 0
        for k in range(ncell + 1):
            lo = np.inf
            hi = -np.inf
            if k < ncell:
                lo = -ext[s, k, 0]
                hi = ext[s, k, 1]
            if k > 0:
                lo = min(lo, -ext[s, k - 1, 0])
                hi = max(hi, ext[s, k - 1, 1])
            if lo > hi:
                continue  # no column on either side of this line is occupied
            px[m], py[m] = xmin + k * w, lo
            m += 1
            if hi > lo:
                px[m], py[m] = xmin + k * w, hi
                m += 1
        nh = monotone_chain(px, py, m, hx, hy)
        two = zhi[s] > zlo[s]
        need = total + (2 * nh if two else nh)
        if need > out.shape[0]:
            grown = np.empty((max(2 * out.shape[0], need), 3))
            grown[:total] = out[:total]
            out = grown
        for i in range(nh):
            out[total, 0], out[total, 1], out[total, 2] = hx[i], hy[i], zlo[s]
            total += 1
            if two:
                out[total, 0], out[total, 1], out[total, 2] = hx[i], hy[i], zhi[s]
                total += 1
    return out[:total]


THREE_PIECE_GAIN = 0.85  # a three-piece cut must beat the best two-piece cut by 15 % ...
THREE_PIECE_RATIO = 0.5  # ... and halve the part's box volume
SLABS = 32  # slabs per part at most: the prism over a slab overestimates a round top by ~1/(2 SLABS^2)


def hull_vertices(
    points: NDArray[np.floating], slab: float, cell: float = 0.001, ids: NDArray[np.intp] | None = None
) -> NDArray[np.float64]:
    """Vertices whose convex hull contains ``points`` (k, 3) (or ``points[ids]``): per horizontal
    slab (at most ``SLABS``, at least ``slab`` thick), the 2-D convex hull of the slab's points at
    its lowest and highest z.

    To stay linear in the number of points, each slab's points are first reduced to the corners of
    the rectangles ``[x, x + cell] x [y_min, y_max]`` of ``cell``-wide columns (which contain them),
    so the hull is at most ``cell`` metres looser than the exact one."""
    p = np.ascontiguousarray(
        points, dtype=points.dtype if points.dtype in (np.float32, np.float64) else np.float64
    )
    idx = np.arange(len(p)) if ids is None else np.asarray(ids, dtype=np.intp)
    if len(idx) == 0:
        return np.empty((0, 3))
    return _slab_hulls(p, idx, float(slab), SLABS, float(cell))


Visibility = Callable[[NDArray[np.float64]], NDArray[np.bool_]]
"""Table-frame points (k, 3) -> True where the camera saw through them (free space)."""


@numba.njit(cache=True, nogil=True)
def _virtual(
    obs: NDArray[np.floating],
    seed: NDArray[np.intp],
    rest_height: float,
    levels: int,
    view: NDArray[np.float64],
    hidden_max: float,
) -> NDArray[np.float64]:
    """Columns under the ``seed`` points (``levels`` per column, z = 0 included) when the object
    rests on the table, and one copy of the seeds and columns shifted along the unit ``view`` (zero:
    none) by the object's width across the view minus its depth along it (at most ``hidden_max``)."""
    n = obs.shape[0]
    zmin = np.inf
    ulo, uhi, vlo, vhi = np.inf, -np.inf, np.inf, -np.inf
    vx, vy = view[0], view[1]
    for i in range(n):  # one pass over the points: lowest z, extents across and along the view
        x, y = np.float64(obs[i, 0]), np.float64(obs[i, 1])
        zmin = min(zmin, np.float64(obs[i, 2]))
        u = -vy * x + vx * y
        v = vx * x + vy * y
        ulo, uhi, vlo, vhi = min(ulo, u), max(uhi, u), min(vlo, v), max(vhi, v)
    ns = len(seed)
    ncol = levels if zmin < rest_height else 0
    shift = 0.0
    if vx != 0.0 or vy != 0.0:
        shift = min((uhi - ulo) - (vhi - vlo), hidden_max)
    copies = 2 if shift > 1e-3 else 1
    out = np.empty((copies * ns * ncol + (copies - 1) * ns, 3))
    m = 0
    for k in range(ncol):
        f = k / levels
        for q in range(ns):
            i = seed[q]
            out[m, 0], out[m, 1], out[m, 2] = obs[i, 0], obs[i, 1], np.float64(obs[i, 2]) * f
            m += 1
    if copies == 2:  # one copy of the columns and the seeds: each part's hull fills the space between
        for r in range(ns * ncol):
            out[m, 0], out[m, 1], out[m, 2] = out[r, 0] + shift * vx, out[r, 1] + shift * vy, out[r, 2]
            m += 1
        for q in range(ns):
            i = seed[q]
            out[m, 0], out[m, 1], out[m, 2] = (
                np.float64(obs[i, 0]) + shift * vx,
                np.float64(obs[i, 1]) + shift * vy,
                obs[i, 2],
            )
            m += 1
    return out


def virtual_points(
    obs: NDArray[np.floating],
    view_xy: NDArray[np.float64] | None,
    config: FitConfig,
    free: Visibility | None,
    rng: np.random.Generator,
) -> NDArray[np.float64]:
    """Virtual points for the unseen bottom and back of an object, carved by ``free`` (see the
    module docstring); without ``free`` nothing is carved (more conservative)."""
    seed = (
        np.arange(len(obs))
        if len(obs) <= config.virtual_samples
        else rng.integers(0, len(obs), config.virtual_samples)
    )
    view = np.zeros(2)
    if config.hidden_depth and view_xy is not None and np.linalg.norm(view_xy) > 1e-6:
        view = np.asarray(view_xy, dtype=np.float64) / np.linalg.norm(view_xy)
    levels = config.column_levels if config.extend_to_table else 0
    virt = _virtual(obs, seed, float(config.rest_height), int(levels), view, float(config.hidden_max))
    if free is not None and len(virt):
        virt = virt[~free(virt)]
    return virt


def _box_volume(lo: NDArray[np.float64], hi: NDArray[np.float64], floor: float) -> float:
    """Volume of the box [lo, hi], each side at least ``floor``."""
    return math.prod(max(float(b - a), floor) for a, b in zip(lo, hi))


@numba.njit(cache=True, nogil=True)
def _box(lo: NDArray[np.float64], hi: NDArray[np.float64], i: int, floor: float) -> float:
    """Volume of the box of row ``i`` of the running extents, each side at least ``floor``."""
    return max(hi[i, 0] - lo[i, 0], floor) * max(hi[i, 1] - lo[i, 1], floor) * max(hi[i, 2] - lo[i, 2], floor)


@numba.njit(cache=True, nogil=True)
def _best_cut(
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
    """Kernel of :func:`best_cut`: (volume, axis, first threshold, second threshold, thresholds).
    ``orders`` (3, n): the points' order along each axis (any order among equal coordinates gives
    the same result: a cut never separates equal coordinates)."""
    n = local.shape[0]
    best, best_ax, best_t = np.inf, -1, 0.0
    if n < 2 * min_count:
        return best, best_ax, best_t, 0.0, 0
    b3, b3_ax, b3_t1, b3_t2 = np.inf, -1, 0.0, 0.0
    s = np.empty((n, 3))
    lo = np.empty((n, 3))
    hi = np.empty((n, 3))
    rlo = np.empty((n, 3))
    rhi = np.empty((n, 3))
    left = np.empty(n)
    whole = 0.0
    for ax in range(3):
        order = orders[ax]
        for i in range(n):
            for d in range(3):
                s[i, d] = local[order[i], d]
        for d in range(3):  # prefix and suffix extents: the boxes of s[: i + 1] and s[i:]
            lo[0, d] = hi[0, d] = s[0, d]
            rlo[n - 1, d] = rhi[n - 1, d] = s[n - 1, d]
        for i in range(1, n):
            for d in range(3):
                lo[i, d] = min(lo[i - 1, d], s[i, d])
                hi[i, d] = max(hi[i - 1, d], s[i, d])
                j = n - 1 - i
                rlo[j, d] = min(rlo[j + 1, d], s[j, d])
                rhi[j, d] = max(rhi[j + 1, d], s[j, d])
        whole = _box(lo, hi, n - 1, floor)
        a0, a1 = s[0, ax], s[n - 1, ax]
        # two pieces: the left holds s[: i + 1]; each side needs enough points and extent
        for i in range(n - 1):
            left[i] = _box(lo, hi, i, floor)
            if i < min_count - 1 or i >= n - min_count:
                continue
            if not (
                s[i, ax] < s[i + 1, ax] and s[i, ax] - a0 >= min_extent and a1 - s[i + 1, ax] >= min_extent
            ):
                continue
            total = left[i] + _box(rlo, rhi, i + 1, floor)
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
                total = left[ci - 1] + _box(mlo, mhi, 0, floor) + _box(rlo, rhi, cj, floor)
                if total < b3:
                    b3, b3_ax = total, ax
                    b3_t1 = 0.5 * (s[ci - 1, ax] + s[ci, ax])
                    b3_t2 = 0.5 * (s[cj - 1, ax] + s[cj, ax])
    # three pieces only for a strong gain: they also fit the shell-and-shadow point sets of plain
    # boxes and cans a little better than one box, and fewer, larger parts are preferred
    if b3 < gain3 * best and b3 < ratio3 * whole:
        return b3, b3_ax, b3_t1, b3_t2, 2
    return best, best_ax, best_t, 0.0, 0 if best_ax < 0 else 1


def best_cut(
    local: NDArray[np.float64],
    min_count: int,
    floor: float,
    min_extent: float = 0.0,
    bins: int = 32,
    split_ratio: float = 0.7,
) -> tuple[float, int, tuple[float, ...]]:
    """The cut of a part (in its frame) along one axis into two or three pieces minimising the
    pieces' total box volume: (total volume, axis, thresholds). Two pieces: every split point of
    the sorted coordinates; three pieces, along z only (a lamp: base, pole, shade; no single cut
    helps there): pairs of ``bins`` evenly spaced positions, tried when two pieces save less than
    ``split_ratio`` and taken when 15 % better than two and under half the part's box. Each piece
    keeps ``min_count`` points and ``min_extent`` metres along the axis; volume is inf when no cut
    qualifies. O(n log n + bins^2) per axis (numba: it runs once per tree node, on a few hundred
    points, where numpy's per-call overhead dominated)."""
    local = np.ascontiguousarray(local, dtype=np.float64)
    orders = np.argsort(local.T, axis=1)  # numpy's SIMD sort beats numba's several times
    v, ax, t1, t2, k = _best_cut(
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


@dataclass
class _Node:
    idx: NDArray[np.intp]  # search-sample indices in this part
    yaw: float
    box: float
    cut: tuple[float, int, tuple[float, ...]]
    children: list[_Node] | None = None


def _make_node(
    search: NDArray[np.float64], idx: NDArray[np.intp], min_count: int, config: FitConfig
) -> _Node:
    pts = search[idx]
    yaw = min_area_angle(pts[:, :2])
    local, lo, hi = _yawed(pts, yaw)
    floor = 2.0 * config.min_semi_axis
    return _Node(
        idx,
        yaw,
        _box_volume(lo, hi, floor),
        best_cut(local, min_count, floor, config.min_part_extent, split_ratio=config.split_ratio),
    )


def _pieces(local_axis: NDArray[np.float64], thresholds: tuple[float, ...]) -> NDArray[np.intp]:
    """Index of the piece (0, 1, 2) each coordinate falls in."""
    return np.searchsorted(np.asarray(thresholds), local_axis, side="left")


@numba.njit(cache=True, nogil=True)
def _partition(
    points: NDArray[np.float64], ids: NDArray[np.intp], yaw: float, ax: int, thresholds: NDArray[np.float64]
) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
    """``ids`` reordered by piece (stable) and the pieces' slice bounds: the piece of a point is the
    number of thresholds below its coordinate along ``ax`` of the frame rotated by ``yaw`` (the
    same arithmetic as :func:`_local` and :func:`_pieces`)."""
    c, s = math.cos(yaw), math.sin(yaw)
    n, nt = len(ids), len(thresholds)
    piece = np.empty(n, dtype=np.int64)
    bounds = np.zeros(nt + 2, dtype=np.intp)
    for q in range(n):
        i = ids[q]
        if ax == 0:
            v = points[i, 0] * c + points[i, 1] * s
        elif ax == 1:
            v = -points[i, 0] * s + points[i, 1] * c
        else:
            v = points[i, 2]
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
    node: _Node, points: NDArray[np.float64], ids: NDArray[np.intp], out: list[tuple[_Node, NDArray[np.intp]]]
) -> None:
    """Every point down the cuts of the tree to its leaf: (leaf, ids in increasing order)."""
    if node.children is None:
        out.append((node, ids))
        return
    _, ax, thr = node.cut
    order, bounds = _partition(points, ids, node.yaw, ax, np.asarray(thr, dtype=np.float64))
    for k, child in enumerate(node.children):
        _route(child, points, order[bounds[k] : bounds[k + 1]], out)


@numba.njit(cache=True, nogil=True)
def _maxima(a: NDArray[np.float64], order: NDArray[np.intp]) -> NDArray[np.intp]:
    """Indices of the rows of ``a`` (k, 3), visited in ``order`` (decreasing first column), that no
    earlier row dominates (>= in every column): a superset of the maximal rows."""
    front = np.empty(len(order), dtype=np.intp)
    f = 0
    for q in range(len(order)):
        i = order[q]
        dominated = False
        for r in range(f):
            j = front[r]
            if a[j, 0] >= a[i, 0] and a[j, 1] >= a[i, 1] and a[j, 2] >= a[i, 2]:
                dominated = True
                break
        if not dominated:
            front[f] = i
            f += 1
    return front[:f]


def fit_part(vertices: NDArray[np.float64], yaw: float, config: FitConfig) -> tuple[Superellipsoid, float]:
    """The superellipsoid rotated by ``yaw`` about z containing ``vertices`` (k, 3) grown by the
    margin, with the exponent of the smallest such shape. Returns (shape, containment scale).

    A superellipsoid's level grows with each absolute local coordinate, for every exponent and
    semi-axes; so its maximum over the vertices is attained on the vertices that no other vertex
    dominates in all three absolute coordinates about the centre (typically a tenth of them), and
    only those are evaluated (all of them: the exponent choice and the scale are exact)."""
    local, lo, hi = _yawed(vertices, yaw)
    mid = 0.5 * (lo + hi)
    half = np.maximum(0.5 * (hi - lo), config.min_semi_axis)
    R = rot_z(yaw)
    centre = R @ mid
    offset = np.abs(local - mid)
    front = vertices[_maxima(offset, np.argsort(-offset[:, 0]))]
    probe = front[:: max(1, len(front) // config.exponent_points)]
    # valid by construction (finite points, semi-axes >= min_semi_axis > 0, m >= 1, a rotation
    # about z), so the shapes skip validation; one batched evaluation for all candidate exponents
    candidates = [Superellipsoid.trusted(centre, half, float(m), R) for m in config.exponents]
    worst = levels(candidates, probe).max(axis=1)
    volumes = [c.volume() * float(w) ** 3 for c, w in zip(candidates, worst)]
    shape = candidates[int(np.argmin(volumes))]
    # the scale with the shape's own level (the one checked downstream), 1e-9 more so that
    # rounding (here, in the dominance test, in a later change of frame) cannot leave a point
    # outside; floored so that a degenerate part (all points at its centre) keeps positive axes
    scale = max(float(np.max(shape.level(front))) * (1.0 + config.margin) * (1.0 + 1e-9), 1e-9)
    return Superellipsoid.trusted(centre, half * scale, shape.exponent, R), scale


def fit_object(
    points: NDArray[np.floating],
    view_xy: NDArray[np.float64] | None = None,
    config: FitConfig | None = None,
    free: Visibility | None = None,
) -> ObjectFit:
    """Fit one object's observed points (k, 3), table frame, with up to ``max_parts`` superellipsoids.

    ``view_xy``: horizontal direction from the camera to the object (table frame), for the hidden
    back side (None: no back copies); ``free``: visibility test for carving the virtual points.
    Every observed point ends up with ``level * (1 + margin) <= 1`` in at least one part."""
    config = config or FitConfig()
    t0 = time.perf_counter()
    rng = np.random.default_rng(config.seed)
    obs = np.asarray(points)
    if obs.dtype not in (np.float32, np.float64):
        obs = obs.astype(np.float64)
    if obs.ndim != 2 or obs.shape[1] != 3 or not np.isfinite(obs).all():  # the shapes are built unchecked
        raise PerceptionError(
            f"fit_object: points must be a finite (k, 3) array, got shape {obs.shape}"
            + ("" if obs.ndim != 2 or obs.shape[1] != 3 else " with non-finite values")
        )
    n_obs = len(obs)
    virt = virtual_points(obs, view_xy, config, free, rng)
    # the observed points keep their precision (float32 from the depth image: the kernels read them
    # exactly into float64); the virtual ones, helpers only, are rounded to it
    allp = np.concatenate([obs, virt.astype(obs.dtype)])
    search = (
        allp if len(allp) <= config.search_points else allp[rng.integers(0, len(allp), config.search_points)]
    )
    search = search.astype(np.float64)
    min_count = max(8, int(config.min_part_fraction * len(search)))
    root = _make_node(search, np.arange(len(search)), min_count, config)
    leaves = [root]
    while len(leaves) < config.max_parts:
        # the leaf whose best cut saves the most volume, if it saves enough
        gains = [
            (lf.box - lf.cut[0], k) for k, lf in enumerate(leaves) if lf.cut[0] < config.split_ratio * lf.box
        ]
        if not gains:
            break
        _, k = max(gains)
        if len(leaves) + len(leaves[k].cut[2]) > config.max_parts:  # a three-piece cut would exceed the count
            leaves[k].cut = best_cut(
                _local(search[leaves[k].idx], leaves[k].yaw),
                min_count,
                2.0 * config.min_semi_axis,
                config.min_part_extent,
                bins=0,
            )
            continue
        leaf = leaves.pop(k)
        _, ax, thr = leaf.cut
        piece = _pieces(_local(search[leaf.idx], leaf.yaw)[:, ax], thr)
        leaf.children = [
            _make_node(search, leaf.idx[piece == j], min_count, config) for j in range(len(thr) + 1)
        ]
        leaves += leaf.children
    routed: list[tuple[_Node, NDArray[np.intp]]] = []
    _route(root, allp, np.arange(len(allp)), routed)
    parts: list[FittedPart] = []
    n_support = 0
    for node, ids in routed:
        own = ids[: int(np.searchsorted(ids, n_obs))]  # ids are increasing: the observed ones first
        if len(own) == 0:
            continue  # only virtual points: nothing observed to protect
        verts = hull_vertices(allp, config.slab, ids=ids)
        shape, scale = fit_part(verts, node.yaw, config)
        probe = allp[own[:: max(1, len(own) // 256)]]
        parts.append(
            FittedPart(shape, int(len(own)), int(len(verts)), scale, float(shape.level(probe).mean()))
        )
        n_support += len(verts)
    parts.sort(key=lambda p: (p.shape.center[2], p.shape.center[0]))
    volume = float(sum(p.shape.volume() for p in parts))
    return ObjectFit(
        parts,
        volume,
        root.box,
        (time.perf_counter() - t0) * 1000.0,
        {"virtual_points": len(virt), "hull_vertices": n_support, "parts": len(parts)},
    )
