"""Fitting: containment by construction, exponent choice, splitting of non-convex objects."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import ConvexHull

from motion.superellipsoid import Superellipsoid
from perception.errors import ConfigError, PerceptionError
from perception.fit import FitConfig, best_cut, fit_object, hull_vertices
from perception.scaling import maxima


def _box_surface(size, center, n, rng, yaw=0.0):
    """Points on the visible-ish faces (all six here) of a box standing on the table."""
    size = np.asarray(size, float)
    p = rng.uniform(-0.5, 0.5, (n, 3)) * size
    face = rng.integers(0, 3, n)
    sign = rng.choice([-0.5, 0.5], n)
    p[np.arange(n), face] = sign * size[face]
    c, s = np.cos(yaw), np.sin(yaw)
    p[:, :2] = p[:, :2] @ np.array([[c, s], [-s, c]])
    return p + np.asarray(center) + [0, 0, size[2] / 2]


def _covered(fit, pts, margin):
    best = np.min([part.shape.level(pts) for part in fit.parts], axis=0)
    return best * (1 + margin)


@pytest.mark.parametrize("seed", range(6))
def test_every_point_is_inside_grown_by_the_margin(seed: int) -> None:
    rng = np.random.default_rng(seed)
    blobs = [
        _box_surface(rng.uniform(0.02, 0.3, 3), [*rng.uniform(-0.3, 0.3, 2), 0], 800, rng, rng.uniform(0, 3))
        for _ in range(rng.integers(1, 4))
    ]
    pts = np.vstack(blobs) + rng.normal(0, 0.002, (sum(map(len, blobs)), 3))
    pts[:, 2] = np.maximum(pts[:, 2], 0.0)
    for margin in (0.0, 0.1):
        fit = fit_object(pts, np.array([1.0, 0.3]), FitConfig(margin=margin, max_parts=5))
        assert 1 <= len(fit.parts) <= 5
        assert np.all(_covered(fit, pts, margin) <= 1.0 + 1e-9)
        assert sum(p.points for p in fit.parts) == len(pts)


def test_hull_vertices_contain_the_points() -> None:
    rng = np.random.default_rng(3)
    pts = rng.normal(0, 1, (3000, 3)) * [0.1, 0.05, 0.2]
    verts = hull_vertices(pts, 0.01)
    assert len(verts) < len(pts) / 2
    facets = ConvexHull(verts).equations  # outward normals n and offsets b: inside iff n.p + b <= 0
    assert np.all(pts @ facets[:, :3].T + facets[:, 3] <= 1e-12)


def test_a_box_is_one_boxy_superellipsoid_and_the_bottom_reaches_the_table() -> None:
    rng = np.random.default_rng(0)
    pts = _box_surface([0.2, 0.1, 0.3], [0.5, 0.0, 0.0], 3000, rng, 0.4)
    top_only = pts[pts[:, 2] > 0.05]  # the camera did not see the lowest 5 cm
    fit = fit_object(top_only, None, FitConfig())
    assert len(fit.parts) == 1
    shape = fit.parts[0].shape
    assert shape.exponent >= 2.0  # a box picks a boxy exponent
    assert shape.contains(np.array([[0.5, 0.0, 0.001]]))[0]  # extended down to the table
    assert fit.volume < 3.0 * 0.2 * 0.1 * 0.3


def test_a_sphere_is_not_split() -> None:
    rng = np.random.default_rng(1)
    d = rng.normal(size=(3000, 3))
    pts = 0.06 * d / np.linalg.norm(d, axis=1, keepdims=True) + [0, 0, 0.06]
    sphere = 4 / 3 * np.pi * 0.06**3
    fit = fit_object(pts, None, FitConfig(extend_to_table=False))
    assert len(fit.parts) == 1 and fit.parts[0].shape.exponent == 1.0
    assert fit.volume < 1.3 * 1.05**3 * sphere  # the margin's growth, and the slab hulls' few per cent
    # with the unseen space under it assumed solid (no carving), it becomes a column: still one part
    fit = fit_object(pts, None, FitConfig())
    assert len(fit.parts) == 1 and fit.volume < 3.0 * sphere


def test_an_l_shape_and_a_lamp_are_split_and_tighter() -> None:
    rng = np.random.default_rng(2)
    l_shape = np.vstack(
        [
            _box_surface([0.3, 0.06, 0.08], [0, 0, 0], 2000, rng),
            _box_surface([0.06, 0.25, 0.08], [0.12, 0.15, 0], 2000, rng),
        ]
    )
    lamp = np.vstack(
        [
            _box_surface([0.16, 0.16, 0.02], [0, 0, 0], 1500, rng),
            _box_surface([0.015, 0.015, 0.28], [0, 0, 0.02], 600, rng),
            _box_surface([0.2, 0.2, 0.1], [0, 0, 0.30], 2000, rng),
        ]
    )

    def under_shade_seen(
        q: np.ndarray,
    ) -> np.ndarray:  # the camera sees the table under the shade, beside the pole
        return (q[:, 2] > 0.025) & (q[:, 2] < 0.295) & (np.max(np.abs(q[:, :2]), axis=1) > 0.012)

    cases = (
        (l_shape, None, 0.3 * 0.06 * 0.08 + 0.06 * 0.25 * 0.08),
        (lamp, under_shade_seen, 0.16**2 * 0.02 + 0.015**2 * 0.28 + 0.2**2 * 0.1),
    )
    for pts, free, true_volume in cases:
        one = fit_object(pts, None, FitConfig(max_parts=1), free)
        many = fit_object(pts, None, FitConfig(max_parts=4), free)
        assert len(one.parts) == 1 and len(many.parts) >= 2
        assert many.volume < 0.6 * one.volume
        assert many.volume < 3.0 * true_volume
        assert np.all(_covered(many, pts, 0.05) <= 1.0 + 1e-9)


def test_carving_drops_virtual_points_seen_through() -> None:
    rng = np.random.default_rng(4)
    shade = _box_surface([0.2, 0.2, 0.1], [0, 0, 0.3], 2000, rng)
    pole = _box_surface([0.015, 0.015, 0.3], [0, 0, 0.0], 800, rng)
    pts = np.vstack([shade, pole])
    everything_free = lambda q: np.ones(len(q), dtype=bool)
    nothing_free = lambda q: np.zeros(len(q), dtype=bool)
    carved = fit_object(pts, None, FitConfig(), free=everything_free)
    solid = fit_object(pts, None, FitConfig(), free=nothing_free)
    assert carved.stats["virtual_points"] == 0 and solid.stats["virtual_points"] > 0
    assert carved.volume < solid.volume


def test_fitting_is_fast() -> None:
    rng = np.random.default_rng(5)
    pts = _box_surface([0.2, 0.1, 0.3], [0.5, 0.0, 0.0], 15000, rng, 0.4)
    fit_object(pts, np.array([1.0, 0.0]))
    ms = min(fit_object(pts, np.array([1.0, 0.0])).ms for _ in range(5))
    assert ms < 50  # generous on a shared machine; the benchmark reports the real figure


def _two_piece_brute_force(local, min_count, floor, min_extent):
    """Every two-piece cut of every axis, boxes from scratch; a piece thinner than min_extent only
    when the cut halves the box."""
    from perception.cuts import THREE_PIECE_RATIO

    whole = np.prod(np.maximum(np.ptp(local, axis=0), floor))
    best = (np.inf, -1, ())
    for ax in range(3):
        a = np.sort(np.unique(local[:, ax]))
        for lo, hi in zip(a[:-1], a[1:]):
            t = 0.5 * (lo + hi)
            left, right = local[local[:, ax] <= lo], local[local[:, ax] >= hi]
            if len(left) < min_count or len(right) < min_count:
                continue
            vol = sum(np.prod(np.maximum(np.ptp(p, axis=0), floor)) for p in (left, right))
            if min(lo - a[0], a[-1] - hi) < min_extent and not vol < THREE_PIECE_RATIO * whole:
                continue
            if vol < best[0] - 1e-15:
                best = (vol, ax, (t,))
    return best


@pytest.mark.parametrize("seed", range(4))
def test_best_cut_is_the_brute_force_optimum(seed: int) -> None:
    rng = np.random.default_rng(seed)
    local = np.round(
        rng.uniform(0, 0.2, (120, 3)), 3 if seed % 2 else 6
    )  # with and without equal coordinates
    if seed >= 2:  # a thin wall far off: cut off although thinner than min_extent
        wall = rng.uniform(0, 0.2, (12, 3)) * [0.02, 1, 1] + [0.6, 0, 0]
        local = np.vstack([local, np.round(wall, 3 if seed % 2 else 6)])
    vol, ax, thr = best_cut(local, 10, 0.002, 0.01, bins=0)
    ref = _two_piece_brute_force(local, 10, 0.002, 0.01)
    assert ax == ref[1] and vol == pytest.approx(ref[0], rel=1e-12) and thr == pytest.approx(ref[2])
    if seed >= 2:
        assert ax == 0 and 0.2 < thr[0] < 0.6


def test_a_stack_is_cut_in_three_along_z() -> None:
    rng = np.random.default_rng(7)
    base = rng.uniform(-1, 1, (300, 3)) * [0.1, 0.1, 0.01] + [0, 0, 0.01]
    pole = rng.uniform(-1, 1, (300, 3)) * [0.01, 0.01, 0.14] + [0, 0, 0.16]
    shade = rng.uniform(-1, 1, (300, 3)) * [0.12, 0.12, 0.04] + [0, 0, 0.34]
    vol, ax, thr = best_cut(np.vstack([base, pole, shade]), 20, 0.002, 0.02)
    assert ax == 2 and len(thr) == 2
    assert 0.02 < thr[0] < 0.03 and 0.29 < thr[1] < 0.31


def test_only_non_dominated_vertices_can_hold_the_maximum_level() -> None:
    rng = np.random.default_rng(8)
    verts = rng.normal(0, 0.1, (2000, 3))
    front = maxima(np.abs(verts), np.argsort(-np.abs(verts[:, 0])))
    assert len(front) < len(verts) / 5
    for _ in range(20):
        shape = Superellipsoid(
            np.zeros(3), rng.uniform(0.05, 0.3, 3), float(rng.choice([1.0, 1.5, 2.0, 4.0, 8.0]))
        )
        assert shape.level(verts[front]).max() == shape.level(verts).max()


def test_fitted_parts_contain_every_hull_vertex_with_the_margin() -> None:
    rng = np.random.default_rng(9)
    pts = _box_surface([0.2, 0.1, 0.3], [0.5, 0.0, 0.0], 5000, rng, 0.4) + rng.normal(0, 0.002, (5000, 3))
    fit = fit_object(pts, None, FitConfig(margin=0.0, max_parts=1, extend_to_table=False))
    verts = hull_vertices(pts, FitConfig().slab)
    assert np.all(fit.parts[0].shape.level(verts) <= 1.0)  # the scale is exact, not only on a subsample


def test_fit_config_out_of_range_is_refused() -> None:
    with pytest.raises(ConfigError, match="min_semi_axis"):
        FitConfig(min_semi_axis=0.0)
    with pytest.raises(ConfigError, match="exponents"):
        FitConfig(exponents=(0.5, 2.0))
    with pytest.raises(ConfigError, match="margin"):
        FitConfig(margin=-0.1)
    for name, bad in (("neighbour_tie", -0.01), ("neighbour_tie", float("nan")), ("neighbour_range", -1.0)):
        with pytest.raises(ConfigError, match=name):
            FitConfig(**{name: bad})


def test_non_finite_points_are_refused() -> None:
    pts = np.zeros((10, 3))
    pts[3, 1] = np.nan
    with pytest.raises(PerceptionError, match="non-finite"):
        fit_object(pts)
    with pytest.raises(PerceptionError, match=r"\(k, 3\)"):
        fit_object(np.zeros((10, 2)))
    assert fit_object(np.zeros((0, 3))).parts == []


def test_the_exponent_is_the_smallest_containing_shape_rounder_for_a_ball() -> None:
    rng = np.random.default_rng(11)
    d = rng.normal(size=(3000, 3))
    ball = d / np.linalg.norm(d, axis=1)[:, None] * 0.04 + [0.5, 0.0, 0.04]
    cube = _box_surface([0.08, 0.08, 0.08], [0.5, 0.0, 0.0], 3000, rng)
    cfg = FitConfig(extend_to_table=False, hidden_depth=False, max_parts=1)
    assert cfg.exponents == (1.0, 1.5, 2.0, 3.0, 4.0, 8.0)
    for pts, want in ((ball, 1.0), (cube, 8.0)):
        part = fit_object(pts, None, cfg).parts[0]
        assert part.shape.exponent == want
        # brute force: every candidate m scaled to contain the points is at least as large
        verts = hull_vertices(pts, cfg.slab)
        for m in cfg.exponents:
            trial = Superellipsoid(part.shape.center, part.shape.semi_axes, m, part.shape.rotation)
            grown = trial.volume() * float(trial.level(verts).max() * (1 + cfg.margin)) ** 3
            assert part.shape.volume() <= grown * (1 + 1e-6)


def _visible_half_ball(rng: np.random.Generator, n: int = 3000) -> tuple[np.ndarray, np.ndarray]:
    """A 4 cm ball resting on the table, seen from +x and 45 deg above: the points facing the camera."""
    d = rng.normal(size=(4 * n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    toward = np.array([1.0, 0.0, 1.0]) / np.sqrt(2.0)
    seen = d[d @ toward > 0.1][:n]
    return seen * 0.04 + [0.5, 0.0, 0.04], d * 0.04 + [0.5, 0.0, 0.04]


def test_a_ball_seen_from_one_side_is_filled_round_by_its_reflection() -> None:
    seen, whole = _visible_half_ball(np.random.default_rng(12))
    fit = fit_object(seen, np.array([-1.0, 0.0]), FitConfig())  # the camera looks along -x
    assert len(fit.parts) == 1 and fit.parts[0].shape.exponent <= 1.5  # round, not a prism
    assert np.all(_covered(fit, seen, 0.05) <= 1.0 + 1e-9)
    assert fit.parts[0].shape.contains(whole).mean() > 0.97  # the hidden back and bottom too
    assert fit.volume < 1.6 * 4 / 3 * np.pi * 0.04**3


def test_flying_pixels_get_thin_parts_of_their_own_and_stay_covered() -> None:
    rng = np.random.default_rng(13)
    core = _box_surface([0.08, 0.08, 0.12], [0.5, 0.0, 0.0], 4000, rng)
    streak = np.column_stack(  # a silhouette streak along the view, just beside the box's +y face
        [
            rng.uniform(0.46, 0.60, 60),
            np.full(60, 0.043) + rng.normal(0, 0.0005, 60),
            rng.uniform(0.01, 0.11, 60),
        ]
    )
    tails = fit_object(core, np.array([-1.0, 0.0]), FitConfig(tails=True), loose=streak)
    one = fit_object(core, np.array([-1.0, 0.0]), FitConfig(max_parts=1, tails=True), loose=streak)  # no room
    assert any(p.tail for p in tails.parts) and not any(p.tail for p in one.parts)
    assert tails.volume < one.volume
    everything = np.vstack([core, streak])
    assert np.all(_covered(tails, everything, 0.05) <= 1.0 + 1e-9)
    assert sum(p.points for p in tails.parts) == len(everything)
    # the core mask gives the same fit as the split arrays
    mask = np.r_[np.ones(len(core), bool), np.zeros(len(streak), bool)]
    same = fit_object(everything, np.array([-1.0, 0.0]), FitConfig(tails=True), core=mask)
    assert [p.shape.center.tolist() for p in same.parts] == [p.shape.center.tolist() for p in tails.parts]


def test_fitting_is_deterministic() -> None:
    rng = np.random.default_rng(14)
    pts = _box_surface([0.2, 0.1, 0.3], [0.5, 0.0, 0.0], 6000, rng, 0.4).astype(np.float32)
    loose = pts[:300] + np.float32(0.01)
    fits = [fit_object(pts, np.array([1.0, 0.2]), FitConfig(), loose=loose) for _ in range(3)]
    for f in fits[1:]:
        assert [p.shape.center.tolist() + p.shape.semi_axes.tolist() for p in f.parts] == [
            p.shape.center.tolist() + p.shape.semi_axes.tolist() for p in fits[0].parts
        ]


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_the_fit_arrays_are_those_of_the_plain_numpy_construction(dtype) -> None:
    """The compiled helpers of the fit's set-up (speed pass 4) give exactly what the numpy
    expressions they replace gave: the arranged array and its lowest z, the cut search's sample
    rows of [points, back] without the concatenation, a tree node's box from its sort orders."""
    from perception.cuts import box_volume
    from perception.hidden import arrange, sample_rows
    from perception.tree import Splitting, grow_tree

    rng = np.random.default_rng(3)
    pts = rng.normal(0.0, 0.1, (1000, 3)).astype(dtype)
    core = rng.random(1000) < 0.8
    loose = rng.normal(0.0, 0.1, (37, 3)).astype(dtype)
    allp, n_core, n_obs, zlow = arrange(pts, core, loose, 50)
    want = np.concatenate([pts[core], pts[~core], loose])
    assert (n_core, n_obs, allp.shape) == (int(core.sum()), 1037, (1087, 3)) and allp.dtype == dtype
    np.testing.assert_array_equal(allp[:n_obs], want)
    assert zlow == float(want[:, 2].min())
    back = rng.normal(0.0, 0.1, (20, 3))
    rows = rng.integers(0, len(allp) + len(back), 300)
    plain = np.concatenate([allp, back.astype(dtype)])[rows].astype(np.float64)
    np.testing.assert_array_equal(sample_rows(allp, back.astype(dtype), rows), plain)
    search = rng.normal(0.0, 0.1, (400, 3))
    root = grow_tree(search, Splitting(8, 6, 0.01, 0.02, 0.7))
    nodes = [root]
    while nodes:
        node = nodes.pop()
        lo, hi = node.local.min(axis=0), node.local.max(axis=0)
        assert node.box == box_volume(lo, hi, 0.01)
        nodes += node.children or []


