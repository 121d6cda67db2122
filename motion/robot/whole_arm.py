"""Whole-arm avoidance: every link capsule kept out of every obstacle, by construction, while the
tool follows the PPC generator.

Quantity kept in its band. For a link capsule c and an obstacle k, ``g_ck(q)`` is the certified
clearance of :mod:`motion.robot.clearance` (a lower bound of the true distance, m). It plays the
role the ray clearance ``d - dl`` plays for the tool point (docs/method.md, the barrier): at activation
(start, an obstacle appears or moves, the target changes, or the pair is approached below g*) the
band is ``0 < g < rho``, ``rho = max(g(q0), g*) + eta``; the transformed error of ``eps = g - g*``,

    xi = ln( (1 + eps/g*) / (1 - eps/(rho - g*)) ),   dT/deps = 1/g + 1/(rho - g),

is taken on its repulsive side only (eps < 0: a link has no target clearance to be attracted to),
and a pair is deactivated when it leaves its band upwards (g >= rho: left behind) and re-activated
when approached below g* again. Its gradient is ``a_ck = u^T J_x(q)`` (u: the bound's witness
direction, x: the witness point on the capsule axis, J_x its Jacobian), the gradient of a certified
lower bound of the clearance (see :mod:`motion.robot.clearance`).

How the link terms combine with the tool (two options, ``ArmOptions.solver``):

- ``"nullspace"`` (tool above links): the repulsion ``z = -kh sum xi dT/deps a^T`` joins the CLIK's
  null-space preference, ``qdot = J# v + (I - J# J)(z + z_limits)``. The links only use the
  redundancy the tool task leaves.
- ``"qp"`` (links above tool, the default): the same CLIK solution is then projected onto the
  link-safe set in the tool's metric,

      min (x - qdot)^T (J^T J + mu I) (x - qdot)   s.t.   a_ck x >= -gamma (g_ck - margin)

  for every pair within the evaluation distance: a barrier on the clearance's rate (g may fall at
  most exponentially towards ``margin``), kept first; the tool task yields as little as possible
  (moving in its null space costs only mu), and joints within 0.1 rad of a limit get rows keeping
  them in range. Solved by Hildreth's dual coordinate ascent (a few rows, ~2 us).

Why "qp" is the default (``ppc compare --suite data/scenes/arm --methods ppc,ppc-arm,ppc-arm-null``,
README table): with the links below the tool ("nullspace") the tool task keeps driving a link
into its obstacle whenever the null space cannot move it away (always, with one redundant degree
of freedom), so the acceptance check refuses cycle after cycle and the arm stalls, safe but
short of the target (a few scenes of 38 reached). With the links above the tool the constraint
is met first and the tool gives way in the least costly direction, then comes back (most
scenes reached, none with a link inside). The repulsion still matters in the qp: it moves the arm
in the null space before a constraint becomes active, so fewer cycles are constrained.

Why the guarantee does not depend on gains. Whatever the solver returns, a cycle q -> q' is
*accepted* only if for every pair the certified clearance stays above zero over the whole cycle:
with ``D_c = rho_c . |q' - q|`` (:meth:`Robot.link_speed_bound`: no point of capsule c moves
farther on the straight joint-space segment), an exactly evaluated pair needs ``g(q') - D_c > 0``,
any other pair a carried bound ``lb(q) - D_c > 0``. A refused cycle is halved, up to
``max_halvings`` times, then the arm stays where it is (q was accepted, so it is safe). By
induction every commanded configuration, and the straight motion between consecutive ones, keeps
every link out of every counted obstacle. (A pair already at g <= 0 when an obstacle appears on a
link may only get out: g(q') - D_c > g(q).)

The actual tool point is certified in the same halving loop (:mod:`motion.robot.acceptance`: its
point clearance c and motion bound ``D_tool = rho_tool . |q' - q|`` need ``c(q') > 0`` and
``c(q) + c(q') - D_tool > 0``), against every 3-D obstacle (keep-outs included), without the links'
margin: the generator's barrier keeps the *desired* tool out, this the *commanded* one, however far
the arm lags the generated point (speed limits, links holding it off).

The generator runs on its own state, as with the tool alone; when the arm is held off the
generated path by the links (tool more than ``resync`` from it), the generator restarts from the
tool's measured position (``Generator.set_state``, the paper's measured-state initialisation).

Link-held local minima. A link pressed against its constraint can stall the tool short of the
target (with the orientation held, a 7-joint arm has one redundant degree of freedom, often not
enough to swing the elbow around). When the tool has made less than ``stall_progress`` towards the
target over ``stall_time`` while a link constraint is active, the generator is sent to a detour
sub-target ``detour`` (m) from the tool along the blocking pair's witness direction (moving the tool
that way lifts the link off the obstacle), then back to the target once there (or after
``stall_time`` x 4); at most ``max_detours`` per target. Both are ordinary target changes of the
generator (its barriers re-activate), so the safety argument above is untouched.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from motion.avoidance import Obstacle
from motion.errors import GeneratorError, RobotError
from motion.generator import Dynamics, Generator, GeneratorOptions
from motion.robot import arm_kernels as ak
from motion.robot.acceptance import EVALUATE, guard_evaluate, tool_speed_bound
from motion.robot.arm_obstacles import Stack, activate_pairs, pair_rows, rewrite_rows, stack_obstacles
from motion.robot.arm_options import MAX_ROWS, ArmCycle, ArmOptions
from motion.robot.chain import capsule_ends, joint_frames, tool_kinematics, world_axes
from motion.robot.clik import Clik, ClikOptions
from motion.robot.model import Robot


class WholeArm:
    """The tool's PPC generator, the CLIK and the link barriers of one arm, one 1 ms cycle at a time.

    ``q0`` (rad) the measured start joints; ``target`` (m, base frame); ``obstacles`` for the tool
    and the links alike (one whose shape contains the arm's shoulder point is a keep-out region of
    the tool only). :meth:`step` advances one cycle; :meth:`set_target`, :meth:`add_obstacle`,
    :meth:`remove_obstacle`, :meth:`update_obstacle`, :meth:`set_obstacles` are the events (each
    re-activates the barriers from the current configuration, like the generator's). Not
    thread-safe (one per control loop). RobotError if a link starts inside an obstacle."""

    def __init__(
        self,
        robot: Robot,
        q0: ArrayLike,
        target: ArrayLike,
        obstacles: Sequence[Obstacle] = (),
        *,
        dt: float = 0.001,
        orientation_mode: str = "hold",
        dynamics: Dynamics = Dynamics(),
        options: GeneratorOptions | None = None,
        clik_options: ClikOptions | None = None,
        arm_options: ArmOptions | None = None,
        generator: Generator | None = None,
    ) -> None:
        self.robot = robot
        self.dt = float(dt)
        self.arm_options = arm_options = arm_options or ArmOptions()
        self.q = robot.check_joints(q0, "q0").copy()
        clik_options = clik_options or ClikOptions()
        self.clik = Clik(robot, dt=dt, orientation_mode=orientation_mode, options=clik_options)
        n = robot.nq
        self._work = np.empty((robot.model.njoints, 4, 4))
        self._zaxes = np.zeros((robot.model.njoints, 3))
        self._seg = np.empty((len(robot.capsules), 2, 3))
        self._pose = np.empty((4, 4))
        self._jac = np.empty((6, n))
        frame = robot.model.frames[robot.tool_frame_id]
        self._tool_joint = int(frame.parentJoint)
        self._tool_local = np.array(frame.placement.homogeneous)
        # the chain as the acceptance kernel takes it
        self._chain = (robot.chain_parents, robot.chain_placements, robot.chain_axes, robot.capsules.joints,
                       robot.capsules.local)  # fmt: skip
        self._tool_rho = tool_speed_bound(robot)
        self._scratch = np.empty_like(self._work)  # joint frames of the tool's evaluation (not the cycle's)
        self._kinematics()
        start = self._pose[:3, 3].copy()
        self.generator = generator or Generator(
            start, target, obstacles, dynamics=dynamics, options=options or GeneratorOptions(), dt=dt
        )
        a, cfg = arm_options, np.zeros(ak.CFG_SIZE)
        cfg[ak.CFG_GSTAR], cfg[ak.CFG_ETA], cfg[ak.CFG_GAIN], cfg[ak.CFG_RATE] = (
            a.activation,
            a.eta,
            a.gain,
            a.rate,
        )
        cfg[ak.CFG_MARGIN], cfg[ak.CFG_EVAL], cfg[ak.CFG_MAXREP] = a.margin, a.evaluate, a.max_repulsion
        cfg[ak.CFG_TOOL_ZONE] = a.tool_zone
        self._cfg = cfg
        self._rows = np.empty((MAX_ROWS, n))
        self._b = np.empty(MAX_ROWS)
        self._z = np.zeros(n)
        self._rows_task = 6 if orientation_mode == "hold" else 3
        self._vmax = robot.velocity_limit * clik_options.speed_fraction
        self.refused = 0
        self.halved = 0
        self.resyncs = 0
        self.detours = 0
        self._target = np.array(self.generator.target, dtype=float)
        self._detour_left = arm_options.max_detours
        self._sub: NDArray[np.float64] | None = None
        self._cycle = 0
        self._watch = (0, math.inf)  # (cycle, distance to the target) at the last stall check
        self._sync_obstacles(reactivate=True)
        if self._obstacle_ids and self.min_clearance <= 0.0:
            raise RobotError(
                f"start: link {self.min_link} is inside or on obstacle {self.min_obstacle!r} "
                f"(certified clearance {self.min_clearance:.4f} m)"
            )

    # -- obstacles and events ------------------------------------------------------------------
    def _sync_obstacles(self, reactivate: bool | Sequence[str]) -> None:
        """Restack the link obstacles from the generator's and re-evaluate every pair at q;
        ``reactivate``: every pair, none (the others keep their bands), or the pairs of these
        obstacle ids only (every pair when a restack changed which obstacles the links count).

        Stacked in one vectorised pass (~130 us for 64 obstacles; per-obstacle Python cost ~0.8 ms
        on the node's 1 kHz thread); a few moved obstacles only have their rows rewritten
        (:func:`motion.robot.arm_obstacles.rewrite_rows`), and nothing is restacked while the generator holds the very same
        obstacle objects as at the last sync (a target change, a detour, a restart)."""
        robot = self.robot
        obstacles = self.generator.obstacles
        synced: list[Obstacle] | None = getattr(self, "_synced", None)
        restacked = same_pairs = False
        moved = None if synced is None or len(synced) != len(obstacles) else [
            i for i, (a, b) in enumerate(zip(synced, obstacles)) if a is not b
        ]  # fmt: skip
        if (
            moved
            and synced is not None
            and len(moved) <= 4
            and rewrite_rows(self._stack, synced, obstacles, moved, robot.reach_center)
        ):
            self._synced = obstacles
        elif moved is None or moved:
            before = getattr(self, "_obstacle_ids", None)
            self._synced, restacked = obstacles, True
            self._stack: Stack = stack_obstacles(obstacles, robot.reach_center)
            self._obstacle_ids, self._packed, self._reach, self._tool_ids, self._tool, _ = self._stack
            same_pairs = before is not None and before == self._obstacle_ids  # (many moved, same rows)
        pairs = len(robot.capsules) * len(self._obstacle_ids)
        old_active, old_rho = getattr(self, "_active", None), getattr(self, "_rho", None)
        if restacked or old_active is None or len(old_active) != pairs:
            self._lb = np.full(pairs, -np.inf)
            self._exact = np.zeros(pairs, dtype=np.int64)
            self._normal = np.zeros((pairs, 3))
            self._tpar = np.zeros(pairs)
            self._mask = np.ones(pairs, dtype=np.int64)
            self._active = np.zeros(pairs)
            self._rho = np.zeros(pairs)
            pk = self._packed
            # the pair state the kernels share, in their argument order
            self._pairs = (pk.centers, pk.rotations, pk.semi_axes, pk.exponents, self._reach, self._lb,
                           self._exact, self._normal, self._tpar, self._mask)  # fmt: skip
        else:  # rows rewritten in place (or none): the same arrays, every pair evaluated afresh
            self._lb[:], self._exact[:], self._normal[:], self._tpar[:], self._mask[:] = -np.inf, 0, 0.0, 0.0, 1  # fmt: skip
        self._evaluate()
        self._tool_clear = np.full(len(self._tool_ids), np.inf)
        r = robot
        guard_evaluate(self.q, r.chain_parents, r.chain_placements, r.chain_axes, self._tool_joint, self._tool_local,
                       *self._tool, EVALUATE, self._scratch, self._tool_clear)  # fmt: skip
        fresh = restacked and not same_pairs  # (the rows a restack gives: another set of link obstacles)
        if reactivate is True or fresh or old_active is None or len(old_active) != pairs:
            chosen = None  # every pair
        else:
            self._rho[:], self._active[:] = old_rho, old_active
            chosen = pair_rows(self._obstacle_ids, reactivate or (), len(robot.capsules))
        a = self.arm_options
        activate_pairs(self._lb, self._rho, self._active, chosen, a.activation, a.eta)

    def set_joints(self, q: ArrayLike) -> None:
        """Restart from the measured joints ``q`` (rad) on the same generator, as a new controller
        there would (the generator's state is the caller's, ``Generator.set_state``): kinematics at
        q, every pair re-activated, any detour dropped. ~50 us instead of ~0.9 ms for a new
        controller. RobotError if a link is inside or on an obstacle at q (the arm must not start)."""
        self.q = self.robot.check_joints(q, "q").copy()
        self._kinematics()
        self._target = np.array(self.generator.target, dtype=float)
        self._sub, self._detour_left = None, self.arm_options.max_detours
        self._watch = (self._cycle, math.inf)
        self._sync_obstacles(reactivate=True)
        if self._obstacle_ids and self.min_clearance <= 0.0:
            raise RobotError(
                f"start: link {self.min_link} is inside or on obstacle {self.min_obstacle!r} "
                f"(certified clearance {self.min_clearance:.4f} m)"
            )

    def _evaluate(self) -> None:
        self._argmin = ak.evaluate_pairs(
            self._seg, self.robot.capsules.radii, *self._pairs, self.arm_options.evaluate
        )

    def set_target(self, target: ArrayLike) -> None:
        """The target changes: the generator's barriers and every link pair are re-activated."""
        self.generator.set_target(target)
        self._target = np.array(self.generator.target, dtype=float)
        self._sub, self._detour_left = None, self.arm_options.max_detours
        self._sync_obstacles(reactivate=True)

    @property
    def target(self) -> NDArray[np.float64]:
        """The final target (m, base frame); a detour sub-target is the generator's meanwhile."""
        return self._target.copy()

    def _watch_stall(self, constrained: bool) -> None:
        """Detour logic of the module docstring, looked at every ``stall_time``."""
        a = self.arm_options
        every = max(1, int(round(a.stall_time / self.dt)))
        if self._cycle - self._watch[0] < every:
            return
        tool = self._pose[:3, 3]
        dist = float(np.linalg.norm(tool - self._target))
        if self._sub is not None:
            near = float(np.linalg.norm(tool - self._sub)) < 0.02
            if near or self._cycle - self._watch[0] >= 4 * every:
                self._sub = None
                self._retarget(self._target)
            else:
                return
        elif constrained and self._detour_left > 0 and self._argmin >= 0 and dist > 0.01:
            if self._watch[1] - dist < a.stall_progress and not self._held_at_target(tool):
                sub = tool + a.detour * self._normal[self._argmin]
                if self._retarget(sub):
                    self._sub = sub
                    self._detour_left -= 1
                    self.detours += 1
        self._watch = (self._cycle, dist)

    def _held_at_target(self, tool: NDArray[np.float64]) -> bool:
        """The blocking capsule is beside the tool point and the target within ``tool_zone`` of
        the same obstacle (ArmOptions.tool_zone): the tool is held at the surface it must reach,
        where a detour only takes it away."""
        zone, k = self.arm_options.tool_zone, self._argmin % len(self._obstacle_ids)
        capsule = self._argmin // len(self._obstacle_ids)
        if ak.near_tool(self._seg, self.robot.capsules.radii, capsule, tool, zone) >= 1.0:
            return False
        shape = next(o.shape for o in self.generator.obstacles if o.id == self._obstacle_ids[k])
        offset = float(np.linalg.norm(self._target - shape.center))
        return offset * (1.0 - 1.0 / float(shape.level(self._target))) < zone

    def _retarget(self, target: NDArray[np.float64]) -> bool:
        """Send the generator to ``target``; False if it refuses (the target is inside an obstacle)."""
        try:
            self.generator.set_target(target)
        except GeneratorError:
            return False
        self._sync_obstacles(reactivate=True)
        return True

    def add_obstacle(self, obstacle: Obstacle) -> None:
        """An obstacle appears (GeneratorError if the tool or the target is inside it)."""
        self.generator.add_obstacle(obstacle)
        self._sync_obstacles(reactivate=True)

    def remove_obstacle(self, obstacle_id: str) -> None:
        self.generator.remove_obstacle(obstacle_id)
        self._sync_obstacles(reactivate=False)

    def update_obstacle(self, obstacle: Obstacle) -> None:
        """An obstacle moved: its pairs re-activated from the current configuration."""
        self.generator.update_obstacle(obstacle)
        self._sync_obstacles(reactivate=[obstacle.id])

    def set_obstacles(self, obstacles: Sequence[Obstacle]) -> dict[str, list[str]]:
        """A whole obstacle set by id (live perception), see Generator.set_obstacles."""
        changed = self.generator.set_obstacles(obstacles)
        if changed["added"] or changed["removed"]:
            self._sync_obstacles(reactivate=True)
        elif changed["moved"]:  # the same ids: only the moved obstacles' pairs re-activated
            self._sync_obstacles(reactivate=changed["moved"])
        return changed

    # -- state ---------------------------------------------------------------------------------
    def _kinematics(self) -> None:
        r = self.robot
        joint_frames(r.chain_parents, r.chain_placements, r.chain_axes, self.q, self._work)
        capsule_ends(self._work, r.capsules.joints, r.capsules.local, self._seg)
        world_axes(self._work, r.chain_axes, self._zaxes)
        tool_kinematics(
            self._work, self._zaxes, r.ancestors, self._tool_joint, self._tool_local, self._pose, self._jac
        )

    @property
    def position(self) -> NDArray[np.float64]:
        """The tool's position (m, base frame) at the current joints."""
        return self._pose[:3, 3].copy()

    @property
    def min_clearance(self) -> float:
        """Least certified clearance (m) of any link to any counted obstacle (inf if none)."""
        return float(self._lb[self._argmin]) if self._argmin >= 0 else math.inf

    @property
    def min_link(self) -> str | None:
        """The capsule holding :attr:`min_clearance`."""
        return (
            self.robot.capsules.names[self._argmin // len(self._obstacle_ids)] if self._argmin >= 0 else None
        )

    @property
    def min_obstacle(self) -> str | None:
        return self._obstacle_ids[self._argmin % len(self._obstacle_ids)] if self._argmin >= 0 else None

    @property
    def tool_clearance(self) -> float:
        """Least certified clearance (m) of the actual tool point to any obstacle (inf if none)."""
        return float(np.min(self._tool_clear)) if len(self._tool_clear) else math.inf

    @property
    def tool_obstacle(self) -> str | None:
        return self._tool_ids[int(np.argmin(self._tool_clear))] if len(self._tool_clear) else None

    def link_clearances(self) -> NDArray[np.float64]:
        """Certified clearance (L, K) (m) of every capsule to every counted obstacle at the current q."""
        return self.robot.link_clearance(self.q, self._packed)

    # -- the cycle -----------------------------------------------------------------------------
    def step(self) -> ArmCycle:
        """One cycle: the generator advances the tool reference, the CLIK and the link terms give
        a joint velocity, and the acceptance check applies it (or a safe fraction of it)."""
        gen, r, dt = self.generator, self.robot, self.dt
        p_des = gen.position
        gen.step()
        v_des = (gen.position - p_des) / dt
        self._z[:] = 0.0
        m = 0
        if self._obstacle_ids:
            m = ak.link_terms(
                self._seg, r.capsules.joints, r.ancestors, self._work, self._zaxes, len(self._obstacle_ids),
                self._lb, self._exact, self._normal, self._tpar, self._mask, self._active, self._rho, self._cfg,
                r.capsules.radii, self._pose[:3, 3], self._target, self._rows, self._b, self._z,
            )  # fmt: skip
        qdot = self.clik.velocity_at(
            self._jac, self._pose[:3, 3], self._pose[:3, :3], self.q, p_des, v_des, self._z
        )
        if m and self.arm_options.solver == "qp":
            m = ak.limit_rows(self.q, self.robot.lower, self.robot.upper, self.dt, self._rows, self._b, m)
            ak.project_qp(self._jac[: self._rows_task], self.arm_options.mu, self._rows, self._b, m, qdot, 30)
            over = float(np.max(np.abs(qdot) / self._vmax))
            if over > 1.0:
                qdot /= over  # uniform: keeps a.qdot >= b for b <= 0
        # the ranges are hard: a joint the projection would carry out stops at its limit (the
        # acceptance check below judges the motion actually commanded)
        qdot = np.clip(qdot, (r.lower - self.q) / dt, (r.upper - self.q) / dt)
        scale = 1.0
        if self._obstacle_ids or self._tool_ids:
            scale = ak.accept(
                self.q, qdot, dt, self.arm_options.max_halvings, *self._chain, r.capsules.radii, r.speed_bound,
                *self._pairs, self.arm_options.evaluate, self._work, self._zaxes, self._seg,
                self._tool_joint, self._tool_local, self._tool_rho, *self._tool, self._tool_clear, EVALUATE,
            )  # fmt: skip
            if self._obstacle_ids:
                self._argmin = int(np.argmin(np.where(self._mask > 0, self._lb, np.inf)))
        else:
            self.q += qdot * dt
            self._kinematics()
        if scale < 1.0:
            self.refused += scale == 0.0
            self.halved += scale > 0.0
        tool_kinematics(
            self._work, self._zaxes, r.ancestors, self._tool_joint, self._tool_local, self._pose, self._jac
        )
        applied = qdot * scale
        tool = self._pose[:3, 3]
        gap = tool - gen.position
        if float(gap @ gap) > self.arm_options.resync**2:
            try:
                gen.set_state(tool, self._jac[:3] @ applied)
                self.resyncs += 1
            except GeneratorError:
                pass  # the tool is nearer an obstacle than the generator admits: keep its own state
        self._cycle += 1
        self._watch_stall(m > 0)
        return ArmCycle(
            self.q.copy(),
            applied,
            tool.copy(),
            self.min_clearance,
            self.min_link,
            self.min_obstacle,
            scale,
            m,
            self.tool_clearance,
        )
