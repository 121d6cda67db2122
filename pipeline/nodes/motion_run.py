"""Running a motion node to its end: build, start, run until stopped (or its duration, or reached),
and its summary; the entry point of ``ppc motion-node``."""

from __future__ import annotations

import sys
import threading
from typing import Any

from pipeline.bus import Bus
from pipeline.errors import NodeError
from pipeline.nodes.motion_config import MotionNodeConfig
from pipeline.nodes.motion_node import MotionNode
from pipeline.recording import Recording

__all__ = ["run_motion_node"]


def run_motion_node(
    bus: Bus, recording: Recording, config: MotionNodeConfig, stop: threading.Event | None = None
) -> dict[str, Any]:
    """Build, start and run a node until ``stop`` (or duration/reached); returns its summary."""
    stop = stop or threading.Event()
    node = MotionNode(bus, recording, config)
    node.start()
    # Python threads (Zenoh's callbacks, the intake) share the GIL: a short switch interval lets the
    # loop thread take it back within ~0.2 ms instead of the default 5 ms.
    old = sys.getswitchinterval()
    sys.setswitchinterval(0.0002)
    try:
        summary = node.run(stop)
    finally:
        sys.setswitchinterval(old)
    if node.claim.lost.is_set():  # two nodes started at once: this, the younger, gave way
        raise NodeError(
            f"prefix {bus.keys.prefix!r} is already driven by another motion node ({node.claim.rival})"
        )
    if recording.enabled:
        recording.log_summary(summary)
    return summary
