"""Field validation shared by scene files, shapes, the generator and the wire protocol.

Each function checks one value and returns it converted, or raises ``error`` (any exception class
taking a message) with the message naming ``where`` (the field at fault, e.g.
``obstacles[2].semi_axes``) and two attributes set on the exception: ``field`` (= where) and
``reason``, one of ``type length nonfinite value``. Booleans are never numbers; integers beyond
float range are ``nonfinite``.

Valid ranges of the method's fields (``*_MIN``/``*_MAX`` below), from what the generator evaluates
in double precision. Every coordinate (positions, targets, centres) lies within +-COORD_MAX, so
any offset obeys |r_j| <= |p - c| <= 2 sqrt(n) COORD_MAX <= 8e3 (n <= DIM_MAX = 16); with
semi-axes >= SEMI_AXIS_MIN each |r_j / a_j| <= 8e6, and for m <= EXPONENT_MAX

    h = sum_j |r_j / a_j|^(2m) <= 16 (8e6)^40 ~ 2e277  (double precision overflows at 1.8e308),

the gradient |r_j / a_j|^(2m-1) / a_j below 1e275, and h > 1 at every admissible point (no
underflow where the barrier is evaluated). ETA_MIN keeps the barrier's width rho - gap far above
the rounding of gaps at COORD_MAX (~1e-12); gains within [GAIN_MIN, GAIN_MAX] keep the barrier
term kh xi dT/deps finite for gaps down to the admissibility margin (1e-12). A quaternion's
components are bounded so that its norm neither overflows nor vanishes.
"""

from __future__ import annotations

import math
from typing import Any, NoReturn

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "COORD_MAX",
    "DIM_MAX",
    "ETA_MAX",
    "ETA_MIN",
    "EXPONENT_MAX",
    "EXPONENT_MIN",
    "GAIN_MAX",
    "GAIN_MIN",
    "QUATERNION_MAX",
    "QUATERNION_NORM_MIN",
    "RANGES",
    "SEMI_AXIS_MAX",
    "SEMI_AXIS_MIN",
    "check_keys",
    "fail",
    "integer",
    "number",
    "point",
    "string",
    "vector",
]

COORD_MAX = 1e3  # |coordinate| of positions, targets and centres (m in task space, rad in joint space)
SEMI_AXIS_MIN = 1e-3  # semi-axes, same unit (1 mm: 1e-6 of the workspace's extent)
SEMI_AXIS_MAX = 1e3
EXPONENT_MIN = 1.0  # m (convex shapes: the level is a norm)
EXPONENT_MAX = 20.0
GAIN_MIN = 1e-6  # kh
GAIN_MAX = 1e3
ETA_MIN = 1e-4  # eta, space units
ETA_MAX = 1e3
QUATERNION_MAX = 1e3  # |component| of a rotation quaternion [w, x, y, z]
QUATERNION_NORM_MIN = 1e-6
DIM_MAX = 16  # dimension of the space
# (minimum, maximum) per obstacle field, for validators and the wire protocol
RANGES: dict[str, tuple[float, float]] = {
    "center": (-COORD_MAX, COORD_MAX),
    "semi_axes": (SEMI_AXIS_MIN, SEMI_AXIS_MAX),
    "m": (EXPONENT_MIN, EXPONENT_MAX),
    "gain": (GAIN_MIN, GAIN_MAX),
    "eta": (ETA_MIN, ETA_MAX),
    "rotation": (-QUATERNION_MAX, QUATERNION_MAX),
    "position": (-COORD_MAX, COORD_MAX),
}


def fail(error: type[Exception], where: str, message: str, reason: str = "value") -> NoReturn:
    """Raise ``error(f"{where}: {message}")`` with ``field`` and ``reason`` set."""
    exc = error(f"{where}: {message}")
    exc.field = where  # type: ignore[attr-defined]
    exc.reason = reason  # type: ignore[attr-defined]
    raise exc


