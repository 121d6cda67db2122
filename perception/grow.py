"""Components grown over the pixels left out of the labelling.

The labelling (:mod:`perception.segment`) leaves out the pixels seen edge-on ("flying pixels",
a can's side seen from above) so that they cannot glue two objects, and the support band (points
4-12 mm above the table, on it by the contract's tolerance). Both are joined afterwards to the
component they touch, breadth-first: each step goes to an 8-neighbour within a depth jump, so a
flying pixel joins the object it borders and a support-band pixel the object whose bottom rim it
is (at most 3 pixels out, not the table's noise). The small components (noise candidates) are
grown over too: a piece that touches a larger component is part of it, and only what is left,
isolated, can be noise. A pixel with no valid neighbour within ``lonely`` (5 mm) in depth, a mix
of two surfaces (:mod:`perception.flying`), may be joined but joins nothing further: its depth
jump to either side is within the growth's, and through it a piece of a can seen past a box's
edge, 8 cm behind, joined the box, whose obstacle then spanned the free gap between the two.
Numba kernels, linear in the pixels grown over: the loose and band pixels
come listed (perception.classify.classify_segments) and the search tells them by their codes, so
the image is not swept (the sweep and its image-sized scratch were most of the stage's cost).
"""

from __future__ import annotations

import numba
import numpy as np
from numpy.typing import NDArray

from perception.errors import ConfigError
from perception.segment import Segments


@numba.njit(cache=True, nogil=True, inline="always")
def no_neighbour_within(
    depth: NDArray[np.float32], valid: NDArray[np.bool_], i: int, j: int, w: int, h: int, distance: float
) -> bool:
    """Whether pixel (i, j) (flat arrays, width ``w``) has no valid 8-neighbour within ``distance``
    in depth: a flying pixel (perception.flying's test; here: one that bridges nothing)."""
    d = depth[i * w + j]
    for a in range(max(i - 1, 0), min(i + 2, h)):
        for b in range(max(j - 1, 0), min(j + 2, w)):
            q = a * w + b
            if (a != i or b != j) and valid[q] and abs(depth[q] - d) <= distance:
                return False
    return True


@numba.njit(cache=True, nogil=True, inline="always")
def _nearest_label(
    out: NDArray[np.int32],
    codes: NDArray[np.uint8],
    depth: NDArray[np.float32],
    dist: NDArray[np.uint8],
    i: int,
    j: int,
    w: int,
    h: int,
    labelled: int,
    jump_abs: float,
    jump_rel: float,
    valid: NDArray[np.bool_],
    lonely: float,
) -> tuple[int, int]:
    """The label and flat index (0, -1: none) of pixel (i, j)'s 8-neighbour of code ``labelled``,
    labelled, not grown, nearest in depth within the jump; with ``lonely`` > 0, not a flying pixel."""
    dp = depth[i * w + j]
    found, best, at = 0, np.inf, -1
    for a in range(max(i - 1, 0), min(i + 2, h)):
        for b in range(max(j - 1, 0), min(j + 2, w)):
            q = a * w + b
            if codes[q] != labelled:  # the byte first: most seeds' neighbours are bare table
                continue
            jump = abs(dp - depth[q])
            if out[q] > 0 and dist[q] == 0 and jump < jump_abs + jump_rel * depth[q] and jump < best:
                if lonely <= 0 or not no_neighbour_within(depth, valid, a, b, w, h, lonely):
                    found, best, at = out[q], jump, q
    return found, at


