"""The perception node: RGB-D frames (a recorded dataset or live ``<prefix>/rgbd/**``) -> obstacle sets.

Each frame goes through :class:`perception.perceive.Perceiver` (stable ids across frames) and its
obstacles are published on ``<prefix>/obstacles`` in the robot base frame; the latest set is served
to late joiners by a queryable on the same key. Frames without a camera pose come out of perception
in the *table frame* (z up, origin where the optical axis meets the table, y away from the camera);
:func:`placement` then puts the robot base at ``robot_pose`` in that frame, by default on the
camera's side of the view, 0.45 m from that point and facing it: the table top (z = 0) and the
objects on it are within the LWR4+'s reach.

Replay: frames at their recorded stamps (or ``rate``), optionally a subset, looped, and the last set
re-published for ``linger`` seconds after the data ends (a static scene stays as last seen).
"""

from __future__ import annotations

import math
import sys
import threading
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

import pipeline.recording as R
from motion.avoidance import Obstacle
from pipeline.bus import Bus
from pipeline.errors import NodeError
from pipeline.protocol import ObstacleSet, ProtocolError, RGBDMessage
from pipeline.recording import Recording


@dataclass
class PerceptionNodeConfig:
    """Settings of ``ppc perception-node`` (seconds, metres, degrees where named)."""

    dataset: str | None = None
    rgbd_key: str | None = None
    rate: float | None = None  # Hz; None: the dataset's stamps
    frames: str | None = None  # "3", "0:4", "0,2,5"
    loop: bool = False
    linger: float = 0.0  # s after the data ends, re-publishing the last set (inf: until stopped)
    linger_rate: float = 10.0  # Hz while lingering
    robot_pose: tuple[float, float, float] = (
        0.0,
        -0.45,
        90.0,
    )  # x, y (m), yaw (deg) of the base in the table frame
    table_gain: float = 0.01  # the paper's experiment: table kh = 0.01, objects kh = 0.1, eta = 0.1
    object_gain: float = 0.1
    eta: float = 0.1
    stride: int = 1  # perception processing stride (pixels)
    epoch: float | None = None  # Unix time of t = 0 in the recording


def placement(robot_pose: tuple[float, float, float]) -> NDArray[np.float64]:
    """T_base_table (4x4): table frame -> robot base frame, for a base at (x, y) m with yaw (deg)
    about the table's z axis, on the table top (z = 0)."""
    x, y, yaw = robot_pose
    c, s = math.cos(math.radians(yaw)), math.sin(math.radians(yaw))
    T_table_base = np.array([[c, -s, 0.0, x], [s, c, 0.0, y], [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]])
    R_ = T_table_base[:3, :3]
    out = np.eye(4)
    out[:3, :3] = R_.T
    out[:3, 3] = -R_.T @ T_table_base[:3, 3]
    return out


def parse_frames(spec: str | None, n: int) -> list[int]:
    """``None`` (all), ``"3"``, ``"0:4"`` (python slice), ``"0,2,5"`` -> indices into n frames."""
    if spec is None or spec == "":
        return list(range(n))
    try:
        if ":" in spec:
            parts = [int(p) if p else None for p in spec.split(":")]
            return list(range(n))[slice(*parts)]
        idx = [int(p) for p in spec.split(",")]
    except ValueError as exc:
        raise NodeError(f"--frames {spec!r}: expected N, A:B or A,B,C") from exc
    bad = [i for i in idx if not -n <= i < n]
    if bad:
        raise NodeError(f"--frames {spec!r}: {bad} out of range for {n} frames")
    return [i % n for i in idx]


@dataclass
class Perceived:
    """One frame's output in the robot base frame, ready to publish and log."""

    frame: Any  # perception.frames.RGBDFrame
    result: Any  # perception.perceive.PerceptionResult
    obstacles: tuple[Obstacle, ...]
    T_base_camera: NDArray[np.float64]
    T_place: NDArray[np.float64] | None  # applied on top of perception's frame (pose unknown), else None


