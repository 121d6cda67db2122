"""Components grown over the pixels left out of the labelling, and the boxes of point groups.

The labelling (:mod:`perception.segment`) leaves out the pixels seen edge-on ("flying pixels",
a can's side seen from above) so that they cannot glue two objects, and the support band (points
4-12 mm above the table, on it by the contract's tolerance). Both are joined afterwards to the
component they touch, breadth-first: each step goes to an 8-neighbour within a depth jump, so a
flying pixel joins the object it borders and a support-band pixel the object whose bottom rim it
is (at most 3 pixels out, not the table's noise). The small components (noise candidates) are
grown over too: a piece that touches a larger component is part of it, and only what is left,
isolated, can be noise. Numba kernels, linear in the pixels.
"""

from __future__ import annotations

import numba
import numpy as np
from numpy.typing import NDArray

from perception.errors import ConfigError
from perception.segment import Segments


@numba.njit(cache=True, nogil=True)
def _boxes(
    points: NDArray[np.float32], starts: NDArray[np.intp]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Lowest and highest coordinates (k, 3) of each group ``points[starts[g]:starts[g + 1]]``."""
    k = len(starts) - 1
    lo = np.zeros((k, 3))
    hi = np.zeros((k, 3))
    for g in range(k):
        a, b = starts[g], starts[g + 1]
        if b <= a:
            continue
        for d in range(3):
            lo[g, d] = np.inf
            hi[g, d] = -np.inf
        for i in range(a, b):
            for d in range(3):
                v = np.float64(points[i, d])
                lo[g, d] = min(lo[g, d], v)
                hi[g, d] = max(hi[g, d], v)
    return lo, hi


def boxes(
    points: NDArray[np.float32], starts: NDArray[np.intp]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Axis-aligned boxes (lowest, highest: (k, 3) each) of the point groups delimited by
    ``starts`` (k + 1,), in the points' frame: the size bound of a noise component, and the box
    a small component's obstacle is built on."""
    return _boxes(np.ascontiguousarray(points), np.asarray(starts, dtype=np.intp))


@numba.njit(cache=True, nogil=True)
def _bfs(
    out: NDArray[np.int32],
    state: NDArray[np.uint8],
    want: int,
    depth: NDArray[np.float32],
    w: int,
    steps: int,
    jump_abs: float,
    jump_rel: float,
    queue: NDArray[np.int64],
    tail: int,
    seeds: NDArray[np.int64],
    dist: NDArray[np.uint8],
) -> int:
    """Grow the labels ``out`` (flat) breadth-first over the pixels whose ``state`` is ``want``
    (flat; ``seeds``: their indices), each step to an 8-neighbour within the depth jump, at most
    ``steps`` steps (``dist``: zeros, scratch, saturating at 255: ``steps`` is below 255 or
    unlimited); new pixels are appended to ``queue`` from ``tail``; returns the new tail."""
    n = len(out)
    h = n // w
    start = tail
    for p in seeds:  # pixels next to a labelled one: the first step
        if out[p] != 0:
            continue
        i, j = p // w, p % w
        for a in range(max(i - 1, 0), min(i + 2, h)):
            for b in range(max(j - 1, 0), min(j + 2, w)):
                q = a * w + b
                if (
                    out[p] == 0
                    and out[q] > 0
                    and dist[q] == 0
                    and abs(depth[p] - depth[q]) < jump_abs + jump_rel * depth[q]
                ):
                    out[p] = out[q]
        if out[p] > 0:
            dist[p] = 1
            queue[tail] = p
            tail += 1
    head = start
    while head < tail:
        p = queue[head]
        head += 1
        if dist[p] >= steps:
            continue
        i, j = p // w, p % w
        for a in range(max(i - 1, 0), min(i + 2, h)):
            for b in range(max(j - 1, 0), min(j + 2, w)):
                q = a * w + b
                if (
                    state[q] == want
                    and out[q] == 0
                    and abs(depth[q] - depth[p]) < jump_abs + jump_rel * depth[p]
                ):
                    out[q] = out[p]
                    dist[q] = min(dist[p] + 1, 255)
                    queue[tail] = q
                    tail += 1
    return tail


@numba.njit(cache=True, nogil=True)  # long: the growth over the pixel grid in one compiled pass
def _grow(
    labels: NDArray[np.int32],
    order: NDArray[np.intp],
    starts: NDArray[np.intp],
    small: NDArray[np.bool_],
    codes: NDArray[np.uint8],
    loose_code: int,
    band_code: int,
    rest_code: int,
    depth: NDArray[np.float32],
    band_steps: int,
    jump_abs: float,
    jump_rel: float,
) -> tuple[NDArray[np.int32], NDArray[np.int64], NDArray[np.intp], NDArray[np.intp], NDArray[np.bool_]]:
    """Kernel of :func:`grow` (long: one pass to split the pixels, two searches, a regrouping).
    Grows ``labels`` in place (byte-sized scratch only: the image-sized arrays dominated its time)."""
    h, w = labels.shape
    k = len(starts) - 2
    out = labels.reshape(-1)
    c = codes.reshape(-1)
    d = depth.reshape(-1)
    n = h * w
    state = np.zeros(n, dtype=np.uint8)  # 1 loose, 2 band
    loose_at = np.empty(n, dtype=np.int64)
    band_at = np.empty(n, dtype=np.int64)
    n_loose = n_band = 0
    for p in range(n):
        lp = out[p]
        if lp > 0:
            if small[lp - 1]:
                out[p] = 0
                state[p] = 1
                loose_at[n_loose] = p
                n_loose += 1
        elif c[p] == loose_code:
            state[p] = 1
            loose_at[n_loose] = p
            n_loose += 1
        elif c[p] == band_code:
            state[p] = 2
            band_at[n_band] = p
            n_band += 1
    queue = np.empty(n_loose + n_band + 1, dtype=np.int64)
    dist = np.zeros(n, dtype=np.uint8)
    tail = _bfs(out, state, 1, d, w, 1 << 30, jump_abs, jump_rel, queue, 0, loose_at[:n_loose], dist)
    tail = _bfs(out, state, 2, d, w, band_steps, jump_abs, jump_rel, queue, tail, band_at[:n_band], dist)
    counts = np.zeros(k + 1, dtype=np.int64)
    for g in range(1, k + 1):
        if not small[g - 1]:
            counts[g] = starts[g + 1] - starts[g]
    for t in range(tail):
        counts[out[queue[t]]] += 1
    new_starts = np.zeros(k + 2, dtype=np.intp)
    for g in range(1, k + 1):
        new_starts[g + 1] = new_starts[g] + counts[g]
    new_order = np.empty(new_starts[k + 1], dtype=np.intp)
    pos = new_starts.copy()
    for g in range(1, k + 1):
        if small[g - 1]:
            continue
        for t in range(starts[g], starts[g + 1]):
            new_order[pos[g]] = order[t]
            pos[g] += 1
    for t in range(tail):
        p = queue[t]
        new_order[pos[out[p]]] = p
        pos[out[p]] += 1
    for t in range(n_band):  # the band pixels no component took get ``rest_code``
        p = band_at[t]
        if out[p] == 0:
            c[p] = rest_code
    left = np.zeros(n, dtype=np.bool_)
    for t in range(n_loose):
        p = loose_at[t]
        left[p] = out[p] == 0
    return out.reshape((h, w)), counts, new_order, new_starts, left.reshape((h, w))


def grow(
    segs: Segments,
    small: NDArray[np.bool_],
    codes: NDArray[np.uint8],
    loose_code: int,
    band_code: int,
    rest_code: int,
    depth: NDArray[np.float32],
    band_steps: int = 3,
    jump_abs: float = 0.05,
    jump_rel: float = 0.05,
) -> tuple[Segments, NDArray[np.bool_]]:
    """The components that are not ``small`` (k,) grown breadth-first over the pixels connected
    to them (each step to an 8-neighbour within ``jump_abs + jump_rel * depth`` metres): the small
    components and the ``loose_code`` pixels (edge-on "flying pixels" along an object's silhouette,
    a can's side seen from above, kept out of the labelling so that they cannot glue two objects)
    without limit, then the ``band_code`` pixels (an object's bottom rim on the support) at most
    ``band_steps`` away; the band pixels no component took are set to ``rest_code`` in ``codes``
    (in the same pass: no extra sweep of the image). Returns the grown components (small ones empty) and the loose pixels left
    over (isolated). Linear in the pixels: one pass to seed each search, one breadth-first search.
    ``segs.labels`` is grown in place (it becomes the returned labels)."""
    if not 0 <= band_steps < 255:  # the kernel's step counts are bytes
        raise ConfigError(f"grow: band_steps must be 0-254, got {band_steps}")
    out, counts, order, starts, left = _grow(
        segs.labels,
        segs.order,
        segs.starts,
        np.ascontiguousarray(small, dtype=np.bool_),
        codes,
        int(loose_code),
        int(band_code),
        int(rest_code),
        depth,
        int(band_steps),
        float(jump_abs),
        float(jump_rel),
    )
    return Segments(out, counts, order, starts), left
