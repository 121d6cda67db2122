"""The motion node's joint command: the arm's joints as commanded (rad) and as measured, and the
CLIK that turns the generator's certified motion into joint velocities.

The arm follows the generator exactly as ``ppc simulate`` drives one (``motion.scenes.arm_run``):
CLIK gets the generator's position *before* the cycle and its displacement over the cycle as the
velocity, so the commanded tool follows the integrator's accepted (segment-certified) states and
never a velocity the integrator did not take. (The node used to feed the generator's velocity
state at the end of the cycle; near a barrier that state can be large while the accepted step is
tiny, and CLIK then drove the arm at its joint-speed limits through the obstacle the generator's
point stayed out of.)
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from motion.generator import Generator, GeneratorError
from motion.robot.clik import Clik
from motion.robot.model import Robot


class ArmCommand:
    """Commanded joints ``q`` (rad), their velocity ``qdot`` (rad/s) and the ``measured`` joints
    (None until a joint state arrives; the command itself on the kinematic model)."""

    def __init__(self, robot: Robot, q0: NDArray[np.float64], dt: float, *, measured: bool) -> None:
        self.robot = robot
        self.dt = dt
        self.q = q0.copy()
        self.qdot = np.zeros(robot.nq)
        self.measured: NDArray[np.float64] | None = self.q.copy() if measured else None
        self.clik = Clik(robot, dt=dt)

    def resync(self, gen: Generator) -> str | None:
        """Start from the arm as it is: the command at the measured joints, the generator at the
        measured tool, at rest, and the measured tool orientation held. Returns a problem text
        when the generator refuses that position (inside a reported obstacle)."""
        if self.measured is not None:
            self.q = self.measured.copy()
        self.qdot = np.zeros(self.robot.nq)
        rotation, position = self.robot.tool_pose(self.q)
        self.clik.orientation = rotation
        try:
            gen.set_state(position)
        except GeneratorError as exc:
            return f"measured tool position refused: {exc}"
        return None

    def follow(self, gen: Generator, steps: int) -> tuple[NDArray[np.float64], float]:
        """Advance the generator ``steps`` cycles and the command with it; returns the commanded
        tool velocity (m/s, base frame) and the kinematic tool's distance to the generator (m)."""
        span = self.dt * steps
        p_prev = gen.position
        if steps == 1:
            gen.step()
        else:
            gen.run(steps, record=False)
        p_next = gen.position
        v = (p_next - p_prev) / span
        self.qdot = self.clik.velocity(self.q, p_prev, v)
        self.q = self.q + self.qdot * span
        return v, float(np.linalg.norm(self.robot.tool_position(self.q) - p_next))

    def still(self, follow_measured: bool) -> None:
        """No motion: zero velocity; with ``follow_measured``, the command is the measured joints."""
        self.qdot = np.zeros(self.robot.nq)
        if follow_measured and self.measured is not None:
            self.q = self.measured.copy()
