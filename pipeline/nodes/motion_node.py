"""The motion node: PPC generator + CLIK at a fixed rate (1 kHz) in real time, driven over Zenoh,
with every moving link of the arm kept out of every obstacle (``avoid="arm"``, the default:
:mod:`pipeline.nodes.arm_command`) or the tool point only (``avoid="tool"``).

Inputs (docs/protocol.md): obstacle sets on ``<prefix>/obstacles``, targets on ``<prefix>/target``,
with ``external`` the robot's joint state on ``<prefix>/joint_state``. Outputs: ``<prefix>/state``
(``state_rate`` Hz and on every status change; also a queryable), ``<prefix>/target`` queryable
(the target being pursued), ``<prefix>/joint_command`` every cycle with ``external``.

Threads: Zenoh's callbacks fill the :class:`~pipeline.nodes.intake.Intake`; its thread decodes the
newest obstacle set and applies it under ``lock``, each long step started right after a cycle
(:meth:`Deadlines.wait_quiet`); the control loop (the caller's thread) takes the lock without
waiting: when the intake holds it, the cycle still sends its command, held where it is (the last
certified configuration), and the generator catches up on the next cycle (real time is kept).
Measuring the arm and publishing the state run on the reporter's thread
(:mod:`pipeline.nodes.reporter`), in the loop's idle time, so a control cycle is only the motion. (Applying on the
loop's own thread between cycles was measured worse: a changed 64-obstacle set costs 0.9-2 ms
there, more than one period's slack, 7-8 % missed deadlines against 0.8-1.9 %.) The
loop runs at SCHED_FIFO priority 10 where allowed, the intake and Zenoh's callbacks at 5 (a thread
preempted by another process while it holds the GIL would stall the loop), large sets are parsed
between two cycles, and the objects existing at start are frozen out of the garbage collector.

Phases of the motion, and why each keeps the arm where the method allows it:
- ``idle``: nothing to do (no target, no set, no joint state). The command is the measured joint
  state (``external``) with zero velocity: nothing moves an arm without a target.
- ``moving``: the generator's point advances one cycle; CLIK receives the point before the step and
  the displacement over the cycle as velocity, exactly as ``ppc simulate`` drives an arm
  (``motion.scenes.arm_run``), so the commanded tool follows the generator's certified states and
  never a velocity the integrator did not take; with the whole arm, ``WholeArm`` does the same and
  accepts a cycle only when every link stays out. Starting to move re-syncs the generator to the
  measured tool (zero velocity) and holds the measured orientation: no jump, no swing. Obstacle
  and target events go to the whole-arm controller when there is one (``ArmCommand.events``), so
  its link barriers re-activate with the generator's.
- ``braking``: a stop or hold condition: the generator's own target is the point where braking
  began (the barrier guarantee holds, every obstacle still avoided) for at most ``brake_time`` s
  or until the tool speed is below ``rest_speed``; then ``rest``.
- ``rest``: the command is constant (zero velocity) until the condition clears.

Watchdogs: a measured joint further than ``max_command_gap`` from its command (the arm does not
follow: stuck, or a collision) re-syncs the command to the measured state and holds for
``gap_hold`` s; the kinematic tool further than ``lost_tracking`` from the generator's point
(CLIK at a joint or speed limit) stops the motion until the next set or target.
"""

from __future__ import annotations

import gc
import sys
import threading
import time
from typing import Any

import numpy as np

from motion.avoidance import ObstacleArrays, warm_up
from motion.generator import Generator, GeneratorError
from motion.robot.model import RobotError, load_robot
from pipeline.bus import Bus
from pipeline.errors import NodeError
from pipeline.nodes.arm_command import ArmCommand
from pipeline.nodes.arm_links import LinkMonitor, moving_links
from pipeline.nodes.deadlines import Deadlines, keep_awake, set_realtime, stop_pollers
from pipeline.nodes.exclusive import DriverClaim
from pipeline.nodes.intake import Intake
from pipeline.nodes.motion_config import DEFAULT_START_DEG, MotionNodeConfig
from pipeline.nodes.motion_report import Report
from pipeline.nodes.obstacle_sets import containing
from pipeline.nodes.recorder import Recorder
from pipeline.nodes.reporter import Reporter
from pipeline.protocol import JointCommand, ObstacleSet, Target
from pipeline.recording import Recording

__all__ = ["DEFAULT_START_DEG", "MotionNode", "MotionNodeConfig"]

