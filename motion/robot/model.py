"""A robot arm loaded from a URDF with Pinocchio: frames, limits, link capsules, clearance.

Everything about the arm (kinematics, joint ranges, speed limits, link geometry) comes from the
URDF in ``data/robots/``; this module only reads it. Positions are metres in the robot base frame,
joint values radians, joint speeds rad/s.

Link geometry: every ``<collision>`` cylinder of the URDF is read as a *capsule* (its axis is the
capsule's segment, same radius; a sphere is a capsule of zero length). A capsule is slightly larger
than its cylinder, so clearances measured on capsules are conservative for the cylinders.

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
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numba
import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike, NDArray

from motion.errors import RobotError
from motion.superellipsoid import Superellipsoid
from ppc_data import data_path

ROBOTS_DIR = data_path("robots")

# Iterations of the clearance search (outer: segment point; inner: surface point). Each proposes a
# direction whose bound is kept only if better, so more iterations can only tighten the result.
_OUTER_ITERATIONS = 8
_INNER_ITERATIONS = 4


@dataclass(frozen=True)
class LinkCapsules:
    """The arm's link geometry as capsules, expressed in the frames of their parent joints.

    ``names`` (L,), ``joints`` (L,) Pinocchio joint indices (0: the fixed base), ``local`` (L, 2, 3)
    segment end points in the parent joint frame (m), ``radii`` (L,) (m)."""

    names: tuple[str, ...]
    joints: NDArray[np.int64]
    local: NDArray[np.float64]
    radii: NDArray[np.float64]

    def __len__(self) -> int:
        return len(self.names)


# ---------------------------------------------------------------------------------------------
# Clearance between capsules and superellipsoids
# ---------------------------------------------------------------------------------------------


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


@numba.njit(cache=True)
def _pair_clearance(
    e1: NDArray[np.float64], e2: NDArray[np.float64], s: NDArray[np.float64], e: float
) -> float:
    """Certified lower bound of the signed distance between segment [e1, e2] and the shape
    sum |x_j/s_j|^e <= 1 (all in the obstacle frame, unscaled).

    Search: alternate between the segment point x nearest to the current surface point and a
    surface point y nearest to x. For y, two classic updates are combined: the tangent-plane foot
    (exact step near a flat surface, overshoots far away) and the support point of the direction
    x - y (exact far away, overshoots near); taking the harmonic mean of their step lengths is
    Newton's step on a sphere and adapts to the local curvature. Every normal met gives a bound."""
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
            best = max(best, lo)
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
            best = max(best, lo)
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
        best = max(best, lo)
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
def _clearance_kernel(seg, radii, centers, rotations, semi_axes, exponents, out):  # pragma: no cover - numba
    e1 = np.empty(3)
    e2 = np.empty(3)
    for k in range(centers.shape[0]):
        rot = rotations[k]
        s = semi_axes[k]
        e = 2.0 * exponents[k]
        for i in range(seg.shape[0]):
            for j in range(3):  # R^T (p - c): into the obstacle frame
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
            out[i, k] = _pair_clearance(e1, e2, s, e) - radii[i]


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


# ---------------------------------------------------------------------------------------------
# The robot
# ---------------------------------------------------------------------------------------------


