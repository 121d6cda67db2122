"""Decoding the image messages of a ROS bag into the arrays of :class:`perception.frames.RGBDFrame`.

Accepted (anything else is refused naming the topic, stamp and encoding):

* ``sensor_msgs/Image`` colour ``rgb8``, ``bgr8``, ``rgba8``, ``bgra8``, ``mono8``;
  depth ``16UC1``/``mono16`` (millimetres, the ROS depth convention) or ``32FC1`` (metres);
  rows may be padded (``step`` > width x pixel size); ``is_bigendian`` is honoured.
* ``sensor_msgs/CompressedImage`` colour (``format`` ``jpeg``/``png``, or image_transport's
  ``"rgb8; jpeg compressed bgr8"``: the part after "compressed" is the channel order stored);
  depth as ``compressed_depth_image_transport`` writes it (``"16UC1; compressedDepth png"``): a
  12-byte header (int32 format, float32 depthParam[2]) then a 16-bit PNG, millimetres for 16UC1,
  quantised inverse depth ``z = depthParam[0] / (v - depthParam[1])`` (v > 0) for 32FC1; and
  16-bit depth PNG-compressed by ``compressed_image_transport`` (``"16UC1; png compressed"``, no
  header), millimetres.

Depth comes out as float32 metres with 0 = no reading, computed as ``raw * float32(1 / 1000)``
for millimetres: the very expression of the folder reader, so a frame stored both ways is the
same array bit for bit.
"""

from __future__ import annotations

import struct
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from perception.errors import DatasetError

IMAGE = "sensor_msgs/msg/Image"
COMPRESSED = "sensor_msgs/msg/CompressedImage"
COLOR_ENCODINGS = {"rgb8": 3, "bgr8": 3, "rgba8": 4, "bgra8": 4, "mono8": 1}
DEPTH_ENCODINGS = {"16uc1": "<u2", "mono16": "<u2", "32fc1": "<f4"}
MM = np.float32(1.0 / 1000.0)
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
DEPTH_HEADER = struct.Struct("<iff")  # compressed_depth_image_transport ConfigHeader: 12 bytes


def image_kind(msgtype: str, encoding_or_format: str) -> str | None:
    """``"color"``, ``"depth"`` or None (not an image we read) from the message type and its
    ``encoding`` (Image) or ``format`` (CompressedImage)."""
    enc = encoding_or_format.strip().lower()
    if msgtype == IMAGE:
        if enc in COLOR_ENCODINGS:
            return "color"
        return "depth" if enc in DEPTH_ENCODINGS else None
    if msgtype == COMPRESSED:  # compressed_image_transport keeps 16-bit depth as "16UC1; png compressed"
        if "compresseddepth" in enc or enc.split(";", 1)[0].strip() in DEPTH_ENCODINGS:
            return "depth"
        return "color" if ("jpeg" in enc or "jpg" in enc or "png" in enc or enc == "") else None
    return None


def _raw_rows(msg: Any, channels: int, dtype: np.dtype[Any], where: str) -> NDArray[Any]:
    """The (H, W[, C]) array of an Image message, checking its size fields against its data."""
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    row = w * channels * dtype.itemsize
    data = np.asarray(msg.data, dtype=np.uint8)
    if h <= 0 or w <= 0 or step < row or data.size < h * step:
        raise DatasetError(
            f"{where}: image size mismatch: {w}x{h}, step {step}, {data.size} bytes of data "
            f"(needs step >= {row} and {h} x step bytes)"
        )
    rows = data[: h * step].reshape(h, step)[:, :row]
    dt = dtype.newbyteorder(">" if msg.is_bigendian else "<")
    arr = np.ascontiguousarray(rows).view(dt).reshape((h, w, channels) if channels > 1 else (h, w))
    return arr.astype(dtype.newbyteorder("="), copy=False)


def _to_rgb(img: NDArray[np.uint8], order: str) -> NDArray[np.uint8]:
    """``img`` with channels in ``order`` (rgb/bgr/rgba/bgra/mono) -> (H, W, 3) RGB."""
    if img.ndim == 2:
        code = cv2.COLOR_GRAY2RGB
    elif img.shape[2] == 4:
        code = cv2.COLOR_RGBA2RGB if order.startswith("rgb") else cv2.COLOR_BGRA2RGB
    elif order.startswith("rgb"):
        return np.ascontiguousarray(img)
    else:
        code = cv2.COLOR_BGR2RGB
    return np.asarray(cv2.cvtColor(img, code), dtype=np.uint8)