@pytest.mark.parametrize("seed", range(5))
def test_the_compiled_tree_is_the_reference_tree(seed: int) -> None:
    """perception.cut_tree (the fit's compiled tree, speed pass 5) grows and routes exactly as
    perception.tree's Python reference: the same leaves in the same order, the same ids in each,
    the same root box; every point in exactly one leaf."""
    from perception.cut_tree import split_and_route
    from perception.hulls import footprint_yaw
    from perception.scaling import yawed
    from perception.tree import FOOTPRINT_CELL, Splitting, grow_tree, route

    rng = np.random.default_rng(seed)
    blobs = [
        _box_surface(rng.uniform(0.02, 0.2, 3), [*rng.uniform(-0.2, 0.2, 2), 0], 300, rng, rng.uniform(0, 3))
        for _ in range(rng.integers(1, 4))
    ]
    pts = np.vstack(blobs).astype(np.float32 if seed % 2 else np.float64)
    search = pts[rng.integers(0, len(pts), 500)].astype(np.float64)
    split = Splitting(8, [2, 3, 6, 4, 6][seed], 0.01, 0.02, 0.7)
    root = grow_tree(search, split)
    want = route(root, pts)
    yaw = footprint_yaw(search, FOOTPRINT_CELL)
    assert yaw == root.yaw
    args = (split.min_count, split.max_parts, split.floor, split.min_extent, split.split_ratio)
    grouped, bounds, box = split_and_route(yawed(search, yaw)[0], yaw, pts, *args)
    assert box == root.box and len(bounds) - 1 == len(want)
    for k, (_, ids) in enumerate(want):
        np.testing.assert_array_equal(grouped[bounds[k] : bounds[k + 1]], ids)
    assert sorted(grouped.tolist()) == list(range(len(pts)))


