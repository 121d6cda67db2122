"""CLIK on the LWR4+: tracking, held orientation, damping at singularities, limits without bending."""

from __future__ import annotations

import numpy as np
import pytest

from motion.robot.clik import Clik, ClikOptions
from motion.robot.model import RobotError, load_robot

Q0 = np.radians([-30, 70, 0, -80, 0, 30, 0])


@pytest.fixture(scope="module")
def lwr():
    return load_robot("lwr4plus")


def track_line(robot, clik, q, v, steps):
    p = robot.tool_position(q)
    worst = 0.0
    for _ in range(steps):
        q, qdot = clik.step(q, p, v)
        p = p + v * clik.dt
        worst = max(worst, float(np.linalg.norm(robot.tool_position(q) - p)))
    return q, worst


def test_tracks_a_line_and_holds_the_start_orientation(lwr):
    clik = Clik(lwr)
    rot0, _ = lwr.tool_pose(Q0)
    q, worst = track_line(lwr, clik, Q0.copy(), np.array([0.05, -0.05, 0.02]), 2000)
    assert worst < 1e-5
    assert np.max(np.abs(lwr.tool_pose(q)[0] - rot0)) < 1e-5


def test_feedback_removes_an_initial_error(lwr):
    clik = Clik(lwr)
    q = Q0.copy()
    target = lwr.tool_position(Q0) + np.array([0.01, 0.0, -0.01])
    for _ in range(300):  # 0.3 s at Kp = 50/s: e^-15
        q, _ = clik.step(q, target, np.zeros(3))
    assert np.linalg.norm(lwr.tool_position(q) - target) < 1e-5


def test_speed_limits_scale_the_whole_joint_velocity(lwr):
    clik = Clik(lwr, options=ClikOptions(position_gain=0.0))
    v = np.array([3.0, -2.0, 1.0])  # far too fast for the arm
    p = lwr.tool_position(Q0)
    jac = lwr.tool_jacobian(Q0)
    qdot = clik.velocity(Q0, p, v)
    assert np.all(np.abs(qdot) <= lwr.velocity_limit * (1 + 1e-12))
    assert clik.info.speed_scale < 1.0
    # same direction in task space: scaled, not bent
    achieved = jac[:3] @ qdot
    assert np.allclose(achieved / np.linalg.norm(achieved), v / np.linalg.norm(v), atol=1e-6)
    assert np.max(np.abs(np.abs(qdot) / lwr.velocity_limit)) == pytest.approx(1.0)


def test_position_limits_saturate_without_leaving_the_range(lwr):
    clik = Clik(lwr)
    q = Q0.copy()
    q[3] = lwr.lower[3] + 1e-4  # A4 right at its limit
    p = start = lwr.tool_position(q)
    v = np.array([0.0, 0.0, 0.05])
    for _ in range(200):
        q, _ = clik.step(q, p, v)
        p = p + v * clik.dt
        assert np.all(q >= lwr.lower - 1e-12) and np.all(q <= lwr.upper + 1e-12)
    # the other six joints carry the task: the tool still goes up (A4's limit costs some accuracy)
    moved = lwr.tool_position(q) - start
    assert moved[2] > 0.5 * (p - start)[2]
    assert np.linalg.norm(lwr.tool_position(q) - p) < 0.01


def test_damping_keeps_motion_bounded_at_a_singularity(lwr):
    clik = Clik(lwr)
    q = np.zeros(7)  # arm straight up: singular
    qdot = clik.velocity(q, lwr.tool_position(q), np.array([0.0, 0.0, 0.1]))
    assert np.all(np.isfinite(qdot))
    assert clik.info.sigma_min < 1e-5 and clik.info.damping > 0
    assert np.all(np.abs(qdot) <= lwr.velocity_limit * (1 + 1e-12))


def test_nullspace_moves_joints_towards_mid_range_without_moving_the_tool(lwr):
    clik = Clik(lwr, options=ClikOptions(nullspace_gain=1.0))
    q = Q0.copy()
    p = lwr.tool_position(q)
    spread0 = np.sum(((q - 0.5 * (lwr.lower + lwr.upper)) / (lwr.upper - lwr.lower)) ** 2)
    for _ in range(500):
        q, _ = clik.step(q, p, np.zeros(3))
    spread = np.sum(((q - 0.5 * (lwr.lower + lwr.upper)) / (lwr.upper - lwr.lower)) ** 2)
    assert spread < spread0
    assert np.linalg.norm(lwr.tool_position(q) - p) < 1e-6


def test_bad_options_are_clear_errors(lwr):
    with pytest.raises(RobotError, match="clik.speed_fraction"):
        ClikOptions(speed_fraction=0.0)
    with pytest.raises(RobotError, match="orientation"):
        Clik(lwr, orientation=np.ones((3, 3)))


def test_free_orientation_tracks_the_position_with_a_3d_task(lwr):
    clik = Clik(lwr, orientation_mode="free")
    q, worst = track_line(lwr, clik, Q0.copy(), np.array([0.05, -0.05, 0.02]), 2000)
    assert worst < 1e-5
    assert clik.info.orientation_error == 0.0  # not a task in this mode
    assert clik._evec.shape == (3,)


def test_free_orientation_leaves_the_orientation_to_the_null_space(lwr):
    """At rest with A7 at 90 deg: held, the orientation pins A7 (it spins the tool); free, the
    joint-limit gradient turns A7 towards mid-range and the tool rotates. The tool stays put in both."""
    q0 = Q0.copy()
    q0[6] = np.radians(90.0)
    rot0, p = lwr.tool_pose(q0)
    moved = {}
    for mode in ("hold", "free"):
        clik = Clik(lwr, orientation_mode=mode, options=ClikOptions(nullspace_gain=1.0))
        q = q0.copy()
        for _ in range(500):
            q, _ = clik.step(q, p, np.zeros(3))
        rot, pos = lwr.tool_pose(q)
        assert np.linalg.norm(pos - p) < 1e-6
        moved[mode] = (np.degrees(q0[6] - q[6]), np.max(np.abs(rot - rot0)))
    assert moved["hold"][1] < 1e-5 and moved["free"][1] > 0.1
    assert moved["free"][0] > 10.0 and moved["free"][0] > 2 * moved["hold"][0]


def test_bad_orientation_mode_is_a_clear_error(lwr):
    with pytest.raises(RobotError, match="orientation_mode: expected 'hold' or 'free'"):
        Clik(lwr, orientation_mode="loose")
    with pytest.raises(RobotError, match="orientation_mode 'free'"):
        Clik(lwr, orientation_mode="free", orientation=np.eye(3))
