"""Live RGB-D messages as perception frames, and the perception node's warm-up on such frames.

:func:`live_frame` turns an :class:`~pipeline.protocol.RGBDMessage` into the
:class:`~perception.frames.RGBDFrame` that perception takes: depth in metres (float32), the
message's colour, camera pose (None when unknown), stamp (the capture time, Unix s) and frame number.

Warm-up (:func:`warm_up_live`). Perception's kernels are numba functions, compiled on their first
call or loaded from numba's on-disk cache; that cache is keyed by each source file's time stamp,
so a fresh checkout or any edit of a perception module empties it. ``perception.warm.warm_up``
covers the kernels of a dataset's frames (an analytic scene, with and without its pose). A live
camera frame reaches more: colour, the wire's decoding, the robot's body removed at the joints.
Before either warm-up, compiled on the first live frame, the kernels took
17-32 s here (2 cores, load 2-3; the same frame takes 0.02 s afterwards), and that frame's
obstacle set carried the frame's capture stamp, so it reached the motion node 20-30 s old and was
refused as stale. The node therefore perceives, before it subscribes to frames and declares
itself ready, two frames that take every branch a live frame takes: perception.synthetic's paper
scene (five objects on a table) with the robot in view at :data:`Q_WARM`, rendered at 320x240 and
sent through the wire format like a camera frame, once with the camera pose unknown and once with
it given, both with the joints for the self-filter. Afterwards the first real frame of the
bundled RealSense recording took 0.02-0.03 s with no kernel compiled (checked by listing numba's cache
before and after). Cost: about 2 s with a warm cache (importing the renderer: open3d, trimesh), the
compile time once with a cold one. The warm-up uses its own Perceiver: the node's object ids and
table prior are untouched.
"""

from __future__ import annotations

import sys
import time
from typing import Any

import numpy as np

from pipeline.protocol import RGBDMessage

WARM_SIZE = (320, 240)  # px of the warm-up frames: the kernels' types do not depend on it
Q_WARM = np.radians([0.0, -40.0, 0.0, 70.0, 0.0, -50.0, 0.0])  # rad: the LWR4+ over the paper table


def live_frame(msg: RGBDMessage) -> Any:
    """The perception frame (``perception.frames.RGBDFrame``) of one RGB-D message."""
    from perception.frames import Intrinsics, RGBDFrame

    h, w = msg.depth.shape
    intr = Intrinsics(w, h, msg.fx, msg.fy, msg.cx, msg.cy, msg.depth_scale)
    return RGBDFrame(
        msg.depth_m(), intr, msg.color, msg.T_base_camera, msg.stamp, msg.frame, f"{msg.frame:06d}", "live"
    )


def warm_messages(robot: Any = None) -> list[RGBDMessage]:
    """The warm-up frames as they come off the wire: the paper scene (with ``robot`` at
    :data:`Q_WARM` when given) from across the table, pose unknown, then the same pose given."""
    from perception.frames import Intrinsics
    from perception.synthetic import REALSENSE_640, default_camera, paper_scene, render

    scene = paper_scene()
    if robot is not None:
        from perception.synthetic_arm import with_arm

        scene = with_arm(scene, robot, warm_joints(robot))
    w, h = WARM_SIZE
    k, i = w / REALSENSE_640.width, REALSENSE_640
    intr = Intrinsics(w, h, i.fx * k, i.fy * k, (i.cx + 0.5) * k - 0.5, (i.cy + 0.5) * k - 0.5, 1000.0)
    T = default_camera(scene)
    image = render(scene, intr, T)
    depth = np.round(image.depth * intr.depth_scale).astype(np.uint16)  # sensor units, as a camera sends
    out = []
    for n, pose in enumerate((None, T)):
        msg = RGBDMessage(image.color, depth, intr.fx, intr.fy, intr.cx, intr.cy, intr.depth_scale,
                          frame=n, stamp=time.time(), T_base_camera=pose)  # fmt: skip
        out.append(RGBDMessage.from_bytes(msg.to_bytes()))  # decoded as the node decodes a camera's
    return out


def warm_joints(robot: Any) -> np.ndarray:
    """:data:`Q_WARM` fitted to ``robot`` (its number of joints, within its limits), rad."""
    q = np.zeros(robot.nq)
    n = min(robot.nq, Q_WARM.size)
    q[:n] = Q_WARM[:n]
    return np.clip(q, robot.lower, robot.upper)


def warm_up_live(perceiver_config: Any, self_filter: Any) -> float:
    """Perceive the warm-up frames as the node perceives a live one (module docstring); seconds
    taken. A failure is reported, never fatal: the node then compiles on its first frame."""
    from perception.errors import PerceptionError
    from perception.perceive import Perceiver
    from perception.self_filter import perceive_filtered

    t0 = time.perf_counter()
    try:
        robot = self_filter.model() if self_filter is not None else None
        perceiver = Perceiver(perceiver_config)  # fresh: the node's tracks and table prior stay as they are
        for msg in warm_messages(robot):
            frame = live_frame(msg)
            if robot is not None:
                frame.joint_positions = dict(zip(robot.joint_names, map(float, warm_joints(robot))))
                frame.robot = self_filter.config.robot
            perceive_filtered(perceiver, frame, self_filter)
    except (PerceptionError, ImportError) as exc:  # no renderer, or perception refused the scene
        print(f"ppc perception-node: warm-up skipped ({exc}); the first frame will be slow",
              file=sys.stderr, flush=True)  # fmt: skip
    return time.perf_counter() - t0
