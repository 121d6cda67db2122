"""MDS baseline: the modulated dynamical system of Khansari-Zadeh & Billard (Auton. Robots 32, 2012).

The nominal velocity comes from the paper's second-order system with ``u_h = 0``
(docs/method.md section 1) and is multiplied by a modulation matrix built per obstacle:

    Gamma(p) = h(p) of the obstacle with its semi-axes scaled by the safety factor  (1 on that surface)
    M_k = E D E^-1,  E = [n, t_1, ..., t_{n-1}] (normal and tangents of Gamma at p),
    D = diag(1 - w_k / |Gamma_k|^(1/rho), 1 + w_k / |Gamma_k|^(1/rho), ...)
    M = M_1 M_2 ... M_K,   p' = M v

with the weights ``w_k = prod_{i != k} (Gamma_i - 1) / ((Gamma_k - 1) + (Gamma_i - 1))`` of that
paper, reactivity ``rho`` (paper: 2) and safety factor 1.1 (docs/method.md section 6). Because all the
tangent eigenvalues are equal and the tangents are orthogonal to ``n``, ``E D E^-1`` equals
``lambda_e I + (lambda_n - lambda_e) n n^T`` (unit ``n``) whatever tangent basis is picked; that
closed form is used here (and is also free of the paper basis' singularity where ``n_1 = 0``).
The "tail effect" removal of that paper is on by default: an obstacle the motion moves away from
(``n^T v >= 0``) gets ``lambda_n = 1``.

Safety, honestly: in continuous time ``lambda_n = 0`` on the safety surface (Gamma = 1), so the
normal velocity vanishes there and the surface, 10 % outside the real one, is not crossed. The
discrete step can overshoot it by at most ``dt |v|``, far less than the margin at the speeds used,
so the real obstacle is not entered in practice; but nothing in the method enforces it when two
safety regions overlap (the weights assume disjoint obstacles) - the suite's collision check
measures it. Positions in metres (task space, robot base frame) or radians (joint space).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from functools import reduce

import numpy as np
from numba import njit
from numpy.typing import ArrayLike, NDArray

from motion.avoidance import Obstacle, ObstacleArrays, geometry
from motion.baselines.base import BaselineGenerator
from motion.generator import GeneratorOptions
from motion.kernels import PAR_M, evaluate


# -- the method: pure functions, vectorised over obstacles ----------------------------------------
def safety_gamma(
    h: ArrayLike, normal: ArrayLike, exponent: ArrayLike, safety_factor: float = 1.1
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Gamma (K,) of every obstacle grown by ``safety_factor`` and its unit normals (K, n), from the
    real obstacles' implicit values h (K,), normals (K, n) (any length) and exponents m (K,).

    Scaling the semi-axes by s divides h by s^(2m) and leaves the normal's direction unchanged."""
    normal = np.asarray(normal, dtype=float)
    gamma = np.asarray(h, dtype=float) * safety_factor ** (-2.0 * np.asarray(exponent, dtype=float))
    return gamma, normal / np.linalg.norm(normal, axis=1, keepdims=True)


def mds_weights(gamma: ArrayLike) -> NDArray[np.float64]:
    """Weights (K,) of several obstacles: ``w_k = prod_{i!=k} (G_i - 1) / ((G_k - 1) + (G_i - 1))``.

    ``w_k = 1`` on obstacle k's safety surface (and 0 for the others), so near one obstacle only its
    modulation acts. The formula assumes disjoint safety regions; where p is on or inside several
    (intersecting obstacles, or a discrete step past a surface) it is 0/0, and each of them gets
    ``w = 1``, the others 0: the limit of the formula as one Gamma_k -> 1, applied to each."""
    g = np.asarray(gamma, dtype=float) - 1.0
    if g.size <= 1:
        return np.ones(g.size)
    on = g <= 0.0
    if on.any():
        return on.astype(float)
    ratio = g[None, :] / (g[:, None] + g[None, :])
    np.fill_diagonal(ratio, 1.0)
    return ratio.prod(axis=1)


