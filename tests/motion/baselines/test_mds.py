"""MDS baseline: the modulation's hand-checked properties, the compiled step against the numpy
statement, and the paper's two scenes (A reached, B trapped) without entering an obstacle."""

from __future__ import annotations

import numpy as np
import pytest

from motion.avoidance import Obstacle, ObstacleArrays, geometry
from motion.baselines.mds import (
    MdsGenerator,
    MdsOptions,
    eigenvalues,
    mds_weights,
    modulated_velocity,
    modulation_matrix,
    safety_gamma,
)
from motion.generator import GeneratorOptions
from motion.superellipsoid import Superellipsoid

P0 = np.array([-0.494, 0.285, 0.021])
SCENE_A = [
    Obstacle("1", Superellipsoid([-0.47, 0, 0.185], [0.06, 0.075, 0.135]), 0.01),
    Obstacle("2", Superellipsoid([-0.5, 0, 0.045], [0.32, 0.15, 0.15]), 0.02),
]
TARGET_A = np.array([-0.495, -0.3, 0.18])
SCENE_B = [
    Obstacle(str(i), Superellipsoid(c, [0.1, 0.1, 0.1]), 0.02)
    for i, c in enumerate(
        [[-0.137, 0.148, 0.011], [-0.137, 0.268, 0.011], [-0.137, 0.268, 0.131], [-0.137, 0.148, 0.131]]
    )
]
TARGET_B = np.array([0.220, 0.132, 0.121])

SPHERE = [Obstacle("s", Superellipsoid([0.0, 0.0, 0.0], [0.1, 0.1, 0.1]))]


@pytest.mark.parametrize("remove_tail", [True, False])
def test_single_sphere_velocity_is_tangent_on_the_safety_surface(remove_tail: bool) -> None:
    rng = np.random.default_rng(1)
    for _ in range(20):
        u = rng.normal(size=3)
        u /= np.linalg.norm(u)
        p = 0.1 * 1.1 * u  # on the surface grown by the safety factor: Gamma = 1
        v = rng.normal(size=3) - 2.0 * u  # mostly towards the sphere
        if v @ u >= 0:
            continue
        x = modulated_velocity(SPHERE, p, v, remove_tail=remove_tail)
        assert abs(x @ u) < 1e-12 * np.linalg.norm(v)
        # the tangent part is amplified by lambda_e = 1 + 1/1 = 2
        np.testing.assert_allclose(x, 2.0 * (v - (v @ u) * u), atol=1e-12)


def test_single_sphere_far_away_velocity_is_unchanged() -> None:
    v = np.array([0.3, -0.2, 0.1])
    for d in (1.0, 10.0, 100.0):
        p = np.array([d, 0.05, -0.02])
        x = modulated_velocity(SPHERE, p, v, remove_tail=False)
        # |lambda - 1| = 1/Gamma^(1/2) = 1.1 r / |p| for a sphere and reactivity 2
        bound = 1.1 * 0.1 / np.linalg.norm(p)
        assert np.linalg.norm(x - v) <= 1.0001 * bound * np.linalg.norm(v)
    assert np.linalg.norm(modulated_velocity(SPHERE, [1e4, 0, 0], v, remove_tail=False) - v) < 2e-5


def test_tail_effect_removed_when_moving_away() -> None:
    p = np.array([0.12, 0.0, 0.0])
    v = np.array([0.2, 0.1, 0.0])  # away from the sphere: normal part kept, tangent part amplified
    x = modulated_velocity(SPHERE, p, v, remove_tail=True)
    gamma = (0.12 / 0.11) ** 2
    assert x[0] == pytest.approx(0.2)
    assert x[1] == pytest.approx(0.1 * (1 + gamma**-0.5))


def test_closed_form_equals_e_d_e_inverse_with_the_papers_tangents() -> None:
    """M = E D E^-1 with the tangent basis of Khansari-Zadeh & Billard (e_i = [-n_{i+1}, .., n_1, ..])."""
    rng = np.random.default_rng(2)
    shape = Superellipsoid.from_quaternion([0.1, -0.2, 0.3], [0.2, 0.1, 0.15], 2.0, rng.normal(size=4))
    obs = ObstacleArrays.stack([Obstacle("r", shape)], 3)
    p = np.array([0.4, 0.1, 0.2])
    geo = geometry(obs, p)
    gamma, normals = safety_gamma(geo.h, geo.normal, obs.exponent, 1.1)
    n = geo.normal[0]
    E = np.column_stack([n, [-n[1], n[0], 0.0], [-n[2], 0.0, n[0]]])
    lam_n, lam_e = eigenvalues(gamma, [1.0], 2.0)
    D = np.diag([lam_n[0], lam_e[0], lam_e[0]])
    np.testing.assert_allclose(modulation_matrix(gamma, normals, 2.0), E @ D @ np.linalg.inv(E), atol=1e-12)
    # Gamma is h of the shape grown by 1.1
    assert gamma[0] == pytest.approx(shape.scaled(1.1).value(p))


