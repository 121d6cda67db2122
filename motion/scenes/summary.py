"""The result of a scene run and its JSON summary.

Safety figures are recomputed from the recorded path with the obstacles' own shapes, not taken
from the integrator, so ``penetrated`` and ``min_level`` are an independent check.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from motion.scenes.scene import Scene

# How many cycles at the start are timed one by one for ``step_us_median``.
TIMED_STEPS = 1000


@dataclass
class SimulationResult:
    """A run: times (k,) s, positions and velocities (k, n) after each cycle, the summary dict,
    and per obstacle (file order) the time window it was present."""

    times: NDArray[np.float64]
    positions: NDArray[np.float64]
    velocities: NDArray[np.float64]
    summary: dict
    events: list[dict] = field(default_factory=list)
    joints: NDArray[np.float64] | None = None


def summarize(scene: Scene, method: str, times, positions, step_ns, gen) -> dict:
    """The JSON summary of a run, with safety recomputed from the path (see module doc)."""
    final = scene.final_target
    start = np.asarray(scene.start, float)
    full = np.vstack([start, positions]) if len(positions) else start[None, :]
    full_t = np.concatenate([[0.0], times])
    dist = (
        np.linalg.norm(positions - final, axis=1)
        if len(positions)
        else np.array([np.linalg.norm(start - final)])
    )
    within = np.flatnonzero(dist <= scene.tolerance)
    # time_to_reach: first time within tolerance of the final target after the last target change
    last_change = scene.target_changes[-1][0] if scene.target_changes else 0.0
    within = within[times[within] >= last_change] if len(positions) else within
    min_level: list[float | None] = []
    penetrated = False
    for so in scene.obstacles:
        # from just after its appearance: at that instant it is applied or refused (a refused one,
        # on the current point, ends the run with an error and is not a penetration; issue 12)
        after = (full_t > so.appear_at) | (so.appear_at == 0.0)
        present = after & ((full_t < so.vanish_at) if so.vanish_at is not None else True)
        if not np.any(present):
            min_level.append(None)
            continue
        lvl = float(np.min(so.obstacle.shape.level(full[present])))
        min_level.append(lvl)
        penetrated |= lvl <= 1.0
    final_distance = float(dist[-1])
    return {
        "scene": scene.name,
        "method": method,
        "reached": bool(final_distance <= scene.tolerance),
        "time_to_reach": float(times[within[0]]) if len(within) else None,
        "final_distance": final_distance,
        "penetrated": bool(penetrated),
        "min_level": min_level,
        "path_length": float(np.sum(np.linalg.norm(np.diff(full, axis=0), axis=1))),
        "steps": int(len(positions)),
        "escapes": int(getattr(gen, "escapes", 0)),
        "step_us_median": float(np.median(step_ns) / 1000.0) if step_ns else None,
        "duration": float(times[-1]) if len(times) else 0.0,
        "counters": getattr(gen, "counters", {}),
    }
