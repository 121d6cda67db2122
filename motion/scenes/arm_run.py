"""Run a scene with a ``robot`` entry: the generator drives the arm through CLIK (or, in joint space,
drives the joints directly), and the summary reports what the *arm* did.

Task space (``"space": "task"``, e.g. the LWR4+): every cycle of ``dt`` the generator advances the
desired tool position, :class:`motion.robot.clik.Clik` turns it into joint velocities on the kinematic
model, and the tool's actual position is recorded. ``penetrated``/``min_level`` are computed on that
actual path. The generator runs on its own state (the paper's simulations): it is the reference;
the arm's deviation from it is reported as ``max_tracking_error``. The scene's ``robot.orientation``
picks the CLIK task: "hold" (default) keeps the start orientation, "free" controls the position only.
The commanded tool point is certified by :class:`motion.robot.acceptance.ToolGuard`: a cycle whose
straight joint motion could carry the actual tool into an obstacle is halved or refused (the arm
stays; ``tool_refused``/``tool_halved``), so the tool stays out even where the arm lags the
generator (joint speed limits). When the guard holds the tool more than ``resync`` (m) off the
generated point, the generator restarts from the tool (``tool_resyncs``; the paper's measured-state
initialisation). The links are not certified in this mode (the paper's tool-only avoidance).

The arm's figures are measured on the recorded run after the loop: ``joint_limit_violations``
(samples outside a range or over a speed limit) and ``min_link_clearance`` (a certified lower bound
at every 1 ms sample, found by :meth:`motion.robot.model.Robot.path_clearance` without evaluating every
sample). An obstacle containing the arm's shoulder is a keep-out region of the tool (e.g. the ball
the tool cannot enter within the joint ranges, see data/scenes/paper_b_robot.json), not an object:
the links are not measured against it, and ``min_link_clearance_note`` says so.

Whole arm (methods ``ppc-arm``, ``ppc-arm-null``, see :mod:`motion.scenes.methods`): a
:class:`motion.robot.whole_arm.WholeArm` runs the generator, the CLIK and the link barriers; every
recorded configuration has every link's certified clearance above zero (its acceptance check), the
generator restarts from the tool when the links hold it off the path (``arm_resyncs``), and
``arm_refused`` counts the cycles the check refused (the arm stayed). The same check certifies the
actual tool point; ``arm_min_tool_clearance`` (m) is its least certified clearance over the run. The scene's events go to the
WholeArm, which re-activates the link barriers with the generator's.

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

import numpy as np
from numpy.typing import NDArray

from motion.generator import GeneratorOptions
from motion.robot.acceptance import ToolGuard, resync_to_tool
from motion.robot.clik import Clik, ClikOptions
from motion.robot.model import Robot, RobotError, load_robot
from motion.robot.whole_arm import ArmOptions, WholeArm
from motion.scenes.arm_summary import Recording, RobotSimulationResult, finish, limit_text
from motion.scenes.events import apply_due_events, scheduled_events
from motion.scenes.methods import arm_solver, method_class
from motion.scenes.scene import RobotSpec, Scene
from motion.scenes.summary import TIMED_STEPS

# The arm is declared unable to follow when the tool is this far from the generated position (m).
LOST_TRACKING = 0.05
# Start given in the scene vs forward kinematics of start_joints_deg: allowed mismatch (m).
START_TOLERANCE = 1e-3


def _spec(scene: Scene) -> RobotSpec:
    if scene.robot is None:
        raise RobotError(f"{scene.path or scene.name}: the scene has no 'robot' entry")
    return scene.robot


def _start_joints(scene: Scene, robot: Robot) -> NDArray[np.float64]:
    q0 = np.radians(np.asarray(_spec(scene).start_joints_deg, dtype=float))
    return robot.check_joints(q0, "robot.start_joints_deg")


def _prepare(scene: Scene) -> tuple[Robot, NDArray[np.float64]]:
    """Load the model and check everything that can be checked before motion (RobotError)."""
    where = f"{scene.path or scene.name}"
    try:
        robot = load_robot(_spec(scene).model)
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
                f"{where}: start (rad) does not equal robot.start_joints_deg {_spec(scene).start_joints_deg}"
            )
        for field, t in targets:
            try:
                robot.check_joints(t, field)
            except RobotError as exc:
                raise RobotError(f"{where}: {exc}") from exc
    return robot, q0


# long: the arm run reads top to bottom (setup, event loop, summary); its parts are the helpers below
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
    solver = None if joint_space else arm_solver(method)
    if solver is not None:
        return _simulate_whole_arm(
            scene, robot, q, method, options, clik_options, ArmOptions(solver=solver), settle
        )
    gen = cls(start, scene.target, initial, dynamics=scene.dynamics, options=options, dt=scene.dt)
    clik = (
        None
        if joint_space
        else Clik(
            robot,
            dt=scene.dt,
            orientation_mode=_spec(scene).orientation,
            options=clik_options or ClikOptions(),
        )
    )

    steps = int(round(scene.duration / scene.dt))
    events = scheduled_events(scene, steps)
    rec = Recording.allocate(steps, scene.dim, robot.nq)
    p_act = start.copy()
    guard = None if clik is None else ToolGuard(robot, gen.obstacles, dt=scene.dt)
    resyncs = 0
    while rec.done < steps:
        pending = len(events)
        rec.reason = apply_due_events(gen, events, rec.done, scene.dt)
        if rec.reason is not None:
            break
        if guard is not None and len(events) != pending:
            guard.set_obstacles(gen.obstacles)
        t0 = _time.perf_counter_ns()
        p_des = gen.position
        gen.step()
        t1 = _time.perf_counter_ns()
        p_next = gen.position
        scale = 1.0
        if clik is None or guard is None:  # joint space: the generator drives the joints
            qdot = (p_next - q) / scene.dt
            q = p_next
        else:
            # the velocity that lands exactly on the generator's next position (its integrator may
            # subdivide a cycle near a barrier, so use the displacement, not gen.velocity)
            qdot = clik.velocity(q, p_des, (p_next - p_des) / scene.dt)
            q, scale = guard.admit(q, qdot)
            qdot = qdot * scale
        t2 = _time.perf_counter_ns()
        if rec.done < TIMED_STEPS:
            rec.gen_ns.append(t1 - t0)
            rec.step_ns.append(t2 - t0)
        if not math.isfinite(float(q.sum())):  # one sum, not np.all(np.isfinite): this loop runs 1e5 times
            rec.reason = f"t={(rec.done + 1) * scene.dt:.3f} s: joint values became non-finite"
            break
        p_prev, p_act = p_act, (q if clik is None else robot.tool_position(q))
        if scale < 1.0 and resync_to_tool(gen, p_act, (p_act - p_prev) / scene.dt):
            resyncs += 1
            p_next = gen.position
        track = rec.record(p_act, p_next, gen.velocity, q, qdot)
        if clik is not None and track > LOST_TRACKING:
            rec.reason = _lost_reason(robot, clik, q, p_next, track, rec.done * scene.dt)
            break
        if settle and rec.settled(scene, bool(events), gen.velocity):
            break
    extra = {}
    if guard is not None:
        extra = {"avoid": "tool", "tool_refused": guard.refused, "tool_halved": guard.halved,
                 "tool_resyncs": resyncs}  # fmt: skip
    return finish(scene, robot, method, gen, q, rec, steps, extra)


def _simulate_whole_arm(
    scene: Scene,
    robot: Robot,
    q,
    method: str,
    options: GeneratorOptions,
    clik_options: ClikOptions | None,
    arm_options: ArmOptions,
    settle: bool,
) -> RobotSimulationResult:
    """The run loop with the whole arm avoiding (see the module docstring)."""
    initial = [so.obstacle for so in scene.obstacles if so.appear_at == 0.0]
    try:
        arm = WholeArm(
            robot,
            q,
            scene.target,
            initial,
            dt=scene.dt,
            orientation_mode=_spec(scene).orientation,
            dynamics=scene.dynamics,
            options=options,
            clik_options=clik_options or ClikOptions(),
            arm_options=arm_options,
        )
    except RobotError as exc:
        raise RobotError(f"{scene.path or scene.name}: {exc}") from exc
    gen = arm.generator
    steps = int(round(scene.duration / scene.dt))
    events = scheduled_events(scene, steps)
    rec = Recording.allocate(steps, 3, robot.nq)
    least: tuple[float, str | None, str | None, float] = (math.inf, None, None, 0.0)
    least_tool = math.inf
    while rec.done < steps:
        rec.reason = apply_due_events(arm, events, rec.done, scene.dt)
        if rec.reason is not None:
            break
        t0 = _time.perf_counter_ns()
        cycle = arm.step()
        if rec.done < TIMED_STEPS:
            rec.step_ns.append(_time.perf_counter_ns() - t0)
        rec.record(cycle.position, gen.position, gen.velocity, cycle.q, cycle.qdot)
        least_tool = min(least_tool, cycle.tool_clearance)
        if cycle.min_clearance < least[0]:
            least = (cycle.min_clearance, cycle.link, cycle.obstacle, rec.done * scene.dt)
        if settle and rec.settled(scene, bool(events), gen.velocity):
            break
    extra = {
        "avoid": "arm",
        "arm_solver": arm_options.solver,
        "arm_refused": arm.refused,
        "arm_halved": arm.halved,
        "arm_resyncs": arm.resyncs,
        "arm_detours": arm.detours,
        "arm_min_clearance": None if math.isinf(least[0]) else least[0],
        "arm_min_tool_clearance": None if math.isinf(least_tool) else least_tool,
        "arm_min_clearance_at": None
        if least[1] is None
        else {"link": least[1], "obstacle": least[2], "time": least[3]},
    }
    return finish(scene, robot, method, gen, arm.q, rec, steps, extra)


def _lost_reason(
    robot: Robot, clik: Clik, q: NDArray[np.float64], p_des: NDArray[np.float64], track: float, t: float
) -> str:
    info = clik.info
    cause = limit_text(robot, q)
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
