"""Warm-up: every numba kernel of perception compiled (or loaded from numba's disk cache) before
the first real frame is due, by perceiving a small analytic scene that takes the branches a real
frame takes.

A numba kernel is compiled on its first call for each argument type, or loaded from the cache
beside its source (keyed by the file's time stamp: a fresh checkout or an edit empties it);
loading the fit's dozen kernels alone costs ~0.1 s, compiling them tens of seconds. The scene
(:func:`warm_frame`, no renderer, no file: ~1 ms of numpy) is a table seen from 0.7 m at 45
degrees with depth noise, and on it a box, an L-shaped block (cut in two by the fit's search), a
can, a ball, a lamp-shade-like slab above the table, flying pixels along the silhouettes, specks
near an object (attached to it) and isolated ones (boxed as noise). It is perceived with the camera
pose given and with it unknown (the table frame estimated). ``tests/perception/test_warm.py``
checks that, afterwards, the bundled and shared real frames compile no kernel.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from perception.frames import Intrinsics, RGBDFrame

WARM_INTRINSICS = Intrinsics(240, 180, 200.0, 200.0, 119.5, 89.5, 1000.0)


def _camera() -> NDArray[np.float64]:
    """Camera pose in the base frame: at (0.1, -0.5, 0.7) looking at (0.5, 0, 0) (OpenCV axes)."""
    eye, target = np.array([0.1, -0.5, 0.7]), np.array([0.5, 0.0, 0.0])
    z = (target - eye) / np.linalg.norm(target - eye)
    x = np.cross(z, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    T = np.eye(4)
    T[:3, :3] = np.column_stack([x, np.cross(z, x), z])
    T[:3, 3] = eye
    return T


def _boxes_hit(
    o: NDArray[np.float64], d: NDArray[np.float64], lo: NDArray[np.float64], hi: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Ray parameter of the first hit of rays ``o + t d`` (n, 3) with the box [lo, hi], inf if none."""
    with np.errstate(divide="ignore", invalid="ignore"):
        t1, t2 = (lo - o) / d, (hi - o) / d
    near = np.nanmax(np.minimum(t1, t2), axis=1)
    far = np.nanmin(np.maximum(t1, t2), axis=1)
    return np.where((far >= near) & (near > 0), near, np.inf)


def warm_frame(pose_known: bool = True, seed: int = 0) -> RGBDFrame:
    """The warm-up frame (see the module docstring); depth float32 metres, deterministic."""
    intr = WARM_INTRINSICS
    T = _camera()
    v, u = np.mgrid[0 : intr.height, 0 : intr.width].astype(np.float64)
    rays_cam = np.stack([(u - intr.cx) / intr.fx, (v - intr.cy) / intr.fy, np.ones_like(u)], -1).reshape(
        -1, 3
    )
    d = rays_cam @ T[:3, :3].T  # base-frame directions; the camera-frame z of each is 1: t is depth
    o = np.broadcast_to(T[:3, 3], d.shape)
    with np.errstate(divide="ignore"):
        t = np.where(d[:, 2] < 0, -o[:, 2] / d[:, 2], np.inf)  # the table top, z = 0
    boxes = [  # (lowest corner, highest corner), metres
        ((0.45, -0.05, 0.0), (0.57, 0.05, 0.10)),  # a box
        ((0.30, 0.12, 0.0), (0.42, 0.16, 0.06)),  # an L: its long arm ...
        ((0.30, 0.16, 0.0), (0.34, 0.26, 0.06)),  # ... and its short one
        ((0.55, 0.15, 0.35), (0.75, 0.30, 0.37)),  # a slab above the table (a shelf, a shade)
    ]
    for lo, hi in boxes:
        t = np.minimum(t, _boxes_hit(o, d, np.array(lo), np.array(hi)))
    # a can (vertical cylinder r 3.5 cm, 12 cm high at (0.62, -0.12)) and a ball (r 4 cm at (0.38, -0.1))
    c, r = np.array([0.62, -0.12]), 0.035
    oc = o[:, :2] - c
    a, b, cc = (d[:, :2] ** 2).sum(1), 2 * (oc * d[:, :2]).sum(1), (oc**2).sum(1) - r * r
    disc = b * b - 4 * a * cc
    with np.errstate(invalid="ignore"):
        tc = (-b - np.sqrt(disc)) / (2 * a)
    zc = o[:, 2] + tc * d[:, 2]
    t = np.where((disc > 0) & (zc > 0) & (zc < 0.12) & (tc < t), tc, t)
    with np.errstate(divide="ignore"):
        tt = (0.12 - o[:, 2]) / d[:, 2]  # the can's lid
    lid = np.linalg.norm(o[:, :2] + tt[:, None] * d[:, :2] - c, axis=1) < r
    t = np.where(lid & (tt > 0) & (tt < t), tt, t)
    s, rs = np.array([0.38, -0.10, 0.04]), 0.04
    os_ = o - s
    b, cc = (os_ * d).sum(1), (os_**2).sum(1) - rs * rs
    a = (d**2).sum(1)
    disc = b * b - a * cc
    with np.errstate(invalid="ignore"):
        ts = (-b - np.sqrt(disc)) / a
    t = np.where((disc > 0) & (ts > 0) & (ts < t), ts, t)
    depth = np.where(np.isfinite(t) & (t < 3.0), t, 0.0).reshape(intr.height, intr.width)
    rng = np.random.default_rng(seed)
    depth += rng.normal(0.0, 0.0015, depth.shape) * (depth > 0)  # axial noise, ~1.5 mm at 0.8 m
    # flying pixels: the pixel right of a depth edge takes the mean of its neighbours
    edge = np.abs(np.diff(depth, axis=1)) > 0.05
    i, j = np.nonzero(edge[:, :-1])
    depth[i, j + 1] = 0.5 * (depth[i, j] + depth[i, np.minimum(j + 2, intr.width - 1)])
    # specks: a 2x2 a few millimetres off the box's top (joins it), three isolated ones in the air
    depth[60:62, 118:120] -= 0.004
    for (pi, pj), dz in zip(((30, 30), (150, 40), (120, 200)), (0.05, 0.08, 0.06)):
        depth[pi : pi + 2, pj : pj + 2] -= dz
    depth[:4, :] = 0.0  # a band of dropout
    return RGBDFrame(
        depth.astype(np.float32), intr, None, T if pose_known else None, name="warm-up", source="warm-up"
    )


def warm_up() -> None:
    """Compile (or load from the cache) every numba kernel of perception for the argument types a
    real frame gives them: :func:`warm_frame` perceived with and without its pose, then checked as
    the tools check a result."""
    from perception.perceive import Perceiver
    from perception.result import containment, verify_coverage
    from perception.table_region import ABOVE, table_region

    for pose_known in (True, False):
        result = Perceiver().perceive(warm_frame(pose_known))
        containment(result)
        verify_coverage(result)
    sides = np.ones((8, 8), dtype=np.uint8)  # two patches of the plane, one surface: the joining
    sides[:, 3:5] = ABOVE  # (a bin's floor around its heap; the warm-up frame has one patch)
    table_region(sides, np.ones((8, 8), dtype=np.float32), np.ones((8, 8), dtype=bool), 1)
