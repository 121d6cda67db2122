"""The LWR4+ model: URDF kinematics vs the paper's DH table, Jacobian, limits, capsules, clearance."""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest

from motion.robot.model import ROBOTS_DIR, RobotError, capsule_clearance, load_robot
from motion.superellipsoid import Superellipsoid

Q0_DEG = [-30, 70, 0, -80, 0, 30, 0]
P0 = np.array([-0.494, 0.285, 0.021])

# Independent of the URDF: docs/method.md section 7, standard DH (a_i = 0), tool 0.078 + 0.010 m.
DH_D = [0.31, 0.0, 0.4, 0.0, 0.39, 0.0, 0.0]
DH_ALPHA = [math.pi / 2, -math.pi / 2, -math.pi / 2, math.pi / 2, math.pi / 2, -math.pi / 2, 0.0]
TOOL = 0.078 + 0.010


def dh_pose(q):
    t = np.eye(4)
    for th, d, al in zip(q, DH_D, DH_ALPHA):
        ct, st, ca, sa = math.cos(th), math.sin(th), math.cos(al), math.sin(al)
        t = t @ np.array(
            [[ct, -st * ca, st * sa, 0.0], [st, ct * ca, -ct * sa, 0.0], [0.0, sa, ca, d], [0, 0, 0, 1.0]]
        )
    return t[:3, :3], t[:3, 3] + TOOL * t[:3, 2]


@pytest.fixture(scope="module")
def lwr():
    return load_robot("lwr4plus")


def random_q(robot, rng, k):
    return rng.uniform(robot.lower, robot.upper, size=(k, robot.nq))


def test_paper_start_configuration_gives_paper_start_position(lwr):
    p = lwr.tool_position(np.radians(Q0_DEG))
    assert np.linalg.norm(p - P0) < 1e-3


def test_forward_kinematics_matches_independent_dh(lwr):
    rng = np.random.default_rng(1)
    for q in random_q(lwr, rng, 200):
        rot, p = lwr.tool_pose(q)
        rot_dh, p_dh = dh_pose(q)
        assert np.max(np.abs(p - p_dh)) < 1e-9
        assert np.max(np.abs(rot - rot_dh)) < 1e-9


def test_jacobian_matches_finite_differences(lwr):
    rng = np.random.default_rng(2)
    h = 1e-6
    for q in random_q(lwr, rng, 20):
        jac = lwr.tool_jacobian(q)
        rot0, p0 = lwr.tool_pose(q)
        for j in range(lwr.nq):
            dq = np.zeros(lwr.nq)
            dq[j] = h
            rot_p, p_p = lwr.tool_pose(q + dq)
            rot_m, p_m = lwr.tool_pose(q - dq)
            assert np.allclose((p_p - p_m) / (2 * h), jac[:3, j], atol=1e-7)
            omega = pin.log3(rot_p @ rot_m.T) / (2 * h)  # world-frame angular velocity
            assert np.allclose(omega, jac[3:, j], atol=1e-6)


def test_limits_come_from_the_urdf(lwr):
    assert lwr.joint_names == ("a1", "a2", "a3", "a4", "a5", "a6", "a7")
    assert np.allclose(np.degrees(lwr.upper), [170, 120, 170, 120, 170, 120, 170])
    assert np.allclose(lwr.lower, -lwr.upper)
    assert np.allclose(np.degrees(lwr.velocity_limit), [110, 110, 128, 128, 204, 184, 184])


def test_tool_offset_parameter_moves_the_tool_along_the_last_axis(lwr):
    q = np.radians(Q0_DEG)
    longer = load_robot("lwr4plus", tool_offset=0.110)
    rot, p = lwr.tool_pose(q)
    assert np.allclose(longer.tool_position(q), p + 0.100 * rot[:, 2], atol=1e-12)


