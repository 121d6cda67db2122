"""The camera node: an Intel RealSense camera, or a librealsense recording played as if live, on the
wire as binary RGB-D frames (``<prefix>/rgbd/<camera>``, docs/protocol.md "RGB-D frames").

The SDK (``pyrealsense2``, the optional extra ``realsense``) delivers framesets; ``rs.align`` maps
depth onto the colour camera's pixel grid (the SDK's own reprojection with the device's
intrinsics and depth-to-colour extrinsic), so every published frame is registered and carries the
*colour* intrinsics. Depth stays uint16 in device units; the header's ``depth_scale`` is
1 / (the device's metres per unit), i.e. units per metre. The camera pose comes from
``T_base_camera`` (``--camera-pose`` or a calibration file), NaN when unknown.

Rate and back-pressure: the loop blocks on the SDK for the next frameset, so it publishes at the
camera's rate. Before publishing it drains whatever else the SDK has queued and keeps only the
newest frameset; the publisher uses Zenoh's drop congestion control. A slow network or a slow
subscriber therefore costs dropped frames (counted), never a growing queue or a stale frame.

Frame stamps: the SDK's timestamp when its domain is the host clock (system or global time, ms),
else the host time at arrival (a recording's device clock means nothing to the receiver).

Looped playback: the SDK's own repeat (``repeat_playback``) sometimes stops for good at the end of
the file (status ``stopped``, no frameset ever again; seen about once in 10 s with the bundled
0.17 s recording, more often when the reader is late, e.g. while the machine is loaded). A
recording that plays "as if live" must not fall silent, so a looped playback that delivers no
frameset for ``stall`` s (three frame periods of the recording, at least ``PLAYBACK_STALL``) is
restarted from its start (``pipeline.stop`` then ``start``, a few ms; counted as ``restarts``).
"""

from __future__ import annotations

import math
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np
from numpy.typing import NDArray

from pipeline.bus import Bus
from pipeline.errors import NodeError
from pipeline.protocol import RGBDMessage

NO_SDK = (
    "pyrealsense2 (the RealSense SDK's Python wrapper) is not installed: "
    "pip install 'ppc-pipeline[realsense]' (wheels: Linux x86_64/aarch64, Windows, macOS)"
)
PLAYBACK_STALL = 0.5  # s: a looped recording silent this long is restarted (module docstring)


@dataclass(frozen=True)
class CameraNodeConfig:
    """Settings of ``ppc camera-node`` (pixels, Hz, seconds)."""

    serial: str | None = None  # a device by serial number (default: the only/first one)
    playback: str | None = None  # a librealsense .bag played as if live
    loop: bool = False  # play the recording again and again
    camera: str | None = None  # key chunk of ppc/rgbd/<camera> (default: realsense-<serial>)
    width: int = 640
    height: int = 480
    fps: int = 30
    T_base_camera: NDArray[np.float64] | None = None
    max_frames: int | None = None  # stop after publishing this many
    wait_subscriber: float = 10.0  # s, playback only: wait for a subscriber before playing

    def __post_init__(self) -> None:
        from motion.validation import integer, number

        for name in ("width", "height", "fps"):
            integer(name, getattr(self, name), NodeError, minimum=1)
        if self.max_frames is not None:
            integer("max_frames", self.max_frames, NodeError, minimum=1)
        number("wait_subscriber", self.wait_subscriber, NodeError, minimum=0.0)
        if self.playback is not None and not Path(self.playback).is_file():
            raise NodeError(f"--playback {self.playback}: file not found")


def realsense_sdk() -> ModuleType:
    """The ``pyrealsense2`` module, or NodeError saying how to install it."""
    try:
        import pyrealsense2 as rs
    except ImportError as exc:
        raise NodeError(NO_SDK) from exc
    return rs


