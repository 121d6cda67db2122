"""Superellipsoids around one object's points, with guaranteed containment and splitting.

Points are in the table frame (metres; z up along the table normal, the table at z = 0). Each part
is a superellipsoid rotated about z only (objects stand on the table), with

* orientation: the smaller shape of the cut search's yaw (minimum-area rectangle of the search
  points) and the footprint's (of the part's own footprint, hidden side filled: a can's a disc);
  with neighbours' points ``near``, of those and the shape facing the nearest of them, the one
  leaving the widest gap to them (up to 2 cm) within ``FitConfig.neighbour_tie`` of the smallest
  volume: every square around a disc has the same area, one turned 45 degrees reaches 41 % of
  the radius further into a gap, and facing one neighbour can turn a corner to another;
* centre and semi-axes: the box around the part's hull vertices in that orientation;
* exponent m: the candidate (``FitConfig.exponents``) whose scaled shape has the smallest volume
  (one m for all three axes: a box and a standing can want a large m, their flat top and bottom
  rule; a ball m = 1);
* containment, by construction: the shape is scaled about its centre by
  ``k = max_i level(p_i) * (1 + margin)``. ``level`` is homogeneous of degree one in the offset from
  the centre, so after scaling every point has ``level <= 1 / (1 + margin)``: the point pushed out
  from the centre by the margin is still inside. Every observed point is routed to exactly one part
  and each part is scaled over all of its points, so each observed point is inside its part.

What the camera cannot see is filled in with virtual points (:mod:`perception.hidden`), carved
where the camera saw through them: the cut search sees columns under the object down to the table
(a prism, robust for deciding cuts whatever the shape); each final part is filled with its own
points reflected through its axis (its hidden back and bottom), and takes those of its columns
that lie beyond level ``UNEXPLAINED`` of the reflected part's shape (hidden by something else, not
explained by the symmetry) when more than ``UNEXPLAINED_POINTS`` do. So a ball gets a round shape
and an object seen only over a neighbour's top still reaches the table.

Flying pixels (the ``loose`` points: silhouette streaks between an object and what is behind it)
must be covered too, but each inflates the whole part it is routed to (the scale is uniform). With
``FitConfig.tails`` (off by default: more obstacles, a slower fit) a part is fitted to its core
points first; the loose points sticking out of it are grouped by the side they stick out of
(+-x, +-y, +-z of the part's frame) and each group gets a thin part of its own (``FittedPart.tail``) when the part and its tails take less volume than the part grown about
its centre to hold them (level is homogeneous: growing by the largest level holds them all) or
refitted over all its points, within ``max_parts``. A free gap beside an object is then not
filled by the box around its streaks.

Containment is checked on few points, exactly: the hull vertices of :mod:`perception.hulls`, every
one evaluated for every candidate exponent (:mod:`perception.scaling`). The scale carries a factor
1 + 1e-9 so that floating-point rounding cannot leave a point outside.

Splitting (non-convex objects: a lamp, an L-shape, two touching objects): greedy cuts
(:mod:`perception.tree`, :mod:`perception.cuts`), kept when the pieces' boxes take less than
``split_ratio`` of the part's box, up to ``max_parts``; the search runs on a subsample (the core
points, the columns and their copy shifted behind the object), then every point is routed down
the cuts. Every observed point is thus in one part or one of its tails: containment holds.

Speed: an object's fit is a handful of compiled calls (:mod:`perception.fit_kernels`: set-up,
search sample, every part's fill, every part's shape; :mod:`perception.cut_tree`: the tree grown,
every point routed) with the two visibility tests (carving) between them, the same arithmetic as
the step-by-step Python it replaced (kept for the tails and as the tests' reference), so the
shapes are bit for bit the same. With ``tails`` the parts are shaped one by one in Python.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np
from numpy.typing import NDArray

from motion.superellipsoid import Superellipsoid
from perception.cut_tree import split_and_route
from perception.cuts import best_cut
from perception.errors import ConfigError, PerceptionError
from perception.fit_kernels import fit_leaves, prepare, reflections, search_frame
from perception.geometry import polygon_min_area_yaw, rot_z
from perception.hidden import Visibility, all_finite, unit_view
from perception.hulls import hull_vertices, hulls_and_footprint
from perception.orientation import choose_yaw
from perception.scaling import levels, mean_level, part_levels, volume_factors

__all__ = [
    "FitConfig",
    "FittedPart",
    "ObjectFit",
    "Visibility",
    "best_cut",
    "box_shapes",
    "fit_box",
    "fit_object",
    "fit_part",
    "hull_vertices",
]

PIECE_BOTTOM = 0.01  # m: a piece whose lowest point is this close to the object's holds its bottom
SAME_YAW = 0.02  # rad: a footprint yaw this close to the search's is not tried again
TAIL_POINTS = 256  # a tail of at most this many points is fitted to them directly (no hull)
INSIDE = 1.0 / (1.0 + 1e-6)  # a loose point with a level below this / (1 + margin) is inside its part
UNEXPLAINED = 1.25  # a column point beyond this level of the reflected part's shape is unexplained ...
UNEXPLAINED_POINTS = 2  # ... and more than this many of them join the part's fill
NO_NEIGHBOURS = np.empty((0, 2))
HULL_CELL = 0.001  # m: column width of the containment hulls (perception.hulls' default)


@dataclass(frozen=True)
class FitConfig:
    """Fitting parameters (metres unless stated)."""

    margin: float = 0.05  # relative: every point p of the object has level(p) * (1 + margin) <= 1
    max_parts: int = 6
    split_ratio: float = 0.7  # keep a cut when the halves' boxes take less than this of the box (or save 2 l)
    min_part_extent: float = 0.02  # each half spans at least this along the cut axis
    exponents: tuple[float, ...] = (1.0, 1.5, 2.0, 3.0, 4.0, 8.0)  # candidates for m (closed-form: cheap)
    min_semi_axis: float = 0.005
    extend_to_table: bool = True
    rest_height: float = 0.08  # only objects whose lowest point is this close to the table rest on it
    virtual_samples: int = 200  # observed points that seed the virtual columns and reflections
    column_levels: int = 4  # virtual points per column (z = 0 included)
    hidden_depth: bool = True
    hidden_max: float = 0.08
    search_points: int = 800  # subsample size (observed and virtual points) for the cut search
    slab: float = 0.004  # minimum slab thickness of the containment hulls
    min_part_fraction: float = 0.05  # a part keeps at least this fraction of the search points
    small_points: int = 400  # fewer observed points: one box-shaped superellipsoid (fit_box), no search
    tails: bool = False  # flying pixels sticking out of a part get thin parts of their own (within max_parts)
    neighbour_tie: float = 0.3  # relative: a part leaving a wider gap to neighbours may be this larger
    neighbour_range: float = 0.10  # m: the points of objects this close (footprint boxes) may be faced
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
            "neighbour_tie": math.isfinite(self.neighbour_tie) and 0 <= self.neighbour_tie <= 1,
            "neighbour_range": math.isfinite(self.neighbour_range) and self.neighbour_range >= 0,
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
    tail: bool = False  # a thin part of its own for flying pixels sticking out of a part


@dataclass
class ObjectFit:
    parts: list[FittedPart]
    volume: float  # sum of the parts' volumes (m^3; overlaps counted twice)
    box_volume: float  # volume of the single box around all support points (for tightness)
    ms: float  # fitting time, milliseconds
    stats: dict[str, float] = field(default_factory=dict)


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
    axes = np.maximum(half * scale, config.min_semi_axis)  # longer axes only lower every level
    return Superellipsoid.trusted(R @ mid, axes, exps[best], R), scale


_Points = NDArray[np.float64]


def _leaf_shape(
    vertices: _Points, footprint: _Points, yaw: float, near: _Points, config: FitConfig
) -> tuple[Superellipsoid, float, float]:
    """:func:`fit_part` at the better of the cut search's ``yaw`` and the footprint's minimum-area
    rectangle, or facing the neighbours' points ``near`` (k, 2) within the tie (module docstring).
    Returns (shape, containment scale, volume)."""
    exps, arr, factors = _exponents(config.exponents)
    other, tie, small = polygon_min_area_yaw(footprint), config.neighbour_tie, config.min_semi_axis
    chosen, mid, half, e, worst = choose_yaw(vertices, yaw, other, near, tie, SAME_YAW, small, arr, factors)
    R = rot_z(float(chosen))
    scale = max(float(worst) * (1.0 + config.margin) * (1.0 + 1e-9), 1e-9)  # as in fit_part
    axes = np.maximum(half * scale, config.min_semi_axis)  # longer axes only lower every level
    volume = 8.0 * float(axes[0] * axes[1] * axes[2]) * float(volume_factors(exps)[e])
    return Superellipsoid.trusted(R @ mid, axes, exps[e], R), scale, volume


_Got = tuple[
    Superellipsoid, int, int, float, float, NDArray[np.intp]
]  # shape, points, vertices, scale, volume, probe


def _shape_over(
    allp: NDArray[np.floating],
    ids: NDArray[np.intp],
    fill: NDArray[np.float64],
    yaw: float,
    config: FitConfig,
    near: NDArray[np.float64] = NO_NEIGHBOURS,
) -> tuple[Superellipsoid, float, float, int]:
    verts, foot = hulls_and_footprint(allp, config.slab, ids=ids, extra=fill)
    shape, scale, vol = _leaf_shape(verts, foot, yaw, near, config)
    return shape, scale, vol, len(verts)


def _probe(ids: NDArray[np.intp]) -> NDArray[np.intp]:
    return ids[:: max(1, len(ids) // 64)]


# long: one part, its columns' check and its flying pixels' tails, in the order of the module docstring
def _fit_leaf(
    allp: NDArray[np.floating],
    ids: NDArray[np.intp],
    core: NDArray[np.intp],
    col: NDArray[np.intp],
    fill: NDArray[np.float64],
    yaw: float,
    near: NDArray[np.float64],
    budget: int,
    config: FitConfig,
) -> list[_Got]:
    """The shapes of one part: its observed points ``ids`` (the ``core`` ones first, then the loose
    ones), hidden ``fill``, columns ``col``. If the loose points sticking out of the shape over the
    core points, grouped by the side they stick out of, take less volume as thin parts of their
    own (at most ``budget`` of them), they get them (module docstring); every point of ``ids`` is
    inside one of the shapes returned."""
    shaping = core if len(core) and len(core) < len(ids) and budget > 0 else ids
    shape, scale, vol, nv = _shape_over(allp, shaping, fill, yaw, config, near)
    far = col[levels(allp, col, shape)[0] > UNEXPLAINED] if len(col) else col
    if len(far) > UNEXPLAINED_POINTS:
        # hidden volume the reflection does not account for (the part is occluded by something
        # else, or its top is not its own): the columns well outside its reflected shape too
        fill = np.concatenate([fill, allp[far].astype(np.float64)])
        shape, scale, vol, nv = _shape_over(allp, shaping, fill, yaw, config, near)
    if len(shaping) == len(ids):
        return [(shape, len(ids), nv, scale, vol, _probe(ids))]
    loose = ids[len(core) :]
    lv, side = levels(allp, loose, shape)
    out = lv > INSIDE / (1.0 + config.margin)  # not inside with the margin (and rounding slack)
    if not out.any():
        return [(shape, len(ids), nv, scale, vol, _probe(core))]
    tails: list[_Got] = []
    yaw_c = math.atan2(shape.rotation[1, 0], shape.rotation[0, 0])
    for g in np.unique(side[out]):
        mine = loose[out & (side == g)]
        if len(mine) <= TAIL_POINTS:  # few: the points themselves are the vertices, one yaw
            t_shape, t_scale = fit_part(allp[mine].astype(np.float64), yaw_c, config)
            t_vol, t_nv = float(t_shape.volume()), len(mine)
        else:
            t_shape, t_scale, t_vol, t_nv = _shape_over(allp, mine, np.empty((0, 3)), yaw_c, config)
        tails.append((t_shape, len(mine), t_nv, t_scale, t_vol, _probe(mine)))
    # the alternative: the part grown about its centre until its flying pixels are inside too
    # (level is homogeneous: dividing it by g holds them), or refitted over all of its points
    grow = float(lv.max()) * (1.0 + config.margin) * (1.0 + 1e-9)
    if len(tails) <= budget and vol + sum(t[4] for t in tails) < vol * grow**3:
        return [(shape, len(ids) - int(out.sum()), nv, scale, vol, _probe(core)), *tails]
    whole = _shape_over(allp, ids, fill, yaw, config, near)
    if whole[2] <= vol * grow**3:
        return [(whole[0], len(ids), whole[3], whole[1], whole[2], _probe(ids))]
    grown = shape.scaled(grow)
    return [(grown, len(ids), nv, scale * grow, vol * grow**3, _probe(ids))]


@lru_cache(maxsize=16)
def _exponents(
    exponents: tuple[float, ...],
) -> tuple[tuple[float, ...], NDArray[np.float64], NDArray[np.float64]]:
    """The candidate exponents as floats, as an array, and their volume factors (once per config)."""
    exps = tuple(float(m) for m in exponents)
    return exps, np.asarray(exps), volume_factors(exps)


def _refuse(obs: NDArray[np.floating], more: NDArray[np.floating]) -> None:
    """Raise for the first of the arrays that is not a finite (k, 3) one (the shapes are built
    unchecked)."""
    for a in (obs, more):
        if a.ndim != 2 or a.shape[1] != 3 or not all_finite(a):
            raise PerceptionError(
                f"fit_object: points must be a finite (k, 3) array, got shape {a.shape}"
                + ("" if a.ndim != 2 or a.shape[1] != 3 else " with non-finite values")
            )


def _empty(t0: float) -> ObjectFit:
    return ObjectFit(
        [],
        0.0,
        0.0,
        (time.perf_counter() - t0) * 1000.0,
        {"virtual_points": 0, "hull_vertices": 0, "parts": 0},
    )


# long: the fit of one object as the sequence docs/perception.md describes, step by step
def fit_object(
    points: NDArray[np.floating],
    view_xy: NDArray[np.float64] | None = None,
    config: FitConfig | None = None,
    free: Visibility | None = None,
    loose: NDArray[np.floating] | None = None,
    core: NDArray[np.bool_] | None = None,
    near: NDArray[np.floating] | None = None,
) -> ObjectFit:
    """Fit one object's observed points (k, 3), table frame, with up to ``max_parts`` superellipsoids.

    ``view_xy``: horizontal direction from the camera to the object (table frame), for the hidden
    back side (None: none); ``free``: visibility test for carving the virtual points; ``loose``,
    and the points where ``core`` (k,) is False: more observed points (flying pixels along the
    silhouette, the bottom rim) that are contained like the others but take no part in the cut
    search or the virtual points, so that their randomness from frame to frame does not change how
    the object is split (``core`` spares the caller the copies of splitting the points).
    Every observed point ends up with ``level * (1 + margin) <= 1`` in at least one part."""
    config = config or FitConfig()
    t0 = time.perf_counter()
    obs = np.asarray(points)
    if obs.dtype not in (np.float32, np.float64):
        obs = obs.astype(np.float64)
    more = np.empty((0, 3), dtype=obs.dtype) if loose is None else np.asarray(loose, dtype=obs.dtype)
    if any(a.ndim != 2 or a.shape[1] != 3 for a in (obs, more)):
        _refuse(obs, more)  # (finiteness: checked by the set-up kernel)
    mask = np.ones(len(obs), dtype=np.bool_) if core is None else np.asarray(core, dtype=np.bool_)
    if mask.shape != (len(obs),):
        raise PerceptionError(f"fit_object: core must be a ({len(obs)},) mask, got shape {mask.shape}")
    if core is not None and not mask.any() or not len(obs):
        mask = np.ones(len(obs), dtype=np.bool_)  # nothing but loose points: they shape the fit
        if not len(obs):
            obs, more = more, obs
            mask = np.ones(len(obs), dtype=np.bool_)
    if len(obs) == 0:
        return _empty(t0)
    near = NO_NEIGHBOURS if near is None else np.ascontiguousarray(near, dtype=np.float64).reshape(-1, 2)
    view = unit_view(view_xy, config.hidden_depth)
    mirrored = config.extend_to_table or bool(view.any())
    levels = config.column_levels if config.extend_to_table else 0
    # one array: the core points, the loose ones, room for the columns; the observed points keep
    # their precision (float32 from the depth image: the kernels read them exactly into float64),
    # the virtual ones, helpers only, are rounded to it (perception.fit_kernels: few compiled calls)
    ok, allp, n_core, n_obs, zlow, seed, both, n_cols = prepare(
        obs, mask, more, config.virtual_samples, levels, config.seed, config.rest_height,
        config.hidden_depth, view, config.hidden_max,
    )  # fmt: skip
    if not ok:
        _refuse(obs, more)
    # the columns and the copy behind carved, in one visibility test (per point)
    kept = ~free(both) if free is not None and len(both) else np.ones(len(both), dtype=np.bool_)
    # the cut search's sample: of the core points, the columns and their copy behind (the object
    # about as solid as the fill will make it, its shape kept)
    allp, local, yaw = search_frame(
        allp, n_core, n_obs, both, n_cols, kept, config.search_points, config.seed + 1
    )
    min_count = max(8, int(config.min_part_fraction * len(local)))
    grouped, bounds, root_box = split_and_route(
        local, yaw, allp, min_count, config.max_parts, 2.0 * config.min_semi_axis,
        config.min_part_extent, config.split_ratio,
    )  # fmt: skip
    n_leaves = len(bounds) - 1
    # a piece is flipped onto the table only if it holds the object's bottom (not a piece cut above)
    piece_rest = zlow + PIECE_BOTTOM if zlow < config.rest_height else -1.0
    fills, fb = np.empty((0, 3)), np.zeros(n_leaves + 1, dtype=np.intp)
    if mirrored:  # every part's reflection (the whole object's if not split), carved in one test
        fills, fb = reflections(
            allp, n_core, n_obs, grouped, bounds, seed, config.virtual_samples, config.seed + 2,
            config.rest_height, piece_rest, config.extend_to_table, view, config.hidden_max,
        )  # fmt: skip
    kept = ~free(fills) if free is not None and len(fills) else np.ones(len(fills), dtype=np.bool_)
    parts: list[FittedPart] = []
    n_support = n_virtual = 0
    volume = 0.0
    if config.tails:
        budget = config.max_parts - n_leaves  # parts left for the tails
        for k in range(n_leaves):
            every = grouped[bounds[k] : bounds[k + 1]]
            n_own = int(np.searchsorted(every, n_obs))  # ids are increasing: core, loose, then columns
            ids, col = every[:n_own], every[n_own:]
            if len(ids) == 0:
                continue  # only virtual points: nothing observed to protect
            fill = fills[fb[k] : fb[k + 1]][kept[fb[k] : fb[k + 1]]]
            core_ids = ids[: int(np.searchsorted(ids, n_core))]
            got = _fit_leaf(allp, ids, core_ids, col, fill, yaw, near, budget, config)
            budget -= len(got) - 1
            for j, (shape, n_points, n_verts, scale, vol, probe) in enumerate(got):
                ml = mean_level(allp, probe, shape)
                parts.append(FittedPart(shape, n_points, n_verts, scale, ml, j > 0))
                n_support += n_verts
                volume += vol
            n_virtual += len(fill)
    else:
        exps, exps_arr, factors = _exponents(config.exponents)
        rows, counts = fit_leaves(
            allp, n_obs, grouped, bounds, fills, fb, kept, yaw, near, config.neighbour_tie, config.slab,
            HULL_CELL, SAME_YAW,
            config.min_semi_axis, exps_arr, factors, config.margin, UNEXPLAINED, UNEXPLAINED_POINTS,
        )  # fmt: skip
        for k in range(n_leaves):
            if counts[k, 0] == 0:
                continue  # only virtual points: nothing observed to protect
            row = rows[k]
            R = rot_z(float(row[0]))
            # valid by construction (as fit_part's): the shape skips validation
            shape = Superellipsoid.trusted(R @ row[1:4], row[4:7].copy(), exps[int(row[7])], R)
            parts.append(FittedPart(shape, int(counts[k, 0]), int(row[10]), float(row[8]), float(row[11])))
            n_support += int(row[10])
            volume += float(row[9])
            n_virtual += int(counts[k, 1])
    parts.sort(key=lambda p: (p.shape.center[2], p.shape.center[0]))
    return ObjectFit(
        parts,
        volume,
        root_box,
        (time.perf_counter() - t0) * 1000.0,
        {"virtual_points": n_virtual, "hull_vertices": n_support, "parts": len(parts)},
    )


def box_shapes(
    lo: NDArray[np.float64], hi: NDArray[np.float64], config: FitConfig
) -> tuple[NDArray[np.float64], NDArray[np.float64], float, float]:
    """:func:`fit_box`'s shapes for boxes ``[lo, hi]`` (n, 3) at once: centres, semi-axes, m, scale."""
    m = float(max(config.exponents))
    half = np.maximum(0.5 * (hi - lo), config.min_semi_axis)
    scale = 3.0 ** (1.0 / (2.0 * m)) * (1.0 + config.margin) * (1.0 + 1e-9)
    return 0.5 * (lo + hi), half * scale, m, scale


def fit_box(lo: NDArray[np.float64], hi: NDArray[np.float64], n_points: int, config: FitConfig) -> FittedPart:
    """A small object's one superellipsoid: the box [lo, hi] (fit frame, axis-aligned) with the
    largest candidate exponent m, scaled by ``3^(1/(2m)) (1 + margin) (1 + 1e-9)``: the box's
    corners have level ``3^(1/(2m))`` in the unscaled shape, so after scaling every corner, hence
    (level is convex) the whole box and every point in it, has level <= 1 / (1 + margin). No
    search, no hull: for the many small components a real frame has (speckle, far clutter)."""
    centre, axes, m, scale = box_shapes(np.asarray(lo, float)[None], np.asarray(hi, float)[None], config)
    shape = Superellipsoid.trusted(centre[0], axes[0], m, np.eye(3))
    return FittedPart(shape, int(n_points), 8, scale, 1.0 / scale)
