"""The project's exception root and the motion package's errors.

Every error the project raises derives from :class:`PPCError` (catch it at a program's edge to
turn any refusal into a message and an exit code); each package has one root below it
(:class:`MotionError` here, ``perception.PerceptionError``, ``pipeline.PipelineError``). Messages
name the file, field, obstacle or joint at fault.
"""

from __future__ import annotations

__all__ = [
    "GeneratorError",
    "MotionError",
    "PPCError",
    "RobotError",
    "SceneError",
    "ShapeError",
    "SolverError",
]


class PPCError(Exception):
    """Root of every error raised by ppc-pipeline."""


class MotionError(PPCError):
    """Root of the errors raised by ``motion``."""


class ShapeError(MotionError):
    """A superellipsoid's parameters are invalid (the message names the field)."""


class GeneratorError(MotionError):
    """The generator cannot start or continue safely (the message names the obstacle)."""


class SceneError(MotionError):
    """A scene file is malformed or unsafe to run (the message names the file and field)."""


class RobotError(MotionError):
    """A robot model, configuration or target is unusable (the message names the file/field)."""


class SolverError(MotionError):
    """A QP solver did not return a solution (the message gives its status)."""
