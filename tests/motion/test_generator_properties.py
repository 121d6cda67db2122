"""Property tests over random scenes: the generated motion (recorded positions and the segments
between them) never enters an obstacle, with or without events, at 1 ms and 10 ms steps; with no
events the Lyapunov function never increases."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from random_scenes import free_point, random_obstacles

from motion.generator import Generator, GeneratorError, GeneratorOptions
from motion.roadmap import segments_free

SETTINGS = settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def assert_outside(obstacles, positions):
    """Every recorded position and every segment between consecutive ones outside every obstacle
    (the segments by the exact convex minimum of motion.roadmap.segments_free)."""
    for o in obstacles:
        levels = o.shape.level(positions)
        assert levels.min() > 1.0, f"entered obstacle {o.id}: level {levels.min()}"
    if obstacles and len(positions) > 1:
        free = segments_free([o.shape for o in obstacles], positions[:-1], positions[1:], 1.0)
        assert free.all(), f"segment {np.flatnonzero(~free)[0]} crosses an obstacle"


@pytest.mark.parametrize("dt", [0.001, 0.01])
@SETTINGS
@given(seed=st.integers(0, 2**32 - 1), k=st.integers(1, 8))
def test_never_enters_an_obstacle(dt, seed, k):
    rng = np.random.default_rng(seed)
    obstacles = random_obstacles(rng, k)
    start, target = free_point(rng, obstacles), free_point(rng, obstacles)
    gen = Generator(start, target, obstacles, dt=dt)
    positions, _ = gen.run(int(round(8.0 / dt)))
    assert_outside(obstacles, positions)
    assert np.all(np.isfinite(positions))


@pytest.mark.parametrize("dt", [0.001, 0.01])
@settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**32 - 1), k=st.integers(1, 8))
def test_never_enters_an_obstacle_with_events(dt, seed, k):
    """Obstacles appear and vanish and the target moves mid-run; inserted obstacles that would
    contain the current position or the target are refused with an error, never applied."""
    rng = np.random.default_rng(seed)
    obstacles = random_obstacles(rng, k + 2)
    late, present = obstacles[:2], obstacles[2:]
    start, target = free_point(rng, obstacles), free_point(rng, obstacles)
    gen = Generator(start, target, present, dt=dt)
    segments = []  # (positions, obstacles present while they were generated)

    def run(seconds):
        segments.append((gen.run(int(round(seconds / dt)))[0], list(gen.obstacles)))

    run(1.5)
    for o in late:
        try:
            gen.add_obstacle(o)
        except GeneratorError:
            assert o.shape.level(gen.position) <= 1.0 + 1e-9 or o.shape.level(gen.target) <= 1.0 + 1e-9
        run(1.0)
    gen.set_target(free_point(rng, obstacles))
    run(2.0)
    gen.remove_obstacle(present[0].id)
    run(2.0)
    for positions, applied in segments:
        assert_outside(applied, positions)


@pytest.mark.parametrize("dt", [0.001, 0.01])
@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**32 - 1), k=st.integers(1, 8))
def test_lyapunov_function_never_increases_without_events(dt, seed, k):
    rng = np.random.default_rng(seed)
    obstacles = random_obstacles(rng, k)
    start, target = free_point(rng, obstacles), free_point(rng, obstacles)
    gen = Generator(
        start, target, obstacles, dt=dt, options=GeneratorOptions(escape=False, deactivation="off")
    )
    values = [gen.lyapunov()]
    for _ in range(int(round(4.0 / dt))):
        gen.step()
        values.append(gen.lyapunov())
    increase = np.diff(values).max()
    assert increase <= 1e-9 * values[0], f"V increased by {increase} (V0 = {values[0]})"


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), dim=st.integers(2, 7))
def test_configuration_space_of_any_dimension(seed, dim):
    rng = np.random.default_rng(seed)
    obstacles = random_obstacles(rng, 4, dim)
    start, target = free_point(rng, obstacles, dim), free_point(rng, obstacles, dim)
    gen = Generator(start, target, obstacles, dt=0.005)
    positions, _ = gen.run(1500)
    assert_outside(obstacles, positions)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**32 - 1), k=st.integers(1, 8), dim=st.sampled_from([2, 3]))
def test_a_set_moving_some_obstacles_equals_moving_them_one_by_one(seed, k, dim):
    """``set_obstacles`` with the same ids rewrites the moved rows in place: the barriers, the
    signal and the motion after it are those of ``update_obstacle`` called on each moved id."""
    rng = np.random.default_rng(seed)
    obstacles = random_obstacles(rng, k, dim)
    start, target = free_point(rng, obstacles, dim), free_point(rng, obstacles, dim)
    a, b = (Generator(start, target, obstacles, dt=0.001) for _ in range(2))
    a.run(500, record=False)
    b.run(500, record=False)
    moved = random_obstacles(rng, k, dim)  # same ids o0..o{k-1}, new shapes, gains and margins
    pick = rng.random(k) < 0.5
    new = [m if p else o for o, m, p in zip(obstacles, moved, pick)]
    try:
        changed = a.set_obstacles(new)
    except GeneratorError:
        with pytest.raises(GeneratorError):
            for o, p in zip(new, pick):
                if p:
                    b.update_obstacle(o)
        return
    for o, p in zip(new, pick):
        if p:
            b.update_obstacle(o)
    assert changed["moved"] == [o.id for o, p in zip(new, pick) if p] and not changed["added"]
    assert [o.id for o in a.obstacles] == [o.id for o in b.obstacles]
    np.testing.assert_array_equal(a.signal(), b.signal())
    pa, _ = a.run(1500)
    pb, _ = b.run(1500)
    np.testing.assert_allclose(pa, pb, rtol=0, atol=1e-12)
    assert_outside(new, pa)
