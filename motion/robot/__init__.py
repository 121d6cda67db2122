"""The arm: a serial robot loaded from its URDF with Pinocchio, its link capsules and their
certified clearance to superellipsoids, closed-loop inverse kinematics, and the configuration-space
mapping of a planar arm's obstacles."""

from motion.errors import RobotError
from motion.robot.clik import Clik, ClikInfo, ClikOptions
from motion.robot.model import LinkCapsules, Robot, available_robots, load_robot, pack_shapes

__all__ = [
    "Clik",
    "ClikInfo",
    "ClikOptions",
    "LinkCapsules",
    "Robot",
    "RobotError",
    "available_robots",
    "load_robot",
    "pack_shapes",
]
