"""HQP baseline: the cascade's constraints hold to solver tolerance, its solution is the exact
projection (checked against active-set enumeration), priority 1 beats priority 2, and the
paper's scene B traps it without entering a sphere."""

from __future__ import annotations

from itertools import combinations

import numpy as np
import pytest

from motion.avoidance import Obstacle, ObstacleArrays
from motion.baselines.hqp import HierarchicalQP, HqpGenerator, HqpOptions, obstacle_constraints
from motion.generator import Dynamics, GeneratorOptions
from motion.superellipsoid import Superellipsoid

TOL = 1e-9
P0 = np.array([-0.494, 0.285, 0.021])
SCENE_B = [
    Obstacle(str(i), Superellipsoid(c, [0.1, 0.1, 0.1]), 0.02)
    for i, c in enumerate(
        [[-0.137, 0.148, 0.011], [-0.137, 0.268, 0.011], [-0.137, 0.268, 0.131], [-0.137, 0.148, 0.131]]
    )
]
TARGET_B = np.array([0.220, 0.132, 0.121])


def projection(A: np.ndarray, b: np.ndarray, v: np.ndarray) -> np.ndarray:
    """argmin |x - v|^2 s.t. A x >= b by enumerating active sets (small problems only)."""
    best = None
    for k in range(len(b) + 1):
        for S in combinations(range(len(b)), k):
            S = list(S)
            x = v.copy()
            if S:
                As = A[S]
                try:
                    x = v + As.T @ np.linalg.solve(As @ As.T, b[S] - As @ v)
                except np.linalg.LinAlgError:
                    continue
            if np.all(A @ x >= b - 1e-12) and (
                best is None or np.linalg.norm(x - v) < np.linalg.norm(best - v)
            ):
                best = x
    return best


def test_active_obstacle_constraint_satisfied_to_solver_tolerance() -> None:
    sphere = Obstacle("s", Superellipsoid([0.0, 0.0, 0.0], [0.1, 0.1, 0.1]))
    obs = ObstacleArrays.stack([sphere], 3)
    p = np.array([0.1005, 0.0, 0.0])  # 0.5 mm outside
    rows, bounds, level = obstacle_constraints(obs, p, 0.001)
    np.testing.assert_allclose(rows, [[1.0, 0.0, 0.0]])
    assert bounds[0] == pytest.approx(-0.5)  # -(0.5 mm) / 1 ms
    assert level[0] == pytest.approx(1.005)
    v_r = np.array([-2.0, 0.3, 0.1])  # would cross the surface within one cycle
    qp = HierarchicalQP(3, 1, tolerance=TOL)
    x = qp.solve(rows, bounds, v_r)
    assert rows[0] @ x >= bounds[0] - TOL  # satisfied ...
    assert abs(rows[0] @ x - bounds[0]) <= TOL  # ... and active
    np.testing.assert_allclose(x, [-0.5, 0.3, 0.1], atol=10 * TOL)  # the projection of v_r
    # one Euler step of dt = Tc ends on the surface, not inside
    assert Superellipsoid([0, 0, 0], [0.1] * 3).level(p + 0.001 * x) >= 1.0 - 1e-8


def test_inactive_constraints_leave_the_task_velocity() -> None:
    rows = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    x = HierarchicalQP(3, 2, tolerance=TOL).solve(rows, np.array([-5.0, -3.0]), np.array([0.2, -0.1, 0.4]))
    np.testing.assert_allclose(x, [0.2, -0.1, 0.4], atol=10 * TOL)


def test_several_active_rows_match_active_set_enumeration() -> None:
    rng = np.random.default_rng(4)
    qp = HierarchicalQP(3, 3, tolerance=TOL)  # reused: warm starts across calls
    for _ in range(30):
        A = rng.normal(size=(3, 3))
        A /= np.linalg.norm(A, axis=1, keepdims=True)
        b = -np.abs(rng.normal(size=3)) * 0.2
        v = rng.normal(size=3)
        x = qp.solve(A, b, v)
        assert np.all(A @ x >= b - TOL)
        np.testing.assert_allclose(x, projection(A, b, v), atol=1e-7)


def test_priority_one_is_not_traded_for_the_task() -> None:
    """Contradictory rows (a x >= 1 and -a x >= 1): level 1 spreads the least violation, w = (1, 1),
    and level 2 may not reduce one violation at the other's expense to follow v_r along a."""
    a = np.array([1.0, 0.0, 0.0])
    rows = np.array([a, -a])
    qp = HierarchicalQP(3, 2, tolerance=TOL)
    x = qp.solve(rows, np.array([1.0, 1.0]), np.array([3.0, 0.5, -0.2]))
    np.testing.assert_allclose(qp.slack, [1.0, 1.0], atol=1e-6)
    np.testing.assert_allclose(x, [0.0, 0.5, -0.2], atol=1e-6)


def test_joint_space_jacobian() -> None:
    """With a robot Jacobian (3 x 7) the task is met exactly while the rows are inactive and the
    rows hold when active."""
    rng = np.random.default_rng(5)
    J = rng.normal(size=(3, 7))
    radial = np.array([[0.0, 0.0, 1.0]])
    qp = HierarchicalQP(7, 1, damping=1e-9, tolerance=TOL)
    v_r = np.array([0.1, 0.2, -0.3])
    x = qp.solve(radial @ J, np.array([-10.0]), v_r, jacobian=J)
    np.testing.assert_allclose(J @ x, v_r, atol=1e-6)
    x = qp.solve(radial @ J, np.array([-0.1]), v_r, jacobian=J)
    assert (J @ x)[2] >= -0.1 - TOL
    np.testing.assert_allclose((J @ x)[:2], v_r[:2], atol=1e-6)


def test_paper_scene_b_trapped_and_spheres_not_entered() -> None:
    gen = HqpGenerator(P0, TARGET_B, SCENE_B)
    gen.run(12_000, record=False)
    assert gen.distance_to_target() > 0.3
    # touching is allowed by the rows (b = -(d - dl)/Tc); entering beyond solver tolerance is not
    assert min(gen.min_levels().values()) > 1.0 - 1e-9
    assert gen.qp_failures == 0


def test_reaches_around_a_single_sphere() -> None:
    sphere = Obstacle("s", Superellipsoid([0.0, 0.0, 0.0], [0.1, 0.1, 0.1]))
    gen = HqpGenerator(
        [-0.3, 0.05, 0.0],
        [0.3, 0.0, 0.0],
        [sphere],
        dynamics=Dynamics(10.5, 4.0),
        options=GeneratorOptions(reach_tolerance=0.005),
    )
    gen.run(15_000, record=False)
    assert gen.status == "reached"
    assert gen.min_levels()["s"] > 1.0 - 1e-9


def test_options() -> None:
    gen = HqpGenerator(P0, TARGET_B, SCENE_B, options=GeneratorOptions(escape=True, reach_tolerance=0.01))
    assert (
        isinstance(gen.options, HqpOptions)
        and gen.options.escape is False
        and gen.options.reach_tolerance == 0.01
    )
    with pytest.raises(ValueError, match="control_cycle"):
        HqpOptions(control_cycle=0.0)