def eigenvalues(
    gamma: ArrayLike, weights: ArrayLike, reactivity: float = 2.0
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Normal and tangent eigenvalues (K,), (K,): ``1 -+ w / |Gamma|^(1/rho)``."""
    r = np.asarray(weights, dtype=float) / np.abs(np.asarray(gamma, dtype=float)) ** (1.0 / reactivity)
    return 1.0 - r, 1.0 + r


def modulation_matrix(
    gamma: ArrayLike,
    normals: ArrayLike,
    reactivity: float = 2.0,
    velocity: ArrayLike | None = None,
) -> NDArray[np.float64]:
    """The combined modulation M = M_1 ... M_K (n, n) from Gamma (K,) and unit normals (K, n).

    With ``velocity`` (the nominal one) the tail effect is removed: obstacles with
    ``n_k^T velocity >= 0`` get a normal eigenvalue of 1."""
    gamma = np.asarray(gamma, dtype=float)
    normals = np.asarray(normals, dtype=float)
    n = normals.shape[1]
    if gamma.size == 0:
        return np.eye(n)
    lam_n, lam_e = eigenvalues(gamma, mds_weights(gamma), reactivity)
    if velocity is not None:
        lam_n = np.where(normals @ np.asarray(velocity, dtype=float) >= 0.0, 1.0, lam_n)
    mats = (
        lam_e[:, None, None] * np.eye(n)
        + (lam_n - lam_e)[:, None, None] * normals[:, :, None] * normals[:, None, :]
    )
    return reduce(np.matmul, mats)


def modulated_velocity(
    obstacles: Sequence[Obstacle],
    p: ArrayLike,
    v: ArrayLike,
    safety_factor: float = 1.1,
    reactivity: float = 2.0,
    remove_tail: bool = True,
) -> NDArray[np.float64]:
    """Reference form: the MDS velocity p' = M(p) v (n,) at p for the nominal velocity v."""
    p = np.asarray(p, dtype=float)
    v = np.asarray(v, dtype=float)
    obs = ObstacleArrays.stack(obstacles, p.size)
    geo = geometry(obs, p)
    gamma, normals = safety_gamma(geo.h, geo.normal, obs.exponent, safety_factor)
    return modulation_matrix(gamma, normals, reactivity, v if remove_tail else None) @ v


# -- the generator ----------------------------------------------------------------------------
@dataclass(frozen=True)
class MdsOptions(GeneratorOptions):
    """Generator options plus the MDS parameters (paper: safety factor 1.1, reactivity 2).

    The PPC-specific fields (deactivation, escape, ...) do not apply; escape is always off."""

    safety_factor: float = 1.1
    reactivity: float = 2.0
    remove_tail: bool = True
    escape: bool = False

    def __post_init__(self) -> None:
        super().__post_init__()
        if not (math.isfinite(self.safety_factor) and self.safety_factor >= 1.0):
            raise ValueError(f"safety_factor: must be a finite number >= 1, got {self.safety_factor!r}")
        if not (math.isfinite(self.reactivity) and self.reactivity > 0.0):
            raise ValueError(f"reactivity: must be a finite number > 0, got {self.reactivity!r}")


class MdsGenerator(BaselineGenerator):
    """MDS with the Generator's public API: ``velocity = M(p) v_n`` (see :mod:`motion.baselines`).

    Stepping runs compiled (``_advance_mds``, the same equations as the functions above, held to
    them by the tests) so that the comparison of step times is between like and like."""

    method = "mds"
    options_class = MdsOptions

    def _advance(self, n: int, out_p: NDArray[np.float64], out_v: NDArray[np.float64]) -> None:
        opt: MdsOptions = self.options  # type: ignore[assignment]
        a = self._arr
        _advance_mds(
            self._p,
            self._vn,
            self._v,
            self._target,
            self.dynamics.alpha,
            self.dynamics.beta,
            a.center,
            a.semi_axes,
            a.rotation,
            self._par,
            self.dt,
            n,
            opt.safety_factor,
            opt.reactivity,
            opt.remove_tail,
            out_p,
            out_v,
            self._min_level,
        )


@njit(cache=True)  # long: a numba kernel, one compiled loop per call
def _advance_mds(
    p,
    vn,
    v,
    target,
    alpha,
    beta,
    C,
    A,
    R,
    par,
    dt,
    n_steps,
    safety_factor,
    reactivity,
    remove_tail,
    out_p,
    out_v,
    min_level,
):
    """n_steps semi-implicit Euler cycles of MDS in place (p, vn, v); min_level (K,) is lowered to
    the levels of the positions visited (the start of each cycle and the end of the last).
    Geometry (h, d, f and the normal) comes from the generator's kernel; ``par[:, PAR_M]`` holds m."""
    n = p.shape[0]
    K = C.shape[0]
    geo = np.empty((K, 3))
    offset = np.empty((K, n))
    normal = np.empty((K, n))
    gamma = np.empty(K)
    g = np.empty(K)
    w = np.empty(K)
    x = np.empty(n)
    for step in range(n_steps + 1):
        evaluate(p, C, A, R, par, geo, offset, normal)
        for i in range(K):
            if 1.0 / geo[i, 2] < min_level[i]:
                min_level[i] = 1.0 / geo[i, 2]
        if step == n_steps:
            break
        for j in range(n):
            vn[j] += dt * (-alpha * vn[j] - beta * (p[j] - target[j]))
        touching = False
        for i in range(K):
            gamma[i] = geo[i, 0] * safety_factor ** (-2.0 * par[i, PAR_M])
            g[i] = gamma[i] - 1.0
            touching = touching or g[i] <= 0.0
            norm = 0.0
            for j in range(n):
                norm += normal[i, j] * normal[i, j]
            norm = math.sqrt(norm)
            for j in range(n):
                normal[i, j] /= norm
        for k in range(K):
            if touching:
                w[k] = 1.0 if g[k] <= 0.0 else 0.0
            else:
                w[k] = 1.0
                for i in range(K):
                    if i != k:
                        w[k] *= g[i] / (g[k] + g[i])
        for j in range(n):
            x[j] = vn[j]
        # M = M_1 M_2 ... M_K: applied to the velocity from the right, M_K first
        for k in range(K - 1, -1, -1):
            r = w[k] / abs(gamma[k]) ** (1.0 / reactivity)
            lam_n = 1.0 - r
            lam_e = 1.0 + r
            c = 0.0
            c0 = 0.0
            for j in range(n):
                c += normal[k, j] * x[j]
                c0 += normal[k, j] * vn[j]
            if remove_tail and c0 >= 0.0:
                lam_n = 1.0
            for j in range(n):
                x[j] = lam_e * x[j] + (lam_n - lam_e) * c * normal[k, j]
        for j in range(n):
            v[j] = x[j]
            p[j] += dt * x[j]
            out_p[step, j] = p[j]
            out_v[step, j] = x[j]
    return n_steps
