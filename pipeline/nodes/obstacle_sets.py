"""Applying an obstacle set to the generator by id, cheaply enough for a 1 kHz node.

Containment is decided for the whole set at once on its stacked arrays (one vectorised evaluation
of the level h^(1/2m) per point), with the generator's own threshold, so an obstacle the node keeps
is one the generator accepts. A set is applied in one ``set_obstacles`` call (tool or whole arm):
when only some obstacles moved, their rows are rewritten in place and only they are re-activated
(the generator's barriers and the link pairs of those obstacles), ~0.3 ms for 64 obstacles; a set
that adds or removes ids is restacked.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from motion.avoidance import Obstacle, ObstacleArrays, point_levels
from motion.generator import Generator
from motion.robot import WholeArm

INSIDE = 1.0 + 1e-9  # a level at or below this is inside or on a surface (as the generator decides)


def containing(
    obstacles: Sequence[Obstacle], stacked: ObstacleArrays | None, *points: NDArray[np.float64] | None
) -> list[list[str]]:
    """For each point (m, base frame; None: none), the ids of the obstacles containing it."""
    out: list[list[str]] = []
    for p in points:
        if stacked is None or p is None:
            out.append([])
            continue
        levels = point_levels(stacked, p)
        out.append([o.id for o, lv in zip(obstacles, levels) if lv <= INSIDE])
    return out


def apply_by_id(gen: Generator | WholeArm, current: dict[str, Obstacle], keep: list[Obstacle]) -> None:
    """Make ``keep`` the generator's set: new ids appear, missing ones vanish, changed ones move
    (an unchanged id is the same object: the decode cache reuses it). One ``set_obstacles`` call:
    with the same ids only the moved rows are rewritten and re-activated (the tool's barriers and
    the whole arm's link pairs alike); a refused set changes nothing."""
    if len(current) == len(keep) and all(current.get(o.id) is o for o in keep):
        return
    gen.set_obstacles(keep)
