"""The free table the camera saw and the obstacles take (perception.free_space): the samples lie on
the rays at the heights asked, an obstacle over everything takes all of them, and a crowded
synthetic table gives away little of its free table."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from motion.superellipsoid import Superellipsoid
from perception.free_space import seen_free_points, seen_free_taken
from perception.perceive import perceive_frame
from perception.scene_kinds import make


def test_the_samples_lie_on_the_rays_at_the_heights_asked() -> None:
    r = make("crowded", noise=None)
    res = perceive_frame(r.frame)
    cam = res.T_base_camera[:3, 3]
    for h in (0.01, 0.04):
        pts = seen_free_points(res, h, step=16)
        assert len(pts) > 1000
        local = (pts - cam) @ res.T_base_camera[:3, :3]  # camera frame
        assert np.allclose(local @ res.plane.normal + res.plane.offset, h, atol=1e-9)
        # in front of an observed support point along its ray: further out along the same ray
        # the depth image holds the point the ray was built from
        g = res.grid
        u = g.intrinsics.fx * local[:, 0] / local[:, 2] + g.intrinsics.cx
        v = g.intrinsics.fy * local[:, 1] / local[:, 2] + g.intrinsics.cy
        z = g.depth[np.round(v).astype(int), np.round(u).astype(int)]
        assert np.all(local[:, 2] < z)  # each sample is nearer the camera than its table point


def test_an_obstacle_over_everything_takes_every_sample_and_none_takes_none() -> None:
    r = make("crowded", noise=None)
    res = perceive_frame(r.frame)
    everything = replace(res.objects[0], shape=Superellipsoid(np.zeros(3), np.full(3, 10.0)))
    assert seen_free_taken(replace(res, objects=[everything], noise=[])).taken == [1.0, 1.0, 1.0]
    assert seen_free_taken(replace(res, objects=[], noise=[])).taken == [0.0, 0.0, 0.0]
    assert seen_free_taken(replace(res, plane=None)).samples == [0, 0, 0]


def test_a_crowded_table_gives_away_little_of_its_free_table() -> None:
    """The crowded kind (2 cm gaps, a ball, cans, boxes), exact depth and the sensor model: at most
    3 % of the seen-through points 1-4 cm above the table inside an obstacle (measured 0.4-1.0 %)."""
    for noise in (None, "sensor"):
        r = make("crowded") if noise else make("crowded", noise=None)
        s = seen_free_taken(perceive_frame(r.frame))
        assert min(s.samples) > 40_000 and max(s.taken) <= 0.03, s
