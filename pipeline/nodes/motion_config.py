"""Settings of ``ppc motion-node`` (seconds, metres, radians unless named), validated on creation."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from motion.generator import Dynamics, GeneratorOptions
from motion.robot import ArmOptions
from pipeline.errors import NodeError

# EE above the table look point, tool pointing down (see docs/protocol.md "Frames")
DEFAULT_START_DEG = (0.0, -20.0, 0.0, 90.0, 0.0, -70.0, 0.0)
# the paper's experiment (docs/method.md section 5)
DEFAULT_DYNAMICS = Dynamics(alpha=10.5, beta=4.0)
# "arm": every moving link avoids (motion.robot.whole_arm); "tool": the tool point only
AVOID_MODES = ("arm", "tool")


@dataclass(frozen=True)
class MotionNodeConfig:
    """Settings of one motion node.

    hold_timeout: no obstacle set for this long -> holding (0: never). max_set_age / joint-state
    timeout: older data is not used (docs/protocol.md "Age of data"). brake_time / rest_speed: a
    stop or hold brakes with the generator for at most ``brake_time`` s, until the commanded tool
    speed is below ``rest_speed`` (m/s); then the command is constant (zero velocity).
    max_command_gap (rad): with ``external``, a measured joint further than this from its command
    holds the motion (the arm does not follow). lost_tracking (m): the arm's tool further than this
    from the generator's point stops the motion (the arm cannot follow it)."""

    robot: str = "lwr4plus"
    start_joints_deg: tuple[float, ...] = DEFAULT_START_DEG
    target: tuple[float, float, float] | None = None
    rate: float = 1000.0  # Hz, control cycle
    dynamics: Dynamics = DEFAULT_DYNAMICS
    options: GeneratorOptions = field(default_factory=GeneratorOptions)
    avoid: str = "arm"
    arm_options: ArmOptions = field(default_factory=ArmOptions)  # whole-arm avoidance settings
    hold_timeout: float = 1.0
    wait_for_obstacles: bool = True  # stay still until the first obstacle set arrives
    move_tolerance: float = 0.002  # m, smaller changes of an obstacle are perception noise
    max_set_age: float = 0.5
    external: bool = False
    joint_state_timeout: float = 0.1
    max_command_gap: float = 0.05
    gap_hold: float = 1.0  # s at rest after the arm did not follow, before moving again
    lost_tracking: float = 0.05
    brake_time: float = 0.5
    rest_speed: float = 0.002
    state_rate: float = 20.0  # Hz
    record_rate: float = 50.0  # Hz
    duration: float | None = None  # s, stop after this long (None: until stopped)
    exit_when_reached: bool = False
    epoch: float | None = None  # Unix time of t = 0 on the recording's ``time`` timeline
    recover: bool = True  # ask the queryables for the latest obstacle set and target at start
    exclusive: bool = True  # refuse to start on a prefix another motion node drives
    busy_wait: float = 0.0002  # s, spin this long before each deadline instead of sleeping
    realtime: bool = True  # try SCHED_FIFO for the loop thread (sleep overshoot ~10 us instead of ~65 us)
    realtime_priority: int = 10
    keep_awake: bool = True  # with realtime: no CPU idles (halts) between cycles (deadlines.keep_awake)

    def __post_init__(self) -> None:
        positive = ("rate", "state_rate", "record_rate", "max_set_age", "joint_state_timeout",
                    "max_command_gap", "lost_tracking", "brake_time", "rest_speed", "move_tolerance")  # fmt: skip
        for name in positive:
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise NodeError(f"{name}: expected a finite number > 0, got {value!r}")
        for name in ("hold_timeout", "gap_hold", "busy_wait"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise NodeError(f"{name}: expected a finite number >= 0, got {value!r}")
        if self.duration is not None and not (math.isfinite(self.duration) and self.duration > 0):
            raise NodeError(f"duration: expected a number > 0, got {self.duration!r}")
        if self.avoid not in AVOID_MODES:
            raise NodeError(f"avoid: expected one of {AVOID_MODES}, got {self.avoid!r}")
