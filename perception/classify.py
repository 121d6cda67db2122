"""Every grid pixel's class in one pass, the candidates labelled on the way, on every CPU.

:func:`classify` gives every processing-grid pixel its class (:mod:`perception.workspace`): the
point is built from its depth and ray, moved to the base and the table frame and tested, every
test computed and one chosen (no branch on the data). :func:`classify_segments` (no self-filter to
apply) also labels the CANDIDATE pixels by depth-aware connectivity and lists the GRAZING and BAND
pixels while each row is still in cache, so that the segmentation (perception.clusters) never
sweeps the image again.

**On every CPU, the same result bit for bit.** A large grid is cut into blocks of rows, run on the
calling thread and the pool's (:mod:`perception.pool`). A pixel's class reads only its own and its
column neighbours' depths, so the blocks' classes are those of one pass. Each block labels its
rows on its own, its provisional labels numbered from ``first_row * width`` (a block's are larger
than any earlier block's, as in one raster pass) and its lists written from that offset; once all
are done, each block's first row is joined to the row above (:func:`perception.segment.join_seam`)
and the labels are resolved block after block (:func:`perception.segment.resolve`). The
equivalences are exactly those of one raster pass, so the components, their raster-order ids,
their pixel order and the lists are the same whatever the number of blocks or threads.

Threads, not ``numba.prange``: on this 2-core machine numba's ``workqueue`` launch woke both of its
workers onto one core for streaks of frames (the classification at 1280x720 took 4.1 ms, its
serial time, on about half of the calls, 2.1 ms on the rest); the calling thread working a block
itself runs on its own core, and takes the blocks a late helper has not started.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numba
import numpy as np
from numpy.typing import NDArray

from perception.pool import default_workers, run_ordered
from perception.segment import Segments, join_seam, label_row, resolve
from perception.workspace import BAND_LOW, Workspace

PARALLEL_PIXELS = 200_000  # grids this large are cut into blocks for the pool; smaller: one block
BLOCKS_PER_WORKER = 2  # a late helper leaves the caller its blocks, not half the frame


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


@numba.njit(
    cache=True, nogil=True, inline="always"
)  # long: one row of the classification, every test inlined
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
    """Row ``i`` of the classification (reads its own and its neighbours' inputs, writes its own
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
    """The classification's set-up: output, "no column neighbours" and per-column terms (a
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


@dataclass
class Labelled:
    """What :func:`classify_segments` finds besides the classes: the depth-connected components
    of the CANDIDATE pixels (as :func:`perception.segment.segment` labels them) and the flat
    indices, in raster order, of the GRAZING and the BAND pixels."""

    segments: Segments
    grazing: NDArray[np.int64]
    band: NDArray[np.int64]


@numba.njit(cache=True, nogil=True)
def _block(
    i0: int,
    i1: int,
    k: int,
    label: bool,
    out: NDArray[np.uint8],
    no: tuple[NDArray[np.float32], NDArray[np.bool_], NDArray[np.float32], NDArray[np.bool_]],
    M: NDArray[np.float64],
    col: NDArray[np.float64],
    z: NDArray[np.float32],
    valid: NDArray[np.bool_],
    fv: NDArray[np.float32],
    terms: tuple[NDArray[np.float64], bool, float, float, NDArray[np.float64], NDArray[np.float64]],
    edge_on: tuple[float, float, float],
    jump: tuple[float, float],
    labels: NDArray[np.int32],
    parent: NDArray[np.int32],
    sizes: NDArray[np.int64],
    flat: NDArray[np.int64],
    lists: NDArray[np.int64],
    ends: NDArray[np.int64],
) -> None:
    """Rows ``i0:i1`` classified and, with ``label``, labelled (see the module docstring); the
    block's label range, mask pixels and list ends go to ``ends[k]`` (b0, b1, f0, f1, g1, l1)."""
    w = z.shape[1]
    box, has_table, tol, band, rect, slab = terms
    foot_u, foot_v, max_tan = edge_on
    base = i0 * w
    n_prov = n_mask = base
    n_lists = np.full(2, base, dtype=np.int64)
    for i in range(i0, i1):
        _classify_row(
            i, z, valid, out, col, M, fv, box, has_table, tol, band, rect, slab, foot_u, foot_v, max_tan, no
        )
        if label:
            labels[i * w : (i + 1) * w] = 0
            n_prov, n_mask = label_row(
                out, 4, z, labels, parent, sizes, i, jump[0], jump[1], n_prov, flat, n_mask, lists,
                n_lists, (5, 9), i0,
            )  # fmt: skip
    ends[k, 0], ends[k, 1], ends[k, 2], ends[k, 3] = base, n_prov, base, n_mask
    ends[k, 4], ends[k, 5] = n_lists[0], n_lists[1]


@numba.njit(cache=True, nogil=True)
def _finish(
    out: NDArray[np.uint8],
    z: NDArray[np.float32],
    jump: tuple[float, float],
    labels: NDArray[np.int32],
    parent: NDArray[np.int32],
    sizes: NDArray[np.int64],
    flat: NDArray[np.int64],
    lists: NDArray[np.int64],
    ends: NDArray[np.int64],
    rows: NDArray[np.int64],
) -> tuple[
    tuple[NDArray[np.int32], NDArray[np.int64], NDArray[np.intp], NDArray[np.intp]],
    NDArray[np.int64],
    NDArray[np.int64],
]:
    """The blocks' labels joined across their seams and resolved; the lists gathered."""
    h, w = out.shape
    parent[0] = 0
    for k in range(1, len(ends)):  # the first row of every block but the first
        join_seam(out, 4, z, labels, parent, rows[k], jump[0], jump[1])
    segs = resolve(labels, parent, sizes, ends[:, :4], flat, h, w)
    n = np.zeros(2, dtype=np.int64)
    for k in range(len(ends)):
        n[0] += ends[k, 4] - ends[k, 2]
        n[1] += ends[k, 5] - ends[k, 2]
    loose = np.empty(n[0], dtype=np.int64)
    band = np.empty(n[1], dtype=np.int64)
    a = b = 0
    for k in range(len(ends)):  # block after block: raster order
        for q in range(ends[k, 2], ends[k, 4]):
            loose[a] = lists[0, q]
            a += 1
        for q in range(ends[k, 2], ends[k, 5]):
            band[b] = lists[1, q]
            b += 1
    return segs, loose, band


def _run(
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
    jump: tuple[float, float] | None,
    workers: int,
) -> tuple[NDArray[np.uint8], Labelled | None]:
    """Classify (and label when ``jump`` is given) in blocks on the pool (module docstring)."""
    box, T_tc, rect, slab = table_terms(workspace, table, margin)
    T_bc = np.ascontiguousarray(T_base_camera, dtype=np.float64)
    out, no, M, col = _classify_setup(z, fu, T_bc, T_tc)
    h, w = z.shape
    n_workers = default_workers(workers) if z.size >= PARALLEL_PIXELS else 1
    n_blocks = min(h, 1 if n_workers <= 1 else n_workers * BLOCKS_PER_WORKER)
    rows = np.linspace(0, h, n_blocks + 1).astype(np.int64)
    label = jump is not None
    n = h * w if label else 1  # the labelling's buffers (only the used part is touched)
    labels = np.empty(n, dtype=np.int32)
    parent = np.empty(n + 1, dtype=np.int32)
    sizes = np.empty(n + 1, dtype=np.int64)  # pixels per provisional label
    flat = np.empty(n, dtype=np.int64)  # mask pixels in raster order, from each block's offset
    lists = np.empty((2, n), dtype=np.int64)  # GRAZING, BAND, likewise
    ends = np.zeros((n_blocks, 6), dtype=np.int64)
    terms = (box, table is not None, float(tolerance), BAND_LOW, rect, slab)
    edge_on = (float(grazing[0]), float(grazing[1]), float(grazing[2]))
    steps = (0.0, 0.0) if jump is None else (float(jump[0]), float(jump[1]))

    def block(k: int) -> None:
        _block(int(rows[k]), int(rows[k + 1]), k, label, out, no, M, col, z, valid, fv, terms,
               edge_on, steps, labels, parent, sizes, flat, lists, ends)  # fmt: skip

    run_ordered(block, range(n_blocks), [int(rows[k + 1] - rows[k]) * w for k in range(n_blocks)],
                n_workers, lambda: None)  # fmt: skip
    if not label:
        return out, None
    segs, loose, band = _finish(out, z, steps, labels, parent, sizes, flat, lists, ends, rows)
    return out, Labelled(Segments(*segs), loose, band)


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
    workers: int = 0,
) -> NDArray[np.uint8]:
    """Class (h, w) uint8 of every grid pixel (see :mod:`perception.workspace`). ``table``: a
    :class:`perception.table.Table` (None: no support, every workspace point is a candidate);
    ``grazing``: (foot_u, foot_v, max_tan) of the edge-on test (:func:`perception.segment.object_mask`);
    ``workers``: threads (0: :func:`perception.pool.default_workers`)."""
    args = (z, valid, fu, fv, T_base_camera, workspace, table, tolerance, margin, grazing)
    return _run(*args, None, workers)[0]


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
    workers: int = 0,
) -> tuple[NDArray[np.uint8], Labelled]:
    """:func:`classify`, the CANDIDATE pixels labelled in the same pass (depth jump ``jump``:
    ``jump_abs``, ``jump_rel`` of :class:`perception.segment.SegmentConfig`), the GRAZING pixels
    and the BAND pixels listed: the same labels as ``segment(codes == CANDIDATE, z, config)``,
    without sweeping the image again (valid only while no code changes: the self-filter
    relabels)."""
    args = (z, valid, fu, fv, T_base_camera, workspace, table, tolerance, margin, grazing)
    codes, labelled = _run(*args, jump, workers)
    assert labelled is not None
    return codes, labelled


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
