"""Plane geometry helpers: convex hull, point-in-hull with a margin, centroid."""

from __future__ import annotations

import numpy as np
from scipy.spatial import ConvexHull

from perception.geometry import centroid, convex_hull, in_convex_hull


def test_convex_hull_matches_scipy_and_is_counter_clockwise() -> None:
    rng = np.random.default_rng(0)
    for n in (3, 10, 500, 4000):
        xy = rng.normal(size=(n, 2)) * [1.0, 0.3]
        hull = convex_hull(xy)
        ref = xy[ConvexHull(xy).vertices]
        assert {tuple(p) for p in hull} == {tuple(p) for p in ref}
        area = np.sum(hull[:, 0] * np.roll(hull[:, 1], -1) - np.roll(hull[:, 0], -1) * hull[:, 1])
        assert area > 0
    grid = np.stack(np.meshgrid(np.arange(5.0), np.arange(4.0)), -1).reshape(
        -1, 2
    )  # collinear points dropped
    assert {tuple(p) for p in convex_hull(grid)} == {(0, 0), (4, 0), (4, 3), (0, 3)}


def test_in_convex_hull_with_a_margin() -> None:
    square = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    pts = np.array([[0.5, 0.5], [1.05, 0.5], [1.2, 0.5], [0.5, -0.04], [-0.5, -0.5]], dtype=np.float32)
    assert in_convex_hull(square, pts).tolist() == [True, False, False, False, False]
    assert in_convex_hull(square, pts, 0.1).tolist() == [True, True, False, True, False]
    assert not in_convex_hull(square[:2], pts).any()  # a degenerate hull contains nothing


def test_centroid_in_float64() -> None:
    pts = (np.random.default_rng(1).normal(size=(10000, 3)) + [1e3, 0, 0]).astype(np.float32)
    assert np.allclose(centroid(pts), pts.astype(np.float64).mean(axis=0), rtol=0, atol=1e-9)


def test_polygon_min_area_yaw_matches_opencv() -> None:
    import cv2

    from perception.geometry import polygon_min_area_yaw

    rng = np.random.default_rng(3)
    for _ in range(20):
        xy = rng.normal(0, 1, (200, 2)) * rng.uniform(0.2, 1.0, 2) @ np.linalg.qr(rng.normal(size=(2, 2)))[0]
        hull = convex_hull(xy)
        yaw = polygon_min_area_yaw(hull)
        c, s = np.cos(yaw), np.sin(yaw)
        u, v = xy @ [c, s], xy @ [-s, c]
        area = np.ptp(u) * np.ptp(v)
        (_, _), (w, h), _ = cv2.minAreaRect(xy.astype(np.float32))
        assert area <= w * h * (1 + 1e-4)
