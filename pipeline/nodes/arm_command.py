"""The motion node's joint command: the arm's joints as commanded (rad) and as measured, and what
turns the generator's certified motion into joint velocities, for the tool alone or the whole arm.

Tool (``avoid="tool"``). The arm follows the generator exactly as ``ppc simulate`` drives one
(``motion.scenes.arm_run``): CLIK gets the generator's position *before* the cycle and its
displacement over the cycle as the velocity, so the commanded tool follows the integrator's
accepted (segment-certified) states and never a velocity the integrator did not take. (The node
used to feed the generator's velocity state at the end of the cycle; near a barrier that state can
be large while the accepted step is tiny, and CLIK then drove the arm at its joint-speed limits
through the obstacle the generator's point stayed out of.) The joint motion that results is then
certified for the arm's actual tool point by :class:`motion.robot.acceptance.ToolGuard` (halved or
refused when the straight joint segment could bring the tool into an obstacle: the arm lags the
generator near a joint limit, and CLIK is only a first-order tracker); when the guard holds the
tool more than ``RESYNC`` off the generated point, the generator restarts from the tool, as in
``ppc simulate``. The links are not avoided.

Whole arm (``avoid="arm"``, the default). A :class:`motion.robot.whole_arm.WholeArm` on the node's
own generator (same barriers, same events) runs the generator, the CLIK and the link barriers; its
acceptance check admits a cycle only when every moving link's certified clearance to every link
obstacle stays above zero over the whole cycle, so every command, and the straight joint motion
between consecutive commands, keeps every link out (see its module docstring). It is built once
and restarted at the measured joints whenever the motion (re)starts (:meth:`ArmCommand.resync`,
``WholeArm.set_joints``: ~50 us instead of ~0.9 ms on the loop thread): a link already inside an
obstacle then refuses the start. While the node's intake holds the lock (an
obstacle set being applied), the command is held where it is (:meth:`ArmCommand.defer`): the last
accepted configuration is safe, an extrapolated one is not certified (in both modes; the tool
guard is the intake's to change meanwhile: :meth:`ArmCommand.set_obstacles` runs under the node's
lock). After a missed deadline at
most ``CATCH_UP`` cycles are stepped (the motion then lags real time a little: slower, as safe).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from motion.avoidance import Obstacle, ObstacleArrays
from motion.generator import Generator, GeneratorError
from motion.robot import ArmOptions, Robot, RobotError, WholeArm
from motion.robot.acceptance import ToolGuard, resync_to_tool
from motion.robot.clik import Clik
from motion.superellipsoid import Superellipsoid

CATCH_UP = 4  # whole-arm cycles stepped at most in one control cycle after a missed deadline


class ArmCommand:
    """Commanded joints ``q`` (rad), their velocity ``qdot`` (rad/s) and the ``measured`` joints
    (None until a joint state arrives; the command itself on the kinematic model). ``links``: the
    robot whose capsules avoid (whole arm; see :func:`pipeline.nodes.arm_links.moving_links`)."""

    def __init__(
        self,
        robot: Robot,
        q0: NDArray[np.float64],
        dt: float,
        *,
        measured: bool,
        avoid: str = "tool",
        links: Robot | None = None,
        arm_options: ArmOptions | None = None,
    ) -> None:
        self.robot = robot
        self.dt = dt
        self.q = q0.copy()
        self.qdot = np.zeros(robot.nq)
        self.measured: NDArray[np.float64] | None = self.q.copy() if measured else None
        self.clik = Clik(robot, dt=dt)
        self.avoid = avoid
        self.links = links if links is not None else robot
        self.arm_options = arm_options or ArmOptions()
        self.whole: WholeArm | None = None  # the whole-arm controller of the current motion
        self._controller: WholeArm | None = None  # the same, kept between motions (on the node's generator)
        self.least_cycle = np.inf  # m, least certified link clearance of any whole-arm cycle so far
        self.guard = ToolGuard(robot, dt=dt)  # the tool point's certificate (tool mode)
        self.resyncs = 0  # tool mode: generator restarts from a tool the guard held back

    def warm(self) -> None:
        """Compile/load the whole-arm kernels now (~0.1 s), not in the first real-time cycles: a
        scratch controller, its own generator, one obstacle beside the forearm, a few cycles."""
        if self.avoid != "arm":
            return
        seg = self.links.link_segments(self.q)
        side = seg[-1, 0] + np.array([0.0, 0.0, 0.13])  # above the wrist: a pair near enough to constrain
        near = Obstacle("warm", Superellipsoid(side, np.full(3, 0.02), 1.0))
        p = self.robot.tool_position(self.q)
        try:
            scratch = WholeArm(self.links, self.q, p, [near], dt=self.dt, arm_options=self.arm_options)
        except (RobotError, GeneratorError):  # (a start that touches it: warmed on the first motion)
            return
        scratch.set_target(p + np.array([0.0, 0.0, 0.02]))
        for _ in range(5):
            scratch.step()

    def events(self, gen: Generator) -> Generator | WholeArm:
        """Where obstacle and target events go: the whole-arm controller when there is one (its
        link barriers re-activate with the generator's), else the generator."""
        return self.whole if self.whole is not None else gen

    def resync(self, gen: Generator) -> str | None:
        """Start from the arm as it is: the command at the measured joints, the generator at the
        measured tool, at rest, and the measured tool orientation held; with the whole arm, a new
        controller there. Returns a problem text when the generator refuses that position (inside
        a reported obstacle) or a link is inside one."""
        if self.measured is not None:
            self.q = self.measured.copy()
        self.qdot = np.zeros(self.robot.nq)
        rotation, position = self.robot.tool_pose(self.q)
        self.clik.orientation = rotation
        try:
            gen.set_state(position)
        except GeneratorError as exc:
            return f"measured tool position refused: {exc}"
        if self.avoid != "arm":
            return None
        self.whole = None  # events go to the generator until the controller is up again
        try:  # built once (~0.2 ms for 64 obstacles), then restarted at q (~50 us: set_joints)
            if self._controller is None or self._controller.generator is not gen:
                self._controller = WholeArm(
                    self.links, self.q, gen.target, dt=self.dt, generator=gen, arm_options=self.arm_options
                )
            else:
                self._controller.set_joints(self.q)
        except (RobotError, GeneratorError) as exc:
            return f"the arm cannot start: {exc}"
        self._controller.clik.orientation = rotation
        self.whole = self._controller
        return None

    def follow(self, gen: Generator, steps: int) -> tuple[NDArray[np.float64], float]:
        """Advance the generator ``steps`` cycles and the command with it; returns the commanded
        tool velocity (m/s, base frame) and the kinematic tool's distance to the generator (m)."""
        if self.whole is not None:
            return self._follow_whole(gen, steps)
        span = self.dt * steps
        p_prev = gen.position
        if steps == 1:
            gen.step()
        else:
            gen.run(steps, record=False)
        p_next = gen.position
        v = (p_next - p_prev) / span
        qdot = self.clik.velocity(self.q, p_prev, v)
        self.guard.sync(gen.obstacles)
        q_before = self.q
        self.q, scale = self.guard.admit(q_before, qdot, span)
        self.qdot = qdot * scale
        tool = self.robot.tool_position(self.q)
        moved = tool - self.robot.tool_position(q_before) if scale < 1.0 else None
        if moved is not None and resync_to_tool(gen, tool, moved / span):
            self.resyncs += 1
            p_next = gen.position
        return v, float(np.linalg.norm(tool - p_next))

    def _follow_whole(self, gen: Generator, steps: int) -> tuple[NDArray[np.float64], float]:
        whole = self.whole
        assert whole is not None
        before = whole.position
        n = min(steps, CATCH_UP)
        for _ in range(n):
            cycle = whole.step()
            self.least_cycle = min(self.least_cycle, cycle.min_clearance)
        self.q, self.qdot = cycle.q, cycle.qdot
        v = (cycle.position - before) / (self.dt * n)
        return v, float(np.linalg.norm(cycle.position - gen.position))

    def defer(self) -> None:
        """A cycle without the generator (the intake holds the lock): the command holds still (the
        generator catches up next cycle, its certified states followed from where the arm is)."""
        self.qdot = np.zeros(self.robot.nq)

    def set_obstacles(self, obstacles: list[Obstacle], stacked: ObstacleArrays | None) -> None:
        """The generator's obstacles changed (the intake, under the node's lock): the tool guard
        takes them from their stacked arrays (``stacked``: ``obstacles`` in 3-D, None if empty),
        off the loop's thread."""
        self.guard.set_obstacles(obstacles, stacked)

    def still(self, follow_measured: bool) -> None:
        """No motion: zero velocity; with ``follow_measured``, the command is the measured joints."""
        self.qdot = np.zeros(self.robot.nq)
        if follow_measured and self.measured is not None:
            self.q = self.measured.copy()
