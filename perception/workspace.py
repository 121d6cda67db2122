"""The safety contract's bookkeeping: the workspace box, each depth point's class, the coverage.

**Contract** (docs/perception.md): every valid depth point inside the workspace (a box in the
robot base frame) that is not on the support surface (within ``support_tolerance`` of its plane,
over its visible rectangle grown by ``support_margin``) and not on the robot's body lies inside an
obstacle; the only other points left out are isolated noise (a depth-connected component of fewer
than ``noise_pixels`` pixels spanning at most ``noise_extent``), counted.

:func:`classify` gives every processing-grid pixel one class in one pass (a numba kernel: the
point is built from its depth and ray, moved to the base and the table frame, and tested):

    INVALID   no depth reading in range
    OUTSIDE   outside the workspace box
    SUPPORT   on the support surface (exempt by the contract)
    BAND      on the support surface but more than BAND_LOW above its plane: exempt too, unless it
              touches an object (the bottom rim of every object), which then takes it in
    SLAB      below the surface and inside the table slab (covered by the table obstacle)
    CANDIDATE everything else: must end inside an object obstacle
    GRAZING   a candidate seen nearly edge-on (a "flying pixel"): segmented on its own

The later stages mark ROBOT (self-filter), NOISE and OBJECT (fitted, covered by construction).
:func:`classify_segments` (no self-filter to apply) also labels the CANDIDATE pixels and lists the
GRAZING and BAND pixels in one sweep of the codes, so that the segmentation (perception.clusters)
never sweeps the image again: the labels are those :func:`perception.segment.segment` gives.
:class:`Coverage` holds the counts reported per frame.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numba
import numpy as np
from numpy.typing import NDArray

from motion.validation import number
from perception.cloud import PARALLEL
from perception.errors import ConfigError
from perception.segment import Segments, label_row, resolve

INVALID, OUTSIDE, SUPPORT, SLAB, CANDIDATE, GRAZING, ROBOT, NOISE, OBJECT, BAND = range(10)
BAND_LOW = 0.004  # m: support points higher than this above the plane are BAND (see classify)
# grids this large are classified on every numba thread (perception.cloud: Threads); smaller ones
# serially: at 640x480 the launch and the outlined loop cost what the second thread saves
PARALLEL_PIXELS = 500_000

REACH = 0.9  # m: the LWR4+ reaches 0.878 m (0.4 + 0.39 + 0.078 + 0.01) from its shoulder ...
SHOULDER = 0.31  # ... which is this high above its base


@dataclass(frozen=True)
class Workspace:
    """An axis-aligned box in the robot base frame (metres): ``lo`` <= p <= ``hi``."""

    lo: tuple[float, float, float]
    hi: tuple[float, float, float]

    def __post_init__(self) -> None:
        for k in range(3):
            lo = number(f"workspace.lo[{k}]", self.lo[k], ConfigError)
            hi = number(f"workspace.hi[{k}]", self.hi[k], ConfigError)
            if not hi > lo:
                raise ConfigError(f"workspace: max {hi:g} must exceed min {lo:g} on axis {'xyz'[k]}")

    @classmethod
    def reach(cls, reach: float = REACH, shoulder: float = SHOULDER) -> Workspace:
        """The box around the arm's reach about its base at the origin (the default)."""
        return cls((-reach, -reach, shoulder - reach), (reach, reach, shoulder + reach))

    @classmethod
    def everything(cls) -> Workspace:
        """Every point the camera sees (the fallback without a pose or a table)."""
        big = 1e6
        return cls((-big, -big, -big), (big, big, big))

    def to_list(self) -> list[float]:
        return [*self.lo, *self.hi]


