"""The binary RGB-D frame of the wire protocol: one header (:data:`RGBD_HEADER`), then colour,
then depth (docs/protocol.md, "RGB-D frames")."""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
from numpy.typing import NDArray

from motion.validation import number
from pipeline.errors import ProtocolError

# little endian, no padding, 200 bytes; then colour (H*W*3 bytes, RGB, row-major) then depth
# (H*W uint16 in units of 1/depth_scale metres, or H*W float32 metres), row-major.
RGBD_MAGIC = b"PPCD"
RGBD_VERSION = 1
RGBD_HEADER = struct.Struct("<4sHBBIIQd4dd16d")
COLOR_RGB8 = 1
DEPTH_U16 = 1
DEPTH_F32 = 2
MAX_RGBD_PIXELS = 4096 * 4096


@dataclass(frozen=True)
class RGBDMessage:
    """One RGB-D frame: ``color`` (H, W, 3) uint8 RGB; ``depth`` (H, W) uint16 (``depth_scale`` units
    per metre) or float32 metres; pinhole intrinsics in pixels; ``T_base_camera`` (4, 4) camera frame
    to robot base frame, or None when the camera does not know it; ``stamp`` capture time (Unix s)."""

    color: NDArray[np.uint8]
    depth: NDArray[Any]
    fx: float
    fy: float
    cx: float
    cy: float
    depth_scale: float = 1000.0
    frame: int = 0
    stamp: float = 0.0
    T_base_camera: NDArray[np.float64] | None = None

    KIND: ClassVar[str] = "rgbd"

    def depth_m(self) -> NDArray[np.float32]:
        """Depth in metres (0 = no reading)."""
        if self.depth.dtype == np.float32:
            return self.depth
        return self.depth.astype(np.float32) / np.float32(self.depth_scale)

    def to_bytes(self) -> bytes:
        k = self.KIND
        color = np.ascontiguousarray(self.color)
        depth = np.ascontiguousarray(self.depth)
        if color.dtype != np.uint8 or color.ndim != 3 or color.shape[2] != 3:
            raise ProtocolError(
                f"{k}.color: expected (H, W, 3) uint8, got {color.shape} {color.dtype}",
                field="color",
                reason="type",
            )
        h, w = color.shape[:2]
        if depth.shape != (h, w):
            raise ProtocolError(
                f"{k}.depth: expected shape {(h, w)}, got {depth.shape}", field="depth", reason="length"
            )
        if depth.dtype == np.uint16:
            fmt = DEPTH_U16
        elif depth.dtype == np.float32:
            fmt = DEPTH_F32
        else:
            raise ProtocolError(
                f"{k}.depth: expected uint16 or float32, got {depth.dtype}", field="depth", reason="type"
            )
        pose = (
            np.full(16, np.nan)
            if self.T_base_camera is None
            else np.asarray(self.T_base_camera, float).reshape(16)
        )
        intr = [
            number(f"{k}.{n}", float(v), ProtocolError, positive=True)
            for n, v in (("fx", self.fx), ("fy", self.fy))
        ]
        intr += [number(f"{k}.{n}", float(v), ProtocolError) for n, v in (("cx", self.cx), ("cy", self.cy))]
        scale = number(f"{k}.depth_scale", float(self.depth_scale), ProtocolError, positive=True)
        header = RGBD_HEADER.pack(
            RGBD_MAGIC,
            RGBD_VERSION,
            COLOR_RGB8,
            fmt,
            w,
            h,
            int(self.frame),
            float(self.stamp),
            *intr,
            scale,
            *pose,
        )
        return b"".join(
            (header, color.tobytes(), depth.astype(depth.dtype.newbyteorder("<"), copy=False).tobytes())
        )

    # long: one header field check per line
    @classmethod
    def from_bytes(cls, payload: bytes | bytearray | memoryview) -> RGBDMessage:
        k = cls.KIND
        buf = memoryview(payload).cast("B") if not isinstance(payload, memoryview) else payload.cast("B")
        if len(buf) < RGBD_HEADER.size:
            raise ProtocolError(
                f"{k}: {len(buf)} bytes, shorter than the {RGBD_HEADER.size}-byte header",
                field="header",
                reason="size",
            )
        magic, version, cfmt, dfmt, w, h, frame, stamp, fx, fy, cx, cy, scale, *pose = (
            RGBD_HEADER.unpack_from(buf)
        )
        if magic != RGBD_MAGIC:
            raise ProtocolError(
                f"{k}.magic: expected {RGBD_MAGIC!r}, got {magic!r}", field="magic", reason="parse"
            )
        if version != RGBD_VERSION:
            raise ProtocolError(
                f"{k}.version: {version} not supported (expected {RGBD_VERSION})",
                field="version",
                reason="schema",
            )
        if cfmt != COLOR_RGB8:
            raise ProtocolError(
                f"{k}.color_format: {cfmt} unknown (1 = RGB8)", field="color_format", reason="value"
            )
        if dfmt not in (DEPTH_U16, DEPTH_F32):
            raise ProtocolError(
                f"{k}.depth_format: {dfmt} unknown (1 = uint16, 2 = float32)",
                field="depth_format",
                reason="value",
            )
        if w == 0 or h == 0 or w * h > MAX_RGBD_PIXELS:
            raise ProtocolError(f"{k}.width/height: {w}x{h} out of range", field="width", reason="value")
        for name, v in (
            ("fx", fx),
            ("fy", fy),
            ("cx", cx),
            ("cy", cy),
            ("depth_scale", scale),
            ("stamp", stamp),
        ):
            if not math.isfinite(v):
                raise ProtocolError(f"{k}.{name}: not finite", field=name, reason="nonfinite")
        if fx <= 0 or fy <= 0 or scale <= 0:
            raise ProtocolError(f"{k}.fx/fy/depth_scale: must be > 0", field="fx", reason="value")
        dtype = np.dtype("<u2") if dfmt == DEPTH_U16 else np.dtype("<f4")
        n_color, n_depth = w * h * 3, w * h * dtype.itemsize
        expected = RGBD_HEADER.size + n_color + n_depth
        if len(buf) != expected:
            raise ProtocolError(
                f"{k}: {len(buf)} bytes, expected {expected} for {w}x{h}", field="payload", reason="size"
            )
        o = RGBD_HEADER.size
        color = np.frombuffer(buf, np.uint8, n_color, o).reshape(h, w, 3)
        depth = np.frombuffer(buf, dtype, w * h, o + n_color).reshape(h, w)
        if dfmt == DEPTH_F32 and not np.all(np.isfinite(depth)):
            raise ProtocolError(
                f"{k}.depth: contains NaN or infinity (use 0 for no reading)",
                field="depth",
                reason="nonfinite",
            )
        pose_arr = np.asarray(pose, dtype=float)
        T = None
        if not np.all(np.isnan(pose_arr)):
            if not np.all(np.isfinite(pose_arr)):
                raise ProtocolError(
                    f"{k}.T_base_camera: partly NaN", field="T_base_camera", reason="nonfinite"
                )
            T = pose_arr.reshape(4, 4)
        return cls(
            color, depth.astype(dtype.newbyteorder("="), copy=False), fx, fy, cx, cy, scale, frame, stamp, T
        )