@numba.njit(cache=True, nogil=True)
def _bfs(
    out: NDArray[np.int32],
    codes: NDArray[np.uint8],
    want: tuple[int, int],
    depth: NDArray[np.float32],
    w: int,
    steps: int,
    jump_abs: float,
    jump_rel: float,
    queue: NDArray[np.int64],
    tail: int,
    seeds: NDArray[np.int64],
    dist: NDArray[np.uint8],
    labelled: int,
    valid: NDArray[np.bool_],
    lonely: float,
) -> int:
    """Grow the labels ``out`` (flat) breadth-first over the unlabelled pixels whose ``codes``
    (flat) are one of ``want`` (``seeds``: those of them that can start it, next to a labelled
    pixel of code ``labelled``), each step to an 8-neighbour within the depth jump, at most
    ``steps`` steps (``dist``: zeros, scratch, saturating at 255: ``steps`` is below 255 or
    unlimited); new pixels are appended to ``queue`` from ``tail``; returns the new tail. A pixel
    with no ``valid`` 8-neighbour within ``lonely`` in depth (a flying pixel, a mix of two
    surfaces: perception.flying) is joined but not grown from (0: every pixel is)."""
    n = len(out)
    h = n // w
    start = tail
    for t in range(len(seeds)):  # pixels next to a labelled one: the first step
        p = seeds[t]
        if out[p] != 0:
            continue
        i = p // w
        j = p - i * w
        # the labelled 8-neighbour nearest in depth, within the jump: a can's side seen edge-on
        # borders both the can and the top of a box in front of it (8 cm nearer), and is the can's;
        # a flying pixel labelled with its object joins nothing to it (the nearest other, if any;
        # tested on the one found first: most are on a surface)
        found, at = _nearest_label(
            out, codes, depth, dist, i, j, w, h, labelled, jump_abs, jump_rel, valid, 0.0
        )
        if found and lonely > 0 and no_neighbour_within(depth, valid, at // w, at % w, w, h, lonely):
            found, _ = _nearest_label(
                out, codes, depth, dist, i, j, w, h, labelled, jump_abs, jump_rel, valid, lonely
            )
        if found:
            out[p] = found
            dist[p] = 1
            queue[tail] = p
            tail += 1
    head = start
    while head < tail:
        p = queue[head]
        head += 1
        if dist[p] >= steps:
            continue
        i = p // w
        j = p - i * w
        dp = depth[p]
        thr = jump_abs + jump_rel * dp  # hoisted: the threshold is the grown pixel's
        lp, nd = out[p], min(dist[p] + 1, 255)
        tested = lonely <= 0  # whether p may grow: tested at its first pixel to take (most take none)
        blocked = False
        for a in range(max(i - 1, 0), min(i + 2, h)):
            row = a * w
            for b in range(max(j - 1, 0), min(j + 2, w)):
                q = row + b
                cq = codes[q]
                if (cq == want[0] or cq == want[1]) and out[q] == 0 and abs(depth[q] - dp) < thr:
                    if not tested:
                        tested = True
                        blocked = no_neighbour_within(depth, valid, i, j, w, h, lonely)
                    if blocked:
                        break  # it would bridge a free gap: the far side's pixels are another's
                    out[q] = lp
                    dist[q] = nd
                    queue[tail] = q
                    tail += 1
            if blocked:
                break
    return tail


@numba.njit(cache=True, nogil=True)  # long: the growth over the pixel grid in one compiled pass
def _grow(
    labels: NDArray[np.int32],
    order: NDArray[np.intp],
    starts: NDArray[np.intp],
    small: NDArray[np.bool_],
    codes: NDArray[np.uint8],
    loose_list: NDArray[np.int64],
    band_list: NDArray[np.int64],
    codes_of: tuple[int, int, int, int],
    depth: NDArray[np.float32],
    band_steps: int,
    jump_abs: float,
    jump_rel: float,
    valid: NDArray[np.bool_],
    lonely: float,
) -> tuple[
    NDArray[np.int32],
    NDArray[np.int64],
    NDArray[np.intp],
    NDArray[np.intp],
    NDArray[np.bool_],
    NDArray[np.int64],
]:
    """Kernel of :func:`grow` (long: the seeds, two searches, a regrouping). Grows ``labels`` in
    place (byte-sized scratch only: the image-sized arrays dominated its time). ``loose_list``,
    ``band_list``: the loose and band pixels (flat, raster order); ``codes_of``: the codes of the
    labelled, loose, band pixels and the code the band pixels no component takes get. No sweep of
    the image here: the growth tells the pixels it can take by their codes (a labelled pixel whose
    label was cleared is loose)."""
    cand_code, loose_code, band_code, rest_code = codes_of
    h, w = labels.shape
    k = len(starts) - 2
    out = labels.reshape(-1)
    c = codes.reshape(-1)
    d = depth.reshape(-1)
    n = h * w
    n_small = 0
    for g in range(1, k + 1):
        if small[g - 1]:
            n_small += starts[g + 1] - starts[g]
    mine = np.empty(n_small, dtype=np.int64)  # the small components' pixels are loose too
    t = 0
    for g in range(1, k + 1):
        if small[g - 1]:
            for q in range(starts[g], starts[g + 1]):
                p = order[q]
                out[p] = 0
                mine[t] = p
                t += 1
    mine.sort()
    n_loose = len(loose_list) + n_small
    loose_at = np.empty(n_loose, dtype=np.int64)  # both lists merged: raster order, as one sweep
    a = b = 0
    for t in range(n_loose):
        if b >= n_small or (a < len(loose_list) and loose_list[a] < mine[b]):
            p = loose_list[a]
            a += 1
        else:
            p = mine[b]
            b += 1
        loose_at[t] = p
    band_at = band_list
    n_band = len(band_list)
    queue = np.empty(n_loose + n_band + 1, dtype=np.int64)
    dist = np.zeros(n, dtype=np.uint8)
    loose = (loose_code, cand_code)  # a labelled pixel unlabelled above: a small component's
    v = valid.reshape(-1)
    seeds = loose_at[:n_loose]
    tail = _bfs(out, c, loose, d, w, 1 << 30, jump_abs, jump_rel, queue, 0, seeds, dist, cand_code, v, lonely)
    band = (band_code, band_code)
    # (the band's growth is 3 steps at most: a flying pixel there bridges nothing the loose could)
    tail = _bfs(
        out, c, band, d, w, band_steps, jump_abs, jump_rel, queue, tail, band_at, dist, cand_code, v, 0.0
    )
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
    n_left = 0
    for t in range(n_loose):
        p = loose_at[t]
        if out[p] == 0:
            left[p] = True
            loose_at[n_left] = p  # (raster order kept)
            n_left += 1
    return out.reshape((h, w)), counts, new_order, new_starts, left.reshape((h, w)), loose_at[:n_left].copy()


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
    listed: tuple[NDArray[np.int64], NDArray[np.int64]] | None = None,
    label_code: int = 4,
    valid: NDArray[np.bool_] | None = None,
    lonely: float = 0.0,
) -> tuple[Segments, NDArray[np.bool_], NDArray[np.int64]]:
    """The components that are not ``small`` (k,) grown breadth-first over the pixels connected
    to them (each step to an 8-neighbour within ``jump_abs + jump_rel * depth`` metres): the small
    components and the ``loose_code`` pixels (edge-on "flying pixels" along an object's silhouette,
    a can's side seen from above, kept out of the labelling so that they cannot glue two objects)
    without limit, then the ``band_code`` pixels (an object's bottom rim on the support) at most
    ``band_steps`` away; the band pixels no component took are set to ``rest_code`` in ``codes``.
    ``listed``: the flat indices (raster order) of the loose and the band pixels when known
    (:func:`perception.classify.classify_segments`), else found in ``codes``; ``label_code``:
    the code of the labelled pixels; ``valid``, ``lonely``: a pixel with no valid 8-neighbour
    within ``lonely`` metres in depth (a flying pixel) is joined but not grown from (0: off;
    ``valid`` defaults to ``depth > 0``). Returns the grown
    components (small ones empty) and the loose pixels left over (isolated): their mask and their
    flat indices in raster order. Linear in the pixels grown over: no sweep of the image.
    ``segs.labels`` is grown in place (it becomes the returned labels)."""
    if not 0 <= band_steps < 255:  # the kernel's step counts are bytes
        raise ConfigError(f"grow: band_steps must be 0-254, got {band_steps}")
    if listed is None:
        flat = codes.reshape(-1)
        listed = (np.flatnonzero(flat == loose_code), np.flatnonzero(flat == band_code))
    out, counts, order, starts, left, left_at = _grow(
        segs.labels,
        segs.order,
        segs.starts,
        np.ascontiguousarray(small, dtype=np.bool_),
        codes,
        np.ascontiguousarray(listed[0], dtype=np.int64),
        np.ascontiguousarray(listed[1], dtype=np.int64),
        (int(label_code), int(loose_code), int(band_code), int(rest_code)),
        depth,
        int(band_steps),
        float(jump_abs),
        float(jump_rel),
        np.ascontiguousarray(depth > 0 if valid is None else valid, dtype=np.bool_),
        float(lonely),
    )
    return Segments(out, counts, order, starts), left, left_at


