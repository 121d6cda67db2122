"""Closed-loop inverse kinematics (CLIK): desired tool motion -> joint velocities, one cycle at a time.

Two tasks, in the robot base frame (``orientation_mode``):

- ``"hold"`` (default), 6-D: the tool *position* follows the generator, the tool *orientation* holds
  a fixed rotation (the start orientation unless another is given)::

    v_task = [ v_des + Kp (p_des - p(q)) ;  Ko e_o ],   e_o = 1/2 vee(R_des R^T - R R_des^T)

  (e_o = sin(angle) * axis of the orientation error: the classic small-error form, exact in direction.)
- ``"free"``, 3-D: the position row only, ``v_task = v_des + Kp (p_des - p(q))`` with the linear rows
  of J. The orientation is whatever the null-space motion makes of it: four free degrees of freedom
  on the LWR4+ instead of one, which is what lets it reach targets the held orientation cannot
  (e.g. the paper's scene B, where the held start orientation drives A4 into its limit).

Joint velocities by damped least squares, with the joint-limit gradient projected into the null space
of the task (one redundant degree of freedom of the LWR4+ for "hold", four for "free")::

    qdot = J# v_task + (I - J# J) qdot_0,    J# = J^T (J J^T + lambda^2 I)^-1

The damping ``lambda`` is zero away from singularities and grows smoothly as the smallest singular
value of J drops below ``singular_threshold`` (Nakamura/Chiaverini). Limits, without bending the path:

- position limits: a joint that would leave its range in this cycle is *saturated* (moved exactly to
  its limit) and the task is re-solved by the remaining joints (the saturation-in-the-null-space idea
  of Flacco et al. 2012), so the tool still moves along the desired direction;
- speed limits: if any joint would exceed its limit, the *whole* joint velocity is scaled by one
  factor, so the tool slows down along the same path; no joint is clipped alone.

The linear algebra (6x6 or 3x3 solves, the smallest eigenvalue) runs in one compiled call: NumPy's
``linalg`` costs ~7 us per call on these tiny matrices, the whole cycle here costs a few us.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike, NDArray

from motion.robot.model import Robot, RobotError

ORIENTATION_MODES = ("hold", "free")


@dataclass(frozen=True)
class ClikOptions:
    """Gains and limits of the CLIK. Gains in 1/s; ``damping`` the largest DLS lambda (task units);
    ``singular_threshold`` the smallest singular value below which damping starts;
    ``nullspace_gain`` (rad/s) the joint-limit avoidance speed at a joint's limit (it pulls linearly
    towards mid-range); ``speed_fraction`` of the URDF velocity limits that may be used."""

    position_gain: float = 50.0
    orientation_gain: float = 50.0
    damping: float = 0.05
    singular_threshold: float = 0.04
    nullspace_gain: float = 0.5
    speed_fraction: float = 1.0

    def __post_init__(self) -> None:
        for name in ("position_gain", "orientation_gain", "damping", "singular_threshold", "nullspace_gain"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise RobotError(f"clik.{name}: expected a finite number >= 0, got {value!r}")
        if not (0 < self.speed_fraction <= 1):
            raise RobotError(f"clik.speed_fraction: expected a number in (0, 1], got {self.speed_fraction!r}")


@dataclass
class ClikInfo:
    """What the last cycle did: tool position error (m) and orientation error (rad; 0 in "free"
    mode, where the orientation is not a task) *before* the cycle, smallest singular value of J,
    the DLS damping used, the speed scale applied (1: none), and how many joints were saturated
    at a position limit."""

    position_error: float = 0.0
    orientation_error: float = 0.0
    sigma_min: float = 0.0
    damping: float = 0.0
    speed_scale: float = 1.0
    saturated: int = 0


class Clik:
    """CLIK for ``robot``'s tool frame at a fixed cycle ``dt`` (s).

    ``orientation_mode``: "hold" (6-D task) or "free" (3-D, position only), see the module
    docstring. ``orientation`` (3, 3): the tool rotation to hold (base frame) in "hold" mode; None
    holds the orientation at the first call. Call :meth:`step` once per cycle with the desired position at the current time
    and the desired velocity over the cycle (for a semi-implicit Euler generator that is exactly its
    new velocity, so the feedforward and the feedback agree)."""

    def __init__(
        self,
        robot: Robot,
        *,
        dt: float = 0.001,
        orientation_mode: str = "hold",
        orientation: ArrayLike | None = None,
        options: ClikOptions = ClikOptions(),
    ):
        if not (math.isfinite(dt) and dt > 0):
            raise RobotError(f"dt: must be > 0, got {dt!r}")
        if orientation_mode not in ORIENTATION_MODES:
            raise RobotError(f"orientation_mode: expected 'hold' or 'free', got {orientation_mode!r}")
        if orientation_mode == "free" and orientation is not None:
            raise RobotError("orientation: a rotation to hold was given with orientation_mode 'free'")
        self.robot = robot
        self.dt = float(dt)
        self.options = options
        self.orientation_mode = orientation_mode
        self.orientation = None if orientation is None else _rotation(orientation)
        rows = 6 if orientation_mode == "hold" else 3
        n = robot.nq
        self._limits = np.array([robot.lower, robot.upper, robot.velocity_limit * options.speed_fraction])
        self._gains = np.array(
            [
                options.position_gain,
                options.orientation_gain,
                options.damping,
                options.singular_threshold,
                options.nullspace_gain,
                self.dt,
            ]
        )
        self._evec = np.full(rows, 1.0 / math.sqrt(rows))  # warm start of the smallest eigenvector of J J^T
        self._qdot = np.empty(n)
        self._info = np.zeros(6)
        self._zero = np.zeros(n)

    def velocity(self, q: ArrayLike, p_des: ArrayLike, v_des: ArrayLike) -> NDArray[np.float64]:
        """Joint velocity (nq,) (rad/s) for this cycle, from joint values ``q`` (rad), desired tool
        position ``p_des`` (m) and velocity ``v_des`` (m/s), base frame. Does not change ``q``."""
        robot = self.robot
        q = np.asarray(q, dtype=float)
        jac = pin.computeFrameJacobian(
            robot.model, robot.data, q, robot.tool_frame_id, pin.LOCAL_WORLD_ALIGNED
        )
        pose = robot.data.oMf[robot.tool_frame_id]
        return self.velocity_at(
            jac,
            pose.translation,
            pose.rotation,
            q,
            np.asarray(p_des, float),
            np.asarray(v_des, float),
            self._zero,
        ).copy()

    def velocity_at(
        self,
        jac: NDArray[np.float64],
        position: NDArray[np.float64],
        rotation: NDArray[np.float64],
        q: NDArray[np.float64],
        p_des: NDArray[np.float64],
        v_des: NDArray[np.float64],
        z_extra: NDArray[np.float64],
    ) -> NDArray[np.float64]:
        """The cycle from kinematics already computed: tool Jacobian ``jac`` (6, nq) (base-frame
        axes), tool ``position`` (m) and ``rotation`` at ``q``; ``z_extra`` (nq,) rad/s is added to
        the null-space preference (projected out of the task). Returns an internal buffer (copy it
        to keep it past the next call)."""
        if self.orientation_mode == "free":
            position_kernel(
                jac,
                position,
                p_des,
                v_des,
                q,
                self._limits,
                self._gains,
                self._evec,
                self._qdot,
                self._info,
                z_extra,
            )
            return self._qdot
        if self.orientation is None:
            self.orientation = rotation.copy()
        clik_kernel(
            jac,
            position,
            rotation,
            p_des,
            v_des,
            self.orientation,
            q,
            self._limits,
            self._gains,
            self._evec,
            self._qdot,
            self._info,
            z_extra,
        )
        return self._qdot

    @property
    def info(self) -> ClikInfo:
        """What the last cycle did (see :class:`ClikInfo`)."""
        i = self._info
        return ClikInfo(float(i[0]), float(i[1]), float(i[2]), float(i[3]), float(i[4]), int(i[5]))

    def step(
        self, q: ArrayLike, p_des: ArrayLike, v_des: ArrayLike
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """One cycle on the kinematic model: returns (q_next (rad), qdot (rad/s))."""
        qdot = self.velocity(q, p_des, v_des)
        return np.asarray(q, dtype=float) + qdot * self.dt, qdot


def _rotation(value: ArrayLike) -> NDArray[np.float64]:
    r = np.asarray(value, dtype=float)
    if r.shape != (3, 3) or not np.all(np.isfinite(r)) or not np.allclose(r.T @ r, np.eye(3), atol=1e-6):
        raise RobotError("orientation: expected a 3x3 rotation matrix")
    return r


@numba.njit(cache=True)
def clik_kernel(
    jac, p, rot, p_des, v_des, rot_des, q, limits, gains, evec, qdot, info, z_extra
):  # pragma: no cover - numba
    """The whole cycle: task velocity, then :func:`_dls`. ``limits`` (3, n): lower, upper, vmax;
    ``gains``: Kp, Ko, lambda_max, sigma threshold, null-space gain, dt; ``evec`` (6,): warm start
    of the smallest eigenvector of J J^T. info <- [|e_p|, orientation error, sigma_min, lambda,
    speed scale, saturated joints]. ``z_extra`` (n,) rad/s: a joint motion added to the null-space
    preference (the whole arm's link repulsion; zeros for the tool alone)."""
    task = np.empty(6)
    e2 = 0.0
    for i in range(3):
        e = p_des[i] - p[i]
        e2 += e * e
        task[i] = v_des[i] + gains[0] * e
    # M = R_des R^T; e_o = vee(M - M^T) / 2 = sin(angle) axis
    m = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            m[i, j] = rot_des[i, 0] * rot[j, 0] + rot_des[i, 1] * rot[j, 1] + rot_des[i, 2] * rot[j, 2]
    task[3] = gains[1] * 0.5 * (m[2, 1] - m[1, 2])
    task[4] = gains[1] * 0.5 * (m[0, 2] - m[2, 0])
    task[5] = gains[1] * 0.5 * (m[1, 0] - m[0, 1])
    info[0] = math.sqrt(e2)
    info[1] = math.acos(min(1.0, max(-1.0, 0.5 * (m[0, 0] + m[1, 1] + m[2, 2] - 1.0))))
    _dls(jac, task, q, limits[0], limits[1], limits[2], gains[5], gains, evec, qdot, info, z_extra)


@numba.njit(cache=True)
def position_kernel(jac, p, p_des, v_des, q, limits, gains, evec, qdot, info, z_extra):  # pragma: no cover
    """The "free" cycle: 3-D position task on the linear rows of ``jac`` (6, n), then :func:`_dls`
    (arguments as :func:`clik_kernel`; ``evec`` (3,))."""
    n = q.shape[0]
    lin = np.empty((3, n))
    task = np.empty(3)
    e2 = 0.0
    for i in range(3):
        e = p_des[i] - p[i]
        e2 += e * e
        task[i] = v_des[i] + gains[0] * e
        for j in range(n):
            lin[i, j] = jac[i, j]
    info[0] = math.sqrt(e2)
    info[1] = 0.0
    _dls(lin, task, q, limits[0], limits[1], limits[2], gains[5], gains, evec, qdot, info, z_extra)


@numba.njit(cache=True)
def _min_eigenvalue(a, low, evec):  # pragma: no cover - numba
    """Smallest eigenvalue of SPD ``a`` whose Cholesky factor is ``low``: a few steps of inverse
    iteration from last cycle's eigenvector ``evec`` (updated), then the Rayleigh quotient. J moves
    little per cycle, so the warm start is nearly converged; the damping only needs a close value."""
    n = a.shape[0]
    y = np.empty(n)
    for _ in range(3):
        _cholesky_apply_inverse(low, evec, y)
        norm = 0.0
        for i in range(n):
            norm += y[i] * y[i]
        norm = math.sqrt(norm)
        if norm == 0.0 or not math.isfinite(norm):
            break
        for i in range(n):
            evec[i] = y[i] / norm
    rq = 0.0
    for i in range(n):
        s = 0.0
        for k in range(n):
            s += a[i, k] * evec[k]
        rq += evec[i] * s
    return rq


@numba.njit(cache=True)
def _cholesky_factor(a, low):  # pragma: no cover - numba
    """Lower Cholesky factor of symmetric positive (semi)definite ``a`` into ``low``."""
    n = a.shape[0]
    for i in range(n):
        for j in range(i + 1):
            s = a[i, j]
            for k in range(j):
                s -= low[i, k] * low[j, k]
            if i == j:
                low[i, i] = math.sqrt(max(s, 1e-300))
            else:
                low[i, j] = s / low[j, j]


@numba.njit(cache=True)
def _cholesky_apply_inverse(low, b, x):  # pragma: no cover - numba
    """x = (L L^T)^-1 b."""
    n = low.shape[0]
    for i in range(n):  # forward: L y = b
        s = b[i]
        for k in range(i):
            s -= low[i, k] * x[k]
        x[i] = s / low[i, i]
    for i in range(n - 1, -1, -1):  # backward: L^T x = y
        s = x[i]
        for k in range(i + 1, n):
            s -= low[k, i] * x[k]
        x[i] = s / low[i, i]


@numba.njit(cache=True)  # long: damped least squares with limit saturation in one compiled kernel
def _dls(jac, task, q, lower, upper, vmax, dt, gains, evec, qdot, info, z_extra):  # pragma: no cover - numba
    """Damped least squares for the task ``jac`` (m, n) qdot = ``task`` (m,) with null-space
    joint-limit avoidance, saturation of joints at their position limits (task re-solved by the
    others) and uniform speed scaling.
    info[2:6] <- [sigma_min, lambda, speed scale, saturated joints]."""
    n = q.shape[0]
    m = jac.shape[0]  # task rows: 6 ("hold") or 3 ("free")
    a = np.empty((m, m))
    low = np.empty((m, m))
    mask = np.ones(n)
    qsat = np.zeros(n)
    z = np.empty(n)
    r = np.empty(m)
    x = np.empty(m)
    jz = np.empty(m)
    y = np.empty(m)
    lam2_max = gains[2] * gains[2]
    eps2 = gains[3] * gains[3]
    sigma2 = 0.0
    lam2 = 0.0
    saturated = 0
    for _attempt in range(n + 1):
        for i in range(m):
            for k in range(i, m):
                s = 0.0
                for j in range(n):
                    s += jac[i, j] * mask[j] * jac[k, j]
                a[i, k] = s
                a[k, i] = s
        for i in range(m):
            a[i, i] += 1e-12  # keeps the factor finite at an exact singularity
        _cholesky_factor(a, low)
        sigma2 = max(_min_eigenvalue(a, low, evec), 0.0)
        lam2 = 0.0 if sigma2 >= eps2 else (1.0 - sigma2 / eps2) * lam2_max
        if lam2 > 0.0:
            for i in range(m):
                a[i, i] += lam2
            _cholesky_factor(a, low)
        # task part, with saturated joints' motion already accounted for
        for i in range(m):
            s = task[i]
            for j in range(n):
                s -= jac[i, j] * qsat[j]
            r[i] = s
        _cholesky_apply_inverse(low, r, x)
        # null-space part: z = joint-limit gradient on the free joints, minus its task component
        for j in range(n):
            half = 0.5 * (upper[j] - lower[j])
            z[j] = mask[j] * (z_extra[j] - gains[4] * (q[j] - 0.5 * (upper[j] + lower[j])) / half)
        for i in range(m):
            s = 0.0
            for j in range(n):
                s += jac[i, j] * z[j]
            jz[i] = s
        _cholesky_apply_inverse(low, jz, y)
        for j in range(n):
            s = 0.0
            for i in range(m):
                s += jac[i, j] * (x[i] - y[i])
            qdot[j] = qsat[j] + mask[j] * s + z[j]
        # position limits: saturate the joints that would leave their range, then re-solve
        newly = 0
        for j in range(n):
            if mask[j] == 0.0:
                continue
            nxt = q[j] + qdot[j] * dt
            if nxt > upper[j] or nxt < lower[j]:
                bound = upper[j] if nxt > upper[j] else lower[j]
                qsat[j] = (bound - q[j]) / dt
                mask[j] = 0.0
                newly += 1
        saturated += newly
        if newly == 0:
            break
    scale = 1.0
    for j in range(n):
        ratio = abs(qdot[j]) / vmax[j]
        if ratio > scale:
            scale = ratio
    if scale > 1.0:
        for j in range(n):
            qdot[j] /= scale
    info[2] = math.sqrt(sigma2)
    info[3] = math.sqrt(lam2)
    info[4] = 1.0 / scale
    info[5] = saturated
