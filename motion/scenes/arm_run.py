"""Run a scene with a ``robot`` entry: the generator drives the arm through CLIK (or, in joint space,
drives the joints directly), and the summary reports what the *arm* did.

Task space (``"space": "task"``, e.g. the LWR4+): every cycle of ``dt`` the generator advances the
desired tool position, :class:`motion.robot.clik.Clik` turns it into joint velocities on the kinematic
model, and the tool's actual position is recorded. ``penetrated``/``min_level`` are computed on that
actual path. The generator runs on its own state (the paper's simulations): it is the reference;
the arm's deviation from it is reported as ``max_tracking_error``. The scene's ``robot.orientation``
picks the CLIK task: "hold" (default) keeps the start orientation, "free" controls the position only.

The arm's figures are measured on the recorded run after the loop: ``joint_limit_violations``
(samples outside a range or over a speed limit) and ``min_link_clearance`` (a certified lower bound
at every 1 ms sample, found by :meth:`motion.robot.model.Robot.path_clearance` without evaluating every
sample). An obstacle containing the arm's shoulder is a keep-out region of the tool (e.g. the ball
the tool cannot enter within the joint ranges, see data/scenes/paper_b_robot.json), not an object:
the links are not measured against it, and ``min_link_clearance_note`` says so.

Joint space (``"space": "joint"``, e.g. planar2): the generator runs on q directly (obstacles are
C-space regions, see :mod:`motion.robot.cspace`); ``min_link_clearance`` is measured against the scene's
task-space obstacles, read from the sidecar file ``<scene>.obstacles.json`` beside the scene.

Errors found before motion (model, start joints, start mismatch, target out of reach) raise
RobotError; trouble during the run (the arm cannot follow, a refused event) ends the run with
``reached: false`` and ``reason`` in the summary.
"""

from __future__ import annotations

import math
import time as _time
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from motion.generator import GeneratorOptions
from motion.robot.clik import Clik, ClikOptions
from motion.robot.model import Robot, RobotError, load_robot, pack_shapes
from motion.scenes.events import apply_due_events, scheduled_events
from motion.scenes.methods import method_class
from motion.scenes.scene import Scene
from motion.scenes.summary import TIMED_STEPS, SimulationResult, summarize

# The arm is declared unable to follow when the tool is this far from the generated position (m).
LOST_TRACKING = 0.05
# Start given in the scene vs forward kinematics of start_joints_deg: allowed mismatch (m).
START_TOLERANCE = 1e-3
# Link clearance is evaluated at every this many cycles and, between them, only where the arm's
# motion bound cannot rule out a smaller value (Robot.path_clearance).
CLEARANCE_CHECK_EVERY = 50


@dataclass
class RobotSimulationResult(SimulationResult):
    """SimulationResult + the arm: ``positions`` are the *actual* tool positions (k, 3) (or joint
    values in joint space), ``desired_positions`` the generator's, ``joints`` (k, nq) rad."""

    desired_positions: NDArray[np.float64] | None = None
    model: str = ""


def _start_joints(scene: Scene, robot: Robot) -> NDArray[np.float64]:
    q0 = np.radians(np.asarray(scene.robot.start_joints_deg, dtype=float))
    return robot.check_joints(q0, "robot.start_joints_deg")


def _prepare(scene: Scene) -> tuple[Robot, NDArray[np.float64]]:
    """Load the model and check everything that can be checked before motion (RobotError)."""
    where = f"{scene.path or scene.name}"
    try:
        robot = load_robot(scene.robot.model)
    except RobotError as exc:
        raise RobotError(f"{where}: robot.model: {exc}") from exc
    try:
        q0 = _start_joints(scene, robot)
    except RobotError as exc:
        raise RobotError(f"{where}: {exc}") from exc
    targets = [("target", scene.target)] + [
        (f"target_changes[{i}].target", t) for i, (_, t) in enumerate(scene.target_changes)
    ]
    if scene.space == "task":
        p0 = robot.tool_position(q0)
        gap = float(np.linalg.norm(p0 - scene.start))
        if gap > START_TOLERANCE:
            raise RobotError(
                f"{where}: start {np.round(scene.start, 4).tolist()} differs by {gap:.4f} m from the forward kinematics "
                f"of robot.start_joints_deg {np.round(p0, 4).tolist()}; set start to the latter"
            )
        for field, t in targets:
            try:
                robot.check_reachable(t, field)
            except RobotError as exc:
                raise RobotError(f"{where}: {exc}") from exc
    else:
        if scene.dim != robot.nq:
            raise RobotError(
                f"{where}: joint-space scene has dimension {scene.dim} but {robot.name} has {robot.nq} joints"
            )
        if np.max(np.abs(q0 - scene.start)) > 1e-6:
            raise RobotError(
                f"{where}: start (rad) does not equal robot.start_joints_deg {scene.robot.start_joints_deg}"
            )
        for field, t in targets:
            try:
                robot.check_joints(t, field)
            except RobotError as exc:
                raise RobotError(f"{where}: {exc}") from exc
    return robot, q0