KEEP_EVENTS = 100  # generator events kept (the list would grow with every set and target)
# what applying holds the GIL for, 64 obstacles, this machine: a changed set ~0.6-0.9 ms (the generator
# restacks and re-activates, the whole arm restacks its link pairs vectorised), a target ~0.3 ms, an
# unchanged set or the bookkeeping ~0.1 ms. Every piece, however short, starts right after a cycle with
# that much time before the next (a piece overlapping the loop's wake-up delays it by up to the switch
# interval: measured, most missed deadlines were such overlaps)
ARM_EVENT_S = 0.0006
TARGET_EVENT_S = 0.0004
QUICK_S = 0.00015
LOCK_WAIT = 0.5  # of a period: the loop's wait for a set being applied before it holds still


class MotionNode:
    """One motion node on a Bus. Build, :meth:`start`, then :meth:`run` in the loop's thread."""

    def __init__(self, bus: Bus, recording: Recording, config: MotionNodeConfig) -> None:
        self.bus, self.rec, self.config, self.keys = bus, recording, config, bus.keys
        self.recorder = Recorder(recording)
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
        self.links = moving_links(self.robot)  # the capsules a joint moves (arm_links docstring)
        self.arm = ArmCommand(self.robot, q0, self.dt, measured=not config.external, avoid=config.avoid,
                              links=self.links, arm_options=config.arm_options)  # fmt: skip
        self.monitor = LinkMonitor(self.links)
        self.warnings: tuple[str, ...] = ()  # perception's warnings of the latest applied set
        p0 = self.robot.tool_position(q0)
        self.final_target = None if config.target is None else np.asarray(config.target, float)
        try:
            self.gen = Generator(p0, p0, dynamics=config.dynamics, options=config.options, dt=self.dt)
        except GeneratorError as exc:
            raise NodeError(str(exc)) from exc
        self.lock = threading.Lock()  # the generator and the node's set/target state
        helper_priority = max(1, config.realtime_priority // 2) if config.realtime else 0  # intake, reporter
        self.intake = Intake(self.robot, self._apply_set, self._apply_target, move_tolerance=config.move_tolerance,
                             max_set_age=config.max_set_age,
                             realtime_priority=helper_priority,
                             quiet=lambda s: self.deadlines.wait_quiet(s))  # fmt: skip
        self.claim = DriverClaim(bus)
        self.deadlines = Deadlines(self.dt, config.busy_wait, catch_up=not config.external)
        self.report = Report(self)
        self.reporter = Reporter(self, config.state_rate, realtime_priority=helper_priority)
        self.realtime = False
        self.status, self.detail = "waiting", ""
        self.phase = "idle"
        self._retarget = self.final_target is not None
        self._problem: str | None = None  # why the motion must stop (an obstacle set or target)
        self._last_set: ObstacleSet | None = None
        self._have_obstacles = False
        self._last_set_time = time.monotonic()
        self._brake_since = 0.0
        self._gap_until = 0.0  # monotonic time until which a gap fault holds the motion
        self._gap_detail = ""
        self.arr: ObstacleArrays | None = None  # the generator's obstacles, stacked for levels
        self.ids: tuple[str, ...] = ()
        self.set_seq, self.set_frame = -1, -1
        self.last_latency: float | None = None
        self.counts = {"holds": 0, "stops": 0, "applied": 0, "deferred": 0, "gap_faults": 0, "faults": 0}
        self.ee = p0.copy()
        self.ee_velocity = np.zeros(3)

    # -- inputs (intake thread) ---------------------------------------------------------------------
    def _apply_target(self, msg: Target) -> None:
        """A new target: the set is re-checked against it, then the generator re-targeted here (not
        on the control thread)."""
        self.deadlines.wait_quiet(QUICK_S)
        with self.lock:
            self.final_target = msg.position.copy()
            self.recorder.event("target", self.report.now(), self.set_frame, self.final_target)
            last = self._last_set
        if last is not None:  # obstacles left out for the old target may be fine for the new one
            self._apply_set(last, self.last_latency, 0.0, count=False)
        self.deadlines.wait_quiet(TARGET_EVENT_S)
        with self.lock:
            if self.phase != "moving" or self._problem is not None:
                self._retarget = True  # the loop re-targets when it moves again
                return
            try:
                self.arm.events(self.gen).set_target(self.final_target)
            except GeneratorError as exc:  # inside an accepted obstacle: stop and say so
                self._problem = str(exc)

    def _apply_set(self, msg: ObstacleSet, latency: float | None, age: float, count: bool = True) -> None:
        """Apply a set by id; an obstacle containing the current point or the target is left out
        and stops the motion (decided on its exact shape: it is not cached with a tolerance)."""
        obstacles = list(msg.obstacles)
        current = {o.id: o for o in self.gen.obstacles}  # (obstacles change on this thread only)
        change = len(current) != len(obstacles) or any(current.get(o.id) is not o for o in obstacles)
        stacked = None
        if change or self._problem is not None:  # (stacked outside the lock, then between two cycles)
            stacked = ObstacleArrays.stack(obstacles, 3) if obstacles else None
            self.deadlines.wait_quiet(ARM_EVENT_S)
        else:
            self.deadlines.wait_quiet(QUICK_S)
        with self.lock:
            self._last_set = msg
            if count:  # (a re-check for a new target does not make the set newer)
                self._last_set_time = time.monotonic() - max(0.0, age)
            self.set_seq, self.set_frame, self.last_latency = msg.seq, msg.frame, latency
            self._have_obstacles = True
            self.counts["applied"] += count
            if msg.warnings != self.warnings:
                self.warnings = msg.warnings
                self.recorder.event("warnings", self.report.now(), msg.frame, msg.warnings)
            current = {o.id: o for o in self.gen.obstacles}
            if (
                self._problem is None
                and len(current) == len(obstacles)
                and all(current.get(o.id) is o for o in obstacles)
            ):
                return  # the same obstacles (or only noise): the generator keeps what it has
            if stacked is None and obstacles:  # (a problem arose meanwhile: decided on the exact shapes)
                stacked = ObstacleArrays.stack(obstacles, 3)
            hold = None if self.phase == "moving" else self.gen.target  # the hold point must stay outside too
            # the generator's point and the arm's own tool (it may lag the point by centimetres:
            # an obstacle whose surface passes between them would otherwise be accepted around it)
            q = self.arm.q if self.arm.measured is None else self.arm.measured
            inside, tool_inside, target_inside, hold_inside = containing(
                obstacles, stacked, self.gen.position, self.robot.tool_position(q), self.final_target, hold
            )
            inside += [i for i in tool_inside if i not in inside]
            bad = set(inside) | set(target_inside)
            keep = [o for o in obstacles if o.id not in bad]
            events = self.arm.events(self.gen)
            if set(hold_inside) - bad:
                events.set_target(self.gen.position)
            previous = self._problem
            try:
                events.set_obstacles(keep)  # by id; a refused set changes nothing
                if inside:
                    self._problem = (
                        f"current position inside obstacle {', '.join(map(repr, inside))} of set {msg.seq}"
                    )
                elif target_inside:
                    self._problem = (
                        f"target inside obstacle {', '.join(map(repr, target_inside))} of set {msg.seq}"
                    )
                else:
                    self._problem = None
            except GeneratorError as exc:  # e.g. on a surface by rounding: refused as a whole, keep running
                self._problem = f"obstacle set {msg.seq} refused: {exc}"
            self.counts["stops"] += bool(self._problem and self._problem != previous)
            applied = self.gen.obstacles
            self.ids = tuple(o.id for o in applied)
            as_sent = len(applied) == len(obstacles) and all(x is y for x, y in zip(applied, obstacles))
            self.arr = stacked if as_sent else ObstacleArrays.stack(applied, 3) if applied else None
            self.monitor.set_obstacles(applied, self.arr)
            self.arm.set_obstacles(applied, self.arr)
            self.report.record_set(msg, latency, len(self.ids))
            if len(self.gen.events) > 2 * KEEP_EVENTS:  # the node reports its own events: bounded memory
                del self.gen.events[:-KEEP_EVENTS]
        self.intake.forget(bad)

    # -- mode (loop thread, under the lock) ---------------------------------------------------------
    def _wanted(self, now: float) -> tuple[str | None, str]:
        """(status if the motion must stay still, detail), or (None, "") to move."""
        c = self.config
        if c.external:
            js = self.intake.joint_state()
            if js is None:
                return "waiting", "no joint state yet"
            age = time.time() - js[1]
            if age > c.joint_state_timeout:
                return "holding", f"joint state {age:.3f} s old (limit {c.joint_state_timeout:g} s)"
            if now < self._gap_until:
                return "holding", self._gap_detail
        if self._problem is not None:
            return "stopped", self._problem
        if self.final_target is None:
            return "waiting", "no target yet"
        if c.wait_for_obstacles and not self._have_obstacles:
            return "waiting", "no obstacle set yet"
        age = now - self._last_set_time
        if c.hold_timeout > 0 and self._have_obstacles and age > c.hold_timeout:
            return "holding", f"no obstacle set for {age:.1f} s"
        return None, ""

    def _resync(self) -> None:
        """Start from the arm as it is (see :meth:`ArmCommand.resync`)."""
        problem = self.arm.resync(self.gen)
        if problem is not None:
            self._problem = problem

    def _update_mode(self, now: float) -> None:
        still, detail = self._wanted(now)
        if still is None and self.final_target is not None and (self.phase != "moving" or self._retarget):
            if self.phase in ("idle", "rest"):
                self._resync()
            try:  # (final_target is not None: _wanted says "waiting" without one)
                self.arm.events(self.gen).set_target(self.final_target)
                self.phase, self._retarget = "moving", False
            except GeneratorError as exc:  # target inside an accepted obstacle
                self._problem = str(exc)
                still, detail = "stopped", str(exc)
        if still is not None and self.phase == "moving":
            self.arm.events(self.gen).set_target(self.gen.position)  # brake here, every obstacle avoided
            self.phase, self._brake_since = "braking", now
            self.counts["holds"] += still == "holding"
        status = still
        if self.phase == "braking":
            speed = float(np.linalg.norm(self.ee_velocity))
            if speed < self.config.rest_speed or now - self._brake_since > self.config.brake_time:
                self.gen.set_state(self.gen.position)  # zero velocity from here on
                self.arm.events(self.gen).set_target(self.gen.position)
                self.phase, self.ee_velocity, self.arm.qdot = "rest", np.zeros(3), np.zeros(self.robot.nq)
            else:
                status, detail = "holding", f"braking: {detail}"
        if status is None:  # (the whole arm's detours are sub-targets of the generator: not reached)
            final = self.final_target is not None and np.array_equal(self.gen.target, self.final_target)
            status = "reached" if self.gen.status == "reached" and final else "moving"
            detail = "escaping a local minimum" if self.gen.status == "escaping" else ""
        self.report.set_status(status, detail)

    # -- the arm ------------------------------------------------------------------------------------
    def _drive(self, steps: int) -> None:
        """One cycle of the arm: the generator's step(s) through CLIK, as ``ppc simulate`` does."""
        if self.phase not in ("moving", "braking"):
            self.ee_velocity = np.zeros(3)
            self.arm.still(follow_measured=self.phase == "idle")
            return
        self.ee_velocity, gap = self.arm.follow(self.gen, steps)
        if gap > self.config.lost_tracking:
            self._problem = f"the arm cannot follow the generated motion (tool {gap:.3f} m from it)"
            self.phase = "rest"
            self._resync()

    def _watch_gap(self, now: float) -> None:
        """External: the arm must follow its command within ``max_command_gap``."""
        js = self.intake.joint_state()
        if js is None:
            return
        self.arm.measured = js[0].positions
        if self.phase not in ("moving", "braking"):
            return
        gaps = np.abs(self.arm.q - self.arm.measured)
        j = int(np.argmax(gaps))
        if gaps[j] > self.config.max_command_gap and time.time() - js[1] <= self.config.joint_state_timeout:
            self._gap_detail = (f"arm does not follow: joint {self.robot.joint_names[j]} {gaps[j]:.3f} rad from its "
                                f"command (limit {self.config.max_command_gap:g} rad)")  # fmt: skip
            self._gap_until = now + self.config.gap_hold
            self.counts["gap_faults"] += 1
            self.phase = "rest"
            self._resync()

    def _fault(self, exc: Exception) -> None:
        """An unexpected error in a cycle: constant command at zero velocity, ``stopped`` naming it."""
        self.phase, self.arm.qdot, self.ee_velocity = "rest", np.zeros(self.robot.nq), np.zeros(3)
        self._problem = f"internal error: {type(exc).__name__}: {exc}"
        self.counts["faults"] += 1
        print(f"ppc motion-node: {self._problem}", file=sys.stderr, flush=True)

    def _command(self) -> None:
        if self.config.external:
            if self.arm.measured is None:  # nothing is commanded before the robot reports
                return
            cmd = JointCommand(
                self.arm.q,
                self.arm.qdot,
                time=self.gen.time,
                seq=self.report.next_command(),
                stamp=time.time(),
            )
            self.bus.put(self.keys.joint_command, cmd.to_bytes())
        else:
            self.arm.measured = self.arm.q

    # -- lifetime -----------------------------------------------------------------------------------
    def start(self) -> None:
        """Subscribe, serve, recover the latest set and target, claim the prefix, then be alive."""
        k, c = self.keys, self.config
        if c.realtime:  # Zenoh's callbacks hold the GIL briefly: never preempted while they do
            self.bus.callback_priority = max(1, c.realtime_priority // 2)
        self.bus.subscribe(k.obstacles, self.intake.on_obstacles)
        self.bus.subscribe(k.target, self.intake.on_target)
        if c.external:
            self.bus.subscribe(k.joint_state, self.intake.on_joint_state)
        self.bus.serve_latest(k.state, lambda: self.report.state_bytes)
        if self.rec.enabled:
            self.rec.log_robot_model(self.robot.source)
            self.recorder.start()
        if self.final_target is not None:
            self.recorder.event("target", self.report.now(), -1, self.final_target)
        if c.exclusive:
            self.claim.claim()
        if c.recover:  # a restarted node: the latest target and obstacles from their servers
            if self.final_target is None:
                for payload in self.bus.get(k.target, timeout=0.5)[:1]:
                    self.intake.on_target(payload, k.target)
            for payload in self.bus.get(k.obstacles, timeout=0.5)[-1:]:
                self.intake.on_obstacles(payload, k.obstacles)
            self.intake.process(recovering=True)  # applied before the first state goes out
        self.bus.serve_latest(k.target, lambda: self.intake.latest_target)
        # compile/warm the numba kernels now, not in the first real-time cycles (at rest: no motion)
        self.gen.step()
        self.arm.clik.velocity(self.arm.q, self.gen.position, np.zeros(3))
        self.arm.warm()
        warm_up()  # the obstacle checks' kernels: the first set would compile them on the loop's GIL
        self.report.publish()
        # what exists now (models, kernels, modules: most of the process) is never collected: a full
        # collection then scans only what messages create, not ~1e6 objects while holding the GIL
        gc.collect()
        gc.freeze()
        self.intake.start()
        self.reporter.start()
        self.bus.declare_alive()  # ready: subscribers, queryables and the claim are up

    def run(self, stop: threading.Event) -> dict[str, Any]:
        """Run the loop until ``stop`` is set (or duration / reached); returns the summary."""
        c = self.config
        self.realtime = c.realtime and set_realtime(c.realtime_priority)
        pollers = keep_awake() if c.keep_awake and self.realtime else []
        if self.realtime:
            self.deadlines.busy_wait = min(self.deadlines.busy_wait, 0.00005)  # FIFO wakes on time
        try:
            return self._loop(stop)
        finally:
            stop_pollers(pollers)
            if self.realtime:
                set_realtime(0)
            self.reporter.close()
            self.intake.close()

    def _loop(self, stop: threading.Event) -> dict[str, Any]:  # the 1 kHz loop: one readable piece
        c, dl, rep = self.config, self.deadlines, self.report
        record_every = max(1, round(c.rate / c.record_rate)) if self.rec.enabled else 0
        cycle, dl.owed = 0, 1
        end = None if c.duration is None else time.monotonic() + c.duration
        reached_since: float | None = None
        dl.next = time.perf_counter()
        rep.started = time.monotonic()
        while not stop.is_set() and not self.claim.lost.is_set():
            dl.wait()
            now = time.monotonic()
            # a set being applied: wait (the GIL released, the intake ends sooner), then hold still
            if self.lock.acquire(timeout=max(0.0, dl.next + LOCK_WAIT * dl.period - time.perf_counter())):
                try:
                    if c.external:
                        self._watch_gap(now)
                    self._update_mode(now)
                    n, t = dl.steps_now(), time.perf_counter()
                    self._drive(n)
                    dl.stepped(n, time.perf_counter() - t)
                    # (measuring and the state: the reporter's thread, see pipeline.nodes.reporter)
                    if record_every and cycle % record_every == record_every // 2:
                        rep.record()
                except Exception as exc:  # a bug must not end the commands: hold still and say so
                    self._fault(exc)
                finally:
                    self.lock.release()
            else:  # the intake is applying a set: the command holds, the generator catches up next cycle
                self.counts["deferred"] += 1
                self.arm.defer()
            self._command()
            cycle += 1
            if end is not None and now >= end:
                break
            if c.exit_when_reached:
                reached_since = (reached_since or now) if self.status == "reached" else None
                if reached_since is not None and now - reached_since > 0.2:
                    break
            dl.owe(dl.done())
        self.reporter.close()  # (the last state below is the final one)
        if self.claim.lost.is_set():
            self.report.set_status("error", f"another motion node drives this prefix ({self.claim.rival})")
        with self.lock:
            rep.publish()
        self.recorder.close()
        return rep.summary()
