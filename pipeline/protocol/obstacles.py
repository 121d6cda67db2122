"""Obstacle sets on the wire (``<prefix>/obstacles``): one frame's superellipsoids, base frame.

Each obstacle has the keys of a scene file's obstacle (without the scene's ``appear_at`` /
``vanish_at``: a set *is* the present). Every number must lie in its range: centre coordinates
within ``CENTER_LIMIT``, semi-axes in ``SEMI_AXIS_RANGE``, exponent in ``EXPONENT_RANGE``, gain and
eta in their ranges; within them the generator's h = sum |r/a|^(2m), level and barrier signal are
finite for every point within reach, outside them the set is refused (reason ``value``, naming
the field).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
from numpy.typing import NDArray

from motion.avoidance import Obstacle
from motion.superellipsoid import ShapeError, Superellipsoid
from motion.validation import (
    COORD_MAX,
    ETA_MAX,
    ETA_MIN,
    EXPONENT_MAX,
    EXPONENT_MIN,
    GAIN_MAX,
    GAIN_MIN,
    QUATERNION_MAX,
    QUATERNION_NORM_MIN,
    SEMI_AXIS_MAX,
    SEMI_AXIS_MIN,
    check_keys,
    fail,
    number,
    string,
    vector,
)
from pipeline.errors import ProtocolError
from pipeline.protocol.wire import SCHEMA, counter, dumps, finite_list, load, optional

MAX_OBSTACLES = 256
DEFAULT_GAIN = 0.02
DEFAULT_ETA = 0.1
# The valid ranges are the generator's (motion.validation says why they keep every term finite).
CENTER_LIMIT = COORD_MAX  # |each centre coordinate|, m
SEMI_AXIS_RANGE = (SEMI_AXIS_MIN, SEMI_AXIS_MAX)  # m
EXPONENT_RANGE = (EXPONENT_MIN, EXPONENT_MAX)
GAIN_RANGE = (GAIN_MIN, GAIN_MAX)  # kh
ETA_RANGE = (ETA_MIN, ETA_MAX)  # m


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
    out["center"] = finite_list(f"obstacle {o.id!r}.center", out["center"], 3)
    return out


def obstacle_from_wire(data: Any, where: str = "obstacle") -> Obstacle:
    """Validate one wire obstacle (3-D) and build the Obstacle; errors name ``where.field``.

    Every number must lie in its range (``CENTER_LIMIT``, ``SEMI_AXIS_RANGE``, ``EXPONENT_RANGE``,
    ``GAIN_RANGE``, ``ETA_RANGE``): within them the generator's h, level and signal are finite."""
    check_keys(where, data, ProtocolError, OBSTACLE_FIELDS, {"id", "center", "semi_axes"})
    oid = string(f"{where}.id", data["id"], ProtocolError, max_len=64)
    if not oid:
        fail(ProtocolError, f"{where}.id", "empty")
    center = vector(
        f"{where}.center", data["center"], ProtocolError, 3, minimum=-CENTER_LIMIT, maximum=CENTER_LIMIT
    )
    axes = vector(f"{where}.semi_axes", data["semi_axes"], ProtocolError, 3, minimum=SEMI_AXIS_RANGE[0], maximum=SEMI_AXIS_RANGE[1])  # fmt: skip
    m, gain, eta = (
        number(f"{where}.{key}", optional(data, key, default), ProtocolError, minimum=lo, maximum=hi)
        for key, default, (lo, hi) in (("m", 1.0, EXPONENT_RANGE), ("gain", DEFAULT_GAIN, GAIN_RANGE), ("eta", DEFAULT_ETA, ETA_RANGE))
    )  # fmt: skip
    q = None
    if data.get("rotation") is not None:
        q = vector(f"{where}.rotation", data["rotation"], ProtocolError, 4, minimum=-QUATERNION_MAX, maximum=QUATERNION_MAX)  # fmt: skip
        if np.linalg.norm(q) < QUATERNION_NORM_MIN:
            fail(ProtocolError, f"{where}.rotation", "quaternion has zero norm")
    try:
        shape = Superellipsoid.from_quaternion(center, axes, m, q)
    except ShapeError as exc:  # e.g. overflow of a huge but finite number
        raise ProtocolError(f"{where}: {exc}", field=where, reason="value") from exc
    return Obstacle(oid, shape, gain=gain, eta=eta)