def simulate_robot(
    scene: Scene,
    method: str = "ppc",
    options: GeneratorOptions | None = None,
    *,
    clik_options: ClikOptions | None = None,
    settle: bool = True,
) -> RobotSimulationResult:
    """Run ``scene`` (``scene.robot`` set) on its arm; see the module docstring.

    Raises RobotError before any motion for a bad model, start or target."""
    if scene.robot is None:
        raise RobotError(f"{scene.path or scene.name}: the scene has no 'robot' entry")
    robot, q = _prepare(scene)
    options = options or GeneratorOptions(reach_tolerance=scene.tolerance)
    cls = method_class(method)
    joint_space = scene.space == "joint"
    start = q.copy() if joint_space else robot.tool_position(q)
    initial = [so.obstacle for so in scene.obstacles if so.appear_at == 0.0]
    gen = cls(start, scene.target, initial, dynamics=scene.dynamics, options=options, dt=scene.dt)
    clik = (
        None
        if joint_space
        else Clik(
            robot,
            dt=scene.dt,
            orientation_mode=scene.robot.orientation,
            options=clik_options or ClikOptions(),
        )
    )

    steps = int(round(scene.duration / scene.dt))
    events = scheduled_events(scene, steps)
    n_task = scene.dim
    actual = np.empty((steps, n_task))
    desired = np.empty((steps, n_task))
    velocities = np.empty((steps, n_task))
    joints = np.empty((steps, robot.nq))
    joint_speeds = np.empty((steps, robot.nq))
    gen_ns: list[int] = []
    step_ns: list[int] = []
    max_track = 0.0
    reason: str | None = None
    final = scene.final_target
    p_act = start.copy()
    done = 0
    while done < steps:
        reason = apply_due_events(gen, events, done, scene.dt)
        if reason is not None:
            break
        t0 = _time.perf_counter_ns()
        p_des = gen.position
        gen.step()
        t1 = _time.perf_counter_ns()
        p_next = gen.position
        if joint_space:
            qdot = (p_next - q) / scene.dt
            q = p_next
            p_act = q
        else:
            # the velocity that lands exactly on the generator's next position (its integrator may
            # subdivide a cycle near a barrier, so use the displacement, not gen.velocity)
            v_des = (p_next - p_des) / scene.dt
            q, qdot = clik.step(q, p_des, v_des)
        t2 = _time.perf_counter_ns()
        if done < TIMED_STEPS:
            gen_ns.append(t1 - t0)
            step_ns.append(t2 - t0)
        if not math.isfinite(float(q.sum())):  # one sum, not np.all(np.isfinite): this loop runs 1e5 times
            reason = f"t={(done + 1) * scene.dt:.3f} s: joint values became non-finite"
            break
        if not joint_space:
            p_act = robot.tool_position(q)
        actual[done], desired[done], velocities[done], joints[done], joint_speeds[done] = (
            p_act,
            p_next,
            gen.velocity,
            q,
            qdot,
        )
        done += 1
        if not joint_space:
            gap = p_act - p_next
            track = math.sqrt(float(gap @ gap))
            max_track = max(max_track, track)
            if track > LOST_TRACKING:
                reason = _lost_reason(robot, clik, q, p_next, track, done * scene.dt)
                break
        if (
            settle
            and not events
            and done % 100 == 0
            and np.linalg.norm(p_act - final) < 0.2 * scene.tolerance
            and np.linalg.norm(gen.velocity) < 0.02 * scene.tolerance
        ):
            break
    actual, desired, velocities = actual[:done], desired[:done], velocities[:done]
    joints, joint_speeds = joints[:done], joint_speeds[:done]
    times = scene.dt * np.arange(1, done + 1)
    # measured on the recorded run, not inside the loop: the same figures at a fraction of the cost
    lower, upper, vmax = robot.lower - 1e-9, robot.upper + 1e-9, robot.velocity_limit * (1 + 1e-9)
    violations = int(
        np.count_nonzero(np.any((joints < lower) | (joints > upper) | (np.abs(joint_speeds) > vmax), axis=1))
    )
    clearance, clearance_at, clearance_note = _link_clearance(scene, robot, joints, times)
    summary = summarize(scene, method, times, actual, gen_ns, gen)
    summary.update(
        {
            "robot": robot.name,
            "max_tracking_error": float(max_track),
            "joint_limit_violations": violations,
            "min_link_clearance": clearance,
            "min_link_clearance_at": clearance_at,
            "control_step_us_median": float(np.median(step_ns) / 1000.0) if step_ns else None,
            "generator_final_distance": float(np.linalg.norm(gen.position - final)),
        }
    )
    if clearance_note:
        summary["min_link_clearance_note"] = clearance_note
    if reason is None and not summary["reached"]:
        if summary["generator_final_distance"] <= scene.tolerance and not joint_space:
            reason = (
                f"the generator reached the target but the arm stayed {summary['final_distance']:.4f} m away "
                f"({_limit_text(robot, q)})"
            )
        elif done >= steps:
            reason = f"not within {scene.tolerance} m of the target after {scene.duration:g} s"
    if reason is not None:
        summary["reached"] = False
        summary["reason"] = reason
    return RobotSimulationResult(
        times, actual, velocities, summary, list(gen.events), joints, desired, robot.name
    )


