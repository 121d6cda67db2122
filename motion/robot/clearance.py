"""Certified clearance between link capsules and superellipsoid obstacles (compiled kernels).

Clearance between a capsule and a superellipsoid (convex for m >= 1) is a *certified lower bound*:
for any unit direction ``u`` the signed distance between two convex sets A, B satisfies

    sd(A, B) >= min_{a in A} u.a - max_{b in B} u.b        (equality at the best u)

and both terms are exact here (a segment's minimum is at an endpoint; the superellipsoid's support
is attained at the surface point whose outward normal is ``u``). An alternating search proposes
good directions; whatever it finds, the reported clearance never exceeds the true one (the stated
overestimation bound is 0 up to round-off). Accuracy (tests/motion/test_robot.py, pairs within
0.3 m): median error ~0.05 mm; ellipsoids (m = 1) within 1 mm + 1 %; boxy shapes (m >= 2) whose
nearest point lies near an edge may be underestimated by up to ~8 % of the distance. Deep
penetrations are reported deeper than they are. All errors are on the safe side.

The *witness* of a bound is its direction ``u`` (world frame) and the segment end point attaining
the minimum: ``g(q) = u.a(q) - sigma(u) - r`` holds with equality at the current q for that u, and
for any other q it is still a lower bound of the clearance at q (the inequality above holds for
every u). So ``u^T J_a(q)`` (J_a: the Jacobian of the witness point) is the gradient of a certified
lower bound of the clearance: what the whole-arm controller (motion.robot.whole_arm) constrains.

Cost: ~0.7 us per (capsule, obstacle) pair; :func:`sphere_bound` gives a cruder certified bound in
a few ns (bounding spheres), used to skip pairs far apart.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numba
import numpy as np
from numpy.typing import ArrayLike, NDArray

from motion.errors import RobotError
from motion.superellipsoid import Superellipsoid

# Iterations of the clearance search (outer: segment point; inner: surface point). Each proposes a
# direction whose bound is kept only if better, so more iterations can only tighten the result.
_OUTER_ITERATIONS = 8
_INNER_ITERATIONS = 4


@dataclass(frozen=True)
class PackedShapes:
    """Superellipsoids stacked as arrays for the clearance kernel (2-D shapes embedded in 3-D)."""

    centers: NDArray[np.float64]  # (K, 3)
    rotations: NDArray[np.float64]  # (K, 3, 3) obstacle frame to world
    semi_axes: NDArray[np.float64]  # (K, 3)
    exponents: NDArray[np.float64]  # (K,)

    def __len__(self) -> int:
        return int(self.centers.shape[0])


def pack_shapes(shapes: Sequence[Superellipsoid]) -> PackedShapes:
    """Stack shapes for :func:`capsule_clearance`.

    A 2-D shape (a planar obstacle in the z = 0 plane) is embedded as a 3-D one with a unit third
    semi-axis: both are symmetric about z = 0 and convex, so for geometry lying in that plane the
    nearest points lie in the plane too and the 3-D distance equals the 2-D one."""
    k = len(shapes)
    centers, rotations = np.zeros((k, 3)), np.tile(np.eye(3), (k, 1, 1))
    axes, exps = np.ones((k, 3)), np.ones(k)
    for i, s in enumerate(shapes):
        if s.dim not in (2, 3):
            raise RobotError(f"obstacle {i}: clearance needs a 2-D or 3-D shape, got dimension {s.dim}")
        n = s.dim
        centers[i, :n], axes[i, :n], exps[i] = s.center, s.semi_axes, s.exponent
        rotations[i, :n, :n] = s.rotation
    return PackedShapes(centers, rotations, axes, exps)


@numba.njit(cache=True, inline="always")
def _pow(a: float, p: float) -> float:
    """a**p for a >= 0; repeated products for the common small integer p (pow is ~10x slower)."""
    if p == 1.0:
        return a
    n = int(p)
    if n == p and n <= 8:
        r = a
        for _ in range(n - 1):
            r *= a
        return r
    return a**p


@numba.njit(cache=True)
def _level(x0: float, x1: float, x2: float, s: NDArray[np.float64], e: float) -> float:
    """h^(1/e) of a point in the obstacle frame (scaled p-norm: no overflow far away)."""
    a0, a1, a2 = abs(x0 / s[0]), abs(x1 / s[1]), abs(x2 / s[2])
    big = max(a0, max(a1, a2))
    if big == 0.0:
        return 0.0
    if e == 2.0:
        return math.sqrt(a0 * a0 + a1 * a1 + a2 * a2)
    total = _pow(a0 / big, e) + _pow(a1 / big, e) + _pow(a2 / big, e)
    if e == 4.0:
        return big * math.sqrt(math.sqrt(total))
    return big * total ** (1.0 / e)


@numba.njit(cache=True)
def _normal(y0: float, y1: float, y2: float, s: NDArray[np.float64], e: float) -> tuple[float, float, float]:
    """Outward unit normal at a surface point y (obstacle frame); zero vector if undefined."""
    if e == 2.0:  # ellipsoid: no pow
        g0, g1, g2 = y0 / (s[0] * s[0]), y1 / (s[1] * s[1]), y2 / (s[2] * s[2])
    else:
        ep = e - 1.0
        g0 = math.copysign(_pow(abs(y0 / s[0]), ep) / s[0], y0)
        g1 = math.copysign(_pow(abs(y1 / s[1]), ep) / s[1], y1)
        g2 = math.copysign(_pow(abs(y2 / s[2]), ep) / s[2], y2)
    gn = math.sqrt(g0 * g0 + g1 * g1 + g2 * g2)
    if gn == 0.0:
        return 0.0, 0.0, 0.0
    return g0 / gn, g1 / gn, g2 / gn


@numba.njit(cache=True)
def _support(
    u0: float, u1: float, u2: float, s: NDArray[np.float64], e: float
) -> tuple[float, float, float, float]:
    """Support value sigma(u) = max_{y in shape} u.y and the surface point attaining it.

    sigma(u) = ||D u||_q with q = e / (e - 1) the dual exponent (D: semi-axes)."""
    v0, v1, v2 = s[0] * u0, s[1] * u1, s[2] * u2
    if e == 2.0:
        sig = math.sqrt(v0 * v0 + v1 * v1 + v2 * v2)
        if sig == 0.0:
            return 0.0, 0.0, 0.0, 0.0
        return sig, s[0] * v0 / sig, s[1] * v1 / sig, s[2] * v2 / sig
    q = e / (e - 1.0)
    a0, a1, a2 = abs(v0), abs(v1), abs(v2)
    big = max(a0, max(a1, a2))
    if big == 0.0:
        return 0.0, 0.0, 0.0, 0.0
    b0, b1, b2 = (a0 / big) ** (q - 1.0), (a1 / big) ** (q - 1.0), (a2 / big) ** (q - 1.0)
    total = b0 * (a0 / big) + b1 * (a1 / big) + b2 * (a2 / big)  # sum (a/big)^q
    sig = big * total ** (1.0 / q)
    norm = total ** ((q - 1.0) / q)  # ||v/big||_q^(q-1)
    return (
        sig,
        math.copysign(s[0] * b0 / norm, v0),
        math.copysign(s[1] * b1 / norm, v1),
        math.copysign(s[2] * b2 / norm, v2),
    )


@numba.njit(cache=True)  # long: the nested clearance search of one pair, compiled as one kernel
def _pair_clearance(
    e1: NDArray[np.float64],
    e2: NDArray[np.float64],
    s: NDArray[np.float64],
    e: float,
    wit: NDArray[np.float64],
) -> float:
    """Certified lower bound of the signed distance between segment [e1, e2] and the shape
    sum |x_j/s_j|^e <= 1 (all in the obstacle frame, unscaled).

    Search: alternate between the segment point x nearest to the current surface point and a
    surface point y nearest to x. For y, two classic updates are combined: the tangent-plane foot
    (exact step near a flat surface, overshoots far away) and the support point of the direction
    x - y (exact far away, overshoots near); taking the harmonic mean of their step lengths is
    Newton's step on a sphere and adapts to the local curvature. Every normal met gives a bound.
    ``wit`` (3,) receives the direction of the best bound (obstacle frame)."""
    d = e2 - e1
    dd = d[0] * d[0] + d[1] * d[1] + d[2] * d[2]
    # Start at the segment point of least level in scaled coordinates (exact for ellipsoids).
    t = 0.0
    fs0, fs1, fs2 = d[0] / s[0], d[1] / s[1], d[2] / s[2]
    den = fs0 * fs0 + fs1 * fs1 + fs2 * fs2
    if den > 0.0:
        t = -(e1[0] / s[0] * fs0 + e1[1] / s[1] * fs1 + e1[2] / s[2] * fs2) / den
        t = min(1.0, max(0.0, t))
    best = -1e300
    x0, x1, x2 = e1[0] + t * d[0], e1[1] + t * d[1], e1[2] + t * d[2]
    lx = _level(x0, x1, x2, s, e)
    if lx < 1e-12:  # at the centre: start towards the shortest axis
        j = 0 if s[0] <= min(s[1], s[2]) else (1 if s[1] <= s[2] else 2)
        y0, y1, y2 = (s[0] if j == 0 else 0.0), (s[1] if j == 1 else 0.0), (s[2] if j == 2 else 0.0)
    else:
        y0, y1, y2 = x0 / lx, x1 / lx, x2 / lx  # radial projection onto the surface
    for _ in range(_OUTER_ITERATIONS):
        x0, x1, x2 = e1[0] + t * d[0], e1[1] + t * d[1], e1[2] + t * d[2]
        outside = 1.0 if _level(x0, x1, x2, s, e) >= 1.0 else -1.0
        # restart from the box clamp of x (radially projected) when that is nearer: for boxy shapes
        # (m >= 2) off a face, it lands near the edge where the nearest point lies
        c0, c1, c2 = min(s[0], max(-s[0], x0)), min(s[1], max(-s[1], x1)), min(s[2], max(-s[2], x2))
        lc = _level(c0, c1, c2, s, e)
        if lc > 1e-12:
            c0, c1, c2 = c0 / lc, c1 / lc, c2 / lc
            if (x0 - c0) ** 2 + (x1 - c1) ** 2 + (x2 - c2) ** 2 < (x0 - y0) ** 2 + (x1 - y1) ** 2 + (
                x2 - y2
            ) ** 2:
                y0, y1, y2 = c0, c1, c2
        for _ in range(_INNER_ITERATIONS):
            n0, n1, n2 = _normal(y0, y1, y2, s, e)
            # certified bound for direction n: segment minimum minus the support value n.y
            lo = min(n0 * e1[0] + n1 * e1[1] + n2 * e1[2], n0 * e2[0] + n1 * e2[1] + n2 * e2[2]) - (
                n0 * y0 + n1 * y1 + n2 * y2
            )
            if lo > best:
                best, wit[0], wit[1], wit[2] = lo, n0, n1, n2
            r0, r1, r2 = x0 - y0, x1 - y1, x2 - y2
            off = n0 * r0 + n1 * r1 + n2 * r2
            t0, t1, t2 = r0 - off * n0, r1 - off * n1, r2 - off * n2  # tangential residual
            tan = math.sqrt(t0 * t0 + t1 * t1 + t2 * t2)
            rn = math.sqrt(r0 * r0 + r1 * r1 + r2 * r2)
            if tan < 1e-10 or rn == 0.0:
                break
            # support update: the point whose normal is the direction from y to x
            u0, u1, u2 = outside * r0 / rn, outside * r1 / rn, outside * r2 / rn
            sig, ys0, ys1, ys2 = _support(u0, u1, u2, s, e)
            lo = min(u0 * e1[0] + u1 * e1[1] + u2 * e1[2], u0 * e2[0] + u1 * e2[1] + u2 * e2[2]) - sig
            if lo > best:
                best, wit[0], wit[1], wit[2] = lo, u0, u1, u2
            # foot update: y + tangential residual, projected radially
            f0, f1, f2 = y0 + t0, y1 + t1, y2 + t2
            lf = _level(f0, f1, f2, s, e)
            if lf < 1e-12:
                break
            yf0, yf1, yf2 = f0 / lf, f1 / lf, f2 / lf
            step_f = math.sqrt((yf0 - y0) ** 2 + (yf1 - y1) ** 2 + (yf2 - y2) ** 2)
            step_s = math.sqrt((ys0 - y0) ** 2 + (ys1 - y1) ** 2 + (ys2 - y2) ** 2)
            w = step_s / (step_f + step_s) if step_f + step_s > 0.0 else 0.0
            g0, g1, g2 = y0 + w * (yf0 - y0), y1 + w * (yf1 - y1), y2 + w * (yf2 - y2)
            lg = _level(g0, g1, g2, s, e)
            if lg < 1e-12:
                break
            y0, y1, y2 = g0 / lg, g1 / lg, g2 / lg
        n0, n1, n2 = _normal(y0, y1, y2, s, e)
        lo = min(n0 * e1[0] + n1 * e1[1] + n2 * e1[2], n0 * e2[0] + n1 * e2[1] + n2 * e2[2]) - (
            n0 * y0 + n1 * y1 + n2 * y2
        )
        if lo > best:
            best, wit[0], wit[1], wit[2] = lo, n0, n1, n2
        # next segment point: the one nearest to the surface point (alternating projection)
        if dd == 0.0:
            break
        t_new = ((y0 - e1[0]) * d[0] + (y1 - e1[1]) * d[1] + (y2 - e1[2]) * d[2]) / dd
        t_new = min(1.0, max(0.0, t_new))
        if abs(t_new - t) * math.sqrt(dd) < 1e-7:  # segment point settled (often an end point)
            break
        t = t_new
    return best


@numba.njit(cache=True)
def _to_obstacle_frame(seg, i, centers, rotations, k, e1, e2):  # pragma: no cover - numba
    """e1, e2 <- R_k^T (segment i end points - c_k): the capsule axis in obstacle k's frame."""
    rot = rotations[k]
    for j in range(3):
        e1[j] = (
            rot[0, j] * (seg[i, 0, 0] - centers[k, 0])
            + rot[1, j] * (seg[i, 0, 1] - centers[k, 1])
            + rot[2, j] * (seg[i, 0, 2] - centers[k, 2])
        )
        e2[j] = (
            rot[0, j] * (seg[i, 1, 0] - centers[k, 0])
            + rot[1, j] * (seg[i, 1, 1] - centers[k, 1])
            + rot[2, j] * (seg[i, 1, 2] - centers[k, 2])
        )


