"""``ppc bench motion``: wall time of one generator step (avoidance + dynamics + integrator) for
1, 4, 16 and 64 obstacles, and of the full robot control step when the robot module is present."""

from __future__ import annotations

import time

import numpy as np

from motion.avoidance import Obstacle
from motion.generator import Generator, GeneratorOptions
from motion.superellipsoid import Superellipsoid


def ring_of_obstacles(k: int, seed: int = 0) -> list[Obstacle]:
    """k superellipsoids of mixed exponent and rotation around the straight start-target line."""
    rng = np.random.default_rng(seed)
    out = []
    for i in range(k):
        angle = 2 * np.pi * i / k
        center = np.array([0.3 * np.cos(angle), 0.3 * np.sin(angle), rng.uniform(-0.3, 0.3)])
        shape = Superellipsoid.from_quaternion(
            center, rng.uniform(0.03, 0.08, 3), float(rng.choice([1, 2, 3])), rng.normal(size=4)
        )
        out.append(Obstacle(f"o{i}", shape))
    return out


def time_steps(gen: Generator, n: int = 20000) -> np.ndarray:
    """Per-call wall time (microseconds) of ``gen.step()``, n calls after a warm-up."""
    for _ in range(200):
        gen.step()
    out = np.empty(n)
    clock = time.perf_counter_ns
    for i in range(n):
        t0 = clock()
        gen.step()
        out[i] = clock() - t0
    return out / 1000.0


def generator_figures(counts=(1, 4, 16, 64), n: int = 20000) -> list[dict]:
    rows = []
    for k in counts:
        gen = Generator([0.0, 0.0, -0.6], [0.0, 0.0, 0.6], ring_of_obstacles(k), options=GeneratorOptions())
        us = time_steps(gen, n)
        rows.append(
            {"obstacles": k, "median_us": float(np.median(us)), "p99_us": float(np.percentile(us, 99))}
        )
    return rows


def main(args=None) -> int:
    print("generator step (PPC avoidance + second-order dynamics + barrier-safe integrator), 3-D task space")
    print(f"{'obstacles':>10} {'median us':>10} {'p99 us':>10}")
    for row in generator_figures():
        print(f"{row['obstacles']:>10} {row['median_us']:>10.2f} {row['p99_us']:>10.2f}")
    from pipeline.evaluation import bench_arm

    return int(bench_arm.main(args) or 0)
