"""C-space mapping of the planar arm: fitted ellipses contain every colliding configuration."""

from __future__ import annotations

import numpy as np
import pytest

from motion.robot.cspace import (
    TaskObstacle,
    enclosing_ellipse,
    fit_cspace_obstacles,
    load_task_obstacles,
    motion_bound,
    sidecar_path,
)
from motion.robot.model import RobotError, load_robot
from motion.scenes.scene import load_scene
from motion.superellipsoid import Superellipsoid

SCENE = __import__("pathlib").Path(__file__).resolve().parents[2] / "data" / "scenes" / "cspace_planar.json"


@pytest.fixture(scope="module")
def planar():
    return load_robot("planar2")


def test_enclosing_ellipse_contains_all_points_and_is_tight():
    rng = np.random.default_rng(0)
    pts = rng.normal(size=(500, 2)) @ np.array([[2.0, 0.0], [1.0, 0.3]])
    e = enclosing_ellipse(pts)
    assert np.all(e.level(pts) <= 1.0)
    assert np.max(e.level(pts)) > 0.999  # touches the farthest point
    assert e.dim == 2 and np.allclose(e.rotation.T @ e.rotation, np.eye(2))


def test_motion_bound_of_the_planar_arm(planar):
    assert np.allclose(motion_bound(planar), [0.5 + 0.4 + 0.02, 0.4 + 0.02])


def test_fitted_regions_contain_every_colliding_configuration(planar):
    disc = TaskObstacle("disc", Superellipsoid(np.array([0.6, 0.42]), np.array([0.07, 0.07])))
    (region,) = fit_cspace_obstacles(planar, [disc], resolution=61)
    assert np.all(region.shape.level(region.samples) <= 1.0)
    # dense random check, independent of the grid: every truly colliding q is inside the ellipse
    rng = np.random.default_rng(1)
    qs = rng.uniform(planar.lower, planar.upper, size=(20000, 2))
    colliding = np.array([planar.link_clearance(q, [disc.shape]).min() <= 0.0 for q in qs])
    assert colliding.sum() > 50
    assert np.all(region.shape.level(qs[colliding]) <= 1.0)


def test_scene_obstacles_match_its_task_space_obstacles(planar):
    scene = load_scene(SCENE)
    task = load_task_obstacles(sidecar_path(SCENE))
    assert scene.space == "joint" and scene.robot.model == task.robot == "planar2"
    regions = fit_cspace_obstacles(planar, task.obstacles, task.resolution)
    assert [r.id for r in regions] == [so.obstacle.id for so in scene.obstacles]
    for r, so in zip(regions, scene.obstacles):
        assert np.all(so.obstacle.shape.level(r.samples) <= 1.0 + 1e-9)


def test_bad_sidecar_is_a_clear_error(tmp_path):
    bad = tmp_path / "x.obstacles.json"
    bad.write_text('{"robot": "planar2", "obstacles": [{"center": [0, 0]}]}')
    with pytest.raises(RobotError, match=r"obstacles\[0\]: missing key 'semi_axes'"):
        load_task_obstacles(bad)