@numba.njit(cache=True)
def _clearance_kernel(seg, radii, centers, rotations, semi_axes, exponents, out):  # pragma: no cover - numba
    e1 = np.empty(3)
    e2 = np.empty(3)
    wit = np.empty(3)
    for k in range(centers.shape[0]):
        for i in range(seg.shape[0]):
            _to_obstacle_frame(seg, i, centers, rotations, k, e1, e2)
            out[i, k] = _pair_clearance(e1, e2, semi_axes[k], 2.0 * exponents[k], wit) - radii[i]


@numba.njit(cache=True)
def pair_witness(seg, radii, centers, rotations, semi_axes, exponents, i, k, normal):  # pragma: no cover
    """Certified clearance (m) of capsule i to obstacle k and its witness: ``normal`` (3,) <- the
    bound's direction in the world frame; returns (clearance, t) with t in {0, 1} the segment end
    attaining the bound (0.5 when both ends are within 1 mm of it: the whole axis is the witness)."""
    e1 = np.empty(3)
    e2 = np.empty(3)
    wit = np.zeros(3)
    _to_obstacle_frame(seg, i, centers, rotations, k, e1, e2)
    g = _pair_clearance(e1, e2, semi_axes[k], 2.0 * exponents[k], wit) - radii[i]
    rot = rotations[k]
    for r in range(3):
        normal[r] = rot[r, 0] * wit[0] + rot[r, 1] * wit[1] + rot[r, 2] * wit[2]
    a = wit[0] * e1[0] + wit[1] * e1[1] + wit[2] * e1[2]
    b = wit[0] * e2[0] + wit[1] * e2[1] + wit[2] * e2[2]
    t = 0.5 if abs(a - b) < 1e-3 else (0.0 if a < b else 1.0)
    return g, t


