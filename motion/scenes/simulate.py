"""Run a scene to a summary: the generator through the scene's events, on a point or a robot.

Safety figures are recomputed from the recorded path with the obstacles' own shapes, not taken
from the integrator, so ``penetrated`` and ``min_level`` are an independent check.
"""

from __future__ import annotations

import time as _time

import numpy as np

from motion.generator import GeneratorOptions
from motion.scenes.arm_run import simulate_robot
from motion.scenes.events import apply_due_events, scheduled_events
from motion.scenes.methods import method_class
from motion.scenes.scene import Scene
from motion.scenes.summary import TIMED_STEPS, SimulationResult, summarize


def simulate(
    scene: Scene, method: str = "ppc", options: GeneratorOptions | None = None, settle: bool = True
) -> SimulationResult:
    """Run ``scene`` with ``method``; with ``settle`` the run ends early once the point rests at
    the final target (within a fifth of the tolerance, no event left)."""
    if scene.robot is not None:
        return simulate_robot(scene, method=method, options=options)
    options = options or GeneratorOptions(reach_tolerance=scene.tolerance)
    cls = method_class(method)
    steps = int(round(scene.duration / scene.dt))
    initial = [so.obstacle for so in scene.obstacles if so.appear_at == 0.0]
    gen = cls(scene.start, scene.target, initial, dynamics=scene.dynamics, options=options, dt=scene.dt)
    events = scheduled_events(scene, steps)
    positions = np.empty((steps, scene.dim))
    velocities = np.empty((steps, scene.dim))
    step_ns: list[int] = []
    done, error = 0, None
    final = scene.final_target
    while done < steps:
        error = apply_due_events(gen, events, done, scene.dt)
        if error is not None:
            break
        stop = events[0][0] if events else steps
        if done < TIMED_STEPS:
            stop = min(stop, TIMED_STEPS)
            for k in range(done, stop):
                t0 = _time.perf_counter_ns()
                gen.step()
                step_ns.append(_time.perf_counter_ns() - t0)
                positions[k], velocities[k] = gen.position, gen.velocity
            done = stop
            continue
        chunk = min(stop - done, 1000)
        p, v = gen.run(chunk)
        positions[done : done + chunk], velocities[done : done + chunk] = p, v
        done += chunk
        if (
            settle
            and not events
            and np.linalg.norm(p[-1] - final) < 0.2 * scene.tolerance
            and np.linalg.norm(v[-1]) < 0.02 * scene.tolerance
        ):
            break
    positions, velocities = positions[:done], velocities[:done]
    times = (scene.dt * np.arange(1, done + 1)).astype(np.float64)
    summary = summarize(scene, method, times, positions, step_ns, gen)
    if error is not None:
        summary["error"] = error
        summary["reached"] = False
    return SimulationResult(times, positions, velocities, summary, list(gen.events))
