"""Benchmark of the full 1 kHz control step on each arm: tool-only (generator with 16 obstacles +
CLIK) and whole-arm (the same + link barriers, qp, acceptance check: motion.robot.whole_arm).

Run: ``python -m pipeline.evaluation.bench_arm`` (``ppc bench motion`` calls :func:`main` after the
generator figures). Prints the median and p99 wall time (us) per arm and task (and the thread's
CPU time, which a loaded machine's preemptions do not inflate), and the whole-arm step as a ratio
of the tool-only one. Goal (issue 11): whole-arm median <= 100 us, p99 <= 300 us.
The obstacles are 16 spheres scattered around the tool's path, none touching the arm at the start,
so the links do meet some of them on the way (the clearance kernels run every cycle).
"""

from __future__ import annotations

import time

import numpy as np

from motion.avoidance import Obstacle
from motion.generator import Dynamics, Generator
from motion.robot.clik import Clik
from motion.robot.model import Robot, load_robot
from motion.robot.whole_arm import WholeArm
from motion.superellipsoid import Superellipsoid

# arm: (model, start joints (deg), target offset from the start tool position (m))
ARMS = {
    "lwr4plus": ("lwr4plus", [-30, 70, 0, -80, 0, 30, 0], [0.0, -0.585, 0.16]),
    "panda": ("panda", [0, -30, 0, -130, 0, 100, 45], [-0.1, 0.3, -0.1]),
    "ur5": ("ur5", [0, -100, 100, -90, -90, 0], [-0.1, 0.3, -0.1]),
}
GOAL_MEDIAN_US, GOAL_P99_US = 100.0, 300.0


def _obstacles(
    robot: Robot, q0: np.ndarray, p0: np.ndarray, target: np.ndarray, k: int, seed: int = 0
) -> list[Obstacle]:
    """k small spheres scattered around the path, none containing its ends nor touching the arm at q0."""
    rng = np.random.default_rng(seed)
    out: list[Obstacle] = []
    while len(out) < k:
        c = p0 + rng.uniform(0, 1) * (target - p0) + rng.normal(scale=0.15, size=3)
        r = rng.uniform(0.03, 0.06)
        shape = Superellipsoid(c, np.full(3, r))
        if (
            min(np.linalg.norm(c - p0), np.linalg.norm(c - target)) > r + 0.05
            and robot.link_clearance(q0, [shape]).min() > 0.02
        ):
            out.append(Obstacle(f"s{len(out)}", shape))
    return out


def _stats(ns: np.ndarray) -> tuple[float, float]:
    warm = ns[100:]  # first cycles include compilation/caches
    return float(np.median(warm) / 1e3), float(np.percentile(warm, 99) / 1e3)


def bench_arm(
    arm: str, orientation_mode: str = "hold", n_obstacles: int = 16, steps: int = 3000
) -> dict[str, float]:
    """Median/p99 (us) of the tool-only and the whole-arm control step of one arm."""
    model, q_deg, offset = ARMS[arm]
    robot = load_robot(model)
    q0 = np.radians(q_deg)
    p0 = robot.tool_position(q0)
    target = p0 + np.asarray(offset)
    obstacles = _obstacles(robot, q0, p0, target, n_obstacles)
    dyn = Dynamics(alpha=6.0, beta=9.0)
    gen = Generator(p0, target, obstacles, dynamics=dyn)
    clik = Clik(robot, orientation_mode=orientation_mode)
    q, tool_ns = q0.copy(), np.empty(steps)
    for k in range(steps):
        t0 = time.perf_counter_ns()
        p_des = gen.position
        gen.step()
        q, _ = clik.step(q, p_des, (gen.position - p_des) / 0.001)
        tool_ns[k] = time.perf_counter_ns() - t0
    whole = WholeArm(robot, q0, target, obstacles, orientation_mode=orientation_mode, dynamics=dyn)
    arm_ns, arm_cpu = np.empty(steps), np.empty(steps)
    least = np.inf
    for k in range(steps):
        t0, c0 = time.perf_counter_ns(), time.thread_time_ns()
        cycle = whole.step()
        arm_cpu[k], arm_ns[k] = time.thread_time_ns() - c0, time.perf_counter_ns() - t0
        least = min(least, cycle.min_clearance)
    (tm, tp), (am, ap), (cm, cp) = _stats(tool_ns), _stats(arm_ns), _stats(arm_cpu)
    return {
        "tool_us_median": tm,
        "tool_us_p99": tp,
        "arm_us_median": am,
        "arm_us_p99": ap,
        "arm_cpu_us_median": cm,
        "arm_cpu_us_p99": cp,
        "ratio_median": am / tm,
        "min_link_clearance": float(least),
    }


def main(args: object = None) -> int:
    """Print the figures; ``args`` (the ``ppc bench`` namespace) is accepted and not used. Returns 0."""
    with open("/proc/loadavg") as fh:
        load = fh.read().split()[0]
    print(f"Full control step at 1 kHz, 16 obstacles (load average {load}):")
    print(
        "  arm        task   tool-only median/p99 us   whole-arm median/p99 us (CPU time)   ratio   min link clearance"
    )
    met = True
    for arm in ARMS:
        for mode in ("hold", "free"):
            s = bench_arm(arm, mode)
            met &= s["arm_us_median"] <= GOAL_MEDIAN_US and s["arm_us_p99"] <= GOAL_P99_US
            print(
                f"  {arm:9s}  {mode:5s}  {s['tool_us_median']:8.1f} / {s['tool_us_p99']:7.1f}        "
                f"{s['arm_us_median']:8.1f} / {s['arm_us_p99']:7.1f} ({s['arm_cpu_us_median']:.1f} / {s['arm_cpu_us_p99']:.1f})   "
                f"{s['ratio_median']:5.2f}   "
                f"{s['min_link_clearance']:.4f} m"
            )
    print(
        f"  goal: whole-arm median <= {GOAL_MEDIAN_US:g} us, p99 <= {GOAL_P99_US:g} us -> {'met' if met else 'NOT met'}"
    )
    return 0


if __name__ == "__main__":
    main()
