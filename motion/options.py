"""The generator's settings: the nominal dynamics and the behaviour switches, each checked with a
message naming the field (:class:`motion.errors.GeneratorError`)."""

from __future__ import annotations

import math
from dataclasses import dataclass

from motion.errors import GeneratorError
from motion.validation import fail, integer, number

__all__ = ["DEACTIVATION_MODES", "Dynamics", "GeneratorOptions"]

# the kernel's code of each deactivation mode (motion.kernels, CFG_MODE)
DEACTIVATION_MODES = {"off": 0, "rule": 1, "fade": 2}


@dataclass(frozen=True)
class Dynamics:
    """Damping ``alpha`` (1/s) and stiffness ``beta`` (1/s^2) of the nominal system."""

    alpha: float = 8.5
    beta: float = 1.0


@dataclass(frozen=True)
class GeneratorOptions:
    """Behaviour switches; defaults are the product's.

    deactivation: "rule" (the paper's), "fade" (the term decays with ``fade_time`` while the rule
    holds) or "off". reactivate_gap: an inactive obstacle approached closer than this (ray
    clearance, space units) is re-activated. max_halvings: how finely a cycle may be subdivided
    before the step is refused (velocity zeroed, position kept).

    max_speed (space units/s, default 1.5 m/s) and max_acceleration (units/s^2, default 10 m/s^2)
    bound the generated motion so that an arm can track it (the LWR4+ tool reaches about 2 m/s at
    its joint speed limits); the closing speed towards an obstacle is also kept under
    sqrt(max_acceleration * gap), the speed from which braking at half the bound stops at the
    surface (:mod:`motion.kernels`). ``math.inf`` lifts a bound (the paper's unbounded system).

    escape: detect and escape local minima (:mod:`motion.escape` has the strategy, its safety and
    its bounds), at most ``max_escapes`` times per final target. A stall is a speed below
    ``stall_ratio`` times the nominal approach speed (beta/alpha)|p - pT| for ``stall_time`` s.
    gains_watch: how long after the paper's gains step (in time constants alpha/beta) its
    progress is judged. escape_lookahead: how far the pursued sub-target runs ahead on the
    roadmap path, as a fraction of the distance from the stall to the target. follow_gain_scale
    (> 0): obstacle gains while pursuing, as a fraction of their own. follow_progress: progress
    along the path, as a fraction of the nominal system's, under which the gains are lowered;
    follow_timeout: seconds of such held progress before re-planning. seed: the roadmap's.
    """

    deactivation: str = "rule"
    fade_time: float = 0.5
    reactivate_gap: float = 0.02
    max_speed: float = 1.5
    max_acceleration: float = 10.0
    escape: bool = True
    max_escapes: int = 12
    stall_time: float = 1.0
    stall_ratio: float = 0.05
    gains_watch: float = 0.5
    escape_lookahead: float = 0.3
    follow_gain_scale: float = 0.25
    follow_timeout: float = 4.0
    follow_progress: float = 0.25
    reach_tolerance: float = 0.005
    max_halvings: int = 16
    seed: int = 0

    def __post_init__(self) -> None:
        if self.deactivation not in ("rule", "fade", "off"):
            fail(
                GeneratorError, "deactivation", f"expected 'rule', 'fade' or 'off', got {self.deactivation!r}"
            )
        for name in (
            "fade_time",
            "stall_time",
            "stall_ratio",
            "gains_watch",
            "escape_lookahead",
            "follow_gain_scale",
            "follow_timeout",
            "follow_progress",
            "reach_tolerance",
        ):
            number(name, getattr(self, name), GeneratorError, positive=True)
        for name in ("max_speed", "max_acceleration"):
            value = getattr(self, name)
            if not (value == math.inf or number(name, value, GeneratorError, positive=True)):
                fail(GeneratorError, name, f"expected a number > 0 or inf, got {value!r}")
        number("reactivate_gap", self.reactivate_gap, GeneratorError, minimum=0.0)
        integer("max_escapes", self.max_escapes, GeneratorError, minimum=0)
        integer("max_halvings", self.max_halvings, GeneratorError, minimum=0)
