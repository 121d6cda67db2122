"""Superellipsoids around one object's points, with guaranteed containment and splitting.

Points are in the table frame (metres; z up along the table normal, the table at z = 0). Each part
is a superellipsoid rotated about z only (objects stand on the table), with

* orientation: the yaw of the minimum-area rectangle around the part's footprint;
* centre and semi-axes: the box around the part's points in that orientation;
* exponent m: the candidate (``FitConfig.exponents``) whose scaled shape has the smallest volume
  (one m for all three axes: a can's flat top wants a large m as a box does, a ball m = 1);
* containment, by construction: the shape is scaled about its centre by
  ``k = max_i level(p_i) * (1 + margin)``. ``level`` is homogeneous of degree one in the offset from
  the centre, so after scaling every point has ``level <= 1 / (1 + margin)``: the point pushed out
  from the centre by the margin is still inside. Every observed point is routed to exactly one part
  and each part is scaled over all of its points, so each observed point is inside its part.

What the camera cannot see is filled in with virtual points, then *carved*: one is dropped when
the camera saw through it, so only space that is occluded or unobserved is assumed solid.

* the bottom: under a sample of the points of an object resting on the table (lowest point within
  ``rest_height``), columns of points down to z = 0. Under a can's top the columns are hidden
  behind its front and stay; under a lamp's shade the camera sees the table, so they go, and the
  lamp can be split;
* the back: if an object looks shallower along the horizontal viewing direction than it is wide (a
  can shows only its front half), the sample is also copied away from the camera by up to the
  difference (at most ``hidden_max``), assuming a footprint about as deep as it is wide.

Containment is checked on few points, exactly: the hull vertices of :mod:`perception.hulls`, of
which only those that no other vertex dominates in all three (|x|, |y|, |z|) about the centre
are evaluated (``level`` grows with each absolute coordinate). The scale carries a factor
1 + 1e-9 so that floating-point rounding cannot leave a point outside.

Splitting (non-convex objects: a lamp, an L-shape, two touching objects): greedy cuts found by
:mod:`perception.cuts`, kept when the pieces' boxes take less than ``split_ratio`` of the part's
box, up to ``max_parts``; the search runs on a subsample, then every point is routed down the cuts.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numba
import numpy as np
from numpy.typing import NDArray

from motion.superellipsoid import Superellipsoid
from perception.cuts import best_cut, box_volume
from perception.errors import ConfigError, PerceptionError
from perception.geometry import min_area_angle, rot_z
from perception.hulls import hull_vertices
from perception.scaling import mean_level, part_levels, volume_factors, yawed


@dataclass(frozen=True)
class FitConfig:
    """Fitting parameters (metres unless stated)."""

    margin: float = 0.05  # relative: every point p of the object has level(p) * (1 + margin) <= 1
    max_parts: int = 6
    split_ratio: float = 0.7  # keep a cut when the halves' boxes take less than this of the parent's
    min_part_extent: float = 0.02  # each half spans at least this along the cut axis
    exponents: tuple[float, ...] = (1.0, 1.5, 2.0, 3.0, 4.0, 8.0)  # candidates for m (closed-form: cheap)
    min_semi_axis: float = 0.005
    extend_to_table: bool = True
    rest_height: float = 0.08  # only objects whose lowest point is this close to the table rest on it
    virtual_samples: int = 200  # observed points that seed the virtual columns and back copies
    column_levels: int = 4  # virtual points per column (z = 0 included)
    hidden_depth: bool = True
    hidden_max: float = 0.08
    search_points: int = 800  # subsample size (observed and virtual points) for the cut search
    slab: float = 0.004  # minimum slab thickness of the containment hulls
    min_part_fraction: float = 0.05  # a part keeps at least this fraction of the search points
    small_points: int = 400  # fewer observed points: one box-shaped superellipsoid (fit_box), no search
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
            "column_levels": self.column_levels >= 1,
            "small_points": self.small_points >= 0,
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


def _local(points: NDArray[np.floating], yaw: float) -> NDArray[np.float64]:
    """Points (k, 3) in a frame rotated by ``yaw`` about z."""
    return yawed(points, yaw)[0]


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
    local, lo, hi = yawed(pts, yaw)
    floor = 2.0 * config.min_semi_axis
    return _Node(
        idx,
        yaw,
        box_volume(lo, hi, floor),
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


def fit_part(vertices: NDArray[np.float64], yaw: float, config: FitConfig) -> tuple[Superellipsoid, float]:
    """The superellipsoid rotated by ``yaw`` about z containing ``vertices`` (k, 3) grown by the
    margin, with the exponent of the smallest such shape. Returns (shape, containment scale).

    The largest level per candidate exponent is exact over the vertices (perception.scaling: only
    the non-dominated ones can hold it, all of them are evaluated), so are the choice and the scale."""
    exps = tuple(float(m) for m in config.exponents)
    mid, half, worst = part_levels(vertices, yaw, config.min_semi_axis, exps)
    best = int(np.argmin(volume_factors(exps) * worst**3))
    R = rot_z(yaw)
    # valid by construction (finite points, semi-axes >= min_semi_axis > 0, m >= 1, a rotation
    # about z), so the shape skips validation; 1e-9 more so that rounding (the level evaluated in
    # another frame downstream) cannot leave a point outside; floored so that a degenerate part
    # (all points at its centre) keeps positive axes
    scale = max(float(worst[best]) * (1.0 + config.margin) * (1.0 + 1e-9), 1e-9)
    return Superellipsoid.trusted(R @ mid, half * scale, exps[best], R), scale


# long: the fit of one object as the sequence docs/perception.md describes, step by step
def fit_object(
    points: NDArray[np.floating],
    view_xy: NDArray[np.float64] | None = None,
    config: FitConfig | None = None,
    free: Visibility | None = None,
    loose: NDArray[np.floating] | None = None,
) -> ObjectFit:
    """Fit one object's observed points (k, 3), table frame, with up to ``max_parts`` superellipsoids.

    ``view_xy``: horizontal direction from the camera to the object (table frame), for the hidden
    back side (None: no back copies); ``free``: visibility test for carving the virtual points;
    ``loose``: more observed points (flying pixels along the silhouette, the bottom rim) that are
    contained like the others but take no part in the cut search or the virtual points, so that
    their randomness from frame to frame does not change how the object is split.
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
    virt = virtual_points(obs, view_xy, config, free, rng)
    # the observed points keep their precision (float32 from the depth image: the kernels read them
    # exactly into float64); the virtual ones, helpers only, are rounded to it
    # one array: the observed points, the loose ones, the virtual ones; the cut search samples the
    # observed and virtual points only (the same draw as from their concatenation)
    n_core = len(obs)
    extra = [] if loose is None or not len(loose) else [np.asarray(loose, dtype=obs.dtype)]
    allp = np.concatenate([obs, *extra, virt.astype(obs.dtype)])
    n_obs = n_core + (len(extra[0]) if extra else 0)
    n_shaping = n_core + len(virt)
    pick = (
        np.arange(n_shaping)
        if n_shaping <= config.search_points
        else rng.integers(0, n_shaping, config.search_points)
    )
    search = allp[np.where(pick < n_core, pick, pick + (n_obs - n_core))].astype(np.float64)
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
        probe = own[:: max(1, len(own) // 256)]
        parts.append(FittedPart(shape, int(len(own)), int(len(verts)), scale, mean_level(allp, probe, shape)))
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


def fit_box(lo: NDArray[np.float64], hi: NDArray[np.float64], n_points: int, config: FitConfig) -> FittedPart:
    """A small object's one superellipsoid: the box [lo, hi] (fit frame, axis-aligned) with the
    largest candidate exponent m, scaled by ``3^(1/(2m)) (1 + margin) (1 + 1e-9)``: the box's
    corners have level ``3^(1/(2m))`` in the unscaled shape, so after scaling every corner, hence
    (level is convex) the whole box and every point in it, has level <= 1 / (1 + margin). No
    search, no hull: for the many small components a real frame has (speckle, far clutter)."""
    m = float(max(config.exponents))
    half = np.maximum(0.5 * (np.asarray(hi, float) - np.asarray(lo, float)), config.min_semi_axis)
    scale = 3.0 ** (1.0 / (2.0 * m)) * (1.0 + config.margin) * (1.0 + 1e-9)
    shape = Superellipsoid.trusted(0.5 * (np.asarray(lo, float) + hi), half * scale, m, np.eye(3))
    return FittedPart(shape, int(n_points), 8, scale, 1.0 / scale)
