"""ArmOptions.tool_zone: the capsules beside the tool point lose their qp margin and repulsion on
the final approach (motion.robot.arm_kernels.near_tool), the others keep them; the option is
validated with a message naming it."""

from __future__ import annotations

import numpy as np
import pytest

from motion.robot import arm_kernels as ak
from motion.robot.arm_options import ArmOptions
from motion.robot.chain import capsule_ends, joint_frames
from motion.robot.model import RobotError, load_robot


def test_tool_zone_is_validated() -> None:
    assert ArmOptions().tool_zone == 0.02
    with pytest.raises(RobotError, match="arm.tool_zone"):
        ArmOptions(tool_zone=-0.01)


def test_the_flange_and_the_wrist_are_beside_the_lwr_tool_point() -> None:
    robot = load_robot("lwr4plus")
    q = np.radians([-30.0, 70.0, 0.0, -80.0, 0.0, 30.0, 0.0])
    tool = robot.tool_position(q)
    work = np.empty((robot.model.njoints, 4, 4))
    joint_frames(robot.chain_parents, robot.chain_placements, robot.chain_axes, q, work)
    seg = np.empty((len(robot.capsules), 2, 3))
    capsule_ends(work, robot.capsules.joints, robot.capsules.local, seg)
    radii = robot.capsules.radii
    names = list(robot.capsules.names)
    factors = {n: ak.near_tool(seg, radii, c, tool, 0.02) for c, n in enumerate(names)}
    # the flange housing's surface is 10 mm behind the tool point: inside the zone (no margin)
    assert factors["link_7_0"] == 0.0
    # the wrist (link 6's sphere, link 5's end, 23-28 mm from the tool point) keeps part of it
    assert factors["link_5_0"] == pytest.approx(0.15) and factors["link_6_0"] == pytest.approx(0.4)
    assert all(factors[n] == 1.0 for n in names[:-3]), factors
    assert all(ak.near_tool(seg, radii, c, tool, 0.0) == 1.0 for c in range(len(names)))
