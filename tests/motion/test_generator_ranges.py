"""The valid ranges of motion.validation, property-tested across their whole extent: obstacle
sets drawn with values anywhere in the ranges (their edges included) and changing every cycle
never make the generator raise anything but a refusal naming the obstacle, never produce NaN, and
never let a recorded position or the segment between two of them enter an obstacle."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from motion.avoidance import Obstacle
from motion.errors import GeneratorError, SceneError, ShapeError
from motion.generator import Generator
from motion.roadmap import segments_free
from motion.scenes.scene import parse_scene
from motion.superellipsoid import Superellipsoid
from motion.validation import (
    COORD_MAX,
    DIM_MAX,
    ETA_MAX,
    ETA_MIN,
    EXPONENT_MAX,
    EXPONENT_MIN,
    GAIN_MAX,
    GAIN_MIN,
    QUATERNION_MAX,
    SEMI_AXIS_MAX,
    SEMI_AXIS_MIN,
)

SETTINGS = settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def value(rng: np.random.Generator, lo: float, hi: float, log: bool = True) -> float:
    """A value in [lo, hi]: an edge one time in five, else log- (or linearly) uniform."""
    r = rng.random()
    if r < 0.1:
        return lo
    if r < 0.2:
        return hi
    if log and lo > 0:
        return float(math.exp(rng.uniform(math.log(lo), math.log(hi))))
    return float(rng.uniform(lo, hi))


def coordinate(rng: np.random.Generator, scale: float) -> float:
    """A coordinate within +-COORD_MAX: mostly near the workspace (``scale``), sometimes at the edges."""
    r = rng.random()
    if r < 0.1:
        return float(rng.choice([-COORD_MAX, COORD_MAX]))
    if r < 0.2:
        return float(rng.uniform(-COORD_MAX, COORD_MAX))
    return float(rng.uniform(-scale, scale))


def random_obstacle(rng: np.random.Generator, name: str, scale: float, dim: int = 3) -> Obstacle:
    axes = [value(rng, SEMI_AXIS_MIN, min(SEMI_AXIS_MAX, 10 * scale)) for _ in range(dim)]
    center = [coordinate(rng, scale) for _ in range(dim)]
    m = value(rng, EXPONENT_MIN, EXPONENT_MAX, log=False)
    if dim == 3:
        q = rng.normal(size=4) * value(rng, 1e-3, QUATERNION_MAX)
        shape = Superellipsoid.from_quaternion(center, axes, m, np.clip(q, -QUATERNION_MAX, QUATERNION_MAX))
    else:
        rotation, _ = np.linalg.qr(rng.normal(size=(dim, dim)))
        shape = Superellipsoid(np.array(center), np.array(axes), m, rotation)
    return Obstacle(name, shape, gain=value(rng, GAIN_MIN, GAIN_MAX), eta=value(rng, ETA_MIN, ETA_MAX))


def contains(obstacle: Obstacle, point: np.ndarray) -> bool:
    return bool(obstacle.shape.level(point) <= 1.0 + 1e-9)


def assert_segments_outside(obstacles: list[Obstacle], a: np.ndarray, b: np.ndarray) -> None:
    """Exact check (convex level, ternary search in motion.escape) of segments a[i]-b[i]."""
    shapes = [o.shape for o in obstacles]
    if not shapes:
        return
    free = segments_free(shapes, a, b, 1.0)
    assert free.all(), f"segment {a[~free][0]} -> {b[~free][0]} enters an obstacle"


@pytest.mark.parametrize("dt", [0.001, 0.01])
@SETTINGS
@given(
    seed=st.integers(0, 2**32 - 1),
    scale=st.sampled_from([1.0, 10.0, COORD_MAX]),
    k=st.integers(0, 6),
    dim=st.sampled_from([3, 3, 2, 7, DIM_MAX]),
)
def test_obstacle_sets_changing_every_cycle_across_the_valid_ranges(dt, seed, scale, k, dim):
    rng = np.random.default_rng(seed)
    start = np.array([coordinate(rng, scale) for _ in range(dim)])
    target = np.array([coordinate(rng, scale) for _ in range(dim)])
    obstacles = [random_obstacle(rng, f"o{i}", scale, dim) for i in range(k)]
    try:
        gen = Generator(start, target, obstacles, dt=dt)
    except GeneratorError as exc:
        assert any(contains(o, start) or contains(o, target) for o in obstacles), exc
        return
    count = k
    previous = gen.position
    for _cycle in range(60):
        proposal = []
        for o in gen.obstacles:
            r = rng.random()
            if r < 0.5:
                proposal.append(o)
            elif r < 0.8:  # moved / reshaped, same id
                proposal.append(random_obstacle(rng, o.id, scale, dim))
        for _ in range(int(rng.integers(0, 3))):
            count += 1
            proposal.append(random_obstacle(rng, f"o{count}", scale, dim))
        try:
            gen.set_obstacles(proposal)
        except GeneratorError as exc:
            p, t = gen.position, gen.target
            assert any(contains(o, p) or contains(o, t) for o in proposal), exc
        present = gen.obstacles
        gen.step()
        p, v = gen.position, gen.velocity
        assert np.all(np.isfinite(p)) and np.all(np.isfinite(v))
        assert np.linalg.norm(v) <= gen.options.max_speed * (1 + 1e-9)
        assert all(o.shape.level(p) > 1.0 for o in present)
        assert_segments_outside(present, previous[None, :], p[None, :])
        previous = p


@pytest.mark.parametrize(
    "field, data, reason",
    [
        ("m", {"m": 300}, "value"),  # issue 14: ZeroDivisionError in the node
        ("m", {"m": EXPONENT_MAX * 1.01}, "value"),
        ("semi_axes", {"semi_axes": [1e-200, 0.05, 0.05]}, "value"),
        ("semi_axes", {"semi_axes": [1e-308, 1e-308, 1e-308]}, "value"),
        ("semi_axes", {"semi_axes": [SEMI_AXIS_MAX * 2, 0.05, 0.05]}, "value"),
        ("center", {"center": [1e200, 0.3, 0.3]}, "value"),
        ("center", {"center": [1e308, 0.3, 0.3]}, "value"),
        ("center", {"center": [COORD_MAX * 1.001, 0.3, 0.3]}, "value"),
        ("rotation", {"rotation": [1e200, 0.0, 0.0, 0.0]}, "value"),
        ("rotation", {"rotation": [1e-9, 0.0, 0.0, 0.0]}, "value"),
    ],
)
def test_shapes_outside_the_ranges_are_refused_naming_the_field(field, data, reason):
    raw = {"center": [0.5, 0.3, 0.3], "semi_axes": [0.05, 0.05, 0.05], "m": 1.0} | data
    with pytest.raises(ShapeError, match=field) as err:
        Superellipsoid.from_dict(raw)
    assert err.value.reason == reason


@pytest.mark.parametrize(
    "field, kwargs",
    [
        ("eta", {"eta": 1e-20}),
        ("eta", {"eta": ETA_MAX * 2}),
        ("gain", {"gain": 0.0}),
        ("gain", {"gain": 1e9}),
    ],
)
def test_gains_and_etas_outside_the_ranges_are_refused_naming_the_field(field, kwargs):
    shape = Superellipsoid([0.5, 0.3, 0.3], [0.05, 0.05, 0.05])
    with pytest.raises(GeneratorError, match=f"obstacle 'x'.{field}"):
        Obstacle("x", shape, **kwargs)


def test_unchecked_shapes_outside_the_ranges_are_refused_by_the_generator():
    """Superellipsoid.trusted skips validation (perception's hot path); the generator does not."""
    tiny = Superellipsoid.trusted(np.array([3.0, 0.0, 0.0]), np.full(3, 1e-308), 1.0, np.eye(3))
    gen = Generator([0.0, 0.0, 0.0], [0.5, 0.0, 0.0])
    with pytest.raises(GeneratorError, match=r"obstacle 't'.semi_axes"):
        gen.set_obstacles([Obstacle("t", tiny)])
    far = Superellipsoid.trusted(np.array([1e308, 0.0, 0.0]), np.full(3, 0.1), 1.0, np.eye(3))
    with pytest.raises(GeneratorError, match=r"obstacle 'f'.center"):
        gen.add_obstacle(Obstacle("f", far))
    assert gen.obstacles == [] and gen.status == "moving"


def test_positions_and_targets_outside_the_range_are_refused():
    with pytest.raises(GeneratorError, match=r"start\[0\]"):
        Generator([1e308, 0.0, 0.0], [0.0, 0.0, 0.0])
    gen = Generator([0.0, 0.0, 0.0], [0.5, 0.0, 0.0])
    with pytest.raises(GeneratorError, match=r"target\[2\]"):
        gen.set_target([0.0, 0.0, -2 * COORD_MAX])
    with pytest.raises(GeneratorError, match=r"position\[1\]"):
        gen.set_state([0.0, math.nan, 0.0])


def test_a_scene_outside_the_ranges_names_the_obstacle_and_field():
    scene = {
        "name": "x",
        "space": "task",
        "start": [0, 0, 0],
        "target": [1, 0, 0],
        "obstacles": [{"id": "a", "center": [0.5, 0.5, 0], "semi_axes": [0.1, 0.1, 0.1], "m": 300}],
    }
    with pytest.raises(SceneError, match="obstacle 'a': m: expected a number <= 20"):
        parse_scene(scene, "s.json")
    scene["obstacles"][0] |= {"m": 2, "eta": 1e-20}
    with pytest.raises(SceneError, match="obstacle 'a'.eta: expected a number >= 0.0001"):
        parse_scene(scene, "s.json")
