"""The commanded arm's actual tool point is certified (motion.robot.acceptance), in the whole-arm
mode (WholeArm) and in the tool-only mode (ToolGuard behind plain CLIK): every recorded commanded
tool position, and the straight joint motion between consecutive commands, stays outside every
obstacle, checked here independently with Superellipsoid levels at the commands and at points
between them (Pinocchio's forward kinematics, not the controller's).

Scenes: random ellipsoids, spheres and rotated boxes with the target 0-5 mm outside a surface,
near-tangent approaches (the straight path grazes a surface by 0-5 mm), and fast generator motion
that the arm cannot follow at (a fraction of) its joint speed limits; LWR4+ held and free, Panda."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from motion.avoidance import Obstacle
from motion.generator import Generator, GeneratorOptions
from motion.robot.acceptance import ROUND_OFF, ToolGuard, tool_speed_bound
from motion.robot.clearance import capsule_clearance
from motion.robot.clik import Clik, ClikOptions
from motion.robot.model import Robot, RobotError, load_robot
from motion.robot.whole_arm import WholeArm
from motion.scenes.arm_run import simulate_robot
from motion.scenes.arm_suite import ARMS
from motion.scenes.scene import Scene, parse_scene
from motion.superellipsoid import Superellipsoid, quaternion_to_matrix

ROBOTS: dict[str, Robot] = {}
BETWEEN = 4  # joint configurations checked between two consecutive commands


def _robot(model: str) -> Robot:
    if model not in ROBOTS:
        ROBOTS[model] = load_robot(model)
    return ROBOTS[model]


def _min_tool_level(robot: Robot, joints: np.ndarray, shapes: list[Superellipsoid]) -> tuple[float, int]:
    """Least level (1 on the surface) of the tool point over the commands ``joints`` (S, nq) and
    BETWEEN configurations on each straight joint segment between them; and the sample holding it."""
    fractions = np.arange(BETWEEN + 1) / (BETWEEN + 1)  # 0 is the command itself
    best, where = np.inf, -1
    for i in range(len(joints)):
        seg_end = joints[i + 1] if i + 1 < len(joints) else joints[i]
        for f in fractions if i + 1 < len(joints) else fractions[:1]:
            p = robot.tool_position(joints[i] + f * (seg_end - joints[i]))
            level = min(float(s.level(p)) for s in shapes)
            if level < best:
                best, where = level, i
    return best, where


def _shape(kind: str, size: float, rng: np.random.Generator) -> tuple[Superellipsoid, np.ndarray]:
    """A shape of ``kind`` at the origin and its rotation quaternion (w, x, y, z)."""
    quat = np.array([1.0, 0.0, 0.0, 0.0])
    if kind == "sphere":
        return Superellipsoid(np.zeros(3), np.full(3, size)), quat
    quat = rng.normal(size=4)
    quat = quat / np.linalg.norm(quat) * np.sign(quat[0] or 1.0)
    axes = size * rng.uniform(0.6, 1.0, 3)
    exponent = 1.0 if kind == "ellipsoid" else 2.0
    return Superellipsoid(np.zeros(3), axes, exponent, rotation=quaternion_to_matrix(quat)), quat


def _surface_offset(shape: Superellipsoid, u: np.ndarray) -> float:
    """Distance (m) from the centre to the surface along unit u (the level is 1-homogeneous)."""
    return 1.0 / float(shape.level(shape.center + u))


def _scene(arm: str, kind: str, layout: str, gap: float, seed: int, fast: bool) -> tuple[Scene, list] | None:
    """A scene of ``layout`` "target" (the target ``gap`` outside the surface, the obstacle beyond
    it) or "tangent" (the straight tool path grazes the surface by ``gap``); None if the draw does
    not fit (out of reach, a link or the start inside)."""
    model, mode, q_deg = ARMS[arm]
    robot = _robot(model)
    rng = np.random.default_rng(seed)
    q0 = np.radians(q_deg)
    p0 = robot.tool_position(q0)
    d = rng.normal(size=3) * [1.0, 1.0, 0.4]
    d /= np.linalg.norm(d)
    target = p0 + rng.uniform(0.2, 0.35) * d
    size = rng.uniform(0.04, 0.1)
    side = np.cross(d, rng.normal(size=3))
    side /= np.linalg.norm(side)
    if layout == "target":  # the obstacle beyond the target, the approach nearly head-on or oblique
        u = -(d + rng.uniform(0.0, 1.0) * side)
        u /= np.linalg.norm(u)
        shape, quat = _shape(kind, size, rng)
        centre = target - u * (_surface_offset(shape, u) + gap)
    else:  # beside the middle of the straight path
        mid = p0 + 0.5 * (target - p0)
        shape, quat = _shape(kind, size, rng)
        centre = mid + side * (_surface_offset(shape, -side) + gap)
    shape = Superellipsoid(centre, shape.semi_axes, shape.exponent, rotation=shape.rotation)
    try:
        robot.check_reachable(target)
    except RobotError:
        return None
    if shape.level(p0) < 1.2 or shape.level(target) <= 1.0 or shape.level(robot.reach_center) < 1.0:
        return None
    if robot.link_clearance(q0, [shape]).min() < 0.02:
        return None
    alpha = 25.0 if fast else 6.0
    doc = {"name": f"{arm}_{kind}_{layout}_{seed}", "space": "task", "start": p0.tolist(),
           "target": target.tolist(), "dt": 0.001, "duration": 2.5, "tolerance": 0.005,
           "dynamics": {"alpha": alpha, "beta": 1.5 * alpha},
           "obstacles": [{"id": "o", "center": centre.tolist(), "semi_axes": shape.semi_axes.tolist(),
                          "m": float(shape.exponent), "gain": 0.1, "rotation": quat.tolist()}],
           "robot": {"model": model, "start_joints_deg": q_deg, "orientation": mode}}  # fmt: skip
    scene = parse_scene(doc)
    return scene, [so.obstacle.shape for so in scene.obstacles]


def _run_and_check(scene: Scene, shapes: list, method: str, fast: bool) -> dict:
    options = GeneratorOptions(reach_tolerance=scene.tolerance)
    clik = ClikOptions()
    if fast:  # the generator outruns the arm: more speed than a fraction of the joint limits allow
        options = GeneratorOptions(reach_tolerance=scene.tolerance, max_speed=2.5, max_acceleration=40.0)
        clik = ClikOptions(speed_fraction=0.35)
    result = simulate_robot(scene, method, options, clik_options=clik)
    assert scene.robot is not None and result.joints is not None
    robot = _robot(scene.robot.model)
    level, sample = _min_tool_level(robot, result.joints, shapes)
    assert level > 1.0, f"{scene.name} {method}: tool level {level:.5f} at sample {sample}"
    recorded = min(float(s.level(result.positions).min()) for s in shapes)
    assert recorded > 1.0, f"{scene.name} {method}: recorded tool level {recorded:.5f}"
    assert not result.summary["penetrated"]
    return result.summary


ARM_KINDS = st.sampled_from(["lwr_hold", "lwr_free", "panda"])
KINDS = st.sampled_from(["sphere", "ellipsoid", "box"])


@pytest.mark.parametrize("method", ["ppc", "ppc-arm"])
@settings(
    max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much]
)
@given(
    arm=ARM_KINDS,
    kind=KINDS,
    layout=st.sampled_from(["target", "tangent"]),
    gap=st.floats(0.0005, 0.005),
    seed=st.integers(0, 10_000),
    fast=st.booleans(),
)
def test_tool_point_stays_out(method, arm, kind, layout, gap, seed, fast):
    drawn = _scene(arm, kind, layout, gap, seed, fast)
    if drawn is None:
        return  # no fitting placement for this draw (reach, start or links too near)
    _run_and_check(*drawn, method, fast)


@pytest.mark.parametrize("arm", ["lwr_hold", "lwr_free", "panda"])
def test_fast_generator_the_arm_cannot_follow(arm):
    """Deterministic cases of the property above with the lag asserted to be real (> 1 cm)."""
    lagged = 0
    for seed in range(40):
        drawn = _scene(arm, "sphere", "target", 0.001, seed, True)
        if drawn is None:
            continue
        for method in ("ppc", "ppc-arm"):
            s = _run_and_check(*drawn, method, True)
            lagged += s["max_tracking_error"] > 0.01
        if lagged >= 2:
            return
    pytest.fail(f"{arm}: no drawn scene made the arm lag the generator by 1 cm")


def _reference_through(robot: Robot, q0: np.ndarray, shape: Superellipsoid, speed: float):
    """Desired tool positions on the straight line from the start tool through the obstacle's
    centre and 0.2 m beyond, at ``speed`` (m/s): an unsafe reference the guard alone must stop."""
    p0 = robot.tool_position(q0)
    end = shape.center + 0.2 * (shape.center - p0) / np.linalg.norm(shape.center - p0)
    n = int(np.linalg.norm(end - p0) / (speed * 0.001))
    return p0 + np.linspace(0.0, 1.0, n)[:, None] * (end - p0)


@pytest.mark.parametrize(
    "model, q_deg", [(ARMS["lwr_hold"][0], ARMS["lwr_hold"][2]), (ARMS["panda"][0], ARMS["panda"][2])]
)
@pytest.mark.parametrize("speed", [0.5, 5.0, 50.0])
def test_guard_stops_an_unsafe_reference(model, q_deg, speed):
    """Plain CLIK driven straight through a sphere (at speeds up to 50 m/s, far beyond the joint
    limits): without the guard the tool enters it; with the guard no command or segment does."""
    robot = _robot(model)
    q0 = np.radians(q_deg)
    p0 = robot.tool_position(q0)
    shape = Superellipsoid(p0 + np.array([0.0, 0.15, -0.05]), np.full(3, 0.05))
    ref = _reference_through(robot, q0, shape, speed)
    ref = np.vstack([ref, np.repeat(ref[-1:], 1500, axis=0)])
    runs = {}
    for guarded in (False, True):
        clik = Clik(robot, orientation_mode="free")
        guard = ToolGuard(robot, [Obstacle("ball", shape)])
        q, joints = q0.copy(), [q0.copy()]
        for k in range(1, len(ref)):
            qdot = clik.velocity(q, ref[k - 1], (ref[k] - ref[k - 1]) / 0.001)
            q = guard.admit(q, qdot)[0] if guarded else q + qdot * 0.001
            joints.append(q.copy())
        runs[guarded] = (_min_tool_level(robot, np.array(joints), [shape])[0], guard)
    assert runs[False][0] < 1.0  # the reference is unsafe: the test means something
    level, guard = runs[True]
    assert level > 1.0
    assert guard.refused + guard.halved > 0 and 0.0 < guard.clearance < 0.01  # held at the surface


def test_guard_never_lets_a_tool_inside_go_deeper():
    """An obstacle appearing on the lagging tool (the generator's point outside it): a move
    towards its centre is refused (the arm stays); the guard reports the tool inside."""
    robot = _robot("lwr4plus")
    q0 = np.radians(ARMS["lwr_hold"][2])
    p0 = robot.tool_position(q0)
    shape = Superellipsoid(p0 + np.array([0.0, 0.0, 0.01]), np.full(3, 0.03))
    guard = ToolGuard(robot, [Obstacle("on", shape)])
    jac = robot.tool_jacobian(q0)[:3]
    towards = np.linalg.pinv(jac) @ np.array([0.0, 0.0, 0.3])
    q1, scale = guard.admit(q0, towards)
    assert scale == 0.0 and np.array_equal(q1, q0)
    assert guard.clearance < 0.0 and guard.obstacle == "on"


def test_guard_sync_follows_the_generator():
    robot = _robot("lwr4plus")
    q0 = np.radians(ARMS["lwr_hold"][2])
    p0 = robot.tool_position(q0)
    gen = Generator(p0, p0 + np.array([0.0, -0.1, 0.0]))
    guard = ToolGuard(robot, gen.obstacles)
    assert not guard.sync(gen.obstacles)
    gen.add_obstacle(Obstacle("b", Superellipsoid(p0 + np.array([0.0, 0.1, 0.0]), np.full(3, 0.05))))
    assert guard.sync(gen.obstacles) and not guard.sync(gen.obstacles)
    guard.admit(q0, np.zeros(robot.nq))
    assert guard.obstacle == "b" and 0.0 < guard.clearance <= 0.05 + 1e-9


def test_whole_arm_reports_the_tool_clearance():
    robot = _robot("lwr4plus")
    q0 = np.radians(ARMS["lwr_hold"][2])
    p0 = robot.tool_position(q0)
    shape = Superellipsoid(p0 + np.array([0.0, -0.2, 0.0]), np.full(3, 0.05))
    arm = WholeArm(robot, q0, p0 + np.array([0.0, -0.1, 0.05]), [Obstacle("b", shape)])
    true = float(np.linalg.norm(p0 - shape.center)) - 0.05
    assert 0.0 < arm.tool_clearance <= true + 1e-9 and arm.tool_obstacle == "b"
    cycle = arm.step()
    assert cycle.tool_clearance == arm.tool_clearance


@settings(max_examples=300, deadline=None)
@given(
    seed=st.integers(0, 2**31),
    exponent=st.sampled_from([1.0, 1.5, 2.0, 4.0]),
    distance=st.floats(-0.02, 0.05),
)
def test_point_bound_is_certified(seed, exponent, distance):
    """The zero-radius capsule bound the guard uses is never above the true clearance: above
    ROUND_OFF only outside the shape, and never above the distance along the ray."""
    rng = np.random.default_rng(seed)
    shape = Superellipsoid(rng.normal(size=3) * 0.1, rng.uniform(0.02, 0.1, 3), exponent,
                           rotation=quaternion_to_matrix(rng.normal(size=4)))  # fmt: skip
    u = rng.normal(size=3)
    u /= np.linalg.norm(u)
    p = shape.center + u * (_surface_offset(shape, u) + distance)
    bound = float(capsule_clearance(np.array([[p, p]]), np.zeros(1), [shape])[0, 0])
    if bound > ROUND_OFF:
        assert shape.level(p) > 1.0
    if distance > 0.0:
        assert bound <= distance + 1e-9  # the ray distance is at least the true one


@pytest.mark.parametrize("model", ["lwr4plus", "panda", "ur5"])
def test_tool_speed_bound_holds(model):
    """No point of the straight joint segment puts the tool farther than rho . |dq| from its ends."""
    robot = _robot(model)
    rho = tool_speed_bound(robot)
    rng = np.random.default_rng(3)
    for _ in range(50):
        q = rng.uniform(robot.lower, robot.upper)
        dq = rng.normal(size=robot.nq) * rng.choice([0.001, 0.05, 0.5])
        dq = np.clip(q + dq, robot.lower, robot.upper) - q
        end = robot.tool_position(q + dq)
        bound = float(rho @ np.abs(dq))
        for f in np.linspace(0.0, 1.0, 11):
            assert np.linalg.norm(robot.tool_position(q + f * dq) - end) <= (1.0 - f) * bound + 1e-9
