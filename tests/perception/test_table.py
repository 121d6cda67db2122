"""Table detection on a rendered two-plane scene (floor and table): plane search, refinement,
the choice of the supporting plane, the slab, and the region's inlier mask."""

from __future__ import annotations

import numpy as np

from perception.cloud import pixel_points, rays, valid_mask
from perception.frames import Intrinsics
from perception.table import Plane, TableConfig, find_table, plane_inliers, ransac_planes, refine_plane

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
    offsets = sorted(round(p.offset, 2) for p, _ in planes)
    assert offsets[:2] == [0.6, 1.3]
    assert sum(c for _, c in planes) <= len(pts)  # each point counted for one plane only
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


def test_plane_inliers_are_the_height_grid_band_on_every_gth_pixel() -> None:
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
        got = plane_inliers(noisy, valid, fu, fv, g, plane, 0.01)
        assert got.dtype == np.uint8 and np.array_equal(got.view(bool), want)
        assert 0 < want.sum() < want.size
