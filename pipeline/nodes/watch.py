"""The parent's view of a ``ppc run``: the motion node's states and the obstacle sets, as seen on the
bus by ``ppc run``'s own Zenoh session, with a one-line progress display for a terminal.

Nothing here controls the motion; the parent only watches (and publishes a target resolved from
the obstacle set, see :mod:`.targets`). Every obstacle set is kept by id with the time it was first
and last seen, so the figure of a run can show obstacles over time, not only the last frame's.
"""

from __future__ import annotations

import math
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, TextIO

import numpy as np
from numpy.typing import NDArray

from pipeline.bus import Bus
from pipeline.evaluation.plots import FigureObstacle, PathEvent
from pipeline.nodes import targets
from pipeline.protocol import ObstacleSet, ProtocolError, State, Target

TARGET_RESEND = 0.5  # s between re-sends of a resolved target until the motion node has it


@dataclass
class SeenObstacle:
    """One obstacle id over the run: its latest shape and when it was first and last present (s
    since the watcher started)."""

    id: str
    shape: Any
    first: float
    last: float


class Watcher:
    """States (path, statuses) and obstacle sets seen on the bus."""

    def __init__(self, bus: Bus) -> None:
        self.states: list[State] = []
        self.latest_set: ObstacleSet | None = None
        self.sets = 0
        self.frames: set[int] = set()
        self.seen: dict[str, SeenObstacle] = {}
        self.t0 = time.monotonic()
        self._lock = threading.Lock()
        bus.subscribe(bus.keys.state, self._on_state)
        bus.subscribe(bus.keys.obstacles, self._on_obstacles)

    def _on_state(self, payload: bytes, key: str) -> None:
        try:
            s = State.from_bytes(payload)
        except ProtocolError:
            return
        with self._lock:
            self.states.append(s)

    def _on_obstacles(self, payload: bytes, key: str) -> None:
        try:
            msg = ObstacleSet.from_bytes(payload)
        except ProtocolError:
            return
        now = time.monotonic() - self.t0
        with self._lock:
            self.latest_set = msg
            self.sets += 1
            self.frames.add(int(msg.frame))
            for o in msg.obstacles:
                seen = self.seen.get(o.id)
                if seen is None:
                    self.seen[o.id] = SeenObstacle(o.id, o.shape, now, now)
                else:
                    seen.shape, seen.last = o.shape, now

    def last_state(self) -> State | None:
        with self._lock:
            return self.states[-1] if self.states else None

    def path(self) -> NDArray[np.float64]:
        """End-effector positions (k, 3), m, base frame, one per state message."""
        with self._lock:
            return np.array([s.ee_position for s in self.states]).reshape(-1, 3)

    def times(self) -> NDArray[np.float64]:
        """Motion clock of each state, s."""
        with self._lock:
            return np.array([s.time for s in self.states], dtype=float)

    def statuses(self) -> list[tuple[float, str, str]]:
        """(time, status, detail) at each change of status."""
        out: list[tuple[float, str, str]] = []
        with self._lock:
            for s in self.states:
                if not out or out[-1][1] != s.status:
                    out.append((s.time, s.status, s.detail))
        return out

    def figure_data(self) -> tuple[list[FigureObstacle], list[PathEvent]]:
        """Every obstacle the motion applied, with its presence window on the motion clock (from the
        ids in its states: the parent's own session may join late), and the events: obstacles
        appearing after the first set or gone before the end, status changes."""
        windows: dict[str, list[float]] = {}
        with self._lock:
            states = list(self.states)
            shapes = {o.id: o.shape for o in self.seen.values()}
        for st in states:
            for oid in st.obstacles:
                w = windows.setdefault(oid, [st.time, st.time])
                w[1] = st.time
        end = states[-1].time if states else 0.0
        first_set = min((w[0] for w in windows.values()), default=0.0)
        obstacles, events = [], []
        for oid, (first, last) in windows.items():
            if oid not in shapes:
                continue
            gone = last < end - 0.5  # states come at 20 Hz: a present obstacle is in the last ones
            obstacles.append(FigureObstacle(oid, shapes[oid], first, last if gone else None))
            if oid != "table" and first > first_set + 0.5:  # not in the first set: it appeared
                events.append(PathEvent(first, "appear", f"{oid} appears"))
            if gone:
                events.append(PathEvent(last, "vanish", f"{oid} gone"))
        for t, status, detail in self.statuses()[1:]:
            if status in ("holding", "stopped", "escaping"):
                label = f"{status}: {detail}" if detail else status
                events.append(PathEvent(t, "status", label if len(label) <= 48 else label[:47] + "…"))
        return obstacles, sorted(events, key=lambda e: e.t)


def resolve_target(opts: Any, watcher: Watcher) -> tuple[list[float], str] | None:
    """The target from the latest obstacle set (None until a set has arrived); LaunchError if refused."""
    latest = watcher.latest_set
    if latest is None:
        return None
    if opts.target_above is not None:
        oid, height = opts.target_above
        return targets.above(latest.obstacles, oid, height).tolist(), oid
    assert opts.target_near is not None
    oid, point = targets.near(latest.obstacles, opts.target_near, opts.target_height)
    return point.tolist(), oid


class TargetSender:
    """Resolves the target once from the first obstacle set and re-sends it until the motion node
    reports it (a message sent before its subscriber is up would be lost)."""

    def __init__(self, opts: Any, bus: Bus, watcher: Watcher, say: Callable[[str], None]) -> None:
        self.opts, self.bus, self.watcher, self.say = opts, bus, watcher, say
        self.target: list[float] | None = None
        self.object: str | None = None
        self._sent = -math.inf

    def poll(self) -> None:
        if not self.opts.target_from_obstacles:
            return
        if self.target is None:
            found = resolve_target(self.opts, self.watcher)
            if found is None:
                return
            self.target, self.object = found
            self.say(f"target {[round(x, 3) for x in self.target]} m, above {self.object}")
        state = self.watcher.last_state()
        if state is not None and np.allclose(state.target, self.target, atol=1e-6):
            return
        if time.monotonic() - self._sent >= TARGET_RESEND:
            self._sent = time.monotonic()
            self.bus.put(self.bus.keys.target, Target(np.asarray(self.target), stamp=time.time()).to_bytes())


class ProgressLine:
    """``ppc run``'s progress on a terminal: elapsed time, frames, obstacle sets, status, distance;
    rewritten in place at most every ``period`` s, and nothing at all when ``stream`` is not a
    terminal (logs and ``--json`` stay clean)."""

    def __init__(self, stream: TextIO | None = None, period: float = 0.25, enabled: bool = True) -> None:
        self.stream = stream or sys.stderr
        self.enabled = enabled and self.stream.isatty()
        self.period = period
        self._last = 0.0
        self._shown = False

    def update(self, watcher: Watcher, elapsed: float) -> None:
        now = time.monotonic()
        if not self.enabled or now - self._last < self.period:
            return
        self._last = now
        s = watcher.last_state()
        state = "starting" if s is None else f"{s.status}, distance {s.distance_to_target:.3f} m"
        level = "" if s is None or s.min_level is None else f", min level {s.min_level:.2f}"
        text = f"{elapsed:6.1f} s  frames {len(watcher.frames)}  sets {watcher.sets}  {state}{level}"
        self.stream.write(f"\r{text[:110]:<110}")
        self.stream.flush()
        self._shown = True

    def close(self) -> None:
        if self._shown:
            self.stream.write("\n")
            self.stream.flush()
            self._shown = False


__all__ = ["ProgressLine", "SeenObstacle", "TargetSender", "Watcher", "resolve_target"]
