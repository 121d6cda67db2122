"""What the camera cannot see of an object, as virtual points for :mod:`perception.fit`.

Points are in the table frame (metres; z up, the table at z = 0). The model is a *reflection*:
an object is assumed about as symmetric as a box, a can or a ball, so its hidden back and bottom
are its visible front and top reflected through its axis,

    p' = (2 c_x - p_x, 2 c_y - p_y, z_top - p_z)     (z flipped only when it rests on the table),

with the axis ``c`` across the horizontal viewing direction at the middle of the width ``W``, and
along it the farther of two estimates: half the assumed depth ``D = max(d, min(W, d + hidden_max))``
behind the front (``d`` the observed depth: a can shows only its front half), and the middle of the
top's highest centimetre (a box's or a can's top face, a ball's cap: about above the axis whatever
the footprint; the middle of its extent, not its mean, which the denser pixels of the faces turned
to the camera pull forward). The reflection of a point set's convex hull is the hull of its
reflection, so a ball's visible hemisphere and its reflection make the whole ball (round, m = 1),
a box's three visible faces the whole box. The highest point is always reflected, so the bottom
reaches the table exactly.

The reflection does not explain what *something else* hides (the lower half of an object behind
another, a part whose top is a neighbour's): the fitter also builds *columns* under a sample of the
points down to z = 0 (``levels`` per column), uses them for the cut search, and keeps them for a
part when more than a few of them lie well outside the reflected part's shape (perception.fit).

Every virtual point is *carved*: dropped where the camera saw through it or saw it (the test the
caller passes, :data:`Visibility`), so only occluded or unobserved space is assumed solid. None of
this touches the containment guarantee, which is over the observed points only.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numba
import numpy as np
from numpy.typing import NDArray

TOP_CAP = 0.01  # m: the highest points within this of the top locate the axis

Visibility = Callable[[NDArray[np.float64]], NDArray[np.bool_]]
"""Table-frame points (k, 3) -> True where the camera saw through them (free space)."""


@numba.njit(cache=True, nogil=True)
def draw(ids: NDArray[np.intp], k: int, seed: int) -> NDArray[np.intp]:
    """``ids`` if at most ``k`` of them, else ``k`` drawn with replacement by a 64-bit linear
    congruential generator seeded per call (the same draw for the same input; no global state,
    none of numpy's per-call set-up)."""
    if len(ids) <= k:
        return ids
    x = np.uint64(seed) * np.uint64(0x9E3779B97F4A7C15) + np.uint64(1)
    a, c = np.uint64(6364136223846793005), np.uint64(1442695040888963407)
    n = np.uint64(len(ids))
    out = np.empty(k, dtype=np.intp)
    for q in range(k):
        x = a * x + c  # modulo 2^64
        out[q] = ids[np.intp((x >> np.uint64(33)) % n)]
    return out


@numba.njit(cache=True, nogil=True)
def all_finite(points: NDArray[np.floating]) -> bool:
    """Whether every coordinate of ``points`` (k, 3) is finite (no temporary array)."""
    for i in range(points.shape[0]):
        for k in range(3):
            if not math.isfinite(points[i, k]):
                return False
    return True


@numba.njit(cache=True, nogil=True)
def columns(
    obs: NDArray[np.floating], seed: NDArray[np.intp], rest_height: float, levels: int
) -> NDArray[np.float64]:
    """Columns under the ``seed`` points (``levels`` per column, z = 0 included) when the object
    rests on the table (its lowest point below ``rest_height``); none otherwise."""
    zmin = np.inf
    for i in range(obs.shape[0]):
        zmin = min(zmin, np.float64(obs[i, 2]))
    ncol = levels if zmin < rest_height else 0
    out = np.empty((len(seed) * ncol, 3))
    m = 0
    for k in range(ncol):
        f = k / levels
        for q in range(len(seed)):
            i = seed[q]
            out[m, 0], out[m, 1], out[m, 2] = obs[i, 0], obs[i, 1], np.float64(obs[i, 2]) * f
            m += 1
    return out


@numba.njit(cache=True, nogil=True)  # long: extents, the top's extent and the reflection in one kernel
def reflect(
    points: NDArray[np.floating],
    ids: NDArray[np.intp],
    seed: NDArray[np.intp],
    rest_height: float,
    bottom: bool,
    view: NDArray[np.float64],
    hidden_max: float,
) -> NDArray[np.float64]:
    """The points ``points[seed]`` and the highest of ``points[ids]`` reflected through the axis of
    the part ``points[ids]`` (see the module docstring); ``view``: the unit horizontal viewing
    direction (zero: none, the table's x, the observed depth); z is flipped when ``bottom`` and the
    part's lowest point is below ``rest_height``."""
    zmin, zmax = np.inf, -np.inf
    ulo, uhi, vlo, vhi = np.inf, -np.inf, np.inf, -np.inf
    has_view = view[0] != 0.0 or view[1] != 0.0
    vx, vy = (view[0], view[1]) if has_view else (1.0, 0.0)
    top = ids[0] if len(ids) else 0
    for q in range(len(ids)):  # one pass: z range, extents across (u) and along (v) the view
        i = ids[q]
        x, y, z = np.float64(points[i, 0]), np.float64(points[i, 1]), np.float64(points[i, 2])
        if z > zmax:
            top = i
        zmin, zmax = min(zmin, z), max(zmax, z)
        u = -vy * x + vx * y
        v = vx * x + vy * y
        ulo, uhi, vlo, vhi = min(ulo, u), max(uhi, u), min(vlo, v), max(vhi, v)
    cap = zmax - min(TOP_CAP, 0.5 * (zmax - zmin))
    tlo, thi = np.inf, -np.inf
    for q in range(len(ids)):  # the top's extent along the view
        i = ids[q]
        if np.float64(points[i, 2]) >= cap:
            v = vx * np.float64(points[i, 0]) + vy * np.float64(points[i, 1])
            tlo, thi = min(tlo, v), max(thi, v)
    uc = 0.5 * (ulo + uhi)
    depth = vhi - vlo
    if has_view:
        depth = max(depth, min(uhi - ulo, depth + hidden_max))
    vc = vlo + 0.5 * depth
    if has_view and tlo <= thi:  # the farther estimate: the hidden back then reaches farther
        vc = max(vc, min(0.5 * (tlo + thi), vlo + 0.5 * (vhi - vlo + hidden_max)))
    cx, cy = vx * vc - vy * uc, vy * vc + vx * uc  # the axis, table frame
    flip = bottom and zmin < rest_height
    ns = len(seed)
    out = np.empty((ns + 1, 3))
    for q in range(ns + 1):
        i = seed[q] if q < ns else top
        out[q, 0] = 2.0 * cx - np.float64(points[i, 0])
        out[q, 1] = 2.0 * cy - np.float64(points[i, 1])
        out[q, 2] = zmax - np.float64(points[i, 2]) if flip else np.float64(points[i, 2])
    return out


@numba.njit(cache=True, nogil=True)
def arrange_finite(
    points: NDArray[np.floating], core: NDArray[np.bool_], loose: NDArray[np.floating], room: int
) -> tuple[bool, NDArray[np.floating], int, int, float]:
    """One array for the fit: the ``core`` points of ``points`` first, then the others and
    ``loose``, then ``room`` free rows (for the columns), in the points' own precision; returns
    whether every coordinate is finite (the shapes are built unchecked), it, the counts of core
    and observed points and the observed points' lowest z. One pass, no temporary copies."""
    n = points.shape[0]
    n_core = 0
    for i in range(n):
        n_core += core[i]
    n_obs = n + loose.shape[0]
    out = np.empty((n_obs + room, 3), dtype=points.dtype)
    zlow = np.inf
    finite = True
    a, b = 0, n_core
    for i in range(n):  # element copies: a row slice (out[a] = points[i]) makes two views a row (~35 ns)
        r = a if core[i] else b
        out[r, 0], out[r, 1], out[r, 2] = points[i, 0], points[i, 1], points[i, 2]
        finite &= math.isfinite(out[r, 0]) & math.isfinite(out[r, 1]) & math.isfinite(out[r, 2])
        zlow = min(zlow, np.float64(out[r, 2]))
        if core[i]:
            a += 1
        else:
            b += 1
    for i in range(loose.shape[0]):
        out[b, 0], out[b, 1], out[b, 2] = loose[i, 0], loose[i, 1], loose[i, 2]
        finite &= math.isfinite(out[b, 0]) & math.isfinite(out[b, 1]) & math.isfinite(out[b, 2])
        zlow = min(zlow, np.float64(out[b, 2]))
        b += 1
    return finite, out, n_core, n_obs, zlow


@numba.njit(cache=True, nogil=True)
def arrange(
    points: NDArray[np.floating], core: NDArray[np.bool_], loose: NDArray[np.floating], room: int
) -> tuple[NDArray[np.floating], int, int, float]:
    """:func:`arrange_finite` without the finiteness."""
    _, out, n_core, n_obs, zlow = arrange_finite(points, core, loose, room)
    return out, n_core, n_obs, zlow


@numba.njit(cache=True, nogil=True)
def sample_rows(
    points: NDArray[np.floating], more: NDArray[np.floating], rows: NDArray[np.intp]
) -> NDArray[np.float64]:
    """Rows ``rows`` of the concatenation ``[points, more]`` (row ``len(points) + j`` is
    ``more[j]``), in float64, without building it (the cut search's sample of a large object)."""
    n = points.shape[0]
    out = np.empty((len(rows), 3))
    for q in range(len(rows)):
        r = rows[q]
        for k in range(3):
            out[q, k] = np.float64(points[r, k]) if r < n else np.float64(more[r - n, k])
    return out


def unit_view(view_xy: NDArray[np.float64] | None, enabled: bool) -> NDArray[np.float64]:
    """The unit horizontal viewing direction for the hidden back; zero for none."""
    if enabled and view_xy is not None:
        norm = math.hypot(float(view_xy[0]), float(view_xy[1]))
        if norm > 1e-6:
            return np.array([view_xy[0] / norm, view_xy[1] / norm], dtype=np.float64)
    return np.zeros(2)


def carve(virt: NDArray[np.float64], free: Visibility | None) -> NDArray[np.float64]:
    """``virt`` without the points ``free`` says the camera saw through (all kept without it)."""
    return virt[~free(virt)] if free is not None and len(virt) else virt


@numba.njit(cache=True, nogil=True)
def back_copy(
    obs: NDArray[np.floating],
    seed: NDArray[np.intp],
    cols: NDArray[np.float64],
    view: NDArray[np.float64],
    hidden_max: float,
) -> NDArray[np.float64]:
    """The ``seed`` points and the columns ``cols`` shifted along the unit ``view`` by the object's
    width across it minus its depth along it (at most ``hidden_max``; none under 1 mm or without a
    view): the cut search's picture of the hidden back (a shifted copy keeps an L an L, where the
    reflection would fill its corner)."""
    vx, vy = view[0], view[1]
    if vx == 0.0 and vy == 0.0:
        return np.empty((0, 3))
    ulo, uhi, vlo, vhi = np.inf, -np.inf, np.inf, -np.inf
    for i in range(obs.shape[0]):
        x, y = np.float64(obs[i, 0]), np.float64(obs[i, 1])
        u, v = -vy * x + vx * y, vx * x + vy * y
        ulo, uhi, vlo, vhi = min(ulo, u), max(uhi, u), min(vlo, v), max(vhi, v)
    shift = min((uhi - ulo) - (vhi - vlo), hidden_max)
    if shift <= 1e-3:
        return np.empty((0, 3))
    out = np.empty((len(seed) + cols.shape[0], 3))
    for q in range(len(seed)):
        i = seed[q]
        out[q, 0], out[q, 1], out[q, 2] = obs[i, 0] + shift * vx, obs[i, 1] + shift * vy, obs[i, 2]
    for q in range(cols.shape[0]):
        r = len(seed) + q
        out[r, 0], out[r, 1], out[r, 2] = cols[q, 0] + shift * vx, cols[q, 1] + shift * vy, cols[q, 2]
    return out
