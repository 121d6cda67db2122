"""The hollow cut (perception.hollow): a bin's ring of walls is cut into its sides, a solid part,
a small ring (a cup, a lampshade) and an L are not; the synthetic bin's floor stays free."""

from __future__ import annotations

import numpy as np
import pytest

from perception.cuts import best_cut, box_volume
from perception.free_space import inside_any, seen_free_taken
from perception.hollow import HOLLOW_BINS, HOLLOW_SPAN, hollow, hollow_cut


def _walls(rng: np.random.Generator, size=(0.4, 0.3), height=0.15, sides=(0, 1, 2, 3), n=200, t=0.01):
    """Points on thin vertical walls around a size[0] x size[1] rectangle centred at the origin
    (sides: 0 x-, 1 x+, 2 y-, 3 y+)."""
    a, b = size[0] / 2, size[1] / 2
    out = []
    for s in sides:
        u = rng.uniform(-1, 1, n)
        w = rng.uniform(0, t, n)
        z = rng.uniform(0, height, n)
        if s < 2:
            out.append(np.column_stack([(-a if s == 0 else a - t) + w, u * b, z]))
        else:
            out.append(np.column_stack([u * a, (-b if s == 2 else b - t) + w, z]))
    return np.vstack(out)


def _leaves(pts: np.ndarray, max_parts: int = 6):
    from perception.tree import Splitting, grow_tree, route

    root = grow_tree(pts, Splitting(max(8, len(pts) // 20), max_parts, 0.01, 0.02, 0.7))
    return [pts[ids] for _, ids in route(root, pts)]


def _brute_force(local: np.ndarray, ax: int, min_count: int, floor: float, bins: int):
    """perception.hollow.hollow_cut from scratch: every pair of the evenly spaced positions, the
    middle's every two-piece cut along the other axis, boxes from the points."""
    other = 1 - ax

    def vol(p: np.ndarray) -> float:
        return box_volume(p.min(axis=0), p.max(axis=0), floor)

    a0, a1 = local[:, ax].min(), local[:, ax].max()
    pos = [a0 + (a1 - a0) * k / bins for k in range(1, bins)]
    best = (np.inf, 0.0, 0.0)
    for i, v in enumerate(pos):
        for w in pos[i + 1 :]:
            lo, mid, hi = (
                local[local[:, ax] < v],
                local[(local[:, ax] >= v) & (local[:, ax] < w)],
                local[local[:, ax] >= w],
            )
            if len(lo) < min_count or len(mid) < 2 * min_count or len(hi) < min_count:
                continue
            m = vol(mid)
            cs = np.unique(mid[:, other])
            for c, d in zip(cs[:-1], cs[1:]):
                p, q = mid[mid[:, other] <= c], mid[mid[:, other] >= d]
                if len(p) >= min_count and len(q) >= min_count:
                    m = min(m, vol(p) + vol(q))
            total = vol(lo) + m + vol(hi)
            if total < best[0] - 1e-15:
                t1 = 0.5 * (lo[:, ax].max() + mid[:, ax].min())
                t2 = 0.5 * (mid[:, ax].max() + hi[:, ax].min())
                best = (total, t1, t2)
    return best


@pytest.mark.parametrize("seed", range(3))
def test_the_hollow_cut_is_the_brute_force_optimum(seed: int) -> None:
    rng = np.random.default_rng(seed)
    local = _walls(rng, sides=[(0, 1, 2, 3), (0, 1, 3), (0, 2, 3)][seed], n=40)
    local = np.vstack([local, rng.uniform(-0.05, 0.05, (10, 3)) + [0, 0, 0.05]])  # something inside
    orders = np.argsort(local.T, axis=1)
    min_count = 8
    for ax in range(2):
        got = hollow_cut(local, orders, ax, min_count, 0.01, HOLLOW_BINS)
        want = _brute_force(local, ax, min_count, 0.01, HOLLOW_BINS)
        assert got[0] == pytest.approx(want[0], rel=1e-12)
        assert got[1:] == pytest.approx(want[1:])


def _thin_and_free(leaves: list[np.ndarray], inside: np.ndarray) -> bool:
    """Every leaf a wall or a piece of one (thin across: the wall and at most one of the 16
    positions' steps), and no leaf's box holds the point ``inside``."""
    thin = all(min(np.ptp(leaf, axis=0)[:2]) <= 0.01 + 0.4 / HOLLOW_BINS for leaf in leaves)
    return thin and not any(
        ((leaf.min(axis=0) <= inside) & (inside <= leaf.max(axis=0))).all() for leaf in leaves
    )


def test_a_ring_of_walls_is_cut_into_its_four_sides() -> None:
    pts = _walls(np.random.default_rng(1))
    whole = box_volume(pts.min(axis=0), pts.max(axis=0), 0.01)
    vol, ax, thr = best_cut(pts, 40, 0.01, 0.02)
    assert len(thr) == 2 and ax in (0, 1) and vol < 0.5 * whole  # no single cut saves anything
    leaves = _leaves(pts)
    assert len(leaves) == 4 and _thin_and_free(leaves, np.array([0.0, 0.0, 0.05]))
    assert all(max(np.ptp(leaf, axis=0)[:2]) >= 0.8 * 0.3 for leaf in leaves)  # whole sides


def test_a_u_is_cut_into_its_sides_and_an_l_into_two() -> None:
    rng = np.random.default_rng(2)
    leaves = _leaves(_walls(rng, sides=(0, 1, 3)))
    assert 3 <= len(leaves) <= 6 and _thin_and_free(leaves, np.array([0.0, 0.0, 0.05]))
    leaves = _leaves(_walls(rng, sides=(0, 3)))
    assert len(leaves) == 2 and _thin_and_free(leaves, np.array([0.0, 0.0, 0.05]))  # (the ordinary cut)


def test_a_solid_part_or_a_small_ring_has_no_hollow_cut() -> None:
    rng = np.random.default_rng(3)
    solid = rng.uniform(-1, 1, (800, 3)) * [0.2, 0.15, 0.05]
    assert not hollow(solid, 8, HOLLOW_SPAN)
    assert len(_leaves(solid)) == 1
    cup = _walls(rng, size=(0.12, 0.12), height=0.1, n=100, t=0.004)  # a square cup: stays whole
    assert not hollow(cup, 8, HOLLOW_SPAN) and hollow(_walls(rng), 8, HOLLOW_SPAN)
    assert len(_leaves(cup)) == 1


@pytest.mark.parametrize("seed", range(2))
def test_the_bins_floor_is_free_and_its_walls_and_objects_are_covered(seed: int) -> None:
    """The synthetic bin (exact depth): the seen free floor is at most 15 % taken at 2 cm (all of
    it before the hollow cut), no obstacle holds the floor's middle, and every object and wall is
    covered."""
    from perception import scene_kinds as sk
    from perception.perceive import perceive_frame

    r = sk.make("bin", seed=seed, noise=None)
    res = perceive_frame(r.frame)
    assert res.coverage.coverage == 1.0 and not res.warnings
    assert seen_free_taken(res, heights=(0.02,)).taken[0] <= 0.15
    middle = np.array([[0.45, 0.15, 0.02]])  # the bin's centre, 2 cm above its floor, in view
    assert not inside_any([o.shape for o in res.objects + res.noise], middle).any()


def _random_bin(seed: int):
    from perception import scene_kinds as sk
    from perception.perceive import perceive_frame

    scene, camera = sk.random_bin(np.random.default_rng(100 + seed))
    r = sk.make_scene(scene, camera, sk.REALSENSE_640, seed=seed, noise=None if seed % 2 == 0 else sk.SENSOR)
    res = perceive_frame(r.frame)
    assert res.table is not None and res.plane is not None
    top = res.table.shape.center[2] + res.table.shape.semi_axes[2]  # the slab's top, base frame
    return r, res, -0.005 < top < 0.03  # the bin's floor (z = 0; the top is 17 mm above the plane)


@pytest.mark.parametrize("seed", range(8))
def test_random_bins_are_covered_walls_and_objects_inside(seed: int) -> None:
    """Bins of random size, wall height and thickness, holding 1-4 random objects, seen from a
    random side and tilt (perception.scene_kinds.random_bin), exact depth on even seeds and the
    sensor model on odd ones: every workspace point is covered (recomputed from the obstacles),
    every object and the walls keep >= 99.5 % of their points inside, whichever plane is the
    support."""
    from perception import scene_kinds as sk
    from perception.cloud import flat_points
    from perception.result import verify_coverage

    r, res, _ = _random_bin(seed)
    assert res.coverage.coverage == 1.0 and verify_coverage(res).coverage == 1.0
    s = sk.score(res, r)
    assert s["min_inside"] >= 0.995, s
    g = res.grid
    inst = r.instances[:: g.stride, :: g.stride].reshape(-1)
    walls = np.flatnonzero((inst == sk.WALL_ID) & g.valid.reshape(-1))
    pts = flat_points(g.depth, walls, g.intrinsics, g.stride, res.T_base_camera).astype(np.float64)
    assert inside_any([o.shape for o in res.obstacles], pts).mean() >= 0.995


def test_random_bins_floor_is_the_support_and_not_all_given_away() -> None:
    """Over 16 random bins the support is the bin's floor on at least 15 (measured: 15; on the
    other the bin's floor is under 5 % of the sample: the room floor is the support and the bin
    one obstacle, safe, no picking in it), and where it is, at most 50 % of the seen floor is
    taken at 2 cm (measured 13-42 %)."""
    floor = 0
    for seed in range(16):
        _, res, on_floor = _random_bin(seed)
        if on_floor:
            floor += 1
            assert seen_free_taken(res, heights=(0.02,)).taken[0] <= 0.5, seed
    assert floor >= 15
