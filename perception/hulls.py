"""Few points whose convex hull contains many: the containment check of :mod:`perception.fit`.

A part's points are cut into horizontal slabs and each slab replaced by the vertices of its 2-D
convex hull at the slab's lowest and highest z. Every point lies in the convex hull of those
vertices, and a superellipsoid's level is convex, so its maximum over the points is at most its
maximum over the vertices: scaling a shape to contain the vertices contains the points exactly.
"""

from __future__ import annotations

import numba
import numpy as np
from numpy.typing import NDArray

from perception.geometry import monotone_chain, polygon_min_area_yaw

MAX_COLUMNS = 96  # columns per slab at most: wider ones for a part wider than 9.6 cm


@numba.njit(cache=True, nogil=True, inline="always")
def _bin(
    x: float,
    y: float,
    z: float,
    ext: NDArray[np.float64],
    zr: NDArray[np.float64],
    zmin: float,
    xmin: float,
    inv_g: float,
    inv_w: float,
    nslab: int,
    ncell: int,
) -> None:
    """One point into its slab's column: y extent and the slab's z range (the occupied columns are
    read off the extents afterwards: two fewer updates a point)."""
    s = min(int((z - zmin) * inv_g), nslab - 1)
    c = min(int((x - xmin) * inv_w), ncell - 1)
    ext[s, c, 0] = max(ext[s, c, 0], -y)  # min/max, not branches: these are unpredictable
    ext[s, c, 1] = max(ext[s, c, 1], y)
    zr[s, 0] = min(zr[s, 0], z)
    zr[s, 1] = max(zr[s, 1], z)


@numba.njit(cache=True, nogil=True)
def _chain(
    ext: NDArray[np.float64],
    c0: int,
    c1: int,
    xmin: float,
    w: float,
    px: NDArray[np.float64],
    py: NDArray[np.float64],
    hx: NDArray[np.float64],
    hy: NDArray[np.float64],
) -> int:
    """The hull (into ``hx``, ``hy``; its size returned) of the columns ``c0..c1`` of ``ext``
    (ncell, 2: -min y, max y): the corners of each occupied column's rectangle [x, x + w] x
    [ylo, yhi] contain its points; on each grid line x = xmin + k w only the lowest and highest
    corner can be a hull vertex, and the lines come in x order, so the hull needs no sort."""
    m = 0
    ncell = ext.shape[0]
    for k in range(c0, c1 + 2):
        lo, hi = np.inf, -np.inf
        if k < ncell:
            lo, hi = -ext[k, 0], ext[k, 1]
        if k > 0:
            lo, hi = min(lo, -ext[k - 1, 0]), max(hi, ext[k - 1, 1])
        if lo > hi:
            continue  # no column on either side of this line is occupied
        px[m], py[m] = xmin + k * w, lo
        m += 1
        if hi > lo:
            px[m], py[m] = xmin + k * w, hi
            m += 1
    return monotone_chain(px, py, m, hx, hy)


