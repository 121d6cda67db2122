"""The escape's roadmap: exact straight-segment checks against superellipsoids, the points past
every obstacle, and a sampled shortest path out of a trap (:mod:`motion.escape` pursues it).

Why a segment check is exact: the level h^(1/2m) of a superellipsoid (m >= 1) is a norm of an
affine function of the position, hence convex along a segment, so a ternary search finds its
minimum (and an end when the minimum lies there); sampling would miss thin walls. Roadmap nodes
keep ``NODE_LEVEL`` and edges ``EDGE_LEVEL`` (surfaces away, in level units).
"""

from __future__ import annotations

import heapq
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from motion.superellipsoid import Superellipsoid, levels

__all__ = [
    "EDGE_LEVEL",
    "NODE_LEVEL",
    "past_all",
    "plan_path",
    "segments_free",
    "sight_level",
    "sight_levels",
]

# Free levels (h^(1/2m)) required of roadmap nodes and of straight edges and sight lines.
NODE_LEVEL = 1.15
EDGE_LEVEL = 1.03


def plan_path(
    shapes: Sequence[Superellipsoid],
    start: NDArray[np.float64],
    goal: NDArray[np.float64],
    rng: np.random.Generator,
    samples: int = 400,
    neighbours: int = 12,
) -> NDArray[np.float64] | None:
    """Polyline (k, n) from ``start`` to a point past every obstacle (or ``goal``) along a
    shortest free roadmap path, or None when the roadmap does not connect."""
    start, goal = start.copy(), goal.copy()
    if not shapes:
        return None
    lo, hi = _sampling_box(shapes, start, goal)
    pts = rng.uniform(lo, hi, size=(samples, start.size))
    pts = pts[_free(shapes, pts, NODE_LEVEL)]
    nodes = np.vstack([start, goal, pts])
    n = len(nodes)
    dist = np.linalg.norm(nodes[:, None, :] - nodes[None, :, :], axis=-1)
    order = np.argsort(dist, axis=1)[:, 1 : neighbours + 1]
    pair_set = {(min(i, j), max(i, j)) for i in range(n) for j in order[i]}
    pair_set |= {(0, 1)}
    pairs = np.array(sorted(pair_set))
    # free level per node: EDGE_LEVEL, relaxed at the start and at a goal close to a surface
    node_level = np.full(n, EDGE_LEVEL)
    node_level[:2] = sight_levels(shapes, nodes[:2])
    level = np.minimum(node_level[pairs[:, 0]], node_level[pairs[:, 1]])
    ok = segments_free(shapes, nodes[pairs[:, 0]], nodes[pairs[:, 1]], level)
    edges = pairs[ok]
    path = _dijkstra(n, edges, dist, 0, 1)
    if path is None:
        return None
    # Hand back to the final target only once past every obstacle (the second condition of
    # the paper's deactivation rule holds for all of them): from such a point the potential
    # has no reason to pull the motion back into the trap.
    past = past_all(shapes, nodes[path], goal)
    cut = int(np.flatnonzero(past)[0]) if past.any() else len(path) - 1
    keep = _shortcut(shapes, nodes, path[: cut + 1], node_level)
    return nodes[keep]


