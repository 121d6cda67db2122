"""Depth image -> organised point cloud (camera frame), computed only where it is needed.

The cloud stays organised (one point per pixel of the processing grid) so that the table and the
objects can be found with image operations on the pixel grid, which is far cheaper than on an
unorganised cloud. A camera-frame point is ``z * (fu[col], fv[row], 1)`` with per-column and per-row
ray factors (:func:`rays`), so the stages read depths and rays and build points only for the pixels
they use (a sample for the table, the objects' pixels); :func:`backproject` builds the whole grid for
display.

:func:`keep_freed_memory` tunes the C allocator once per process: a frame's stages allocate
image-sized arrays (megabytes each) that glibc by default returns to the system when freed and
maps afresh on the next frame, so every frame pays a page fault per 4 kB page it writes; on a
virtual machine that was most of the cost of the pixel kernels (a 3.7 MB array: 2.4 ms of
faults against 0.1 ms of work).

**Threads.** No kernel here is a numba parallel one: the classification and the fit share out
their work on the process's thread pool (perception.classify, perception.pool). As numba parallel
kernels (``prange``) the per-pixel passes were slower or no faster on this 2-core machine (a
launch costs 60-80 us on ``workqueue``, the outlined loops lose optimisations: the footprint split
4x slower; OpenMP spin-waits; ``workqueue`` woke both workers onto one core for streaks of calls).
"""

from __future__ import annotations

import ctypes
import sys
from functools import cache, lru_cache

import numba
import numpy as np
from numpy.typing import NDArray

from perception.frames import Intrinsics


