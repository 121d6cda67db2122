"""pipeline: perception and motion as separate processes joined by Zenoh, Rerun recordings of a
run, the ``ppc`` command and the evaluation (suites, comparison, benchmarks).

The top floor: it imports ``perception`` and ``motion``; nothing imports it. Subpackages:
:mod:`pipeline.protocol` (the wire), :mod:`pipeline.nodes` (the processes and ``ppc run``),
:mod:`pipeline.recording` (Rerun), :mod:`pipeline.cli` (the command),
:mod:`pipeline.evaluation` (suites, comparison, figures, benchmarks).
"""

from motion.version import __version__
from pipeline.errors import (
    BusError,
    EvaluationError,
    LaunchError,
    NodeError,
    PipelineError,
    ProtocolError,
    RecordingError,
)

__all__ = [
    "BusError",
    "EvaluationError",
    "LaunchError",
    "NodeError",
    "PipelineError",
    "ProtocolError",
    "RecordingError",
    "__version__",
]
