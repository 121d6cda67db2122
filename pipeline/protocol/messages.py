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

import json
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

from motion.avoidance import Obstacle
from motion.superellipsoid import ShapeError, Superellipsoid
from pipeline.errors import ProtocolError

SCHEMA = 1
MAX_JSON_BYTES = 1 << 20  # a set of 256 obstacles is ~60 kB; anything near this is a mistake
MAX_OBSTACLES = 256
STATUSES = ("waiting", "moving", "reached", "holding", "stopped", "error")  # "escaping" is "moving" + detail
DEFAULT_GAIN = 0.02
DEFAULT_ETA = 0.1


# -- field validation --------------------------------------------------------------------------------
def _reject_constant(name: str) -> Any:
    raise ProtocolError(f"number {name} is not allowed (finite numbers only)", reason="nonfinite")


def _load(payload: bytes | bytearray | memoryview | str, kind: str) -> dict[str, Any]:
    """Bytes -> JSON object with the right schema version."""
    if isinstance(payload, str):
        text = payload
    else:
        raw = bytes(payload)
        if len(raw) > MAX_JSON_BYTES:
            raise ProtocolError(
                f"{kind}: message of {len(raw)} bytes exceeds {MAX_JSON_BYTES}", reason="size"
            )
        try:
            text = raw.decode("utf-8")
        except UnicodeDecodeError as exc:
            raise ProtocolError(f"{kind}: not UTF-8 ({exc})", reason="parse") from exc
    try:
        data = json.loads(text, parse_constant=_reject_constant)
    except ProtocolError as exc:
        raise ProtocolError(f"{kind}: {exc}", reason="nonfinite") from exc
    except (json.JSONDecodeError, RecursionError) as exc:
        raise ProtocolError(f"{kind}: not JSON ({exc})", reason="parse") from exc
    if not isinstance(data, dict):
        raise ProtocolError(f"{kind}: expected a JSON object, got {type(data).__name__}", reason="type")
    if "schema" not in data:
        raise ProtocolError(f"{kind}.schema: missing (expected {SCHEMA})", field="schema", reason="schema")
    version = data["schema"]
    if version != SCHEMA or isinstance(version, bool):
        raise ProtocolError(
            f"{kind}.schema: version {version!r} not supported (expected {SCHEMA})",
            field="schema",
            reason="schema",
        )
    return data


def _check_keys(where: str, data: dict[str, Any], allowed: set[str], required: set[str]) -> None:
    for key in sorted(required - data.keys()):
        raise ProtocolError(f"{where}.{key}: missing", field=f"{where}.{key}", reason="missing")
    for key in sorted(data.keys() - allowed):
        raise ProtocolError(
            f"{where}.{key}: unknown field (allowed: {', '.join(sorted(allowed))})",
            field=f"{where}.{key}",
            reason="value",
        )


def _number(where: str, value: Any, *, positive: bool = False, minimum: float | None = None) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ProtocolError(f"{where}: expected a number, got {value!r}", field=where, reason="type")
    try:
        x = float(value)
    except OverflowError:
        x = math.inf
    if not math.isfinite(x):
        raise ProtocolError(
            f"{where}: expected a finite number, got {value!r}", field=where, reason="nonfinite"
        )
    if positive and x <= 0:
        raise ProtocolError(f"{where}: expected a number > 0, got {value!r}", field=where, reason="value")
    if minimum is not None and x < minimum:
        raise ProtocolError(
            f"{where}: expected a number >= {minimum:g}, got {value!r}", field=where, reason="value"
        )
    return x


def _integer(where: str, value: Any, minimum: int | None = None) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise ProtocolError(f"{where}: expected an integer, got {value!r}", field=where, reason="type")
    if minimum is not None and value < minimum:
        raise ProtocolError(
            f"{where}: expected an integer >= {minimum}, got {value!r}", field=where, reason="value"
        )
    return value


def _string(where: str, value: Any, *, max_len: int = 128) -> str:
    if not isinstance(value, str):
        raise ProtocolError(f"{where}: expected a string, got {value!r}", field=where, reason="type")
    if len(value) > max_len:
        raise ProtocolError(f"{where}: longer than {max_len} characters", field=where, reason="length")
    return value


