"""Table detection on a rendered two-plane scene (floor and table): plane search, refinement,
the choice of the supporting plane, the slab, and the region's inlier mask."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from perception.cloud import pixel_points, rays, valid_mask
from perception.frames import Intrinsics
from perception.ransac import ransac_planes
from perception.table import Plane, TableConfig, find_table, refine_plane
from perception.table_region import ON, plane_sides

INTR = Intrinsics(160, 120, 120.0, 120.0, 79.5, 59.5, 1000.0)


def _depth_of_planes(planes: list[tuple[np.ndarray, float, np.ndarray]]) -> np.ndarray:
    """Per pixel, the depth of the nearest plane (camera frame ``n . p + d = 0``) inside its column range."""
    u = (np.arange(INTR.width) - INTR.cx) / INTR.fx
    v = (np.arange(INTR.height) - INTR.cy) / INTR.fy
    rays = np.stack(np.broadcast_arrays(u[None, :], v[:, None], 1.0), -1)
    depth = np.full((INTR.height, INTR.width), np.inf)
    for n, d, cols in planes:
        t = -d / (rays @ n)
        t[:, ~cols] = np.inf
        depth = np.where((t > 0) & (t < depth), t, depth)
    return np.where(np.isfinite(depth), depth, 0.0).astype(np.float32)


def _scene() -> tuple[np.ndarray, np.ndarray, float]:
    tilt = np.radians(50)
    up = np.array([0.0, -np.sin(tilt), -np.cos(tilt)])  # the camera looks down 50 deg
    cols = np.zeros(INTR.width, dtype=bool)
    cols[40:120] = True  # the table covers the middle of the image; the floor is seen beside it
    z = _depth_of_planes([(up, 0.6, cols), (up, 1.3, np.ones(INTR.width, dtype=bool))])
    return z, up, 0.6


def test_ransac_finds_both_planes_and_refinement_is_exact() -> None:
    z, up, height = _scene()
    valid = valid_mask(z, 0.15, 3.0)
    rows, cols = np.nonzero(valid[::3, ::3])
    pts = pixel_points(z, rows * 3, cols * 3, INTR)
    planes = ransac_planes(pts, up, 45.0, 0.01, 128, 30, 3, np.random.default_rng(0))
    offsets = sorted(round(o, 2) for _, o, _ in planes)
    assert offsets[:2] == [0.6, 1.3]
    assert sum(c for _, _, c in planes) <= len(pts)  # each point counted for one plane only
    rough = Plane(up + [0.01, 0.0, 0.0], 0.605)
    rough = Plane(rough.normal / np.linalg.norm(rough.normal), rough.offset)
    fine = refine_plane(z, valid, INTR, 1, 2, rough, 0.02)
    assert np.allclose(fine.normal, up, atol=1e-5) and abs(fine.offset - height) < 1e-5


def test_the_table_is_the_highest_supported_plane() -> None:
    z, up, height = _scene()
    table = find_table(z, valid_mask(z, 0.15, 3.0), INTR, 1, None, TableConfig())
    assert abs(table.plane.offset - height) < 1e-4 and table.plane.normal @ up > 0.9999
    assert table.candidates == 2 and table.slab.exponent == 2.0
    assert abs(table.slab.center[2] + 0.1) < 1e-9  # slab centre 0.1 m below the top


def test_the_plane_band_is_the_height_grid_band_on_every_gth_pixel() -> None:
    """The compiled inlier mask of the table region is the float32 height test, pixel for pixel."""
    z, up, height = _scene()
    valid = valid_mask(z, 0.15, 3.0)
    fu, fv = rays(INTR)
    rng = np.random.default_rng(3)
    noisy = (z + rng.normal(0.0, 0.004, z.shape)).astype(np.float32)  # many pixels near the band's edge
    plane = Plane(up, height)
    for g in (1, 2, 3):
        heights = plane.height_grid(noisy[::g, ::g], fu[::g], fv[::g])
        want = valid[::g, ::g] & (np.abs(heights) < np.float32(0.01))
        got = plane_sides(noisy, valid, fu, fv, g, plane.normal, plane.offset, 0.01)
        assert got.dtype == np.uint8 and np.array_equal(got == ON, want)
        assert 0 < want.sum() < want.size


def test_the_table_region_joins_patches_split_by_what_stands_on_it() -> None:
    """perception.table_region: floor patches on both sides of a heap (ON, parted by ABOVE pixels)
    are one region; a coplanar patch reached only across BELOW (the floor past the table's edge)
    or across EDGE (an occluding edge), or a speck under 2 % of the largest patch, is not."""
    from perception.table_region import ABOVE, BELOW, EDGE, ON, table_region

    sides = np.full((60, 100), BELOW, dtype=np.uint8)
    sides[:, :40] = ON  # the largest patch
    sides[:, 40:50] = ABOVE  # a heap standing on the plane
    sides[:, 50:75] = ON  # the floor beyond the heap
    sides[:, 85:] = ON  # a coplanar surface past a drop (columns 75-84 stay BELOW)
    region, area = table_region(sides)
    assert region[:, :40].all() and region[:, 50:75].all() and not region[:, 85:].any()
    assert area == 60 * 65
    sides[:, 75:85] = EDGE
    assert table_region(sides)[1] == 60 * 65
    sides[:, 75:85] = ABOVE
    assert table_region(sides)[1] == 60 * 80
    speck = np.full((60, 100), ABOVE, dtype=np.uint8)
    speck[:, :50] = ON
    speck[10, 80] = speck[10, 81] = ON  # 2 pixels, under 2 % of 3000
    region, area = table_region(speck)
    assert region[:, :50].all() and not region[10, 80] and area == 3000
    assert table_region(np.full((5, 5), ABOVE, dtype=np.uint8))[1] == 0


def test_a_bins_floor_seen_around_the_heap_is_support() -> None:
    """On the shared gqcnn-bin frames the heap parts the bin floor into two or three patches: every
    patch is support (it was only the largest: the rest became objects, fused with the walls)."""
    from perception.frames import open_dataset
    from perception.perceive import Perceiver
    from perception.workspace import BAND, SLAB, SUPPORT

    root = Path(__file__).resolve().parents[3] / "shared" / "data" / "gqcnn-bin"
    if not root.is_dir():
        pytest.skip(f"{root} (the shared real frames) is absent")
    perceiver = Perceiver()
    for frame in open_dataset(root).frames():
        r = perceiver.perceive(frame)
        g = r.grid
        assert g is not None and r.plane is not None and not r.warnings
        h = r.plane.height_grid(g.depth, *rays(g.intrinsics, g.stride))
        floor = g.valid & (np.abs(h) < 0.005)
        codes = g.codes
        on_support = np.isin(codes, [SUPPORT, SLAB, BAND])
        assert on_support[floor].mean() > 0.97, frame.name


def test_patches_join_across_a_continuous_surface_not_across_an_occluding_edge() -> None:
    """perception.table_region.mark_edges marks the pixels above the plane at a depth jump EDGE,
    and the region does not cross them: a camera 1 m above the table, a 10 cm block parting the
    table (its outline is a jump: two patches stay apart), then a ridge rising smoothly out of
    the table and back (a bin's wall: one region)."""
    from perception.table_region import ABOVE, EDGE, ON, mark_edges, plane_sides, table_region

    intr = Intrinsics(100, 60, 100.0, 100.0, 49.5, 29.5, 1000.0)
    fu, fv = rays(intr)
    plane = Plane(np.array([0.0, 0.0, -1.0]), 1.0)  # the table at depth 1 m, the camera above it
    z = np.ones((60, 100), dtype=np.float32)
    z[:, 40:60] = 0.9  # a block
    valid = np.ones(z.shape, dtype=bool)
    sides = plane_sides(z, valid, fu, fv, 1, plane.normal, plane.offset, 0.01)
    mark_edges(sides, z, valid, 1)
    assert (sides[:, 40] == EDGE).all() and (sides[:, 50] == ABOVE).all() and (sides[:, 20] == ON).all()
    region, area = table_region(plane_sides(z, valid, fu, fv, 1, plane.normal, plane.offset, 0.01), z, valid)
    assert region[:, :40].all() and not region[:, 60:].any() and area == 60 * 40
    ridge = np.ones((60, 100), dtype=np.float32)
    ridge[:, 40:60] -= (10 - np.abs(np.arange(40, 60) - 49.5)).astype(np.float32) * 0.01  # 1 cm a column
    region, area = table_region(
        plane_sides(ridge, valid, fu, fv, 1, plane.normal, plane.offset, 0.01), ridge, valid
    )
    assert area > 60 * 80 and region[:, :40].all() and region[:, 61:].all()


def test_the_support_is_a_quarter_of_the_best_plane_that_holds_something() -> None:
    """perception.support.choose: a bin's floor holding the heap is the support although the
    empty room floor around the bin has five times its inliers; a box's top holding a cup is not,
    beside a table holding objects with ten times its inliers; with nothing held anywhere the
    largest plane's quarter rule stands (the higher small plane loses)."""
    from perception.support import Candidate, SupportConfig, choose

    up = np.array([0.0, 0.0, -1.0])

    def cand(offset: float, inliers: int, standing: int) -> Candidate:
        return Candidate(up, offset, inliers, 0, standing, 0.0)

    cfg = SupportConfig()
    room, bin_floor = cand(1.6, 2500, 0), cand(0.9, 500, 300)
    assert choose([room, bin_floor], True, cfg).index == 1
    table, box_top = cand(1.0, 3000, 400), cand(0.8, 300, 20)
    assert choose([table, box_top], True, cfg).index == 0
    floor, seat = cand(1.6, 3000, 0), cand(1.1, 500, 0)  # nothing stands on either
    assert choose([floor, seat], True, cfg).index == 0