@cache
def keep_freed_memory() -> bool:
    """Keep freed memory in the process's heap for reuse (glibc ``mallopt``: no trimming, no
    separate mapping below 256 MB), once per process; the heap then stays at its peak (tens of
    megabytes for perception). Returns whether it applied (False off glibc: nothing changes)."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL("libc.so.6")
        m_trim_threshold, m_mmap_threshold = -1, -3  # glibc's malloc.h
        return bool(libc.mallopt(m_trim_threshold, 1 << 28) and libc.mallopt(m_mmap_threshold, 1 << 28))
    except (OSError, AttributeError):  # not glibc (musl): its allocator behaves otherwise
        return False


@lru_cache(maxsize=8)
def _rays(
    width: int, height: int, fx: float, fy: float, cx: float, cy: float, stride: int
) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
    u = (np.arange(0, width, stride, dtype=np.float32) - np.float32(cx)) / np.float32(fx)
    v = (np.arange(0, height, stride, dtype=np.float32) - np.float32(cy)) / np.float32(fy)
    u.setflags(write=False)
    v.setflags(write=False)
    return u, v


def rays(intr: Intrinsics, stride: int = 1) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
    """Per-column x/z factors ``fu`` (w,) and per-row y/z factors ``fv`` (h,) of the processing grid
    (every ``stride``-th pixel); cached, they only depend on the camera."""
    return _rays(intr.width, intr.height, intr.fx, intr.fy, intr.cx, intr.cy, int(stride))


def grid_depth(depth: NDArray[np.floating], stride: int = 1) -> NDArray[np.float32]:
    """The depth image (metres) on the processing grid (every ``stride``-th pixel), as a C-contiguous
    float32 array (a copy only when needed; the kernels are compiled for that layout)."""
    d = depth[::stride, ::stride] if stride > 1 else depth
    return np.ascontiguousarray(d, dtype=np.float32)


@numba.njit(cache=True, nogil=True)
def _valid_mask(z: NDArray[np.float32], lo: np.float32, hi: np.float32) -> NDArray[np.bool_]:
    out = np.empty(z.shape, dtype=np.bool_)
    zf, of = z.reshape(-1), out.reshape(-1)
    for p in range(len(zf)):
        of[p] = (zf[p] >= lo) & (zf[p] <= hi)
    return out


def valid_mask(z: NDArray[np.float32], min_depth: float, max_depth: float) -> NDArray[np.bool_]:
    """Pixels with a reading in ``[min_depth, max_depth]`` metres (0 and NaN are invalid); one
    compiled pass for a C-contiguous float32 grid (numpy's two comparisons and their ``&`` make
    three image-sized passes)."""
    lo, hi = np.float32(min_depth), np.float32(max_depth)
    if z.dtype == np.float32 and z.flags.c_contiguous:
        mask: NDArray[np.bool_] = _valid_mask(z, lo, hi)
        return mask
    return (z >= lo) & (z <= hi)


def backproject(z: NDArray[np.float32], intr: Intrinsics, stride: int = 1) -> NDArray[np.float32]:
    """Organised points (h, w, 3) in the camera frame (metres, x right, y down, z forward) of the
    grid depth ``z`` (h, w); invalid pixels keep whatever ``z`` holds (mask them with valid_mask)."""
    fu, fv = rays(intr, stride)
    h, w = z.shape
    out = np.empty((h, w, 3), dtype=np.float32)
    np.multiply(z, fu[None, :w], out=out[..., 0])
    np.multiply(z, fv[:h, None], out=out[..., 1])
    out[..., 2] = z
    return out


def pixel_points(
    z: NDArray[np.float32], rows: NDArray[np.intp], cols: NDArray[np.intp], intr: Intrinsics, stride: int = 1
) -> NDArray[np.float32]:
    """Camera-frame points (k, 3) of selected grid pixels only (cheaper than the whole grid)."""
    fu, fv = rays(intr, stride)
    d = z[rows, cols]
    return np.stack([d * fu[cols], d * fv[rows], d], axis=-1)


def sample_points(
    z: NDArray[np.float32], valid: NDArray[np.bool_], intr: Intrinsics, stride: int, step: int
) -> NDArray[np.float32]:
    """Camera-frame points (k, 3) of the valid pixels on every ``step``-th row and column of the grid."""
    rows, cols = np.nonzero(valid[::step, ::step])
    return pixel_points(z, rows * step, cols * step, intr, stride)


@numba.njit(cache=True, nogil=True)
def _flat_points(
    z: NDArray[np.float32],
    flat: NDArray[np.intp],
    fu: NDArray[np.float32],
    fv: NDArray[np.float32],
    R: NDArray[np.float64],
    t: NDArray[np.float64],
    out: NDArray[np.float32],
) -> NDArray[np.float32]:
    w = z.shape[1]
    zf = z.reshape(-1)
    # the matrix in scalars: read once, not per point (a third faster)
    r00, r01, r02, r10, r11, r12 = R[0, 0], R[0, 1], R[0, 2], R[1, 0], R[1, 1], R[1, 2]
    r20, r21, r22, t0, t1, t2 = R[2, 0], R[2, 1], R[2, 2], t[0], t[1], t[2]
    for k in range(len(flat)):
        p = flat[k]
        i = p // w  # (measured: faster here than a float reciprocal, the loads dominate)
        j = p - i * w
        d = np.float64(zf[p])
        x = d * fu[j]
        y = d * fv[i]
        out[k, 0] = r00 * x + r01 * y + r02 * d + t0
        out[k, 1] = r10 * x + r11 * y + r12 * d + t1
        out[k, 2] = r20 * x + r21 * y + r22 * d + t2
    return out


def flat_points(
    z: NDArray[np.float32],
    flat: NDArray[np.intp],
    intr: Intrinsics,
    stride: int,
    T: NDArray[np.float64] | None = None,
    out: NDArray[np.float32] | None = None,
) -> NDArray[np.float32]:
    """Points (k, 3) float32 of the grid pixels with flat indices ``flat`` (row-major), in the frame
    ``T`` maps the camera frame to (4x4; None: camera frame), in one pass without building the grid;
    written to ``out`` (k, 3) when given (a C-contiguous slice of a larger array: no copy)."""
    fu, fv = rays(intr, stride)
    T = np.eye(4) if T is None else np.asarray(T, dtype=np.float64)
    if out is None:
        out = np.empty((len(flat), 3), dtype=np.float32)
    elif out.shape != (len(flat), 3) or out.dtype != np.float32 or not out.flags.c_contiguous:
        raise ValueError(f"flat_points: out must be C-contiguous float32 ({len(flat)}, 3), got {out.shape}")
    return _flat_points(
        z,
        np.asarray(flat, dtype=np.intp),
        fu,
        fv,
        np.ascontiguousarray(T[:3, :3]),
        np.ascontiguousarray(T[:3, 3]),
        out,
    )


@numba.njit(cache=True, nogil=True)
def _seen_through(
    points: NDArray[np.float64],
    R: NDArray[np.float64],
    t: NDArray[np.float64],
    fx: float,
    fy: float,
    cx: float,
    cy: float,
    stride: int,
    z: NDArray[np.float32],
    valid: NDArray[np.bool_],
    tol_abs: float,
    tol_rel: float,
) -> NDArray[np.bool_]:
    h, w = z.shape
    out = np.zeros(len(points), dtype=np.bool_)
    for k in range(len(points)):
        x = R[0, 0] * points[k, 0] + R[0, 1] * points[k, 1] + R[0, 2] * points[k, 2] + t[0]
        y = R[1, 0] * points[k, 0] + R[1, 1] * points[k, 1] + R[1, 2] * points[k, 2] + t[1]
        d = R[2, 0] * points[k, 0] + R[2, 1] * points[k, 1] + R[2, 2] * points[k, 2] + t[2]
        if not d > 1e-3:
            continue
        col = np.rint((fx * x / d + cx) / stride)
        row = np.rint((fy * y / d + cy) / stride)
        if not (0 <= col < w and 0 <= row < h):
            continue
        i, j = int(row), int(col)
        out[k] = valid[i, j] and z[i, j] > d - (tol_abs + tol_rel * d)
    return out


def seen_through(
    points: NDArray[np.floating],
    T_camera_frame: NDArray[np.float64],
    intr: Intrinsics,
    stride: int,
    z: NDArray[np.float32],
    valid: NDArray[np.bool_],
    tol_abs: float = 0.005,
    tol_rel: float = 0.01,
) -> NDArray[np.bool_]:
    """Which points (k, 3) (in the frame ``T_camera_frame`` maps to the camera frame) the camera saw
    through or saw: in view, with a valid grid depth ``z`` at their pixel beyond them or on them
    within ``tol_abs + tol_rel * depth`` metres. Out of view or without a reading: False (unknown)."""
    T = np.asarray(T_camera_frame, dtype=np.float64)
    return _seen_through(
        np.ascontiguousarray(points, dtype=np.float64),
        np.ascontiguousarray(T[:3, :3]),
        np.ascontiguousarray(T[:3, 3]),
        float(intr.fx),
        float(intr.fy),
        float(intr.cx),
        float(intr.cy),
        int(stride),
        z,
        valid,
        float(tol_abs),
        float(tol_rel),
    )
