"""Flying pixels apart from every surface: kept out of the shapes, covered after the fit.

A depth camera reads a mix of both sides at a silhouette: a pixel there may lie anywhere on the
ray between the object and what is behind it, centimetres from either surface, in the free gap
beside the object. The segmentation leaves such pixels out (GRAZING: seen edge-on) and joins them
afterwards to the object they border (:mod:`perception.grow`). Contained by the object's fit, one
of them would inflate the whole part (its scale is uniform: a point 1.5 cm off a can's side grows
the can by about that much on every side, into the gap to its neighbour).

So a point of an object with no valid 8-neighbour on the grid within ``distance`` in depth (a
mix of two surfaces, off both; a surface's neighbours are about a pixel's width apart; the
segmentation may have coded it GRAZING, or grown it in as a small piece) is *apart*: it takes no
part in the fit, and is covered after it, the cheapest way first (:func:`settle`):

1. the part of its own object with the lowest level at the point grows about its centre by
   ``level * (1 + margin) * (1 + 1e-9)``, if that adds at most ``max_grow`` (1.5 mm, about the
   depth noise) to its largest semi-axis (``level`` is homogeneous of degree one in ``p - c``:
   the point ends at level ``<= 1 / (1 + margin)``, and a factor >= 1 only grows the shape, so
   every point it held stays inside; a point further off gets a small box below rather than its
   part pushed out on every side, into the gaps to its neighbours);
2. else it is treated as the grid's noise (:func:`perception.clusters.cover_noise`): an obstacle
   that holds it takes it;
3. else one small box per 1.5 cm cube takes it, within the frame's box budget (the cube doubling,
   up to 12 cm, while more are occupied); what no box takes is NOISE, counted: isolated (no valid
   neighbour within ``distance``), one pixel in size.

Every point set apart and not counted as noise thus ends inside an obstacle, as the contract asks
(docs/perception.md); :func:`perception.result.verify_coverage` re-tests it. (Growing the parts
without the cap for what the box budget leaves, as the fit would have, closed every gap of a
top-down view; a 5 mm cap instead of 1.5 mm left five times the obstacle volume in the gaps.)
The full-resolution pass (:mod:`perception.full_res`) settles its pending points, surface points
between grid pixels, with the same :func:`grow_to_take` and a 5 mm cap (``MAX_GROW``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np
from numpy.typing import NDArray

from motion.superellipsoid import Superellipsoid, levels
from perception.cloud import flat_points
from perception.clusters import Cluster, FrameState
from perception.grow import no_neighbour_within
from perception.result import PerceivedObstacle
from perception.workspace import NOISE, OBJECT

# m: a part grows by at most this on its largest semi-axis to take a point between grid pixels
# (perception.full_res: a surface point; a quarter of a 2 cm gap) ...
MAX_GROW = 0.005
APART_GROW = 0.0015  # m: ... and this to take a flying pixel set apart (about the depth noise at 0.8 m)


@numba.njit(cache=True, nogil=True)
def _apart(
    z: NDArray[np.float32], valid: NDArray[np.bool_], pixels: NDArray[np.intp], distance: np.float32
) -> NDArray[np.bool_]:
    """Which of ``pixels`` (flat) have no valid 8-neighbour within ``distance`` (m) in depth (a
    row's first and last pixel also compare with the flat index before and after: at worst one is
    not set apart)."""
    h, w = z.shape
    zf, vf = z.reshape(-1), valid.reshape(-1)
    n = len(zf)
    out = np.zeros(len(pixels), dtype=np.bool_)
    for t in range(len(pixels)):
        p = pixels[t]
        d = zf[p]
        # most points lie on a surface: a row neighbour within the distance settles them (the
        # pixel before a row's first is the last of the row above: at worst a point kept in its
        # part, as before; no division on this path, it was most of the cost)
        if p > 0 and vf[p - 1] and abs(zf[p - 1] - d) <= distance:
            continue
        if p < n - 1 and vf[p + 1] and abs(zf[p + 1] - d) <= distance:
            continue
        i = p // w
        # every 8-neighbour (the row's two again: not within, as just tested)
        out[t] = no_neighbour_within(zf, vf, i, p - i * w, w, h, float(distance))
    return out


@numba.njit(cache=True, nogil=True)
def _split(
    z: NDArray[np.float32],
    valid: NDArray[np.bool_],
    pixels: NDArray[np.intp],
    points: NDArray[np.float32],
    distance: np.float32,
) -> tuple[NDArray[np.intp], NDArray[np.float32], NDArray[np.intp], NDArray[np.float32]]:
    """``pixels`` (flat) and their ``points`` (k, 3) split into the apart ones (:func:`_apart`) and
    the others, each in its order; in one call (the numpy boolean takes cost more than the test)."""
    apart = _apart(z, valid, pixels, distance)
    n = len(pixels)
    k = int(apart.sum())
    if k == 0 or k == n:  # nothing apart, or nothing but (then they are its shape): no copies
        return pixels, points, pixels[:0], points[:0]
    kp, kq = np.empty(n - k, dtype=pixels.dtype), np.empty((n - k, 3), dtype=points.dtype)
    ap, aq = np.empty(k, dtype=pixels.dtype), np.empty((k, 3), dtype=points.dtype)
    u = v = 0
    for t in range(n):
        if apart[t]:
            ap[v] = pixels[t]
            aq[v, 0], aq[v, 1], aq[v, 2] = points[t, 0], points[t, 1], points[t, 2]
            v += 1
        else:
            kp[u] = pixels[t]
            kq[u, 0], kq[u, 1], kq[u, 2] = points[t, 0], points[t, 1], points[t, 2]
            u += 1
    return kp, kq, ap, aq


@dataclass
class Apart:
    """The points set apart from the clusters (grid pixels, flat) and the cluster each came from
    (1-based, the object id its obstacles carry)."""

    pixels: NDArray[np.intp]
    points: NDArray[np.float32]  # (k, 3) fit frame, as the clusters' points
    owner: NDArray[np.int64]


NONE = Apart(np.zeros(0, dtype=np.intp), np.zeros((0, 3), dtype=np.float32), np.zeros(0, dtype=np.int64))


def set_apart(
    c: Cluster, owner: int, z: NDArray[np.float32], valid: NDArray[np.bool_], distance: float
) -> tuple[NDArray[np.intp], NDArray[np.float32], Apart]:
    """Cluster ``c``'s pixels and points without its flying pixels apart from every surface
    (module docstring), and those, with ``owner`` (the cluster's 1-based index); ``z``, ``valid``:
    the grid's depth and validity, C-contiguous. The cluster is not changed."""
    if distance <= 0 or len(c.pixels) == 0:
        return c.pixels, c.points, NONE
    pts = np.ascontiguousarray(c.points)
    kp, kq, ap, aq = _split(z, valid, c.pixels, pts, np.float32(distance))
    return kp, kq, (Apart(ap, aq, np.full(len(ap), owner, dtype=np.int64)) if len(ap) else NONE)


def on_surface(
    pixels: NDArray[np.intp], z: NDArray[np.float32], valid: NDArray[np.bool_], distance: float
) -> NDArray[np.bool_]:
    """Which of the grid ``pixels`` (flat) are not apart (all when ``distance`` is 0)."""
    if distance <= 0:
        return np.ones(len(pixels), dtype=np.bool_)
    return ~_apart(z, valid, np.ascontiguousarray(pixels, dtype=np.intp), np.float32(distance))


def gather(parts: list[Apart]) -> Apart:
    """The points set apart of every cluster, in one."""
    some = [p for p in parts if len(p.pixels)]
    if not some:
        return NONE
    return Apart(*(np.concatenate([getattr(p, n) for p in some]) for n in ("pixels", "points", "owner")))


def grow_to_take(
    shapes: list[Superellipsoid],
    owner_of: NDArray[np.int64],
    points: NDArray[np.float64],
    wants: NDArray[np.int64],
    margin: float,
    max_grow: float = MAX_GROW,
) -> tuple[NDArray[np.bool_], NDArray[np.float64], NDArray[np.float64]]:
    """Step 1 of the module docstring for ``points`` (k, 3) against ``shapes`` (owner
    ``owner_of[s]``; same frame): point i may grow a part of owner ``wants[i]`` (0: none). Returns
    (which points a growth takes, the factor per shape (1: not grown), the levels (S, k) before
    any growth)."""
    lev = levels(shapes, points)  # (S, k)
    mine = np.where(owner_of[:, None] == wants[None, :], lev, np.inf)  # its object's parts
    best = np.argmin(mine, axis=0)
    need = mine[best, np.arange(len(points))] * (1.0 + margin) * (1.0 + 1e-9)
    cap = 1.0 + max_grow / np.array([float(sh.semi_axes.max()) for sh in shapes])
    take = (wants > 0) & (need <= cap[best])
    factor = np.ones(len(shapes))
    np.maximum.at(factor, best[take], need[take])
    return take, factor, lev


def settle(
    f: FrameState,
    codes: NDArray[np.uint8],
    clusters: list[Cluster],
    objects: list[PerceivedObstacle],
    apart: Apart,
    margin: float,
    max_grow: float = APART_GROW,
) -> int:
    """Step 1 of the module docstring for the points ``apart`` after the fit: the grown parts
    replace theirs in ``objects`` (base frame, in place), the points taken join their cluster
    (OBJECT); the rest are marked NOISE for steps 2 and 3 (:func:`perception.clusters.cover_noise`,
    which joins a point to an obstacle that holds it, else boxes it). Returns how many were
    marked NOISE."""
    if len(apart.pixels) == 0:
        return 0
    flat = codes.reshape(-1)
    owners = set(np.unique(apart.owner).tolist())  # only their own objects' parts may grow: only those tested
    parts = [n for n, o in enumerate(objects) if o.object_id in owners]
    if not parts:
        flat[apart.pixels] = NOISE
        return len(apart.pixels)
    shapes = [objects[n].shape for n in parts]
    owner_of = np.array([objects[n].object_id or 0 for n in parts], dtype=np.int64)
    base = flat_points(f.z, apart.pixels, f.intr, f.stride, f.T_base_camera).astype(np.float64)
    take, factor, _ = grow_to_take(shapes, owner_of, base, apart.owner, margin, max_grow)
    for q in np.flatnonzero(factor > 1.0).tolist():
        o, sh, g = objects[parts[q]], shapes[q], float(factor[q])
        o.shape = sh.scaled(g)
        if "scale" in o.stats:  # level is homogeneous: every level divided by the factor
            o.stats["scale"] *= g
            o.stats["mean_level"] /= g
        o.stats["volume"] = o.shape.volume()
    for k in np.unique(apart.owner[take]).tolist():
        c, mine = clusters[k - 1], take & (apart.owner == k)
        c.pixels = np.concatenate([c.pixels, apart.pixels[mine]])
        c.points = np.concatenate([c.points, apart.points[mine]])
    flat[apart.pixels[take]] = OBJECT
    flat[apart.pixels[~take]] = NOISE
    return int((~take).sum())
