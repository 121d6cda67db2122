"""A fixed-rate schedule for the control loop, with the figures a client needs to trust it.

A cycle is scheduled every ``period`` s. Its *lateness* is how far its start falls behind its
scheduled time; it *misses its deadline* when its work ends after the next cycle's scheduled start
(the next cycle then covers the periods skipped, so the motion keeps real time). Figures: cycles,
missed deadlines and their fraction, worst lateness since start, and over the last ``window``
cycles the measured mean period, median and p99 lateness. Memory is fixed at construction (a ring
of ``window`` floats, touched once), so a soak of hours costs nothing more than its first second.
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
import threading
import time

import numpy as np

WINDOW = 1 << 16  # cycles kept for percentiles (~65 s at 1 kHz)
STEP_BUDGET = 0.6  # of a period: a cycle steps the periods it owes only while they fit in this
MAX_OWED = 50  # periods owed at most (50 ms at 1 kHz); beyond, the motion lags real time (counted)


class Deadlines:
    """Fixed-rate schedule with measurement (seconds)."""

    def __init__(self, period: float, busy_wait: float, window: int = WINDOW, catch_up: bool = True) -> None:
        self.period = period
        # catch_up False: one step a cycle, owed periods dropped (a driven arm: a command must not
        # move faster than the joint limits allow in one period to make up for lost time)
        self.catch_up = catch_up
        self.busy_wait = busy_wait
        self.next = time.perf_counter()
        self._lateness = np.full(window, np.nan)  # s, ring; filled now so RSS does not creep later
        self._starts = np.full(window, np.nan)  # s, perf_counter at each cycle start
        self.cycles = 0
        self.missed = 0  # cycles whose work ended after the next cycle's scheduled start
        self.skipped = 0  # periods skipped to catch up
        self.worst_lateness = 0.0  # s, since start
        self.between = True  # the loop is between two cycles (its work done, waiting for the next)
        self._idle = threading.Event()  # set while between cycles: other threads wait on it, not poll
        self._idle.set()
        self.owed = 0  # periods the motion has not stepped yet (a deferred cycle, a missed deadline)
        self.dropped = 0  # periods given up beyond MAX_OWED: the motion ran that much behind real time
        self.step_cost = 0.0  # s, running mean of one step's work (the loop measures it)

    def wait(self) -> None:
        """Sleep until the next scheduled start."""
        while True:
            left = self.next - time.perf_counter()
            if left <= 0:
                break
            if left > self.busy_wait:
                time.sleep(left - self.busy_wait)
            # the last stretch: yield the GIL but do not sleep (sleep overshoots by ~60-100 us)
            elif left > 0:
                time.sleep(0)
        now = time.perf_counter()
        self.between = False
        self._idle.clear()
        late = now - self.next
        i = self.cycles % self._lateness.size
        self._lateness[i] = late
        self._starts[i] = now
        self.worst_lateness = max(self.worst_lateness, late)
        self.cycles += 1

    def done(self) -> int:
        """End of a cycle: schedule the next; returns how many periods the next cycle must cover (1
        normally, more after a missed deadline: the motion keeps real time)."""
        now = time.perf_counter()
        self.between = True
        self.next += self.period
        self._idle.set()
        if now <= self.next:
            return 1
        self.missed += 1
        behind = int(math.ceil((now - self.next) / self.period))
        self.skipped += behind
        self.next += behind * self.period
        return 1 + behind

    def owe(self, periods: int) -> None:
        """``periods`` more periods to step (the motion keeps real time); beyond MAX_OWED dropped."""
        self.owed += periods
        if self.owed > MAX_OWED:
            self.dropped += self.owed - MAX_OWED
            self.owed = MAX_OWED

    def steps_now(self) -> int:
        """How many owed periods this cycle steps: at least one, and more only while they fit in
        ``STEP_BUDGET`` of its period after its (possibly late) start. Catching up a deferred cycle
        in one go made a cycle that waited for a set do two or three steps' work in what was left
        of its period: measured, most missed deadlines of the whole arm under load were those."""
        if not self.catch_up:
            self.dropped += max(0, self.owed - 1)
            self.owed = 0
            return 1
        left = STEP_BUDGET * self.period - (time.perf_counter() - self.next)
        n = 1 if self.step_cost <= 0.0 else int(left / self.step_cost)
        n = max(1, min(self.owed, n))
        self.owed -= n
        return n

    def stepped(self, steps: int, seconds: float) -> None:
        """The work of ``steps`` steps took ``seconds``: the running mean of one step's cost."""
        cost = seconds / max(steps, 1)
        self.step_cost = cost if self.step_cost <= 0.0 else 0.95 * self.step_cost + 0.05 * cost

    def wait_quiet(self, need: float, max_wait: float = 0.003) -> None:
        """From another thread, before a long call that holds the GIL (``json.loads`` of a large
        set): wait, at most ``max_wait`` s, until the loop is between cycles with ``need`` s (capped
        at 80 % of a period) before its next start, so that the call does not delay a cycle. The
        wait blocks on an event the loop sets at the end of each cycle (no polling: a thread that
        wakes every 50 us to look takes the GIL from the loop as often)."""
        need = min(need, 0.8 * self.period)
        end = time.perf_counter() + max_wait
        while True:
            left = end - time.perf_counter()
            if left <= 0 or not self._idle.wait(left):
                return
            slack = self.next - time.perf_counter()
            if slack >= need:
                return
            # too little of this window is left: sleep past the loop's next start, then wait for its end
            time.sleep(max(0.0, min(slack, end - time.perf_counter())) + 0.00002)

    def _recent(self, n: int) -> tuple[np.ndarray, np.ndarray]:
        """Lateness and start times of the last ``n`` cycles, oldest first."""
        size = self._lateness.size
        n = min(n, self.cycles, size)
        idx = (self.cycles - n + np.arange(n)) % size
        return self._lateness[idx], self._starts[idx]

    def figures(self, recent: int = 1000) -> dict[str, float]:
        """What ``ppc/state`` carries as ``loop`` (ms, counts): cheap enough for every state."""
        late, starts = self._recent(recent)
        # (the loop's thread, 20 Hz: O(1) and one partition, not np.mean(np.diff) and np.percentile)
        period = float(starts[-1] - starts[0]) / (starts.size - 1) if starts.size > 1 else self.period
        return {
            "rate_hz": 1.0 / self.period,
            "period_ms": period * 1e3,
            "cycles": float(self.cycles),
            "missed_deadlines": float(self.missed),
            "missed_fraction": self.missed / max(self.cycles, 1),
            "worst_lateness_ms": self.worst_lateness * 1e3,
            "lateness_ms_p99": _quantile(late, 0.99) * 1e3 if late.size else 0.0,
            "owed_periods": float(self.owed),
            "dropped_periods": float(self.dropped),
        }

    def stats(self) -> dict[str, float]:
        """The summary's figures (us) over the last ``window`` cycles, plus the totals."""
        late, _ = self._recent(self._lateness.size)
        lat = late * 1e6
        periods = np.diff(lat) + self.period * 1e6 if lat.size > 1 else np.zeros(1)
        jitter = np.abs(periods - self.period * 1e6)
        return {
            "cycles": int(self.cycles),
            "missed_deadlines": int(self.missed),
            "missed_fraction": float(self.missed / max(self.cycles, 1)),
            "worst_lateness_us": float(self.worst_lateness * 1e6),
            "dropped_periods": int(self.dropped),
            "lateness_us_median": float(np.median(lat)) if lat.size else 0.0,
            "lateness_us_p99": float(np.percentile(lat, 99)) if lat.size else 0.0,
            "period_jitter_us_median": float(np.median(jitter)),
            "period_jitter_us_p99": float(np.percentile(jitter, 99)),
        }


