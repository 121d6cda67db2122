"""A scene's scheduled events (obstacles appearing and vanishing, target changes) applied to a
generator at their cycle."""

from __future__ import annotations

from motion.errors import GeneratorError
from motion.scenes.scene import Scene


def scheduled_events(scene: Scene, steps: int) -> list[tuple[int, str, object]]:
    """The scene's events as (cycle index, kind, payload), in time order; kinds are "appear"
    (payload an Obstacle), "vanish" (an obstacle id) and "target" (the new target)."""
    out: list[tuple[int, str, object]] = []
    to_step = lambda t: int(round(t / scene.dt))
    for so in scene.obstacles:
        if so.appear_at > 0:
            out.append((to_step(so.appear_at), "appear", so.obstacle))
        if so.vanish_at is not None:
            out.append((to_step(so.vanish_at), "vanish", so.obstacle.id))
    for t, target in scene.target_changes:
        out.append((to_step(t), "target", target))
    order = {"vanish": 0, "appear": 1, "target": 2}
    return sorted((e for e in out if e[0] < steps), key=lambda e: (e[0], order[e[1]]))


def apply_event(gen, kind: str, payload: object) -> None:
    """Apply one scheduled event to a generator (GeneratorError if it is refused)."""
    if kind == "appear":
        gen.add_obstacle(payload)
    elif kind == "vanish":
        gen.remove_obstacle(payload)
    elif kind == "target":
        gen.set_target(payload)
    else:
        raise ValueError(f"unknown event kind {kind!r}")


def apply_due_events(gen, events: list[tuple[int, str, object]], cycle: int, dt: float) -> str | None:
    """Pop and apply the events due at ``cycle``; the refusal message of the first one refused
    (and the rest stay queued), or None."""
    while events and events[0][0] <= cycle:
        _, kind, payload = events.pop(0)
        try:
            apply_event(gen, kind, payload)
        except GeneratorError as exc:
            return f"t={cycle * dt:.3f} s: {exc}"
    return None
