"""The perception node's state on the wire (``<prefix>/perception/state``, docs/protocol.md).

Published after every frame the node handles (perceived, failed or rejected; at most 20 times a
second while frames are only rejected) and served by a queryable: how many frames were perceived,
failed and rejected (by reason, the reasons of :class:`ProtocolError`), the last frame's warnings,
its coverage (the safety contract's figure, docs/perception.md), the points the self-filter
removed and where that frame's joint positions came from.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, ClassVar

from motion.validation import check_keys, number, string
from pipeline.errors import ProtocolError
from pipeline.protocol.obstacles import warnings_from_wire
from pipeline.protocol.wire import SCHEMA, counter, dumps, load, optional, table

JOINT_SOURCES = ("frame", "joint_state", "state", "none", "off")


@dataclass(frozen=True)
class PerceptionState:
    """What the perception node reports. Counts since it started; ``last_*`` about the last frame
    it perceived (``last_frame`` -1: none yet); ``coverage`` in [0, 1] or None (not measured);
    ``joints``: where that frame's joint positions came from (one of :data:`JOINT_SOURCES`)."""

    seq: int = 0
    stamp: float = 0.0  # Unix s, when sent
    frames: int = 0  # perceived
    published: int = 0  # obstacle sets sent
    failed: int = 0  # frames that could not be perceived (no depth, bad frame, ...)
    rejected: int = 0  # RGB-D messages rejected before perception
    rejected_by_reason: dict[str, int] = field(default_factory=dict)
    dropped: int = 0  # frames replaced by a newer one before they could be perceived
    last_frame: int = -1
    warnings: tuple[str, ...] = ()
    coverage: float | None = None
    robot_points: int | None = None
    joints: str = "none"
    perceive_ms: float | None = None
    last_failure: str = ""

    KIND: ClassVar[str] = "perception_state"
    FIELDS: ClassVar[set[str]] = {
        "schema", "seq", "stamp", "frames", "published", "failed", "rejected", "rejected_by_reason",
        "dropped", "last_frame", "warnings", "coverage", "robot_points", "joints", "perceive_ms", "last_failure",
    }  # fmt: skip

    def to_bytes(self) -> bytes:
        d: dict[str, Any] = {
            "schema": SCHEMA,
            "seq": int(self.seq),
            "stamp": float(self.stamp),
            "frames": int(self.frames),
            "published": int(self.published),
            "failed": int(self.failed),
            "rejected": int(self.rejected),
            "rejected_by_reason": {str(k): int(v) for k, v in self.rejected_by_reason.items()},
            "dropped": int(self.dropped),
            "last_frame": int(self.last_frame),
            "warnings": list(self.warnings),
            "coverage": None if self.coverage is None else float(self.coverage),
            "robot_points": None if self.robot_points is None else int(self.robot_points),
            "joints": self.joints,
            "perceive_ms": None if self.perceive_ms is None else float(self.perceive_ms),
            "last_failure": self.last_failure,
        }
        return dumps(self.KIND, d)

    @classmethod
    def from_bytes(cls, payload: bytes | str) -> PerceptionState:
        k = cls.KIND
        d = load(payload, k)
        check_keys(k, d, ProtocolError, cls.FIELDS, {"schema", "frames"})
        joints = string(f"{k}.joints", optional(d, "joints", "none"), ProtocolError)
        if joints not in JOINT_SOURCES:
            raise ProtocolError(f"{k}.joints: {joints!r} not one of {JOINT_SOURCES}", field="joints")
        coverage = optional(d, "coverage", None)
        robot_points = optional(d, "robot_points", None)
        ms = optional(d, "perceive_ms", None)
        return cls(
            seq=counter(f"{k}.seq", optional(d, "seq", 0), 0),
            stamp=number(f"{k}.stamp", optional(d, "stamp", 0.0), ProtocolError),
            frames=counter(f"{k}.frames", d["frames"], 0),
            published=counter(f"{k}.published", optional(d, "published", 0), 0),
            failed=counter(f"{k}.failed", optional(d, "failed", 0), 0),
            rejected=counter(f"{k}.rejected", optional(d, "rejected", 0), 0),
            rejected_by_reason={
                str(r): counter(f"{k}.rejected_by_reason.{r}", n, 0)
                for r, n in table(k, d, "rejected_by_reason").items()
            },
            dropped=counter(f"{k}.dropped", optional(d, "dropped", 0), 0),
            last_frame=counter(f"{k}.last_frame", optional(d, "last_frame", -1), -1),
            warnings=warnings_from_wire(f"{k}.warnings", optional(d, "warnings", [])),
            coverage=None
            if coverage is None
            else number(f"{k}.coverage", coverage, ProtocolError, minimum=0.0, maximum=1.0),
            robot_points=None if robot_points is None else counter(f"{k}.robot_points", robot_points, 0),
            joints=joints,
            perceive_ms=None if ms is None else number(f"{k}.perceive_ms", ms, ProtocolError, minimum=0.0),
            last_failure=string(
                f"{k}.last_failure", optional(d, "last_failure", ""), ProtocolError, max_len=1000
            ),
        )
