"""``ppc bench pipeline``: perception-to-motion latency over Zenoh and the 1 kHz loop's timing.

A real ``ppc motion-node`` process runs its loop (generator + CLIK on the LWR4+) for ``seconds``
(default 30) while this process publishes obstacle sets to it over Zenoh on loopback at 30 Hz, as a
perception stream would (:func:`bench_obstacles`: fit noise on every set, a real move now and
then). The motion node measures each set's
latency (``sent`` -> decoded and validated) and its loop (period jitter, lateness, missed
deadlines); this prints them, plus the in-process decode cost per obstacle for reference.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from motion.avoidance import Obstacle
from motion.superellipsoid import Superellipsoid
from pipeline.bus import Bus, zenoh_config
from pipeline.nodes.children import NodeProcess, free_ports, ppc_command
from pipeline.protocol import Keys, ObstacleSet


def bench_obstacles(k: int, seq: int, rng: np.random.Generator | None = None) -> tuple[Obstacle, ...]:
    """A table and ``k - 1`` boxes around the workspace (away from the arm's path) as a perception
    stream sees them: 0.5 mm of fit noise on every set (each set is new on the wire), and one box
    moving 3 cm every 30th set (a real change, re-activated by the generator)."""
    rng = rng or np.random.default_rng(seq)
    out = [
        Obstacle(
            "table", Superellipsoid(np.array([0.5, 0.0, -0.1]), np.array([1.5, 1.5, 0.1]), 2.0), gain=0.01
        )
    ]
    for i in range(k - 1):
        a = 2 * np.pi * i / max(1, k - 1)
        moved = 0.03 * ((seq // 30) % 2) if i == (seq // 30) % max(1, k - 1) else 0.0
        c = [0.55 + 0.3 * np.cos(a) + moved, 0.45 * np.sin(a), 0.05 + rng.uniform(-5e-4, 5e-4)]
        out.append(
            Obstacle(
                f"obj{i + 1}",
                Superellipsoid.from_quaternion(c, [0.03, 0.04, 0.05], 2.0, [1, 0, 0, 0.1 * i]),
                gain=0.1,
            )
        )
    return tuple(out)


def decode_cost_us(k: int, n: int = 200) -> float:
    payload = ObstacleSet(bench_obstacles(k, 0), seq=1).to_bytes()
    t = time.perf_counter()
    for _ in range(n):
        ObstacleSet.from_bytes(payload)
    return (time.perf_counter() - t) / n * 1e6


def run_bench(
    seconds: float = 30.0, rate: float = 30.0, obstacles: int = 8, realtime: bool = True,
    progress: bool = False,
) -> dict[str, Any]:  # fmt: skip
    """Run the benchmark; returns the figures (see the module docstring)."""
    work = Path(tempfile.mkdtemp(prefix="ppc-bench-"))
    pm, pb = free_ports(2)
    argv = ppc_command(
        "motion-node", "--target", "0.45", "-0.35", "0.2", "--no-wait", "--hold-timeout", "0", "--duration", repr(seconds),
        "--listen", f"tcp/127.0.0.1:{pm}", "--connect", f"tcp/127.0.0.1:{pb}", "--summary", str(work / "motion.json"),
    )  # fmt: skip
    if not realtime:
        argv.append("--no-realtime")
    bus = Bus(zenoh_config([f"tcp/127.0.0.1:{pb}"], [f"tcp/127.0.0.1:{pm}"]), Keys(), "bench")
    node = NodeProcess("motion", argv, work / "motion.log")
    sent = 0
    try:
        if not bus.wait_subscribed("ppc/obstacles", 30.0):
            raise RuntimeError(f"the motion node did not subscribe:\n{node.stderr()}")
        period = 1.0 / rate
        nxt = time.monotonic()
        rng = np.random.default_rng(0)
        while node.alive():
            obs = bench_obstacles(obstacles, sent, rng)
            bus.put("ppc/obstacles", ObstacleSet(obs, seq=sent, frame=sent).to_bytes(clock=time.time))
            sent += 1
            nxt += period
            if progress and sent % int(max(rate, 1)) == 0:  # about once a second, on a terminal only
                sys.stderr.write(f"\r  {sent / rate:5.0f} / {seconds:g} s, {sent} obstacle sets sent")
                sys.stderr.flush()
            time.sleep(max(0.0, nxt - time.monotonic()))
        if progress:
            sys.stderr.write("\n")
        node.stop()
    finally:
        node.kill()
        bus.close()
    summary = json.loads((work / "motion.json").read_text())
    return {
        "seconds": seconds,
        "obstacles_per_set": obstacles,
        "sets_sent": sent,
        "sets_received": summary["obstacle_sets_received"],
        "latency_ms_median": summary["latency_ms_median"],
        "latency_ms_p99": summary["latency_ms_p99"],
        "transport_ms_median": summary["transport_ms_median"],
        "transport_ms_p99": summary["transport_ms_p99"],
        "decode_us_per_set": round(decode_cost_us(obstacles), 1),
        "cycles": summary["cycles"],
        "missed_deadlines": summary["missed_deadlines"],
        "missed_fraction": summary["missed_fraction"],
        "period_jitter_us_median": summary["period_jitter_us_median"],
        "period_jitter_us_p99": summary["period_jitter_us_p99"],
        "lateness_us_median": summary["lateness_us_median"],
        "lateness_us_p99": summary["lateness_us_p99"],
        "realtime": summary["realtime"],
    }


def main(args: argparse.Namespace | list[str] | None = None) -> int:
    """Entry point of ``ppc bench pipeline`` (a Namespace with ``seconds``) or ``python -m pipeline.evaluation.bench_pipeline``."""
    p = argparse.ArgumentParser(prog="ppc bench pipeline", description=__doc__.splitlines()[0])
    p.add_argument("--seconds", type=float, default=30.0)
    p.add_argument("--rate", type=float, default=30.0, help="obstacle sets per second")
    p.add_argument("--obstacles", type=int, default=8, help="obstacles per set (table included)")
    p.add_argument("--no-realtime", action="store_true", help="run the loop without SCHED_FIFO")
    p.add_argument("--json", action="store_true")
    if isinstance(args, argparse.Namespace):
        opts = p.parse_args([])
        if getattr(args, "seconds", None):
            opts.seconds = args.seconds
        opts.json = bool(getattr(args, "json", False))
    else:
        opts = p.parse_args(args)
    r = run_bench(opts.seconds, opts.rate, opts.obstacles, realtime=not opts.no_realtime,
                  progress=not opts.json and sys.stderr.isatty())  # fmt: skip
    if opts.json:
        print(json.dumps(r))
        return 0
    print(
        f"pipeline over Zenoh (loopback), {r['seconds']:g} s, {r['obstacles_per_set']} obstacles per set, {r['sets_received']}/{r['sets_sent']} sets received"
    )
    print(
        f"  latency perception -> motion (sent -> decoded): median {r['latency_ms_median']:.3f} ms, p99 {r['latency_ms_p99']:.3f} ms"
    )
    print(
        f"  of which transport (sent -> subscriber callback): median {r['transport_ms_median']:.3f} ms, p99 {r['transport_ms_p99']:.3f} ms"
    )
    print(
        f"  decode + validate in-process: {r['decode_us_per_set']:.0f} us per set (first sight of its obstacles)"
    )
    print(f"  1 kHz loop: {r['cycles']} cycles, missed deadlines {r['missed_deadlines']} ({100 * r['missed_fraction']:.2f} %), "
          f"period jitter median {r['period_jitter_us_median']:.1f} us, p99 {r['period_jitter_us_p99']:.1f} us "
          f"(SCHED_FIFO: {'yes' if r['realtime'] else 'no'})")  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
