"""The arm: a serial robot loaded from its URDF with Pinocchio (the LWR4+, the Franka Panda, the
UR5 or any URDF), its link capsules and their certified clearance to superellipsoids, closed-loop
inverse kinematics, whole-arm avoidance (every link kept out of every obstacle), and the
configuration-space mapping of a planar arm's obstacles."""

from motion.errors import RobotError
from motion.robot.acceptance import ToolGuard
from motion.robot.clik import Clik, ClikInfo, ClikOptions
from motion.robot.model import LinkCapsules, Robot, available_robots, load_robot, pack_shapes
from motion.robot.whole_arm import ArmCycle, ArmOptions, WholeArm

__all__ = [
    "ArmCycle",
    "ArmOptions",
    "Clik",
    "ClikInfo",
    "ClikOptions",
    "LinkCapsules",
    "Robot",
    "RobotError",
    "ToolGuard",
    "WholeArm",
    "available_robots",
    "load_robot",
    "pack_shapes",
]