def _vector(where: str, value: Any, n: int | None = None, *, positive: bool = False) -> NDArray[np.float64]:
    if not isinstance(value, list):
        raise ProtocolError(f"{where}: expected a list of numbers, got {value!r}", field=where, reason="type")
    if n is not None and len(value) != n:
        raise ProtocolError(f"{where}: expected {n} numbers, got {len(value)}", field=where, reason="length")
    if n is None and not value:
        raise ProtocolError(f"{where}: expected a non-empty list of numbers", field=where, reason="length")
    # fast path (every message): plain finite numbers; the slow path names the bad element
    try:
        if all(type(v) is float or type(v) is int for v in value) and all(map(math.isfinite, value)):
            if not positive or min(value) > 0:
                return np.array(value, dtype=float)
    except OverflowError:  # an integer beyond float range: the slow path says which
        pass
    return np.array(
        [_number(f"{where}[{i}]", v, positive=positive) for i, v in enumerate(value)], dtype=float
    )


def _finite_list(where: str, value: ArrayLike, n: int | None = None) -> list[float]:
    """Sender side: an array as a JSON list, refusing NaN/inf and wrong lengths."""
    values = np.asarray(value, dtype=float).reshape(-1).tolist()
    if n is not None and len(values) != n:
        raise ProtocolError(f"{where}: expected {n} numbers, got {len(values)}", field=where, reason="length")
    if not all(map(math.isfinite, values)):  # (np.isfinite costs more than this on a few numbers)
        raise ProtocolError(f"{where}: contains NaN or infinity", field=where, reason="nonfinite")
    return values


def _dumps(kind: str, data: dict[str, Any]) -> bytes:
    try:
        return json.dumps(data, allow_nan=False, separators=(",", ":")).encode("utf-8")
    except ValueError as exc:
        raise ProtocolError(f"{kind}: {exc}", reason="nonfinite") from exc


# -- obstacles ---------------------------------------------------------------------------------------
OBSTACLE_FIELDS = {"id", "center", "semi_axes", "m", "rotation", "gain", "eta"}


def obstacle_to_wire(o: Obstacle) -> dict[str, Any]:
    """An Obstacle as the wire/scene keys (``rotation`` [w, x, y, z] only when rotated)."""
    if o.shape.dim != 3:
        raise ProtocolError(
            f"obstacle {o.id!r}: the wire carries 3-D shapes only, got {o.shape.dim}-D",
            field="center",
            reason="length",
        )
    out = {"id": str(o.id), **o.shape.to_dict(), "gain": float(o.gain), "eta": float(o.eta)}
    out["center"] = _finite_list(f"obstacle {o.id!r}.center", out["center"], 3)
    return out


def obstacle_from_wire(data: Any, where: str = "obstacle") -> Obstacle:
    """Validate one wire obstacle (3-D) and build the Obstacle; errors name ``where.field``."""
    if not isinstance(data, dict):
        raise ProtocolError(f"{where}: expected an object, got {data!r}", field=where, reason="type")
    _check_keys(where, data, OBSTACLE_FIELDS, {"id", "center", "semi_axes"})
    oid = _string(f"{where}.id", data["id"], max_len=64)
    if not oid:
        raise ProtocolError(f"{where}.id: empty", field=f"{where}.id", reason="value")
    center = _vector(f"{where}.center", data["center"], 3)
    axes = _vector(f"{where}.semi_axes", data["semi_axes"], 3, positive=True)
    m = _number(f"{where}.m", data.get("m", 1.0), minimum=1.0)
    rotation = data.get("rotation")
    q = None
    if rotation is not None:
        q = _vector(f"{where}.rotation", rotation, 4)
        if np.linalg.norm(q) < 1e-9:
            raise ProtocolError(
                f"{where}.rotation: quaternion has zero norm", field=f"{where}.rotation", reason="value"
            )
    gain = _number(f"{where}.gain", data.get("gain", DEFAULT_GAIN), positive=True)
    eta = _number(f"{where}.eta", data.get("eta", DEFAULT_ETA), positive=True)
    try:
        shape = Superellipsoid.from_quaternion(center, axes, m, q)
    except ShapeError as exc:  # e.g. overflow of a huge but finite number
        raise ProtocolError(f"{where}: {exc}", field=where, reason="value") from exc
    return Obstacle(oid, shape, gain=gain, eta=eta)