def _plain(o: dict[str, Any]) -> bool:
    """No boolean among the values of a wire obstacle (``True == 1`` in Python: a cached
    comparison alone would let ``true`` pass for ``1``)."""
    for v in o.values():
        if type(v) is bool or (type(v) is list and any(type(x) is bool for x in v)):
            return False
    return True


def _near(new: dict[str, Any], old: dict[str, Any], tol: float) -> bool:
    """``new`` is a valid wire obstacle within ``tol`` of the (validated) ``old``: same keys and
    exact ``id``, ``m``, ``gain``, ``eta``; plain numbers within ``tol`` elsewhere (NaN never is)."""
    if new.keys() != old.keys():
        return False
    for key in ("id", "m", "gain", "eta"):
        if key in new and new[key] != old[key]:
            return False
    scale = max(old["semi_axes"])
    for key, factor in (("center", 1.0), ("semi_axes", 1.0), ("rotation", scale)):
        a, b = new.get(key), old.get(key)
        if a is None and b is None:
            continue
        if not isinstance(a, list) or b is None or len(a) != len(b):
            return False
        for x, y in zip(a, b):
            if not (type(x) is float or type(x) is int) or not abs(float(x) - y) * factor < tol:
                return False
    lo, hi = SEMI_AXIS_RANGE
    return all(lo <= x <= hi for x in new["semi_axes"]) and all(abs(x) <= CENTER_LIMIT for x in new["center"])


def _rows(values: list[Any], width: int) -> NDArray[np.float64] | None:
    """``values`` (lists of plain JSON numbers) as a (len, width) float array, or None when any is
    not such a list (strings, None, nesting, a wrong length, an integer beyond double range)."""
    try:
        a = np.array(values)
    except (ValueError, OverflowError):
        return None
    if a.dtype.kind not in "if" or a.shape != (len(values), width):
        return None
    return a.astype(float, copy=False)


def _near_all(raw: list[Any], hits: list[Any], tol: float) -> NDArray[np.bool_] | None:
    """Vectorised :func:`_near` of every wire obstacle against its cached one (``hits``, None
    where there is none): a boolean per obstacle, False where there is no cached twin with the
    same keys and the same id / m / gain / eta; None when a candidate's vectors are not plain
    numbers of the right length (the caller then decides one by one). For every obstacle it
    accepts, the same decision as ``_near``: every centre, semi-axis and (scaled) quaternion
    component within ``tol`` of the cached one, and the new values in range."""
    same = np.zeros(len(raw), dtype=bool)
    idx, olds = [], []
    for i, (o, h) in enumerate(zip(raw, hits)):
        if type(o) is dict and h is not None and o.keys() == h[0].keys():
            w = h[0]
            if o.get("id") == w.get("id") and o.get("m") == w.get("m") and o.get("gain") == w.get("gain") and o.get("eta") == w.get("eta"):  # fmt: skip
                idx.append(i)
                olds.append(w)
    if not idx:
        return same
    new = [raw[i] for i in idx]
    new_c, old_c = _rows([o["center"] for o in new], 3), _rows([w["center"] for w in olds], 3)
    new_a, old_a = _rows([o["semi_axes"] for o in new], 3), _rows([w["semi_axes"] for w in olds], 3)
    if new_c is None or old_c is None or new_a is None or old_a is None:
        return None
    ok = np.all(np.abs(new_c - old_c) < tol, axis=1) & np.all(np.abs(new_a - old_a) < tol, axis=1)
    rotated = [j for j, (o, w) in enumerate(zip(new, olds)) if o.get("rotation") is not None or w.get("rotation") is not None]  # fmt: skip
    if rotated:
        new_q = _rows([new[j].get("rotation") for j in rotated], 4)
        old_q = _rows([olds[j].get("rotation") for j in rotated], 4)
        if new_q is None or old_q is None:
            return None
        scale = np.max(old_a[rotated], axis=1, keepdims=True)
        ok[rotated] &= np.all(np.abs(new_q - old_q) * scale < tol, axis=1)
    lo, hi = SEMI_AXIS_RANGE
    ok &= np.all((new_a >= lo) & (new_a <= hi), axis=1) & np.all(np.abs(new_c) <= CENTER_LIMIT, axis=1)
    same[idx] = ok
    return same


# -- perception's warnings about a frame (optional ``warnings`` of a set; also the perception state's)
MAX_WARNINGS = 32
MAX_WARNING_CHARS = 1000


