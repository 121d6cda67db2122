"""The wire protocol: key expressions and message schemas, version 1 (``docs/protocol.md``).

Obstacles, target, state, joint command and joint state are UTF-8 JSON objects with ``"schema": 1``;
RGB-D frames are one binary blob (:data:`RGBD_HEADER` then colour then depth). Positions are metres in
the robot base frame, angles radians, times seconds (``stamp``: Unix time; ``time``: the motion
node's clock). Decoding is strict: anything malformed raises :class:`ProtocolError` naming the key
and field, with a short ``reason`` the receiver counts (``parse``, ``schema``, ``missing``, ``type``,
``length``, ``nonfinite``, ``value``, ``size``). Conversions exist only to and from
``Superellipsoid`` and ``motion.avoidance.Obstacle``; everything else is plain arrays.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np
from numpy.typing import NDArray

from motion.validation import check_keys, number, string, vector
from pipeline.errors import ProtocolError
from pipeline.protocol.obstacles import warnings_from_wire
from pipeline.protocol.wire import SCHEMA, counter, dumps, finite_list, load, optional, table

STATUSES = ("waiting", "moving", "reached", "holding", "stopped", "error")  # "escaping" is "moving" + detail


# -- target ------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Target:
    """A new target: ``position`` (3,) metres, base frame; optional ``orientation`` [w, x, y, z]."""

    position: NDArray[np.float64]
    orientation: NDArray[np.float64] | None = None
    seq: int = 0
    stamp: float = 0.0

    KIND: ClassVar[str] = "target"
    FIELDS: ClassVar[set[str]] = {"schema", "seq", "stamp", "position", "orientation"}

    def to_bytes(self) -> bytes:
        d: dict[str, Any] = {"schema": SCHEMA, "seq": int(self.seq), "stamp": float(self.stamp)}
        d["position"] = finite_list("target.position", self.position, 3)
        if self.orientation is not None:
            d["orientation"] = finite_list("target.orientation", self.orientation, 4)
        return dumps(self.KIND, d)

    @classmethod
    def from_bytes(cls, payload: bytes | str) -> Target:
        k = cls.KIND
        d = load(payload, k)
        check_keys(k, d, ProtocolError, cls.FIELDS, {"schema", "position"})
        q = None
        if d.get("orientation") is not None:
            q = vector(f"{k}.orientation", d["orientation"], ProtocolError, 4)
            norm = np.linalg.norm(q)
            if norm < 1e-9:
                raise ProtocolError(
                    f"{k}.orientation: quaternion has zero norm", field="orientation", reason="value"
                )
            q = q / norm
        return cls(
            vector(f"{k}.position", d["position"], ProtocolError, 3),
            q,
            seq=counter(f"{k}.seq", optional(d, "seq", 0), 0),
            stamp=number(f"{k}.stamp", optional(d, "stamp", 0.0), ProtocolError),
        )


# -- state -------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class State:
    """What the motion node reports (about 10 times a second and on every status change)."""

    time: float  # s, motion clock since start
    status: str  # one of STATUSES
    joint_positions: NDArray[np.float64]  # rad
    ee_position: NDArray[np.float64]  # m, base frame
    target: NDArray[np.float64]  # m, base frame
    seq: int = 0
    stamp: float = 0.0
    detail: str = ""
    ee_velocity: NDArray[np.float64] = field(default_factory=lambda: np.zeros(3))  # m/s
    distance_to_target: float = 0.0  # m
    obstacles: tuple[str, ...] = ()  # ids of the obstacle set being applied
    obstacle_seq: int = -1  # seq of that set (-1: none yet)
    obstacle_frame: int = -1
    min_level: float | None = None  # min over obstacles of the end effector's level (1 = surface)
    latency_ms: float | None = None  # perception -> motion latency of the last set
    rejected: int = 0  # malformed messages so far
    rejected_by_reason: dict[str, int] = field(default_factory=dict)
    last_rejection: str = ""
    escapes: int = 0
    loop: dict[str, float] = field(default_factory=dict)  # control loop figures, see LOOP_FIELDS
    inputs: dict[str, int] = field(default_factory=dict)  # message counts, see INPUT_FIELDS
    avoid: str | None = None  # what avoids obstacles: "arm" (every moving link) or "tool"
    min_link_clearance: float | None = None  # m, least certified link-obstacle clearance now (None: none)
    min_link_clearance_at: dict[str, str] | None = None  # {"link", "obstacle"} holding it
    perception_warnings: tuple[str, ...] = ()  # warnings of the latest applied obstacle set

    KIND: ClassVar[str] = "state"
    FIELDS: ClassVar[set[str]] = {
        "schema", "seq", "stamp", "time", "status", "detail", "joint_positions", "ee_position", "ee_velocity",
        "target", "distance_to_target", "obstacles", "obstacle_seq", "obstacle_frame", "min_level", "latency_ms",
        "rejected", "rejected_by_reason", "last_rejection", "escapes", "loop", "inputs", "avoid",
        "min_link_clearance", "min_link_clearance_at", "perception_warnings",
    }  # fmt: skip

    def to_dict(self) -> dict[str, Any]:
        k = self.KIND
        if self.status not in STATUSES:
            raise ProtocolError(f"{k}.status: {self.status!r} not one of {STATUSES}", field="status")
        return {
            "schema": SCHEMA,
            "seq": int(self.seq),
            "stamp": float(self.stamp),
            "time": float(self.time),
            "status": self.status,
            "detail": self.detail,
            "joint_positions": finite_list(f"{k}.joint_positions", self.joint_positions),
            "ee_position": finite_list(f"{k}.ee_position", self.ee_position, 3),
            "ee_velocity": finite_list(f"{k}.ee_velocity", self.ee_velocity, 3),
            "target": finite_list(f"{k}.target", self.target, 3),
            "distance_to_target": float(self.distance_to_target),
            "obstacles": list(self.obstacles),
            "obstacle_seq": int(self.obstacle_seq),
            "obstacle_frame": int(self.obstacle_frame),
            "min_level": None if self.min_level is None else float(self.min_level),
            "latency_ms": None if self.latency_ms is None else float(self.latency_ms),
            "rejected": int(self.rejected),
            "rejected_by_reason": {str(r): int(n) for r, n in self.rejected_by_reason.items()},
            "last_rejection": self.last_rejection,
            "escapes": int(self.escapes),
            "loop": {str(n): float(v) for n, v in self.loop.items()},
            "inputs": {str(n): int(v) for n, v in self.inputs.items()},
            "avoid": self.avoid,
            "min_link_clearance": None if self.min_link_clearance is None else float(self.min_link_clearance),
            "min_link_clearance_at": None
            if self.min_link_clearance_at is None
            else {
                "link": str(self.min_link_clearance_at["link"]),
                "obstacle": str(self.min_link_clearance_at["obstacle"]),
            },
            "perception_warnings": list(self.perception_warnings),
        }

    def to_bytes(self) -> bytes:
        return dumps(self.KIND, self.to_dict())

    # long: one field check per line
    @classmethod
    def from_bytes(cls, payload: bytes | str) -> State:
        k = cls.KIND
        d = load(payload, k)
        check_keys(
            k,
            d,
            ProtocolError,
            cls.FIELDS,
            {"schema", "time", "status", "joint_positions", "ee_position", "target"},
        )
        status = string(f"{k}.status", d["status"], ProtocolError)
        if status not in STATUSES:
            raise ProtocolError(
                f"{k}.status: {status!r} not one of {STATUSES}", field="status", reason="value"
            )
        ids = optional(d, "obstacles", [])
        if not isinstance(ids, list):
            raise ProtocolError(f"{k}.obstacles: expected a list of ids", field="obstacles", reason="type")
        by_reason = optional(d, "rejected_by_reason", {})
        if not isinstance(by_reason, dict):
            raise ProtocolError(
                f"{k}.rejected_by_reason: expected an object", field="rejected_by_reason", reason="type"
            )
        nullable = {
            name: None if d.get(name) is None else number(f"{k}.{name}", d[name], ProtocolError)
            for name in ("min_level", "latency_ms", "min_link_clearance")
        }
        at = d.get("min_link_clearance_at")
        if at is not None:
            if not isinstance(at, dict):
                raise ProtocolError(
                    f"{k}.min_link_clearance_at: expected an object",
                    field="min_link_clearance_at",
                    reason="type",
                )
            check_keys(
                f"{k}.min_link_clearance_at", at, ProtocolError, {"link", "obstacle"}, {"link", "obstacle"}
            )
            at = {
                n: string(f"{k}.min_link_clearance_at.{n}", at[n], ProtocolError, max_len=64)
                for n in ("link", "obstacle")
            }
        avoid = d.get("avoid")
        return cls(
            time=number(f"{k}.time", d["time"], ProtocolError),
            status=status,
            joint_positions=vector(f"{k}.joint_positions", d["joint_positions"], ProtocolError),
            ee_position=vector(f"{k}.ee_position", d["ee_position"], ProtocolError, 3),
            target=vector(f"{k}.target", d["target"], ProtocolError, 3),
            seq=counter(f"{k}.seq", optional(d, "seq", 0), 0),
            stamp=number(f"{k}.stamp", optional(d, "stamp", 0.0), ProtocolError),
            detail=string(f"{k}.detail", optional(d, "detail", ""), ProtocolError, max_len=1000),
            ee_velocity=vector(
                f"{k}.ee_velocity", optional(d, "ee_velocity", [0.0, 0.0, 0.0]), ProtocolError, 3
            ),
            distance_to_target=number(
                f"{k}.distance_to_target", optional(d, "distance_to_target", 0.0), ProtocolError
            ),
            obstacles=tuple(
                string(f"{k}.obstacles[{i}]", x, ProtocolError, max_len=64) for i, x in enumerate(ids)
            ),
            obstacle_seq=counter(f"{k}.obstacle_seq", optional(d, "obstacle_seq", -1), -1),
            obstacle_frame=counter(f"{k}.obstacle_frame", optional(d, "obstacle_frame", -1), -1),
            rejected=counter(f"{k}.rejected", optional(d, "rejected", 0), 0),
            rejected_by_reason={
                str(r): counter(f"{k}.rejected_by_reason.{r}", n, 0) for r, n in by_reason.items()
            },
            last_rejection=string(
                f"{k}.last_rejection", optional(d, "last_rejection", ""), ProtocolError, max_len=1000
            ),
            escapes=counter(f"{k}.escapes", optional(d, "escapes", 0), 0),
            loop={str(n): number(f"{k}.loop.{n}", v, ProtocolError) for n, v in table(k, d, "loop").items()},
            inputs={str(n): counter(f"{k}.inputs.{n}", v, 0) for n, v in table(k, d, "inputs").items()},
            avoid=None if avoid is None else string(f"{k}.avoid", avoid, ProtocolError, max_len=16),
            min_link_clearance_at=at,
            perception_warnings=warnings_from_wire(
                f"{k}.perception_warnings", optional(d, "perception_warnings", [])
            ),
            **nullable,
        )


# -- joints ------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class JointCommand:
    """motion -> driver: desired joint positions (rad) and velocities (rad/s) at motion time ``time``."""

    positions: NDArray[np.float64]
    velocities: NDArray[np.float64]
    time: float = 0.0
    seq: int = 0
    stamp: float = 0.0

    KIND: ClassVar[str] = "joint_command"
    FIELDS: ClassVar[set[str]] = {"schema", "seq", "stamp", "time", "positions", "velocities"}

    def to_bytes(self) -> bytes:
        k = self.KIND
        q = finite_list(f"{k}.positions", self.positions)
        return dumps(k, {"schema": SCHEMA, "seq": int(self.seq), "stamp": float(self.stamp), "time": float(self.time),
                          "positions": q, "velocities": finite_list(f"{k}.velocities", self.velocities, len(q))})  # fmt: skip

    @classmethod
    def from_bytes(cls, payload: bytes | str, n_joints: int | None = None) -> JointCommand:
        k = cls.KIND
        d = load(payload, k)
        check_keys(k, d, ProtocolError, cls.FIELDS, {"schema", "positions", "velocities"})
        q = vector(f"{k}.positions", d["positions"], ProtocolError, n_joints)
        return cls(q, vector(f"{k}.velocities", d["velocities"], ProtocolError, q.size), time=number(f"{k}.time", optional(d, "time", 0.0), ProtocolError),
                   seq=counter(f"{k}.seq", optional(d, "seq", 0), 0), stamp=number(f"{k}.stamp", optional(d, "stamp", 0.0), ProtocolError))  # fmt: skip


@dataclass(frozen=True)
class JointState:
    """driver -> motion: measured joint positions (rad) and, optionally, velocities (rad/s)."""

    positions: NDArray[np.float64]
    velocities: NDArray[np.float64] | None = None
    seq: int = 0
    stamp: float = 0.0

    KIND: ClassVar[str] = "joint_state"
    FIELDS: ClassVar[set[str]] = {"schema", "seq", "stamp", "positions", "velocities"}

    def to_bytes(self) -> bytes:
        k = self.KIND
        q = finite_list(f"{k}.positions", self.positions)
        d: dict[str, Any] = {
            "schema": SCHEMA,
            "seq": int(self.seq),
            "stamp": float(self.stamp),
            "positions": q,
        }
        if self.velocities is not None:
            d["velocities"] = finite_list(f"{k}.velocities", self.velocities, len(q))
        return dumps(k, d)

    @classmethod
    def from_bytes(cls, payload: bytes | str, n_joints: int | None = None) -> JointState:
        k = cls.KIND
        d = load(payload, k)
        check_keys(k, d, ProtocolError, cls.FIELDS, {"schema", "positions"})
        q = vector(f"{k}.positions", d["positions"], ProtocolError, n_joints)
        v = (
            None
            if d.get("velocities") is None
            else vector(f"{k}.velocities", d["velocities"], ProtocolError, q.size)
        )
        return cls(
            q,
            v,
            seq=counter(f"{k}.seq", optional(d, "seq", 0), 0),
            stamp=number(f"{k}.stamp", optional(d, "stamp", 0.0), ProtocolError),
        )