def test_weights() -> None:
    np.testing.assert_allclose(mds_weights([1.0, 3.0, 2.0]), [1.0, 0.0, 0.0])
    np.testing.assert_allclose(mds_weights([5.0]), [1.0])
    w = mds_weights([2.0, 3.0])  # (G2-1)/((G1-1)+(G2-1)) = 2/3
    np.testing.assert_allclose(w, [2 / 3, 1 / 3])
    np.testing.assert_allclose(mds_weights([0.9, 0.95, 4.0]), [1.0, 1.0, 0.0])  # inside two margins


def test_compiled_step_matches_the_numpy_statement() -> None:
    rng = np.random.default_rng(3)
    obstacles = [
        Obstacle(
            f"o{i}",
            Superellipsoid.from_quaternion(
                rng.uniform(-0.3, 0.3, 3), rng.uniform(0.04, 0.12, 3), m, rng.normal(size=4)
            ),
        )
        for i, m in enumerate([1.0, 2.0, 3.5])
    ]
    start, target = np.array([-0.6, 0.05, 0.0]), np.array([0.6, -0.05, 0.1])
    gen = MdsGenerator(start, target, obstacles, dt=0.001)
    gen.run(300)
    p, vn = gen.position, gen.nominal_velocity
    gen.step()
    vn_ref = vn + 0.001 * (-8.5 * vn - 1.0 * (p - target))
    x_ref = modulated_velocity(obstacles, p, vn_ref)
    np.testing.assert_allclose(gen.nominal_velocity, vn_ref, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(gen.velocity, x_ref, rtol=1e-10, atol=1e-14)
    np.testing.assert_allclose(gen.position, p + 0.001 * x_ref, rtol=1e-12, atol=1e-15)


def test_paper_scene_a_reached_without_entering_an_obstacle() -> None:
    gen = MdsGenerator(P0, TARGET_A, SCENE_A, options=GeneratorOptions(reach_tolerance=0.001))
    gen.run(80_000, record=False)
    assert gen.status == "reached"
    assert min(gen.min_levels().values()) > 1.0


def test_paper_scene_b_trapped_outside_the_cluster() -> None:
    """The paper's Fig. 8: MDS stops in the cluster's concave middle, outside every sphere."""
    gen = MdsGenerator(P0, TARGET_B, SCENE_B)
    positions, _ = gen.run(60_000)
    assert gen.distance_to_target() > 0.3
    assert np.linalg.norm(positions[-1] - positions[-5000]) < 1e-3  # at rest
    assert min(gen.min_levels().values()) > 1.0
    assert gen.escapes == 0


def test_options_from_generator_options_keep_shared_fields_and_turn_escape_off() -> None:
    gen = MdsGenerator(P0, TARGET_A, SCENE_A, options=GeneratorOptions(reach_tolerance=0.02, escape=True))
    assert isinstance(gen.options, MdsOptions)
    assert gen.options.reach_tolerance == 0.02 and gen.options.escape is False
    assert gen.options.safety_factor == 1.1 and gen.options.reactivity == 2.0
    with pytest.raises(ValueError, match="safety_factor"):
        MdsOptions(safety_factor=0.9)


def test_events_and_state() -> None:
    gen = MdsGenerator(P0, TARGET_A, SCENE_A[:1])
    gen.run(500)
    gen.add_obstacle(SCENE_A[1])
    assert [e["event"] for e in gen.events] == ["appear"]
    gen.run(500)
    gen.set_target([-0.295, -0.3, 0.18])
    gen.set_state(gen.position, np.zeros(3))
    np.testing.assert_array_equal(gen.nominal_velocity, np.zeros(3))
    gen.run(20_000, record=False)
    assert gen.levels().shape == (2,) and np.all(gen.levels() > 1.0)
    gen.remove_obstacle("1")
    assert gen.levels().shape == (1,)
