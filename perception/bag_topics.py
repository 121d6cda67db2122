"""Choosing a bag's colour, depth and camera_info topics, and refusing depth not registered to colour.

A topic's kind comes from its message type and the first message's ``encoding`` (Image) or
``format`` (CompressedImage), see :mod:`perception.bag_images`. Without an explicit choice the
topics are ranked by the names camera drivers use (realsense2_camera, openni2, azure kinect,
image_transport): colour prefers ``color``/``rgb`` over ``infra``/``ir``/``mono`` and a raw Image
over its compressed twin; depth prefers ``aligned_depth_to_color``/``depth_registered`` and a depth
with the colour's frame_id and size (Azure Kinect: ``depth_to_rgb``). A *camera* is the topic's namespace before the first
component naming an image (``/camera`` for ``/camera/color/image_raw``). Several cameras, or a tie
between equally ranked topics, are refused with the candidate list: guessing would perceive the
wrong view.

Registration: depth and colour must share the pixel grid. A different size, a different header
``frame_id``, or a depth camera_info (the one nearest the depth topic) whose intrinsics differ from
the colour's, means the depth is the depth sensor's own view; such a pair is refused, since
reading it as registered would misplace every point by the baseline and the focal length ratio.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from perception.bag_images import COMPRESSED, IMAGE, image_kind
from perception.errors import DatasetError

CAMERA_INFO = "sensor_msgs/msg/CameraInfo"
_IMAGE_WORDS = ("color", "colour", "rgb", "depth", "image", "infra", "aligned", "compressed")
_SENSOR = re.compile(r"^sensor_\d+$")


@dataclass(frozen=True)
class TopicInfo:
    """An image topic as found in the bag: kind ("color"/"depth"/None), first message's frame_id
    and size (0, 0 when compressed), message count."""

    topic: str
    msgtype: str
    kind: str | None
    encoding: str
    frame_id: str
    size: tuple[int, int]
    count: int


def camera_of(topic: str) -> str:
    """The camera namespace of an image or camera_info topic (see the module docstring)."""
    parts = [p for p in topic.split("/") if p]
    out = []
    for p in parts:
        low = p.lower()
        tokens = re.split(r"[_\-]", low)
        if (
            any(w in low for w in _IMAGE_WORDS)
            or "ir" in tokens
            or _SENSOR.match(low)
            or low == "camera_info"
        ):
            break
        out.append(p)
    return "/" + "/".join(out)


def describe_topic(t: TopicInfo) -> str:
    short = "Image" if t.msgtype == IMAGE else "CompressedImage"
    return f"{t.topic} ({short} {t.encoding})"


def _color_score(t: TopicInfo) -> int:
    low = t.topic.lower()
    score = 4 if ("color" in low or "colour" in low or "rgb" in low) else 0
    if "infra" in low or "/ir" in low or "mono" in low or t.encoding.lower() == "mono8":
        score -= 4
    return score + (1 if t.msgtype == IMAGE else 0)


def _depth_score(t: TopicInfo, color: TopicInfo | None) -> int:
    low = t.topic.lower()
    score = 4 if any(w in low for w in ("aligned", "registered", "depth_to_rgb", "depth_to_color")) else 0
    if color is not None and t.frame_id == color.frame_id and (t.size == color.size or 0 in t.size):
        score += 2
    return score + (1 if t.msgtype == IMAGE else 0)


def _pick(cands: list[TopicInfo], scores: list[int], what: str, path: str) -> TopicInfo:
    """The best-scored candidate of one camera; refuses several cameras or a tie."""
    best = max(scores)
    top = [c for c, s in zip(cands, scores, strict=True) if s == best]
    cams = sorted({camera_of(c.topic) for c, s in zip(cands, scores, strict=True) if s >= 0})
    if len(top) > 1 or len(cams) > 1:
        listing = "; ".join(describe_topic(c) for c in cands)
        raise DatasetError(
            f"{path}: several {what} topics ({'cameras ' + ', '.join(cams) if len(cams) > 1 else 'ranked equal'}); "
            f"choose one with --{what}-topic: {listing}"
        )
    return top[0]


def choose_image(topics: list[TopicInfo], kind: str, given: str | None, path: str,
                 color: TopicInfo | None = None) -> TopicInfo | None:  # fmt: skip
    """The colour (``kind="color"``) or depth topic: ``given`` checked, else ranked; None when the
    bag has no topic of that kind (and none was asked for)."""
    flag = "color" if kind == "color" else "depth"
    if given is not None:
        found = next((t for t in topics if t.topic == given), None)
        if found is None:
            listing = "; ".join(describe_topic(t) for t in topics) or "none"
            raise DatasetError(
                f"{path}: --{flag}-topic {given}: no such image topic (image topics: {listing})"
            )
        if found.kind != kind:
            raise DatasetError(
                f"{path}: topic {given}: encoding '{found.encoding}' is not a {flag} encoding "
                "(colour: rgb8, bgr8, rgba8, bgra8, mono8, jpeg/png; depth: 16UC1, mono16, 32FC1, compressedDepth png)"
            )
        return found
    cands = [t for t in topics if t.kind == kind]
    if color is not None:
        cands = [t for t in cands if camera_of(t.topic) == camera_of(color.topic)]
    if not cands:
        return None
    scores = [_color_score(t) if kind == "color" else _depth_score(t, color) for t in cands]
    return _pick(cands, scores, flag, path)


def _common(a: str, b: str) -> int:
    n = 0
    for x, y in zip(a.strip("/").split("/"), b.strip("/").split("/"), strict=False):
        if x != y:
            break
        n += 1
    return n


def choose_info(info_topics: list[str], image_topic: str, given: str | None, path: str) -> str:
    """The camera_info topic of ``image_topic``: ``given`` checked, else the one sharing the longest
    namespace with it (within its camera)."""
    if given is not None:
        if given not in info_topics:
            raise DatasetError(
                f"{path}: --info-topic {given}: no sensor_msgs/CameraInfo topic of that name "
                f"(camera_info topics: {', '.join(info_topics) or 'none'})"
            )
        return given
    cam = camera_of(image_topic)
    need = len([p for p in cam.split("/") if p])
    cands = [t for t in info_topics if _common(t, image_topic) >= need and camera_of(t) == cam]
    if not cands:
        raise DatasetError(
            f"{path}: no sensor_msgs/CameraInfo topic for {image_topic} "
            f"(camera_info topics: {', '.join(info_topics) or 'none'}); choose one with --info-topic"
        )
    best = max(_common(t, image_topic) for t in cands)
    top = [t for t in cands if _common(t, image_topic) == best]
    if len(top) > 1:
        raise DatasetError(
            f"{path}: several camera_info topics fit {image_topic}: {', '.join(top)}; choose one with --info-topic"
        )
    return top[0]


def check_registered(path: str, color: TopicInfo, depth: TopicInfo, color_info: Any, depth_info: Any,
                     depth_info_topic: str | None) -> None:  # fmt: skip
    """Refuse a depth topic that is not on the colour topic's pixel grid (module docstring)."""
    hint = (
        "record the depth registered to colour (realsense2_camera: align_depth.enable:=true, "
        "topic .../aligned_depth_to_color/image_raw) or choose it with --depth-topic"
    )
    if re.search(r"/device_\d+/sensor_\d+/", depth.topic):
        hint = (
            "this is a librealsense recording (its depth is the depth sensor's own view); play it "
            "through the SDK, which aligns it: ppc camera-node --realsense --playback FILE.bag"
        )
    pre = f"{path}: depth topic {depth.topic} is not registered to colour topic {color.topic}"
    if 0 not in depth.size and 0 not in color.size and depth.size != color.size:
        raise DatasetError(
            f"{pre}: depth is {depth.size[0]}x{depth.size[1]}, colour {color.size[0]}x{color.size[1]}; {hint}"
        )
    if depth.frame_id and color.frame_id and depth.frame_id.lstrip("/") != color.frame_id.lstrip("/"):
        raise DatasetError(f"{pre}: depth frame_id '{depth.frame_id}', colour '{color.frame_id}'; {hint}")
    if depth_info is not None and color_info is not None:
        kd, kc = camera_matrix(depth_info), camera_matrix(color_info)
        sd = (int(depth_info.width), int(depth_info.height))
        sc = (int(color_info.width), int(color_info.height))
        if sd != sc or not np.allclose(kd, kc, rtol=1e-3, atol=1e-3):
            raise DatasetError(
                f"{pre}: its camera_info {depth_info_topic} has fx {kd[0]:.3f}, cx {kd[2]:.3f} "
                f"({sd[0]}x{sd[1]}), the colour's fx {kc[0]:.3f}, cx {kc[2]:.3f} ({sc[0]}x{sc[1]}); {hint}"
            )


def camera_matrix(info: Any) -> NDArray[np.float64]:
    """The 9 numbers of a CameraInfo's K (ROS 1 names it ``K``, ROS 2 ``k``)."""
    return np.asarray(info.K if hasattr(info, "K") else info.k, dtype=float).reshape(-1)


def image_topic_info(topic: str, msgtype: str, first: Any, count: int) -> TopicInfo:
    """A :class:`TopicInfo` from a topic's first (deserialised) message."""
    if msgtype == IMAGE:
        enc = str(first.encoding)
        size = (int(first.width), int(first.height))
    elif msgtype == COMPRESSED:
        enc, size = str(first.format), (0, 0)
    else:
        raise DatasetError(f"{topic}: {msgtype} is not an image message type")
    return TopicInfo(topic, msgtype, image_kind(msgtype, enc), enc, str(first.header.frame_id), size, count)
