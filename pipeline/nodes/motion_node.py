"""The motion node: PPC generator + CLIK at a fixed rate (1 kHz) in real time, driven over Zenoh.

Inputs (``pipeline.protocol.messages``): obstacle sets on ``<prefix>/obstacles``, targets on ``<prefix>/target``,
and with ``external`` the robot's joint state on ``<prefix>/joint_state``. Outputs: ``<prefix>/state``
(``state_rate`` Hz and on every status change; also a queryable), ``<prefix>/joint_command`` every
cycle with ``external``. Positions are metres in the robot base frame, joints radians.

Threads: Zenoh's threads decode messages and leave the latest good one in a mailbox (bad ones are
rejected and counted); the control loop (the caller's thread) takes them at the start of a cycle.

Behaviour:
- each obstacle set is applied by id (``Generator.set_obstacles``): a new id is activated from the
  current state, a moved one is re-activated, a missing one removed. A change below ``move_tolerance``
  (perception noise) keeps the obstacle as it was (decided when decoding, see
  ``ObstacleSet.from_bytes``), so it is neither rebuilt nor re-activated every frame.
- an obstacle of a new set that contains the current position (or the target) is left out, and the
  node stops (decelerates to rest with the other obstacles still avoided) with status ``stopped``
  naming it; it moves on when a later set no longer has that problem.
- no obstacle set for ``hold_timeout`` s: status ``holding`` (decelerate to rest and stay); moving
  resumes with the next set. Before the first set and without a target the status is ``waiting``.
- stopping and holding use the generator itself with its target at the current position, so the
  deceleration is the method's own smooth one and the barrier guarantee holds throughout.
- with ``external``: the CLIK integrates its own joint command (position-controlled robot); the first
  joint state initialises it; a joint state older than ``joint_state_timeout`` s holds the motion.
"""

from __future__ import annotations

import math
import sys
import threading
import time
from collections import Counter
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

import pipeline.recording as rec_paths
from motion.avoidance import ObstacleArrays, geometry
from motion.generator import Dynamics, Generator, GeneratorError, GeneratorOptions
from motion.robot.clik import Clik
from motion.robot.model import RobotError, load_robot
from pipeline.bus import Bus
from pipeline.errors import NodeError
from pipeline.protocol import JointCommand, JointState, ObstacleSet, ProtocolError, State, Target
from pipeline.recording import Recording

# EE above the table look point, tool pointing down (see docs/protocol.md "Frames")
DEFAULT_START_DEG = (0.0, -20.0, 0.0, 90.0, 0.0, -70.0, 0.0)
# the paper's experiment (METHOD.md section 5)
DEFAULT_DYNAMICS = Dynamics(alpha=10.5, beta=4.0)


@dataclass
class MotionNodeConfig:
    """Settings of ``ppc motion-node`` (seconds, metres, degrees where named)."""

    robot: str = "lwr4plus"
    start_joints_deg: tuple[float, ...] = DEFAULT_START_DEG
    target: tuple[float, float, float] | None = None
    rate: float = 1000.0  # Hz, control cycle
    dynamics: Dynamics = DEFAULT_DYNAMICS
    options: GeneratorOptions = field(default_factory=GeneratorOptions)
    hold_timeout: float = 1.0  # s without an obstacle set -> holding (0: never)
    wait_for_obstacles: bool = True  # stay still until the first obstacle set arrives
    move_tolerance: float = 0.002  # m, smaller changes of an obstacle are perception noise
    external: bool = False
    joint_state_timeout: float = 0.1  # s
    state_rate: float = 20.0  # Hz
    record_rate: float = 50.0  # Hz
    duration: float | None = None  # s, stop after this long (None: until stopped)
    exit_when_reached: bool = False
    epoch: float | None = None  # Unix time of t = 0 on the recording's ``time`` timeline
    recover: bool = True  # ask the obstacle queryable for the latest set at start
    busy_wait: float = 0.0002  # s, spin this long before each deadline instead of sleeping
    realtime: bool = True  # try SCHED_FIFO for the loop thread (sleep overshoot ~10 us instead of ~65 us)
    realtime_priority: int = 10


