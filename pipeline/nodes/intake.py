"""The motion node's intake: messages from Zenoh's threads to the node, off the control thread.

Zenoh's callbacks only copy the payload into a mailbox (microseconds). Targets and joint states
are small and decoded there. Obstacle sets are not: decoding and validating 64 obstacles in
Python takes ~1.5 ms. The callback queues raw sets; the intake thread takes the queue, decodes the
**newest** set, checks its age, and hands it to the node's ``apply_set`` (which takes the node's
lock while it changes the generator). The older sets of the batch join a backlog that is only
validated (a malformed one is counted by reason) while no newer set is waiting, so a burst delays
their counting but never the newest set. Raw sets beyond ``QUEUE`` waiting, and backlog beyond
``QUEUE``, are dropped unread and counted as ``shed``: under overload the node sheds load instead
of queueing it, and memory stays bounded. The control loop never waits for a decode, and never
acts on a set older than ``max_set_age`` (counted as ``stale``).

Age of a set: receive time minus ``stamp`` when ``stamp`` is a live Unix time (within
``LIVE_CLOCK`` s of this clock), else minus ``sent``; neither given: the receive time (age 0).
Replayed datasets carry their recorded stamps, so ``sent`` is the fallback.

Memory: counters and two fixed rings of latency samples; nothing grows with the number of messages.
"""

from __future__ import annotations

import sys
import threading
import time
from collections import Counter, deque
from collections.abc import Callable
from typing import Any

import numpy as np

from motion.robot.model import Robot, RobotError
from pipeline.errors import ProtocolError
from pipeline.nodes.deadlines import set_realtime
from pipeline.protocol import JointState, ObstacleSet, Target

LIVE_CLOCK = 3600.0  # s: a stamp this close to now is a live capture time, else a recorded one
LATENCY_SAMPLES = 4096  # latencies kept for the median and p99
QUEUE = 16  # raw obstacle sets waiting for the intake thread at most
# what decoding holds the GIL for, measured on this machine under load: ``json.loads`` ~0.9 ms for
# 37 kB, then the validation ~9 us an obstacle (within the move tolerance of its cached twin) to
# ~30 us (a new shape). Each piece starts in a quiet window of the loop (``quiet``, in seconds): a
# piece overlapping the loop's wake-up delays it by up to the GIL's switch interval.
PARSE_S_PER_BYTE = 25e-9
CHECK_S_PER_OBSTACLE = 9e-6


class Ring:
    """The last ``size`` float samples (fixed memory) and their median / p99."""

    def __init__(self, size: int = LATENCY_SAMPLES) -> None:
        self._x = np.full(size, np.nan)
        self.count = 0

    def add(self, x: float) -> None:
        self._x[self.count % self._x.size] = x
        self.count += 1

    def quantile(self, q: float) -> float | None:
        n = min(self.count, self._x.size)
        return float(np.percentile(self._x[:n], q)) if n else None


def set_age(msg: ObstacleSet, now: float) -> float:
    """Age of a set (s) by its stamps, see the module docstring."""
    if msg.stamp > 0 and abs(now - msg.stamp) < LIVE_CLOCK:
        return now - msg.stamp
    if msg.sent > 0:
        return now - msg.sent
    return 0.0


