"""The pipeline package's errors, below the project root :class:`motion.errors.PPCError`.

Every message names the file, key, endpoint, field or node at fault; the ``ppc`` command turns
any of them into ``ppc <command>: <message>`` and exit code 2.
"""

from __future__ import annotations

from motion.errors import PPCError

__all__ = [
    "BusError",
    "EvaluationError",
    "LaunchError",
    "NodeError",
    "PipelineError",
    "ProtocolError",
    "RecordingError",
]


class PipelineError(PPCError):
    """Root of the errors raised by ``pipeline``."""


class ProtocolError(PipelineError):
    """A message is malformed. ``field`` names the key at fault (e.g. ``obstacles[2].semi_axes``),
    ``reason`` is one of ``parse schema missing type length nonfinite value size``."""

    def __init__(self, message: str, *, field: str = "", reason: str = "value") -> None:
        super().__init__(message)
        self.field = field
        self.reason = reason


class BusError(PipelineError):
    """The Zenoh configuration or session failed (the message names the file, endpoint or key)."""


class RecordingError(PipelineError):
    """A ``--rerun`` spec or a recording file is unusable (the message names the spec or file)."""


class NodeError(PipelineError):
    """A node cannot start: robot model, start configuration, target, dataset or frame selection."""


class LaunchError(PipelineError):
    """A node failed to start or the run could not be set up (the message says which)."""


class EvaluationError(PipelineError):
    """A suite, comparison or benchmark cannot run (the message names the scene, kind or file)."""