@dataclass
class _Mailbox:
    """Latest decoded input of each kind, handed from Zenoh's threads to the loop."""

    lock: threading.Lock = field(default_factory=threading.Lock)
    obstacles: tuple[ObstacleSet, float, float] | None = None  # set, receive time (Unix), latency ms
    target: Target | None = None
    joint_state: tuple[JointState, float] | None = None  # state, receive time (monotonic)
    received_sets: int = 0
    latencies_ms: list[float] = field(default_factory=list)  # sent -> decoded and validated
    transport_ms: list[float] = field(default_factory=list)  # sent -> in the subscriber callback
    rejected: Counter = field(default_factory=Counter)
    last_rejection: str = ""


class Deadlines:
    """Fixed-rate schedule with measurement: lateness of each cycle start and missed deadlines."""

    def __init__(self, period: float, busy_wait: float, capacity: int = 1 << 20) -> None:
        self.period = period
        self.busy_wait = busy_wait
        self.next = time.perf_counter()
        self.lateness = np.zeros(capacity)  # s, cycle start minus its scheduled time
        self.cycles = 0
        self.missed = 0  # cycles whose work ended after the next cycle's scheduled start
        self.skipped = 0  # periods skipped to catch up

    def wait(self) -> None:
        """Sleep until the next scheduled start."""
        while True:
            left = self.next - time.perf_counter()
            if left <= 0:
                break
            if left > self.busy_wait:
                time.sleep(left - self.busy_wait)
            # the last stretch: yield the GIL but do not sleep (sleep overshoots by ~60-100 us)
            elif left > 0:
                time.sleep(0)
        if self.cycles < self.lateness.size:
            self.lateness[self.cycles] = time.perf_counter() - self.next
        self.cycles += 1

    def done(self) -> int:
        """End of a cycle: schedule the next; returns how many periods the next cycle must cover (1
        normally, more after a missed deadline: the motion keeps real time)."""
        now = time.perf_counter()
        self.next += self.period
        if now <= self.next:
            return 1
        self.missed += 1
        behind = int(math.ceil((now - self.next) / self.period))
        self.skipped += behind
        self.next += behind * self.period
        return 1 + behind

    def stats(self) -> dict[str, float]:
        n = min(self.cycles, self.lateness.size)
        lat = self.lateness[:n] * 1e6
        periods = np.diff(lat) + self.period * 1e6 if n > 1 else np.zeros(1)
        jitter = np.abs(periods - self.period * 1e6)
        return {
            "cycles": int(self.cycles),
            "missed_deadlines": int(self.missed),
            "missed_fraction": float(self.missed / max(self.cycles, 1)),
            "lateness_us_median": float(np.median(lat)) if n else 0.0,
            "lateness_us_p99": float(np.percentile(lat, 99)) if n else 0.0,
            "period_jitter_us_median": float(np.median(jitter)),
            "period_jitter_us_p99": float(np.percentile(jitter, 99)),
        }