def _encoding(msg: Any, accepted: dict[str, Any], what: str, listing: str, where: str) -> str:
    """An Image message's encoding (lower case) if ``accepted``, else DatasetError naming it."""
    enc = str(msg.encoding).strip().lower()
    if enc not in accepted:
        raise DatasetError(f"{where}: unknown {what} encoding '{msg.encoding}' (accepted: {listing})")
    return enc


def decode_color(msgtype: str, msg: Any, where: str) -> NDArray[np.uint8]:
    """(H, W, 3) uint8 RGB from an Image or CompressedImage message; errors name ``where``."""
    if msgtype == IMAGE:
        enc = _encoding(msg, COLOR_ENCODINGS, "colour", ", ".join(COLOR_ENCODINGS), where)
        return _to_rgb(_raw_rows(msg, COLOR_ENCODINGS[enc], np.dtype(np.uint8), where), enc)
    fmt = str(msg.format).lower()
    data = np.asarray(msg.data, dtype=np.uint8)
    img = cv2.imdecode(data, cv2.IMREAD_UNCHANGED) if data.size else None
    if img is None or img.dtype != np.uint8:
        raise DatasetError(f"{where}: compressed colour image ('{msg.format}') is truncated or not 8-bit")
    stored = fmt.split("compressed", 1)[1].strip() if "compressed" in fmt else "bgr8"
    return _to_rgb(np.asarray(img, dtype=np.uint8), stored or "bgr8")


def decode_depth(msgtype: str, msg: Any, where: str) -> NDArray[np.float32]:
    """(H, W) float32 metres (0 = no reading) from an Image or compressedDepth message."""
    if msgtype == IMAGE:
        enc = _encoding(msg, DEPTH_ENCODINGS, "depth", "16UC1, mono16 (mm), 32FC1 (m)", where)
        raw = _raw_rows(msg, 1, np.dtype(DEPTH_ENCODINGS[enc]), where)
        if raw.dtype == np.uint16:
            return raw.astype(np.float32) * MM
        return np.where(np.isfinite(raw) & (raw > 0), raw, np.float32(0.0)).astype(np.float32)
    return _decode_compressed_depth(msg, where)


def _decode_compressed_depth(msg: Any, where: str) -> NDArray[np.float32]:
    fmt = str(msg.format).strip()
    enc = fmt.split(";", 1)[0].strip().lower()
    if "rvl" in fmt.lower():
        raise DatasetError(f"{where}: compressedDepth format '{fmt}' (RVL) is not supported (PNG is)")
    data = bytes(np.asarray(msg.data, dtype=np.uint8))
    if data[:8] == PNG_MAGIC:  # no config header: compressed_image_transport's "16UC1; png compressed"
        params: tuple[float, float] = (0.0, 0.0)
        png = data
    elif len(data) > DEPTH_HEADER.size and data[DEPTH_HEADER.size : DEPTH_HEADER.size + 8] == PNG_MAGIC:
        _, a, b = DEPTH_HEADER.unpack_from(data)
        params, png = (a, b), data[DEPTH_HEADER.size :]
    else:
        raise DatasetError(
            f"{where}: compressedDepth data ({len(data)} bytes, format '{fmt}') is truncated or has no PNG "
            "after its 12-byte header"
        )
    img = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_UNCHANGED)
    if img is None or img.ndim != 2 or img.dtype != np.uint16:
        raise DatasetError(f"{where}: compressedDepth PNG is truncated or not 16-bit single-channel")
    if enc in ("16uc1", "mono16"):
        return img.astype(np.float32) * MM
    if enc == "32fc1":
        a, b = params
        v = img.astype(np.float32)
        with np.errstate(divide="ignore", invalid="ignore"):
            z = np.float32(a) / (v - np.float32(b))
        return np.where((img > 0) & np.isfinite(z) & (z > 0), z, np.float32(0.0)).astype(np.float32)
    raise DatasetError(f"{where}: unknown compressedDepth encoding '{fmt}' (accepted: 16UC1, 32FC1)")


def header_stamp(raw: bytes | memoryview, cdr: bool) -> float:
    """The ``header.stamp`` (s) of a serialised message whose first field is a std_msgs/Header,
    read without deserialising the image: CDR (ROS 2: 4-byte encapsulation, int32 sec, uint32
    nanosec) or ROS 1 (uint32 seq, uint32 sec, uint32 nsec); both put the stamp at byte 4."""
    buf = bytes(raw[:12])
    if len(buf) < 12:
        raise DatasetError(f"message of {len(buf)} bytes is too short for a header")
    if cdr:
        order = "<" if buf[1] in (1, 3) else ">"
        sec, nsec = struct.unpack_from(order + "iI", buf, 4)
    else:
        sec, nsec = struct.unpack_from("<II", buf, 4)
    return sec + nsec * 1e-9
