"""Whole-arm avoidance on the real Pinocchio models: the tool-only method puts a link inside an
obstacle, the whole-arm method keeps every link's certified clearance above zero at every sample
(checked independently, every sample evaluated) and reaches the target."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from motion.avoidance import Obstacle
from motion.robot.model import RobotError, load_robot
from motion.robot.whole_arm import ArmOptions, WholeArm
from motion.scenes.scene import load_scene
from motion.scenes.simulate import simulate
from motion.superellipsoid import Superellipsoid
from ppc_data import data_path


def arm_scene(name: str):
    return load_scene(data_path("scenes", "arm", f"{name}.json"))


def every_sample_clearance(scene, result) -> float:
    """Least certified link clearance over every recorded sample (no skipping), obstacles counted
    while present."""
    robot = load_robot(scene.robot.model)
    shapes = [so.obstacle.shape for so in scene.obstacles]
    t = result.times
    present = np.stack(
        [(t >= so.appear_at) & (t < (so.vanish_at or np.inf)) for so in scene.obstacles], axis=1
    )
    return robot.path_clearance(result.joints, shapes, present, check_every=1).clearance


@pytest.mark.parametrize("name", ["arm_lwr_hold_sphere_1", "arm_lwr_free_box_2", "arm_lwr_hold_appear_1"])
def test_tool_only_collides_and_whole_arm_does_not(name):
    scene = arm_scene(name)
    tool = simulate(scene, "ppc")
    assert tool.summary["reached"] and tool.summary["min_link_clearance"] < 0  # the link goes in
    arm = simulate(scene, "ppc-arm")
    s = arm.summary
    assert s["reached"], s.get("reason")
    assert s["min_link_clearance"] > 0 and every_sample_clearance(scene, arm) > 0
    assert not s["penetrated"] and s["joint_limit_violations"] == 0
    assert s["avoid"] == "arm" and s["arm_solver"] == "qp"


def test_nullspace_option_is_safe_even_where_it_stalls():
    scene = arm_scene("arm_lwr_hold_box_1")
    result = simulate(scene, "ppc-arm-null")
    assert every_sample_clearance(scene, result) > 0
    assert result.summary["arm_solver"] == "nullspace"


@pytest.mark.parametrize("orientation", ["hold", "free"])
def test_panda_reaches_around_the_obstacle_on_its_links(orientation):
    scene = arm_scene("arm_panda_sphere_4")
    scene.robot = dataclasses.replace(scene.robot, orientation=orientation)
    assert simulate(scene, "ppc").summary["min_link_clearance"] < 0
    result = simulate(scene, "ppc-arm")
    assert result.summary["reached"] and every_sample_clearance(scene, result) > 0


def test_api_cycle_reports_the_link_holding_the_least_clearance():
    lwr = load_robot("lwr4plus")
    q0 = np.radians([-30, 70, 0, -80, 0, 30, 0])
    ball = Obstacle("ball", Superellipsoid([-0.32, -0.03, 0.54], np.full(3, 0.06)))
    arm = WholeArm(lwr, q0, [-0.495, -0.3, 0.18], [ball])
    cycle = arm.step()
    assert cycle.q.shape == (7,) and cycle.qdot.shape == (7,) and cycle.scale == 1.0
    assert cycle.obstacle == "ball" and cycle.link in lwr.capsules.names
    assert cycle.min_clearance == pytest.approx(float(arm.link_clearances().min()), abs=1e-9)
    arm.remove_obstacle("ball")
    assert arm.step().min_clearance == np.inf and arm.min_link is None


def test_a_link_inside_an_obstacle_at_the_start_is_refused():
    lwr = load_robot("lwr4plus")
    q0 = np.radians([-30, 70, 0, -80, 0, 30, 0])
    elbow = lwr.joint_origins(q0)[3]
    with pytest.raises(RobotError, match=r"start: link link_\d_0 is inside or on obstacle 'elbow'"):
        WholeArm(lwr, q0, [-0.495, -0.3, 0.18], [Obstacle("elbow", Superellipsoid(elbow, np.full(3, 0.05)))])


def test_an_obstacle_appearing_on_a_link_only_lets_it_get_out():
    lwr = load_robot("lwr4plus")
    q0 = np.radians([-30, 70, 0, -80, 0, 30, 0])
    arm = WholeArm(lwr, q0, [-0.495, -0.3, 0.18])
    elbow = lwr.joint_origins(q0)[3]
    arm.add_obstacle(Obstacle("elbow", Superellipsoid(elbow + [0.0, 0.0, 0.08], np.full(3, 0.05))))
    before = arm.min_clearance
    assert before < 0
    least = [arm.step().min_clearance for _ in range(300)]
    assert all(b >= a - 1e-12 or b > 0 for a, b in zip([before] + least[:-1], least))  # never deeper


@pytest.mark.parametrize("moving", [2, 5])
@pytest.mark.parametrize("seed", range(6))
def test_a_set_moving_some_obstacles_equals_moving_them_one_by_one(seed, moving):
    """``set_obstacles`` with the same ids (live perception's usual set) re-activates only the
    moved obstacles' link pairs, as ``update_obstacle`` on each moved id does: the cycles after it
    are the same, and safe; with more than a few moved (the rows restacked) too."""
    lwr = load_robot("lwr4plus")
    q0 = np.radians([-30, 70, 0, -80, 0, 30, 0])
    rng = np.random.default_rng(seed)

    def balls(n: int) -> list[Obstacle]:
        centres = np.array([-0.32, -0.03, 0.54]) + rng.uniform(-0.25, 0.25, (n, 3))
        return [
            Obstacle(f"b{i}", Superellipsoid(c, rng.uniform(0.03, 0.06, 3))) for i, c in enumerate(centres)
        ]

    obstacles = next(
        o for o in iter(lambda: balls(6), None) if lwr.link_clearance(q0, [b.shape for b in o]).min() > 0.05
    )
    target = [-0.495, -0.3, 0.18]
    a, b = WholeArm(lwr, q0, target, obstacles), WholeArm(lwr, q0, target, obstacles)
    for _ in range(200):
        a.step(), b.step()
    moved = [
        Obstacle(o.id, Superellipsoid(o.shape.center + [0.0, 0.0, 0.01], o.shape.semi_axes))
        for o in obstacles[:moving]
    ]
    assert a.set_obstacles(moved + obstacles[moving:])["moved"] == [o.id for o in moved]
    for o in moved:
        b.update_obstacle(o)
    for _ in range(300):
        ca, cb = a.step(), b.step()
        np.testing.assert_array_equal(ca.q, cb.q)
    assert a.min_clearance > 0


@pytest.mark.parametrize(
    "field, value, message",
    [
        ("solver", "lp", "arm.solver: expected one of"),
        ("activation", -1.0, "arm.activation: expected a number > 0"),
        ("margin", 0.5, "arm.margin: expected a number <= 0.08"),
        ("mu", float("nan"), "arm.mu"),
        ("max_halvings", 99, "arm.max_halvings"),
    ],
)
def test_options_are_validated(field, value, message):
    with pytest.raises(RobotError, match=message):
        ArmOptions(**{field: value})
