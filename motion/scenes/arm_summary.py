"""What a run on the arm reports, measured on the recording after the loop (both loops of
:mod:`motion.scenes.arm_run`): tracking, joint-limit violations and the least link clearance.

``min_link_clearance`` is a certified lower bound at every 1 ms sample, found by
:meth:`motion.robot.model.Robot.path_clearance` without evaluating every sample. An obstacle
containing the arm's shoulder is a keep-out region of the tool, not an object: the links are not
measured against it, and ``min_link_clearance_note`` says so. In joint space the links are measured
against the task-space obstacles of the sidecar file ``<scene>.obstacles.json``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from motion.robot.cspace import load_task_obstacles, sidecar_path
from motion.robot.model import Robot, pack_shapes
from motion.scenes.scene import Scene
from motion.scenes.summary import SimulationResult, summarize
from motion.superellipsoid import Superellipsoid

# Link clearance is evaluated at every this many cycles and, between them, only where the arm's
# motion bound cannot rule out a smaller value (Robot.path_clearance).
CLEARANCE_CHECK_EVERY = 50


@dataclass
class RobotSimulationResult(SimulationResult):
    """SimulationResult + the arm: ``positions`` are the *actual* tool positions (k, 3) (or joint
    values in joint space), ``desired_positions`` the generator's, ``joints`` (k, nq) rad."""

    desired_positions: NDArray[np.float64] | None = None
    model: str = ""


@dataclass
class Recording:
    """What a run loop fills, one row per cycle: actual tool positions (or joints in joint space),
    the generator's positions and velocities, joints (rad) and joint speeds (rad/s); how many
    cycles were done, their timings (ns), the largest tracking error (m) and why the run stopped."""

    actual: NDArray[np.float64]
    desired: NDArray[np.float64]
    velocities: NDArray[np.float64]
    joints: NDArray[np.float64]
    joint_speeds: NDArray[np.float64]
    done: int = 0
    gen_ns: list[int] = field(default_factory=list)
    step_ns: list[int] = field(default_factory=list)
    max_track: float = 0.0
    reason: str | None = None

    @classmethod
    def allocate(cls, steps: int, n_task: int, nq: int) -> Recording:
        e = np.empty
        return cls(e((steps, n_task)), e((steps, n_task)), e((steps, n_task)), e((steps, nq)), e((steps, nq)))

    def record(self, actual, desired, velocity, q, qdot) -> float:
        """Store one cycle; returns its tracking error |actual - desired| (m)."""
        k = self.done
        self.actual[k], self.desired[k], self.velocities[k], self.joints[k], self.joint_speeds[k] = (
            actual, desired, velocity, q, qdot,
        )  # fmt: skip
        self.done = k + 1
        gap = actual - desired
        track = math.sqrt(float(gap @ gap))
        self.max_track = max(self.max_track, track)
        return track

    def settled(self, scene: Scene, pending: bool, velocity: NDArray[np.float64]) -> bool:
        """At rest on the final target (checked every 100 cycles, no event ``pending``)."""
        p = self.actual[self.done - 1]
        return (
            not pending
            and self.done % 100 == 0
            and float(np.linalg.norm(p - scene.final_target)) < 0.2 * scene.tolerance
            and float(np.linalg.norm(velocity)) < 0.02 * scene.tolerance
        )


def finish(
    scene: Scene,
    robot: Robot,
    method: str,
    gen,
    q: NDArray[np.float64],
    rec: Recording,
    steps: int,
    extra: dict,
) -> RobotSimulationResult:
    """The summary of a finished run (both loops): the arm's figures measured on the recording."""
    joint_space = scene.space == "joint"
    final = scene.final_target
    done, reason, gen_ns, step_ns = rec.done, rec.reason, rec.gen_ns, rec.step_ns
    actual, desired, velocities = rec.actual[:done], rec.desired[:done], rec.velocities[:done]
    joints, joint_speeds = rec.joints[:done], rec.joint_speeds[:done]
    times = scene.dt * np.arange(1, done + 1, dtype=np.float64)
    # measured on the recorded run, not inside the loop: the same figures at a fraction of the cost
    lower, upper, vmax = robot.lower - 1e-9, robot.upper + 1e-9, robot.velocity_limit * (1 + 1e-9)
    violations = int(
        np.count_nonzero(np.any((joints < lower) | (joints > upper) | (np.abs(joint_speeds) > vmax), axis=1))
    )
    clearance, clearance_at, clearance_note = link_clearance(scene, robot, joints, times)
    summary = summarize(scene, method, times, actual, gen_ns or step_ns, gen)
    summary.update(
        {
            "robot": robot.name,
            "max_tracking_error": float(rec.max_track),
            "joint_limit_violations": violations,
            "min_link_clearance": clearance,
            "min_link_clearance_at": clearance_at,
            "control_step_us_median": float(np.median(step_ns) / 1000.0) if step_ns else None,
            "generator_final_distance": float(np.linalg.norm(gen.position - final)),
        }
    )
    if clearance_note:
        summary["min_link_clearance_note"] = clearance_note
    summary.update(extra)
    if reason is None and not summary["reached"]:
        if summary["generator_final_distance"] <= scene.tolerance and not joint_space:
            reason = (
                f"the generator reached the target but the arm stayed {summary['final_distance']:.4f} m away "
                f"({limit_text(robot, q)})"
            )
        elif done >= steps:
            reason = f"not within {scene.tolerance} m of the target after {scene.duration:g} s"
    if reason is not None:
        summary["reached"] = False
        summary["reason"] = reason
    return RobotSimulationResult(
        times, actual, velocities, summary, list(gen.events), joints, desired, robot.name
    )


