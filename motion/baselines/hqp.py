"""HQP baseline: hierarchical quadratic programming with inequality tasks (Escande, Mansard &
Wieber 2014) set up as in the paper (docs/method.md section 6).

Priority 1, one inequality per obstacle i (it bounds how fast p may approach the obstacle along
the ray from its centre, so that one control cycle Tc cannot cross the surface):

    J_A,i x >= b_i,   J_A,i = (p - c_i)^T / |p - c_i| J,   b_i = (dl_i(p) - d_i(p)) / Tc

Priority 2, the velocity task ``J x = v_r`` with v_r from the second-order system with u_h = 0.
Strict priority is the usual cascade: level 1 finds the smallest violation w* of the
inequalities (``min |w|^2 s.t. A x + w >= b``), level 2 then solves
``min |J x - v_r|^2 + mu |x|^2 s.t. A x >= b - w*``, so the task can never buy its accuracy with
a larger violation. In task space (the point mass, and the generator for the robot's CLIK)
``J`` is the identity and x is the point's velocity.

Solver: ProxQP (ProxSuite, the Pinocchio family), dense, warm-started from the previous cycle's
solution: on these tiny problems (3 unknowns, one row per obstacle) a warm solve takes a couple
of iterations, it accepts the positive semi-definite level-1 Hessian as is, and it is
BSD-licensed. Level 1 is skipped, exactly, whenever x = 0 already satisfies every row
(all b <= 0, i.e. the point is outside every obstacle): then w* = 0.

Safety, honestly: with Tc = dt and explicit Euler, the rows keep p outside every *sphere* by
construction (|p + dt x - c| >= r^T (p - c + dt x) >= dl). For other shapes the row bounds the
radial approach only: sliding along an elongated or boxy surface can still enter it by up to
about ``dt |x|`` per cycle before the next cycle's row (then b > 0) pushes it out again. The
method lets the point run at full nominal speed up to the surface and stop there in one cycle.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import proxsuite
from numba import njit
from numpy.typing import ArrayLike, NDArray

from motion.avoidance import ObstacleArrays
from motion.baselines.base import BaselineGenerator
from motion.errors import SolverError
from motion.generator import GeneratorOptions
from motion.kernels import PAR_ACTIVE, PAR_M, evaluate


# -- the method: pure functions -----------------------------------------------------------------
def obstacle_constraints(
    obs: ObstacleArrays, p: ArrayLike, control_cycle: float
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Task-space rows A (K, n), bounds b (K,) of the priority-1 inequalities ``A x >= b`` at p,
    and the level h^(1/(2m)) (K,) of p for each obstacle. ``control_cycle`` Tc in seconds.

    A_i = (p - c_i)^T / |p - c_i|; b_i = -(d_i - dl_i) / Tc, <= 0 outside obstacle i. For a robot
    Jacobian J the rows are ``A @ J``."""
    p = np.asarray(p, dtype=float)
    k = obs.center.shape[0]
    par = np.zeros((k, PAR_ACTIVE + 1))  # the kernel's parameter layout; only m is read here
    par[:, PAR_M] = obs.exponent
    rows, bounds, level = np.empty((k, p.size)), np.empty(k), np.empty(k)
    _constraints(p, obs.center, obs.semi_axes, obs.rotation, par, control_cycle, rows, bounds, level)
    return rows, bounds, level


@njit(cache=True)
def _constraints(p, C, A, R, par, tc, rows, bounds, level):
    """Compiled body of :func:`obstacle_constraints`, filling rows, bounds and level in place;
    geometry from the generator's kernel (``par[:, PAR_M]`` holds m)."""
    K, n = C.shape
    geo = np.empty((K, 3))
    normal = np.empty((K, n))
    evaluate(p, C, A, R, par, geo, rows, normal)  # rows <- offsets p - c
    for i in range(K):
        d, f = geo[i, 1], geo[i, 2]
        for j in range(n):
            rows[i, j] /= d
        bounds[i] = -(d - f * d) / tc
        level[i] = 1.0 / f