class Robot:
    """A fixed-base serial arm from a URDF: Pinocchio model + data, tool frame, limits, capsules.

    ``lower``/``upper`` joint ranges (rad), ``velocity_limit`` (rad/s), all from the URDF. The
    object owns one ``pin.Data``: its methods are not thread-safe (one Robot per thread)."""

    def __init__(
        self,
        model: pin.Model,
        geometry: pin.GeometryModel,
        *,
        name: str,
        source: Path,
        tool_frame: str = "tool",
    ):
        self.name = name
        self.source = source
        self.model = model
        self.data = model.createData()
        self.geometry = geometry
        if model.nq != model.nv:
            raise RobotError(
                f"{source}: only revolute/prismatic joints are supported (nq={model.nq}, nv={model.nv})"
            )
        if model.nq == 0:
            raise RobotError(f"{source}: the model has no movable joints")
        if not model.existFrame(tool_frame):
            raise RobotError(
                f"{source}: no frame named '{tool_frame}' (frames: {[f.name for f in model.frames]})"
            )
        self.tool_frame = tool_frame
        self.tool_frame_id = model.getFrameId(tool_frame)
        self.nq = model.nq
        self.joint_names = tuple(model.names[1:])
        self.lower = np.array(model.lowerPositionLimit, dtype=float)
        self.upper = np.array(model.upperPositionLimit, dtype=float)
        self.velocity_limit = np.array(model.velocityLimit, dtype=float)
        for arr in (self.lower, self.upper, self.velocity_limit):
            arr.setflags(write=False)
        if not (
            np.all(np.isfinite(self.lower))
            and np.all(np.isfinite(self.upper))
            and np.all(self.lower < self.upper)
        ):
            raise RobotError(
                f"{source}: every joint needs a finite range lower < upper (<limit lower upper>)"
            )
        if not (np.all(np.isfinite(self.velocity_limit)) and np.all(self.velocity_limit > 0)):
            raise RobotError(f"{source}: every joint needs a velocity limit > 0 (<limit velocity>)")
        self.capsules = _capsules_from_geometry(geometry, source)
        self._chain_parents = np.array(model.parents, dtype=np.int64)
        self._chain_placements = np.array([m.homogeneous for m in model.jointPlacements])
        self._chain_axes = np.array([np.zeros(3)] + [_joint_axis(model, j) for j in range(1, model.njoints)])
        if not np.all(np.isfinite(self._chain_axes[1:])):
            raise RobotError(f"{source}: only revolute joints are supported")
        self._chain_work = np.empty((model.njoints, 4, 4))
        self._reach_joint, self._reach_radius = self._reach_bound()
        pin.forwardKinematics(model, self.data, pin.neutral(model))
        self._reach_center = self.data.oMi[self._reach_joint].translation.copy()
        self._link_speed_bound = _speed_bound(model, self.capsules)
        self._inner_reach: float | None = None

    # -- limits -------------------------------------------------------------------------------
    def check_joints(self, q: ArrayLike, field: str = "q") -> NDArray[np.float64]:
        """``q`` (rad) as an array, or RobotError naming ``field`` if malformed or out of range."""
        try:
            arr = np.asarray(q, dtype=float)
        except (TypeError, ValueError) as exc:
            raise RobotError(f"{field}: expected {self.nq} numbers, got {q!r}") from exc
        if arr.shape != (self.nq,):
            raise RobotError(
                f"{field}: expected {self.nq} joint values for {self.name}, got shape {arr.shape}"
            )
        if not np.all(np.isfinite(arr)):
            raise RobotError(f"{field}: contains NaN or infinity")
        bad = np.flatnonzero((arr < self.lower - 1e-12) | (arr > self.upper + 1e-12))
        if bad.size:
            i = int(bad[0])
            raise RobotError(
                f"{field}: joint {self.joint_names[i]} = {math.degrees(arr[i]):.2f} deg is outside its range "
                f"[{math.degrees(self.lower[i]):.1f}, {math.degrees(self.upper[i]):.1f}] deg"
            )
        return arr

    def _reach_bound(self) -> tuple[int, float]:
        """(joint index k, radius r): the tool stays within r of joint k's origin for every q.

        k is the last joint whose origin lies on the axes of all joints before it (so no joint moves
        it, e.g. the LWR4+ shoulder); r sums the rigid distances between later joint origins."""
        model, data = self.model, self.data
        q = pin.neutral(model)
        pin.forwardKinematics(model, data, q)
        pin.updateFramePlacements(model, data)
        origins = [data.oMi[j].translation.copy() for j in range(1, model.njoints)]
        axes = [data.oMi[j].rotation @ _joint_axis(model, j) for j in range(1, model.njoints)]
        k = 0
        for cand in range(1, len(origins)):
            if all(np.linalg.norm(np.cross(origins[cand] - origins[i], axes[i])) < 1e-9 for i in range(cand)):
                k = cand
            else:
                break
        chain = origins[k:] + [data.oMf[self.tool_frame_id].translation.copy()]
        radius = float(sum(np.linalg.norm(b - a) for a, b in zip(chain[:-1], chain[1:])))
        return k + 1, radius

    def check_reachable(self, p: ArrayLike, field: str = "target") -> None:
        """RobotError if position ``p`` (m, base frame) is beyond the arm's reach (a necessary
        condition only: joint ranges and the held orientation can still make it unreachable)."""
        dist = float(np.linalg.norm(np.asarray(p, dtype=float) - self._reach_center))
        if dist > self._reach_radius:
            raise RobotError(
                f"{field}: {np.round(np.asarray(p, float), 4).tolist()} is out of reach of {self.name}: "
                f"{dist:.3f} m from joint {self.joint_names[self._reach_joint - 1]}, reach {self._reach_radius:.3f} m"
            )

    # -- kinematics ---------------------------------------------------------------------------
    def forward(self, q: ArrayLike) -> None:
        """Update joint placements and the tool frame for ``q`` (rad) in ``self.data``."""
        pin.forwardKinematics(self.model, self.data, np.asarray(q, dtype=float))
        pin.updateFramePlacement(self.model, self.data, self.tool_frame_id)

    def tool_pose(self, q: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Tool rotation (3, 3) and position (3,) (m) in the base frame."""
        self.forward(q)
        m = self.data.oMf[self.tool_frame_id]
        return m.rotation.copy(), m.translation.copy()

    def tool_position(self, q: ArrayLike) -> NDArray[np.float64]:
        """Tool position (m, base frame)."""
        return self.tool_pose(q)[1]

    def tool_jacobian(self, q: ArrayLike) -> NDArray[np.float64]:
        """(6, nq) Jacobian of the tool frame: rows 0-2 the tool point's linear velocity, rows 3-5
        the angular velocity, both in base-frame axes (Pinocchio LOCAL_WORLD_ALIGNED)."""
        return pin.computeFrameJacobian(
            self.model, self.data, np.asarray(q, dtype=float), self.tool_frame_id, pin.LOCAL_WORLD_ALIGNED
        ).copy()

    def joint_origins(self, q: ArrayLike) -> NDArray[np.float64]:
        """Origins of every joint then the tool point, (nq + 1, 3) (m, base frame): for drawing."""
        self.forward(q)
        pts = [self.data.oMi[j].translation for j in range(1, self.model.njoints)]
        return np.array(pts + [self.data.oMf[self.tool_frame_id].translation])

    def link_segments(self, q: ArrayLike) -> NDArray[np.float64]:
        """Capsule axis end points (L, 2, 3) (m, base frame) at ``q`` (nq,) (rad); for a batch
        ``q`` (k, nq), (k, L, 2, 3).

        Composes the URDF's joint placements and axes (read from the Pinocchio model at load) in
        one compiled call: reading 8 placements back out of ``pin.Data`` costs ~15 us in Python,
        this ~1 us. tests/motion/test_robot.py checks it against Pinocchio's own kinematics."""
        qs = np.asarray(q, dtype=float)
        if qs.ndim == 1:
            out = np.empty((len(self.capsules), 2, 3))
            _capsule_points(
                self._chain_parents,
                self._chain_placements,
                self._chain_axes,
                qs,
                self.capsules.joints,
                self.capsules.local,
                self._chain_work,
                out,
            )
            return out
        out = np.empty((qs.shape[0], len(self.capsules), 2, 3))
        _capsule_points_many(
            self._chain_parents,
            self._chain_placements,
            self._chain_axes,
            np.ascontiguousarray(qs),
            self.capsules.joints,
            self.capsules.local,
            self._chain_work,
            out,
        )
        return out

    def link_clearance(
        self, q: ArrayLike, shapes: Sequence[Superellipsoid] | PackedShapes
    ) -> NDArray[np.float64]:
        """Signed clearance (m) of every link capsule to every shape, (L, K) at ``q`` (nq,), or
        (k, L, K) for a batch ``q`` (k, nq); see capsule_clearance."""
        segments = self.link_segments(q)
        if segments.ndim == 3:
            return capsule_clearance(segments, self.capsules.radii, shapes)
        k, n_links = segments.shape[:2]
        flat = capsule_clearance(segments.reshape(-1, 2, 3), np.tile(self.capsules.radii, k), shapes)
        return flat.reshape(k, n_links, -1)

    @property
    def reach_center(self) -> NDArray[np.float64]:
        """The point no joint moves (m, base frame; the LWR4+ shoulder): the centre of the reach
        sphere of :meth:`check_reachable`."""
        return self._reach_center.copy()

    def inner_reach(self) -> float:
        """Least distance (m) from :attr:`reach_center` the tool can be brought to within the joint
        ranges (the LWR4+: 0.307 m, |A4| <= 120 deg keeps the wrist 0.395 m from the shoulder).

        Found once (then cached) by projected gradient descent on the distance from 16 seeded random
        starts (~40 ms): an estimate from above, used to explain a lost target, not to refuse one."""
        if self._inner_reach is None:
            rng = np.random.default_rng(0)
            best = math.inf
            for _ in range(16):
                q = rng.uniform(self.lower, self.upper)
                for _ in range(300):
                    lin = self.tool_jacobian(q)[:3]  # also updates the tool placement
                    away = self.data.oMf[self.tool_frame_id].translation - self._reach_center
                    # gradient of |p - c|^2 / 2, unit step: J ~ 0.5 m/rad keeps it well under a radian
                    q = np.clip(q - lin.T @ away, self.lower, self.upper)
                best = min(best, float(np.linalg.norm(self.tool_position(q) - self._reach_center)))
            self._inner_reach = best
        return self._inner_reach

    def link_speed_bound(self) -> NDArray[np.float64]:
        """rho (L, nq) (m/rad): no point of capsule c's axis moves faster than rho[c, j] per rad/s
        of joint j, for any q. So between two configurations every such point moves at most
        ``rho[c] @ |q' - q|`` (integrate along the straight joint-space line), and the clearance
        of capsule c drops by at most that much.

        Chain bound: joint j moves a point x at |omega_j x (x - o_j)| <= |x - o_j|, and |x - o_j|
        is at most the sum of the (rigid) distances between the joint origins from j to the
        capsule's joint, plus x's distance from that joint's origin."""
        return self._link_speed_bound.copy()

    def path_clearance(
        self,
        joints: ArrayLike,
        shapes: Sequence[Superellipsoid] | PackedShapes,
        present: ArrayLike | None = None,
        *,
        check_every: int = 20,
    ) -> PathClearance:
        """The least link clearance (m) over a joint path ``joints`` (S, nq) (rad), sample by sample,
        without evaluating every sample: a branch and bound on :meth:`link_speed_bound`.

        ``present`` (S, K) bool: shape k counts at sample i only where True (None: always).
        Every ``check_every``-th sample (and the last) is evaluated; the samples between two checks
        a, b are bounded below by ``min(C_a, C_b) - max_i min(D_ia, D_ib)`` (D: the motion bound
        from the nearer check), and a window is evaluated sample by sample only if that bound is
        below the least clearance found so far, in increasing order of bound. The result is a
        certified lower bound of the true clearance at every sample, like evaluating them all (it
        equals that minimum unless the search of capsule_clearance is less tight at a skipped
        sample than the bound; it is never larger than the true clearance)."""
        qs = np.asarray(joints, dtype=float)
        if qs.ndim != 2 or qs.shape[1] != self.nq:
            raise RobotError(f"joints: expected shape (S, {self.nq}), got {qs.shape}")
        packed = shapes if isinstance(shapes, PackedShapes) else pack_shapes(shapes)
        n_samples, k = qs.shape[0], len(packed)
        mask = np.ones((n_samples, k), dtype=bool) if present is None else np.asarray(present, dtype=bool)
        if mask.shape != (n_samples, k):
            raise RobotError(f"present: expected shape ({n_samples}, {k}), got {mask.shape}")
        if check_every < 1:
            raise RobotError(f"check_every: expected an integer >= 1, got {check_every!r}")
        result = PathClearance(math.inf, None, None, None, 0)
        if n_samples == 0 or k == 0:
            return result
        checks = np.arange(0, n_samples, check_every)
        if checks[-1] != n_samples - 1:
            checks = np.append(checks, n_samples - 1)
        clear = self.link_clearance(qs[checks], packed)  # (M, L, K)
        result = _improve(result, clear, mask[checks], checks)
        if len(checks) > 1:
            starts = checks[:-1]
            window = np.repeat(np.arange(len(starts)), np.diff(checks))  # window of samples 0 .. S-2
            body = qs[:-1]
            rho = self._link_speed_bound
            d_prev = np.abs(body - qs[checks[window]]) @ rho.T  # (S-1, L)
            d_next = np.abs(body - qs[checks[window + 1]]) @ rho.T
            d_max = np.maximum.reduceat(np.minimum(d_prev, d_next), starts, axis=0)  # (W, L)
            seen = np.logical_or.reduceat(mask[:-1], starts, axis=0)  # (W, K)
            bound = np.minimum(clear[:-1], clear[1:]) - d_max[:, :, None]
            bound = np.where(seen[:, None, :], bound, np.inf).min(axis=(1, 2))  # (W,)
            for w in np.argsort(bound, kind="stable"):
                if not bound[w] < result.clearance:
                    break  # this window and all later ones cannot hold a smaller clearance
                idx = np.arange(checks[w] + 1, checks[w + 1])
                if idx.size:
                    result = _improve(result, self.link_clearance(qs[idx], packed), mask[idx], idx)
        return result


@numba.njit(cache=True)
def _capsule_points(
    parents, placements, axes, q, cap_joints, cap_local, work, out
):  # pragma: no cover - numba
    """World end points of capsules: oMi[j] = oMi[parent] M_j Rot(axis_j, q_j) for revolute joints
    in Pinocchio's order (parents before children, joint j uses q[j - 1])."""
    work[0] = np.eye(4)
    for j in range(1, parents.shape[0]):
        ax, ay, az = axes[j, 0], axes[j, 1], axes[j, 2]
        c, s = math.cos(q[j - 1]), math.sin(q[j - 1])
        v = 1.0 - c
        rot = np.empty((3, 3))  # Rodrigues
        rot[0, 0], rot[0, 1], rot[0, 2] = c + ax * ax * v, ax * ay * v - az * s, ax * az * v + ay * s
        rot[1, 0], rot[1, 1], rot[1, 2] = ay * ax * v + az * s, c + ay * ay * v, ay * az * v - ax * s
        rot[2, 0], rot[2, 1], rot[2, 2] = az * ax * v - ay * s, az * ay * v + ax * s, c + az * az * v
        m = work[parents[j]] @ placements[j]
        for r in range(3):
            for k in range(3):
                work[j, r, k] = m[r, 0] * rot[0, k] + m[r, 1] * rot[1, k] + m[r, 2] * rot[2, k]
            work[j, r, 3] = m[r, 3]
        work[j, 3, 0], work[j, 3, 1], work[j, 3, 2], work[j, 3, 3] = 0.0, 0.0, 0.0, 1.0
    for i in range(cap_joints.shape[0]):
        t = work[cap_joints[i]]
        for e in range(2):
            for r in range(3):
                out[i, e, r] = (
                    t[r, 0] * cap_local[i, e, 0]
                    + t[r, 1] * cap_local[i, e, 1]
                    + t[r, 2] * cap_local[i, e, 2]
                    + t[r, 3]
                )


@numba.njit(cache=True)
def _capsule_points_many(
    parents, placements, axes, qs, cap_joints, cap_local, work, out
):  # pragma: no cover - numba
    for i in range(qs.shape[0]):
        _capsule_points(parents, placements, axes, qs[i], cap_joints, cap_local, work, out[i])


@dataclass(frozen=True)
class PathClearance:
    """Least link clearance over a path: ``clearance`` (m; inf if nothing was measured), at sample
    ``sample`` between capsule ``link`` and shape ``obstacle`` (indices); ``evaluated``: how many
    configurations were evaluated (the cost)."""

    clearance: float
    sample: int | None
    link: int | None
    obstacle: int | None
    evaluated: int


def _improve(
    best: PathClearance, clear: NDArray[np.float64], mask: NDArray[np.bool_], samples: NDArray[np.int64]
) -> PathClearance:
    """``best`` updated with clearances (n, L, K) of ``samples`` (n,), shapes counted where ``mask`` (n, K)."""
    masked = np.where(mask[:, None, :], clear, np.inf)
    i, link, obstacle = np.unravel_index(int(np.argmin(masked)), masked.shape)
    value = float(masked[i, link, obstacle])
    evaluated = best.evaluated + len(samples)
    if value < best.clearance:
        return PathClearance(value, int(samples[i]), int(link), int(obstacle), evaluated)
    return PathClearance(best.clearance, best.sample, best.link, best.obstacle, evaluated)


def _speed_bound(model: pin.Model, capsules: LinkCapsules) -> NDArray[np.float64]:
    """See :meth:`Robot.link_speed_bound`."""
    rho = np.zeros((len(capsules), model.nq))
    for c in range(len(capsules)):
        j = int(capsules.joints[c])
        lever = float(np.max(np.linalg.norm(capsules.local[c], axis=1)))  # farthest axis point from joint j
        while j > 0:  # up the chain: joint j moves every point of the capsule
            rho[c, model.joints[j].idx_q] = lever
            lever += float(np.linalg.norm(model.jointPlacements[j].translation))  # |o_j - o_parent(j)|
            j = int(model.parents[j])
    rho.setflags(write=False)
    return rho


def _joint_axis(model: pin.Model, j: int) -> NDArray[np.float64]:
    """Rotation axis of revolute joint j in its own frame (z for the URDF revolute joints here)."""
    short = model.joints[j].shortname()
    table = {"JointModelRX": (1, 0, 0), "JointModelRY": (0, 1, 0), "JointModelRZ": (0, 0, 1)}
    if short in table:
        return np.array(table[short], dtype=float)
    if short == "JointModelRevoluteUnaligned":
        return np.array(model.joints[j].extract().axis, dtype=float)
    # prismatic or other: no fixed point; give an axis that never passes through later origins
    return np.array([np.nan, np.nan, np.nan])


def _capsules_from_geometry(geometry: pin.GeometryModel, source: Path) -> LinkCapsules:
    names, joints, local, radii = [], [], [], []
    for g in geometry.geometryObjects:
        shape = g.geometry
        kind = type(shape).__name__
        if kind == "Cylinder":
            half = float(shape.halfLength)
        elif kind == "Sphere":
            half = 0.0
        else:
            raise RobotError(
                f"{source}: collision geometry '{g.name}' is a {kind}; use <cylinder> or <sphere>"
            )
        ends = np.array([[0.0, 0.0, -half], [0.0, 0.0, half]])
        local.append(ends @ g.placement.rotation.T + g.placement.translation)
        names.append(g.name)
        joints.append(int(g.parentJoint))
        radii.append(float(shape.radius))
    if not names:
        raise RobotError(f"{source}: no <collision> geometry: clearance cannot be measured")
    arr = np.array(local).reshape(-1, 2, 3)
    out = LinkCapsules(tuple(names), np.array(joints, dtype=np.int64), arr, np.array(radii))
    for a in (out.joints, out.local, out.radii):
        a.setflags(write=False)
    return out


def robot_path(model: str | Path) -> Path:
    """The URDF of a model name (``"lwr4plus"`` -> data/robots/lwr4plus.urdf) or a path."""
    p = Path(model)
    if p.suffix.lower() != ".urdf" and p.parent == Path("."):
        return ROBOTS_DIR / f"{model}.urdf"
    return p


def available_robots() -> list[str]:
    """Model names shipped in data/robots/."""
    return sorted(p.stem for p in ROBOTS_DIR.glob("*.urdf"))


def load_robot(model: str | Path, *, tool_frame: str = "tool", tool_offset: float | None = None) -> Robot:
    """Load a robot by name (see :func:`available_robots`) or URDF path.

    ``tool_offset`` (m), when given, moves ``tool_frame`` to that distance beyond the ``flange``
    frame along its z axis (the URDF's own offset is used otherwise). Raises RobotError naming the
    file for a missing or malformed URDF."""
    path = robot_path(model)
    if not path.is_file():
        hint = f" (available: {', '.join(available_robots())})" if not Path(model).suffix else ""
        raise RobotError(f"robot model '{model}': file {path} not found{hint}")
    try:
        tree = ET.parse(path)
    except ET.ParseError as exc:
        raise RobotError(f"{path}: malformed URDF XML: {exc}") from exc
    n_collision = sum(len(link.findall("collision")) for link in tree.getroot().iter("link"))
    try:
        pmodel, collision, _visual = pin.buildModelsFromUrdf(str(path))
    except (ValueError, RuntimeError) as exc:
        raise RobotError(f"{path}: Pinocchio could not read the URDF: {exc}") from exc
    if len(collision.geometryObjects) != n_collision:
        # urdfdom silently drops a link's collision elements when one of them does not parse
        raise RobotError(
            f"{path}: {n_collision} <collision> elements but {len(collision.geometryObjects)} were read "
            "(unsupported geometry? use <cylinder> or <sphere>)"
        )
    if tool_offset is not None:
        if not pmodel.existFrame("flange") or not pmodel.existFrame(tool_frame):
            raise RobotError(f"{path}: tool_offset needs frames 'flange' and '{tool_frame}'")
        if not math.isfinite(tool_offset):
            raise RobotError(f"tool_offset: expected a finite number of metres, got {tool_offset!r}")
        flange = pmodel.frames[pmodel.getFrameId("flange")]
        tool = pmodel.frames[pmodel.getFrameId(tool_frame)]
        if tool.parentJoint != flange.parentJoint:
            raise RobotError(
                f"{path}: '{tool_frame}' and 'flange' must hang on the same joint to set tool_offset"
            )
        tool.placement = flange.placement * pin.SE3(np.eye(3), np.array([0.0, 0.0, float(tool_offset)]))
        pmodel.frames[pmodel.getFrameId(tool_frame)] = tool
    return Robot(pmodel, collision, name=pmodel.name or path.stem, source=path, tool_frame=tool_frame)
