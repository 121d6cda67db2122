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

Self-filter (perception.self_filter): the robot's body is removed at each frame's joint positions:
the frame's own (``frames.json``), else those at its stamp from ``<prefix>/joint_state`` (the
driver) or the motion node's ``<prefix>/state`` (:mod:`pipeline.nodes.joint_track`); a replayed
frame is matched to the time it is perceived (the arm the motion node simulates in ``ppc run``).
Each set carries the frame's perception warnings; ``<prefix>/perception/state`` reports the
node's counts (:class:`pipeline.protocol.perception_state.PerceptionState`). The liveliness token
is declared by :meth:`PerceptionNode.start` once every subscriber and queryable is up.

Ready means fast: a live node's :meth:`PerceptionNode.start` first perceives synthetic frames as
it perceives a camera's (:func:`pipeline.nodes.live_frames.warm_up_live`), so that no numba kernel
compiles on the first real frame; it subscribes to frames only then (none queue up meanwhile).
A live frame's set is stamped with the frame's capture time, and a first frame that took 20 s to
perceive gave a set the motion node rightly refused as stale. Live frames: only the newest waiting one is taken.
"""

from __future__ import annotations

import math
import sys
import threading
import time
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

import pipeline.recording as R
from motion.avoidance import Obstacle
from perception.self_filter import SelfFilter, SelfFilterConfig, perceive_filtered, placement
from pipeline.bus import Bus
from pipeline.errors import NodeError
from pipeline.nodes.joint_track import SOURCES, JointTrack
from pipeline.nodes.live_frames import live_frame, warm_up_live
from pipeline.protocol import ObstacleSet, ProtocolError, RGBDMessage
from pipeline.protocol.obstacles import MAX_WARNING_CHARS, MAX_WARNINGS
from pipeline.protocol.perception_state import PerceptionState
from pipeline.recording import Recording

JOINT_CHOICES = ("auto", "joint_state", "state", "none")  # where live joint positions come from
STATE_PERIOD = 0.05  # s, least interval between perception states while frames are only rejected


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
    self_filter: SelfFilterConfig | None = None  # the robot's body removed (None: the defaults)
    joints: str = "auto"  # live joints: "auto" (joint_state, else state), "joint_state", "state", "none"
    joint_max_age: float = 0.1  # s, a joint sample this far from a frame's stamp is not used
    bag: Any = None  # perception.bag.BagOptions when the dataset is a ROS bag (topics, base frame)

    def filter_config(self) -> SelfFilterConfig:
        """The self-filter's settings, the robot standing at ``robot_pose`` on tables without a pose."""
        return replace(self.self_filter or SelfFilterConfig(), robot_pose=tuple(self.robot_pose))  # type: ignore[arg-type]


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
    """Perceive frames and publish them: :meth:`start`, then :meth:`run_dataset` or :meth:`run_live`."""

    def __init__(
        self, bus: Bus, recording: Recording, config: PerceptionNodeConfig, perceiver: Any = None
    ) -> None:
        from perception.perceive import Perceiver, PerceptionConfig

        if config.joints not in JOINT_CHOICES:
            raise NodeError(f"--joints {config.joints!r}: expected one of {', '.join(JOINT_CHOICES)}")
        self.bus = bus
        self.rec = recording
        self.config = config
        self.keys = bus.keys
        self.perceiver = perceiver or Perceiver(PerceptionConfig(stride=max(1, config.stride)))
        self.T_place = placement(config.robot_pose)
        filter_config = config.filter_config()
        self.self_filter = SelfFilter(filter_config) if filter_config.enabled else None
        self.joint_names: tuple[str, ...] = ()
        self.track: JointTrack | None = None
        if self.self_filter is not None and config.joints != "none":
            robot = self.self_filter.model()  # loaded now: a wrong model stops the node at start
            sources = SOURCES if config.joints == "auto" else (config.joints,)
            self.joint_names = robot.joint_names
            self.track = JointTrack(robot.nq, config.joint_max_age, sources)
        self._latest: bytes | None = None
        self._latest_state: bytes | None = None
        self._seq = 0
        self._state_seq = 0
        self._state_sent = 0.0
        self._state_due = False  # a state change not yet published (rate limit)
        self._state_lock = threading.Lock()
        self._epoch = time.time() if config.epoch is None else config.epoch
        self.published = 0
        self.failed: list[str] = []
        self.counts: list[int] = []  # obstacles per perceived frame (table included)
        self.frames_done = 0
        self.perceive_ms: list[float] = []
        self.dropped = 0
        self.rejected: dict[str, int] = {}  # RGB-D messages rejected, by reason
        self.warned_frames = 0
        self.joint_sources: dict[str, int] = {}  # perceived frames by where their joints came from
        self._last: Perceived | None = None
        self._last_joints = "off" if self.self_filter is None else "none"
        self._live: list[RGBDMessage | None] = [None]
        self._arrived = threading.Event()
        self.warm_up_s: float | None = None

    def start(self) -> None:
        """Warm up (module docstring), declare queryables and subscribers, then the liveliness
        token: a client that sees ``<prefix>/alive/perception`` can send a frame at once and it is
        received and perceived without compiling anything."""
        if not self.config.dataset:  # live: a frame's set ages from its capture (a replay's from its sending)
            self.warm_up_s = warm_up_live(getattr(self.perceiver, "config", None), self.self_filter)
        self.bus.serve_latest(self.keys.obstacles, lambda: self._latest)
        self.bus.serve_latest(self.keys.perception_state, lambda: self._latest_state)
        if self.track is not None:
            for source in self.track.sources:  # "joint_state", "state": keys of the same names
                self.bus.subscribe(getattr(self.keys, source), self.track.subscriber(source))
        if not self.config.dataset:
            self.bus.subscribe(self.config.rgbd_key or self.keys.rgbd, self._on_frame)
        self.publish_state(force=True)
        self.bus.declare_alive()

    # -- one frame -------------------------------------------------------------------------------
    def _joints(self, frame: Any, live: bool) -> None:
        """Give the frame the robot's joints at its stamp (live) or now (replay), when it has none."""
        if self.self_filter is None:
            self._last_joints = "off"
            return
        if frame.joint_positions is not None:
            self._last_joints = "frame"
            return
        found = None if self.track is None else self.track.at(frame.stamp if live else time.time())
        if found is None:
            self._last_joints = "none"
            return
        q, source = found
        frame.joint_positions = dict(zip(self.joint_names, map(float, q)))
        frame.robot = frame.robot or self.self_filter.config.robot
        self._last_joints = source

    def perceive(self, frame: Any, live: bool = False) -> Perceived | None:
        """Perceive one frame; a bad frame is reported and skipped (None)."""
        from perception.errors import PerceptionError
        from perception.perceive import to_frame

        self._joints(frame, live)
        try:
            result = perceive_filtered(self.perceiver, frame, self.self_filter)
        except PerceptionError as exc:
            self.failed.append(str(exc))
            print(f"ppc perception-node: skipping frame {frame.index}: {exc}", file=sys.stderr, flush=True)
            self.publish_state(force=True)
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
        self.warned_frames += bool(result.warnings)
        self.joint_sources[self._last_joints] = self.joint_sources.get(self._last_joints, 0) + 1
        return Perceived(frame, result, tuple(obstacles), T_base_camera, T)

    def publish(self, p: Perceived) -> bytes:
        """Publish a frame's obstacle set with its warnings (and keep it for the queryable)."""
        warnings = tuple(w[:MAX_WARNING_CHARS] for w in p.result.warnings[:MAX_WARNINGS])
        msg = ObstacleSet(
            p.obstacles,
            seq=self._seq,
            frame=int(p.frame.index),
            stamp=float(p.frame.stamp),
            source=self.bus.node,
            warnings=warnings,
        )
        payload = msg.to_bytes(clock=time.time)
        self._latest = payload
        self.bus.put(self.keys.obstacles, payload)
        self._seq += 1
        self.published += 1
        self._last = p
        self.publish_state(force=True)
        return payload

    def state(self) -> PerceptionState:
        """The node's state now (see :mod:`pipeline.protocol.perception_state`)."""
        last = self._last.result if self._last is not None else None
        coverage = getattr(last, "coverage", None) if last is not None else None
        ratio = getattr(coverage, "coverage", None)
        return PerceptionState(
            seq=self._state_seq,
            stamp=time.time(),
            frames=self.frames_done,
            published=self.published,
            failed=len(self.failed),
            rejected=sum(self.rejected.values()),
            rejected_by_reason=dict(self.rejected),
            dropped=self.dropped,
            last_frame=-1 if self._last is None else int(self._last.frame.index),
            warnings=()
            if last is None
            else tuple(w[:MAX_WARNING_CHARS] for w in last.warnings[:MAX_WARNINGS]),
            coverage=None if ratio is None else min(1.0, max(0.0, float(ratio))),
            robot_points=None if last is None else last.stats.get("robot_points"),
            joints=self._last_joints,
            perceive_ms=None if not self.perceive_ms else round(self.perceive_ms[-1], 3),
            last_failure=self.failed[-1][:1000] if self.failed else "",
        )

    def publish_state(self, force: bool = False) -> None:
        """Publish the node's state (at most every STATE_PERIOD s unless ``force``)."""
        with self._state_lock:  # Zenoh's callback thread (rejections) and the perceiving thread
            now = time.monotonic()
            if not force and now - self._state_sent < STATE_PERIOD:
                self._state_due = True  # sent by run_live's next wake-up (within 0.1 s)
                return
            self._state_sent, self._state_due = now, False
            payload = self.state().to_bytes()
            self._latest_state = payload
            self._state_seq += 1
            self.bus.put(self.keys.perception_state, payload)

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
        if c.dataset is None:
            raise NodeError("no --dataset to replay")
        try:
            dataset = open_dataset(c.dataset, options=c.bag)
        except PerceptionError as exc:
            raise NodeError(str(exc)) from exc
        for problem in getattr(dataset, "problems", ()):  # a bag's, found while indexing it
            print(f"ppc perception-node: {problem}", file=sys.stderr, flush=True)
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
                    if c.loop and self.track is None:  # live joints change the result: no cache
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

    def _on_frame(self, payload: bytes, key: str) -> None:
        """Subscriber callback of the RGB-D key: keep the newest frame (older ones are dropped)."""
        try:
            msg = RGBDMessage.from_bytes(payload)
        except ProtocolError as exc:
            with self._state_lock:
                self.rejected[exc.reason] = self.rejected.get(exc.reason, 0) + 1
            print(f"ppc perception-node: rejected frame on {key}: {exc}", file=sys.stderr, flush=True)
            self.publish_state()
            return
        if self._live[0] is not None:
            self.dropped += 1
        self._live[0] = msg
        self._arrived.set()

    def run_live(self, stop: threading.Event) -> None:
        """Perceive frames arriving on ``rgbd_key`` (subscribed by :meth:`start`); when perception
        is slower than the camera, only the newest frame is taken."""
        while not stop.is_set():
            if not self._arrived.wait(0.1):
                if self._state_due:
                    self.publish_state()
                continue
            self._arrived.clear()
            msg, self._live[0] = self._live[0], None
            if msg is None:
                continue
            p = self.perceive(live_frame(msg), live=True)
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
            "dropped_frames": self.dropped,
            "rejected_frames": sum(self.rejected.values()),
            "rejected_by_reason": dict(self.rejected),
            "warned_frames": self.warned_frames,
            "joints_by_source": dict(self.joint_sources),
            "warm_up_s": None if self.warm_up_s is None else round(self.warm_up_s, 3),
        }


def _sleep_until(t: float, stop: threading.Event) -> bool:
    """Sleep until monotonic time ``t``; False if ``stop`` was set meanwhile."""
    left = t - time.monotonic()
    if left > 0:
        return not stop.wait(left)
    return not stop.is_set()