class PerceptionNode:
    """Perceive frames and publish them; :meth:`run_dataset` or :meth:`run_live`."""

    def __init__(
        self, bus: Bus, recording: Recording, config: PerceptionNodeConfig, perceiver: Any = None
    ) -> None:
        from perception.perceive import Perceiver, PerceptionConfig

        self.bus = bus
        self.rec = recording
        self.config = config
        self.keys = bus.keys
        self.perceiver = perceiver or Perceiver(PerceptionConfig(stride=max(1, config.stride)))
        self.T_place = placement(config.robot_pose)
        self._latest: bytes | None = None
        self._seq = 0
        self._epoch = time.time() if config.epoch is None else config.epoch
        self.published = 0
        self.failed: list[str] = []
        self.counts: list[int] = []  # obstacles per perceived frame (table included)
        self.frames_done = 0
        self.perceive_ms: list[float] = []
        self._last: Perceived | None = None

    def start(self) -> None:
        self.bus.serve_latest(self.keys.obstacles, lambda: self._latest)
        if self.rec.enabled:
            self._recorded_camera = False

    # -- one frame -------------------------------------------------------------------------------
    def perceive(self, frame: Any) -> Perceived | None:
        """Perceive one frame; a bad frame is reported and skipped (None)."""
        from perception.errors import PerceptionError
        from perception.perceive import to_frame

        try:
            result = self.perceiver.perceive(frame)
        except PerceptionError as exc:
            self.failed.append(str(exc))
            print(f"ppc perception-node: skipping frame {frame.index}: {exc}", file=sys.stderr, flush=True)
            return None
        self.perceive_ms.append(float(result.timings.get("total", 0.0)))
        T = None if result.pose_source == "given" else self.T_place
        c = self.config
        obstacles = []
        for o in result.obstacles:
            shape = o.shape if T is None else to_frame(o.shape, T)
            gain = c.table_gain if o.label == "table" else c.object_gain
            obstacles.append(Obstacle(o.id, shape, gain=gain, eta=c.eta))
        T_base_camera = result.T_base_camera if T is None else T @ result.T_base_camera
        self.counts.append(len(obstacles))
        self.frames_done += 1
        return Perceived(frame, result, tuple(obstacles), T_base_camera, T)

    def publish(self, p: Perceived) -> bytes:
        """Publish a frame's obstacle set (and keep it for the queryable)."""
        msg = ObstacleSet(
            p.obstacles,
            seq=self._seq,
            frame=int(p.frame.index),
            stamp=float(p.frame.stamp),
            source=self.bus.node,
        )
        payload = msg.to_bytes(clock=time.time)
        self._latest = payload
        self.bus.put(self.keys.obstacles, payload)
        self._seq += 1
        self.published += 1
        self._last = p
        return payload

    def record(self, p: Perceived) -> None:
        """Log camera, images, cloud (coloured by object) and obstacle meshes for this frame."""
        if self.rec.enabled:
            self.rec.set_time(time.time() - self._epoch)
            R.log_perception(self.rec, p.frame, p.result, p.T_place, p.obstacles)

    # -- sources ---------------------------------------------------------------------------------
    def run_dataset(self, stop: threading.Event) -> None:
        """Replay the dataset (see the module docstring) until done or ``stop``."""
        from perception.errors import PerceptionError
        from perception.frames import open_dataset

        c = self.config
        try:
            dataset = open_dataset(c.dataset)
        except PerceptionError as exc:
            raise NodeError(str(exc)) from exc
        order = parse_frames(c.frames, len(dataset))
        if not order:
            raise NodeError(f"{c.dataset}: no frames selected")
        cache: dict[int, Perceived | None] = {}
        start = time.monotonic()
        t_data = 0.0  # replay clock: seconds of data since the start
        first_stamp: float | None = None
        while not stop.is_set():
            for i in order:
                if stop.is_set():
                    return
                if i in cache:  # looping over a static dataset: perceive once
                    p = cache[i]
                else:
                    try:
                        frame = dataset.read(i)
                    except PerceptionError as exc:
                        self.failed.append(str(exc))
                        print(f"ppc perception-node: skipping frame {i}: {exc}", file=sys.stderr, flush=True)
                        continue
                    if first_stamp is None:
                        first_stamp = frame.stamp
                    p = self.perceive(frame)
                    if c.loop:
                        cache[i] = p
                if p is None:
                    continue
                due = start + (t_data if c.rate else (p.frame.stamp - (first_stamp or 0.0)))
                if not _sleep_until(due, stop):
                    return
                self.publish(p)
                self.record(p)
                t_data += 1.0 / c.rate if c.rate else 0.0
            if not c.loop:
                break
            if not c.rate:  # looping by stamps: continue after the last stamp plus one frame gap
                start = time.monotonic() + 1.0 / 30.0
        self._linger(stop)

    def _linger(self, stop: threading.Event) -> None:
        """Keep the last set alive (same obstacles, new seq) for ``linger`` seconds."""
        c = self.config
        if self._last is None or c.linger <= 0:
            return
        end = time.monotonic() + c.linger if math.isfinite(c.linger) else math.inf
        period = 1.0 / c.linger_rate
        nxt = time.monotonic() + period
        while not stop.is_set() and time.monotonic() < end:
            if not _sleep_until(min(nxt, end), stop):
                return
            if time.monotonic() >= end:
                break
            self.publish(self._last)
            nxt += period

    def run_live(self, stop: threading.Event) -> None:
        """Perceive frames arriving on ``rgbd_key``; when perception is slower than the camera, only
        the newest frame is taken (older ones are dropped and counted)."""
        from perception.frames import Intrinsics, RGBDFrame

        latest: list[RGBDMessage | None] = [None]
        arrived = threading.Event()
        self.dropped = 0
        self.rejected = 0

        def on_frame(payload: bytes, key: str) -> None:
            try:
                msg = RGBDMessage.from_bytes(payload)
            except ProtocolError as exc:
                self.rejected += 1
                print(f"ppc perception-node: rejected frame on {key}: {exc}", file=sys.stderr, flush=True)
                return
            if latest[0] is not None:
                self.dropped += 1
            latest[0] = msg
            arrived.set()

        self.bus.subscribe(self.config.rgbd_key or self.keys.rgbd, on_frame)
        while not stop.is_set():
            if not arrived.wait(0.1):
                continue
            arrived.clear()
            msg, latest[0] = latest[0], None
            if msg is None:
                continue
            h, w = msg.depth.shape
            intr = Intrinsics(w, h, msg.fx, msg.fy, msg.cx, msg.cy, msg.depth_scale)
            frame = RGBDFrame(
                msg.depth_m(),
                intr,
                msg.color,
                msg.T_base_camera,
                msg.stamp,
                msg.frame,
                f"{msg.frame:06d}",
                "live",
            )
            p = self.perceive(frame)
            if p is not None:
                self.publish(p)
                self.record(p)

    def summary(self) -> dict[str, Any]:
        return {
            "node": "perception",
            "frames": self.frames_done,
            "published": self.published,
            "obstacles_per_frame": self.counts,
            "failed_frames": self.failed,
            "perceive_ms_median": float(np.median(self.perceive_ms)) if self.perceive_ms else None,
            "dropped_frames": getattr(self, "dropped", 0),
            "rejected_frames": getattr(self, "rejected", 0),
        }


def _sleep_until(t: float, stop: threading.Event) -> bool:
    """Sleep until monotonic time ``t``; False if ``stop`` was set meanwhile."""
    left = t - time.monotonic()
    if left > 0:
        return not stop.wait(left)
    return not stop.is_set()