def _limit_text(robot: Robot, q: NDArray[np.float64]) -> str:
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


def _lost_reason(
    robot: Robot, clik: Clik, q: NDArray[np.float64], p_des: NDArray[np.float64], track: float, t: float
) -> str:
    info = clik.info
    cause = _limit_text(robot, q)
    if info.speed_scale < 0.999:
        cause += f"; joint speeds scaled by {info.speed_scale:.2f}"
    if info.damping > 0:
        cause += f"; near a singularity (sigma_min {info.sigma_min:.3f})"
    hint = ""
    gap, inner = float(np.linalg.norm(p_des - robot.reach_center)), robot.inner_reach()
    if gap < inner:
        hint = (
            f": the generated path passes {gap:.3f} m from the shoulder, inside the {inner:.3f} m ball the tool cannot "
            "enter within the joint ranges (a keep-out obstacle there makes the generator go around it)"
        )
    elif clik.orientation_mode == "hold":
        hint = " with the start orientation held (robot.orientation 'free' leaves it to the arm)"
    return f"t={t:.3f} s: the arm cannot follow the generated motion (tool {track:.3f} m from it; {cause}); target unreachable{hint}"


def _link_clearance(
    scene: Scene, robot: Robot, joints: NDArray[np.float64], times: NDArray[np.float64]
) -> tuple[float | None, dict | None, str | None]:
    """``min_link_clearance`` (m), where it occurred, and a note on what was not measured.

    Task space: an obstacle that contains the arm's fixed shoulder point (:attr:`Robot.reach_center`)
    cannot be a physical object (the arm would be inside it from the start); it is a keep-out region
    of the tool, e.g. the ball around the shoulder that the tool cannot enter within the joint
    ranges, and the links are not measured against it."""
    task_obstacles, note = _link_obstacles(scene)
    windows = _presence(scene, task_obstacles)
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
        "link": robot.capsules.names[found.link],
        "obstacle": task_obstacles[found.obstacle][0],
        "time": float(times[found.sample]),
    }
    return found.clearance, at, note


def _link_obstacles(scene: Scene) -> tuple[list[tuple[str, object]], str | None]:
    """(id, task-space shape) pairs the links are checked against, and a note when unavailable."""
    if scene.space == "task":
        return [(so.obstacle.id, so.obstacle.shape) for so in scene.obstacles], None
    from motion.robot.cspace import load_task_obstacles, sidecar_path

    if scene.path is None:
        return (
            [],
            "joint-space scene given without a file: no task-space obstacles to check the links against",
        )
    side = sidecar_path(scene.path)
    if not side.is_file():
        return [], f"no task-space obstacle file {side.name} beside the scene"
    return [(o.id, o.shape) for o in load_task_obstacles(side).obstacles], None


def _presence(scene: Scene, task_obstacles) -> list[tuple[float, float]]:
    """Time window of each link obstacle: the scene's own for task space; always for joint space."""
    if scene.space == "task":
        return [(so.appear_at, math.inf if so.vanish_at is None else so.vanish_at) for so in scene.obstacles]
    return [(0.0, math.inf) for _ in task_obstacles]
