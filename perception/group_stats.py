"""Boxes and centroids of point groups, in one compiled pass: the clustering's spans, footprint
boxes and cluster centres (perception.clusters, perception.footprint)."""

from __future__ import annotations

import numba
import numpy as np
from numpy.typing import NDArray

__all__ = ["stats"]


@numba.njit(cache=True, nogil=True)
def _stats(
    points: NDArray[np.float32], starts: NDArray[np.intp], stops: NDArray[np.intp]
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Lowest and highest coordinates and centroid (k, 3 each) of the groups ``points[a:b]``."""
    k = len(starts)
    lo = np.zeros((k, 3))
    hi = np.zeros((k, 3))
    mid = np.zeros((k, 3))
    for g in range(k):
        a, b = starts[g], stops[g]
        if b <= a:
            continue
        # scalar accumulators: the per-axis arrays in the loop cost twice as much
        lx = ly = lz = np.inf
        hx = hy = hz = -np.inf
        sx = sy = sz = 0.0
        for i in range(a, b):
            x, y, z = np.float64(points[i, 0]), np.float64(points[i, 1]), np.float64(points[i, 2])
            lx, ly, lz = min(lx, x), min(ly, y), min(lz, z)
            hx, hy, hz = max(hx, x), max(hy, y), max(hz, z)
            sx, sy, sz = sx + x, sy + y, sz + z
        lo[g, 0], lo[g, 1], lo[g, 2] = lx, ly, lz
        hi[g, 0], hi[g, 1], hi[g, 2] = hx, hy, hz
        mid[g, 0], mid[g, 1], mid[g, 2] = sx / (b - a), sy / (b - a), sz / (b - a)
    return lo, hi, mid


def stats(
    points: NDArray[np.float32], starts: NDArray[np.intp], stops: NDArray[np.intp]
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Boxes (lowest, highest) and centroids (accumulated in float64), (k, 3) each, of the point
    groups ``points[starts[g]:stops[g]]``, in one pass; zeros for an empty group."""
    return _stats(
        np.ascontiguousarray(points), np.asarray(starts, dtype=np.intp), np.asarray(stops, dtype=np.intp)
    )
