"""The guarantee does not depend on the step: no segment between two accepted states enters an
obstacle, at 1 ms and 10 ms, with starts and targets 0-5 mm from a surface and near-tangent
approaches at full speed; speed and acceleration stay within their bounds. Includes the motion
node's case of issue 14 (a target 1 mm outside a sphere of radius 0.125 m, gain 0.1), which the
unbounded integrator crossed at 800 m/s."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from random_scenes import random_obstacles

from motion.avoidance import Obstacle
from motion.generator import Dynamics, Generator, GeneratorError, GeneratorOptions
from motion.roadmap import segments_free
from motion.superellipsoid import Superellipsoid

SETTINGS = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
NODE_DYNAMICS = Dynamics(alpha=10.5, beta=4.0)  # the motion node's default
P0 = np.array([0.5033, 0.0, 0.4645])  # the LWR4+ tool at the node's default start


def assert_path_outside(obstacles: list[Obstacle], start: np.ndarray, positions: np.ndarray) -> None:
    """Every position strictly outside and every segment between consecutive ones too (exact
    minimum of the convex level along each segment, motion.escape.segments_free)."""
    path = np.vstack([start, positions])
    shapes = [o.shape for o in obstacles]
    for o in obstacles:
        assert o.shape.level(positions).min() > 1.0, f"entered {o.id}"
    free = segments_free(shapes, path[:-1], path[1:], 1.0)
    assert free.all(), f"segment {np.flatnonzero(~free)[0]} of {len(free)} crosses an obstacle"


def near_surface(rng: np.random.Generator, obstacle: Obstacle, gap: float) -> np.ndarray:
    """A point ``gap`` (space units) outside the obstacle along a random ray from its centre."""
    s = obstacle.shape
    d = rng.normal(size=s.dim)
    d /= np.linalg.norm(d)
    on_surface = s.center + d / float(s.level(s.center + d))
    return on_surface + gap * d


def node_case(target_side: np.ndarray) -> tuple[Obstacle, np.ndarray]:
    c = P0 + np.array([0.0, -0.3, 0.0])
    sphere = Obstacle("s", Superellipsoid(c, np.full(3, 0.125)), gain=0.1)
    d = target_side / np.linalg.norm(target_side)
    return sphere, c + d * (0.125 + 0.001)


@pytest.mark.parametrize("side", [[0, -1, 0], [0, -0.7, 0.7], [1, 0, 0], [0, 1, 0]])
@pytest.mark.parametrize("tracked", [False, True])
def test_the_node_case_no_longer_crosses_the_sphere(side, tracked):
    """Issue 14 item 12, with the generator alone; ``tracked``: set_state from the state each
    cycle, as a node following a measured arm would."""
    sphere, target = node_case(np.array(side, float))
    gen = Generator(P0, target, [sphere], dynamics=NODE_DYNAMICS, dt=0.001)
    positions, velocities = [], []
    for _ in range(6000):
        if tracked:
            gen.set_state(gen.position, gen.velocity)
        gen.step()
        positions.append(gen.position)
        velocities.append(gen.velocity)
    positions, velocities = np.array(positions), np.array(velocities)
    assert_path_outside([sphere], P0, positions)
    speed = np.linalg.norm(velocities, axis=1)
    assert speed.max() <= gen.options.max_speed + 1e-9
    accel = np.linalg.norm(np.diff(np.vstack([np.zeros(3), velocities]), axis=0), axis=1) / gen.dt
    # the acceleration bound, plus the braking envelope's share (at most as much again)
    assert accel.max() <= 2.0 * gen.options.max_acceleration, accel.max()


def test_the_unbounded_system_still_never_crosses():
    """With the speed and acceleration bounds lifted (the paper's system, 800 m/s here), the
    segment certificate alone keeps every segment outside."""
    sphere, target = node_case(np.array([0, -0.7, 0.7]))
    unbounded = GeneratorOptions(max_speed=np.inf, max_acceleration=np.inf)
    gen = Generator(P0, target, [sphere], dynamics=NODE_DYNAMICS, options=unbounded, dt=0.001)
    positions, velocities = gen.run(6000)
    assert np.linalg.norm(velocities, axis=1).max() > 10.0  # the stiff barrier at speed
    assert_path_outside([sphere], P0, positions)


@pytest.mark.parametrize("dt", [0.001, 0.01])
@SETTINGS
@given(
    seed=st.integers(0, 2**32 - 1),
    k=st.integers(1, 6),
    start_gap=st.floats(0.0, 0.005),
    target_gap=st.floats(0.0, 0.005),
    tangent=st.booleans(),
    bounded=st.booleans(),
)
def test_starts_and_targets_near_a_surface_and_tangent_approaches(
    dt, seed, k, start_gap, target_gap, tangent, bounded
):
    rng = np.random.default_rng(seed)
    obstacles = random_obstacles(rng, k)
    start = near_surface(rng, obstacles[0], start_gap + 1e-7)
    target = near_surface(rng, obstacles[-1], target_gap + 1e-7)
    options = GeneratorOptions() if bounded else GeneratorOptions(max_speed=np.inf, max_acceleration=np.inf)
    try:
        gen = Generator(start, target, obstacles, options=options, dt=dt)
    except GeneratorError:  # the point lies inside another obstacle: refused, nothing to run
        assert any(o.shape.level(start) <= 1 + 1e-9 or o.shape.level(target) <= 1 + 1e-9 for o in obstacles)
        return
    if tangent:  # full speed along the surface (perpendicular to the level's gradient)
        normal = obstacles[0].shape.normal(start)
        v = np.cross(normal, rng.normal(size=3))
        gen.set_state(start, 1.5 * v / np.linalg.norm(v))
    positions, velocities = gen.run(int(round(3.0 / dt)))
    assert np.all(np.isfinite(positions)) and np.all(np.isfinite(velocities))
    assert_path_outside(obstacles, start, positions)
    if bounded:
        assert np.linalg.norm(velocities, axis=1).max() <= options.max_speed + 1e-9


def test_the_aligned_node_case_is_escaped_and_reached():
    """The target 1 mm behind the sphere, aligned with the start (Remark 1's trap): the escape's
    roadmap may end at a target closer to a surface than its edge clearance, and reaches it."""
    sphere, target = node_case(np.array([0.0, -1.0, 0.0]))
    gen = Generator(P0, target, [sphere], dynamics=NODE_DYNAMICS, dt=0.001)
    positions, _ = gen.run(40_000)
    assert gen.status == "reached" and 1 <= gen.escapes <= 12
    assert_path_outside([sphere], P0, positions)
