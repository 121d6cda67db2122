"""Whole-arm building blocks: compiled chain kinematics vs Pinocchio, clearance witnesses vs finite
differences, bounding-sphere bounds below the certified clearance."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from motion.robot.chain import capsule_points, joint_frames, point_jacobian, tool_kinematics, world_axes
from motion.robot.clearance import pack_shapes, pair_witness, sphere_bound
from motion.robot.model import load_robot
from motion.superellipsoid import Superellipsoid, quaternion_to_matrix


@pytest.fixture(scope="module", params=["lwr4plus", "panda", "ur5"])
def robot(request):
    return load_robot(request.param)


def _frames(robot, q):
    work = np.empty((robot.model.njoints, 4, 4))
    zaxes = np.zeros((robot.model.njoints, 3))
    joint_frames(robot.chain_parents, robot.chain_placements, robot.chain_axes, q, work)
    world_axes(work, robot.chain_axes, zaxes)
    return work, zaxes


def test_tool_kinematics_match_pinocchio(robot):
    rng = np.random.default_rng(0)
    frame = robot.model.frames[robot.tool_frame_id]
    for q in rng.uniform(robot.lower, robot.upper, size=(10, robot.nq)):
        work, zaxes = _frames(robot, q)
        pose, jac = np.empty((4, 4)), np.empty((6, robot.nq))
        tool_kinematics(
            work,
            zaxes,
            robot.ancestors,
            int(frame.parentJoint),
            np.array(frame.placement.homogeneous),
            pose,
            jac,
        )
        rot, p = robot.tool_pose(q)
        assert np.allclose(pose[:3, 3], p, atol=1e-12) and np.allclose(pose[:3, :3], rot, atol=1e-12)
        assert np.allclose(jac, robot.tool_jacobian(q), atol=1e-12)


def test_point_jacobian_matches_finite_differences(robot):
    rng = np.random.default_rng(1)
    q = rng.uniform(robot.lower, robot.upper)
    work, zaxes = _frames(robot, q)
    seg = robot.link_segments(q)
    h = 1e-6
    for c in range(len(robot.capsules)):
        jx = np.empty((3, robot.nq))
        point_jacobian(seg[c, 1], int(robot.capsules.joints[c]), robot.ancestors, work, zaxes, jx)
        for j in range(robot.nq):
            dq = np.zeros(robot.nq)
            dq[j] = h
            fd = (robot.link_segments(q + dq)[c, 1] - robot.link_segments(q - dq)[c, 1]) / (2 * h)
            assert np.allclose(jx[:, j], fd, atol=1e-7)


def _shapes(rng, k):
    out = []
    for _ in range(k):
        quat = rng.normal(size=4)
        out.append(
            Superellipsoid(rng.uniform(-0.5, 0.5, 3) + [0, 0, 0.4], rng.uniform(0.03, 0.12, 3),
                           exponent=float(rng.choice([1, 2, 3])), rotation=quaternion_to_matrix(quat))
        )  # fmt: skip
    return out


def _support(shape, u):
    """max over the shape of u.y (world frame): u.c + ||D R^T u||_q, q = 2m / (2m - 1)."""
    v = shape.semi_axes * (shape.rotation.T @ u)
    e = 2.0 * shape.exponent
    q = e / (e - 1.0)
    return float(u @ shape.center + np.sum(np.abs(v) ** q) ** (1.0 / q))


def _direction_bound(robot, q, c, shape, u):
    """h_u(q) = min over capsule c's axis of u.x - support(u) - radius: a lower bound of the
    clearance for any unit u (the function the witness linearises)."""
    seg = robot.link_segments(q)[c]
    return float(min(seg @ u)) - _support(shape, u) - robot.capsules.radii[c]


def test_witness_gives_the_clearance_gradient_and_sphere_bound_is_below(robot):
    """The witness direction u's bound h_u equals the certified clearance at q and
    changes by u^T J_x dq to first order (J_x: the witness point's
    Jacobian); the bounding-sphere bound never exceeds the clearance."""
    rng = np.random.default_rng(2)
    shapes = _shapes(rng, 6)
    packed = pack_shapes(shapes)
    reach = np.array([np.linalg.norm(s.semi_axes) for s in shapes])
    checked = 0
    for q in rng.uniform(robot.lower, robot.upper, size=(6, robot.nq)):
        seg = robot.link_segments(q)
        work, zaxes = _frames(robot, q)
        clear = robot.link_clearance(q, packed)
        for c in range(len(robot.capsules)):
            for k in range(len(shapes)):
                args = (
                    seg,
                    robot.capsules.radii,
                    packed.centers,
                    packed.rotations,
                    packed.semi_axes,
                    packed.exponents,
                )
                assert (
                    sphere_bound(seg, robot.capsules.radii, c, packed.centers[k], reach[k])
                    <= clear[c, k] + 1e-12
                )
                u = np.empty(3)
                g, t = pair_witness(*args, c, k, u)
                assert g == pytest.approx(clear[c, k], abs=1e-12)
                assert abs(np.linalg.norm(u) - 1) < 1e-9
                if not (0.0 < g < 0.3) or t == 0.5:
                    continue
                x = seg[c, 0] + t * (seg[c, 1] - seg[c, 0])
                jx = np.empty((3, robot.nq))
                point_jacobian(x, int(robot.capsules.joints[c]), robot.ancestors, work, zaxes, jx)
                assert _direction_bound(robot, q, c, shapes[k], u) == pytest.approx(g, abs=1e-9)
                dq = rng.normal(size=robot.nq) * 1e-4
                h2 = _direction_bound(robot, q + dq, c, shapes[k], u)
                assert abs(h2 - (g + u @ jx @ dq)) < 1e-6  # second-order small: |dq| ~ 3e-4 rad
                checked += 1
    assert checked > 10


def test_capsule_points_agree_with_link_segments(robot):
    q = np.zeros(robot.nq).clip(robot.lower, robot.upper)
    out = np.empty((len(robot.capsules), 2, 3))
    work = np.empty((robot.model.njoints, 4, 4))
    capsule_points(
        robot.chain_parents,
        robot.chain_placements,
        robot.chain_axes,
        q,
        robot.capsules.joints,
        robot.capsules.local,
        work,
        out,
    )
    assert np.array_equal(out, robot.link_segments(q))
    pin.forwardKinematics(robot.model, robot.data, q)
    for j in range(1, robot.model.njoints):
        assert np.allclose(work[j], robot.data.oMi[j].homogeneous, atol=1e-12)