def limit_text(robot: Robot, q: NDArray[np.float64]) -> str:
    near = [
        robot.joint_names[i]
        for i in range(robot.nq)
        if min(q[i] - robot.lower[i], robot.upper[i] - q[i]) < math.radians(1.0)
    ]
    return (
        f"joints at their limits: {', '.join(near)}"
        if near
        else "no joint at its limit: out of the arm's dexterous reach"
    )


def link_clearance(
    scene: Scene, robot: Robot, joints: NDArray[np.float64], times: NDArray[np.float64]
) -> tuple[float | None, dict | None, str | None]:
    """``min_link_clearance`` (m), where it occurred, and a note on what was not measured.

    Task space: an obstacle that contains the arm's fixed shoulder point (:attr:`Robot.reach_center`)
    cannot be a physical object (the arm would be inside it from the start); it is a keep-out region
    of the tool, e.g. the ball around the shoulder that the tool cannot enter within the joint
    ranges, and the links are not measured against it."""
    task_obstacles, note = link_obstacles(scene)
    windows = presence(scene, task_obstacles)
    if scene.space == "task":
        keep_out = [oid for oid, shape in task_obstacles if shape.level(robot.reach_center) < 1.0]
        if keep_out:
            keep = [k for k, (oid, _) in enumerate(task_obstacles) if oid not in keep_out]
            task_obstacles, windows = [task_obstacles[k] for k in keep], [windows[k] for k in keep]
            note = (
                f"not measured against {keep_out}: they contain the arm's shoulder, so they are keep-out "
                "regions of the tool, not objects"
            )
    if not task_obstacles or len(joints) == 0:
        return None, None, note
    start_at = np.array([w[0] for w in windows])
    end_at = np.array([w[1] for w in windows])
    present = (start_at[None, :] <= times[:, None]) & (times[:, None] < end_at[None, :])
    found = robot.path_clearance(
        joints,
        pack_shapes([shape for _, shape in task_obstacles]),
        present,
        check_every=CLEARANCE_CHECK_EVERY,
    )
    if found.sample is None:
        return None, None, note
    at = {
        "link": robot.capsules.names[int(found.link or 0)],
        "obstacle": task_obstacles[int(found.obstacle or 0)][0],
        "time": float(times[found.sample]),
    }
    return found.clearance, at, note


def link_obstacles(scene: Scene) -> tuple[list[tuple[str, Superellipsoid]], str | None]:
    """(id, task-space shape) pairs the links are checked against, and a note when unavailable."""
    if scene.space == "task":
        return [(so.obstacle.id, so.obstacle.shape) for so in scene.obstacles], None

    if scene.path is None:
        return (
            [],
            "joint-space scene given without a file: no task-space obstacles to check the links against",
        )
    side = sidecar_path(scene.path)
    if not side.is_file():
        return [], f"no task-space obstacle file {side.name} beside the scene"
    return [(o.id, o.shape) for o in load_task_obstacles(side).obstacles], None


def presence(scene: Scene, task_obstacles) -> list[tuple[float, float]]:
    """Time window of each link obstacle: the scene's own for task space; always for joint space."""
    if scene.space == "task":
        return [(so.appear_at, math.inf if so.vanish_at is None else so.vanish_at) for so in scene.obstacles]
    return [(0.0, math.inf) for _ in task_obstacles]
