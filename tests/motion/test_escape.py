"""The local-minimum escape: exact segment checks, roadmap paths past every obstacle, the pursuit
out of a trap, and the bounds on what the escape does."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from random_scenes import random_obstacles

from motion.avoidance import Obstacle
from motion.errors import GeneratorError
from motion.escape import EscapePolicy, Log, Retarget
from motion.generator import Dynamics, Generator, GeneratorOptions
from motion.roadmap import EDGE_LEVEL, past_all, segments_free
from motion.superellipsoid import Superellipsoid

# The random suite's dynamics (pipeline.evaluation.suite): faster than the paper's simulation, short tests.
FAST = Dynamics(alpha=10.5, beta=4.0)
START, TARGET = np.array([-0.4, 0.0, 0.3]), np.array([0.2, 0.0, 0.3])


def sphere_wall() -> list[Obstacle]:
    """3 x 3 touching spheres across the start-target line, symmetric about it (Remark 1)."""
    return [
        Obstacle(
            f"w{i}{j}",
            Superellipsoid(np.array([-0.1, 0.09 * (i - 1), 0.3 + 0.09 * (j - 1)]), np.full(3, 0.07)),
            gain=0.02,
            eta=0.1,
        )
        for i in range(3)
        for j in range(3)
    ]


def stalled(obstacles: list[Obstacle], seconds: float = 15.0) -> Generator:
    """A generator at the equilibrium PPC alone settles in, escape on from there."""
    free = Generator(START, TARGET, obstacles, dynamics=FAST, options=GeneratorOptions(escape=False))
    free.run(int(seconds / free.dt), record=False)
    assert free.distance_to_target() > 0.1 and np.linalg.norm(free.velocity) < 1e-3, "not a trap"
    return Generator(free.position, TARGET, obstacles, dynamics=FAST)


def test_segment_through_a_thin_wall_is_caught_where_sampling_misses_it():
    wall = Superellipsoid([0.0, 0.0, 0.0], [0.001, 0.2, 0.2], 4.0)  # a 2 mm plate
    a, b = np.array([[-0.5035, 0.05, 0.0]]), np.array([[0.5, 0.07, 0.01]])
    samples = a + np.linspace(0.0, 1.0, 101)[:, None] * (b - a)
    assert wall.level(samples).min() > EDGE_LEVEL  # 1 cm samples step over the plate
    assert not segments_free([wall], a, b, EDGE_LEVEL)[0]
    assert segments_free([wall], np.array([[-0.5, 0.0, 0.3]]), np.array([[0.5, 0.0, 0.3]]), EDGE_LEVEL)[0]
    assert segments_free([wall], np.array([[-0.5, 0.3, 0.0]]), np.array([[0.5, 0.3, 0.0]]), EDGE_LEVEL)[0]


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**32 - 1))
def test_segment_check_finds_the_exact_minimum_level(seed):
    rng = np.random.default_rng(seed)
    shapes = [o.shape for o in random_obstacles(rng, 6)]
    a, b = rng.uniform(-0.7, 0.7, (8, 3)), rng.uniform(-0.7, 0.7, (8, 3))
    t = np.linspace(0.0, 1.0, 20_001)
    for s in shapes:
        lowest = np.array([s.level(a[i] + t[:, None] * (b[i] - a[i])).min() for i in range(len(a))])
        # the dense samples bound the true minimum from above, within their spacing
        assert not segments_free([s], a, b, lowest * (1.0 + 1e-6)).any()
        assert segments_free([s], a, b, lowest * (1.0 - 5e-3)).all()


def test_roadmap_path_leaves_the_trap_along_free_segments_past_every_obstacle():
    gen = stalled(sphere_wall())
    shapes = [o.shape for o in gen.obstacles]
    path = EscapePolicy(gen.options).plan(gen.observation())
    assert path is not None and len(path) >= 2
    np.testing.assert_array_equal(path[0], gen.position)
    assert segments_free(shapes, path[:-1], path[1:], 1.0).all()
    assert segments_free(shapes, path[1:-1], path[2:], EDGE_LEVEL).all()
    assert past_all(shapes, path[-1:], TARGET)[0] and not past_all(shapes, path[:1], TARGET)[0]
    assert segments_free(shapes, path[-1:], TARGET[None, :], EDGE_LEVEL)[0]
    again = EscapePolicy(gen.options).plan(gen.observation())
    np.testing.assert_array_equal(path, again)  # seeded: the same plan


def test_trap_is_escaped_by_pursuing_free_sub_targets_then_the_target_with_its_own_gains():
    obstacles = sphere_wall()
    gen = Generator(START, TARGET, obstacles, dynamics=FAST)
    positions, _ = gen.run(40_000)
    assert gen.distance_to_target() <= gen.options.reach_tolerance
    assert min(o.shape.level(positions).min() for o in obstacles) > 1.0
    kinds = [e["event"] for e in gen.events]
    strategies = [e["strategy"] for e in gen.events if e["event"] == "escape"]
    assert strategies[0] == "gains" and "waypoints" in strategies and len(strategies) == gen.escapes <= 12
    assert kinds[-1] == "resume" and kinds.count("waypoint") >= 1
    for e in gen.events:
        if e["event"] == "waypoint":
            assert all(o.shape.level(np.array(e["target"])) > 1.0 for o in obstacles)
    np.testing.assert_array_equal(gen.current_target, gen.target)
    assert gen.status == "reached"
    assert gen.gains == {o.id: o.gain for o in obstacles}  # the scene's own gains again


def test_escapes_are_bounded_when_the_target_is_walled_in():
    """A closed cage around the target: no path exists, the escape gives up after max_escapes,
    never penetrates, and leaves the final target in charge."""
    cage = [
        Obstacle(f"c{k}", Superellipsoid(TARGET + 0.12 * d, 0.16 - 0.155 * np.abs(d), 4.0))
        for k, d in enumerate(np.vstack([np.eye(3), -np.eye(3)]))
    ]
    # six 1 cm plates of 0.16 m half-size, overlapping at the edges: a closed box
    gen = Generator(START, TARGET, cage, dynamics=FAST, options=GeneratorOptions(max_escapes=3))
    positions, _ = gen.run(30_000)
    assert min(o.shape.level(positions).min() for o in cage) > 1.0
    assert gen.escapes == 3 and sum(e["event"] == "escape" for e in gen.events) == 3
    assert any(e.get("found") is False for e in gen.events)
    np.testing.assert_array_equal(gen.current_target, gen.target)
    assert gen.status == "moving" and gen.distance_to_target() > 0.05


def test_escape_options_are_checked():
    with pytest.raises(GeneratorError, match="follow_gain_scale"):
        GeneratorOptions(follow_gain_scale=0.0)
    with pytest.raises(GeneratorError, match="max_escapes"):
        GeneratorOptions(max_escapes=-1)


def test_escape_budget_is_per_target():
    """A long-lived generator (the motion node) gets a fresh escape budget with each new target."""
    cage = [
        Obstacle(f"c{k}", Superellipsoid(TARGET + 0.12 * d, 0.16 - 0.155 * np.abs(d), 4.0))
        for k, d in enumerate(np.vstack([np.eye(3), -np.eye(3)]))
    ]
    gen = Generator(START, TARGET, cage, dynamics=FAST, options=GeneratorOptions(max_escapes=2))
    gen.run(30_000, record=False)
    assert gen.escapes == 2
    gen.set_target(TARGET + [0.0, 0.0, 0.01])  # still inside the cage: trapped again
    gen.run(30_000, record=False)
    assert gen.escapes == 4


def test_the_policy_only_returns_actions_and_never_touches_the_generator():
    """The escape observes a snapshot and returns actions; the generator stays unchanged until
    it applies them."""
    gen = stalled(sphere_wall())
    policy = EscapePolicy(gen.options)
    obs = gen.observation()
    before = (gen.position, gen.current_target, gen.gains, len(gen.events))
    actions = []
    for _ in range(40):  # 2 s of 50 ms looks at a stalled point
        actions += policy.update(obs, 0.05)
        if actions:
            break
    assert isinstance(actions[0], Retarget) and actions[0].target is None and actions[0].gain_scale == 4.0
    assert (
        isinstance(actions[1], Log)
        and actions[1].kind == "escape"
        and actions[1].fields["strategy"] == "gains"
    )
    after = (gen.position, gen.current_target, gen.gains, len(gen.events))
    np.testing.assert_array_equal(before[0], after[0])
    np.testing.assert_array_equal(before[1], after[1])
    assert before[2:] == after[2:]
    with pytest.raises(AttributeError):
        obs.position = np.zeros(3)  # frozen snapshot