class RealSense:
    """A started SDK pipeline (device or recording) with depth aligned to colour."""

    def __init__(self, rs: ModuleType, config: CameraNodeConfig) -> None:
        self.rs, self.config = rs, config
        cfg = rs.config()
        if config.playback is not None:
            cfg.enable_device_from_file(str(config.playback), repeat_playback=config.loop)
        else:
            serials = [d.get_info(rs.camera_info.serial_number) for d in rs.context().query_devices()]
            if not serials:
                raise NodeError("no RealSense camera connected (use --playback FILE.bag to play a recording)")
            if config.serial is not None and config.serial not in serials:
                raise NodeError(f"--serial {config.serial}: no such camera (connected: {', '.join(serials)})")
            cfg.enable_device(config.serial or serials[0])
            c = config
            cfg.enable_stream(rs.stream.depth, c.width, c.height, rs.format.z16, c.fps)
            cfg.enable_stream(rs.stream.color, c.width, c.height, rs.format.rgb8, c.fps)
        self.cfg = cfg
        self.pipeline = rs.pipeline()
        try:
            profile = self.pipeline.start(cfg)
        except RuntimeError as exc:  # the SDK reports every device/file problem this way
            where = f"--playback {config.playback}" if config.playback else "camera"
            raise NodeError(f"{where}: the RealSense SDK cannot start it ({exc})") from exc
        device = profile.get_device()
        self.serial = str(device.get_info(rs.camera_info.serial_number))
        self.depth_scale = float(device.first_depth_sensor().get_depth_scale())  # m per unit
        self.align = rs.align(rs.stream.color)
        self.playback = device.as_playback() if config.playback is not None else None
        fps = max(s.fps() for s in profile.get_streams())  # Hz of the recording (or the device)
        self.stall = max(PLAYBACK_STALL, 3.0 / fps) if fps > 0 else PLAYBACK_STALL  # s
        self.dropped = 0
        self.restarts = 0  # looped playbacks restarted after a stall (module docstring)

    def next(self, timeout: float) -> tuple[NDArray[np.uint8], NDArray[np.uint16], Any, float, int] | None:
        """(colour RGB, aligned depth, colour intrinsics, stamp s, frame number) of the newest
        frameset, or None when none came within ``timeout`` s (a looped playback: within its
        ``stall`` time, after which it is restarted)."""
        looped = self.playback is not None and self.config.loop
        wait = min(timeout, self.stall) if looped else timeout
        ok, frames = self.pipeline.try_wait_for_frames(int(wait * 1000))
        if not ok:
            if looped:
                self.restart()
            return None
        while True:  # keep only the newest: older queued framesets are dropped, not published late
            newer = self.pipeline.poll_for_frames()
            if not newer:
                break
            frames, self.dropped = newer, self.dropped + 1
        aligned = self.align.process(frames)
        depth, color = aligned.get_depth_frame(), aligned.get_color_frame()
        if not depth or not color:
            return None
        rgb = np.array(np.asanyarray(color.get_data()), dtype=np.uint8)
        if color.profile.format() == self.rs.format.bgr8:
            rgb = np.ascontiguousarray(rgb[..., ::-1])
        intr = color.profile.as_video_stream_profile().get_intrinsics()
        domain = frames.get_frame_timestamp_domain()
        host = domain in (self.rs.timestamp_domain.system_time, self.rs.timestamp_domain.global_time)
        stamp = frames.get_timestamp() / 1000.0 if host and self.playback is None else time.time()
        d = np.array(np.asanyarray(depth.get_data()), dtype=np.uint16)
        return rgb, d, intr, stamp, int(frames.get_frame_number())

    def restart(self) -> None:
        """Play the recording again from its start (the SDK's repeat stopped, module docstring).
        A failed restart is reported and tried again on the next call of :meth:`next`."""
        try:
            self.pipeline.stop()
        except RuntimeError:  # already stopped
            pass
        try:
            profile = self.pipeline.start(self.cfg)
        except RuntimeError as exc:
            print(f"ppc camera-node: --playback {self.config.playback}: restart failed ({exc})",
                  file=sys.stderr, flush=True)  # fmt: skip
            time.sleep(self.stall)  # not a busy loop while the file stays unreadable
            return
        self.playback = profile.get_device().as_playback()
        self.restarts += 1

    def ended(self) -> bool:
        """A recording played to its end (never for a live camera or a looped recording)."""
        if self.playback is None or self.config.loop:
            return False
        return bool(self.playback.current_status() == self.rs.playback_status.stopped)

    def close(self) -> None:
        try:
            self.pipeline.stop()
        except RuntimeError:  # already stopped (end of a recording)
            pass


