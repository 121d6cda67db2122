"""The safety contract at full resolution for a frame processed on a coarser grid (stride s > 1).

A large frame (more than ``PerceptionConfig.grid_pixels`` pixels) is segmented and fitted on every
s-th pixel; this pass then makes the contract hold for **every** pixel of the image:

1. every full-resolution pixel is classified by the grid's own rules
   (:func:`perception.classify.classify` on the full depth: workspace box, support, band, slab);
   a grid-aligned pixel (row and column multiples of s) *is* a grid pixel and takes its final class
   and owner; a BAND pixel is SUPPORT (it passed the slab's own level test: inside the slab);
2. one compiled pass over the other CANDIDATE pixels: each is tested against the obstacles owning
   the grid pixels at the corners of its grid cell (at most 4; first the shape that held the
   previous pixel), then the slab: inside one -> OBJECT (that owner) or SLAB; else it is left
   *pending*, with the object nearest in depth among those corners (within the segmentation's
   depth jump ``jump_abs + jump_rel * depth``; else among the 4x4 grid pixels around) as the one
   that may take it. The self-filter (``robot_mask``) then marks ROBOT every such candidate on the
   robot's body, as it does on the grid (before any containment);
3. a pending point whose object can take it grows it (:func:`perception.flying.grow_to_take`,
   as the grid's flying pixels): the part of that object with the lowest level at the point is
   scaled about its centre by ``level * (1 + margin) * (1 + 1e-9)``. ``level`` is homogeneous
   of degree one in ``p - c``, so the point ends at level ``<= 1 / (1 + margin)``, and scaling
   by a factor >= 1 only grows the shape: every point it held (the grid's, the full-resolution
   ones already inside) stays inside. A growth is accepted only while the part's largest
   semi-axis grows by at most ``max_grow`` (5 mm: a quarter of the 2 cm free gap between
   neighbours, so two grown neighbours still leave 1 cm free);
4. a point still pending that lies inside any obstacle after all joins it (as the grid's noise
   does, :func:`perception.clusters.cover_noise`); the rest is boxed like the grid's noise
   (:func:`perception.clusters.cube_boxes`, one small box per 1.5 cm cube, coarser while more
   are occupied, at most ``boxes``); only what no box takes is NOISE, counted.

So at the end every full-resolution workspace pixel is OUTSIDE, ROBOT, NOISE (counted), or has an
owner whose obstacle contains it (SUPPORT / SLAB: the slab; OBJECT: its object's parts or a noise
box), which :func:`perception.result.verify_coverage` re-tests from the obstacles.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numba
import numpy as np
from numpy.typing import NDArray

from motion.superellipsoid import Superellipsoid
from perception.classify import classify
from perception.cloud import flat_points, rays, valid_mask
from perception.clusters import Cluster, ClusterOptions, FrameState, cube_boxes
from perception.fit_frame import noise_obstacles
from perception.flying import MAX_GROW, grow_to_take
from perception.frames import Intrinsics, RGBDFrame
from perception.geometry import invert
from perception.result import Grid, PerceivedObstacle, PerceptionResult, to_frame
from perception.workspace import CANDIDATE, NOISE, OBJECT, ROBOT, Workspace


@dataclass
class FullRes:
    """What the full-resolution pass yields (flat indices into the full image, row-major)."""

    depth: NDArray[np.float32]
    valid: NDArray[np.bool_]
    codes: NDArray[np.uint8]  # (H, W) final class of every pixel
    intrinsics: Intrinsics
    object_pixels: dict[int, NDArray[np.intp]]  # cluster (object id) -> its pixels
    box_pixels: list[NDArray[np.intp]]  # per noise box (the grid's first, then the new ones)
    new_boxes: list[Cluster]  # fit-frame box clusters for the pending points no part could take
    grown: int  # parts grown
    grown_points: int  # pending points a growth took
    boxed_points: int  # pending points boxed
    noise_span: float  # m, the largest new noise cube's diagonal (0 when none is left)

    def apply(self, result: PerceptionResult) -> None:
        """Make ``result`` report and verify per full-resolution pixel: its grid (stride 1), the
        objects' and noise boxes' pixels, the figures of this pass in ``stats["full_res"]``."""
        result.grid = Grid(self.depth, self.valid, self.codes, self.intrinsics, 1)
        result.object_pixels, result.noise_pixels = self.object_pixels, self.box_pixels
        result.stats["valid_points"] = result.coverage.valid
        result.stats["full_res"] = {
            "grown_parts": self.grown,
            "grown_points": self.grown_points,
            "boxed_points": self.boxed_points,
        }


@numba.njit(cache=True, inline="always")
def _pow2m(x: float, m: float) -> float:
    """``x^(2m)`` for x >= 0: repeated squaring for the usual exponents (pow is 10x slower)."""
    x2 = x * x
    if m == 8.0:
        x4 = x2 * x2
        x8 = x4 * x4
        return x8 * x8
    if m == 4.0:
        x4 = x2 * x2
        return x4 * x4
    if m == 2.0:
        return x2 * x2
    if m == 1.0:
        return x2
    if m == 3.0:
        return x2 * x2 * x2
    return x ** (2.0 * m)


@numba.njit(cache=True, nogil=True, inline="always")
def _inside(x: float, y: float, d: float, k: int, A: NDArray[np.float64], expo: NDArray[np.float64]) -> bool:
    """Whether the camera-frame point (x, y, d) is strictly inside shape ``k``: ``A[k]`` (3, 4) maps
    it to the shape's frame divided by its semi-axes; value <= 1 - 1e-6 (float slack for the check
    verification repeats with ``Superellipsoid.contains``, in the base frame)."""
    m = expo[k]
    h = 0.0
    for c in range(3):
        loc = A[k, c, 0] * x + A[k, c, 1] * y + A[k, c, 2] * d + A[k, c, 3]
        h += _pow2m(abs(loc), m)
    return h <= 1.0 - 1e-6


@numba.njit(cache=True, nogil=True)  # long: one pass over the full-resolution pixels
def _top_up(
    z: NDArray[np.float32],
    codes: NDArray[np.uint8],
    gcodes: NDArray[np.uint8],
    gowner: NDArray[np.int32],
    s: int,
    n_clusters: int,
    jump: tuple[float, float],
    gstart: NDArray[np.int64],
    A: NDArray[np.float64],
    expo: NDArray[np.float64],
    slab: int,
    fu: NDArray[np.float32],
    fv: NDArray[np.float32],
) -> tuple[NDArray[np.intp], NDArray[np.int32]]:
    """Kernel of :func:`top_up` step 2, on the full-resolution ``codes`` (by the grid's rules,
    completed in place: a grid pixel takes the grid's final class, BAND -> SUPPORT). Returns the
    candidates that are not grid pixels (flat index) with their owner: g > 0 inside a shape of
    group g (cluster 1..K, noise box K+1..), 0 inside the slab, -1 - c pending, c the cluster that
    may grow to take it (0: none). (The classification itself is the vectorised
    :func:`perception.classify.classify`: a fused branchy pass was slower.)"""
    h, w = z.shape
    hg, wg = gcodes.shape
    jump_abs, jump_rel = jump
    cand = np.empty(h * w, dtype=np.intp)  # untouched beyond what is written
    got = np.empty(h * w, dtype=np.int32)
    n_cand = 0
    last, last_g = -1, 0  # the shape that held the last pixel found inside one, and its group
    for i in range(h):
        a0 = i // s
        a1 = a0 + 1 if (i % s != 0 and a0 + 1 < hg) else a0
        on_row = i % s == 0
        for j in range(w):
            b0 = j // s
            if on_row and j - b0 * s == 0:  # a grid pixel: its final class
                codes[i, j] = gcodes[a0, b0]
                continue
            c = codes[i, j]
            if c == 9:  # BAND: passed the slab's level test -> on the support, inside the slab
                codes[i, j] = 2
                continue
            if c != 4:  # INVALID, OUTSIDE, SUPPORT, SLAB: final
                continue
            d = np.float64(z[i, j])
            x, y = d * fu[j], d * fv[i]
            b1 = b0 + 1 if (j - b0 * s != 0 and b0 + 1 < wg) else b0
            found = -1
            if last >= 0 and _inside(x, y, d, last, A, expo):
                found = last_g  # the part that held the pixel before (coherence: most often it)
            tried = -1
            for a in (a0, a1):
                if found >= 0:
                    break
                for b in (b0, b1):
                    g = gowner[a, b]
                    if g <= 0 or found >= 0 or g == tried:
                        continue
                    tried = g
                    for k in range(gstart[g], gstart[g + 1]):
                        if k != last and _inside(x, y, d, k, A, expo):
                            found, last, last_g = g, k, g
                            break
            if found < 0 and slab >= 0 and _inside(x, y, d, slab, A, expo):
                found = 0
            if found < 0:  # pending: the object nearest in depth around it (2x2, else 4x4 grid pixels)
                best, best_dz = 0, 1e30
                for wide in range(2):
                    if best > 0:
                        break
                    for a in range(max(a0 - wide, 0), min(a1 + 1 + wide, hg)):
                        for b in range(max(b0 - wide, 0), min(b1 + 1 + wide, wg)):
                            g = gowner[a, b]
                            zn = np.float64(z[a * s, b * s])
                            dz = abs(zn - d)
                            if 0 < g <= n_clusters and dz < jump_abs + jump_rel * zn and dz < best_dz:
                                best, best_dz = g, dz
                found = -1 - best
            else:
                codes[i, j] = 8 if found > 0 else 3  # OBJECT, SLAB
            cand[n_cand] = i * w + j
            got[n_cand] = found
            n_cand += 1
    return cand[:n_cand], got[:n_cand]


@numba.njit(cache=True, nogil=True)
def _group(flat: NDArray[np.int32], n_groups: int) -> tuple[NDArray[np.intp], NDArray[np.int64]]:
    """Positions in ``flat`` of each owner 1..n_groups (a counting sort; owner <= 0 skipped), and
    the starts (owner g: ``starts[g]:starts[g + 1]``)."""
    counts = np.zeros(n_groups + 2, dtype=np.int64)
    for p in range(len(flat)):
        counts[max(flat[p], 0) + 1] += 1
    counts[1] = 0  # owner 0 (none) is not listed
    starts = np.cumsum(counts)  # starts[g] = first index of owner g >= 1 (starts[0] = starts[1] = 0)
    fill = starts.copy()
    out = np.empty(starts[-1], dtype=np.intp)
    for p in range(len(flat)):
        g = flat[p]
        if g > 0:
            out[fill[g]] = p
            fill[g] += 1
    return out, starts


def _shape_arrays(
    groups: list[list[Superellipsoid]], slab: Superellipsoid | None, T: NDArray[np.float64]
) -> tuple[NDArray[np.int64], NDArray[np.float64], NDArray[np.float64], int]:
    """Shape arrays for the kernel: group g's shapes are ``[gstart[g], gstart[g + 1])`` (group 0
    empty), the slab last (index -1 when there is none); ``A[k]`` (3, 4) maps a camera-frame point
    to shape k's frame over its semi-axes (``T``: camera -> base)."""
    shapes = [sh for grp in groups for sh in grp] + ([slab] if slab is not None else [])
    gstart = np.zeros(len(groups) + 2, dtype=np.int64)
    gstart[2:] = np.cumsum([len(grp) for grp in groups])
    A = np.zeros((max(len(shapes), 1), 3, 4))
    expo = np.ones(len(A))
    if shapes:
        rot = np.stack([sh.rotation for sh in shapes])
        axes = np.stack([sh.semi_axes for sh in shapes])
        centres = np.stack([sh.center for sh in shapes])
        M = np.transpose(rot, (0, 2, 1)) / axes[:, :, None]  # base offset -> scaled shape frame
        A[: len(shapes), :, :3] = M @ T[:3, :3]
        A[: len(shapes), :, 3] = np.einsum("kij,kj->ki", M, T[:3, 3] - centres)
        expo[: len(shapes)] = [sh.exponent for sh in shapes]
    return gstart, A, expo, (len(shapes) - 1 if slab is not None else -1)