@numba.njit(cache=True, nogil=True)  # long: per-slab hulls in one compiled pass over the points
def slab_hulls(
    points: NDArray[np.floating],
    ids: NDArray[np.intp],
    extra: NDArray[np.float64],
    slab: float,
    nslab: int,
    w: float,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """For the points ``points[ids]`` and ``extra``: per horizontal slab (at most ``nslab``, at
    least ``slab`` thick), the 2-D hull vertices of the slab's points reduced to ``w``-wide
    columns, at the slab's lowest and highest z (see hull_vertices); and the footprint's hull."""
    xmin, xmax = np.inf, -np.inf
    zmin, zmax = np.inf, -np.inf
    for q in range(len(ids)):
        i = ids[q]
        x, z = np.float64(points[i, 0]), np.float64(points[i, 2])
        xmin, xmax, zmin, zmax = min(xmin, x), max(xmax, x), min(zmin, z), max(zmax, z)
    for q in range(extra.shape[0]):
        x, z = extra[q, 0], extra[q, 2]
        xmin, xmax, zmin, zmax = min(xmin, x), max(xmax, x), min(zmin, z), max(zmax, z)
    g = max(slab, (zmax - zmin) / nslab)
    w = max(w, (xmax - xmin) / MAX_COLUMNS)  # the per-slab work grows with the columns, not the points
    ncell = int((xmax - xmin) / w) + 1
    ext = np.empty((nslab, ncell, 2))  # per slab and column: (-min y, max y), together for locality
    ext[:] = -np.inf
    zr = np.empty((nslab, 2))  # per slab: lowest, highest z
    zr[:, 0], zr[:, 1] = np.inf, -np.inf
    cr = np.empty((nslab, 2), dtype=np.int64)  # per slab: first, last occupied column
    cr[:, 0], cr[:, 1] = ncell, -1
    # products, not quotients: a point may then fall an ulp outside its column [x, x + w] (so may
    # it with a quotient); the containment scale's 1e-9 slack covers that
    inv_g, inv_w = 1.0 / g, 1.0 / w
    for q in range(len(ids)):
        i = ids[q]
        x, y, z = np.float64(points[i, 0]), np.float64(points[i, 1]), np.float64(points[i, 2])
        _bin(x, y, z, ext, zr, zmin, xmin, inv_g, inv_w, nslab, ncell)
    for q in range(extra.shape[0]):
        _bin(extra[q, 0], extra[q, 1], extra[q, 2], ext, zr, zmin, xmin, inv_g, inv_w, nslab, ncell)
    for s in range(nslab):  # first and last occupied column (a point sets its column's max y)
        if zr[s, 0] > zr[s, 1]:
            continue
        for k in range(ncell):
            if ext[s, k, 1] > -np.inf:
                cr[s, 0] = min(cr[s, 0], k)
                cr[s, 1] = max(cr[s, 1], k)
    px = np.empty(2 * ncell + 2)
    py = np.empty(2 * ncell + 2)
    hx = np.empty(4 * ncell + 5)
    hy = np.empty(4 * ncell + 5)
    foot = np.full((ncell, 2), -np.inf)  # the footprint: every slab's columns together
    out = np.empty((16 * nslab, 3))  # grown by doubling: a bound from ncell would be large to allocate
    total = 0
    for s in range(nslab):
        if zr[s, 0] > zr[s, 1]:
            continue
        for k in range(cr[s, 0], cr[s, 1] + 1):
            foot[k, 0] = max(foot[k, 0], ext[s, k, 0])
            foot[k, 1] = max(foot[k, 1], ext[s, k, 1])
        nh = _chain(ext[s], cr[s, 0], cr[s, 1], xmin, w, px, py, hx, hy)
        two = zr[s, 1] > zr[s, 0]
        need = total + (2 * nh if two else nh)
        if need > out.shape[0]:
            grown = np.empty((max(2 * out.shape[0], need), 3))
            grown[:total] = out[:total]
            out = grown
        for i in range(nh):
            out[total, 0], out[total, 1], out[total, 2] = hx[i], hy[i], zr[s, 0]
            total += 1
            if two:
                out[total, 0], out[total, 1], out[total, 2] = hx[i], hy[i], zr[s, 1]
                total += 1
    c0, c1 = ncell, -1
    for s in range(nslab):
        c0, c1 = min(c0, cr[s, 0]), max(c1, cr[s, 1])
    nh = _chain(foot, c0, c1, xmin, w, px, py, hx, hy) if c1 >= c0 else 0
    footprint = np.empty((nh, 2))
    for i in range(nh):
        footprint[i, 0], footprint[i, 1] = hx[i], hy[i]
    return out[:total], footprint


SLABS = 32  # slabs per part at most: the prism over a slab overestimates a round top by ~1/(2 SLABS^2)


def hull_vertices(
    points: NDArray[np.floating],
    slab: float,
    cell: float = 0.001,
    ids: NDArray[np.intp] | None = None,
    extra: NDArray[np.float64] | None = None,
) -> NDArray[np.float64]:
    """Vertices whose convex hull contains ``points`` (k, 3) (or ``points[ids]``), and ``extra``
    (j, 3) if given: per horizontal
    slab (at most ``SLABS``, at least ``slab`` thick), the 2-D convex hull of the slab's points at
    its lowest and highest z.

    To stay linear in the number of points, each slab's points are first reduced to the corners of
    the rectangles ``[x, x + w] x [y_min, y_max]`` of ``w``-wide columns (which contain them), ``w``
    = ``cell`` or the part's x extent over ``MAX_COLUMNS`` if wider, so the hull is at most ``w``
    metres looser than the exact one (1 mm up to 9.6 cm, 1 % of the extent beyond)."""
    return hulls_and_footprint(points, slab, cell, ids, extra)[0]


def hulls_and_footprint(
    points: NDArray[np.floating],
    slab: float,
    cell: float = 0.001,
    ids: NDArray[np.intp] | None = None,
    extra: NDArray[np.float64] | None = None,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """:func:`hull_vertices` and, from the same pass, the counter-clockwise convex hull (h, 2) of
    the points' footprint on the table (x, y), as loose by at most ``cell``."""
    p = np.ascontiguousarray(
        points, dtype=points.dtype if points.dtype in (np.float32, np.float64) else np.float64
    )
    idx = np.arange(len(p)) if ids is None else np.asarray(ids, dtype=np.intp)
    more = np.empty((0, 3)) if extra is None else np.ascontiguousarray(extra, dtype=np.float64)
    if len(idx) + len(more) == 0:
        return np.empty((0, 3)), np.empty((0, 2))
    return slab_hulls(p, idx, more, float(slab), SLABS, float(cell))


@numba.njit(cache=True, nogil=True)
def footprint_yaw(points: NDArray[np.floating], w: float) -> float:
    """Yaw (radians) of the minimum-area rectangle around the points' (k, 3) footprint (x, y):
    their ``w``-wide columns' hull (the construction of :func:`hull_vertices`, no sort), its
    rectangle by :func:`perception.geometry.polygon_min_area_yaw`; 0 for fewer than 3 points."""
    n = points.shape[0]
    if n < 3:
        return 0.0
    xmin, xmax = np.inf, -np.inf
    for i in range(n):
        xmin, xmax = min(xmin, np.float64(points[i, 0])), max(xmax, np.float64(points[i, 0]))
    ncell = int((xmax - xmin) / w) + 1
    lo = np.full(ncell, np.inf)
    hi = np.full(ncell, -np.inf)
    inv_w = 1.0 / w
    for i in range(n):
        c = min(int((np.float64(points[i, 0]) - xmin) * inv_w), ncell - 1)
        y = np.float64(points[i, 1])
        lo[c], hi[c] = min(lo[c], y), max(hi[c], y)
    px = np.empty(2 * ncell + 2)
    py = np.empty(2 * ncell + 2)
    m = 0
    for k in range(ncell + 1):
        a, b = np.inf, -np.inf
        if k < ncell:
            a, b = lo[k], hi[k]
        if k > 0:
            a, b = min(a, lo[k - 1]), max(b, hi[k - 1])
        if a > b:
            continue
        px[m], py[m] = xmin + k * w, a
        m += 1
        if b > a:
            px[m], py[m] = xmin + k * w, b
            m += 1
    hx = np.empty(2 * m + 1)
    hy = np.empty(2 * m + 1)
    nh = monotone_chain(px, py, m, hx, hy)
    hull = np.empty((nh, 2))
    for i in range(nh):
        hull[i, 0], hull[i, 1] = hx[i], hy[i]
    return polygon_min_area_yaw(hull)
