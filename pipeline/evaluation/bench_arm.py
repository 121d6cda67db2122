"""Benchmark of the full control step on the LWR4+: generator (16 obstacles) + CLIK, one 1 kHz cycle.

Run: ``python -m pipeline.evaluation.bench_arm`` (``ppc bench motion`` calls :func:`main` after the generator
figures). Prints the median and p99 wall time (us) of: the generator step, the CLIK step, and both
together, for the 6-D CLIK task (orientation held) and the 3-D one (orientation free).
"""

from __future__ import annotations

import time

import numpy as np

from motion.avoidance import Obstacle
from motion.generator import Generator
from motion.robot.clik import Clik
from motion.robot.model import load_robot
from motion.superellipsoid import Superellipsoid

Q0_DEG = [-30, 70, 0, -80, 0, 30, 0]


def _obstacles(p0: np.ndarray, target: np.ndarray, k: int, seed: int = 0) -> list[Obstacle]:
    """k small spheres scattered around the path, none containing its ends."""
    rng = np.random.default_rng(seed)
    out: list[Obstacle] = []
    while len(out) < k:
        c = p0 + rng.uniform(0, 1) * (target - p0) + rng.normal(scale=0.15, size=3)
        r = rng.uniform(0.03, 0.06)
        if min(np.linalg.norm(c - p0), np.linalg.norm(c - target)) > r + 0.05:
            out.append(Obstacle(f"s{len(out)}", Superellipsoid(c, np.full(3, r))))
    return out


def bench_control_step(
    n_obstacles: int = 16, steps: int = 3000, orientation_mode: str = "hold"
) -> dict[str, float]:
    """Median/p99 (us) of generator step, CLIK step and the full cycle."""
    robot = load_robot("lwr4plus")
    q = np.radians(Q0_DEG)
    p0 = robot.tool_position(q)
    target = np.array([-0.495, -0.3, 0.18])
    gen = Generator(p0, target, _obstacles(p0, target, n_obstacles), dt=0.001)
    clik = Clik(robot, dt=0.001, orientation_mode=orientation_mode)
    gen_ns, clik_ns, total_ns = np.empty(steps), np.empty(steps), np.empty(steps)
    for k in range(steps):
        t0 = time.perf_counter_ns()
        p_des = gen.position
        gen.step()
        t1 = time.perf_counter_ns()
        q, _ = clik.step(q, p_des, (gen.position - p_des) / 0.001)
        t2 = time.perf_counter_ns()
        gen_ns[k], clik_ns[k], total_ns[k] = t1 - t0, t2 - t1, t2 - t0
    warm = slice(100, None)  # first cycles include compilation/caches
    stats = {}
    for name, arr in (("generator", gen_ns), ("clik", clik_ns), ("control_step", total_ns)):
        stats[f"{name}_us_median"] = float(np.median(arr[warm]) / 1e3)
        stats[f"{name}_us_p99"] = float(np.percentile(arr[warm], 99) / 1e3)
    return stats


def main(args: object = None) -> int:
    """Print the figures; ``args`` (the ``ppc bench`` namespace) is accepted and not used. Returns 0."""
    print("LWR4+ control step (generator with 16 obstacles + CLIK), 1 kHz cycle:")
    worst = 0.0
    for mode, task in (("hold", "6-D task, orientation held"), ("free", "3-D task, orientation free")):
        stats = bench_control_step(orientation_mode=mode)
        worst = max(worst, stats["control_step_us_median"])
        print(f" CLIK {task}:")
        for name in ("generator", "clik", "control_step"):
            print(
                f"  {name:13s} median {stats[f'{name}_us_median']:7.1f} us   p99 {stats[f'{name}_us_p99']:7.1f} us"
            )
    print(f"  goal: control_step median <= 50 us -> {'met' if worst <= 50 else 'NOT met'}")
    return 0


if __name__ == "__main__":
    main()