def _near(new: dict[str, Any], old: dict[str, Any], tol: float) -> bool:
    """``new`` is a valid wire obstacle within ``tol`` of the (validated) ``old``: same keys and
    exact ``id``, ``m``, ``gain``, ``eta``; plain numbers within ``tol`` elsewhere (NaN never is)."""
    if new.keys() != old.keys():
        return False
    for key in ("id", "m", "gain", "eta"):
        if key in new and (new[key] != old[key] or type(new[key]) is bool):
            return False
    scale = max(old["semi_axes"])
    for key, factor in (("center", 1.0), ("semi_axes", 1.0), ("rotation", scale)):
        a, b = new.get(key), old.get(key)
        if a is None and b is None:
            continue
        if not isinstance(a, list) or b is None or len(a) != len(b):
            return False
        for x, y in zip(a, b):
            if not (type(x) is float or type(x) is int) or not abs(x - y) * factor < tol:
                return False
    return min(new["semi_axes"]) > 0


@dataclass(frozen=True)
class ObstacleSet:
    """The obstacles of one frame, base frame. ``seq`` increases per publisher; ``frame`` is the
    dataset/camera frame index; ``stamp`` the capture time and ``sent`` the publish time (Unix s)."""

    obstacles: tuple[Obstacle, ...]
    seq: int = 0
    frame: int = 0
    stamp: float = 0.0
    sent: float = 0.0
    source: str = ""

    KIND: ClassVar[str] = "obstacles"
    FIELDS: ClassVar[set[str]] = {"schema", "seq", "frame", "stamp", "sent", "source", "obstacles"}

    def shapes(self) -> list[Superellipsoid]:
        return [o.shape for o in self.obstacles]

    def ids(self) -> list[str]:
        return [o.id for o in self.obstacles]

    def to_bytes(self, clock: Callable[[], float] | None = None) -> bytes:
        """The JSON message. With ``clock`` (e.g. ``time.time``), ``sent`` is read from it after the
        obstacles are encoded, so latency measured from ``sent`` starts when the message is ready."""
        obstacles = _dumps(self.KIND, [obstacle_to_wire(o) for o in self.obstacles])  # type: ignore[arg-type]
        head = {"schema": SCHEMA, "seq": int(self.seq), "frame": int(self.frame), "stamp": float(self.stamp),
                "sent": float(clock() if clock is not None else self.sent), "source": self.source}  # fmt: skip
        return _dumps(self.KIND, head)[:-1] + b',"obstacles":' + obstacles + b"}"

    @classmethod
    def from_bytes(
        cls,
        payload: bytes | str,
        cache: dict[str, tuple[Any, Obstacle]] | None = None,
        tolerance: float = 0.0,
    ) -> ObstacleSet:
        """Decode and validate.

        ``cache`` (id -> (wire dict, Obstacle), updated here) lets a receiver reuse the Obstacle it
        already has for an id whose wire form is unchanged (``tolerance`` 0) or within ``tolerance``
        metres of it (centre, semi-axes, quaternion components scaled by the largest semi-axis;
        ``m``, ``gain``, ``eta`` and the keys unchanged): perception noise then costs neither a shape
        construction nor a re-activation. The kept obstacle stays the reference, so slow drift
        still exceeds the tolerance eventually and comes through."""
        k = cls.KIND
        d = _load(payload, k)
        _check_keys(k, d, cls.FIELDS, {"schema", "seq", "obstacles"})
        raw = d["obstacles"]
        if not isinstance(raw, list):
            raise ProtocolError(
                f"{k}.obstacles: expected a list, got {raw!r}", field="obstacles", reason="type"
            )
        if len(raw) > MAX_OBSTACLES:
            raise ProtocolError(
                f"{k}.obstacles: {len(raw)} obstacles, at most {MAX_OBSTACLES}",
                field="obstacles",
                reason="length",
            )
        built, wire = [], []
        for i, o in enumerate(raw):
            hit = None if cache is None or not isinstance(o, dict) else cache.get(o.get("id"))  # type: ignore[arg-type]
            if hit is not None and (hit[0] == o or (tolerance > 0 and _near(o, hit[0], tolerance))):
                built.append(hit[1])
                wire.append(hit[0])  # the kept obstacle's own wire form stays the reference
            else:
                built.append(obstacle_from_wire(o, f"{k}.obstacles[{i}]"))
                wire.append(o)
        obstacles = tuple(built)
        ids = [o.id for o in obstacles]
        if len(set(ids)) != len(ids):
            dup = sorted({i for i in ids if ids.count(i) > 1})
            raise ProtocolError(f"{k}.obstacles: ids not unique: {dup}", field="obstacles", reason="value")
        out = cls(
            obstacles,
            seq=_integer(f"{k}.seq", d["seq"], 0),
            frame=_integer(f"{k}.frame", d.get("frame", 0), 0),
            stamp=_number(f"{k}.stamp", d.get("stamp", 0.0)),
            sent=_number(f"{k}.sent", d.get("sent", 0.0)),
            source=_string(f"{k}.source", d.get("source", "")),
        )
        if cache is not None:  # only a fully valid set updates the cache
            cache.clear()
            cache.update({o.id: (w, o) for w, o in zip(wire, obstacles)})
        return out

    @classmethod
    def from_shapes(
        cls, shapes: list[Superellipsoid], ids: list[str] | None = None, **kw: Any
    ) -> ObstacleSet:
        """Wrap perceived shapes with default gains (ids default to ``0``, ``1``, ...)."""
        ids = [str(i) for i in range(len(shapes))] if ids is None else [str(i) for i in ids]
        return cls(tuple(Obstacle(i, s) for i, s in zip(ids, shapes, strict=True)), **kw)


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
        d["position"] = _finite_list("target.position", self.position, 3)
        if self.orientation is not None:
            d["orientation"] = _finite_list("target.orientation", self.orientation, 4)
        return _dumps(self.KIND, d)

    @classmethod
    def from_bytes(cls, payload: bytes | str) -> Target:
        k = cls.KIND
        d = _load(payload, k)
        _check_keys(k, d, cls.FIELDS, {"schema", "position"})
        q = None
        if d.get("orientation") is not None:
            q = _vector(f"{k}.orientation", d["orientation"], 4)
            norm = np.linalg.norm(q)
            if norm < 1e-9:
                raise ProtocolError(
                    f"{k}.orientation: quaternion has zero norm", field="orientation", reason="value"
                )
            q = q / norm
        return cls(
            _vector(f"{k}.position", d["position"], 3),
            q,
            seq=_integer(f"{k}.seq", d.get("seq", 0), 0),
            stamp=_number(f"{k}.stamp", d.get("stamp", 0.0)),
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

    KIND: ClassVar[str] = "state"
    FIELDS: ClassVar[set[str]] = {
        "schema", "seq", "stamp", "time", "status", "detail", "joint_positions", "ee_position", "ee_velocity",
        "target", "distance_to_target", "obstacles", "obstacle_seq", "obstacle_frame", "min_level", "latency_ms",
        "rejected", "rejected_by_reason", "last_rejection", "escapes",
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
            "joint_positions": _finite_list(f"{k}.joint_positions", self.joint_positions),
            "ee_position": _finite_list(f"{k}.ee_position", self.ee_position, 3),
            "ee_velocity": _finite_list(f"{k}.ee_velocity", self.ee_velocity, 3),
            "target": _finite_list(f"{k}.target", self.target, 3),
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
        }

    def to_bytes(self) -> bytes:
        return _dumps(self.KIND, self.to_dict())

    @classmethod
    def from_bytes(cls, payload: bytes | str) -> State:
        k = cls.KIND
        d = _load(payload, k)
        _check_keys(
            k, d, cls.FIELDS, {"schema", "time", "status", "joint_positions", "ee_position", "target"}
        )
        status = _string(f"{k}.status", d["status"])
        if status not in STATUSES:
            raise ProtocolError(
                f"{k}.status: {status!r} not one of {STATUSES}", field="status", reason="value"
            )
        ids = d.get("obstacles", [])
        if not isinstance(ids, list):
            raise ProtocolError(f"{k}.obstacles: expected a list of ids", field="obstacles", reason="type")
        by_reason = d.get("rejected_by_reason", {})
        if not isinstance(by_reason, dict):
            raise ProtocolError(
                f"{k}.rejected_by_reason: expected an object", field="rejected_by_reason", reason="type"
            )
        optional = {
            name: None if d.get(name) is None else _number(f"{k}.{name}", d[name])
            for name in ("min_level", "latency_ms")
        }
        return cls(
            time=_number(f"{k}.time", d["time"]),
            status=status,
            joint_positions=_vector(f"{k}.joint_positions", d["joint_positions"]),
            ee_position=_vector(f"{k}.ee_position", d["ee_position"], 3),
            target=_vector(f"{k}.target", d["target"], 3),
            seq=_integer(f"{k}.seq", d.get("seq", 0), 0),
            stamp=_number(f"{k}.stamp", d.get("stamp", 0.0)),
            detail=_string(f"{k}.detail", d.get("detail", ""), max_len=1000),
            ee_velocity=_vector(f"{k}.ee_velocity", d.get("ee_velocity", [0.0, 0.0, 0.0]), 3),
            distance_to_target=_number(f"{k}.distance_to_target", d.get("distance_to_target", 0.0)),
            obstacles=tuple(_string(f"{k}.obstacles[{i}]", x, max_len=64) for i, x in enumerate(ids)),
            obstacle_seq=_integer(f"{k}.obstacle_seq", d.get("obstacle_seq", -1), -1),
            obstacle_frame=_integer(f"{k}.obstacle_frame", d.get("obstacle_frame", -1), -1),
            rejected=_integer(f"{k}.rejected", d.get("rejected", 0), 0),
            rejected_by_reason={
                str(r): _integer(f"{k}.rejected_by_reason.{r}", n, 0) for r, n in by_reason.items()
            },
            last_rejection=_string(f"{k}.last_rejection", d.get("last_rejection", ""), max_len=1000),
            escapes=_integer(f"{k}.escapes", d.get("escapes", 0), 0),
            **optional,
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
        q = _finite_list(f"{k}.positions", self.positions)
        return _dumps(k, {"schema": SCHEMA, "seq": int(self.seq), "stamp": float(self.stamp), "time": float(self.time),
                          "positions": q, "velocities": _finite_list(f"{k}.velocities", self.velocities, len(q))})  # fmt: skip

    @classmethod
    def from_bytes(cls, payload: bytes | str, n_joints: int | None = None) -> JointCommand:
        k = cls.KIND
        d = _load(payload, k)
        _check_keys(k, d, cls.FIELDS, {"schema", "positions", "velocities"})
        q = _vector(f"{k}.positions", d["positions"], n_joints)
        return cls(q, _vector(f"{k}.velocities", d["velocities"], q.size), time=_number(f"{k}.time", d.get("time", 0.0)),
                   seq=_integer(f"{k}.seq", d.get("seq", 0), 0), stamp=_number(f"{k}.stamp", d.get("stamp", 0.0)))  # fmt: skip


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
        q = _finite_list(f"{k}.positions", self.positions)
        d: dict[str, Any] = {
            "schema": SCHEMA,
            "seq": int(self.seq),
            "stamp": float(self.stamp),
            "positions": q,
        }
        if self.velocities is not None:
            d["velocities"] = _finite_list(f"{k}.velocities", self.velocities, len(q))
        return _dumps(k, d)

    @classmethod
    def from_bytes(cls, payload: bytes | str, n_joints: int | None = None) -> JointState:
        k = cls.KIND
        d = _load(payload, k)
        _check_keys(k, d, cls.FIELDS, {"schema", "positions"})
        q = _vector(f"{k}.positions", d["positions"], n_joints)
        v = None if d.get("velocities") is None else _vector(f"{k}.velocities", d["velocities"], q.size)
        return cls(
            q,
            v,
            seq=_integer(f"{k}.seq", d.get("seq", 0), 0),
            stamp=_number(f"{k}.stamp", d.get("stamp", 0.0)),
        )
