"""Input sanity checks that warn rather than refuse: intrinsics that do not look like a depth
camera's for this image, and a support plane that disagrees with the given camera pose.

Wrong intrinsics do not stop perception (a plane back-projects to a plane whatever the focal
length) but they scale and shear every obstacle; the checks catch the common mistakes: a camera
file of another resolution (principal point far from the image centre), focal lengths halved or
multiplied (fields of view outside what RGB-D cameras have: about 55-90 deg horizontally, 40-65
deg vertically), non-square pixels. With a pose given, the support plane's normal should be the
base z axis; a tilt of more than ``MAX_TILT_DEG`` means the pose or the intrinsics are wrong.

Also the checks that refuse (:func:`check_frame`: array shapes, a rigid pose) and the base frame used
when there is neither a pose nor a table (:func:`upright_camera`).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from perception.errors import FrameError
from perception.frames import Intrinsics, RGBDFrame

HFOV_DEG = (40.0, 100.0)  # horizontal field of view accepted without a warning
VFOV_DEG = (30.0, 70.0)  # vertical
MAX_ASPECT = 0.1  # |fx / fy - 1| at most this
MAX_CENTRE_OFFSET = 0.15  # principal point within this fraction of the size from the image centre
MAX_TILT_DEG = 10.0


def intrinsics_warnings(intr: Intrinsics, where: str) -> list[str]:
    """Warnings (possibly none) about intrinsics that look wrong for their image size."""
    out = []
    hfov = math.degrees(2.0 * math.atan(intr.width / (2.0 * intr.fx)))
    vfov = math.degrees(2.0 * math.atan(intr.height / (2.0 * intr.fy)))
    if not (HFOV_DEG[0] <= hfov <= HFOV_DEG[1] and VFOV_DEG[0] <= vfov <= VFOV_DEG[1]):
        out.append(
            f"{where}: intrinsics give a {hfov:.0f} x {vfov:.0f} deg field of view for {intr.width}x{intr.height} "
            f"(fx {intr.fx:g}, fy {intr.fy:g}); RGB-D cameras have about 55-90 x 40-65 deg: check the focal lengths"
        )
    if abs(intr.fx / intr.fy - 1.0) > MAX_ASPECT:
        out.append(f"{where}: fx {intr.fx:g} and fy {intr.fy:g} differ by more than {MAX_ASPECT:.0%}")
    dx = abs(intr.cx - (intr.width - 1) / 2.0) / intr.width
    dy = abs(intr.cy - (intr.height - 1) / 2.0) / intr.height
    if dx > MAX_CENTRE_OFFSET or dy > MAX_CENTRE_OFFSET:
        out.append(
            f"{where}: principal point ({intr.cx:g}, {intr.cy:g}) is far from the centre of the "
            f"{intr.width}x{intr.height} image: intrinsics of another resolution?"
        )
    return out


def pose_tilt_warning(
    normal_camera: NDArray[np.float64], T_base_camera: NDArray[np.float64], where: str
) -> list[str]:
    """A warning when the support plane (unit normal, camera frame) is tilted from the base z axis."""
    up = np.asarray(T_base_camera, float)[:3, :3] @ np.asarray(normal_camera, float)
    tilt = math.degrees(math.acos(max(-1.0, min(1.0, float(up[2])))))
    if tilt > MAX_TILT_DEG:
        return [
            f"{where}: the support plane is {tilt:.0f} deg from the base z axis of the given camera pose "
            "(the pose or the intrinsics are wrong, or the surface is not level)"
        ]
    return []


def check_frame(frame: RGBDFrame) -> NDArray[np.float64] | None:
    """Check the frame's arrays; returns its camera pose as an exactly orthonormal rigid transform
    (the nearest rotation to one valid within 1e-4, as the dataset readers accept) or None."""
    where = frame.source or f"frame {frame.index}"
    d = frame.depth
    if not isinstance(d, np.ndarray) or d.ndim != 2:
        raise FrameError(f"{where}: depth must be a 2-D array, got {getattr(d, 'shape', type(d))}")
    intr = frame.intrinsics
    if d.shape != (intr.height, intr.width):
        raise FrameError(
            f"{where}: depth is {d.shape[1]}x{d.shape[0]} but the intrinsics say {intr.width}x{intr.height}"
        )
    if frame.color is not None and frame.color.shape[:2] != d.shape:
        raise FrameError(
            f"{where}: colour is {frame.color.shape[1]}x{frame.color.shape[0]}, depth {d.shape[1]}x{d.shape[0]}"
        )
    if frame.T_base_camera is None:
        return None
    T = np.array(frame.T_base_camera, dtype=float)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise FrameError(f"{where}: T_base_camera must be a finite 4x4 matrix, got shape {T.shape}")
    R = T[:3, :3]
    if (
        not np.allclose(R.T @ R, np.eye(3), atol=1e-4)
        or np.linalg.det(R) < 0
        or not np.allclose(T[3], [0, 0, 0, 1])
    ):
        raise FrameError(f"{where}: T_base_camera is not a rigid transform")
    u, _, vt = np.linalg.svd(R)
    T[:3, :3] = u @ vt  # the obstacles' rotations are products of this: keep them orthonormal
    return T


def upright_camera() -> NDArray[np.float64]:
    """``T_base_camera`` when there is neither a pose nor a table: the base frame at the camera,
    x along the camera's x, z up the image (-y), y forward along the optical axis."""
    T = np.eye(4)
    T[:3, :3] = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])
    return T
