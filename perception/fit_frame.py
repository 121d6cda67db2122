"""One frame's clusters -> superellipsoid obstacles in the robot base frame (perception.perceive's
fit stage).

A cluster with a box (few points) gets :func:`perception.fit.fit_box`; the others
:func:`perception.fit.fit_object` (standing ones with their hidden back and bottom, carved where
the camera saw through). The searched objects are fitted on ``workers`` threads
(:mod:`perception.pool`), the boxes built on the calling thread meanwhile; the obstacles are
assembled in cluster order, so the output is the same whatever the worker count. Containment is the
fit's own (perception.fit's docstring): nothing here changes a shape but its frame (rigid).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import replace
from functools import lru_cache

import numpy as np
from numpy.typing import NDArray

from motion.superellipsoid import Superellipsoid
from perception.cloud import seen_through
from perception.clusters import Cluster, ClusterOptions, FrameState
from perception.fit import FitConfig, FittedPart, ObjectFit, box_shapes, fit_object
from perception.fit_kernels import take_core
from perception.flying import NONE, Apart, gather, on_surface, set_apart
from perception.geometry import invert
from perception.pool import default_workers, run_ordered
from perception.result import PerceivedObstacle, obstacle_id
from perception.workspace import CANDIDATE, OBJECT

__all__ = ["fit_clusters"]


@lru_cache(maxsize=64)
def _volume_factors(m: float) -> tuple[float, float]:
    """``Gamma(1 + e)^3`` and ``Gamma(1 + 3e)``, e = 1/(2m): Superellipsoid.volume's factors by the
    same expressions (so ``prod(2a) * f0 / f1`` is its value bit for bit)."""
    e = 1.0 / (2.0 * m)
    return math.gamma(1 + e) ** 3, math.gamma(1 + 3 * e)


PROBE = 1600  # points of each cluster a neighbour offers (with 400 the nearest one on a box's face
# lay up to 1 cm off the foot of the normal from a can 4.5 cm away: the can faced it turned 13 deg)


def neighbours(
    clusters: list[Cluster],
    reach: float,
    surface: Callable[[NDArray[np.intp]], NDArray[np.bool_]] | None = None,
) -> Callable[[int], NDArray[np.float32]]:
    """For cluster k, ``neighbours(...)(k)``: horizontal positions (n, 2; fit frame, float32) of a probe
    (``PROBE`` points) of every other cluster whose footprint box is within ``reach`` (m) of its
    own, the points a round part of it faces (perception.fit.fit_object's ``near``); ``surface``:
    grid pixels -> which are on a surface (a part faces its neighbours' surfaces, not their flying
    pixels; a cluster with none on a surface keeps its whole probe). The boxes are found here,
    each cluster's points gathered when asked (on the fit's worker)."""
    none = np.empty((0, 2), dtype=np.float32)
    if len(clusters) < 2:
        return lambda k: none
    steps = [max(1, len(c.points) // PROBE) for c in clusters]
    every = np.concatenate([c.points[::n, :2] for c, n in zip(clusters, steps)])  # float32: fit_object widens
    sizes = np.array([-(-len(c.points) // n) for c, n in zip(clusters, steps)])
    starts = np.cumsum(sizes) - sizes
    if surface is not None:  # one call over every probe
        on = surface(np.concatenate([c.pixels[::n] for c, n in zip(clusters, steps)]))
        on |= np.repeat(np.add.reduceat(on, starts) == 0, sizes)
        # compress: a boolean index of a (n, 2) array costs 10 times more (numpy 2)
        every, sizes = np.compress(on, every, axis=0), np.add.reduceat(on, starts)
        starts = np.cumsum(sizes) - sizes
    ends = starts + sizes
    lo, hi = np.minimum.reduceat(every, starts, axis=0), np.maximum.reduceat(every, starts, axis=0)
    apart = np.maximum(np.maximum(lo[:, None] - hi[None], lo[None] - hi[:, None]), 0.0)
    near = np.hypot(apart[..., 0], apart[..., 1]) <= reach
    np.fill_diagonal(near, False)
    return lambda k: np.concatenate([every[starts[j] : ends[j]] for j in np.flatnonzero(near[k])] or [none])


_Part = tuple[int, Cluster, int, FittedPart]  # cluster index (1-based), cluster, part index, part


def _to_base(T: NDArray[np.float64], parts: list[_Part], margin: float) -> list[PerceivedObstacle]:
    """The parts' obstacles, their shapes in the base frame (``T``: fit -> base, rigid), in one
    batched product: each 3x3 slice is the very product :func:`perception.result.to_frame` takes
    (``R @ c + t``, ``R @ rotation``: the same BLAS call per slice), so the values are the same bit
    for bit; so are the volumes (Superellipsoid.volume's arithmetic, its factors cached per m)."""
    if not parts:
        return []
    R, t = T[:3, :3], T[:3, 3]
    centres = (R @ np.array([q[3].shape.center for q in parts])[:, :, None])[:, :, 0] + t
    rotations = R @ np.array([q[3].shape.rotation for q in parts])
    prods = np.prod(2.0 * np.array([q[3].shape.semi_axes for q in parts]), axis=1)
    out = []
    for i, (k, c, p, part) in enumerate(parts):
        m = part.shape.exponent
        f0, f1 = _volume_factors(m)
        stats = {
            "scale": part.scale,
            "mean_level": part.mean_level,
            "volume": float(prods[i] * f0 / f1),
            "support": part.support,
            "margin": margin,
        }
        shape = Superellipsoid.trusted(centres[i], part.shape.semi_axes, m, rotations[i])  # rigid T
        out.append(
            PerceivedObstacle(obstacle_id(k, p), "object", shape, k, p, part.points, stats, c.standing)
        )
    return out


def fit_clusters(
    f: FrameState,
    clusters: list[Cluster],
    fit_config: FitConfig,
    workers: int,
    codes: NDArray[np.uint8],
    apart_distance: float = 0.0,
) -> tuple[list[PerceivedObstacle], list[float], Apart]:
    """Superellipsoids around every cluster, in the base frame (obstacles in cluster order, an
    object's parts in its fit's order), and each cluster's fit time (ms; 0 for a box); its pixels
    marked OBJECT. The searched objects are fitted on ``workers`` threads (0: the default,
    perception.pool), the boxes built on this thread meanwhile."""
    T_base_fit = f.T_base_camera @ f.T_camera_fit
    cam_in_fit = invert(f.T_camera_fit)[:3, 3]
    free_cfg = replace(fit_config, extend_to_table=False, hidden_depth=False)

    def free(points: NDArray[np.float64]) -> NDArray[np.bool_]:  # what the camera saw through (carving)
        return seen_through(points, f.T_camera_fit, f.intr, f.stride, f.z, f.valid, 0.005, 0.01)

    flat_codes = codes.reshape(-1)

    z, valid = np.ascontiguousarray(f.z), np.ascontiguousarray(f.valid)
    surface = (lambda p: on_surface(p, z, valid, apart_distance)) if apart_distance > 0 else None
    nearby = neighbours(clusters, fit_config.neighbour_range, surface)
    aparts = [NONE] * len(clusters)
    kept: dict[int, tuple[NDArray[np.intp], NDArray[np.float32]]] = {}

    def searched(k: int) -> ObjectFit:
        c = clusters[k]
        pixels, points, aparts[k] = set_apart(c, k + 1, z, valid, apart_distance)  # its flying pixels out
        kept[k] = pixels, points  # the cluster's own after the pool
        # the core (the rest: attached flying pixels and rim) read and the pixels marked OBJECT in
        # one compiled pass (the fit reads the mask, not the codes); on a worker: the clusters'
        # pixels are disjoint, so each thread reads and writes only its own
        core, plain = take_core(flat_codes, pixels, CANDIDATE, OBJECT)
        mask = None if plain else core
        if c.standing:
            return fit_object(points, c.mid[:2] - cam_in_fit[:2], fit_config, free, core=mask, near=nearby(k))
        return fit_object(points, None, free_cfg, None, core=mask, near=nearby(k))

    jobs = [k for k, c in enumerate(clusters) if c.box is None]
    boxed = [k for k, c in enumerate(clusters) if c.box is not None]
    fits: list[ObjectFit | None] = [None] * len(clusters)

    def box_all() -> None:  # on this thread while the pool fits the searched objects
        if not boxed:
            return
        for k in boxed:
            flat_codes[clusters[k].pixels] = OBJECT
        lo = np.array([clusters[k].box[0] for k in boxed], dtype=np.float64)  # type: ignore[index]
        hi = np.array([clusters[k].box[1] for k in boxed], dtype=np.float64)  # type: ignore[index]
        centres, axes, m, scale = box_shapes(lo, hi, fit_config)
        eye = np.eye(3)
        for i, k in enumerate(boxed):
            shape = Superellipsoid.trusted(centres[i], axes[i], m, eye)
            part = FittedPart(shape, len(clusters[k].points), 8, scale, 1.0 / scale)  # as fit_box's
            fits[k] = ObjectFit([part], 0.0, 0.0, 0.0)

    weights = [len(clusters[k].points) for k in jobs]
    fitted = run_ordered(searched, jobs, weights, default_workers(workers), box_all)
    for k, (pixels, points) in kept.items():
        clusters[k].pixels, clusters[k].points = pixels, points
    it = iter(fitted)
    done = [fit if fit is not None else next(it) for fit in fits]  # the searched ones in cluster order
    parts = [(k + 1, clusters[k], p, part) for k, fit in enumerate(done) for p, part in enumerate(fit.parts)]
    return _to_base(T_base_fit, parts, fit_config.margin), [fit.ms for fit in done], gather(aparts)


def noise_obstacles(
    boxed: list[Cluster], T: NDArray[np.float64], fit_config: FitConfig, first: int = 1
) -> list[PerceivedObstacle]:
    """The boxes of the noise left uncovered (perception.clusters.cover_noise; the full-resolution
    pass's, perception.full_res), ``noise<first>``, ...: :func:`perception.fit.fit_box`'s shapes,
    at least ``ClusterOptions.noise_semi_axis`` wide, in the base frame (``T``: fit -> base,
    rigid), batched as :func:`_to_base` (the same values as one ``to_frame(fit_box(...).shape)``
    each)."""
    if not boxed:
        return []
    lo = np.array([c.box[0] for c in boxed], dtype=np.float64)  # type: ignore[index]
    hi = np.array([c.box[1] for c in boxed], dtype=np.float64)  # type: ignore[index]
    centres, axes, m, _ = box_shapes(
        lo, hi, replace(fit_config, min_semi_axis=ClusterOptions.noise_semi_axis)
    )
    R, t = T[:3, :3], T[:3, 3]
    centres = (R @ centres[:, :, None])[:, :, 0] + t
    rotations = R @ np.broadcast_to(np.eye(3), (len(boxed), 3, 3))
    return [
        PerceivedObstacle(
            f"noise{first + j}",
            "object",
            Superellipsoid.trusted(centres[j], axes[j], m, rotations[j]),
            None,
            0,
            len(c.points),
            {},
            False,
        )
        for j, c in enumerate(boxed)
    ]
