"""Containment of a whole obstacle set, decided cheaply enough for a 1 kHz node.

Containment is decided for the whole set at once on its stacked arrays (one vectorised evaluation
of the level h^(1/2m) per point), with the generator's own threshold, so an obstacle the node keeps
is one the generator accepts. The node then applies the set in one ``set_obstacles`` call (tool or
whole arm; a set of the very same objects changes nothing): when only some obstacles moved, their
rows are rewritten in place and only they are re-activated (the generator's barriers and the link
pairs of those obstacles), ~0.3 ms for 64 obstacles; a set that adds or removes ids is restacked.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from motion.avoidance import Obstacle, ObstacleArrays, point_levels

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
