"""Applying an obstacle set to the generator by id, cheaply enough for a 1 kHz node.

Containment is decided for the whole set at once on its stacked arrays (one vectorised evaluation
of the level h^(1/2m) per point), with the generator's own threshold, so an obstacle the node keeps
is one the generator accepts. A set that changes few ids is applied id by id (each change restacks
once, ~0.1 ms for 64 obstacles); a larger change as a whole (``Generator.set_obstacles``), and any
change to the whole-arm controller (``WholeArm.set_obstacles``: its link pairs re-evaluated once).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from motion.avoidance import Obstacle, ObstacleArrays, point_levels
from motion.generator import Generator
from motion.robot import WholeArm

INSIDE = 1.0 + 1e-9  # a level at or below this is inside or on a surface (as the generator decides)
FEW_CHANGES = 2  # apply up to this many changed ids one by one (cheaper than a whole-set restack)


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
    (an unchanged id is the same object: the decode cache reuses it). The whole-arm controller
    takes any change as one set: each of its events re-evaluates every link pair (~0.7 ms for 64)."""
    new = {o.id: o for o in keep}
    removed = [i for i in current if i not in new]
    changed = [o for o in keep if current.get(o.id) is not o]
    if not (removed or changed):
        return
    if len(removed) + len(changed) > FEW_CHANGES or isinstance(gen, WholeArm):
        gen.set_obstacles(keep)
        return
    for i in removed:
        gen.remove_obstacle(i)
    for o in changed:
        if o.id in current:
            gen.update_obstacle(o)
        else:
            gen.add_obstacle(o)
