"""The per-object steps of :mod:`perception.fit` as few compiled calls (the fit's speed at 1280x720:
its cost was the Python between some fifty small calls per object, not the arithmetic).

* :func:`prepare`: the points checked finite, arranged (core, loose, room for the columns), the
  virtual samples drawn, the columns and the copy behind built (:mod:`perception.hidden`);
* :func:`search_frame`: the carved columns written in, the cut search's sample drawn, oriented by
  its footprint's minimum-area rectangle (its sort orders: perception.cut_tree.sort_orders);
* :func:`reflections`: every part's hidden fill (its reflection, :func:`perception.hidden.reflect`)
  in one array, so that the caller carves them in one visibility test;
* :func:`fit_leaves`: every part's shape (:func:`perception.hulls.slab_hulls`, the footprint's
  orientation, :func:`perception.scaling.best_shape_kernel`), its columns' check and refit
  (perception.fit's ``UNEXPLAINED`` rule) and its tightness statistic.

Each step computes exactly what the Python sequence it replaces computed, in the same order, with
the same kernels; so does the containment: every observed point is routed to one part, and each
part is scaled over the hull vertices of all of its observed points (perception.fit's docstring).
The one difference: the centre a part's columns are tested against is rotated in compiled code
(the shape's own centre by numpy, which may round its last bit otherwise): that test only decides
which hidden points join the fill, never whether an observed point is contained (the tightness
statistic, mean level, uses it too). The scale is evaluated over fewer vertices (:func:`_farther`:
of two one above the other, the nearer in z cannot hold the largest level), with the same result.
Measured on m2t2, uois, gqcnn-bin, gqcnn-clutter, osd-clutter: every obstacle bit for bit the same.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numpy.typing import NDArray

from perception.geometry import polygon_min_area_yaw
from perception.hidden import arrange_finite, back_copy, columns, draw, reflect
from perception.hulls import SLABS, footprint_yaw, slab_hulls
from perception.orientation import choose_yaw
from perception.scaling import levels_kernel, mean_level_kernel, yawed

FOOTPRINT_CELL = 0.002  # m: as perception.tree.FOOTPRINT_CELL (the root's orientation)
LEAF_COLUMNS = (
    12  # fit_leaves' row: yaw, mid (3), axes (3), exponent index, scale, volume, vertices, mean level
)


@numba.njit(cache=True, nogil=True)
def prepare(
    obs: NDArray[np.floating],
    core: NDArray[np.bool_],
    loose: NDArray[np.floating],
    virtual_samples: int,
    levels: int,
    seed: int,
    rest_height: float,
    hidden_depth: bool,
    view: NDArray[np.float64],
    hidden_max: float,
) -> tuple[bool, NDArray[np.floating], int, int, float, NDArray[np.intp], NDArray[np.float64], int]:
    """(finite, arranged points, core count, observed count, lowest z, virtual seed rows, the
    columns and then the copy behind in one array, the columns' count) of perception.fit.fit_object's
    set-up; nothing else when a point is not finite."""
    finite, allp, n_core, n_obs, zlow = arrange_finite(obs, core, loose, virtual_samples * levels)
    if not finite:
        return False, allp, 0, 0, 0.0, np.empty(0, dtype=np.intp), np.empty((0, 3)), 0
    sd = draw(np.arange(n_core), virtual_samples, seed)
    head = allp[:n_core]
    cols = columns(head, sd, rest_height, levels) if levels else np.empty((0, 3))
    back = back_copy(head, sd, cols, view, hidden_max) if hidden_depth else np.empty((0, 3))
    both = np.empty((cols.shape[0] + back.shape[0], 3))
    both[: cols.shape[0]] = cols
    both[cols.shape[0] :] = back
    return True, allp, n_core, n_obs, zlow, sd, both, cols.shape[0]


@numba.njit(cache=True, nogil=True)
def search_frame(
    allp: NDArray[np.floating],
    n_core: int,
    n_obs: int,
    both: NDArray[np.float64],
    n_cols: int,
    kept: NDArray[np.bool_],
    search_points: int,
    seed: int,
) -> tuple[NDArray[np.floating], NDArray[np.float64], float]:
    """The points with the columns (the first ``n_cols`` rows of ``both``, where ``kept``: not
    carved) written after the observed ones, and the cut search's sample (of the core points, the
    columns and the copy behind, rounded to the points' precision) in the frame of its
    footprint's minimum-area rectangle, and that yaw."""
    nc = 0
    for q in range(n_cols):
        if kept[q]:
            allp[n_obs + nc, 0], allp[n_obs + nc, 1], allp[n_obs + nc, 2] = both[q, 0], both[q, 1], both[q, 2]
            nc += 1
    back = both[n_cols:][kept[n_cols:]]
    pts = allp[: n_obs + nc]
    pick = draw(np.arange(n_core + nc + back.shape[0]), search_points, seed)
    one = np.empty(1, dtype=allp.dtype)  # rounding to the points' precision (back.astype(dtype))
    search = np.empty((len(pick), 3))
    for q in range(len(pick)):
        r = pick[q] if pick[q] < n_core else pick[q] + (n_obs - n_core)
        for k in range(3):
            if r < pts.shape[0]:
                search[q, k] = np.float64(pts[r, k])
            else:
                one[0] = back[r - pts.shape[0], k]
                search[q, k] = np.float64(one[0])
    yaw = footprint_yaw(search, FOOTPRINT_CELL)
    return pts, yawed(search, yaw)[0], yaw


# long: every part's fill, the whole object's reflection or each piece's, in one array
@numba.njit(cache=True, nogil=True)
def reflections(
    allp: NDArray[np.floating],
    n_core: int,
    n_obs: int,
    grouped: NDArray[np.intp],
    bounds: NDArray[np.intp],
    whole_seed: NDArray[np.intp],
    virtual_samples: int,
    seed: int,
    rest_height: float,
    piece_rest: float,
    bottom: bool,
    view: NDArray[np.float64],
    hidden_max: float,
) -> tuple[NDArray[np.float64], NDArray[np.intp]]:
    """The fill of each part (rows ``bounds[k]:bounds[k + 1]`` of ``grouped``: its ids, increasing),
    concatenated, and its bounds: one part, the whole object's reflection over ``whole_seed``;
    several, each piece's reflection over a draw of its core points (seed ``seed + k``), flipped
    onto the table below ``piece_rest``; none for a part without core points."""
    nl = len(bounds) - 1
    parts = []
    fb = np.zeros(nl + 1, dtype=np.intp)
    for k in range(nl):
        every = grouped[bounds[k] : bounds[k + 1]]
        n_own = np.searchsorted(every, n_obs)
        ids = every[:n_own]
        if nl == 1:
            virt = reflect(allp, np.arange(n_obs), whole_seed, rest_height, bottom, view, hidden_max)
        else:
            own = ids[: np.searchsorted(ids, n_core)]
            if len(own) == 0:
                virt = np.empty((0, 3))
            else:
                sample = draw(own, virtual_samples, seed + k)
                virt = reflect(allp, ids, sample, piece_rest, bottom, view, hidden_max)
        parts.append(virt)
        fb[k + 1] = fb[k] + virt.shape[0]
    out = np.empty((fb[nl], 3))
    for k in range(nl):
        out[fb[k] : fb[k + 1]] = parts[k]
    return out, fb


@numba.njit(cache=True, nogil=True)
def _farther(verts: NDArray[np.float64]) -> NDArray[np.float64]:
    """The hull vertices without the nearer (in z, to the middle of their z range) of each two one
    above the other (a slab's hull at its lowest and highest z: consecutive rows; both kept when
    as near). The same box in every yaw (each x, y is kept; the lowest and highest z are the
    farthest), and no vertex dropped can hold the largest level (it is monotone in each |r_j|,
    rounded too: the products of perception.scaling; a pow of an unusual exponent within an ulp,
    which the scale's 1e-9 covers): best_shape_kernel's answer is unchanged at half the work."""
    n = verts.shape[0]
    zlo, zhi = np.inf, -np.inf
    for i in range(n):
        zlo, zhi = min(zlo, verts[i, 2]), max(zhi, verts[i, 2])
    mid = 0.5 * (zlo + zhi)  # as perception.scaling's box centre
    out = np.empty((n, 3))
    m, i = 0, 0
    while i < n:
        j = i
        if i + 1 < n and verts[i, 0] == verts[i + 1, 0] and verts[i, 1] == verts[i + 1, 1]:
            a, b = abs(verts[i, 2] - mid), abs(verts[i + 1, 2] - mid)
            if a == b:  # as near: both (a flat part's one slab holds its lowest and highest z)
                out[m] = verts[i]
                m += 1
                j = i + 1
            elif b > a:
                j = i + 1
            i += 1
        out[m] = verts[j]
        m += 1
        i += 1
    return out[:m]


@numba.njit(cache=True, nogil=True)
def _shape(
    allp: NDArray[np.floating],
    ids: NDArray[np.intp],
    fill: NDArray[np.float64],
    yaw: float,
    near: NDArray[np.float64],
    tie: float,
    slab: float,
    cell: float,
    same_yaw: float,
    min_semi_axis: float,
    exps: NDArray[np.float64],
    factors: NDArray[np.float64],
    margin: float,
    row: NDArray[np.float64],
) -> None:
    """perception.fit's ``_shape_over``: the part's hull vertices and footprint, its orientation
    (:func:`choose_yaw`), the shape scaled to contain the vertices; into ``row``."""
    verts, foot = slab_hulls(allp, ids, fill, slab, SLABS, cell)
    red = _farther(verts)
    other = polygon_min_area_yaw(foot)
    chosen, mid, half, e, worst = choose_yaw(
        red, yaw, other, near, tie, same_yaw, min_semi_axis, exps, factors
    )
    scale = max(worst * (1.0 + margin) * (1.0 + 1e-9), 1e-9)
    row[0] = chosen
    for d in range(3):
        row[1 + d] = mid[d]
        row[4 + d] = max(half[d] * scale, min_semi_axis)  # longer axes only lower every level
    row[7], row[8] = e, scale
    row[9] = 8.0 * (row[4] * row[5] * row[6]) * factors[e]
    row[10] = verts.shape[0]


@numba.njit(cache=True, nogil=True)
def _frame(row: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Centre and rotation (about z by the row's yaw) of a shape row."""
    c, s = math.cos(row[0]), math.sin(row[0])
    R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    centre = np.array([c * row[1] - s * row[2], s * row[1] + c * row[2], row[3]])
    return centre, R


# long: each part's shape, its columns' check and refit, its statistic, as perception.fit's _fit_leaf
@numba.njit(cache=True, nogil=True)
def fit_leaves(
    allp: NDArray[np.floating],
    n_obs: int,
    grouped: NDArray[np.intp],
    bounds: NDArray[np.intp],
    fills: NDArray[np.float64],
    fill_bounds: NDArray[np.intp],
    kept: NDArray[np.bool_],
    yaw: float,
    near: NDArray[np.float64],
    tie: float,
    slab: float,
    cell: float,
    same_yaw: float,
    min_semi_axis: float,
    exps: NDArray[np.float64],
    factors: NDArray[np.float64],
    margin: float,
    unexplained: float,
    unexplained_points: int,
) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """Per part (rows of ``grouped`` between ``bounds``; the fills between ``fill_bounds``, where
    ``kept``: not carved): its row (LEAF_COLUMNS) and its observed and fill point counts (0
    observed: only virtual points, no shape); ``near``: the neighbours' points (k, 2) a round
    part may face (:func:`choose_yaw`, within ``tie``). A part whose
    columns lie beyond level ``unexplained`` of its shape at more than ``unexplained_points`` is
    refitted with them in its fill (perception.fit's docstring)."""
    nl = len(bounds) - 1
    rows = np.zeros((nl, LEAF_COLUMNS))
    counts = np.zeros((nl, 2), dtype=np.int64)
    for k in range(nl):
        every = grouped[bounds[k] : bounds[k + 1]]
        n_own = np.searchsorted(every, n_obs)
        if n_own == 0:
            continue
        ids, col = every[:n_own], every[n_own:]
        fill = fills[fill_bounds[k] : fill_bounds[k + 1]][kept[fill_bounds[k] : fill_bounds[k + 1]]]
        row = rows[k]
        _shape(
            allp, ids, fill, yaw, near, tie, slab, cell, same_yaw, min_semi_axis, exps, factors, margin, row
        )
        if len(col):
            centre, R = _frame(row)
            lv = levels_kernel(allp, col, centre, R, row[4:7].copy(), 2.0 * exps[int(row[7])])[0]
            far = col[lv > unexplained]
            if len(far) > unexplained_points:
                # hidden volume the reflection does not account for: the far columns join the fill
                more = np.empty((fill.shape[0] + len(far), 3))
                more[: fill.shape[0]] = fill
                for q in range(len(far)):
                    for d in range(3):
                        more[fill.shape[0] + q, d] = allp[far[q], d]
                _shape(
                    allp,
                    ids,
                    more,
                    yaw,
                    near,
                    tie,
                    slab,
                    cell,
                    same_yaw,
                    min_semi_axis,
                    exps,
                    factors,
                    margin,
                    row,
                )
        centre, R = _frame(row)
        probe = ids[:: max(1, len(ids) // 64)]
        row[11] = mean_level_kernel(allp, probe, centre, R, row[4:7].copy(), 2.0 * exps[int(row[7])])
        counts[k, 0], counts[k, 1] = n_own, fill.shape[0]
    return rows, counts


@numba.njit(cache=True, nogil=True)
def take_core(
    codes: NDArray[np.uint8], pixels: NDArray[np.intp], candidate: int, mark: int
) -> tuple[NDArray[np.bool_], bool]:
    """Which of a cluster's ``pixels`` (flat indices into ``codes``) are ``candidate`` (its core),
    whether that is all or none of them (no mask needed), and every one marked ``mark`` (one call:
    the fit reads the mask, never the codes)."""
    n = len(pixels)
    core = np.empty(n, dtype=np.bool_)
    k = 0
    for q in range(n):
        core[q] = codes[pixels[q]] == candidate
        k += core[q]
    for q in range(n):  # after reading them all (as the plain gather, then scatter)
        codes[pixels[q]] = mark
    return core, k == 0 or k == n


@numba.njit(cache=True, nogil=True)
def near_centres(
    points: NDArray[np.float64], centres: NDArray[np.float64], reach: NDArray[np.float64]
) -> NDArray[np.bool_]:
    """(n, s): point i within squared distance ``reach[j]`` of ``centres[j]`` (the squares summed
    x, y, z in that order from 0, as the numpy broadcast it replaces: the same values bit for bit)."""
    n, s = points.shape[0], centres.shape[0]
    out = np.empty((n, s), dtype=np.bool_)
    for i in range(n):
        for j in range(s):
            d2 = 0.0
            for k in range(3):
                t = points[i, k] - centres[j, k]
                d2 += t * t
            out[i, j] = d2 <= reach[j]
    return out