@numba.njit(cache=True, nogil=True)
def _nearest_component(
    labels: NDArray[np.int32],
    pix: NDArray[np.intp],
    group: NDArray[np.int64],
    n_groups: int,
    depth: NDArray[np.float32],
    fu: NDArray[np.float32],
    fv: NDArray[np.float32],
    focal: float,
    radius: float,
    max_window: int,
) -> tuple[NDArray[np.int32], NDArray[np.float64]]:
    """Per group (``group[t]`` of pixel ``pix[t]``, flat) the label of ``labels`` (flat grid) with
    the nearest camera-frame point within ``radius`` metres, searched in the pixel window that
    ``radius`` spans at the pixel's depth (at most ``max_window`` pixels each way); 0 for none."""
    h, w = depth.shape
    lab = labels.reshape(-1)
    best = np.full(n_groups, radius * radius)
    target = np.zeros(n_groups, dtype=np.int32)
    for t in range(len(pix)):
        p = pix[t]
        i, j = p // w, p % w
        d = np.float64(depth[i, j])
        x, y = d * fu[j], d * fv[i]
        near = max(d - radius, 1e-3)
        r = min(int(focal * radius / near) + 1, max_window)
        g = group[t]
        for a in range(max(i - r, 0), min(i + r + 1, h)):
            for b in range(max(j - r, 0), min(j + r + 1, w)):
                q = lab[a * w + b]
                if q <= 0:
                    continue
                e = np.float64(depth[a, b])
                dx, dy, dz = e * fu[b] - x, e * fv[a] - y, e - d
                d2 = dx * dx + dy * dy + dz * dz
                if d2 <= best[g]:
                    best[g] = d2
                    target[g] = q
    return target, np.sqrt(best)


