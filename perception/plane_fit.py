"""The moments a least-squares plane is fitted from (perception.table): count, sum and sum of
outer products of the points within a band of a plane, in one compiled pass, float64.

The plane through points is their centroid and the smallest eigenvector of their scatter
``ss / n - mean mean^T``; one pass over the depth grid (or the sample) gives all three moments
without building the points or a masked copy (numpy's masked copy and ``cov`` cost ten times more).
"""

from __future__ import annotations

import numba
import numpy as np
from numpy.typing import NDArray


@numba.njit(cache=True, nogil=True)
def band_moments(
    z: NDArray[np.float32],
    valid: NDArray[np.bool_],
    fu: NDArray[np.float32],
    fv: NDArray[np.float32],
    step: int,
    normal: NDArray[np.float64],
    offset: float,
    threshold: float,
) -> tuple[int, NDArray[np.float64], NDArray[np.float64]]:
    """Count, sum (3,) and sum of outer products (3, 3) of the grid points (every ``step``-th row
    and column) within ``threshold`` of the plane, float64."""
    n0, n1, n2 = normal[0], normal[1], normal[2]
    count = 0
    sx = sy = sz = sxx = sxy = sxz = syy = syz = szz = 0.0
    for i in range(0, z.shape[0], step):
        v = np.float64(fv[i])
        for j in range(0, z.shape[1], step):
            if not valid[i, j]:
                continue
            d = np.float64(z[i, j])
            x = d * fu[j]
            y = d * v
            if abs(n0 * x + n1 * y + n2 * d + offset) >= threshold:
                continue
            count += 1
            sx += x
            sy += y
            sz += d
            sxx += x * x
            sxy += x * y
            sxz += x * d
            syy += y * y
            syz += y * d
            szz += d * d
    s = np.array([sx, sy, sz])
    ss = np.array([[sxx, sxy, sxz], [sxy, syy, syz], [sxz, syz, szz]])
    return count, s, ss


@numba.njit(cache=True, nogil=True)
def sample_moments(
    pts: NDArray[np.float32], normal: NDArray[np.float64], offset: float, band: float
) -> tuple[int, NDArray[np.float64], NDArray[np.float64]]:
    """Count, sum (3,) and sum of outer products (3, 3) of the points (k, 3) within ``band`` of
    the plane, float64 (one pass: numpy's masked copy and covariance cost ten times more)."""
    count = 0
    s = np.zeros(3)
    ss = np.zeros((3, 3))
    for k in range(pts.shape[0]):
        x, y, z = np.float64(pts[k, 0]), np.float64(pts[k, 1]), np.float64(pts[k, 2])
        if not abs(normal[0] * x + normal[1] * y + normal[2] * z + offset) < band:
            continue
        count += 1
        p = (x, y, z)
        for a in range(3):
            s[a] += p[a]
            for b in range(3):
                ss[a, b] += p[a] * p[b]
    return count, s, ss