NEAR = np.column_stack([np.full(50, 0.25), np.linspace(-0.2, 0.1, 50)])  # a neighbour's side at x = 0.25


@pytest.mark.parametrize("near", [np.empty((0, 2)), NEAR])
@pytest.mark.parametrize("size", [(0.12, 0.05, 0.2), (0.12, 0.08, 0.003), (0.07, 0.07, 0.2)])
def test_the_compiled_leaf_shape_is_the_hull_and_best_shape_one(size, near) -> None:
    """perception.fit_kernels.fit_leaves' shape of a part is the one of the public steps it fuses:
    the slab hulls of its points and fill, the orientation (choose_yaw: the better of the search's
    and the footprint's yaws, or facing the neighbour within the tie), the smallest containing
    exponent, the scale with the margin; and it contains every point of the part with the margin."""
    from perception.fit_kernels import fit_leaves
    from perception.geometry import polygon_min_area_yaw
    from perception.hulls import hulls_and_footprint
    from perception.orientation import choose_yaw
    from perception.scaling import volume_factors

    rng = np.random.default_rng(5)
    pts = _box_surface(size, [0.1, -0.05, 0], 2000, rng, 0.4).astype(np.float32)
    fill = _box_surface(size, [0.1, -0.05, 0], 100, rng, 0.4)
    ids = np.arange(len(pts))
    exps = (1.0, 1.5, 2.0, 3.0, 4.0, 8.0)
    margin, yaw, tie = 0.05, 0.1, 0.05
    rows, counts = fit_leaves(
        pts, len(pts), ids, np.array([0, len(pts)]), fill, np.array([0, len(fill)]),
        np.ones(len(fill), dtype=bool), yaw, near, tie, 0.004, 0.001, 0.02, 0.005, np.asarray(exps),
        volume_factors(exps), margin, 1.25, 2,
    )  # fmt: skip
    verts, foot = hulls_and_footprint(pts, 0.004, ids=ids, extra=fill)
    chosen, mid, half, e, worst = choose_yaw(
        verts, yaw, polygon_min_area_yaw(foot), near, tie, 0.02, 0.005, np.asarray(exps), volume_factors(exps)
    )
    scale = max(worst * (1 + margin) * (1 + 1e-9), 1e-9)
    row = rows[0]
    assert counts[0].tolist() == [len(pts), len(fill)] and row[10] == len(verts)
    assert (row[0], int(row[7]), row[8]) == (chosen, e, scale)
    np.testing.assert_array_equal(row[1:4], mid)
    np.testing.assert_array_equal(row[4:7], np.maximum(half * scale, 0.005))
    c, s = np.cos(row[0]), np.sin(row[0])
    R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    shape = Superellipsoid(R @ row[1:4], row[4:7], exps[int(row[7])], R)
    assert np.all(shape.level(pts.astype(np.float64)) * (1 + margin) <= 1.0)


