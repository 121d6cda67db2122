"""How to read a ROS bag (:class:`BagOptions`) and the command-line options that set it, shared by
``ppc perceive``, ``ppc run`` (which hands them on to its perception node) and ``ppc perception-node``.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass

from motion.validation import number
from perception.errors import ConfigError


@dataclass(frozen=True)
class BagOptions:
    """How to read a bag: topics (None: found by type and name), the tf base frame (None: the
    root of the camera's tf tree), the colour/depth pairing tolerance (s), the robot model whose
    joint names the joint_states are matched to."""

    color_topic: str | None = None
    depth_topic: str | None = None
    info_topic: str | None = None
    base_frame: str | None = None
    tolerance: float = 0.02
    robot: str = "lwr4plus"

    def __post_init__(self) -> None:
        number("tolerance", self.tolerance, ConfigError, positive=True, maximum=10.0)
        for name in ("color_topic", "depth_topic", "info_topic", "base_frame"):
            v = getattr(self, name)
            if v is not None and (not isinstance(v, str) or not v.strip()):
                raise ConfigError(f"{name}: expected a non-empty name, got {v!r}")


# -- command-line options (ppc perceive, ppc run, ppc perception-node) -------------------------------
def add_bag_arguments(parser: argparse.ArgumentParser) -> None:
    """--color-topic, --depth-topic, --info-topic, --base-frame, --pair-tolerance (ROS bags)."""
    g = parser.add_argument_group("ROS bags")
    g.add_argument(
        "--color-topic", metavar="TOPIC", help="colour image topic (default: found by type and name)"
    )
    g.add_argument("--depth-topic", metavar="TOPIC", help="depth image topic, registered to colour")
    g.add_argument("--info-topic", metavar="TOPIC", help="camera_info topic of the colour image")
    g.add_argument(
        "--base-frame", metavar="FRAME", help="tf frame of the robot base (default: the tf tree's root)"
    )
    g.add_argument("--pair-tolerance", type=float, default=0.02, metavar="S",
                   help="colour/depth stamp pairing tolerance, s (default: 0.02)")  # fmt: skip


def bag_options(args: argparse.Namespace) -> BagOptions:
    """The options of :func:`add_bag_arguments` (joint names matched to ``args.robot`` when the
    command has a ``--robot``); ConfigError names a bad value."""
    robot = getattr(args, "robot", None) or BagOptions.robot
    return BagOptions(
        args.color_topic, args.depth_topic, args.info_topic, args.base_frame, args.pair_tolerance, robot
    )


def bag_argv(options: BagOptions) -> list[str]:
    """The same options as command-line words, to hand on to a child process."""
    out: list[str] = []
    for name in ("color_topic", "depth_topic", "info_topic", "base_frame"):
        if getattr(options, name) is not None:
            out += [f"--{name.replace('_', '-')}", getattr(options, name)]
    if options.tolerance != BagOptions.tolerance:
        out += ["--pair-tolerance", repr(options.tolerance)]
    return out
