"""The arm's links against the obstacles, as the motion node avoids and reports them.

Which links. Whole-arm avoidance (``--avoid arm``, :class:`motion.robot.whole_arm.WholeArm`) and
the reported clearance use the capsules that a joint moves: a capsule fixed to the base (the LWR4+
``base_link_0``) has the same clearance whatever the joints do, so no motion can make it better or
worse, and on a real cell it touches the table the robot stands on (perception's table slab, top
at z = 0, contains the base capsule's lower cap) -- a refusal to start that no motion could lift.
:func:`moving_links` is the same robot with those capsules left out; nothing else changes.

What is reported. :class:`LinkMonitor` gives the least certified clearance (m) of any moving link
to any link obstacle, with the link and the obstacle that hold it, at a configuration: for every
pair a bounding-sphere bound (segment midpoint distance minus half length, capsule radius and
the obstacle's bounding radius ``|semi_axes|``, valid for m >= 1), vectorised in numpy; pairs whose
bound is below ``near`` are evaluated exactly (:func:`motion.robot.clearance.capsule_clearance`, a
certified lower bound). The minimum over exact values and the bounds of the others is therefore a
certified lower bound too. Cost ~30 us for 8 links x 64 obstacles when few are near (the exact
kernel on every pair costs ~0.8 ms: too much for the 1 kHz loop's thread).

Link obstacles. As in ``WholeArm``, an obstacle that contains the arm's shoulder point
(:attr:`Robot.reach_center`) is a keep-out region of the tool, not an object, and is not measured
against the links.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from motion.avoidance import Obstacle, ObstacleArrays, point_levels
from motion.robot import LinkCapsules, Robot
from motion.robot.clearance import PackedShapes, capsule_clearance

NEAR = 0.15  # m: pairs whose sphere bound is below this are evaluated exactly


def moving_links(robot: Robot) -> Robot:
    """``robot`` without the capsules fixed to its base (see the module docstring)."""
    c = robot.capsules
    keep = c.joints > 0
    if bool(np.all(keep)):
        return robot
    capsules = LinkCapsules(
        tuple(n for n, k in zip(c.names, keep) if k), c.joints[keep], c.local[keep], c.radii[keep]
    )
    return Robot(
        robot.model,
        robot.geometry,
        name=robot.name,
        source=robot.source,
        tool_frame=robot.tool_frame,
        capsules=capsules,
    )


@dataclass(frozen=True)
class LinkClearance:
    """Least certified clearance (m) of a moving link to a link obstacle, and who holds it."""

    clearance: float
    link: str
    obstacle: str


class LinkMonitor:
    """Certified least clearance of the arm's moving links to the current link obstacles."""

    def __init__(self, robot: Robot, near: float = NEAR) -> None:
        self.robot = robot  # with moving links only (see moving_links)
        self.near = near
        self.set_obstacles((), None)

    def set_obstacles(self, obstacles: Sequence[Obstacle], stacked: ObstacleArrays | None) -> None:
        """The obstacles now applied (``stacked``: the same, stacked in 3-D, or None when empty);
        taken from the stacked arrays (~30 us for 64, no per-obstacle Python)."""
        if stacked is None or not obstacles:
            self._ids: tuple[str, ...] = ()
            self._shapes = PackedShapes(np.zeros((0, 3)), np.zeros((0, 3, 3)), np.ones((0, 3)), np.ones(0))
            self._reach = np.zeros(0)
            return
        counted = point_levels(stacked, self.robot.reach_center) >= 1.0  # not around the shoulder
        self._ids = tuple(o.id for o, c in zip(obstacles, counted) if c)
        self._shapes = PackedShapes(
            stacked.center[counted],
            stacked.rotation[counted],
            stacked.semi_axes[counted],
            stacked.exponent[counted],
        )
        self._reach = np.sqrt(np.sum(self._shapes.semi_axes**2, axis=1))  # bounding radius |semi_axes|

    @property
    def ids(self) -> tuple[str, ...]:
        return self._ids

    def least(self, q: NDArray[np.float64]) -> LinkClearance | None:
        """The least clearance at joints ``q`` (rad); None without link obstacles."""
        if not self._ids:
            return None
        seg = self.robot.link_segments(q)  # (L, 2, 3)
        mid, half = 0.5 * (seg[:, 0] + seg[:, 1]), 0.5 * np.linalg.norm(seg[:, 1] - seg[:, 0], axis=1)
        dist = np.linalg.norm(mid[:, None, :] - self._shapes.centers[None, :, :], axis=2)
        bound = dist - half[:, None] - self.robot.capsules.radii[:, None] - self._reach[None, :]
        near = np.flatnonzero(np.min(bound, axis=0) < self.near)
        if near.size:
            sh = self._shapes
            exact = capsule_clearance(
                seg,
                self.robot.capsules.radii,
                PackedShapes(sh.centers[near], sh.rotations[near], sh.semi_axes[near], sh.exponents[near]),
            )
            bound[:, near] = exact
        i, k = np.unravel_index(int(np.argmin(bound)), bound.shape)
        value = float(bound[i, k])
        return LinkClearance(
            value if math.isfinite(value) else math.inf, self.robot.capsules.names[i], self._ids[k]
        )