class Intake:
    """Mailbox + decoding thread of one motion node. ``apply_set(msg, latency_ms)`` and
    ``apply_target(msg)`` are called from the intake thread; the loop polls :meth:`joint_state`."""

    def __init__(
        self,
        robot: Robot,
        apply_set: Callable[[ObstacleSet, float | None, float], None],
        apply_target: Callable[[Target], None],
        *,
        move_tolerance: float,
        max_set_age: float,
        realtime_priority: int = 0,
        quiet: Callable[[float], None] | None = None,
    ) -> None:
        self.robot = robot
        self._apply_set = apply_set
        self._apply_target = apply_target
        self.move_tolerance = move_tolerance
        self.max_set_age = max_set_age
        self.realtime_priority = realtime_priority
        self.quiet = quiet  # waits for a quiet window of the loop this long (s) before a long piece
        self.lock = threading.Lock()
        self._wake = threading.Event()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._raw_sets: deque[tuple[bytes, float, str]] = deque()  # undecoded sets, arrival (Unix), key
        self._unchecked: deque[tuple[bytes, float, str]] = deque()  # older sets to validate (intake thread)
        self._target: Target | None = None
        self._joint_state: tuple[JointState, float] | None = None  # state, its time (Unix)
        self.cache: dict = {}  # decode cache (intake thread only), see ObstacleSet.from_bytes
        self.counts: Counter = Counter()
        self.rejected: Counter = Counter()
        self.last_rejection = ""
        self.latencies_ms = Ring()  # sent -> decoded and validated
        self.transport_ms = Ring()  # sent -> in the subscriber callback
        self.latest_target: bytes | None = None  # the last accepted target, for the queryable

    # -- Zenoh's threads ---------------------------------------------------------------------------
    def reject(self, key: str, exc: ProtocolError) -> None:
        with self.lock:
            self.rejected[exc.reason] += 1
            self.last_rejection = f"{key}: {exc}"[:500]

    def on_obstacles(self, payload: bytes, key: str) -> None:
        arrived = time.time()
        with self.lock:
            if len(self._raw_sets) >= QUEUE:
                self._raw_sets.popleft()
                self.counts["obstacle_sets_shed"] += 1
            self._raw_sets.append((payload, arrived, key))
            self.counts["obstacle_sets_received"] += 1
        self._wake.set()

    def _checked(self, key: str, decode: Callable[[], Any], check: Callable[[Any], Any], field: str) -> Any:
        """The decoded message, or None when it is malformed or fails the robot's check (counted)."""
        try:
            msg = decode()
            check(msg)
        except ProtocolError as exc:
            self.reject(key, exc)
            return None
        except RobotError as exc:
            self.reject(key, ProtocolError(str(exc), field=field, reason="value"))
            return None
        return msg

    def on_target(self, payload: bytes, key: str) -> None:
        msg = self._checked(key, lambda: Target.from_bytes(payload),
                            lambda m: self.robot.check_reachable(m.position, "target.position"), "target.position")  # fmt: skip
        if msg is None:
            return
        with self.lock:
            self._target = msg
            self.latest_target = bytes(payload)
            self.counts["targets_received"] += 1
        self._wake.set()

    def on_joint_state(self, payload: bytes, key: str) -> None:
        msg = self._checked(key, lambda: JointState.from_bytes(payload, self.robot.nq),
                            lambda m: self.robot.check_joints(m.positions, "joint_state.positions"), "joint_state.positions")  # fmt: skip
        if msg is None:
            return
        now = time.time()
        # by stamp when given as a live clock; a stamp from elsewhere (0, a replay) counts from now
        at = msg.stamp if msg.stamp > 0 and abs(now - msg.stamp) < LIVE_CLOCK else now
        with self.lock:
            self._joint_state = (msg, at)
            self.counts["joint_states_received"] += 1

    # -- the loop ----------------------------------------------------------------------------------
    def joint_state(self) -> tuple[JointState, float] | None:
        """The newest joint state and its time (Unix s: its stamp, or when it arrived)."""
        return self._joint_state  # one reference read: atomic

    # -- the intake thread -------------------------------------------------------------------------
    def start(self) -> None:
        self._thread = threading.Thread(target=self._run, name="ppc-intake", daemon=True)
        self._thread.start()

    def close(self) -> None:
        self._stop.set()
        self._wake.set()
        if self._thread is not None:
            self._thread.join(5.0)
            self._thread = None

    def _run(self) -> None:
        # Below the loop's priority but above other processes: a thread preempted while it holds
        # the GIL would stall the real-time loop (priority inversion) on a loaded machine.
        if self.realtime_priority > 0:
            set_realtime(self.realtime_priority)
        while not self._stop.is_set():
            self._wake.wait(0.1)
            self._wake.clear()
            t0 = time.perf_counter()
            try:
                self.process()
            except Exception as exc:  # a bug must not stop the intake: count it, say it, go on
                with self.lock:
                    self.counts["intake_errors"] += 1
                    self.last_rejection = f"intake: {type(exc).__name__}: {exc}"[:500]
                print(f"ppc motion-node: intake: {type(exc).__name__}: {exc}", file=sys.stderr, flush=True)
            # at most ~80 % of a core at that priority, whatever the load: the rest is shed
            time.sleep(0.25 * (time.perf_counter() - t0))

    def process(self, recovering: bool = False) -> None:
        """Decode and hand over what is waiting (the intake thread; at start, the caller's, with
        ``recovering``: a set from the queryable is applied whatever its age, since nothing newer
        is known; its age counts towards the hold timeout)."""
        with self.lock:
            batch, self._raw_sets = self._raw_sets, deque()
            target, self._target = self._target, None
            if batch:  # older sets join the backlog to validate; the oldest beyond QUEUE are shed
                self._unchecked.extend(batch.popleft() for _ in range(len(batch) - 1))
                while len(self._unchecked) > QUEUE:
                    self._unchecked.popleft()
                    self.counts["obstacle_sets_shed"] += 1
        if target is not None:
            self._apply_target(target)
        if batch:
            self._take_set(*batch.pop(), recovering=recovering)
        # validated for the counts only (a newer set was applied), while no newer set waits: a
        # newer set is applied first, and the backlog waits for the next quiet moment
        while self._unchecked and not self._raw_sets:
            payload, _, key = self._unchecked.popleft()
            self._wait(PARSE_S_PER_BYTE * len(payload))
            try:
                ObstacleSet.from_bytes(payload, pause=self._pause)
            except ProtocolError as exc:
                self.reject(key, exc)

    def _take_set(self, payload: bytes, arrived: float, key: str, recovering: bool = False) -> None:
        self._wait(PARSE_S_PER_BYTE * len(payload))
        try:
            msg = ObstacleSet.from_bytes(payload, self.cache, self.move_tolerance, pause=self._pause)
        except ProtocolError as exc:
            self.reject(key, exc)
            return
        now = time.time()
        latency = (now - msg.sent) * 1e3 if msg.sent > 0 else None
        with self.lock:
            if latency is not None:
                self.latencies_ms.add(latency)
                self.transport_ms.add((arrived - msg.sent) * 1e3)
        age = set_age(msg, now)
        if abs(age) > self.max_set_age and not recovering:
            with self.lock:
                self.counts["obstacle_sets_stale"] += 1
                self.last_rejection = (
                    f"{key}: set {msg.seq} is {age:.3f} s old (limit {self.max_set_age:g} s): not applied"
                )
            return
        self._apply_set(msg, latency, age)

    def _wait(self, seconds: float) -> None:
        if self.quiet is not None:
            self.quiet(seconds)

    def _pause(self, obstacles: int) -> None:
        self._wait(CHECK_S_PER_OBSTACLE * obstacles)

    def forget(self, ids: set[str]) -> None:
        """Decode these ids afresh next time (no tolerance): used for obstacles left out of the
        generator, so that a stop is released as soon as the exact shape allows it."""
        for i in ids:
            self.cache.pop(i, None)