@numba.njit(cache=True, nogil=True, inline="always")
def pixel_code(
    b0: float,
    b1: float,
    b2: float,
    tx: float,
    ty: float,
    tz: float,
    box: NDArray[np.float64],
    has_table: bool,
    tol: float,
    band: float,
    rect: NDArray[np.float64],
    slab: NDArray[np.float64],
) -> np.uint8:
    """The class of a valid point from its base (b) and table (t) frame coordinates (the rules of
    :func:`classify`, also used per full-resolution pixel by :mod:`perception.full_res`)."""
    inbox = (b0 >= box[0]) & (b0 <= box[3]) & (b1 >= box[1]) & (b1 <= box[4])
    inbox = inbox & (b2 >= box[2]) & (b2 <= box[5])
    dx, dy = tx - rect[0], ty - rect[1]
    u = dx * rect[2] + dy * rect[3]
    v = -dx * rect[3] + dy * rect[2]
    below = tz < -tol
    near = (tz <= tol) & (abs(u) <= rect[4]) & (abs(v) <= rect[5])
    # support and slab points pass the slab's own test (margin: float32 depths, later checks), so
    # that every one of them is inside the table obstacle
    ex, ey = tx - slab[0], ty - slab[1]
    qa = (ex * slab[3] + ey * slab[4]) * slab[5]
    qb = (-ex * slab[4] + ey * slab[3]) * slab[6]
    qc = (tz - slab[2]) * slab[7]
    qa, qb, qc = qa * qa, qb * qb, qc * qc
    in_slab = qa * qa + qb * qb + qc * qc <= 1.0 - 1e-6
    code = np.uint8(4)  # CANDIDATE
    if has_table & (below | near) & in_slab:
        code = np.uint8(3) if below else (np.uint8(9) if tz > band else np.uint8(2))  # SLAB BAND SUPPORT
    if not inbox:
        code = np.uint8(1)  # OUTSIDE
    return code


@numba.njit(cache=True, nogil=True, inline="always")  # long: one row of _classify, every test inlined
def _classify_row(
    i: int,
    z: NDArray[np.float32],
    valid: NDArray[np.bool_],
    out: NDArray[np.uint8],
    cols: NDArray[np.float64],
    M: NDArray[np.float64],
    fv: NDArray[np.float32],
    box: NDArray[np.float64],
    has_table: bool,
    tol: float,
    band: float,
    rect: NDArray[np.float64],
    slab: NDArray[np.float64],
    foot_u: float,
    foot_v: float,
    max_tan: float,
    no: tuple[NDArray[np.float32], NDArray[np.bool_], NDArray[np.float32], NDArray[np.bool_]],
) -> None:
    """Row ``i`` of :func:`_classify` (reads its own and its neighbours' inputs, writes its own
    output row only); ``cols``: the column terms (6, w), ``no``: rows without neighbours."""
    h, w = z.shape
    c0, c1, c2, c3, c4, c5 = cols[0], cols[1], cols[2], cols[3], cols[4], cols[5]
    r0, r1, r2 = M[0, 1] * fv[i] + M[0, 2], M[1, 1] * fv[i] + M[1, 2], M[2, 1] * fv[i] + M[2, 2]
    r3, r4, r5 = M[3, 1] * fv[i] + M[3, 2], M[4, 1] * fv[i] + M[4, 2], M[5, 1] * fv[i] + M[5, 2]
    zi, vi, oi = z[i], valid[i], out[i]
    for j in range(w):  # every test computed, then one choice: no branch on the data
        d = np.float64(zi[j])
        b0 = d * (c0[j] + r0) + M[0, 3]
        b1 = d * (c1[j] + r1) + M[1, 3]
        b2 = d * (c2[j] + r2) + M[2, 3]
        tx = d * (c3[j] + r3) + M[3, 3]
        ty = d * (c4[j] + r4) + M[4, 3]
        tz = d * (c5[j] + r5) + M[5, 3]
        code = pixel_code(b0, b1, b2, tx, ty, tz, box, has_table, tol, band, rect, slab)
        if not vi[j]:
            code = np.uint8(0)  # INVALID
        oi[j] = code
    if max_tan > 0:  # the candidates seen edge-on: GRAZING
        # the column neighbours' rows (none on the first and last rows: never valid there)
        up, vu, down, vd = (z[i - 1], valid[i - 1], z[i + 1], valid[i + 1]) if 0 < i < h - 1 else no
        for j in range(1, w - 1):  # every test computed, then one choice: no branch on the data
            zc = zi[j]
            edge = vi[j - 1] & vi[j + 1] & (abs(zi[j + 1] - zi[j - 1]) > max_tan * (zc * foot_u))
            edge |= vu[j] & vd[j] & (abs(down[j] - up[j]) > max_tan * (zc * foot_v))
            c = oi[j]
            oi[j] = np.uint8(5) if (c == 4) & edge else c
        for j in (0, w - 1):  # the first and last columns: the column test only
            if oi[j] == 4 and vu[j] and vd[j] and abs(down[j] - up[j]) > max_tan * (zi[j] * foot_v):
                oi[j] = 5