class CameraNode:
    """Publish every aligned frame of :class:`RealSense` (module docstring)."""

    def __init__(self, bus: Bus, camera: RealSense, config: CameraNodeConfig) -> None:
        self.bus, self.camera, self.config = bus, camera, config
        self.key = bus.keys.rgbd_camera(config.camera or f"realsense-{camera.serial}")
        self.published = 0
        self.sizes: set[tuple[int, int]] = set()
        self._t: list[float] = []

    def run(self, stop: threading.Event) -> None:
        """Publish until ``stop``, the end of the recording or ``max_frames``."""
        c = self.config
        if (
            c.playback is not None
            and c.wait_subscriber > 0
            and not self.bus.wait_subscribed(self.key, c.wait_subscriber)
        ):
            print(f"ppc camera-node: no subscriber on {self.key} after {c.wait_subscriber:g} s; playing anyway",
                  file=sys.stderr, flush=True)  # fmt: skip
        while not stop.is_set():
            got = self.camera.next(1.0)
            if got is None:
                if self.camera.ended():
                    return
                continue
            self.publish(*got)
            if c.max_frames is not None and self.published >= c.max_frames:
                return

    def publish(
        self, rgb: NDArray[np.uint8], depth: NDArray[np.uint16], intr: Any, stamp: float, n: int
    ) -> None:
        msg = RGBDMessage(
            rgb, depth, float(intr.fx), float(intr.fy), float(intr.ppx), float(intr.ppy),
            depth_scale=1.0 / self.camera.depth_scale, frame=n, stamp=stamp, T_base_camera=self.config.T_base_camera,
        )  # fmt: skip
        self.bus.put(self.key, msg.to_bytes())
        self.published += 1
        self.sizes.add((depth.shape[1], depth.shape[0]))
        self._t.append(time.monotonic())

    def summary(self) -> dict[str, Any]:
        dt = np.diff(self._t)
        return {
            "node": "camera",
            "key": self.key,
            "serial": self.camera.serial,
            "playback": self.config.playback,
            "published": self.published,
            "dropped_frames": self.camera.dropped,
            "playback_restarts": self.camera.restarts,
            "sizes": sorted(f"{w}x{h}" for w, h in self.sizes),
            "rate_hz": float(1.0 / np.median(dt)) if dt.size and np.median(dt) > 0 else None,
            "depth_scale": 1.0 / self.camera.depth_scale,
        }


def pose_from_args(values: list[float] | None, calibration: str | None) -> NDArray[np.float64] | None:
    """T_base_camera from ``--camera-pose X Y Z QW QX QY QZ`` (m, quaternion camera -> base) or a
    calibration JSON file holding ``"T_base_camera"`` (4x4, as camera.json); None when neither."""
    from perception.errors import DatasetError
    from perception.frames import parse_pose

    if values is not None:
        x, y, z, *q = values
        w, qx, qy, qz = np.asarray(q, float) / (np.linalg.norm(q) or math.nan)
        if not np.all(np.isfinite([x, y, z, w, qx, qy, qz])):
            raise NodeError(f"--camera-pose {values}: expected finite numbers and a non-zero quaternion")
        T = np.eye(4)
        T[:3, :3] = [
            [1 - 2 * (qy * qy + qz * qz), 2 * (qx * qy - qz * w), 2 * (qx * qz + qy * w)],
            [2 * (qx * qy + qz * w), 1 - 2 * (qx * qx + qz * qz), 2 * (qy * qz - qx * w)],
            [2 * (qx * qz - qy * w), 2 * (qy * qz + qx * w), 1 - 2 * (qx * qx + qy * qy)],
        ]
        T[:3, 3] = (x, y, z)
        return T
    if calibration is None:
        return None
    import json

    try:
        data = json.loads(Path(calibration).read_text())
    except (OSError, ValueError) as exc:
        raise NodeError(f"--calibration {calibration}: cannot read it as JSON ({exc})") from exc
    if not isinstance(data, dict) or "T_base_camera" not in data:
        raise NodeError(f"--calibration {calibration}: expected an object with 'T_base_camera' (4x4)")
    try:
        return parse_pose(data["T_base_camera"], f"{calibration}: T_base_camera")
    except DatasetError as exc:
        raise NodeError(str(exc)) from exc
