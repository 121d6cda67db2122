"""The robot's joint positions over time, for the perception node's self-filter.

Samples arrive from the robot driver (``<prefix>/joint_state``, measured) and from the motion node
(``<prefix>/state``: the joints of the arm it drives, or simulates in ``ppc run``). A frame's joints
are those at its stamp: interpolated linearly between the two samples around it when both are
within ``max_age`` seconds of it, else the nearest sample within ``max_age``; none otherwise (the
frame is then perceived with the robot's fixed links only, and warned about if the robot is seen).
Driver samples are preferred to the motion node's when both can answer. A sample without a stamp
(0) is stamped when it arrives.
"""

from __future__ import annotations

import bisect
import threading
import time
from collections import deque
from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

from pipeline.errors import ProtocolError
from pipeline.protocol import JointState, State

SOURCES = ("joint_state", "state")  # in order of preference
KEEP = 512  # samples kept per source (~0.5 s of a 1 kHz driver, 25 s of the state at 20 Hz)


class JointTrack:
    """Joint samples (rad) of one robot with ``nq`` joints by stamp (Unix s), per source."""

    def __init__(self, nq: int, max_age: float = 0.1, sources: tuple[str, ...] = SOURCES) -> None:
        self.nq = nq
        self.max_age = max_age
        self.sources = sources
        self._samples: dict[str, deque[tuple[float, NDArray[np.float64]]]] = {
            s: deque(maxlen=KEEP) for s in SOURCES
        }
        self._lock = threading.Lock()
        self.rejected = 0  # samples of the wrong length or malformed

    def add(self, source: str, stamp: float, positions: NDArray[np.float64]) -> None:
        if positions.shape != (self.nq,):
            self.rejected += 1
            return
        stamp = stamp if stamp > 0 else time.time()
        with self._lock:
            buf = self._samples[source]
            if buf and stamp < buf[-1][0]:  # out of order: keep the buffer sorted by stamp
                items = sorted([*buf, (stamp, positions)], key=lambda s: s[0])
                buf.clear()
                buf.extend(items[-KEEP:])
            else:
                buf.append((stamp, positions))

    def subscriber(self, source: str) -> Callable[[bytes, str], None]:
        """The subscriber callback of ``source``: ``"joint_state"`` (the driver's measured joints)
        or ``"state"`` (the motion node's state)."""

        def on_sample(payload: bytes, key: str) -> None:
            try:
                msg = JointState.from_bytes(payload) if source == "joint_state" else State.from_bytes(payload)
            except ProtocolError:
                self.rejected += 1
                return
            q = msg.positions if isinstance(msg, JointState) else msg.joint_positions
            self.add(source, msg.stamp, q)

        return on_sample

    def at(self, stamp: float) -> tuple[NDArray[np.float64], str] | None:
        """The joints at ``stamp`` and their source, or None (see the module docstring)."""
        with self._lock:
            for source in self.sources:
                q = _lookup(list(self._samples[source]), stamp, self.max_age)
                if q is not None:
                    return q, source
        return None


def _lookup(
    samples: list[tuple[float, NDArray[np.float64]]], stamp: float, max_age: float
) -> NDArray[np.float64] | None:
    if not samples:
        return None
    stamps = [s for s, _ in samples]
    i = bisect.bisect_left(stamps, stamp)
    before = samples[i - 1] if i > 0 else None
    after = samples[i] if i < len(samples) else None
    if before is not None and after is not None:
        (t0, q0), (t1, q1) = before, after
        if stamp - t0 <= max_age and t1 - stamp <= max_age:
            w = 0.0 if t1 <= t0 else (stamp - t0) / (t1 - t0)
            return q0 + w * (q1 - q0)
    near = min((s for s in (before, after) if s is not None), key=lambda s: abs(s[0] - stamp))
    return near[1] if abs(near[0] - stamp) <= max_age else None
