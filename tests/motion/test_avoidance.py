"""The PPC signal against docs/method.md section 8, and the compiled kernel against the numpy form."""

import numpy as np
import pytest

from motion import kernels
from motion.avoidance import Obstacle, ObstacleArrays, activate, geometry, point_levels, ppc_signal, ppc_terms
from motion.superellipsoid import Superellipsoid

P0 = np.array([-0.494, 0.285, 0.021])
PT_A = np.array([-0.495, -0.3, 0.18])
PT_B = np.array([0.220, 0.132, 0.121])
A1 = Obstacle("1", Superellipsoid(np.array([-0.47, 0, 0.185]), np.array([0.06, 0.075, 0.135])), gain=0.01)
A2 = Obstacle("2", Superellipsoid(np.array([-0.5, 0, 0.045]), np.array([0.32, 0.15, 0.15])), gain=0.02)
B = [
    Obstacle(str(i), Superellipsoid(np.asarray(c, float), np.full(3, 0.1)), gain=0.02)
    for i, c in enumerate(
        [[-0.137, 0.148, 0.011], [-0.137, 0.268, 0.011], [-0.137, 0.268, 0.131], [-0.137, 0.148, 0.131]]
    )
]
DP = np.array([0.05, -0.1, 0.08])


@pytest.mark.parametrize(
    "obstacle, rho, gt, eps, u",
    [
        (A1, 0.347464, 0.226219, 0.021244, [0.003519, -0.036004, 0.016630]),
        (A2, 0.279000, 0.179000, -0.042954, [0.002246, 0.180611, -0.015209]),
    ],
)
def test_scene_a_reference_values(obstacle, rho, gt, eps, u):
    arr = ObstacleArrays.stack([obstacle], 3)
    barrier = activate(arr, P0, PT_A)
    assert barrier.rho[0] == pytest.approx(rho, abs=1e-6)
    assert barrier.gap_target[0] == pytest.approx(gt, abs=1e-6)
    assert barrier.rho[0] - barrier.gap_target[0] == pytest.approx(rho - gt, abs=1e-6)
    assert geometry(arr, P0).gap[0] - barrier.gap_target[0] == pytest.approx(eps, abs=1e-6)
    assert np.allclose(ppc_terms(arr, barrier, P0)[0], u, atol=1e-6)


def test_scene_a_sum_away_from_start():
    assert np.allclose(ppc_signal([A1, A2], P0 + DP, PT_A, P0), [0.153775, 1.232457, 0.284823], atol=1e-6)


def test_scene_b_reference_values():
    assert np.allclose(ppc_signal(B, P0, PT_B, P0), [0.012377, -0.049310, 0.029757], atol=1e-6)
    assert np.allclose(ppc_signal(B, P0 + DP, PT_B, P0), [-0.519491, -0.054362, 0.054854], atol=1e-6)


def test_table_slab_reference_values():
    slab = Obstacle("table", Superellipsoid([0, 0, 0], [3, 3, 0.1], 2.0), gain=0.01)
    p0, pt = np.array([-0.483, 0.483, 0.23]), np.array([0.216, 0.383, 0.24])
    assert activate(ObstacleArrays.stack([slab], 3), p0, pt).rho[0] == pytest.approx(0.507383, abs=1e-6)
    assert np.allclose(ppc_signal([slab], p0, pt, p0), [0.051824, -0.051824, -0.211071], atol=1e-6)


def test_direction_is_the_gradient_of_the_error():
    """eps' = lambda^T p': lambda equals the gradient of d - dl, by finite differences."""
    from motion.avoidance import direction

    rng = np.random.default_rng(0)
    shape = Superellipsoid.from_quaternion([0.1, 0.2, 0.3], [0.2, 0.1, 0.3], 2.0, rng.normal(size=4))
    arr = ObstacleArrays.stack([Obstacle("x", shape)], 3)
    p = np.array([0.6, -0.2, 0.5])
    lam = direction(geometry(arr, p))[0]
    e = 1e-6
    grad = [(geometry(arr, p + e * u).gap[0] - geometry(arr, p - e * u).gap[0]) / (2 * e) for u in np.eye(3)]
    assert np.allclose(lam, grad, atol=1e-7)


@pytest.mark.parametrize("dim", [2, 3, 5])
def test_kernel_matches_numpy_in_any_dimension(dim):
    rng = np.random.default_rng(dim)
    obstacles = []
    for i in range(6):
        q, _ = np.linalg.qr(rng.normal(size=(dim, dim)))
        obstacles.append(
            Obstacle(
                str(i),
                Superellipsoid(
                    rng.normal(size=dim) * 2, rng.uniform(0.2, 0.5, dim), float(rng.choice([1, 2, 3])), q
                ),
                gain=rng.uniform(0.01, 0.1),
            )
        )
    arr = ObstacleArrays.stack(obstacles, dim)
    p0 = rng.normal(size=dim) * 4 + 6
    target = rng.normal(size=dim) * 4 - 6
    barrier = activate(arr, p0, target)
    p = p0 + 0.01 * rng.normal(size=dim)
    expected = ppc_terms(arr, barrier, p).sum(axis=0)
    k = len(obstacles)
    par = np.zeros((k, 8))
    par[:, kernels.PAR_M], par[:, kernels.PAR_GAIN] = arr.exponent, arr.gain
    par[:, kernels.PAR_GT], par[:, kernels.PAR_RHO] = barrier.gap_target, barrier.rho
    par[:, kernels.PAR_W], par[:, kernels.PAR_ACTIVE] = 1.0, 1.0
    u = np.zeros(dim)
    assert kernels.signal_at(p, arr.center, arr.semi_axes, arr.rotation, par, u)
    assert np.allclose(u, expected, rtol=1e-9, atol=1e-12)


def test_point_levels_match_the_geometry() -> None:
    """The compiled levels of a point (what the motion node measures and decides containment by)
    against the numpy geometry, rotated shapes and exponents from 1 to 20."""
    rng = np.random.default_rng(3)
    obs = [
        Obstacle(str(i), Superellipsoid.from_quaternion(rng.uniform(-1, 1, 3), rng.uniform(0.05, 0.3, 3),
                                                        float(rng.choice([1.0, 2.0, 3.5, 8.0, 20.0])), rng.normal(size=4)))
        for i in range(64)
    ]  # fmt: skip
    arrays = ObstacleArrays.stack(obs, 3)
    for p in rng.uniform(-1.5, 1.5, (200, 3)):
        np.testing.assert_allclose(point_levels(arrays, p), 1.0 / geometry(arrays, p).f, rtol=1e-12)
