"""One motion node per prefix: a claim a second node sees before it drives anything.

Each motion node declares a liveliness token ``<prefix>/driver/<instance>``, where the instance is
its start time (ns) and process id, so instances order by age. Before it declares its own token a
node looks for others (after ``settle`` s, time for its links to come up); any present means the
prefix is driven and it refuses to start. Two nodes starting within the same instant both declare
and then both see each other: the younger one gives up (watching the drivers' tokens), the elder
keeps the prefix. Either way a client never sees two command streams for longer than the time a
token takes to travel (milliseconds on loopback).
"""

from __future__ import annotations

import os
import threading
import time
from typing import Any

from pipeline.bus import Bus
from pipeline.errors import NodeError


class DriverClaim:
    """The claim of one motion node on its bus's prefix."""

    def __init__(self, bus: Bus) -> None:
        self.bus = bus
        self.instance = f"{time.time_ns()}-{os.getpid()}"
        self.lost = threading.Event()  # a node older than this one drives the prefix
        self.rival = ""
        self._sub: Any = None

    def _age(self, key: str) -> tuple[int, str]:
        name = key.rsplit("/", 1)[-1]
        stamp, _, pid = name.partition("-")
        return (int(stamp) if stamp.isdigit() else 0, pid)

    def claim(self, settle: float = 0.3) -> None:
        """Refuse (NodeError) if another motion node drives the prefix; else declare the claim."""
        keys = self.bus.keys
        time.sleep(settle)
        present = self.bus.tokens(keys.drivers, timeout=0.5)
        if present:
            raise NodeError(
                f"prefix {keys.prefix!r} is already driven by another motion node ({present[0]}); "
                "stop it first or use another --prefix"
            )
        self.bus.declare_token(keys.driver(self.instance))
        mine = self._age(keys.driver(self.instance))

        def on_token(key: str, alive: bool) -> None:
            if alive and key != keys.driver(self.instance) and self._age(key) < mine:
                self.rival = key
                self.lost.set()

        self._sub = self.bus.watch_tokens(keys.drivers, on_token)