@numba.njit(cache=True)
def sphere_bound(seg, radii, i, center, reach):  # pragma: no cover - numba
    """A certified lower bound (m) of the clearance of capsule i to any shape inside the ball of
    radius ``reach`` about ``center`` (3,): distance between the axis midpoint and the centre minus
    the half axis length, the capsule radius and ``reach``."""
    h2 = 0.0
    c2 = 0.0
    for r in range(3):
        mid = 0.5 * (seg[i, 0, r] + seg[i, 1, r])
        half = 0.5 * (seg[i, 1, r] - seg[i, 0, r])
        h2 += half * half
        c2 += (mid - center[r]) ** 2
    return math.sqrt(c2) - math.sqrt(h2) - radii[i] - reach


def capsule_clearance(
    segments: ArrayLike, radii: ArrayLike, shapes: Sequence[Superellipsoid] | PackedShapes
) -> NDArray[np.float64]:
    """Signed clearance (m) between capsules and superellipsoids, shape (L, K).

    ``segments`` (L, 2, 3) capsule axis end points (or (L, 2, 2) in the plane z = 0), ``radii`` (L,),
    in the same frame as the shapes. Positive: separated by at least that distance; negative:
    overlapping (its magnitude bounds the penetration from above). Never larger than the true
    signed distance (a certified lower bound, see the module docstring)."""
    seg = np.asarray(segments, dtype=float)
    if seg.ndim != 3 or seg.shape[1] != 2 or seg.shape[2] not in (2, 3):
        raise RobotError(f"segments: expected shape (L, 2, 3), got {seg.shape}")
    if seg.shape[2] == 2:
        seg = np.concatenate([seg, np.zeros(seg.shape[:2] + (1,))], axis=2)
    packed = shapes if isinstance(shapes, PackedShapes) else pack_shapes(shapes)
    out = np.empty((seg.shape[0], len(packed)))
    if out.size:
        _clearance_kernel(
            np.ascontiguousarray(seg),
            np.asarray(radii, dtype=float),
            packed.centers,
            packed.rotations,
            packed.semi_axes,
            packed.exponents,
            out,
        )
    return out