def _quantile(x: np.ndarray, q: float) -> float:
    """``np.percentile(x, 100 q)`` (linear interpolation) by one partition: ~5x cheaper."""
    pos = q * (x.size - 1)
    lo = int(math.floor(pos))
    hi = min(lo + 1, x.size - 1)
    part = np.partition(x, (lo, hi))
    return float(part[lo] + (pos - lo) * (part[hi] - part[lo]))


def set_realtime(priority: int) -> bool:
    """SCHED_FIFO at ``priority`` for the calling thread (0: back to normal). False if not allowed."""
    try:
        if priority > 0:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
        else:
            os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
        return True
    except (AttributeError, PermissionError, OSError):
        return False


# The pollers: one child process per CPU at SCHED_IDLE that only spins. A poller runs when nothing
# else on its CPU does, so the CPU never idles (halts). On a virtual machine a halted vCPU has to be
# woken and rescheduled by the host, and the loop and the threads that hold the GIL for it then run
# late and cache-cold: measured on this project's 2-core VM, the soak's missed deadlines on a quiet
# machine went from 1.0 % (tool) and 2.4 % (whole arm) to 0.2 % and 0.7 % with the pollers, the
# figures the same machine gives under load. This is the kernel's idle=poll without privileges. A
# poller yields to every other task (perception, other programs) and dies with the node
# (PR_SET_PDEATHSIG, and it watches its parent).
_POLLER = """
import ctypes, os, signal, sys
parent = int(sys.argv[1])
try:
    ctypes.CDLL(None).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
except Exception:
    pass
os.sched_setaffinity(0, {int(sys.argv[2])})
os.sched_setscheduler(0, os.SCHED_IDLE, os.sched_param(0))
while os.getppid() == parent:
    for _ in range(1000000):
        pass
"""


def keep_awake() -> list[subprocess.Popen[bytes]]:
    """Pin the calling thread (the loop) to the last CPU it may use and start a poller on each of
    those CPUs (see above); none on a single CPU or when the system refuses."""
    cpus = sorted(os.sched_getaffinity(0))
    if len(cpus) < 2:
        return []
    pollers: list[subprocess.Popen[bytes]] = []
    try:
        os.sched_setaffinity(0, {cpus[-1]})
        for cpu in cpus:
            pollers.append(subprocess.Popen(
                [sys.executable, "-c", _POLLER, str(os.getpid()), str(cpu)],
                stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
            ))  # fmt: skip
    except (OSError, ValueError):
        pass
    return pollers


def stop_pollers(pollers: list[subprocess.Popen[bytes]]) -> None:
    for p in pollers:
        p.kill()
    for p in pollers:
        p.wait()
