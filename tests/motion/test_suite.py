"""The random scene suite: seeded, valid (start and targets clear, a free path exists), of every
kind, and written as scene files that load back."""

from __future__ import annotations

import numpy as np
import pytest

from motion.avoidance import Obstacle
from motion.scenes.scene import load_scene, parse_scene, scene_to_dict
from motion.superellipsoid import Superellipsoid
from pipeline.evaluation.suite import CLEARANCE, KINDS, frame, free_path_exists, random_scene, write_suite


@pytest.fixture(scope="module")
def scenes():
    return {kind: random_scene(7, i, kind) for i, kind in enumerate(KINDS)}


def test_seeded_and_reproducible() -> None:
    a, b = random_scene(1, 3), random_scene(1, 3)
    assert scene_to_dict(a) == scene_to_dict(b)
    assert scene_to_dict(random_scene(1, 4)) != scene_to_dict(a)
    assert a.name == "random_1_003_corridor"  # kinds taken in turn


def test_every_kind_valid_and_round_trips(scenes) -> None:
    for kind, scene in scenes.items():
        shapes = [so.obstacle.shape for so in scene.obstacles]
        targets = [scene.target] + [t for _, t in scene.target_changes]
        for s in shapes:
            assert s.level(scene.start) >= CLEARANCE - 1e-6, kind
            assert all(s.level(t) >= CLEARANCE - 1e-6 for t in targets), kind
        assert all(free_path_exists(shapes, scene.start, t) for t in targets), kind
        again = parse_scene(scene_to_dict(scene), kind)
        assert [so.obstacle.id for so in again.obstacles] == [so.obstacle.id for so in scene.obstacles]
        for a, b in zip(again.obstacles, scene.obstacles):
            assert a.appear_at == b.appear_at
            np.testing.assert_allclose(a.obstacle.shape.rotation, b.obstacle.shape.rotation, atol=1e-12)
            np.testing.assert_allclose(a.obstacle.shape.semi_axes, b.obstacle.shape.semi_axes)
        assert 0.5 <= np.linalg.norm(scene.target - scene.start) <= 1.1


def test_kind_contents(scenes) -> None:
    clutter = scenes["clutter"]
    assert 1 <= len(clutter.obstacles) <= 12
    assert any(so.appear_at > 0 for so in scenes["appear"].obstacles)
    assert len(scenes["retarget"].target_changes) == 1
    # traps: the straight line from start to target runs into an obstacle
    for kind in ("cup", "wall"):
        s = scenes[kind]
        line = s.start + np.linspace(0, 1, 400)[:, None] * (s.target - s.start)
        assert any(np.any(so.obstacle.shape.level(line) < 1.0) for so in s.obstacles), kind
    exponents = {
        so.obstacle.shape.exponent for k in ("clutter", "appear", "retarget") for so in scenes[k].obstacles
    }
    assert len(exponents) >= 2


def test_free_path_check() -> None:
    goal = np.array([0.0, 0.0, 0.0])
    start = np.array([0.5, 0.0, 0.0])
    assert free_path_exists([], start, goal)
    # a closed box of six plates around the goal
    R = frame(np.array([1.0, 0.0, 0.0]))
    plates = []
    for axis in range(3):
        for sign in (-1, 1):
            c = np.zeros(3)
            c[axis] = sign * 0.12
            half = np.full(3, 0.14)
            half[axis] = 0.02
            plates.append(Superellipsoid(c, half, 4.0, R @ R.T))
    assert not free_path_exists(plates, start, goal)
    assert free_path_exists(plates[:-1], start, goal)  # one plate removed: open


def test_write_suite(tmp_path) -> None:
    paths = write_suite(tmp_path, 3, seed=5)
    assert [p.name for p in paths] == [
        "random_5_000_clutter.json",
        "random_5_001_cup.json",
        "random_5_002_wall.json",
    ]
    for p in paths:
        scene = load_scene(p)
        assert scene.space == "task" and scene.obstacles
        assert all(isinstance(so.obstacle, Obstacle) for so in scene.obstacles)


def test_every_seed_gives_valid_walls(tmp_path) -> None:
    """Narrow box walls with a wide hole once produced a negative semi-axis for some seeds."""
    for seed in (1, 3, 7):
        assert len(write_suite(tmp_path / str(seed), 12, seed=seed)) == 12
