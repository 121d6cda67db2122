"""Up-facing plane hypotheses by RANSAC on the sparse sample (perception.table's candidates).

Hypotheses are planes through three sample points: ``hypotheses`` triples drawn from the whole
sample, and ``LOCAL_HYPOTHESES`` more whose second and third points lie within ``LOCAL_RADIUS``
of the first. A plane covering a fraction f of the sample is drawn by a global triple with
probability f^3 (a bin's floor seen between its walls, f = 0.1: one in a thousand, so 128
hypotheses miss it most of the time), by a local one with about f (its first point on the plane,
its neighbours with it). Those whose normal is within the tolerance of the expected up direction
are kept; then, greedily, the one with the most inliers claims them, the next counts only the
points not yet claimed, and so on while a plane keeps ``min_count``.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numpy.typing import NDArray


@numba.njit(cache=True, nogil=True)
def _greedy_planes(
    points: NDArray[np.float32],
    normals: NDArray[np.float32],
    offsets: NDArray[np.float32],
    threshold: np.float32,
    max_planes: int,
    min_count: int,
) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Indices and inlier counts of up to ``max_planes`` hypotheses, greedily: the one with the most
    inliers, then the most among the points not yet claimed, ... while at least ``min_count``.

    numba rather than one BLAS product: OpenBLAS runs that product on every core, spinning, which
    doubles the CPU cost on a shared 2-core machine."""
    k, n = len(normals), len(points)
    px, py, pz = (
        points[:, 0].copy(),
        points[:, 1].copy(),
        points[:, 2].copy(),
    )  # contiguous: the loops vectorise
    inl = np.zeros((k, n), dtype=np.uint8)
    counts = np.zeros(k, dtype=np.int64)
    for h in range(k):
        a, b, c, d = normals[h, 0], normals[h, 1], normals[h, 2], offsets[h]
        row = inl[h]
        for i in range(n):
            row[i] = abs(px[i] * a + py[i] * b + pz[i] * c + d) < threshold
        count = 0
        for i in range(n):
            count += row[i]
        counts[h] = count
    picks = np.empty(max_planes, dtype=np.int64)
    found = np.empty(max_planes, dtype=np.int64)
    m = 0
    free = np.ones(n, dtype=np.uint8)  # not claimed by a plane yet
    new = np.empty(n, dtype=np.uint8)
    while m < max_planes:
        best = int(np.argmax(counts))
        if counts[best] < min_count:
            break
        picks[m], found[m] = best, counts[best]
        m += 1
        # the best plane claims its inliers: no other plane counts them any more
        for i in range(n):
            new[i] = inl[best, i] & free[i]
            free[i] -= new[i]
        for h in range(k):
            row = inl[h]
            lost = 0
            for i in range(n):
                lost += row[i] & new[i]
            counts[h] -= lost
    return picks[:m], found[:m]


LOCAL_HYPOTHESES = 32  # more hypotheses from three points within LOCAL_RADIUS of each other ...
LOCAL_RADIUS = 0.08  # m: ... so that a small plane (a bin's floor seen between its walls) is tried


@numba.njit(cache=True, nogil=True)
def _neighbours_at(
    points: NDArray[np.float32], first: NDArray[np.int64], u: NDArray[np.float64], r2: float
) -> NDArray[np.int64]:
    """Per ``first[h]``, the points within sqrt(r2) of it (itself excluded) picked by the fractions
    ``u[h]`` (2,) of their count (the first point itself without two such neighbours)."""
    k, n = len(first), len(points)
    out = np.empty((k, 3), dtype=np.int64)
    for h in range(k):
        c = first[h]
        out[h, 0] = out[h, 1] = out[h, 2] = c
        x, y, z = points[c, 0], points[c, 1], points[c, 2]
        count = 0
        for i in range(n):
            d = (points[i, 0] - x) ** 2 + (points[i, 1] - y) ** 2 + (points[i, 2] - z) ** 2
            count += (d < r2) & (i != c)
        if count < 2:
            continue
        want1 = int(u[h, 0] * count)
        want2 = int(u[h, 1] * (count - 1))
        want2 += want2 >= want1  # two different neighbours
        seen = 0
        for i in range(n):
            d = (points[i, 0] - x) ** 2 + (points[i, 1] - y) ** 2 + (points[i, 2] - z) ** 2
            if d < r2 and i != c:
                if seen == want1:
                    out[h, 1] = i
                if seen == want2:
                    out[h, 2] = i
                seen += 1
    return out


def _local_triples(
    points: NDArray[np.float32], k: int, radius: float, rng: np.random.Generator
) -> NDArray[np.int64]:
    """``k`` index triples (k, 3): a random point and two random others within ``radius`` of it
    (itself when it has fewer than two neighbours: a degenerate triple, dropped by the caller)."""
    first = rng.integers(0, len(points), size=k)
    u = rng.random((k, 2))
    return _neighbours_at(points, first, u, float(radius) ** 2)


def ransac_planes(
    points: NDArray[np.float32],
    up: NDArray[np.float64],
    max_angle_deg: float,
    threshold: float,
    hypotheses: int,
    min_count: int,
    max_planes: int,
    rng: np.random.Generator,
    prior: tuple[NDArray[np.float64], float] | None = None,
) -> list[tuple[NDArray[np.float64], float, int]]:
    """Up to ``max_planes`` planes (normal within ``max_angle_deg`` of ``up``), each with at least
    ``min_count`` inliers not claimed by a previous one, best first."""
    n_pts = len(points)
    if n_pts < 3:
        return []
    points = np.ascontiguousarray(points, dtype=np.float32)  # one layout for both kernels
    idx = rng.integers(0, n_pts, size=(hypotheses, 3))
    idx = np.vstack([idx, _local_triples(points, LOCAL_HYPOTHESES, LOCAL_RADIUS, rng)])
    p0, p1, p2 = points[idx[:, 0]], points[idx[:, 1]], points[idx[:, 2]]
    normals = np.cross(p1 - p0, p2 - p0).astype(np.float64)
    norm = np.linalg.norm(normals, axis=1)
    ok = norm > 1e-9
    normals, p0 = normals[ok] / norm[ok, None], p0[ok]
    offsets = -np.einsum("ij,ij->i", normals, p0)
    flip = offsets < 0  # orient so that the camera (origin) is on the positive side
    normals[flip] *= -1
    offsets[flip] *= -1
    if prior is not None:
        normals = np.vstack([normals, prior[0]])
        offsets = np.append(offsets, prior[1])
    keep = normals @ up >= math.cos(math.radians(max_angle_deg))
    normals, offsets = normals[keep], offsets[keep]
    if len(normals) == 0:
        return []
    picks, counts = _greedy_planes(
        points,
        normals.astype(np.float32),
        offsets.astype(np.float32),
        np.float32(threshold),
        int(max_planes),
        int(min_count),
    )
    return [(normals[b].copy(), float(offsets[b]), int(c)) for b, c in zip(picks, counts)]