def test_link_segments_match_pinocchio_geometry_placements(lwr):
    rng = np.random.default_rng(3)
    gdata = pin.GeometryData(lwr.geometry)
    for q in random_q(lwr, rng, 10):
        seg = lwr.link_segments(q)
        pin.forwardKinematics(lwr.model, lwr.data, q)
        pin.updateGeometryPlacements(lwr.model, lwr.data, lwr.geometry, gdata)
        for i, g in enumerate(lwr.geometry.geometryObjects):
            m = gdata.oMg[i]
            half = getattr(g.geometry, "halfLength", 0.0)
            ends = np.array([m.act(np.array([0, 0, -half])), m.act(np.array([0, 0, half]))])
            assert np.allclose(seg[i], ends, atol=1e-12)
    assert np.all(lwr.capsules.radii >= 0.04) and np.all(lwr.capsules.radii <= 0.07)


def test_start_outside_joint_range_is_a_clear_error(lwr):
    q = np.radians([0, 130, 0, 0, 0, 0, 0])
    with pytest.raises(RobotError, match=r"robot.start_joints_deg: joint a2 = 130.00 deg is outside"):
        lwr.check_joints(q, "robot.start_joints_deg")
    with pytest.raises(RobotError, match="expected 7 joint values"):
        lwr.check_joints([0, 0], "robot.start_joints_deg")


def test_out_of_reach_target_is_a_clear_error(lwr):
    lwr.check_reachable([0.5, 0.0, 0.5])
    with pytest.raises(RobotError, match="out of reach"):
        lwr.check_reachable([1.5, 0.0, 0.3])


def test_missing_and_malformed_models_are_clear_errors(tmp_path):
    with pytest.raises(RobotError, match="not found.*available: .*lwr4plus.*panda.*ur5"):
        load_robot("kuka_kr1000")
    bad = tmp_path / "bad.urdf"
    bad.write_text("<robot name='x'><link name=")
    with pytest.raises(RobotError, match="bad.urdf: malformed URDF"):
        load_robot(bad)
    capsule = tmp_path / "capsule.urdf"
    text = (
        (ROBOTS_DIR / "planar2.urdf")
        .read_text()
        .replace(
            '<cylinder radius="0.02" length="0.5"/></geometry></collision>',
            '<capsule radius="0.02" length="0.5"/></geometry></collision>',
        )
    )
    capsule.write_text(text)
    as_capsule, as_cylinder = load_robot(capsule), load_robot("planar2")
    assert np.allclose(as_capsule.capsules.local, as_cylinder.capsules.local)
    assert np.allclose(as_capsule.capsules.radii, as_cylinder.capsules.radii)
    unknown = tmp_path / "cone.urdf"
    unknown.write_text(text.replace("<capsule ", "<cone "))
    with pytest.raises(RobotError, match="cone.urdf: link 'link_1': unsupported collision geometry 'cone'"):
        load_robot(unknown)
    notool = tmp_path / "notool.urdf"
    notool.write_text((ROBOTS_DIR / "planar2.urdf").read_text().replace('"tool"', '"tip"'))
    with pytest.raises(RobotError, match="no frame named 'tool'"):
        load_robot(notool)


# -- clearance ----------------------------------------------------------------------------------


def brute_clearance(a, b, r, shape, n_dirs=12000, n_seg=100):
    """Dense-sampling upper bound of the capsule/shape distance (for separated pairs)."""
    rng = np.random.default_rng(0)
    dirs = rng.normal(size=(n_dirs, 3))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    surf = shape.surface_points(dirs)
    seg = a + np.linspace(0, 1, n_seg)[:, None] * (b - a)
    best = np.inf
    for chunk in np.array_split(seg, 8):
        best = min(best, np.min(np.linalg.norm(chunk[:, None, :] - surf[None], axis=2)))
    return best - r


