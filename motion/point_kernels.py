"""Compiled passes of points against stacked obstacles (docs/method.md section 2): the level of a
point in every obstacle, the ray clearance ``gap`` of activation, and the first violation of an
obstacle check. Arrays as in :mod:`motion.kernels` (C (K, n) centres, A (K, n) semi-axes, R (K, n,
n) rotations, m (K,) exponents). They exist because the numpy statements of the same quantities
(:func:`motion.avoidance.geometry`, :func:`motion.superellipsoid.levels`) cost 50-100 us for a few
obstacles, and live perception has the node check and re-activate the moved obstacles of every
set, 100 sets a second, between two 1 kHz cycles."""

from __future__ import annotations

import math

from numba import njit

from motion.kernels import powers

__all__ = ["first_violation", "gaps_at", "levels_at"]


@njit(cache=True, inline="always")
def _h(p, C, A, R, k, m2):
    """h_k(p) = sum_j |(R_k^T (p - c_k))_j / a_kj|^(2m) of point p (n,) for obstacle k."""
    n = C.shape[1]
    h = 0.0
    for j in range(n):
        s = 0.0
        for i in range(n):
            s += (p[i] - C[k, i]) * R[k, i, j]
        h += powers(s / A[k, j], m2)[0]
    return h


@njit(cache=True)
def levels_at(p, C, A, R, m, out):
    """out[k] = level L_k(p) = h_k^(1/2m_k) of point p (n,) for each obstacle (C, A, R, m as in the
    module docstring; ``m`` (K,) exponents): the monitor's measure, ~1 us for 64 obstacles."""
    for k in range(C.shape[0]):
        m2 = 2.0 * m[k]
        out[k] = _h(p, C, A, R, k, m2) ** (1.0 / m2)


@njit(cache=True)
def first_violation(C, A, R, m, P, coord_max, axis_min, axis_max, m_min, m_max, margin):
    """The first violation of an obstacle check, as (k, j, level): obstacle k out of the valid
    ranges (j = -1: |centre| <= coord_max, semi-axes in [axis_min, axis_max], m in [m_min, m_max];
    NaN fails), else the first (obstacle k, point j of P (J, n)) in row order with a level not
    above ``margin``; (-1, -1, 0) when there is none."""
    K, n = C.shape
    for k in range(K):
        ok = m_min <= m[k] <= m_max
        for i in range(n):
            ok = ok and abs(C[k, i]) <= coord_max and axis_min <= A[k, i] <= axis_max
        if not ok:
            return k, -1, 0.0
    for k in range(K):
        m2 = 2.0 * m[k]
        for j in range(P.shape[0]):
            level = _h(P[j], C, A, R, k, m2) ** (1.0 / m2)
            if not level > margin:
                return k, j, level
    return -1, -1, 0.0


@njit(cache=True)
def gaps_at(p, C, A, R, m, idx, out):
    """out[t] = clearance along the ray from the centre, gap = d - d / L (d = |p - c|, L the level
    of :func:`levels_at`: d / L is the centre-to-surface distance dl = f d with f = h^(-1/2m)) of
    point p for the obstacles ``idx`` (activation, docs/method.md section 3)."""
    n = C.shape[1]
    for t in range(idx.size):
        k = idx[t]
        m2 = 2.0 * m[k]
        d2 = 0.0
        for j in range(n):
            d2 += (p[j] - C[k, j]) ** 2
        d = math.sqrt(d2)
        out[t] = d - d * _h(p, C, A, R, k, m2) ** (-1.0 / m2)