class HierarchicalQP:
    """The two-level cascade above for ``n_vars`` unknowns and ``n_rows`` inequality rows,
    solved with ProxQP (dense) and warm-started across calls. ``damping`` mu >= 0 regularises
    level 2 (needed only when J has fewer rows than columns, e.g. joint space)."""

    def __init__(self, n_vars: int, n_rows: int, *, damping: float = 0.0, tolerance: float = 1e-9) -> None:
        self.n_vars, self.n_rows = n_vars, n_rows
        self.damping, self.tolerance = damping, tolerance
        self.slack = np.zeros(n_rows)
        self.solves = 0
        self._identity_hessian = np.eye(n_vars) * (1.0 + damping)
        self._task: proxsuite.proxqp.dense.QP | None = None
        self._feasibility: proxsuite.proxqp.dense.QP | None = None

    def _new(self, n: int, m: int) -> proxsuite.proxqp.dense.QP:
        qp = proxsuite.proxqp.dense.QP(n, 0, m)
        qp.settings.eps_abs = self.tolerance
        qp.settings.eps_rel = 0.0
        qp.settings.verbose = False
        qp.settings.initial_guess = proxsuite.proxqp.InitialGuess.WARM_START_WITH_PREVIOUS_RESULT
        return qp

    def solve(
        self, rows: ArrayLike, bounds: ArrayLike, v_r: ArrayLike, jacobian: ArrayLike | None = None
    ) -> NDArray[np.float64]:
        """x (n_vars,) for rows A (n_rows, n_vars), bounds b (n_rows,), task v_r and Jacobian J
        (None: identity). Raises SolverError if the solver fails."""
        A = np.asarray(rows, dtype=float)
        b = np.asarray(bounds, dtype=float)
        v_r = np.asarray(v_r, dtype=float)
        self.slack = self._level1(A, b) if np.max(b) > 0.0 else np.zeros(self.n_rows)
        if jacobian is None:
            H = self._identity_hessian
            g = -v_r
        else:
            J = np.asarray(jacobian, dtype=float)
            H = J.T @ J + self.damping * np.eye(self.n_vars)
            g = -J.T @ v_r
        lower = b - self.slack
        if self._task is None:
            self._task = self._new(self.n_vars, self.n_rows)
            self._task.init(H, g, None, None, A, lower, None)
        else:
            self._task.update(H=None if jacobian is None else H, g=g, C=A, l=lower)
        return self._run(self._task, "level 2")

    def _level1(self, A: NDArray[np.float64], b: NDArray[np.float64]) -> NDArray[np.float64]:
        n, m = self.n_vars, self.n_rows
        C = np.hstack([A, np.eye(m)])
        if self._feasibility is None:
            H = np.zeros((n + m, n + m))
            H[n:, n:] = np.eye(m)
            self._feasibility = self._new(n + m, m)
            self._feasibility.init(H, np.zeros(n + m), None, None, C, b, None)
        else:
            self._feasibility.update(C=C, l=b)
        return self._run(self._feasibility, "level 1")[n:]

    def _run(self, qp: proxsuite.proxqp.dense.QP, level: str) -> NDArray[np.float64]:
        qp.solve()
        self.solves += 1
        status = qp.results.info.status
        if status != proxsuite.proxqp.QPSolverOutput.PROXQP_SOLVED:
            raise SolverError(f"HQP {level}: ProxQP returned {status.name}")
        return qp.results.x.copy()


# -- the generator ----------------------------------------------------------------------------
@dataclass(frozen=True)
class HqpOptions(GeneratorOptions):
    """Generator options plus the HQP parameters. ``control_cycle`` Tc (s) of the obstacle rows,
    None: the generator's dt (the paper: Tc = the 1 ms control cycle). The PPC-specific fields
    (deactivation, escape, ...) do not apply; escape is always off."""

    control_cycle: float | None = None
    damping: float = 0.0
    solver_tolerance: float = 1e-9
    escape: bool = False

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.control_cycle is not None and not (
            math.isfinite(self.control_cycle) and self.control_cycle > 0
        ):
            raise ValueError(f"control_cycle: must be None or a number > 0, got {self.control_cycle!r}")
        if not (math.isfinite(self.damping) and self.damping >= 0):
            raise ValueError(f"damping: must be a finite number >= 0, got {self.damping!r}")
        if not (math.isfinite(self.solver_tolerance) and self.solver_tolerance > 0):
            raise ValueError(f"solver_tolerance: must be a number > 0, got {self.solver_tolerance!r}")


class HqpGenerator(BaselineGenerator):
    """HQP with the Generator's public API, in task space (J = identity): ``velocity`` is the
    QP's solution x for the task v_r = v_n (see :mod:`motion.baselines`). A cycle whose QP fails
    stops the point (x = 0) and is counted in ``qp_failures`` and logged as an event."""

    method = "hqp"
    options_class = HqpOptions

    qp_failures = 0
    _qp: HierarchicalQP | None = None

    def _advance(self, n: int, out_p: NDArray[np.float64], out_v: NDArray[np.float64]) -> None:
        opt: HqpOptions = self.options  # type: ignore[assignment]
        tc = opt.control_cycle or self.dt
        alpha, beta, dt = self.dynamics.alpha, self.dynamics.beta, self.dt
        p, vn, v, target = self._p, self._vn, self._v, self._target
        k = len(self._obstacles)
        if k and (self._qp is None or self._qp.n_rows != k):
            self._qp = HierarchicalQP(self.dim, k, damping=opt.damping, tolerance=opt.solver_tolerance)
        rows, bounds, level = np.empty((k, self.dim)), np.empty(k), np.empty(k)
        a = self._arr
        qp = self._qp
        for i in range(n):
            vn += dt * (-alpha * vn - beta * (p - target))
            if k:
                _constraints(p, a.center, a.semi_axes, a.rotation, self._par, tc, rows, bounds, level)
                # level of the position reached by the previous cycle (the last one is added below)
                np.minimum(self._min_level, level, out=self._min_level)
                try:
                    assert qp is not None  # built above whenever there are obstacles
                    v[:] = qp.solve(rows, bounds, vn)
                except SolverError as exc:
                    v[:] = 0.0
                    self.qp_failures += 1
                    self._log("qp_failure", None, error=str(exc))
            else:
                v[:] = vn
            p += dt * v
            out_p[i] = p
            out_v[i] = v
        if k:
            _constraints(p, a.center, a.semi_axes, a.rotation, self._par, tc, rows, bounds, level)
            np.minimum(self._min_level, level, out=self._min_level)

    def _rebuild(self, keep: int | None = None, removed: int | None = None) -> None:
        super()._rebuild(keep, removed)
        self._qp = None  # the rows changed: a new problem (warm start from the old one is meaningless)