def warnings_from_wire(where: str, value: Any) -> tuple[str, ...]:
    """A list of at most MAX_WARNINGS strings of at most MAX_WARNING_CHARS characters each."""
    if not isinstance(value, list):
        fail(ProtocolError, where, f"expected a list of strings, got {value!r}"[:200], "type")
    if len(value) > MAX_WARNINGS:
        fail(ProtocolError, where, f"{len(value)} warnings, at most {MAX_WARNINGS}", "length")
    return tuple(
        string(f"{where}[{i}]", w, ProtocolError, max_len=MAX_WARNING_CHARS) for i, w in enumerate(value)
    )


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
    warnings: tuple[str, ...] = ()  # perception's warnings about this frame (see warnings_from_wire)

    KIND: ClassVar[str] = "obstacles"
    FIELDS: ClassVar[set[str]] = {
        "schema",
        "seq",
        "frame",
        "stamp",
        "sent",
        "source",
        "obstacles",
        "warnings",
    }

    def shapes(self) -> list[Superellipsoid]:
        return [o.shape for o in self.obstacles]

    def ids(self) -> list[str]:
        return [o.id for o in self.obstacles]

    def to_bytes(self, clock: Callable[[], float] | None = None) -> bytes:
        """The JSON message. With ``clock`` (e.g. ``time.time``), ``sent`` is read from it after the
        obstacles are encoded, so latency measured from ``sent`` starts when the message is ready."""
        obstacles = dumps(self.KIND, [obstacle_to_wire(o) for o in self.obstacles])  # type: ignore[arg-type]
        head = {"schema": SCHEMA, "seq": int(self.seq), "frame": int(self.frame), "stamp": float(self.stamp),
                "sent": float(clock() if clock is not None else self.sent), "source": self.source}  # fmt: skip
        if self.warnings:
            head["warnings"] = list(self.warnings)
        return dumps(self.KIND, head)[:-1] + b',"obstacles":' + obstacles + b"}"

    # long: one field check per line
    @classmethod
    def from_bytes(
        cls,
        payload: bytes | str,
        cache: dict[str, tuple[Any, Obstacle]] | None = None,
        tolerance: float = 0.0,
        pause: Callable[[int], None] | None = None,
    ) -> ObstacleSet:
        """Decode and validate.

        ``cache`` (id -> (wire dict, Obstacle), updated here) lets a receiver reuse the Obstacle it
        already has for an id whose wire form is unchanged (``tolerance`` 0) or within ``tolerance``
        metres of it (centre, semi-axes, quaternion components scaled by the largest semi-axis;
        ``m``, ``gain``, ``eta`` and the keys unchanged): perception noise then costs neither a shape
        construction nor a re-activation. The kept obstacle stays the reference, so slow drift
        still exceeds the tolerance eventually and comes through.

        ``pause(n)``, when given, is called between parsing and validating the ``n`` obstacles: a
        real-time receiver waits there for a moment when the validation does not delay its loop."""
        k = cls.KIND
        d = load(payload, k)
        check_keys(k, d, ProtocolError, cls.FIELDS, {"schema", "seq", "obstacles"})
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
        if pause is not None:
            pause(len(raw))
        built, wire = [], []
        hits: list[tuple[Any, Obstacle] | None] = [None] * len(raw)
        if cache:
            hits = [cache.get(o["id"]) if type(o) is dict and type(o.get("id")) is str else None for o in raw]
        batch = None
        text = payload if isinstance(payload, bytes) else payload.encode()
        # the batch test sees numbers only: ``true`` would pass for 1 (hence the text search)
        if cache and tolerance > 0 and raw and b"true" not in text and b"false" not in text:
            batch = _near_all(raw, hits, tolerance)
        for i, o in enumerate(raw):
            hit = hits[i]
            if hit is None:
                same = False
            elif batch is not None:
                same = bool(batch[i])
            else:
                try:
                    same = _plain(o) and (hit[0] == o or (tolerance > 0 and _near(o, hit[0], tolerance)))
                except OverflowError:  # an integer beyond double range: obstacle_from_wire names it
                    same = False
            if same and hit is not None:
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
            seq=counter(f"{k}.seq", d["seq"], 0),
            frame=counter(f"{k}.frame", optional(d, "frame", 0), 0),
            stamp=number(f"{k}.stamp", optional(d, "stamp", 0.0), ProtocolError),
            sent=number(f"{k}.sent", optional(d, "sent", 0.0), ProtocolError),
            source=string(f"{k}.source", optional(d, "source", ""), ProtocolError),
            warnings=warnings_from_wire(f"{k}.warnings", optional(d, "warnings", [])),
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
