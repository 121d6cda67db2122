"""What the motion node tells the world: ``ppc/state``, the recording, and the summary at exit.

``min_level`` is measured on the arm's tool (the kinematic model driven by the commands, or the
measured joints with ``external``), not on the generator's point: it is what the arm did. The
least link clearance (:class:`pipeline.nodes.arm_links.LinkMonitor`, a certified lower bound) is
measured on the same joints in the cycle before a state is published and whenever a sample is
recorded (20 + 50 Hz, ~80 us each), in both avoidance modes; the summary keeps its minimum over those samples and, with the
whole arm, the least of every control cycle's certified clearance (``min_link_clearance_cycles``). Memory
is bounded: per-obstacle minimum levels are kept for at most ``MAX_TRACKED`` ids (the lowest
ones), latencies in fixed rings (:class:`pipeline.nodes.intake.Ring`).
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np

import pipeline.recording as rec_paths
from motion.avoidance import point_levels
from pipeline.nodes.arm_links import LinkClearance
from pipeline.protocol import ObstacleSet, State

MAX_TRACKED = 1024  # obstacle ids whose minimum level the summary keeps


class Report:
    """State, recording samples and the summary of one :class:`MotionNode` (its lock held)."""

    def __init__(self, node: Any) -> None:  # a MotionNode (typed loosely: no import circle)
        self.node = node
        self.epoch = time.time() if node.config.epoch is None else node.config.epoch
        self.started = time.monotonic()
        self.state_bytes: bytes | None = None
        self.levels = np.zeros(0)
        self.min_level: dict[str, float] = {}  # least tool level per obstacle id (see _fold)
        self._ids: tuple[str, ...] = ()  # the ids ``_least`` is aligned with
        self._least = np.zeros(0)
        self.penetrated = False
        self.link: LinkClearance | None = None  # the last link measurement
        self.least_link: LinkClearance | None = None  # the least link clearance measured so far
        self._state_seq = 0
        self._cmd_seq = 0

    def now(self) -> float:
        """Seconds on the recording's ``time`` timeline."""
        return time.time() - self.epoch

    def next_command(self) -> int:
        self._cmd_seq += 1
        return self._cmd_seq

    def set_status(self, status: str, detail: str) -> None:
        n = self.node
        changed = status != n.status
        n.status, n.detail = status, detail
        if changed:
            n.recorder.event("status", self.now(), n.set_frame, (status, detail))
            self.publish()

    def record_set(self, msg: ObstacleSet, latency: float | None, count: int) -> None:
        t, rec = self.now(), self.node.recorder
        rec.event("scalar", t, msg.frame, (rec_paths.OBSTACLE_COUNT, count))
        if latency is not None:
            rec.event("scalar", t, msg.frame, (rec_paths.LATENCY, latency))

    def measure(self) -> None:
        """Tool position of the (measured) arm and its levels; tracks the minimum per id (in an
        array aligned with the applied ids, folded into ``min_level`` when they change: ~10 us)."""
        n = self.node
        q = n.arm.q if n.arm.measured is None else n.arm.measured
        n.ee = n.robot.tool_position(q)
        arr, ids = n.arr, n.ids
        if ids is not self._ids and ids != self._ids:
            self._fold()
            self._ids = ids
            self._least = np.full(len(ids), math.inf)
        if arr is None or len(arr.exponent) != len(ids):
            self.levels = np.zeros(0)
            return
        self.levels = point_levels(arr, n.ee)
        np.minimum(self._least, self.levels, out=self._least)
        if self.levels.min() < 1.0:
            self.penetrated = True

    def _fold(self) -> None:
        """The minimum levels of the ids being tracked into ``min_level`` (bounded)."""
        for oid, lv in zip(self._ids, self._least.tolist()):
            if lv < self.min_level.get(oid, math.inf):
                self.min_level[oid] = lv
        self._least = np.full(len(self._ids), math.inf)
        if len(self.min_level) > MAX_TRACKED:
            keep = sorted(self.min_level.items(), key=lambda kv: kv[1])[: MAX_TRACKED // 2]
            self.min_level = dict(keep)

    def measure_links(self) -> None:
        """Least certified clearance of the (measured) arm's moving links; tracks the minimum."""
        n = self.node
        q = n.arm.q if n.arm.measured is None else n.arm.measured
        self.link = n.monitor.least(q)
        if self.link is not None and (
            self.least_link is None or self.link.clearance < self.least_link.clearance
        ):
            self.least_link = self.link

    def state(self) -> State:
        n, intake = self.node, self.node.intake
        with intake.lock:
            rejected = dict(intake.rejected)
            last = intake.last_rejection
            inputs = dict(intake.counts)
        inputs.update({"obstacle_sets_applied": n.counts["applied"], "deferred_cycles": n.counts["deferred"],
                       "gap_faults": n.counts["gap_faults"]})  # fmt: skip
        target = n.final_target if n.final_target is not None else n.gen.target
        q = n.arm.q if n.arm.measured is None else n.arm.measured
        return State(
            time=n.gen.time,
            status=n.status,
            joint_positions=q,
            ee_position=n.ee,
            target=target,
            seq=self._state_seq,
            stamp=time.time(),
            detail=n.detail[:1000],
            ee_velocity=n.ee_velocity,
            distance_to_target=float(np.linalg.norm(n.ee - target)),
            obstacles=n.ids,
            obstacle_seq=n.set_seq,
            obstacle_frame=n.set_frame,
            min_level=float(np.min(self.levels)) if self.levels.size else None,
            latency_ms=n.last_latency,
            rejected=sum(rejected.values()),
            rejected_by_reason=rejected,
            last_rejection=last,
            escapes=int(n.gen.escapes),
            loop=n.deadlines.figures(),
            inputs=inputs,
            avoid=n.config.avoid,
            min_link_clearance=None if self.link is None else self.link.clearance,
            min_link_clearance_at=None
            if self.link is None
            else {"link": self.link.link, "obstacle": self.link.obstacle},
            perception_warnings=n.warnings,
        )

    def publish(self) -> None:
        """Measure the tool (the state says where the arm is now), then build and send the state."""
        self.measure()
        if self.link is None:
            self.measure_links()
        self._state_seq += 1
        self.state_bytes = self.state().to_bytes()
        self.node.bus.put(self.node.keys.state, self.state_bytes)

    def record(self) -> None:
        n = self.node
        q = n.arm.q if n.arm.measured is None else n.arm.measured
        speed = float(np.linalg.norm(n.ee_velocity))
        self.measure_links()
        link = math.nan if self.link is None else self.link.clearance
        n.recorder.sample(
            self.now(), n.set_frame, q.copy(), n.ee.copy(), speed, n.ids, self.levels.copy(), link
        )

    def summary(self) -> dict[str, Any]:
        n, intake = self.node, self.node.intake
        self._fold()
        with intake.lock:
            rejected = dict(intake.rejected)
            counts = dict(intake.counts)
        target = n.final_target
        lat, tr = intake.latencies_ms, intake.transport_ms
        return {
            "node": "motion",
            "status": n.status,
            "detail": n.detail,
            "reached": n.status == "reached",
            "final_distance": None if target is None else float(np.linalg.norm(n.ee - target)),
            "final_ee": n.ee.tolist(),
            "target": None if target is None else target.tolist(),
            "penetrated": bool(self.penetrated),
            "min_level": {k: v for k, v in self.min_level.items() if math.isfinite(v)},
            "obstacle_sets_received": counts.get("obstacle_sets_received", 0),
            "obstacle_sets_applied": n.counts["applied"],
            "obstacle_sets_shed": counts.get("obstacle_sets_shed", 0),
            "obstacle_sets_stale": counts.get("obstacle_sets_stale", 0),
            "latency_ms_median": lat.quantile(50),
            "latency_ms_p99": lat.quantile(99),
            "transport_ms_median": tr.quantile(50),
            "transport_ms_p99": tr.quantile(99),
            "rejected_messages": sum(rejected.values()),
            "rejected_by_reason": rejected,
            "holds": n.counts["holds"],
            "stops": n.counts["stops"],
            "gap_faults": n.counts["gap_faults"],
            "deferred_cycles": n.counts["deferred"],
            "escapes": int(n.gen.escapes),
            "avoid": n.config.avoid,
            "min_link_clearance": None if self.least_link is None else self.least_link.clearance,
            "min_link_clearance_at": None
            if self.least_link is None
            else {"link": self.least_link.link, "obstacle": self.least_link.obstacle},
            "min_link_clearance_cycles": n.arm.least_cycle if math.isfinite(n.arm.least_cycle) else None,
            "reporter_errors": n.reporter.errors,
            "tool_refused": n.arm.guard.refused,  # tool mode: cycles the tool guard refused / halved
            "tool_halved": n.arm.guard.halved,
            "tool_resyncs": n.arm.resyncs,
            "perception_warnings": list(n.warnings),
            "duration": time.monotonic() - self.started,
            "realtime": n.realtime,
            **n.deadlines.stats(),
        }
