"""The self-filter's command-line options, shared by every command that perceives frames
(``ppc perception-node``, and ``ppc perceive`` / ``ppc run`` when they take them): the robot's own
body is removed from the obstacles (perception.self_filter, docs/perception.md "Self-filter")."""

from __future__ import annotations

import argparse
import re
from typing import Any

from perception.errors import ConfigError
from perception.self_filter import DEFAULT_ROBOT, SelfFilterConfig


def add_self_filter_arguments(parser: argparse.ArgumentParser) -> Any:
    """--no-self-filter, --robot, --padding, --held-object, --held-offset (a group, returned)."""
    g = parser.add_argument_group("self-filter (the robot's own body is not an obstacle)")
    g.add_argument("--no-self-filter", action="store_true", help="keep the robot's body in the obstacles")
    g.add_argument(
        "--robot",
        default=DEFAULT_ROBOT,
        help=f"robot model of frames that name none (default: {DEFAULT_ROBOT})",
    )
    g.add_argument(
        "--padding", type=float, default=0.025, help="added to every link radius, m (default: 0.025)"
    )
    g.add_argument(
        "--held-object",
        type=float,
        metavar="RADIUS",
        help="also remove a sphere of RADIUS m at the tool: an object held in the gripper",
    )
    g.add_argument(
        "--held-offset",
        type=float,
        default=0.0,
        help="that sphere's centre along the tool z axis, m (default: 0)",
    )
    return g


def self_filter_config(args: argparse.Namespace, robot_pose: tuple[float, float, float]) -> SelfFilterConfig:
    """The options as a SelfFilterConfig; ConfigError naming the option (``--held-object``) when
    one is out of range. ``robot_pose``: the robot base in the table frame (x, y m, yaw deg)."""
    try:
        return SelfFilterConfig(
            enabled=not args.no_self_filter,
            robot=args.robot,
            padding=args.padding,
            held_object=args.held_object,
            held_offset=args.held_offset,
            robot_pose=tuple(robot_pose),  # type: ignore[arg-type]
        )
    except ConfigError as exc:  # self_filter.held_object -> --held-object
        raise ConfigError(
            re.sub(r"self_filter\.(\w+)", lambda m: "--" + m[1].replace("_", "-"), str(exc))
        ) from None