@numba.njit(cache=True, nogil=True)
def _classify_setup(
    z: NDArray[np.float32], fu: NDArray[np.float32], T_bc: NDArray[np.float64], T_tc: NDArray[np.float64]
) -> tuple[
    NDArray[np.uint8],
    tuple[NDArray[np.float32], NDArray[np.bool_], NDArray[np.float32], NDArray[np.bool_]],
    NDArray[np.float64],
    NDArray[np.float64],
]:
    """Both classification kernels' set-up: output, "no column neighbours" and per-column terms (a
    point is d * (fu[j], fv[i], 1): each coordinate is d * (col[j] + row[i]) + t; 6 rows: base
    x y z, table x y z)."""
    w = z.shape[1]
    out = np.empty(z.shape, dtype=np.uint8)  # every pixel written
    no = (z[0], np.zeros(w, dtype=np.bool_), z[0], np.zeros(w, dtype=np.bool_))
    M = np.empty((6, 4))
    M[:3] = T_bc[:3]
    M[3:] = T_tc[:3]
    col = np.empty((6, w))
    for r in range(6):
        for j in range(w):
            col[r, j] = M[r, 0] * fu[j]
    return out, no, M, col


@numba.njit(cache=True, nogil=True, parallel=True)
def _classify(
    z: NDArray[np.float32],
    valid: NDArray[np.bool_],
    fu: NDArray[np.float32],
    fv: NDArray[np.float32],
    T_bc: NDArray[np.float64],
    box: NDArray[np.float64],
    has_table: bool,
    T_tc: NDArray[np.float64],
    tol: float,
    band: float,
    rect: NDArray[np.float64],
    slab: NDArray[np.float64],
    foot_u: float,
    foot_v: float,
    max_tan: float,
) -> NDArray[np.uint8]:
    """Kernel of :func:`classify` (numba, one pass over the pixels: long by design). ``rect``:
    centre x, y, cos, sin of the yaw, half x, y (grown);
    ``slab``: centre x, y, z, cos, sin of its yaw, 1/a, 1/b, 1/c (semi-axes, m = 2), table frame."""
    out, no, M, col = _classify_setup(z, fu, T_bc, T_tc)
    for i in numba.prange(z.shape[0]):  # rows on every thread (each row writes its own only)
        _classify_row(
            i, z, valid, out, col, M, fv, box, has_table, tol, band, rect, slab, foot_u, foot_v, max_tan, no
        )
    return out


@numba.njit(cache=True, nogil=True)
def _classify_serial(
    z: NDArray[np.float32],
    valid: NDArray[np.bool_],
    fu: NDArray[np.float32],
    fv: NDArray[np.float32],
    T_bc: NDArray[np.float64],
    box: NDArray[np.float64],
    has_table: bool,
    T_tc: NDArray[np.float64],
    tol: float,
    band: float,
    rect: NDArray[np.float64],
    slab: NDArray[np.float64],
    foot_u: float,
    foot_v: float,
    max_tan: float,
) -> NDArray[np.uint8]:
    """:func:`_classify` on one thread (a smaller image: no thread launch, measured cheaper)."""
    out, no, M, col = _classify_setup(z, fu, T_bc, T_tc)
    for i in range(z.shape[0]):
        _classify_row(
            i, z, valid, out, col, M, fv, box, has_table, tol, band, rect, slab, foot_u, foot_v, max_tan, no
        )
    return out