def nearest_component(
    labels: NDArray[np.int32],
    segs: Segments,
    which: NDArray[np.bool_],
    depth: NDArray[np.float32],
    fu: NDArray[np.float32],
    fv: NDArray[np.float32],
    focal: float,
    radius: float,
    max_window: int = 24,
) -> NDArray[np.int32]:
    """For each component of ``segs`` (k,) selected by ``which`` (k,): the label (> 0) of
    ``labels`` (h, w; other components) with a point within ``radius`` metres of one of its points
    (the nearest such), else 0. ``focal``: pixels per metre at unit depth on the processing grid
    (fx / stride). Cost: the selected components' pixels times a window of ``radius`` at their
    depth (noise: a few hundred pixels)."""
    k = len(segs.counts) - 1
    out = np.zeros(k, dtype=np.int32)
    sel = np.flatnonzero(which)
    if len(sel) == 0 or radius <= 0:
        return out
    counts = segs.counts[sel + 1]
    starts = segs.starts[sel + 1]
    idx = np.repeat(starts - np.cumsum(np.r_[0, counts[:-1]]), counts) + np.arange(int(counts.sum()))
    group = np.repeat(np.arange(len(sel), dtype=np.int64), counts)
    target, _ = _nearest_component(
        np.ascontiguousarray(labels, dtype=np.int32),
        segs.order[idx],
        group,
        len(sel),
        depth,
        fu,
        fv,
        float(focal),
        float(radius),
        int(max_window),
    )
    out[sel] = target
    return out


def move_components(segs: Segments, into: Segments, target: NDArray[np.int32]) -> tuple[Segments, Segments]:
    """Move the pixels of each component ``g`` of ``segs`` with ``target[g - 1]`` > 0 into the
    component ``target[g - 1]`` of ``into`` (appended after its pixels; its labels updated in
    place). Returns both regrouped; a moved component keeps its label with no pixels."""
    k = len(segs.counts) - 1
    moved = target > 0
    if not moved.any():
        return segs, into
    per_pixel = np.repeat(target, segs.counts[1:])
    go = per_pixel > 0
    pix, lab = segs.order[go], per_pixel[go].astype(np.int64)
    counts = segs.counts.copy()
    counts[1:][moved] = 0
    rest = Segments(segs.labels, counts, segs.order[~go], np.r_[0, 0, np.cumsum(counts[1:])].astype(np.intp))
    segs.labels.reshape(-1)[pix] = 0
    sort = np.argsort(lab, kind="stable")
    pix, lab = pix[sort], lab[sort]
    into.labels.reshape(-1)[pix] = lab
    order = np.insert(into.order, into.starts[lab + 1], pix)
    starts = into.starts + np.searchsorted(lab, np.arange(len(into.starts)), side="left")
    new_counts = into.counts + np.bincount(lab, minlength=len(into.counts))
    assert k == len(rest.counts) - 1
    return rest, Segments(into.labels, new_counts, order.astype(np.intp, copy=False), starts.astype(np.intp))