def number(
    where: str,
    value: Any,
    error: type[Exception] = ValueError,
    *,
    positive: bool = False,
    minimum: float | None = None,
    maximum: float | None = None,
) -> float:
    """A finite real number (int or float, not bool), optionally > 0 and within [minimum, maximum]."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        fail(error, where, f"expected a number, got {value!r}", "type")
    try:
        x = float(value)
    except OverflowError:
        x = math.inf
    if not math.isfinite(x):
        shown = value if not isinstance(value, int) else f"an integer of {len(str(value))} digits"
        fail(error, where, f"expected a finite number, got {shown}", "nonfinite")
    if positive and x <= 0:
        fail(error, where, f"expected a number > 0, got {value!r}")
    if minimum is not None and x < minimum:
        fail(error, where, f"expected a number >= {minimum:g}, got {value!r}")
    if maximum is not None and x > maximum:
        fail(error, where, f"expected a number <= {maximum:g}, got {value!r}")
    return x


def integer(
    where: str, value: Any, error: type[Exception] = ValueError, *, minimum: int | None = None
) -> int:
    """An integer (not bool), optionally >= minimum."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        fail(error, where, f"expected an integer, got {value!r}", "type")
    if minimum is not None and value < minimum:
        fail(error, where, f"expected an integer >= {minimum}, got {value!r}")
    return int(value)


def string(where: str, value: Any, error: type[Exception] = ValueError, *, max_len: int = 128) -> str:
    """A string of at most ``max_len`` characters."""
    if not isinstance(value, str):
        fail(error, where, f"expected a string, got {value!r}", "type")
    if len(value) > max_len:
        fail(error, where, f"longer than {max_len} characters", "length")
    return value


def vector(
    where: str,
    value: Any,
    error: type[Exception] = ValueError,
    n: int | None = None,
    *,
    positive: bool = False,
    minimum: float | None = None,
    maximum: float | None = None,
) -> NDArray[np.float64]:
    """A non-empty 1-D list, tuple or array of finite numbers (``n`` of them when given), as an
    array; element bounds as in :func:`number`. The message names the bad element."""
    if isinstance(value, np.ndarray):
        if value.ndim != 1:
            fail(error, where, f"expected a list of numbers, got an array of shape {value.shape}", "type")
        items = value.tolist()
    elif isinstance(value, (list, tuple)):
        items = list(value)
    else:
        fail(error, where, f"expected a list of numbers, got {value!r}", "type")
    if n is not None and len(items) != n:
        fail(error, where, f"expected {n} numbers, got {len(items)}", "length")
    if not items:
        fail(error, where, "expected a non-empty list of numbers", "length")
    # fast path (every wire message): plain finite numbers within bounds
    try:
        if all(type(v) is float or type(v) is int for v in items) and all(map(math.isfinite, items)):
            lo, hi = min(items), max(items)
            if (
                (not positive or lo > 0)
                and (minimum is None or lo >= minimum)
                and (maximum is None or hi <= maximum)
            ):
                return np.array(items, dtype=float)
    except OverflowError:  # an integer beyond float range: the slow path says which
        pass
    return np.array(
        [
            number(f"{where}[{i}]", v, error, positive=positive, minimum=minimum, maximum=maximum)
            for i, v in enumerate(items)
        ],
        dtype=float,
    )


def point(
    where: str, value: Any, error: type[Exception] = ValueError, n: int | None = None
) -> NDArray[np.float64]:
    """A position, target or centre: a vector (a 1-D array too) within +-COORD_MAX."""
    items = value.reshape(-1) if isinstance(value, np.ndarray) else value
    return vector(where, items, error, n, minimum=-COORD_MAX, maximum=COORD_MAX)


def check_keys(
    where: str,
    data: Any,
    error: type[Exception] = ValueError,
    allowed: set[str] | frozenset[str] = frozenset(),
    required: set[str] | frozenset[str] = frozenset(),
    *,
    sep: str = ".",
) -> dict[str, Any]:
    """A JSON object with only ``allowed`` keys and every ``required`` one; a key at fault is
    named ``where + sep + key``."""
    if not isinstance(data, dict):
        fail(error, where, f"expected an object, got {type(data).__name__}", "type")
    for key in sorted(required - data.keys()):
        fail(error, f"{where}{sep}{key}" if where else key, "missing", "missing")
    for key in sorted(data.keys() - allowed):
        fail(
            error,
            f"{where}{sep}{key}" if where else key,
            f"unknown field (allowed: {', '.join(sorted(allowed))})",
        )
    return data
