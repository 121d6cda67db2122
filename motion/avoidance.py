"""The prescribed-performance (PPC) obstacle-avoidance signal (docs/method.md sections 2-3).

This module is the readable, vectorised-numpy statement of the method: obstacles are stacked into
arrays and every quantity is computed for all of them at once. The generator's hot loop runs the
same equations compiled with numba (``motion.kernels``); the tests hold the two to each other and
to the reference values of docs/method.md section 8.

Per obstacle i, with d = |p - c|, f = h^(-1/(2m)), dl = f d (centre-to-surface distance along the
ray through p), the clearance along the ray is ``gap = d - dl`` and the barrier keeps
``0 < gap < rho`` where ``rho = max(gap(p0), gap(pT)) + eta`` is fixed at activation.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from motion.errors import GeneratorError, ShapeError
from motion.point_kernels import first_violation, gaps_at, levels_at
from motion.superellipsoid import Superellipsoid, check_ranges
from motion.validation import (
    COORD_MAX,
    ETA_MAX,
    ETA_MIN,
    EXPONENT_MAX,
    EXPONENT_MIN,
    GAIN_MAX,
    GAIN_MIN,
    SEMI_AXIS_MAX,
    SEMI_AXIS_MIN,
    number,
)


@dataclass(frozen=True)
class Obstacle:
    """An obstacle for the generator: its shape and its avoidance parameters.

    ``gain`` is kh (the barrier potential's weight), ``eta`` (same unit as positions) the allowed
    overshoot of the barrier beyond the larger of the start and target clearances."""

    id: str
    shape: Superellipsoid
    gain: float = 0.02
    eta: float = 0.1

    def __post_init__(self) -> None:
        # the valid ranges of motion.validation (the module doc there says why)
        where = f"obstacle {self.id!r}"
        number(f"{where}.gain", self.gain, GeneratorError, minimum=GAIN_MIN, maximum=GAIN_MAX)
        number(f"{where}.eta", self.eta, GeneratorError, minimum=ETA_MIN, maximum=ETA_MAX)

    def same_as(self, other: Obstacle) -> bool:
        """Same shape and parameters (the id aside): an obstacle set's unchanged member."""
        if self is other:
            return True
        sa, sb = self.shape, other.shape
        # bytes comparisons: a set of 256 obstacles is compared member by member at 200 sets/s
        return (
            self.gain == other.gain
            and self.eta == other.eta
            and sa.exponent == sb.exponent
            and sa.center.shape == sb.center.shape
            and sa.center.tobytes() == sb.center.tobytes()
            and sa.semi_axes.tobytes() == sb.semi_axes.tobytes()
            and sa.rotation.tobytes() == sb.rotation.tobytes()
        )


def check_obstacles(
    obstacles: Sequence[Obstacle], dim: int, points: Sequence[tuple[str, NDArray[np.float64]]]
) -> None:
    """GeneratorError naming the obstacle unless each has dimension ``dim``, lies within the
    valid ranges (shapes built unchecked, ``Superellipsoid.trusted``, included) and leaves every
    named point (name, (n,) position) strictly outside."""
    if not obstacles:
        return
    for o in obstacles:
        if o.shape.dim != dim or o.shape.semi_axes.shape != (dim,):
            raise GeneratorError(f"obstacle {o.id!r}: has dimension {o.shape.dim}, the space has {dim}")
    _check(obstacles, ObstacleArrays.stack(obstacles, dim), points, ranges=True)


def check_outside(obstacles: Sequence[Obstacle], points: Sequence[tuple[str, NDArray[np.float64]]]) -> None:
    """GeneratorError naming the first obstacle that contains a named point or has it on its
    surface (level <= 1 + 1e-9)."""
    if obstacles:
        _check(obstacles, ObstacleArrays.stack(obstacles, obstacles[0].shape.dim), points, ranges=False)


def _check(
    obstacles: Sequence[Obstacle],
    arr: ObstacleArrays,
    points: Sequence[tuple[str, NDArray[np.float64]]],
    ranges: bool,
) -> None:
    """One compiled pass (~20 us with the stacking, where the numpy one cost ~100 us for a few
    obstacles: live perception checks the moved obstacles of every set, 100 sets/s): the ranges
    first (check_ranges names the field of the first one out of them), then the points."""
    dim = arr.center.shape[1]
    if not points:
        pts = np.empty((0, dim))
    else:
        for what, p in points:
            if np.shape(p) != (dim,):
                raise GeneratorError(f"{what}: has shape {np.shape(p)}, the obstacles are {dim}-D")
        pts = np.array([p for _, p in points], dtype=float)
    lo, hi = (SEMI_AXIS_MIN, SEMI_AXIS_MAX) if ranges else (-np.inf, np.inf)
    k, j, level = first_violation(
        arr.center, arr.semi_axes, arr.rotation, arr.exponent, pts,
        COORD_MAX if ranges else np.inf, lo, hi, EXPONENT_MIN if ranges else -np.inf,
        EXPONENT_MAX if ranges else np.inf, 1.0 + 1e-9,
    )  # fmt: skip
    if k < 0:
        return
    if j < 0:
        try:
            check_ranges(obstacles[k].shape, f"obstacle {obstacles[k].id!r}")
        except ShapeError as exc:
            raise GeneratorError(str(exc)) from exc
        _check(obstacles, arr, points, ranges=False)  # (check_ranges is the authority on ranges)
        return
    what, point = points[j]
    raise GeneratorError(
        f"{what} {np.round(point, 4).tolist()} is inside or on obstacle {obstacles[k].id!r} "
        f"(level {level:.4f} <= 1)"
    )


@dataclass(frozen=True)
class ObstacleArrays:
    """Obstacles stacked for vectorised evaluation: K obstacles in R^n."""

    center: NDArray[np.float64]  # (K, n)
    semi_axes: NDArray[np.float64]  # (K, n)
    exponent: NDArray[np.float64]  # (K,)
    rotation: NDArray[np.float64]  # (K, n, n) obstacle frame to world
    gain: NDArray[np.float64]  # (K,)
    eta: NDArray[np.float64]  # (K,)

    @classmethod
    def stack(cls, obstacles: Sequence[Obstacle], dim: int) -> ObstacleArrays:
        k = len(obstacles)
        for o in obstacles:
            if o.shape.dim != dim:
                raise GeneratorError(f"obstacle {o.id!r}: has dimension {o.shape.dim}, the space has {dim}")
        return cls(
            center=np.array([o.shape.center for o in obstacles], dtype=float).reshape(k, dim),
            semi_axes=np.array([o.shape.semi_axes for o in obstacles], dtype=float).reshape(k, dim),
            exponent=np.array([o.shape.exponent for o in obstacles], dtype=float),
            rotation=np.array([o.shape.rotation for o in obstacles], dtype=float).reshape(k, dim, dim),
            gain=np.array([o.gain for o in obstacles], dtype=float),
            eta=np.array([o.eta for o in obstacles], dtype=float),
        )

    def write(self, idx: NDArray[np.int64], obstacles: Sequence[Obstacle]) -> None:
        """Rows ``idx`` rewritten in place from ``obstacles`` (one per row, of this dimension)."""
        for k, o in zip(idx.tolist(), obstacles):
            self.center[k], self.semi_axes[k], self.rotation[k] = (
                o.shape.center,
                o.shape.semi_axes,
                o.shape.rotation,
            )
            self.exponent[k], self.gain[k], self.eta[k] = o.shape.exponent, o.gain, o.eta

    def take(self, idx: NDArray[np.int64]) -> ObstacleArrays:
        """The obstacles ``idx`` (copies of their rows)."""
        return ObstacleArrays(
            self.center[idx],
            self.semi_axes[idx],
            self.exponent[idx],
            self.rotation[idx],
            self.gain[idx],
            self.eta[idx],
        )


@dataclass(frozen=True)
class Geometry:
    """Per-obstacle geometry of one point p (arrays over K obstacles)."""

    h: NDArray[np.float64]  # (K,) implicit value
    distance: NDArray[np.float64]  # (K,) d = |p - c|
    f: NDArray[np.float64]  # (K,) h^(-1/(2m)), < 1 outside
    gap: NDArray[np.float64]  # (K,) d - dl: clearance along the ray from the centre
    normal: NDArray[np.float64]  # (K, n) (1/(2m)) grad h, world frame
    offset: NDArray[np.float64]  # (K, n) p - c


def geometry(obs: ObstacleArrays, p: ArrayLike) -> Geometry:
    """Evaluate h, d, f, gap and the normal of every obstacle at point p (n,)."""
    offset = np.asarray(p, dtype=float)[None, :] - obs.center
    s = np.einsum("kj,kji->ki", offset, obs.rotation) / obs.semi_axes
    two_m = 2.0 * obs.exponent[:, None]
    h = np.sum(np.abs(s) ** two_m, axis=1)
    d = np.linalg.norm(offset, axis=1)
    f = h ** (-1.0 / (2.0 * obs.exponent))
    local_normal = np.sign(s) * np.abs(s) ** (two_m - 1.0) / obs.semi_axes
    normal = np.einsum("kij,kj->ki", obs.rotation, local_normal)
    return Geometry(h=h, distance=d, f=f, gap=d - f * d, normal=normal, offset=offset)


def gaps(obs: ObstacleArrays, p: ArrayLike, idx: NDArray[np.int64]) -> NDArray[np.float64]:
    """The gaps of :func:`geometry` of point p (n,) for obstacles ``idx`` only, compiled (~2 us
    where :func:`geometry` of the few re-activated obstacles costs ~50 us with its copies)."""
    out = np.empty(len(idx))
    gaps_at(np.asarray(p, dtype=float), obs.center, obs.semi_axes, obs.rotation, obs.exponent, idx, out)
    return out


def point_levels(obs: ObstacleArrays, p: ArrayLike) -> NDArray[np.float64]:
    """The level h^(1/2m) of point p (n,) in every obstacle (K,): 1 on a surface, < 1 inside. The
    compiled pass of :func:`motion.point_kernels.levels_at` (~5 us for 64 obstacles against ~50 us for
    :func:`geometry`, which also gives the normals)."""
    out = np.empty(len(obs.exponent))
    levels_at(np.asarray(p, dtype=float), obs.center, obs.semi_axes, obs.rotation, obs.exponent, out)
    return out


def warm_up() -> None:
    """Compile (or load from numba's cache) the point kernels with the argument types of live use:
    a generator built without obstacles never calls them, and the first obstacle set would then
    compile them while the 1 kHz loop waits for the GIL (measured: a 46 ms stall in a CI run)."""
    obstacles = [Obstacle("warm-up", Superellipsoid(np.zeros(3), np.full(3, 0.1), 2.0))]
    point = np.ones(3)
    check_obstacles(obstacles, 3, (("point", point),))
    check_outside(obstacles, (("point", point),))
    arr = ObstacleArrays.stack(obstacles, 3)
    gaps(arr, point, np.zeros(1, dtype=np.int64))
    point_levels(arr, point)


@dataclass(frozen=True)
class Barrier:
    """Activation constants of each obstacle: ``rho`` (barrier width) and ``gap_target`` (gT)."""

    rho: NDArray[np.float64]
    gap_target: NDArray[np.float64]


def activate(obs: ObstacleArrays, p0: ArrayLike, target: ArrayLike) -> Barrier:
    """Barrier constants for activation at p0 with target pT (docs/method.md section 3)."""
    g0 = geometry(obs, p0).gap
    gt = geometry(obs, target).gap
    return Barrier(rho=np.maximum(g0, gt) + obs.eta, gap_target=gt)


def direction(geo: Geometry) -> NDArray[np.float64]:
    """lambda_i (K, n) with eps_i' = lambda_i^T p' (eq. 21-22)."""
    radial = geo.offset / geo.distance[:, None]
    return (1.0 - geo.f)[:, None] * radial + (geo.f * geo.distance / geo.h)[:, None] * geo.normal


def ppc_terms(obs: ObstacleArrays, barrier: Barrier, p: ArrayLike) -> NDArray[np.float64]:
    """Avoidance signal of each obstacle, u_h,i (K, n) = -kh_i xi_i (dT/deps)_i lambda_i (eq. 23).

    Outside an obstacle's barrier set the transformed error is undefined; the result is then NaN
    for that obstacle, which callers treat as a barrier violation."""
    geo = geometry(obs, p)
    gt, upper = barrier.gap_target, barrier.rho - barrier.gap_target
    eps = geo.gap - gt
    with np.errstate(invalid="ignore", divide="ignore"):
        xi = np.log((1.0 + eps / gt) / (1.0 - eps / upper))
        dxi = 1.0 / (gt + eps) + 1.0 / (upper - eps)
    return -(obs.gain * xi * dxi)[:, None] * direction(geo)


def ppc_signal(
    obstacles: Sequence[Obstacle], p: ArrayLike, target: ArrayLike, p0: ArrayLike
) -> NDArray[np.float64]:
    """Summed PPC avoidance signal u_h (n,) at p for obstacles activated at p0 with target pT (eq. 28)."""
    p = np.asarray(p, dtype=float)
    obs = ObstacleArrays.stack(obstacles, p.size)
    return ppc_terms(obs, activate(obs, p0, target), p).sum(axis=0)


def transformed_error(obs: ObstacleArrays, barrier: Barrier, p: ArrayLike) -> NDArray[np.float64]:
    """xi_i (K,) at p; part of the Lyapunov function 1/2 sum kh_i xi_i^2."""
    gt, upper = barrier.gap_target, barrier.rho - barrier.gap_target
    eps = geometry(obs, p).gap - gt
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.log((1.0 + eps / gt) / (1.0 - eps / upper))