def _sampling_box(
    shapes: Sequence[Superellipsoid], start: NDArray[np.float64], goal: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The box the roadmap samples: start, goal and the obstacles near the motion, grown by a quarter."""
    lo = np.minimum(start, goal)
    hi = np.maximum(start, goal)
    reach = np.linalg.norm(goal - start) + 0.1
    for s in shapes:
        extent = float(np.max(s.semi_axes))
        if np.linalg.norm(s.center - start) < reach + extent:
            # Obstacles huge compared with the motion (a table slab) only bound the box.
            extent = min(extent, float(reach))
            lo = np.minimum(lo, s.center - extent)
            hi = np.maximum(hi, s.center + extent)
    margin = 0.25 * (hi - lo) + 0.05
    return lo - margin, hi + margin


def past_all(
    shapes: Sequence[Superellipsoid], points: NDArray[np.float64], goal: NDArray[np.float64]
) -> NDArray[np.bool_]:
    """|p - pT| < |f_i(p)(p - c_i) + c_i - pT| for every obstacle i, for each point (k, n)."""
    if not shapes:
        return np.ones(len(points), dtype=bool)
    centers = np.stack([s.center for s in shapes])[:, None, :]
    surface = centers + (points[None, :, :] - centers) / levels(shapes, points)[:, :, None]
    return np.all(np.linalg.norm(points - goal, axis=1) < np.linalg.norm(surface - goal, axis=2), axis=0)


def sight_level(shapes: Sequence[Superellipsoid], p: NDArray[np.float64]) -> float:
    """Free level asked of straight segments from (or to) a point: EDGE_LEVEL, relaxed to
    halfway between the surface and the point when the point itself is closer than that (a
    segment from it cannot have more clearance than its end)."""
    return float(sight_levels(shapes, p[None, :])[0])


def sight_levels(shapes: Sequence[Superellipsoid], points: NDArray[np.float64]) -> NDArray[np.float64]:
    """:func:`sight_level` of each of points (k, n)."""
    if not shapes:
        return np.full(len(points), EDGE_LEVEL)
    return np.minimum(EDGE_LEVEL, 1.0 + 0.5 * (levels(shapes, points).min(axis=0) - 1.0))


def _free(shapes: Sequence[Superellipsoid], points: NDArray[np.float64], level: float) -> NDArray[np.bool_]:
    return np.all(levels(shapes, points) > level, axis=0)


def segments_free(
    shapes: Sequence[Superellipsoid],
    a: NDArray[np.float64],
    b: NDArray[np.float64],
    level: float | NDArray[np.float64],
) -> NDArray[np.bool_]:
    """True for segments a[i]-b[i] whose minimum level over every shape exceeds ``level``
    (a scalar or one per segment).

    The level of a superellipsoid (m >= 1) is a convex function of position, hence convex along
    a segment, so a ternary search finds its exact minimum; sampling would miss thin walls. A
    shape lies within the ball of radius |semi-axes| around its centre (each |r_i| <= 1 inside),
    so only segments passing that ball grown by ``level`` are searched."""
    ok = np.ones(len(a), dtype=bool)
    level = np.broadcast_to(np.asarray(level, dtype=float), (len(a),))
    d = b - a
    dd = np.maximum(np.einsum("ij,ij->i", d, d), 1e-300)
    for s in shapes:
        t = np.clip(np.einsum("ij,ij->i", s.center - a, d) / dd, 0.0, 1.0)
        near = np.linalg.norm(a + t[:, None] * d - s.center, axis=1) <= level * float(
            np.linalg.norm(s.semi_axes)
        )
        idx = np.flatnonzero(near & ok)
        if not len(idx):
            continue
        ai, di = a[idx], d[idx]
        lo, hi = np.zeros(len(idx)), np.ones(len(idx))
        for _ in range(40):  # (2/3)^40 ~ 1e-7 of the segment
            t1, t2 = lo + (hi - lo) / 3.0, hi - (hi - lo) / 3.0
            lower = s.level(ai + t1[:, None] * di) < s.level(ai + t2[:, None] * di)
            hi = np.where(lower, t2, hi)
            lo = np.where(lower, lo, t1)
        # the minimum may lie at an end, where the search stops 1e-7 of the segment short
        lowest = np.minimum(s.level(ai + (0.5 * (lo + hi))[:, None] * di), s.level(ai))
        ok[idx] = np.minimum(lowest, s.level(ai + di)) > level[idx]
    return ok


def _shortcut(
    shapes: Sequence[Superellipsoid],
    nodes: NDArray[np.float64],
    path: list[int],
    node_level: NDArray[np.float64],
) -> list[int]:
    """Greedy shortcutting: from each kept node jump to the farthest later node in free sight
    (a segment asks the lower of its ends' ``node_level``)."""
    out = [path[0]]
    i = 0
    while i < len(path) - 1:
        later = np.array(path[i + 1 :])
        level = np.minimum(node_level[path[i]], node_level[later])
        ok = segments_free(shapes, np.repeat(nodes[path[i]][None, :], len(later), 0), nodes[later], level)
        j = i + 1 + int(np.flatnonzero(ok)[-1]) if ok.any() else i + 1
        out.append(path[j])
        i = j
    return out


def _dijkstra(
    n: int, edges: NDArray[np.int64], dist: NDArray[np.float64], src: int, dst: int
) -> list[int] | None:
    adj: list[list[int]] = [[] for _ in range(n)]
    for i, j in edges:
        adj[i].append(j)
        adj[j].append(i)
    best = np.full(n, np.inf)
    prev = np.full(n, -1)
    best[src] = 0.0
    heap = [(0.0, src)]
    while heap:
        c, i = heapq.heappop(heap)
        if i == dst:
            break
        if c > best[i]:
            continue
        for j in adj[i]:
            nc = c + dist[i, j]
            if nc < best[j]:
                best[j], prev[j] = nc, i
                heapq.heappush(heap, (nc, j))
    if not np.isfinite(best[dst]):
        return None
    path = [dst]
    while path[-1] != src:
        path.append(int(prev[path[-1]]))
    return path[::-1]
