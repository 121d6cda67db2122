"""Depth to points: the one-pass point kernel against the organised grid, and the visibility test."""

from __future__ import annotations

import numpy as np

from perception.cloud import backproject, flat_points, grid_depth, seen_through
from perception.frames import Intrinsics
from perception.geometry import transform

INTR = Intrinsics(64, 48, 50.0, 52.0, 31.5, 23.0, 1000.0)


def test_flat_points_are_the_grid_points_in_any_frame() -> None:
    rng = np.random.default_rng(0)
    depth = rng.uniform(0.3, 2.0, (48, 64)).astype(np.float32)
    T = np.eye(4)
    c, s = np.cos(0.7), np.sin(0.7)
    T[:3, :3] = np.array([[1, 0, 0], [0, c, -s], [0, s, c]]) @ np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    T[:3, 3] = [0.1, -0.2, 0.7]
    for stride in (1, 2):
        z = grid_depth(depth, stride)
        assert z.flags.c_contiguous
        flat = rng.choice(z.size, 200, replace=False)
        grid = backproject(z, INTR, stride).reshape(-1, 3)[flat]
        assert np.allclose(flat_points(z, flat, INTR, stride), grid, atol=1e-6)
        assert np.allclose(
            flat_points(z, flat, INTR, stride, T), transform(T, grid.astype(np.float64)), atol=1e-6
        )


def test_seen_through_is_free_space_in_front_of_the_measured_depth() -> None:
    z = np.full((48, 64), 1.0, dtype=np.float32)
    valid = np.ones_like(z, dtype=bool)
    valid[:, :10] = False
    on_axis = lambda d, u=31.5: np.array([[(u - INTR.cx) / INTR.fx * d, 0.0, d]])
    assert seen_through(on_axis(0.5), np.eye(4), INTR, 1, z, valid)[0]  # in front: the camera saw through it
    assert seen_through(on_axis(0.998), np.eye(4), INTR, 1, z, valid)[0]  # on the surface (within 5 mm + 1 %)
    assert not seen_through(on_axis(1.2), np.eye(4), INTR, 1, z, valid)[0]  # behind: hidden
    assert not seen_through(on_axis(0.5, u=3.0), np.eye(4), INTR, 1, z, valid)[0]  # no reading there: unknown
    assert not seen_through(
        np.array([[5.0, 0.0, 1.0], [0.0, 0.0, -1.0]]), np.eye(4), INTR, 1, z, valid
    ).any()  # out of view
