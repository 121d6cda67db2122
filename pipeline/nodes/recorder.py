"""The motion node's recorder: logs the loop's samples and events to Rerun from its own thread.

A recording costs the 1 kHz loop only a list append per sample; the thread logs them in columns
every ``period`` s (logging one sample of the arm row by row takes ~3 ms of Python). The logged
end-effector path is thinned as it grows, so memory stays bounded on long runs.
"""

from __future__ import annotations

import math
import threading
from typing import Any

import numpy as np
from numpy.typing import NDArray

import pipeline.recording as rec_paths
from pipeline.recording import Recording
from pipeline.recording.paths import PERCEPTION_WARNINGS

PATH_POINTS = 5000  # points of the logged end-effector path


class Recorder:
    """Logs the loop's samples and events from its own thread, in columns every ``period`` s, so a
    recording costs the 1 kHz loop only a list append per sample (logging one sample of the arm
    row by row takes ~3 ms of Python)."""

    def __init__(self, rec: Recording, period: float = 0.5) -> None:
        self.rec = rec
        self.period = period
        self._samples: list[tuple[Any, ...]] = []
        self._events: list[tuple[Any, ...]] = []
        self._path: list[NDArray[np.float64]] = []
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def start(self) -> None:
        if self.rec.enabled and self._thread is None:
            self._thread = threading.Thread(target=self._run, name="ppc-recorder", daemon=True)
            self._thread.start()

    def sample(self, t: float, frame: int, q: NDArray[np.float64], ee: NDArray[np.float64], speed: float,
               ids: tuple[str, ...], levels: NDArray[np.float64], link: float = math.nan) -> None:  # fmt: skip
        """One sample of the loop; ``link``: least link clearance (m), NaN when not measured."""
        if self.rec.enabled:
            self._samples.append((t, frame, q, ee, speed, ids, levels, link))

    def event(self, kind: str, t: float, frame: int, payload: Any) -> None:
        if self.rec.enabled:
            self._events.append((kind, t, frame, payload))

    def _run(self) -> None:
        while not self._stop.wait(self.period):
            self.flush()

    def flush(self) -> None:
        # swapping a list is atomic under the GIL: the loop keeps appending to the new one
        samples, self._samples = self._samples, []
        events, self._events = self._events, []
        r = self.rec
        for kind, t, frame, payload in events:
            r.set_time(t)
            if frame >= 0:
                r.set_frame(frame)
            if kind == "status":
                r.log_status(payload[0], payload[1] or None)
            elif kind == "target":
                r.log_point(rec_paths.TARGET, payload, color=[255, 60, 60], radius=0.015)
            elif kind == "warnings":  # perception's warnings of the applied set changed
                for w in payload:
                    r.log_text(PERCEPTION_WARNINGS, w, level="WARN")
                if not payload:
                    r.log_text(PERCEPTION_WARNINGS, "no perception warnings", level="INFO")
            else:
                r.log_scalar(*payload)
        if not samples:
            return
        t = np.array([s[0] for s in samples])
        frame_col = np.array([s[1] for s in samples])
        frames = None if np.any(frame_col < 0) else frame_col
        ee = np.array([s[3] for s in samples])
        r.log_robot_series(t, np.array([s[2] for s in samples]), frames)
        r.log_point_series(rec_paths.EE, t, ee, frames)
        r.log_scalar_series(rec_paths.SPEED, t, [s[4] for s in samples], frames)
        series: dict[str, tuple[list[float], list[float]]] = {}
        for s in samples:
            for oid, lv in zip(s[5], s[6]):
                ts, vs = series.setdefault(oid, ([], []))
                ts.append(s[0])
                vs.append(float(lv) - 1.0)
        for oid, (ts, vs) in series.items():
            r.log_scalar_series(rec_paths.child(rec_paths.CLEARANCE, oid), ts, vs)
        # the layout's one clearance plot: the minimum over the obstacles present (H4, issue 12)
        lows = [(s[0], float(np.min(s[6])) - 1.0) for s in samples if len(s[6])]
        if lows:
            r.log_scalar_series(rec_paths.CLEARANCE_MIN, [x[0] for x in lows], [x[1] for x in lows])
        links = [(s[0], s[7]) for s in samples if math.isfinite(s[7])]
        if links:  # the least link clearance of the arm, m (arm_links.LinkMonitor)
            r.log_scalar_series(rec_paths.LINK_CLEARANCE, [x[0] for x in links], [x[1] for x in links])
        self._path.extend(ee)
        if len(self._path) > 2 * PATH_POINTS:  # bounded memory on long runs: thin the old part
            self._path = self._path[:-PATH_POINTS:2] + self._path[-PATH_POINTS:]
        r.set_time(float(t[-1]))
        path = self._path[:: max(1, len(self._path) // PATH_POINTS)] + [self._path[-1]]
        r.log_path(rec_paths.EE_PATH, np.asarray(path), color=[40, 200, 255])

    def close(self) -> None:
        """Stop the thread and log what is left."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join()
            self._thread = None
        if self.rec.enabled:
            self.flush()
