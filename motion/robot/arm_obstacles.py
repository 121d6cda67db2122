"""The obstacles of a whole-arm controller stacked as arrays for its kernels: the link obstacles
(every 3-D obstacle but the keep-out regions around the shoulder) and the tool's (every 3-D
obstacle), in one vectorised pass, and a few moved obstacles rewritten in place; the activation of
capsule-obstacle pairs (pair p = capsule * n_obstacles + k)."""

from __future__ import annotations

from collections.abc import Iterable, Sequence

import numpy as np
from numpy.typing import NDArray

from motion.avoidance import Obstacle
from motion.robot.clearance import PackedShapes

# the tool's obstacle arrays: centres (k, 3), rotations (k, 3, 3), semi-axes (k, 3), exponents (k,),
# bounding radii (k,)
Tool = tuple[
    NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]
]


# (link obstacle ids, their packed shapes, their bounding radii, the tool's obstacle ids, the tool's
# arrays, each obstacle's (row among the 3-D ones, row among the link ones or -1))
Stack = tuple[list[str], PackedShapes, NDArray[np.float64], list[str], Tool, list[tuple[int, int]]]


def stack_obstacles(obstacles: Sequence[Obstacle], reach_center: NDArray[np.float64]) -> Stack:
    """(link obstacle ids, their packed shapes, their bounding radii, the tool's obstacle ids, the
    tool's arrays, each obstacle's (row among the 3-D ones, row among the link ones or -1)). An
    obstacle whose shape contains ``reach_center`` (the shoulder, m) is a keep-out region of the
    tool only."""
    three = [o for o in obstacles if o.shape.dim == 3]
    k = len(three)
    centers = np.array([o.shape.center for o in three], dtype=float).reshape(k, 3)
    rotations = np.array([o.shape.rotation for o in three], dtype=float).reshape(k, 3, 3)
    axes = np.array([o.shape.semi_axes for o in three], dtype=float).reshape(k, 3)
    exps = np.array([o.shape.exponent for o in three], dtype=float).reshape(k)
    reach = np.sqrt(np.sum(axes * axes, axis=1))  # bounding radius |semi_axes|
    # the level at the shoulder as Superellipsoid.level computes it (a scaled p-norm: no overflow)
    s = np.abs(np.einsum("kj,kji->ki", reach_center[None, :] - centers, rotations) / axes)
    big = np.max(s, axis=1)
    safe = np.where(big > 0, big, 1.0)
    e = 2.0 * exps
    link = big * np.sum((s / safe[:, None]) ** e[:, None], axis=1) ** (1.0 / e) >= 1.0
    ids = [o.id for o, counted in zip(three, link) if counted]
    packed = PackedShapes(centers[link], rotations[link], axes[link], exps[link])
    link_reach = reach[link]
    # the tool point is checked against every 3-D obstacle, keep-out regions included
    tool_ids = [o.id for o in three]
    tool = (centers, rotations, axes, exps, reach)
    # each obstacle's (row among the 3-D ones, row among the link ones or -1), for rewrite_rows
    link_row = np.where(link, np.cumsum(link) - 1, -1)
    it = iter(zip(range(k), link_row.tolist()))
    row_of = [next(it) if o.shape.dim == 3 else (-1, -1) for o in obstacles]
    return ids, packed, link_reach, tool_ids, tool, row_of


def rewrite_rows(
    stack: Stack,
    synced: list[Obstacle],
    obstacles: list[Obstacle],
    moved: list[int],
    reach_center: NDArray[np.float64],
) -> bool:
    """The rows of a few moved obstacles rewritten in the stacked arrays (~10 us each instead
    of a ~130 us restack), when each keeps its id, place, dimension 3 and its role (link
    obstacle, or keep-out region around the shoulder); False (nothing written) otherwise."""
    _, packed, link_reach, _, tool, rows = stack
    if len(rows) != len(obstacles):
        return False
    for i in moved:
        a, b = synced[i], obstacles[i]
        if a.id != b.id or a.shape.dim != 3 or b.shape.dim != 3 or rows[i][0] < 0:
            return False
        if bool(b.shape.level(reach_center) >= 1.0) != (rows[i][1] >= 0):
            return False
    centers, rotations, axes, exps, reach = tool
    pk = packed
    for i in moved:
        shape, (t, link) = obstacles[i].shape, rows[i]
        centers[t], rotations[t], axes[t], exps[t] = (
            shape.center,
            shape.rotation,
            shape.semi_axes,
            shape.exponent,
        )
        reach[t] = np.sqrt(np.sum(axes[t] * axes[t]))  # as the full restack computes it
        if link >= 0:
            pk.centers[link], pk.rotations[link] = centers[t], rotations[t]
            pk.semi_axes[link], pk.exponents[link], link_reach[link] = axes[t], exps[t], reach[t]
    return True


def pair_rows(obstacle_ids: Sequence[str], chosen: Iterable[str], capsules: int) -> NDArray[np.int64]:
    """The pair indices of the ``chosen`` link obstacles, every capsule (p = capsule * n + k)."""
    wanted = set(chosen)
    cols = np.array([k for k, i in enumerate(obstacle_ids) if i in wanted], dtype=np.int64)
    return (np.arange(capsules)[:, None] * len(obstacle_ids) + cols[None, :]).ravel()


def activate_pairs(
    lb: NDArray[np.float64],
    rho: NDArray[np.float64],
    active: NDArray[np.float64],
    pairs: NDArray[np.int64] | None,
    activation: float,
    eta: float,
) -> None:
    """(Re-)activate ``pairs`` (None: every pair) from their clearance bounds ``lb`` (m) at the
    current configuration: band ``rho = max(g, g*) + eta``, active while ``g < rho``."""
    p = slice(None) if pairs is None else pairs
    rho[p] = np.maximum(lb[p], activation) + eta
    active[p] = (lb[p] < rho[p]).astype(float)
