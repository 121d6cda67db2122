"""Generator events and errors, one behaviour each."""

import numpy as np
import pytest

from motion.avoidance import Obstacle
from motion.generator import Dynamics, Generator, GeneratorError, GeneratorOptions
from motion.superellipsoid import Superellipsoid

SPHERE = Obstacle("s", Superellipsoid([0.5, 0.02, 0.0], [0.15, 0.15, 0.15]))


def test_start_or_target_inside_an_obstacle_is_refused_naming_it():
    with pytest.raises(GeneratorError, match="start .* obstacle 's'"):
        Generator([0.5, 0, 0], [1, 0, 0], [SPHERE])
    with pytest.raises(GeneratorError, match="target .* obstacle 's'"):
        Generator([0, 0, 0], [0.55, 0, 0], [SPHERE])


def test_set_obstacles_diffs_by_id_and_refuses_a_set_containing_the_position():
    gen = Generator([0, 0, 0], [1, 0, 0], [SPHERE])
    moved = Obstacle("s", Superellipsoid([0.5, 0.3, 0.0], [0.15, 0.15, 0.15]))
    new = Obstacle("n", Superellipsoid([0.5, -0.4, 0.0], [0.1, 0.1, 0.1]))
    assert gen.set_obstacles([moved, new]) == {"added": ["n"], "removed": [], "moved": ["s"]}
    assert gen.set_obstacles([new]) == {"added": [], "removed": ["s"], "moved": []}
    swallowing = Obstacle("big", Superellipsoid([0, 0, 0], [0.3, 0.3, 0.3]))
    with pytest.raises(GeneratorError, match="current position .* obstacle 'big'"):
        gen.set_obstacles([new, swallowing])
    assert [o.id for o in gen.obstacles] == ["n"]  # a refused set changes nothing


def test_obstacles_left_behind_are_deactivated_and_the_target_reached():
    gen = Generator([0, 0, 0], [1, 0, 0], [SPHERE], options=GeneratorOptions(escape=False))
    gen.run(60_000, record=False)
    assert gen.counters["deactivations"] >= 1 and not gen.active["s"]
    assert gen.distance_to_target() < 0.005


def test_fade_reaches_the_target_without_penetration():
    gen = Generator(
        [0, 0, 0], [1, 0, 0], [SPHERE], options=GeneratorOptions(deactivation="fade", escape=False)
    )
    positions, _ = gen.run(60_000)
    assert SPHERE.shape.level(positions).min() > 1.0
    assert gen.distance_to_target() < 0.005


def test_deactivation_off_keeps_every_term():
    gen = Generator(
        [0, 0, 0], [1, 0, 0], [SPHERE], options=GeneratorOptions(deactivation="off", escape=False)
    )
    gen.run(20_000, record=False)
    assert gen.active["s"] and gen.counters["deactivations"] == 0


def test_set_target_reactivates_and_changes_the_goal():
    gen = Generator([0, 0, 0], [1, 0, 0], [SPHERE])
    gen.run(5_000, record=False)
    gen.set_target([0, 1, 0])
    assert gen.active["s"] and np.allclose(gen.target, [0, 1, 0])
    gen.run(80_000, record=False)
    assert gen.distance_to_target() < 0.005


def test_set_state_continues_from_a_measured_state():
    gen = Generator([0, 0, 0], [1, 0, 0], [SPHERE])
    gen.set_state([0.1, 0.1, 0.0], [0.0, 0.0, 0.0])
    gen.step()
    assert np.linalg.norm(gen.position - [0.1, 0.1, 0.0]) < 1e-3
    with pytest.raises(GeneratorError, match="obstacle 's'"):
        gen.set_state([0.5, 0.0, 0.0])


def test_a_very_coarse_step_is_subdivided_not_crossed():
    """At dt = 0.1 s the nominal step would jump through the sphere; the integrator subdivides."""
    wall = Obstacle("w", Superellipsoid([0.5, 0.0, 0.0], [0.05, 0.4, 0.4], 2.0), gain=0.001)
    gen = Generator([0, 0, 0], [1, 0, 0], [wall], dynamics=Dynamics(alpha=2.0, beta=20.0), dt=0.1)
    positions, _ = gen.run(300)
    assert wall.shape.level(positions).min() > 1.0
    assert gen.counters["subdivisions"] > 0


def test_set_obstacles_keeps_the_activation_of_unchanged_obstacles():
    gen = Generator([0, 0, 0], [1, 0, 0], [SPHERE], options=GeneratorOptions(escape=False))
    gen.run(60_000, record=False)
    assert not gen.active["s"]  # left behind
    far = Obstacle("far", Superellipsoid([0.0, 2.0, 0.0], [0.1, 0.1, 0.1]))
    same = Obstacle("s", Superellipsoid([0.5, 0.02, 0.0], [0.15, 0.15, 0.15]))
    assert gen.set_obstacles([same, far]) == {"added": ["far"], "removed": [], "moved": []}
    assert not gen.active["s"] and gen.active["far"]
    assert gen.min_levels()["s"] > 1.0 and np.isfinite(gen.min_levels()["far"])
