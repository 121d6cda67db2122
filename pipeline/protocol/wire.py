"""Encoding rules shared by every JSON message of the wire protocol (``docs/protocol.md``).

A message is a UTF-8 JSON object of at most :data:`MAX_JSON_BYTES` with ``"schema": 1``. Decoding is
strict and every refusal is a :class:`ProtocolError` with a ``reason`` the receiver counts: ``parse``
(not UTF-8 / not JSON), ``schema`` (missing or other version), ``missing``, ``type``, ``length``,
``nonfinite`` (``NaN``, ``Infinity``, a literal beyond double range such as ``1e999``, an integer
beyond double range where a number belongs), ``value`` (out of range, unknown field), ``size``.
Optional fields given as ``null`` mean "absent" (their default).
"""

from __future__ import annotations

import json
import math
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from motion.validation import fail, integer
from pipeline.errors import ProtocolError

__all__ = [
    "MAX_INTEGER",
    "MAX_JSON_BYTES",
    "SCHEMA",
    "counter",
    "dumps",
    "finite_list",
    "load",
    "optional",
    "table",
]

SCHEMA = 1
MAX_JSON_BYTES = 1 << 20  # a set of 256 obstacles is ~60 kB; anything near this is a mistake


MAX_INTEGER = 2**53  # seq, frame: integers a double (and so any JSON reader) holds exactly


def _reject_constant(name: str) -> Any:
    raise ProtocolError(f"number {name} is not allowed (finite numbers only)", reason="nonfinite")


def optional(d: dict[str, Any], key: str, default: Any) -> Any:
    """An optional field: absent or ``null`` both mean the default."""
    value = d.get(key)
    return default if value is None else value


def counter(where: str, value: Any, minimum: int) -> int:
    """``seq``/``frame``-like integers: bounded so that every JSON reader holds them exactly."""
    if isinstance(value, float) and not math.isfinite(value):  # 1e999 parses as infinity
        fail(ProtocolError, where, f"expected a finite integer, got {value!r}", "nonfinite")
    n = integer(where, value, ProtocolError, minimum=minimum)
    if n > MAX_INTEGER:
        fail(ProtocolError, where, f"expected an integer <= 2^53, got one of {len(str(n))} digits")
    return n


def table(kind: str, d: dict[str, Any], key: str) -> dict[str, Any]:
    """An optional JSON object of named figures (absent or ``null``: empty)."""
    value = optional(d, key, {})
    if not isinstance(value, dict):
        fail(ProtocolError, f"{kind}.{key}", f"expected an object, got {value!r}"[:200], "type")
    return value


def load(payload: bytes | bytearray | memoryview | str, kind: str) -> dict[str, Any]:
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
    except (ValueError, RecursionError) as exc:  # JSONDecodeError, or an integer of > 4300 digits
        raise ProtocolError(f"{kind}: not JSON ({exc})"[:300], reason="parse") from exc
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


def finite_list(where: str, value: ArrayLike, n: int | None = None) -> list[float]:
    """Sender side: an array as a JSON list, refusing NaN/inf and wrong lengths."""
    values = np.asarray(value, dtype=float).reshape(-1).tolist()
    if n is not None and len(values) != n:
        raise ProtocolError(f"{where}: expected {n} numbers, got {len(values)}", field=where, reason="length")
    if not all(map(math.isfinite, values)):  # (np.isfinite costs more than this on a few numbers)
        raise ProtocolError(f"{where}: contains NaN or infinity", field=where, reason="nonfinite")
    return values


def dumps(kind: str, data: dict[str, Any]) -> bytes:
    try:
        return json.dumps(data, allow_nan=False, separators=(",", ":")).encode("utf-8")
    except ValueError as exc:
        raise ProtocolError(f"{kind}: {exc}", reason="nonfinite") from exc