def _can(radius: float, height: float, n: int, rng: np.random.Generator) -> np.ndarray:
    a = rng.uniform(0, 2 * np.pi, n)
    z = rng.uniform(0, height, n)
    side = np.column_stack([radius * np.cos(a), radius * np.sin(a), z])
    r = radius * np.sqrt(rng.uniform(0, 1, n // 4))
    b = rng.uniform(0, 2 * np.pi, n // 4)
    top = np.column_stack([r * np.cos(b), r * np.sin(b), np.full(n // 4, height)])
    return np.concatenate([side, top])


@pytest.mark.parametrize("yaw_deg", [0.0, 20.0, 45.0, 70.0])
def test_a_can_faces_its_neighbour_and_a_box_keeps_its_own_yaw(yaw_deg) -> None:
    """Every square around a disc has the same area, so a can's box-like shape may come out turned
    anyhow, its corner 41 % of the radius further into the gap; given the neighbour's points, it
    faces the nearest: its reach towards the neighbour is its semi-axis. A box's yaw is kept."""
    rng = np.random.default_rng(21)
    a = np.radians(yaw_deg)
    d = np.array([np.cos(a), np.sin(a)])
    along = np.linspace(-0.15, 0.15, 41)  # one point straight across
    wall = 0.055 * d + along[:, None] * np.array([-d[1], d[0]])  # a flat side 2 cm beyond the can
    can = _can(0.035, 0.14, 3000, rng)
    fit = fit_object(can, None, FitConfig(extend_to_table=False, hidden_depth=False), near=wall)
    (part,) = fit.parts
    assert np.all(_covered(fit, can, 0.05) <= 1.0 + 1e-9)
    R, semi = part.shape.rotation, part.shape.semi_axes
    local = R[:2, :2].T @ d  # the direction to the neighbour in the shape's frame: along an axis
    assert min(abs(local[0]), abs(local[1])) < 0.03
    probe = part.shape.center[:2] + np.linspace(0.0, 0.06, 601)[:, None] * d
    inside = part.shape.contains(np.column_stack([probe, np.full(601, part.shape.center[2])]))
    assert (
        np.linspace(0.0, 0.06, 601)[inside].max() <= semi[:2].max() + 1e-3 < 0.055 - 0.01
    )  # the gap stays open
    box = _box_surface((0.16, 0.06, 0.1), [0, 0, 0], 3000, rng, 0.3)
    alone = fit_object(box, None, FitConfig(extend_to_table=False, hidden_depth=False))
    beside = fit_object(box, None, FitConfig(extend_to_table=False, hidden_depth=False), near=wall * 2.5)
    np.testing.assert_array_equal(alone.parts[0].shape.rotation, beside.parts[0].shape.rotation)


def test_the_table_exponents_take_the_same_levels_as_the_general_path() -> None:
    """The levels of the usual exponents (scaling's products in registers) are bit for bit those
    of the general path (taken when an exponent is off the table)."""
    from perception.scaling import part_levels

    rng = np.random.default_rng(2)
    verts = rng.normal(0, 0.1, (300, 3))
    usual = (1.0, 1.5, 2.0, 3.0, 4.0, 8.0)
    mid, half, worst = part_levels(verts, 0.3, 0.005, usual)
    mid2, half2, worst2 = part_levels(verts, 0.3, 0.005, (*usual, 2.5))
    np.testing.assert_array_equal(worst, worst2[:-1])
    np.testing.assert_array_equal(mid, mid2)


def test_take_core_is_the_gather_then_the_scatter() -> None:
    from perception.fit_kernels import take_core

    rng = np.random.default_rng(4)
    codes = rng.integers(0, 4, 1000).astype(np.uint8)
    for pixels in (rng.choice(1000, 300, replace=False), np.flatnonzero(codes == 2), np.arange(0)):
        want_codes = codes.copy()
        want = want_codes[pixels] == 2
        want_codes[pixels] = 7
        core, plain = take_core(codes, pixels.astype(np.intp), 2, 7)
        np.testing.assert_array_equal(core, want)
        np.testing.assert_array_equal(codes, want_codes)
        assert plain == (want.all() or not want.any())


def test_the_packed_sort_orders_sort_every_axis() -> None:
    """perception.cut_tree.sort_orders sorts each axis as argsort does (ties, negative zeros, keys
    equal but in their dropped low bits included)."""
    from perception.cut_tree import sort_orders

    rng = np.random.default_rng(8)
    local = rng.normal(0, 0.1, (800, 3))
    local[::5, 2] = 0.0
    local[1::9, 2] = -0.0
    local[::7, 0] = 0.25 + np.arange(len(local[::7])) * 2.0**-50  # differ in the low bits only
    local[2::7, 1] = -local[2::7, 1]
    for pts in (local, local[:1], local[:2], local[::-1].copy()):
        orders = sort_orders(pts)
        for d in range(3):
            assert sorted(orders[d].tolist()) == list(range(len(pts)))
            np.testing.assert_array_equal(pts[orders[d], d], np.sort(pts[:, d]))


def _ring_can(radius: float, height: float) -> np.ndarray:
    a = np.linspace(0, 2 * np.pi, 64, endpoint=False)
    ring = np.column_stack([radius * np.cos(a), radius * np.sin(a)])
    return np.concatenate(
        [np.column_stack([ring, np.zeros(64)]), np.column_stack([ring, np.full(64, height)])]
    )


def _wall(angle: float, distance: float) -> np.ndarray:
    d = np.array([np.cos(angle), np.sin(angle)])
    return distance * d + np.linspace(-0.05, 0.05, 101)[:, None] * np.array([-d[1], d[0]])


def test_the_clearance_is_the_gap_along_the_ray_to_the_footprint() -> None:
    """perception.orientation.clearance against a bisection along each point's ray for the
    footprint superellipse's boundary (its implicit value only), capped at CLEARANCE_CAP."""
    from perception.orientation import CLEARANCE_CAP, clearance

    rng = np.random.default_rng(8)
    for _ in range(30):
        yaw, m = rng.uniform(-np.pi, np.pi), rng.choice([1.0, 1.5, 2.0, 3.0, 4.0, 8.0])
        mid, axes = rng.uniform(-0.05, 0.05, 3), rng.uniform(0.01, 0.08, 3)
        pts = rng.uniform(-0.15, 0.15, (20, 2))
        c, s = np.cos(yaw), np.sin(yaw)
        centre = np.array([c * mid[0] - s * mid[1], s * mid[0] + c * mid[1]])
        gaps = []
        for p in pts:
            d = p - centre
            r = float(np.hypot(*d))
            u = np.array([c * d[0] + s * d[1], -s * d[0] + c * d[1]]) / r  # the ray in the shape's frame
            lo, hi = 0.0, 1.0
            for _ in range(80):  # the boundary's distance along the ray: value 1
                t = 0.5 * (lo + hi)
                inside = np.sum(np.abs(t * u / axes[:2]) ** (2 * m)) <= 1.0
                lo, hi = (t, hi) if inside else (lo, t)
            gaps.append(r - lo)
        want = min(min(gaps), CLEARANCE_CAP)
        assert clearance(pts, yaw, mid, axes[:2], m) == pytest.approx(want, abs=1e-9)


def test_a_can_between_two_neighbours_keeps_the_yaw_with_the_wider_gap() -> None:
    """A can with a neighbour's side 2 cm beyond it straight ahead (the nearest point) and another
    2.1 cm beyond at 50 degrees: facing the nearest turns a corner of its box-like shape towards
    the other (6.7 mm left); the search's yaw of 25 degrees leaves 8.8 mm to both, and is kept."""
    from perception.orientation import choose_yaw, clearance
    from perception.scaling import best_shape_kernel, volume_factors

    exps = np.array([1.0, 1.5, 2.0, 3.0, 4.0, 8.0])
    factors = volume_factors(tuple(exps.tolist()))
    verts = _ring_can(0.035, 0.14)
    near = np.concatenate([_wall(0.0, 0.055), _wall(np.radians(50), 0.056)])
    yaw = np.radians(25)
    chosen, mid, half, e, worst = choose_yaw(verts, yaw, yaw, near, 0.3, 0.02, 0.005, exps, factors)
    assert chosen == yaw
    _, mid0, half0, e0, worst0, _ = best_shape_kernel(verts, np.array([0.0]), 0.005, exps, factors)
    kept = clearance(near, chosen, mid, half[:2] * worst, exps[e])
    facing = clearance(near, 0.0, mid0, half0[:2] * worst0, exps[e0])
    assert kept > facing + 0.0015