class Recorder:
    """Logs the loop's samples and events from its own thread, in columns every ``period`` s, so a
    recording costs the 1 kHz loop only a list append per sample (logging one sample of the arm
    row by row takes ~3 ms of Python)."""

    def __init__(self, rec: Recording, period: float = 0.5) -> None:
        self.rec = rec
        self.period = period
        self._samples: list[tuple[Any, ...]] = []
        self._events: list[tuple[Any, ...]] = []
        self._path: list[NDArray[np.float64]] = []
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def start(self) -> None:
        if self.rec.enabled and self._thread is None:
            self._thread = threading.Thread(target=self._run, name="ppc-recorder", daemon=True)
            self._thread.start()

    def sample(self, t: float, frame: int, q: NDArray[np.float64], ee: NDArray[np.float64], speed: float,
               ids: tuple[str, ...], levels: NDArray[np.float64]) -> None:  # fmt: skip
        if self.rec.enabled:
            self._samples.append((t, frame, q, ee, speed, ids, levels))

    def event(self, kind: str, t: float, frame: int, payload: Any) -> None:
        if self.rec.enabled:
            self._events.append((kind, t, frame, payload))

    def _run(self) -> None:
        while not self._stop.wait(self.period):
            self.flush()

    def flush(self) -> None:
        # swapping a list is atomic under the GIL: the loop keeps appending to the new one
        samples, self._samples = self._samples, []
        events, self._events = self._events, []
        r = self.rec
        for kind, t, frame, payload in events:
            r.set_time(t)
            if frame >= 0:
                r.set_frame(frame)
            if kind == "status":
                r.log_status(payload[0], payload[1] or None)
            elif kind == "target":
                r.log_point(rec_paths.TARGET, payload, color=[255, 60, 60], radius=0.015)
            else:
                r.log_scalar(*payload)
        if not samples:
            return
        t = np.array([s[0] for s in samples])
        frames = np.array([s[1] for s in samples])
        frames = None if np.any(frames < 0) else frames
        ee = np.array([s[3] for s in samples])
        r.log_robot_series(t, np.array([s[2] for s in samples]), frames)
        r.log_point_series(rec_paths.EE, t, ee, frames)
        r.log_scalar_series(rec_paths.SPEED, t, [s[4] for s in samples], frames)
        series: dict[str, tuple[list[float], list[float]]] = {}
        for s in samples:
            for oid, lv in zip(s[5], s[6]):
                ts, vs = series.setdefault(oid, ([], []))
                ts.append(s[0])
                vs.append(float(lv) - 1.0)
        for oid, (ts, vs) in series.items():
            r.log_scalar_series(rec_paths.child(rec_paths.CLEARANCE, oid), ts, vs)
        self._path.extend(ee)
        r.set_time(float(t[-1]))
        path = self._path[:: max(1, len(self._path) // 5000)] + [self._path[-1]]
        r.log_path(rec_paths.EE_PATH, np.asarray(path), color=[40, 200, 255])

    def close(self) -> None:
        """Stop the thread and log what is left."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join()
            self._thread = None
        if self.rec.enabled:
            self.flush()


class MotionNode:
    """One motion node on a Bus. Build, then :meth:`run` in the thread that should run the loop."""

    def __init__(self, bus: Bus, recording: Recording, config: MotionNodeConfig) -> None:
        self.bus = bus
        self.rec = recording
        self.recorder = Recorder(recording)
        self.config = config
        self.keys = bus.keys
        self.dt = 1.0 / config.rate
        try:
            self.robot = load_robot(config.robot)
            q0 = self.robot.check_joints(
                np.radians(np.asarray(config.start_joints_deg, float)), "start_joints_deg"
            )
            if config.target is not None:
                self.robot.check_reachable(config.target, "target")
        except RobotError as exc:
            raise NodeError(str(exc)) from exc
        self.q = q0.copy()
        self.qdot = np.zeros(self.robot.nq)
        self.q_measured: NDArray[np.float64] | None = None if config.external else self.q.copy()
        self.clik = Clik(self.robot, dt=self.dt)
        p0 = self.robot.tool_position(self.q)
        self.final_target = None if config.target is None else np.asarray(config.target, float)
        try:
            self.gen = Generator(p0, p0, dynamics=config.dynamics, options=config.options, dt=self.dt)
        except GeneratorError as exc:
            raise NodeError(str(exc)) from exc
        self.mail = _Mailbox()
        self._decode_cache: dict[str, Any] = {}  # used by Zenoh's (single) delivery thread only
        self.deadlines = Deadlines(self.dt, config.busy_wait)
        self.realtime = False
        self.status = "waiting"
        self.detail = ""
        self._hold_reason: str | None = "start"  # generator target is a hold point while set
        self._problem: str | None = None  # an obstacle set or target we could not accept
        self._problem_status = "stopped"
        self._have_obstacles = False
        self._last_set_time = time.monotonic()
        self._set_seq = -1
        self._set_frame = -1
        self._last_latency: float | None = None
        self._arr: ObstacleArrays | None = None
        self._min_level: dict[str, float] = {}
        self._penetrated = False
        self._state_seq = 0
        self._cmd_seq = 0
        self._holds = 0
        self._stops = 0
        self._applied_sets = 0
        self._reached_since: float | None = None
        self._epoch = time.time() if config.epoch is None else config.epoch
        self._state_bytes: bytes | None = None
        self._ee = p0.copy()
        self._start = time.monotonic()

    # -- inputs (Zenoh threads) -------------------------------------------------------------------
    def _reject(self, key: str, exc: ProtocolError) -> None:
        with self.mail.lock:
            self.mail.rejected[exc.reason] += 1
            self.mail.last_rejection = f"{key}: {exc}"[:500]

    def _on_obstacles(self, payload: bytes, key: str) -> None:
        arrived = time.time()
        try:
            msg = ObstacleSet.from_bytes(payload, self._decode_cache, self.config.move_tolerance)
        except ProtocolError as exc:
            self._reject(key, exc)
            return
        now = time.time()
        latency = (now - msg.sent) * 1e3 if msg.sent > 0 else None
        with self.mail.lock:
            self.mail.obstacles = (msg, now, latency)
            self.mail.received_sets += 1
            if latency is not None:
                self.mail.latencies_ms.append(latency)
                self.mail.transport_ms.append((arrived - msg.sent) * 1e3)

    def _on_target(self, payload: bytes, key: str) -> None:
        try:
            msg = Target.from_bytes(payload)
        except ProtocolError as exc:
            self._reject(key, exc)
            return
        with self.mail.lock:
            self.mail.target = msg

    def _on_joint_state(self, payload: bytes, key: str) -> None:
        try:
            msg = JointState.from_bytes(payload, self.robot.nq)
            self.robot.check_joints(msg.positions, "joint_state.positions")
        except ProtocolError as exc:
            self._reject(key, exc)
            return
        except RobotError as exc:
            self._reject(key, ProtocolError(str(exc), field="joint_state.positions", reason="value"))
            return
        with self.mail.lock:
            self.mail.joint_state = (msg, time.monotonic())

    # -- applying inputs (loop thread) -----------------------------------------------------------
    def _take_mail(self) -> None:
        with self.mail.lock:
            obstacles, self.mail.obstacles = self.mail.obstacles, None
            target, self.mail.target = self.mail.target, None
            joint_state = self.mail.joint_state
        if joint_state is not None:
            msg, _ = joint_state
            if self.q_measured is None:  # first joint state: the command starts from the robot
                self.q = msg.positions.copy()
                self.gen.set_state(self.robot.tool_position(self.q))
                self._ee = self.robot.tool_position(self.q)
            self.q_measured = msg.positions
        if target is not None:
            self._apply_target(target)
        if obstacles is not None:
            self._apply_obstacles(*obstacles)

    def _apply_target(self, msg: Target) -> None:
        try:
            self.robot.check_reachable(msg.position, "target.position")
        except RobotError as exc:
            self._reject(self.keys.target, ProtocolError(str(exc), field="target.position", reason="value"))
            return
        self.final_target = msg.position.copy()
        self._problem = None
        self.recorder.event("target", self._now(), self._set_frame, self.final_target)
        self._hold_reason = "retarget"  # _update_mode re-targets the generator

    def _apply_obstacles(self, msg: ObstacleSet, received: float, latency: float | None) -> None:
        self._last_set_time = time.monotonic()
        self._set_seq, self._set_frame = msg.seq, msg.frame
        self._last_latency = latency
        obstacles = msg.obstacles  # perception noise below move_tolerance was absorbed when decoding
        current = {o.id: o for o in self.gen.obstacles}
        if (
            self._problem is None
            and len(current) == len(obstacles)
            and all(current.get(o.id) is o for o in obstacles)
        ):
            self._applied_sets += 1  # the same obstacles (or only noise): the generator keeps what it has
            self._record_set(msg, latency)
            return
        p = self.gen.position
        target = self.final_target
        inside = [o.id for o in obstacles if float(o.shape.level(p)) <= 1.0 + 1e-9]
        target_inside = (
            [] if target is None else [o.id for o in obstacles if float(o.shape.level(target)) <= 1.0 + 1e-9]
        )
        bad = set(inside) | set(target_inside)
        try:
            self.gen.set_obstacles([o for o in obstacles if o.id not in bad])
        except GeneratorError as exc:  # should not happen after the checks above; keep running
            self._problem, self._problem_status = f"obstacle set {msg.seq} refused: {exc}", "stopped"
            self._stops += 1
            return
        self._have_obstacles = True
        self._applied_sets += 1
        self._arr = ObstacleArrays.stack(self.gen.obstacles, 3) if self.gen.obstacles else None
        for o in self.gen.obstacles:
            self._min_level.setdefault(o.id, math.inf)
        previous = self._problem
        if inside:
            self._problem = (
                f"current position inside obstacle {', '.join(map(repr, inside))} of set {msg.seq}"
            )
        elif target_inside:
            self._problem = f"target inside obstacle {', '.join(map(repr, target_inside))} of set {msg.seq}"
        else:
            self._problem = None
        if self._problem and self._problem != previous:
            self._stops += 1
        self._problem_status = "stopped"
        self._record_set(msg, latency)

    def _record_set(self, msg: ObstacleSet, latency: float | None) -> None:
        t = self._now()
        self.recorder.event("scalar", t, msg.frame, (rec_paths.OBSTACLE_COUNT, len(self.gen.obstacles)))
        if latency is not None:
            self.recorder.event("scalar", t, msg.frame, (rec_paths.LATENCY, latency))

    # -- mode ------------------------------------------------------------------------------------
    def _wanted(self, now: float) -> tuple[str | None, str]:
        """(status if the motion must stay still, detail), or (None, "") to move."""
        c = self.config
        if c.external:
            js = self.mail.joint_state
            if js is None:
                return "waiting", "no joint state yet"
            age = now - js[1]
            if age > c.joint_state_timeout:
                return "holding", f"no joint state for {age:.2f} s"
        if self._problem is not None:
            return self._problem_status, self._problem
        if self.final_target is None:
            return "waiting", "no target yet"
        if c.wait_for_obstacles and not self._have_obstacles:
            return "waiting", "no obstacle set yet"
        age = now - self._last_set_time
        if c.hold_timeout > 0 and self._have_obstacles and age > c.hold_timeout:
            return "holding", f"no obstacle set for {age:.1f} s"
        return None, ""

    def _update_mode(self, now: float) -> None:
        status, detail = self._wanted(now)
        if status is not None:
            if self._hold_reason is None or self._hold_reason == "retarget":
                # decelerate to rest where we are, with every accepted obstacle still avoided
                self.gen.set_target(self.gen.position)
                if status == "holding":
                    self._holds += 1
            self._hold_reason = status
        else:
            if self._hold_reason is not None:
                try:
                    self.gen.set_target(self.final_target)
                    self._hold_reason = None
                except GeneratorError as exc:  # target inside an accepted obstacle
                    self._problem, self._problem_status = str(exc), "stopped"
                    status, detail = "stopped", str(exc)
            if status is None:
                status = "reached" if self.gen.status == "reached" else "moving"
                detail = "escaping a local minimum" if self.gen.status == "escaping" else ""
        self._set_status(status, detail)

    def _set_status(self, status: str, detail: str) -> None:
        changed = status != self.status
        self.status, self.detail = status, detail
        if changed:
            self.recorder.event("status", self._now(), self._set_frame, (status, detail))
            self._publish_state()

    # -- outputs ---------------------------------------------------------------------------------
    def _levels(self, p: NDArray[np.float64]) -> NDArray[np.float64]:
        if self._arr is None:
            return np.zeros(0)
        return 1.0 / geometry(self._arr, p).f  # level = h^(1/2m) = 1/f

    def _measure(self) -> None:
        """End-effector position of the (measured) robot and its levels; tracks the minimum."""
        q = self.q if self.q_measured is None else self.q_measured
        self._ee = self.robot.tool_position(q)
        levels = self._levels(self._ee)
        for o, lv in zip(self.gen.obstacles, levels):
            if lv < self._min_level.get(o.id, math.inf):
                self._min_level[o.id] = float(lv)
            if lv < 1.0:
                self._penetrated = True
        self._levels_now = levels

    def state(self) -> State:
        with self.mail.lock:
            rejected = dict(self.mail.rejected)
            last = self.mail.last_rejection
        levels = getattr(self, "_levels_now", np.zeros(0))
        target = self.final_target if self.final_target is not None else self.gen.target
        q = self.q if self.q_measured is None else self.q_measured
        return State(
            time=self.gen.time,
            status=self.status,
            joint_positions=q,
            ee_position=self._ee,
            target=target,
            seq=self._state_seq,
            stamp=time.time(),
            detail=self.detail,
            ee_velocity=self.gen.velocity,
            distance_to_target=float(np.linalg.norm(self._ee - target)),
            obstacles=tuple(o.id for o in self.gen.obstacles),
            obstacle_seq=self._set_seq,
            obstacle_frame=self._set_frame,
            min_level=float(np.min(levels)) if levels.size else None,
            latency_ms=self._last_latency,
            rejected=sum(rejected.values()),
            rejected_by_reason=rejected,
            last_rejection=last,
            escapes=int(self.gen.escapes),
        )

    def _publish_state(self) -> None:
        self._state_seq += 1
        payload = self.state().to_bytes()
        self._state_bytes = payload
        self.bus.put(self.keys.state, payload)

    def _now(self) -> float:
        """Seconds on the recording's ``time`` timeline."""
        return time.time() - self._epoch

    def _record(self) -> None:
        levels = getattr(self, "_levels_now", np.zeros(0))
        ids = tuple(o.id for o in self.gen.obstacles)
        speed = float(np.linalg.norm(self.gen.velocity))
        q = self.q if self.q_measured is None else self.q_measured
        self.recorder.sample(
            self._now(), self._set_frame, q.copy(), self._ee.copy(), speed, ids, levels.copy()
        )

    # -- loop ------------------------------------------------------------------------------------
    def start(self) -> None:
        """Declare subscriptions and the state queryable; recover the latest obstacle set."""
        k = self.keys
        self.bus.subscribe(k.obstacles, self._on_obstacles)
        self.bus.subscribe(k.target, self._on_target)
        if self.config.external:
            self.bus.subscribe(k.joint_state, self._on_joint_state)
        self.bus.serve_latest(k.state, lambda: self._state_bytes)
        if self.rec.enabled:
            self.rec.log_robot_model(self.robot.source)
            self.recorder.start()
        if self.final_target is not None:
            self.recorder.event("target", self._now(), -1, self.final_target)
        if self.config.recover:
            # a restarted motion node: take the current obstacles from perception's queryable
            for payload in self.bus.get(k.obstacles, timeout=0.5):
                self._on_obstacles(payload, k.obstacles)
            self._take_mail()  # applied before the first state goes out
        # compile/warm the numba kernels now, not in the first real-time cycles (at rest: no motion)
        self.gen.step()
        self.clik.velocity(self.q, self.gen.position, self.gen.velocity)
        self._measure()
        self._publish_state()

    def run(self, stop: threading.Event) -> dict[str, Any]:
        """Run the loop until ``stop`` is set (or duration / reached); returns the summary."""
        c = self.config
        state_every = max(1, round(c.rate / c.state_rate))
        record_every = max(1, round(c.rate / c.record_rate)) if self.rec.enabled else 0
        measure_every = max(1, round(c.rate / 100.0))
        dl = self.deadlines
        self.realtime = c.realtime and _set_realtime(c.realtime_priority)
        if self.realtime:
            dl.busy_wait = min(dl.busy_wait, 0.00005)  # FIFO wakes on time: little spinning needed
        try:
            return self._loop(stop, state_every, record_every, measure_every)
        finally:
            if self.realtime:
                _set_realtime(0)

    def _loop(
        self, stop: threading.Event, state_every: int, record_every: int, measure_every: int
    ) -> dict[str, Any]:
        c = self.config
        dl = self.deadlines
        steps = 1
        cycle = 0
        end = None if c.duration is None else time.monotonic() + c.duration
        dl.next = time.perf_counter()
        self._start = time.monotonic()
        while not stop.is_set():
            dl.wait()
            now = time.monotonic()
            self._take_mail()
            self._update_mode(now)
            if steps == 1:
                self.gen.step()
            else:
                self.gen.run(steps, record=False)
            if self.q_measured is not None:  # external: nothing is commanded before the robot reports
                p_des, v_des = self.gen.position, self.gen.velocity
                qdot = self.clik.velocity(self.q, p_des, v_des)
                self.q = self.q + qdot * (self.dt * steps)
                self.qdot = qdot
                if c.external:
                    self._cmd_seq += 1
                    cmd = JointCommand(self.q, qdot, time=self.gen.time, seq=self._cmd_seq, stamp=time.time())
                    self.bus.put(self.keys.joint_command, cmd.to_bytes())
                else:
                    self.q_measured = self.q
            phase = cycle % state_every
            if cycle % measure_every == 0:
                self._measure()
            if phase == 0:
                self._publish_state()
            if record_every and cycle % record_every == record_every // 2:
                self._record()
            cycle += 1
            if end is not None and now >= end:
                break
            if c.exit_when_reached:
                if self.status == "reached":
                    self._reached_since = self._reached_since or now
                    if now - self._reached_since > 0.2:
                        break
                else:
                    self._reached_since = None
            steps = dl.done()
        self._measure()
        self._publish_state()
        self.recorder.close()
        return self.summary()

    def summary(self) -> dict[str, Any]:
        with self.mail.lock:
            lat = list(self.mail.latencies_ms)
            transport = list(self.mail.transport_ms)
            rejected = dict(self.mail.rejected)
            received = self.mail.received_sets
        target = self.final_target
        return {
            "node": "motion",
            "status": self.status,
            "detail": self.detail,
            "reached": self.status == "reached",
            "final_distance": None if target is None else float(np.linalg.norm(self._ee - target)),
            "final_ee": self._ee.tolist(),
            "target": None if target is None else target.tolist(),
            "penetrated": bool(self._penetrated),
            "min_level": {k: v for k, v in self._min_level.items() if math.isfinite(v)},
            "obstacle_sets_received": received,
            "obstacle_sets_applied": self._applied_sets,
            "latency_ms_median": float(np.median(lat)) if lat else None,
            "latency_ms_p99": float(np.percentile(lat, 99)) if lat else None,
            "transport_ms_median": float(np.median(transport)) if transport else None,
            "transport_ms_p99": float(np.percentile(transport, 99)) if transport else None,
            "rejected_messages": sum(rejected.values()),
            "rejected_by_reason": rejected,
            "holds": self._holds,
            "stops": self._stops,
            "escapes": int(self.gen.escapes),
            "duration": time.monotonic() - self._start,
            "realtime": self.realtime,
            **self.deadlines.stats(),
        }


def _set_realtime(priority: int) -> bool:
    """SCHED_FIFO at ``priority`` for the calling thread (0: back to normal). False if not allowed."""
    import os

    try:
        if priority > 0:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
        else:
            os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
        return True
    except (AttributeError, PermissionError, OSError):
        return False


def run_motion_node(
    bus: Bus, recording: Recording, config: MotionNodeConfig, stop: threading.Event | None = None
) -> dict[str, Any]:
    """Build, start and run a node until ``stop`` (or duration/reached); returns its summary."""
    stop = stop or threading.Event()
    node = MotionNode(bus, recording, config)
    node.start()
    # Zenoh's threads decode messages in Python; a short switch interval lets the loop thread take
    # the GIL back within ~0.2 ms instead of the default 5 ms.
    old = sys.getswitchinterval()
    sys.setswitchinterval(0.0002)
    try:
        summary = node.run(stop)
    finally:
        sys.setswitchinterval(old)
    if recording.enabled:
        recording.log_summary(summary)
    return summary