def test_clearance_is_exact_for_spheres():
    rng = np.random.default_rng(4)
    for _ in range(200):
        c = rng.uniform(-1, 1, 3)
        rad = rng.uniform(0.05, 0.3)
        a, b = rng.uniform(-1, 1, (2, 3))
        r = rng.uniform(0, 0.07)
        ab = b - a
        t = np.clip(np.dot(c - a, ab) / np.dot(ab, ab), 0, 1)
        exact = np.linalg.norm(a + t * ab - c) - rad - r
        got = capsule_clearance([[a, b]], [r], [Superellipsoid(c, np.full(3, rad))])[0, 0]
        if exact >= 0:
            assert got <= exact + 1e-12 and got > exact - 1e-6
        else:
            assert got <= exact + 1e-12  # penetration: conservative (at least as deep)


@pytest.mark.parametrize("m, tol_abs, tol_rel", [(1.0, 1e-3, 0.01), (2.0, 2e-3, 0.08), (3.5, 2e-3, 0.08)])
def test_clearance_never_overestimates_and_is_close(m, tol_abs, tol_rel):
    """Rotated, elongated shapes within 0.3 m of the capsule: never above a dense-sampling bound;
    ellipsoids within 1 mm + 1 %; boxy shapes (m >= 2, nearest point near an edge) may be
    underestimated more (the stated accuracy in motion/robot.py), which errs on the safe side."""
    rng = np.random.default_rng(int(m * 10))
    checked = 0
    while checked < 10:
        q = rng.normal(size=4)
        shape = Superellipsoid.from_quaternion(rng.uniform(-0.2, 0.2, 3), rng.uniform(0.05, 0.35, 3), m, q)
        a = rng.uniform(-0.6, 0.6, 3)
        b = a + rng.normal(size=3) * 0.2
        r = 0.05
        got = capsule_clearance([[a, b]], [r], [shape])[0, 0]
        ref = brute_clearance(a, b, r, shape)
        if ref <= 0.0 or ref > 0.3:
            continue
        checked += 1
        assert got <= ref + 1e-9
        assert ref - got < tol_abs + tol_rel * ref, (got, ref)


def test_clearance_detects_overlap_and_planar_shapes():
    shape = Superellipsoid(np.array([0.0, 0.0, 0.0]), np.array([0.2, 0.1, 0.1]))
    assert capsule_clearance([[[-0.5, 0, 0], [0.5, 0, 0]]], [0.02], [shape])[0, 0] < 0
    circle = Superellipsoid(np.array([0.5, 0.3]), np.array([0.1, 0.1]))
    got = capsule_clearance([[[0.0, 0.0], [1.0, 0.0]]], [0.02], [circle])[0, 0]
    assert abs(got - (0.3 - 0.1 - 0.02)) < 1e-9


def test_link_clearance_of_the_arm(lwr):
    q = np.radians(Q0_DEG)
    far = Superellipsoid(np.array([2.0, 2.0, 2.0]), np.array([0.1, 0.1, 0.1]))
    table = Superellipsoid(np.array([0.0, 0.0, -0.2]), np.array([3.0, 3.0, 0.1]), 2.0)
    c = lwr.link_clearance(q, [far, table])
    assert c.shape == (len(lwr.capsules), 2)
    assert np.all(c[:, 0] > 2.0)
    # the lowest point of the arm decides the table clearance: the base sits 0.1 m above it
    assert abs(c[0, 1] - (0.1 - 0.07)) < 1e-9


# -- batches, motion bound, clearance along a path ---------------------------------------------


def test_batched_link_segments_and_clearance_match_single_calls(lwr):
    rng = np.random.default_rng(5)
    qs = random_q(lwr, rng, 6)
    shapes = [Superellipsoid(np.array([0.4, 0.1, 0.3]), np.array([0.1, 0.2, 0.1]), 2.0)]
    seg, clear = lwr.link_segments(qs), lwr.link_clearance(qs, shapes)
    assert seg.shape == (6, len(lwr.capsules), 2, 3) and clear.shape == (6, len(lwr.capsules), 1)
    for k, q in enumerate(qs):
        assert np.array_equal(seg[k], lwr.link_segments(q))
        assert np.array_equal(clear[k], lwr.link_clearance(q, shapes))


