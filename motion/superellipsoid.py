"""The obstacle model: a superellipsoid in R^n, the one shape type used everywhere.

    h(p) = sum_j |r_j / a_j|^(2m),   r = R^T (p - c)

with centre ``c``, semi-axes ``a``, exponent ``m >= 1`` and rotation ``R`` (obstacle frame to
world). ``h = 1`` on the surface, ``h < 1`` inside. ``level = h^(1/(2m))`` is homogeneous of
degree one in ``r`` (scaling the shape by ``s`` about its centre divides the level by ``s``), which
makes it a natural "how many surfaces away" measure: 1 on the surface, 2 on the surface scaled by 2.

Positions are in metres (task space) or radians (configuration space), in the frame the caller uses
(the robot base frame throughout this project).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from motion.errors import ShapeError
from motion.validation import (
    COORD_MAX,
    DIM_MAX,
    EXPONENT_MAX,
    EXPONENT_MIN,
    QUATERNION_MAX,
    QUATERNION_NORM_MIN,
    SEMI_AXIS_MAX,
    SEMI_AXIS_MIN,
    fail,
    number,
    vector,
)


def quaternion_to_matrix(q: ArrayLike) -> NDArray[np.float64]:
    """Rotation matrix of a quaternion ``[w, x, y, z]`` (normalised here)."""
    w, x, y, z = np.asarray(q, dtype=float) / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def matrix_to_quaternion(rot: ArrayLike) -> NDArray[np.float64]:
    """Quaternion ``[w, x, y, z]`` (w >= 0) of a 3x3 rotation matrix."""
    m = np.asarray(rot, dtype=float)
    tr = np.trace(m)
    if tr > 0:
        s = 2.0 * math.sqrt(tr + 1.0)
        q = [0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s]
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
        q = [(m[2, 1] - m[1, 2]) / s, 0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s]
    elif m[1, 1] > m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
        q = [(m[0, 2] - m[2, 0]) / s, (m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s]
    else:
        s = 2.0 * math.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
        q = [(m[1, 0] - m[0, 1]) / s, (m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s]
    out = np.asarray(q)
    out /= np.linalg.norm(out)
    return -out if out[0] < 0 else out


def check_ranges(shape: Superellipsoid, where: str = "shape") -> None:
    """ShapeError naming the field unless the shape's centre, semi-axes and exponent lie within
    the valid ranges (:mod:`motion.validation`); for shapes built by :meth:`Superellipsoid.trusted`."""
    c, a, m = shape.center, shape.semi_axes, shape.exponent
    if not 0 < c.size <= DIM_MAX:
        fail(ShapeError, f"{where}.center", f"expected 1 to {DIM_MAX} numbers, got {c.size}", "length")
    if not (np.all(np.abs(c) <= COORD_MAX)):  # NaN fails too
        fail(
            ShapeError, f"{where}.center", f"expected finite numbers within +-{COORD_MAX:g}, got {c.tolist()}"
        )
    if a.shape != c.shape or not np.all((a >= SEMI_AXIS_MIN) & (a <= SEMI_AXIS_MAX)):
        fail(
            ShapeError,
            f"{where}.semi_axes",
            f"expected {c.size} numbers within [{SEMI_AXIS_MIN:g}, {SEMI_AXIS_MAX:g}], got {a.tolist()}",
        )
    if not EXPONENT_MIN <= m <= EXPONENT_MAX:
        fail(
            ShapeError,
            f"{where}.m",
            f"expected a number within [{EXPONENT_MIN:g}, {EXPONENT_MAX:g}], got {m!r}",
        )


@dataclass(frozen=True, eq=False)
class Superellipsoid:
    """A superellipsoid: ``center`` (n,), ``semi_axes`` (n,) > 0, ``exponent`` m >= 1 (real),
    ``rotation`` (n, n) orthonormal, obstacle frame to world (identity when axis-aligned)."""

    center: NDArray[np.float64]
    semi_axes: NDArray[np.float64]
    exponent: float = 1.0
    rotation: NDArray[np.float64] = field(default=None)  # type: ignore[arg-type]  # None: identity

    def __post_init__(self) -> None:
        center = vector("center", self.center, ShapeError, minimum=-COORD_MAX, maximum=COORD_MAX)
        n = center.size
        if n > DIM_MAX:
            fail(ShapeError, "center", f"expected at most {DIM_MAX} numbers, got {n}", "length")
        axes = vector(
            "semi_axes", self.semi_axes, ShapeError, n, minimum=SEMI_AXIS_MIN, maximum=SEMI_AXIS_MAX
        )
        m = number("m", self.exponent, ShapeError, minimum=EXPONENT_MIN, maximum=EXPONENT_MAX)
        if self.rotation is None:
            rot = np.eye(n)
        else:
            rot = np.asarray(self.rotation, dtype=float)
            if rot.shape != (n, n) or not np.all(np.isfinite(rot)):
                raise ShapeError(f"rotation: expected a finite {n}x{n} matrix, got shape {rot.shape}")
            if np.max(np.abs(rot.T @ rot - np.eye(n))) > 1e-6:
                raise ShapeError("rotation: matrix is not orthonormal")
        for name, value in (("center", center), ("semi_axes", axes), ("exponent", m), ("rotation", rot)):
            if isinstance(value, np.ndarray):
                value.setflags(write=False)
            object.__setattr__(self, name, value)

    # -- construction -------------------------------------------------------------------------
    @classmethod
    def trusted(
        cls,
        center: NDArray[np.float64],
        semi_axes: NDArray[np.float64],
        exponent: float,
        rotation: NDArray[np.float64],
    ) -> Superellipsoid:
        """Construct without validation, for hot paths (fitting) whose arrays are valid by
        construction: finite, positive semi-axes, m >= 1, orthonormal rotation. The arrays are
        taken as they are (not copied)."""
        self = object.__new__(cls)
        for name, value in (
            ("center", center),
            ("semi_axes", semi_axes),
            ("exponent", float(exponent)),
            ("rotation", rotation),
        ):
            object.__setattr__(self, name, value)
        return self

    @classmethod
    def from_quaternion(
        cls,
        center: ArrayLike,
        semi_axes: ArrayLike,
        exponent: float = 1.0,
        quaternion: ArrayLike | None = None,
    ) -> Superellipsoid:
        """3-D superellipsoid with rotation given as a quaternion ``[w, x, y, z]``."""
        rot = None
        if quaternion is not None:
            q = vector("rotation", quaternion, ShapeError, 4, minimum=-QUATERNION_MAX, maximum=QUATERNION_MAX)
            if np.linalg.norm(q) < QUATERNION_NORM_MIN:
                fail(ShapeError, "rotation", f"quaternion norm below {QUATERNION_NORM_MIN:g}: {q.tolist()}")
            rot = quaternion_to_matrix(q)
        return cls(np.asarray(center, float), np.asarray(semi_axes, float), exponent, rot)  # type: ignore[arg-type]

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Superellipsoid:
        """From the scene/wire keys ``center``, ``semi_axes``, ``m`` (default 1), ``rotation``
        (optional: ``[w, x, y, z]`` in 3-D, or an n x n matrix as nested lists)."""
        for key in ("center", "semi_axes"):
            if key not in data:
                raise ShapeError(f"missing key '{key}'")
        rotation = data.get("rotation")
        center = vector("center", data["center"], ShapeError, minimum=-COORD_MAX, maximum=COORD_MAX)
        if rotation is not None and center.size == 3 and np.ndim(rotation) == 1:
            return cls.from_quaternion(center, data["semi_axes"], data.get("m", 1.0), rotation)
        axes = vector("semi_axes", data["semi_axes"], ShapeError)
        return cls(center, axes, data.get("m", 1.0), rotation)  # type: ignore[arg-type]  # None: identity

    def to_dict(self) -> dict[str, Any]:
        """The scene/wire keys; ``rotation`` is a quaternion in 3-D, omitted when axis-aligned."""
        out: dict[str, Any] = {
            "center": self.center.tolist(),
            "semi_axes": self.semi_axes.tolist(),
            "m": self.exponent,
        }
        if not self.is_axis_aligned:
            out["rotation"] = (
                matrix_to_quaternion(self.rotation).tolist() if self.dim == 3 else self.rotation.tolist()
            )
        return out

    # -- properties ---------------------------------------------------------------------------
    @property
    def dim(self) -> int:
        return int(self.center.size)

    @property
    def is_axis_aligned(self) -> bool:
        return bool(np.allclose(self.rotation, np.eye(self.dim), atol=1e-12))

    @property
    def quaternion(self) -> NDArray[np.float64]:
        """Rotation as ``[w, x, y, z]`` (3-D only)."""
        if self.dim != 3:
            raise ShapeError("quaternion: only defined in 3-D")
        return matrix_to_quaternion(self.rotation)

    def volume(self) -> float:
        """Enclosed volume (3-D) or area (2-D), from the Gamma-function formula
        ``prod(2 a_j) * Gamma(1 + 1/(2m))^n / Gamma(1 + n/(2m))``."""
        e = 1.0 / (2.0 * self.exponent)
        n = self.dim
        return float(np.prod(2.0 * self.semi_axes) * math.gamma(1 + e) ** n / math.gamma(1 + n * e))

    def scaled(self, factor: float) -> Superellipsoid:
        """The same shape with semi-axes multiplied by ``factor`` (> 0) about its centre. Only the
        factor and the new axes are checked: the rest of a valid shape stays valid (cheap enough
        for the perception's growth of its parts)."""
        f = float(factor)
        axes = self.semi_axes * f
        if not (math.isfinite(f) and f > 0.0 and np.all(np.isfinite(axes)) and np.all(axes > 0.0)):
            raise ShapeError(f"scaled: factor must be finite and > 0 (and keep the axes so), got {factor!r}")
        axes.setflags(write=False)
        return Superellipsoid.trusted(self.center, axes, self.exponent, self.rotation)

    def with_center(self, center: ArrayLike) -> Superellipsoid:
        return Superellipsoid(np.asarray(center, float), self.semi_axes, self.exponent, self.rotation)

    # -- implicit function --------------------------------------------------------------------
    def local(self, points: ArrayLike) -> NDArray[np.float64]:
        """Points (..., n) expressed in the obstacle frame, scaled by the semi-axes."""
        p = np.asarray(points, dtype=float)
        return ((p - self.center) @ self.rotation) / self.semi_axes

    def value(self, points: ArrayLike) -> NDArray[np.float64]:
        """Implicit value ``h`` of points (..., n): 1 on the surface, < 1 inside."""
        return np.sum(np.abs(self.local(points)) ** (2.0 * self.exponent), axis=-1)

    def level(self, points: ArrayLike) -> NDArray[np.float64]:
        """``h^(1/(2m))``: 1 on the surface, < 1 inside, homogeneous of degree 1 in the offset.

        Computed as a scaled p-norm so that points far away do not overflow ``|r|^(2m)``."""
        s = np.abs(self.local(points))
        # column by column: numpy reductions over a short last axis are several times slower
        cols = [s[..., j] for j in range(s.shape[-1])]
        big = cols[0]
        for c in cols[1:]:
            big = np.maximum(big, c)
        safe = np.where(big > 0, big, 1.0)
        e = 2.0 * self.exponent
        total = (cols[0] / safe) ** e
        for c in cols[1:]:
            total = total + (c / safe) ** e
        return big * total ** (1.0 / e)

    def normal(self, points: ArrayLike) -> NDArray[np.float64]:
        """``n(p) = (1/(2m)) grad h`` in the world frame (not unit length); ``(p - c)^T n = h``."""
        s = self.local(points)
        e = 2.0 * self.exponent - 1.0
        return (np.sign(s) * np.abs(s) ** e / self.semi_axes) @ self.rotation.T

    def contains(self, points: ArrayLike, margin: float = 0.0) -> NDArray[np.bool_]:
        """True where points are inside or on the surface grown by ``margin`` (in level units)."""
        return self.level(points) <= 1.0 + margin

    # -- display ------------------------------------------------------------------------------
    def surface_points(self, directions: ArrayLike) -> NDArray[np.float64]:
        """World points on the surface along unit directions (k, n) of the obstacle frame."""
        u = np.asarray(directions, dtype=float)
        s = np.sum(np.abs(u / self.semi_axes) ** (2 * self.exponent), axis=-1) ** (-1.0 / (2 * self.exponent))
        return (u * s[:, None]) @ self.rotation.T + self.center

    def surface_mesh(self, resolution: int = 24) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
        """Triangle mesh of the surface (3-D): vertices (k, 3) in the world frame and faces (f, 3).

        Uses the signed-power parametrisation so vertices crowd at the edges of boxy shapes."""
        if self.dim != 3:
            raise ShapeError("surface_mesh: only defined in 3-D")
        nu, nv = resolution, 2 * resolution
        eta = np.linspace(-np.pi / 2, np.pi / 2, nu + 1)
        omega = np.linspace(-np.pi, np.pi, nv, endpoint=False)
        E, W = np.meshgrid(eta, omega, indexing="ij")
        e = 1.0 / self.exponent

        def spow(x: NDArray[np.float64]) -> NDArray[np.float64]:
            return np.sign(x) * np.abs(x) ** e

        a, b, c = self.semi_axes
        local = np.stack(
            [
                a * spow(np.cos(E)) * spow(np.cos(W)),
                b * spow(np.cos(E)) * spow(np.sin(W)),
                c * spow(np.sin(E)),
            ],
            -1,
        )
        vertices = local.reshape(-1, 3) @ self.rotation.T + self.center
        faces = []
        for i in range(nu):
            for j in range(nv):
                a0, a1 = i * nv + j, i * nv + (j + 1) % nv
                b0, b1 = a0 + nv, a1 + nv
                faces += [(a0, a1, b1), (a0, b1, b0)]
        return vertices, np.asarray(faces, dtype=np.int64)

    def __repr__(self) -> str:
        return (
            f"Superellipsoid(center={np.round(self.center, 4).tolist()}, semi_axes={np.round(self.semi_axes, 4).tolist()}, "
            f"exponent={self.exponent:g}{'' if self.is_axis_aligned else ', rotated'})"
        )


def levels(shapes: Sequence[Superellipsoid], points: ArrayLike) -> NDArray[np.float64]:
    """Levels (K, P) of P points (P, n) for K shapes of one dimension, in one vectorised pass."""
    p = np.asarray(points, dtype=float)
    if not shapes:
        return np.empty((0, len(p)))
    centers = np.stack([s.center for s in shapes])
    axes = np.stack([s.semi_axes for s in shapes])
    rotations = np.stack([s.rotation for s in shapes])
    e = np.array([2.0 * s.exponent for s in shapes])[:, None, None]
    local = np.abs(
        np.einsum("kpi,kij->kpj", p[None, :, :] - centers[:, None, :], rotations) / axes[:, None, :]
    )
    big = np.max(local, axis=-1, keepdims=True)
    safe = np.where(big > 0, big, 1.0)
    return big[..., 0] * np.sum((local / safe) ** e, axis=-1) ** (1.0 / e[..., 0])