@numba.njit(cache=True, nogil=True)
def _segments(
    codes: NDArray[np.uint8], z: NDArray[np.float32], jump_abs: float, jump_rel: float
) -> tuple[
    tuple[NDArray[np.int32], NDArray[np.int64], NDArray[np.intp], NDArray[np.intp]],
    NDArray[np.int64],
    NDArray[np.int64],
]:
    """Kernel of :func:`classify_segments` after the classification: one sweep of the codes
    labelling the CANDIDATE pixels row by row (perception.segment.label_row) and listing the
    GRAZING and BAND pixels on the way."""
    h, w = codes.shape
    n = h * w  # the labelling's buffers (only the used part is touched)
    labels = np.zeros(n, dtype=np.int32)
    parent = np.empty(n + 1, dtype=np.int32)
    parent[0] = 0
    sizes = np.empty(n + 1, dtype=np.int64)  # pixels per provisional label
    flat = np.empty(n, dtype=np.int64)
    lists = np.empty((2, n), dtype=np.int64)  # GRAZING, BAND
    n_lists = np.zeros(2, dtype=np.int64)
    n_prov = n_mask = 0
    for i in range(h):
        n_prov, n_mask = label_row(
            codes,
            4,
            z,
            labels,
            parent,
            sizes,
            i,
            jump_abs,
            jump_rel,
            n_prov,
            flat,
            n_mask,
            lists,
            n_lists,
            (5, 9),
        )
    segs = resolve(labels, parent, sizes, n_prov, flat, n_mask, h, w)
    return segs, lists[0, : n_lists[0]], lists[1, : n_lists[1]]


def classify(
    z: NDArray[np.float32],
    valid: NDArray[np.bool_],
    fu: NDArray[np.float32],
    fv: NDArray[np.float32],
    T_base_camera: NDArray[np.float64],
    workspace: Workspace,
    table: Any | None,
    tolerance: float,
    margin: float,
    grazing: tuple[float, float, float],
) -> NDArray[np.uint8]:
    """Class (h, w) uint8 of every grid pixel (see the module docstring). ``table``: a
    :class:`perception.table.Table` (None: no support, every workspace point is a candidate);
    ``grazing``: (foot_u, foot_v, max_tan) of the edge-on test (:func:`perception.segment.object_mask`)."""
    box, T_tc, rect, slab = table_terms(workspace, table, margin)
    args = (
        z,
        valid,
        fu,
        fv,
        np.ascontiguousarray(T_base_camera, dtype=np.float64),
        box,
        table is not None,
        T_tc,
        float(tolerance),
        BAND_LOW,
        rect,
        slab,
        float(grazing[0]),
        float(grazing[1]),
        float(grazing[2]),
    )
    with PARALLEL:  # a parallel kernel (perception.cloud: Threads)
        if z.size >= PARALLEL_PIXELS:
            codes: NDArray[np.uint8] = _classify(*args)
        else:
            codes = _classify_serial(*args)
            if not _classify.signatures:  # compiled (or loaded) with its twin: at warm-up, not mid-run
                _classify(*args)
    return codes


@dataclass
class Labelled:
    """What :func:`classify_segments` finds besides the classes: the depth-connected components
    of the CANDIDATE pixels (as :func:`perception.segment.segment` labels them) and the flat
    indices, in raster order, of the GRAZING and the BAND pixels."""

    segments: Segments
    grazing: NDArray[np.int64]
    band: NDArray[np.int64]


