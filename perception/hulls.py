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

from perception.geometry import monotone_chain


@numba.njit(cache=True, nogil=True)  # long: per-slab hulls in one compiled pass over the points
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
