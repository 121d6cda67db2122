"""Deactivation hysteresis (motion.kernels._events): an obstacle re-activated because the motion
came back towards it is not deactivated again by the paper's rule before the point is back out at
the clearance it had when deactivated (or at the re-activation clearance). Without that, with the
bounded acceleration the barrier only just turns the velocity outward, the rule fires at once, and
each flicker halves the clearance until the point rests on the surface of an inactive obstacle,
every later step refused (random_0_033_corridor stopped 0.33 m short that way)."""

from __future__ import annotations

import numpy as np

from motion.generator import GeneratorOptions
from motion.scenes.scene import load_scene
from motion.scenes.simulate import simulate
from ppc_data import data_path


def test_corridor_is_reached_with_the_bounded_acceleration() -> None:
    scene = load_scene(data_path("scenes", "suite", "random", "random_0_033_corridor.json"))
    options = GeneratorOptions(reach_tolerance=scene.tolerance)
    assert np.isfinite(options.max_acceleration)  # the product's bounds, not lifted
    result = simulate(scene, options=options)
    s = result.summary
    assert s["reached"], s
    assert not s["penetrated"]
    assert s["counters"]["stops"] == 0, s["counters"]  # never stuck on a surface
    assert min(s["min_level"]) > 1.0
