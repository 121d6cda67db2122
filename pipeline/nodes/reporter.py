"""The motion node's measuring and state publishing, on a thread of its own beside the 1 kHz loop.

Measuring the arm (the tool's level in every obstacle, the links' certified clearance) and
building, encoding and sending ``<prefix>/state`` cost ~0.15 ms together: as one piece of a
control cycle they made it long enough to be cut by the other threads' requests for the GIL (a
cycle holding the GIL past the switch interval waits a whole interval for it back), and these
cycles missed most of the deadlines the loop missed. Here the same work runs at
``measure_rate`` Hz (the state every ``state_rate`` Hz), each piece started right after a control
cycle with that much time before the next (:meth:`Deadlines.wait_quiet`), under the node's lock:
it reads one consistent configuration, and the loop simply defers a cycle in the rare case that
it still holds the lock then (the command holds still: safe). A status change is still published
by the loop itself, at once (:meth:`Report.set_status`).
"""

from __future__ import annotations

import sys
import threading
import time
from typing import Any

from pipeline.nodes.deadlines import set_realtime

MEASURE_RATE = 50.0  # Hz: the tool's levels (the summary's minimum levels, ``penetrated``)
PIECE_S = 0.0003  # s before the loop's next cycle that a piece needs (measured ~0.15 ms, 2x margin)


class Reporter:
    """Thread measuring and publishing the state of one :class:`MotionNode` (typed loosely: no
    import circle). :meth:`start` after the node's first state, :meth:`close` at its end."""

    def __init__(
        self, node: Any, state_rate: float, measure_rate: float = MEASURE_RATE, realtime_priority: int = 0
    ) -> None:
        self.node = node
        self.measure_period = 1.0 / max(measure_rate, state_rate)
        self.state_every = max(1, round(max(measure_rate, state_rate) / state_rate))
        self.realtime_priority = (
            realtime_priority  # > 0: SCHED_FIFO priority of the thread (below the loop's)
        )
        self.errors = 0  # cycles that raised (the summary's ``reporter_errors``)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def start(self) -> None:
        self._thread = threading.Thread(target=self._run, name="ppc-reporter", daemon=True)
        self._thread.start()

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(2.0)
            self._thread = None

    def _run(self) -> None:
        # (the intake's reason: a thread preempted while it holds the GIL would stall the loop)
        if self.realtime_priority > 0:
            set_realtime(self.realtime_priority)
        node, rep = self.node, self.node.report
        due = time.monotonic()
        k = 0
        while not self._stop.wait(max(0.0, due - time.monotonic())):
            due += self.measure_period
            if due < time.monotonic():  # behind (a long pause): no burst to catch up
                due = time.monotonic() + self.measure_period
            node.deadlines.wait_quiet(PIECE_S)
            try:
                with node.lock:
                    if k % self.state_every == 0:
                        rep.measure_links()
                        rep.publish()
                    else:
                        rep.measure()
            except Exception as exc:  # a bug must not stop the reports: count it, say it, go on
                self.errors += 1
                print(f"ppc motion-node: reporter: {type(exc).__name__}: {exc}", file=sys.stderr, flush=True)
            k += 1
