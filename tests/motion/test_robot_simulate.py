"""Scenes with a robot: generator + CLIK on the LWR4+, joint-space runs of the planar arm."""

from __future__ import annotations

import copy
import json
from pathlib import Path

import numpy as np
import pytest

from motion.robot.model import RobotError, load_robot
from motion.scenes.arm_run import simulate_robot
from motion.scenes.scene import load_scene, parse_scene
from motion.scenes.simulate import simulate

SCENES = Path(__file__).resolve().parents[2] / "data" / "scenes"


def scene_dict(name):
    return json.loads((SCENES / f"{name}.json").read_text())


def test_paper_a_on_the_arm_tracks_and_stays_out(tmp_path):
    d = scene_dict("paper_a_robot")
    d["duration"] = 6.0  # past the insertion-free approach to the obstacles; the full run is ~70 s
    res = simulate(parse_scene(d, "paper_a_robot"))
    s = res.summary
    assert res.joints.shape == (len(res.times), 7) and res.desired_positions.shape == res.positions.shape
    assert s["max_tracking_error"] < 1e-4
    assert s["joint_limit_violations"] == 0
    assert s["penetrated"] is False and min(s["min_level"]) > 1.0
    assert s["reached"] is False and "reason" in s  # cut short: not there yet, and it says so
    # the least link clearance is that of evaluating every 1 ms sample (it is found with far fewer)
    robot = load_robot("lwr4plus")
    shapes = [so.obstacle.shape for so in parse_scene(d).obstacles]
    every = robot.link_clearance(res.joints, shapes)
    assert s["min_link_clearance"] == pytest.approx(every.min(), abs=1e-12)
    i, link, k = np.unravel_index(np.argmin(every), every.shape)
    assert s["min_link_clearance_at"] == {
        "link": robot.capsules.names[link],
        "obstacle": ["obstacle1", "obstacle2"][k],
        "time": pytest.approx(res.times[i]),
    }


def test_planar_joint_space_scene_runs_on_q_and_measures_the_links():
    scene = load_scene(SCENES / "cspace_planar.json")
    scene.duration = 3.0
    res = simulate_robot(scene)
    s = res.summary
    assert res.joints.shape == (len(res.times), 2)
    assert np.allclose(res.joints, res.positions)
    assert s["penetrated"] is False
    assert s["min_link_clearance"] > 0.0  # no link touches the task-space discs
    assert s["joint_limit_violations"] == 0


def test_bad_robot_input_fails_before_motion():
    d = scene_dict("paper_a_robot")
    bad = copy.deepcopy(d)
    bad["robot"]["model"] = "nonexistent"
    with pytest.raises(RobotError, match="robot.model.*not found"):
        simulate_robot(parse_scene(bad))
    bad = copy.deepcopy(d)
    bad["robot"]["start_joints_deg"][1] = 150.0
    with pytest.raises(RobotError, match="joint a2 = 150.00 deg is outside"):
        simulate_robot(parse_scene(bad))
    bad = copy.deepcopy(d)
    bad["start"] = [0.3, 0.3, 0.3]
    with pytest.raises(RobotError, match="differs by .* from the forward kinematics"):
        simulate_robot(parse_scene(bad))
    bad = copy.deepcopy(d)
    bad["target"] = [1.2, 0.0, 0.3]
    with pytest.raises(RobotError, match="target: .* out of reach"):
        simulate_robot(parse_scene(bad))


def test_unreachable_target_found_during_the_run_is_reported():
    """Within the reach sphere but not with the tool held pointing down: the arm runs into A4's limit."""
    d = scene_dict("paper_a_robot")
    d["obstacles"] = []
    d["target"] = [0.05, 0.05, 0.30]  # right above the shoulder's foot
    d["dynamics"] = {"alpha": 10.5, "beta": 4.0}
    d["duration"] = 10.0
    s = simulate_robot(parse_scene(d)).summary
    assert s["reached"] is False
    assert "cannot follow" in s["reason"] and "a4" in s["reason"] and "orientation held" in s["reason"]


def test_paper_b_on_the_arm_with_the_orientation_free_reaches_its_target():
    """The shipped scene: orientation free, and a keep-out ball around the shoulder (the tool cannot
    come within 0.307 m of it), which the links are not measured against."""
    scene = load_scene(SCENES / "paper_b_robot.json")
    assert scene.robot.orientation == "free"
    res = simulate_robot(scene)
    s = res.summary
    assert s["reached"] is True and s["final_distance"] <= scene.tolerance
    assert s["penetrated"] is False and min(s["min_level"]) > 1.0
    assert s["joint_limit_violations"] == 0
    robot = load_robot("lwr4plus")  # limits checked here again, on the joints themselves
    assert np.all(res.joints >= robot.lower - 1e-9) and np.all(res.joints <= robot.upper + 1e-9)
    speeds = np.abs(np.diff(res.joints, axis=0)) / scene.dt
    assert np.all(speeds <= robot.velocity_limit * (1 + 1e-9))
    assert s["max_tracking_error"] < 1e-3
    assert s["min_link_clearance"] > 0.0  # no link touches the four spheres
    assert "shoulder_keepout" in s["min_link_clearance_note"]


def test_paper_b_holding_the_start_orientation_is_reported_unreachable():
    d = scene_dict("paper_b_robot")
    d["robot"]["orientation"] = "hold"
    s = simulate_robot(parse_scene(d)).summary
    assert s["reached"] is False and s["penetrated"] is False
    assert "cannot follow" in s["reason"] and "a4" in s["reason"] and "orientation held" in s["reason"]


def test_paper_b_without_the_keepout_says_the_path_enters_the_shoulder_ball():
    d = scene_dict("paper_b_robot")
    d["obstacles"] = [o for o in d["obstacles"] if o["id"] != "shoulder_keepout"]  # the paper's four spheres
    s = simulate_robot(parse_scene(d)).summary
    assert s["reached"] is False
    assert "ball the tool cannot enter" in s["reason"] and "0.307 m" in s["reason"]
