"""The motion node under sustained load, as a real process over Zenoh (issue 14 items 8, 9, 13):
flat memory and < 1 % missed 1 kHz deadlines with 64-obstacle sets at 100 Hz and targets at 50 Hz
for a minute; at the documented maximum (256 obstacles, every set changing, 200 sets/s) it sheds
load, never acts on a set older than its bound, keeps publishing its state and never penetrates.

``PPC_SOAK_SECONDS`` shortens or lengthens the soak (default 60). The figures are printed (``-s``)
for the README."""

from __future__ import annotations

import json
import os
import threading
import time

import numpy as np
import pytest
from node_peer import TARGET, Peer, motion_argv

pytestmark = pytest.mark.serial  # real-time figures: run alone (Makefile)

SOAK = float(os.environ.get("PPC_SOAK_SECONDS", "60"))
# memory, set rate, safety and the < 1 % deadline goal are asserted in both modes; the whole-arm
# soak is shorter to keep `make test` within its budget.
SOAK_SECONDS = {"tool": SOAK, "arm": SOAK / 4}
WARMUP = 10.0  # s before the first measurement (imports, numba, first sets)


def rss_kb(pid: int) -> int:
    with open(f"/proc/{pid}/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    raise AssertionError("no VmRSS")


def load_sets(
    peer: Peer, stop: threading.Event, n: int, rate: float, all_change: bool, targets: float
) -> None:
    """``n`` obstacles per set at ``rate`` Hz, on the far side of the table (clear of the motion):
    perception-like noise of 0.5 mm on every obstacle and one moving 5 cm/s, or every obstacle
    moving (``all_change``); targets alternating between two points at ``targets`` Hz."""
    rng = np.random.default_rng(1)
    base = np.column_stack(
        [rng.uniform(-0.3, 0.3, n), rng.uniform(0.45, 0.9, n), rng.uniform(-0.25, -0.05, n)]
    )
    period, t_period = 1.0 / rate, 1.0 / targets if targets else None
    goals = ([0.45, -0.35, 0.2], [0.4, -0.3, 0.25])
    start = time.monotonic()
    k = 0
    next_target = start
    while not stop.is_set():
        t = time.monotonic() - start
        centres = base + rng.normal(0.0, 0.0005, base.shape)
        if all_change:
            centres[:, 0] += 0.01 * np.sin(6.0 * t + np.arange(n))
        else:
            centres[0, 0] += 0.05 * t % 0.3
        obstacles = [{"id": f"o{i}", "center": c, "semi_axes": [0.03, 0.03, 0.04], "m": 2, "gain": 0.05}
                     for i, c in enumerate(centres.tolist())]  # fmt: skip
        msg = {"schema": 1, "seq": k, "frame": k, "sent": time.time(), "obstacles": obstacles}
        peer.bus.put("ppc/obstacles", json.dumps(msg).encode())
        now = time.monotonic()
        if t_period and now >= next_target:
            peer.bus.put("ppc/target", json.dumps({"schema": 1, "position": goals[k % 2]}).encode())
            next_target += t_period
        k += 1
        time.sleep(max(0.0, start + k * period - time.monotonic()))


def _window(states: list, t0: float, t1: float, arrivals: list[float]) -> list:
    return [s for s, a in zip(states, arrivals) if t0 <= a <= t1]


@pytest.mark.parametrize("avoid", ["tool", "arm"])
def test_soak_flat_memory_and_deadlines(ports, procs, avoid: str) -> None:
    seconds = SOAK_SECONDS[avoid]
    pm, pt = ports(2)
    motion = procs.start(*motion_argv(pm, pt, "--target", *map(str, TARGET), "--json", "--avoid", avoid))
    peer = Peer(pt, pm)
    stop = threading.Event()
    pub = threading.Thread(target=load_sets, args=(peer, stop, 64, 100.0, False, 50.0), daemon=True)
    try:
        peer.wait_state(lambda s: s.status in ("waiting", "moving"), timeout=60)
        pub.start()
        t0 = time.monotonic()
        time.sleep(WARMUP)
        rss0, first = rss_kb(motion.pid), peer.states[-1]
        load0 = os.getloadavg()[0]
        time.sleep(seconds)
        rss1, last = rss_kb(motion.pid), peer.states[-1]
        stop.set()
        pub.join(5)
        code, out, err = procs.stop(motion)
        assert code == 0, err
        summary = json.loads(out)
        cycles = last.loop["cycles"] - first.loop["cycles"]
        missed = last.loop["missed_deadlines"] - first.loop["missed_deadlines"]
        sets = last.inputs["obstacle_sets_applied"] - first.inputs["obstacle_sets_applied"]
        figures = {
            "seconds": seconds, "load_average": [load0, os.getloadavg()[0]], "rss_kb": [rss0, rss1],
            "cycles": cycles, "missed": missed, "missed_percent": 100 * missed / cycles,
            "sets_applied_per_s": sets / seconds, "latency_ms_median": summary["latency_ms_median"],
            "latency_ms_p99": summary["latency_ms_p99"], "worst_lateness_ms": last.loop["worst_lateness_ms"],
            "shed": summary["obstacle_sets_shed"], "stale": summary["obstacle_sets_stale"], "avoid": avoid,
            "deferred": last.inputs.get("deferred_cycles", 0) - first.inputs.get("deferred_cycles", 0),
        }  # fmt: skip
        print("soak:", json.dumps(figures))
        assert rss1 - rss0 < 2048, figures  # flat: < 2 MB over the soak (issue 14 measured ~4 MB/min)
        assert sets > 0.9 * 100 * seconds, figures  # (almost) every set applied
        assert not summary["penetrated"]
        assert time.monotonic() - t0 > seconds
        assert missed < 0.01 * cycles, figures  # the goal: < 1 % of the 1 kHz deadlines missed
    finally:
        stop.set()
        peer.close()


def test_overload_sheds_and_keeps_its_bounds(ports, procs) -> None:
    pm, pt = ports(2)
    motion = procs.start(
        *motion_argv(pm, pt, "--target", *map(str, TARGET), "--json", "--hold-timeout", "0", "--avoid", "arm")
    )
    peer = Peer(pt, pm)
    stop = threading.Event()
    pub = threading.Thread(target=load_sets, args=(peer, stop, 256, 200.0, True, 0.0), daemon=True)
    try:
        peer.wait_state(lambda s: s.status in ("waiting", "moving"), timeout=60)
        pub.start()
        time.sleep(5.0)
        t0, first = time.monotonic(), peer.states[-1]
        time.sleep(10.0)
        t1, last = time.monotonic(), peer.states[-1]
        stop.set()
        pub.join(5)
        code, out, err = procs.stop(motion)
        assert code == 0, err
        summary = json.loads(out)
        window = _window(peer.states, t0, t1, peer.arrivals)
        applied = (last.inputs["obstacle_sets_applied"] - first.inputs["obstacle_sets_applied"]) / (t1 - t0)
        figures = {
            "state_hz": len(window) / (t1 - t0), "sets_applied_per_s": applied,
            "shed": summary["obstacle_sets_shed"], "stale": summary["obstacle_sets_stale"],
            "latency_ms_max": max(s.latency_ms or 0.0 for s in window),
            "missed_percent": 100 * (last.loop["missed_deadlines"] - first.loop["missed_deadlines"])
            / max(1.0, last.loop["cycles"] - first.loop["cycles"]),
        }  # fmt: skip
        print("overload:", json.dumps(figures))
        assert figures["state_hz"] > 15, figures
        assert summary["obstacle_sets_shed"] > 0  # it sheds instead of queueing
        assert figures["latency_ms_max"] < 500, figures  # never acts on a set older than max_set_age
        assert not summary["penetrated"]
    finally:
        stop.set()
        peer.close()