# long: the steps of the module docstring, in order
def top_up(
    depth: NDArray[np.floating],
    f: FrameState,
    codes: NDArray[np.uint8],
    groups: list[tuple[NDArray[np.intp], list[Superellipsoid]]],
    n_clusters: int,
    slab: Superellipsoid | None,
    workspace: Workspace,
    limits: tuple[float, float, float, float, float, float],
    robot_mask: Callable[[NDArray[np.float32]], NDArray[np.bool_]] | None,
    boxes: int,
    margin: float,
    max_grow: float = MAX_GROW,
) -> tuple[FullRes, dict[int, list[Superellipsoid]]]:
    """The full-resolution contract pass (module docstring). ``codes``: the grid's final classes;
    ``groups``: per owner 1.. (the clusters first, ``n_clusters`` of them, then the noise boxes)
    its grid pixels and its shapes (base frame); ``limits``: (min_depth, max_depth,
    support_tolerance, support_margin, jump_abs, jump_rel); ``robot_mask`` the self-filter (base
    points -> bool) or None; ``boxes``: at most this many new boxes; ``margin``: the fit's.
    Returns the result and the grown shapes (cluster -> its parts, base frame, every part listed;
    only grown clusters)."""
    s = f.stride
    min_d, max_d, tol, margin_support, jump_abs, jump_rel = limits
    z = np.ascontiguousarray(depth, dtype=np.float32)
    fu, fv = rays(f.intr, 1)
    valid = valid_mask(z, min_d, max_d)
    full = classify(
        z, valid, fu, fv, f.T_base_camera, workspace, f.table, tol, margin_support, (0.0, 0.0, 0.0)
    )
    T = np.ascontiguousarray(f.T_base_camera, dtype=np.float64)
    gowner = np.zeros(codes.shape, dtype=np.int32)
    g_flat = gowner.reshape(-1)
    for g, (pix, _) in enumerate(groups, start=1):
        g_flat[pix] = g
    gstart, A, expo, slab_k = _shape_arrays([sh for _, sh in groups], slab, T)
    cand, got = _top_up(
        z, full, np.ascontiguousarray(codes), gowner, s, n_clusters, (jump_abs, jump_rel), gstart, A,
        expo, slab_k, fu, fv,
    )  # fmt: skip
    flat = full.reshape(-1)
    gone = np.iinfo(np.int32).min  # a candidate on the robot
    if robot_mask is not None and len(cand):  # the self-filter on the candidates, as on the grid
        on = np.asarray(robot_mask(flat_points(z, cand, f.intr, 1, T)), dtype=np.bool_)
        flat[cand[on]] = ROBOT
        got[on] = gone
    pend = np.flatnonzero((got < 0) & (got != gone))  # positions in cand
    grown: dict[int, list[Superellipsoid]] = {}
    n_grown_pts = n_grown_parts = 0
    left = pend
    shapes = [sh for _, grp in groups for sh in grp]
    if len(pend) and shapes:  # every pending point against every shape at once (a few hundred)
        owner_of = np.repeat(np.arange(1, len(groups) + 1), [len(grp) for _, grp in groups])
        wants = (-1 - got[pend]).astype(np.int64)
        pts = flat_points(z, cand[pend], f.intr, 1, T).astype(np.float64)
        take, factor, lev = grow_to_take(shapes, owner_of, pts, wants, margin, max_grow)  # lev: (S, P)
        for q in np.flatnonzero(factor > 1.0).tolist():
            k = int(owner_of[q])
            parts = grown.setdefault(k, list(groups[k - 1][1]))
            part = shapes[q]
            parts[q - int(np.searchsorted(owner_of, k))] = part.scaled(factor[q])
            n_grown_parts += 1
        flat[cand[pend[take]]] = OBJECT
        got[pend[take]] = wants[take]
        n_grown_pts = int(take.sum())
        # inside some other obstacle after all (as the grid's noise joins one: cover_noise)?
        inside = lev[:, ~take] <= 1.0 - 1e-6
        hit = inside.any(axis=0)
        left = pend[~take]
        if hit.any():
            got[left[hit]] = owner_of[np.argmax(inside, axis=0)][hit]
            flat[cand[left[hit]]] = OBJECT
            left = left[~hit]
    new_boxes: list[Cluster] = []
    span = 0.0
    if len(left):
        fit_pts = flat_points(z, cand[left], f.intr, 1, invert(f.T_camera_fit))
        cells = ClusterOptions.noise_cell, ClusterOptions.noise_cell_max
        new_boxes = cube_boxes(left, fit_pts, cells[0], boxes, cells[1])  # pixels: positions in cand, for now
        for b, c in enumerate(new_boxes, start=len(groups) + 1):
            got[c.pixels] = b
            c.pixels = cand[c.pixels]
            flat[c.pixels] = OBJECT
        rest = cand[left][flat[cand[left]] == CANDIDATE]
        if len(rest):
            flat[rest] = NOISE
            span = float(np.sqrt(3.0) * 0.015)  # each unboxed point lies in one 1.5 cm cube
    order, starts = _group(got, len(groups) + len(new_boxes))
    wg, W = codes.shape[1], z.shape[1]
    pix_of = []
    for g in range(1, len(groups) + len(new_boxes) + 1):
        mine = cand[order[starts[g] : starts[g + 1]]]
        if g <= len(groups):  # its grid pixels, at full resolution, first
            p = groups[g - 1][0]
            mine = np.concatenate([(p // wg) * (s * W) + (p % wg) * s, mine])
        pix_of.append(mine)
    out = FullRes(
        z,
        valid,
        full,
        f.intr,
        {k: pix_of[k - 1] for k in range(1, n_clusters + 1)},
        pix_of[n_clusters:],
        new_boxes,
        n_grown_parts,
        n_grown_pts,
        int(sum(len(c.pixels) for c in new_boxes)),
        span,
    )
    return out, grown


def full_resolution(
    frame: RGBDFrame,
    workspace: Workspace,
    f: FrameState,
    config: Any,
    codes: NDArray[np.uint8],
    clusters: list[Cluster],
    objects: list[PerceivedObstacle],
    noise: list[PerceivedObstacle],
    boxed: list[Cluster],
    robot_mask: Callable[[NDArray[np.float32]], NDArray[np.bool_]] | None,
) -> FullRes:
    """:func:`top_up` on the frame's full depth (``config``: the PerceptionConfig; the rest: the
    grid stage's classes, clusters, object parts and noise boxes, their obstacles in the base
    frame): the grown object parts replace theirs in ``objects`` (in place), the new noise boxes are
    appended to ``noise``, at most ``2 * noise_boxes`` in all."""
    T_base_fit = f.T_base_camera @ f.T_camera_fit
    parts: dict[int, list[int]] = {}
    for n, o in enumerate(objects):
        parts.setdefault(o.object_id or 0, []).append(n)
    groups = [(c.pixels, [objects[n].shape for n in parts.get(k, [])]) for k, c in enumerate(clusters, 1)]
    groups += [(c.pixels, [o.shape]) for c, o in zip(boxed, noise)]
    slab = None if f.table is None else to_frame(f.table.slab, T_base_fit, validate=False)
    scfg = config.segment
    limits = (config.min_depth, config.max_depth, config.support_tolerance, scfg.support_margin)
    more = max(0, ClusterOptions.noise_boxes - len(noise)) + ClusterOptions.noise_boxes
    full, grown = top_up(
        frame.depth, f, codes, groups, len(clusters), slab, workspace,
        (*limits, scfg.jump_abs, scfg.jump_rel), robot_mask, more, config.fit.margin,
    )  # fmt: skip
    for k, shapes in grown.items():
        for n, shape in zip(parts[k], shapes):
            if shape is not objects[n].shape:
                objects[n].stats["full_res_scale"] = float(shape.semi_axes[0] / objects[n].shape.semi_axes[0])
                objects[n].stats["volume"] = shape.volume()
                objects[n].shape = shape
    noise.extend(noise_obstacles(full.new_boxes, T_base_fit, config.fit, first=len(noise) + 1))
    return full