def classify_segments(
    z: NDArray[np.float32],
    valid: NDArray[np.bool_],
    fu: NDArray[np.float32],
    fv: NDArray[np.float32],
    T_base_camera: NDArray[np.float64],
    workspace: Workspace,
    table: Any | None,
    tolerance: float,
    margin: float,
    grazing: tuple[float, float, float],
    jump: tuple[float, float],
) -> tuple[NDArray[np.uint8], Labelled]:
    """:func:`classify`, the CANDIDATE pixels labelled in the same pass (depth jump ``jump``:
    ``jump_abs``, ``jump_rel`` of :class:`perception.segment.SegmentConfig`), the GRAZING pixels
    and the BAND pixels listed, those of them next to a CANDIDATE apart (the only band pixels
    that can seed the growth, :func:`perception.grow.grow`): the same labels as ``segment(codes == CANDIDATE, z,
    config)``, without sweeping the image again (valid only while no code changes: the
    self-filter relabels)."""
    codes = classify(z, valid, fu, fv, T_base_camera, workspace, table, tolerance, margin, grazing)
    segs, loose, band = _segments(codes, z, float(jump[0]), float(jump[1]))
    return codes, Labelled(Segments(*segs), loose, band)


def table_terms(
    workspace: Workspace, table: Any | None, margin: float
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """The classification's terms: the workspace box (6,), camera -> table frame (4, 4), the
    support rectangle grown by ``margin`` (6,) and the slab (8,) (see :func:`_classify`)."""
    box = np.array([*workspace.lo, *workspace.hi], dtype=np.float64)
    T_tc = np.eye(4)
    rect = np.zeros(6)
    slab = np.ones(8)
    if table is not None:
        T_tc = np.ascontiguousarray(np.linalg.inv(table.T_camera_table))
        cx, cy, yaw, hx, hy = table.rect
        rect = np.array([cx, cy, np.cos(yaw), np.sin(yaw), hx + margin, hy + margin])
        s = table.slab
        slab = np.array([*s.center, s.rotation[0, 0], s.rotation[1, 0], *(1.0 / s.semi_axes)])
    return box, T_tc, rect, slab


@dataclass(frozen=True)
class Coverage:
    """Per-frame figures of the contract, in depth points: every full-resolution pixel (a frame
    processed on a coarser grid is topped up per pixel, :mod:`perception.full_res`), or every
    stride-th one with ``PerceptionConfig(full_res=False)``."""

    valid: int
    outside: int
    support: int  # on the support surface: inside the table slab, so counted in ``covered`` too
    robot: int
    noise: int
    covered: int  # inside an obstacle (the table slab, support points included, or an object's)
    noise_max_extent: float = 0.0  # m, the largest noise component's bounding-box diagonal

    @property
    def workspace(self) -> int:
        return self.valid - self.outside

    @property
    def required(self) -> int:
        """Workspace points the contract requires inside an obstacle (the support's included)."""
        return self.workspace - self.robot - self.noise

    @property
    def coverage(self) -> float:
        return 1.0 if self.required <= 0 else self.covered / self.required

    def to_dict(self) -> dict[str, Any]:
        return {
            "workspace_points": self.workspace,
            "covered": self.covered,
            "support": self.support,  # of the covered: on the support surface, inside the slab
            "excluded": {"outside": self.outside, "robot": self.robot, "noise": self.noise},
            "uncovered": self.required - self.covered,
            "coverage": round(self.coverage, 6),
            "noise_max_extent": round(self.noise_max_extent, 4),
        }


@numba.njit(cache=True, nogil=True)
def _count(codes: NDArray[np.uint8]) -> NDArray[np.int64]:
    out = np.zeros((4, 256), dtype=np.int64)  # four histograms: no store-to-load chain per byte
    n = len(codes)
    m = n - n % 4
    for i in range(0, m, 4):
        out[0, codes[i]] += 1
        out[1, codes[i + 1]] += 1
        out[2, codes[i + 2]] += 1
        out[3, codes[i + 3]] += 1
    for i in range(m, n):
        out[0, codes[i]] += 1
    return (out[0] + out[1] + out[2] + out[3])[:10]


def count_classes(codes: NDArray[np.uint8]) -> NDArray[np.int64]:
    """Pixels per class (10,) (numba: ``np.bincount`` widens the bytes first, 10x slower)."""
    return _count(codes.reshape(-1))