def test_reach_center_and_inner_reach_of_the_lwr(lwr):
    assert np.allclose(lwr.reach_center, [0.0, 0.0, 0.31])
    # |A4| <= 120 deg keeps the wrist >= sqrt(0.4^2 + 0.39^2 - 0.4 * 0.39) from the shoulder, the tool 0.088 m less
    assert lwr.inner_reach() == pytest.approx(math.sqrt(0.4**2 + 0.39**2 - 0.4 * 0.39) - 0.088, abs=2e-4)


def test_link_speed_bound_bounds_the_motion_of_every_capsule_point(lwr):
    rho = lwr.link_speed_bound()
    assert rho.shape == (len(lwr.capsules), lwr.nq) and np.all(rho[0] == 0.0)  # the base never moves
    rng = np.random.default_rng(6)
    ts = np.linspace(0.0, 1.0, 5)[:, None]
    h = 1e-6
    for q in random_q(lwr, rng, 50):
        seg = lwr.link_segments(q)
        pts = seg[:, None, 0] + ts[None] * (seg[:, None, 1] - seg[:, None, 0])  # (L, 5, 3) along each axis
        for j in range(lwr.nq):  # speed per joint, by finite differences
            dq = np.zeros(lwr.nq)
            dq[j] = h
            moved = lwr.link_segments(q + dq)
            mpts = moved[:, None, 0] + ts[None] * (moved[:, None, 1] - moved[:, None, 0])
            speed = np.linalg.norm(mpts - pts, axis=2).max(axis=1) / h
            assert np.all(speed <= rho[:, j] + 1e-6)
        q2 = np.clip(q + rng.normal(scale=0.3, size=lwr.nq), lwr.lower, lwr.upper)  # and a finite step
        moved = lwr.link_segments(q2)
        assert np.all(np.linalg.norm(moved - seg, axis=2).max(axis=1) <= rho @ np.abs(q2 - q) + 1e-12)


def test_path_clearance_finds_the_least_sampled_clearance_cheaply(lwr):
    """A 4 s joint path sweeping the arm past two shapes, one of them present only for a while:
    the branch and bound gives the same minimum as evaluating all 4000 samples, evaluating few."""
    t = np.linspace(0.0, 4.0, 4000)[:, None]
    q0 = np.radians(Q0_DEG)
    joints = q0 + np.radians([40, 15, 20, 25, 30, 20, 40]) * np.sin(
        t * np.array([1.1, 0.7, 1.3, 0.9, 1.7, 1.2, 2.0])
    )
    shapes = [
        Superellipsoid(np.array([-0.4, 0.0, 0.62]), np.array([0.08, 0.2, 0.08])),
        Superellipsoid(np.array([-0.35, 0.2, 0.65]), np.array([0.1, 0.1, 0.1]), 2.0),
    ]
    present = np.ones((len(t), 2), dtype=bool)
    present[:1500, 1] = False  # the second shape comes late: its closest approach (at t = 0) does not count
    every = lwr.link_clearance(joints, shapes)  # (S, L, K), every sample
    brute = np.where(present[:, None, :], every, np.inf)
    assert 0.0 < every.min() < brute.min()
    found = lwr.path_clearance(joints, shapes, present, check_every=50)
    assert found.clearance == pytest.approx(brute.min(), abs=1e-12)
    assert np.unravel_index(np.argmin(brute), brute.shape) == (found.sample, found.link, found.obstacle)
    assert found.evaluated < 0.25 * len(t)
    assert lwr.path_clearance(joints, shapes, present, check_every=1).clearance == pytest.approx(
        brute.min(), abs=1e-12
    )
    with pytest.raises(RobotError, match="present: expected shape"):
        lwr.path_clearance(joints, shapes, present[:10])
