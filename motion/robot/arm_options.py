"""Settings and per-cycle report of the whole-arm controller (:mod:`motion.robot.whole_arm`)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from motion.errors import RobotError
from motion.validation import integer, number

SOLVERS = ("qp", "nullspace")
MAX_ROWS = 48  # link constraint rows per cycle (the nearest pairs fill them first in practice)


@dataclass(frozen=True)
class ArmOptions:
    """Whole-arm avoidance settings (m, s). ``activation`` is g*: pairs nearer than this are
    active (repulsion) ; ``eta`` the band overshoot; ``gain`` kh of the link repulsion (m^2/s per
    rad); ``rate`` gamma (1/s) and ``margin`` (m) of the qp constraint; ``evaluate`` the clearance
    below which a pair is evaluated exactly and constrained; ``max_repulsion`` (rad/s) caps the
    repulsion; ``mu`` the qp metric's null-space weight (small: the links move the arm in the task's null space
    first; too small and a redundant arm spins through wide self-motions into its joint limits); ``max_halvings`` of a refused cycle;
    ``resync`` (m) tool-to-generator distance above which the generator restarts from the tool.

    ``tool_zone`` (m): on the final approach (the tool within 5 tool zones of its target), a
    capsule whose surface is within ``tool_zone`` of the tool point has no qp margin and no
    repulsion, and its full ones from twice that on (linear between;
    :func:`motion.robot.arm_kernels.near_tool`); a stall such a capsule holds with the target
    within ``tool_zone`` of the same obstacle brings no detour. The LWR4+ flange housing ends
    10 mm behind the tool point: with the full margin it held the tool about 1 cm off targets
    near a surface. Only the qp's shaping changes: every cycle is still accepted only with every
    capsule's certified clearance > 0, and the tool point is certified on its own
    (:mod:`motion.robot.acceptance`). 0 keeps the full margin and repulsion everywhere."""

    solver: str = "qp"
    activation: float = 0.08
    eta: float = 0.05
    gain: float = 0.01
    rate: float = 10.0
    margin: float = 0.01
    evaluate: float = 0.12
    max_repulsion: float = 1.0
    mu: float = 0.05
    max_halvings: int = 6
    resync: float = 0.01
    stall_time: float = 0.5
    stall_progress: float = 0.005
    detour: float = 0.15
    max_detours: int = 8
    tool_zone: float = 0.02

    def __post_init__(self) -> None:
        if self.solver not in SOLVERS:
            raise RobotError(f"arm.solver: expected one of {SOLVERS}, got {self.solver!r}")
        for name in (
            "activation",
            "eta",
            "gain",
            "rate",
            "evaluate",
            "max_repulsion",
            "resync",
            "stall_time",
            "stall_progress",
            "detour",
        ):
            number(f"arm.{name}", getattr(self, name), RobotError, positive=True)
        number("arm.mu", self.mu, RobotError, positive=True)
        number("arm.margin", self.margin, RobotError, minimum=0.0, maximum=self.activation - 1e-9)
        number("arm.tool_zone", self.tool_zone, RobotError, minimum=0.0)
        if self.evaluate < self.activation:
            raise RobotError(
                f"arm.evaluate: must be >= activation ({self.activation}), got {self.evaluate!r}"
            )
        integer("arm.max_detours", self.max_detours, RobotError, minimum=0)
        if integer("arm.max_halvings", self.max_halvings, RobotError, minimum=0) > 30:
            raise RobotError(f"arm.max_halvings: expected an integer <= 30, got {self.max_halvings!r}")


@dataclass(frozen=True)
class ArmCycle:
    """What one cycle did: joints ``q`` (rad) and ``qdot`` (rad/s) applied, tool ``position`` (m,
    base frame), the least certified link clearance ``min_clearance`` (m; inf with no obstacle) and
    the ``link``/``obstacle`` holding it, the fraction ``scale`` of the solver's motion accepted
    (1: all, 0: refused, the arm stayed), ``constraints`` (link rows in the qp) and
    ``tool_clearance`` (m): the least certified clearance of the actual tool point (inf: none)."""

    q: NDArray[np.float64]
    qdot: NDArray[np.float64]
    position: NDArray[np.float64]
    min_clearance: float
    link: str | None
    obstacle: str | None
    scale: float
    constraints: int
    tool_clearance: float = math.inf
