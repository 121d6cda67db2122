"""One RGB-D frame -> the table slab and superellipsoid obstacles in the robot base frame.

Stages (each timed, milliseconds in ``PerceptionResult.timings``):

    cloud    grid depth and validity mask (points are built later, only for the pixels used)
    table    support plane (RANSAC + refinement), table frame, visible region, m = 2 slab
    segment  points above the table -> depth-aware connected components -> supported objects
    fit      superellipsoids per object (containment by construction, splitting)
    (track)  stable ids across frames: :class:`Perceiver`

Use :func:`perceive_frame` for one frame (ids in detection order) or :class:`Perceiver` for a stream
(ids stable across frames of a static scene, the table plane reused as a RANSAC hypothesis).
Bad frames raise :class:`perception.errors.FrameError` with the frame's path; catch
:class:`perception.errors.PerceptionError` to skip a frame and go on.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from motion.superellipsoid import Superellipsoid
from perception.cloud import flat_points, grid_depth, rays, seen_through, valid_mask
from perception.errors import FrameError
from perception.fit import FitConfig, fit_object
from perception.frames import Intrinsics, RGBDFrame
from perception.geometry import centroid, in_convex_hull, invert, transform
from perception.segment import SegmentConfig, object_mask, segment, split_footprint
from perception.table import Plane, TableConfig, find_table


@dataclass(frozen=True)
class PerceptionConfig:
    """All perception parameters (metres unless stated)."""

    stride: int = 1  # process every stride-th pixel (1 = full resolution)
    min_depth: float = 0.15
    max_depth: float = 3.0
    max_pixels: int = 1_300_000  # larger frames are processed at a coarser stride (with a warning)
    min_valid: int = 500  # fewer valid depth readings than this: the frame is unusable
    workspace: tuple[tuple[float, float, float], tuple[float, float, float]] | None = None  # base-frame box
    table: TableConfig = field(default_factory=TableConfig)
    segment: SegmentConfig = field(default_factory=SegmentConfig)
    fit: FitConfig = field(default_factory=FitConfig)
    track_distance: float = 0.06  # m, an object within this of a tracked one keeps its id
    track_keep: int = 5  # frames an unseen object keeps its id

    def with_margin(self, margin: float) -> PerceptionConfig:
        return replace(self, fit=replace(self.fit, margin=margin))


@dataclass
class PerceivedObstacle:
    """One superellipsoid obstacle in the robot base frame."""

    id: str
    label: str  # "table" or "object"
    shape: Superellipsoid
    object_id: int | None = None  # objects: the tracked object it belongs to
    part: int = 0  # index of the part within its object (lowest first)
    points: int = 0  # observed points it was fitted to
    stats: dict[str, float] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """Scene-file obstacle keys (``id``, ``center``, ``semi_axes``, ``m``, ``rotation`` [w, x, y, z])
        plus ``label``, ``object``, ``part``, ``points`` and ``fit`` statistics."""
        out: dict[str, Any] = {"id": self.id, **self.shape.to_dict()}
        out.setdefault("rotation", [1.0, 0.0, 0.0, 0.0])
        out["label"] = self.label
        if self.object_id is not None:
            out["object"] = self.object_id
            out["part"] = self.part
        out["points"] = self.points
        out["fit"] = {k: round(float(v), 6) for k, v in self.stats.items()}
        return out


def obstacle_id(object_id: int, part: int) -> str:
    """``obj3`` for an object's first part, ``obj3.1``, ``obj3.2`` ... for the others."""
    return f"obj{object_id}" if part == 0 else f"obj{object_id}.{part}"


@dataclass
class PerceptionResult:
    """What one frame yields. Positions in the robot base frame (metres)."""

    index: int
    name: str
    stamp: float
    T_base_camera: NDArray[np.float64]  # the pose used: given, or estimated from the table
    pose_source: str  # "given" or "table" (base frame placed on the table, z up, under the optical axis)
    table: PerceivedObstacle
    objects: list[PerceivedObstacle]
    plane: Plane  # table plane in the camera frame
    stride: int
    timings: dict[str, float]  # milliseconds per stage and "total"
    stats: dict[str, Any]
    warnings: list[str] = field(default_factory=list)
    # internals for point labels, verification and display
    _z: NDArray[np.float32] | None = None  # (h, w) grid depth, metres (may share the frame's depth array)
    _valid: NDArray[np.bool_] | None = None
    _intrinsics: Intrinsics | None = None
    _object_pixels: dict[int, NDArray[np.intp]] = field(
        default_factory=dict
    )  # object id -> flat grid indices
    _object_points: dict[int, NDArray[np.float32]] = field(default_factory=dict)  # table frame
    _object_centres: dict[int, NDArray[np.float64]] = field(default_factory=dict)  # centroids, base frame
    _T_base_table: NDArray[np.float64] | None = None

    @property
    def obstacles(self) -> list[PerceivedObstacle]:
        """The table first, then every object part."""
        return [self.table, *self.objects]

    @property
    def object_ids(self) -> list[int]:
        return sorted({o.object_id for o in self.objects if o.object_id is not None})

    def to_dict(self) -> dict[str, Any]:
        """The ``ppc perceive --json`` line."""
        return {
            "frame": self.index,
            "name": self.name,
            "stamp": self.stamp,
            "T_base_camera": np.round(self.T_base_camera, 9).tolist(),
            "pose_source": self.pose_source,
            "obstacles": [o.to_dict() for o in self.obstacles],
            "timings_ms": {k: round(v, 3) for k, v in self.timings.items()},
            "stats": self.stats,
            "warnings": self.warnings,
        }

    def object_points(self) -> dict[int, NDArray[np.float64]]:
        """Observed points of each object (object id -> (k, 3), base frame)."""
        T = self._T_base_table
        return {oid: transform(T, p.astype(np.float64)) for oid, p in self._object_points.items()}

    def point_labels(self) -> NDArray[np.int32]:
        """(h, w) per processing-grid pixel: object id (>= 1), 0 table (plane inlier band), -1 other."""
        assert self._z is not None and self._valid is not None and self._intrinsics is not None
        out = np.full(self._valid.shape, -1, dtype=np.int32)
        fu, fv = rays(self._intrinsics, self.stride)
        band = self._valid & (
            np.abs(self.plane.height_grid(self._z, fu, fv)) < np.float32(self.stats["table_band"])
        )
        out[band] = 0
        flat = out.reshape(-1)
        for oid, pix in self._object_pixels.items():
            flat[pix] = oid
        return out

    def cloud(self) -> tuple[NDArray[np.float32], NDArray[np.int32]]:
        """Valid points (k, 3) in the base frame and their labels (see :meth:`point_labels`)."""
        assert self._z is not None and self._valid is not None and self._intrinsics is not None
        labels = self.point_labels()[self._valid]
        pts = flat_points(
            self._z, np.flatnonzero(self._valid), self._intrinsics, self.stride, self.T_base_camera
        )
        return pts, labels

    def relabel(self, mapping: dict[int, int]) -> None:
        """Rename object ids (old -> new), e.g. after tracking."""
        for o in self.objects:
            if o.object_id is not None:
                o.object_id = mapping[o.object_id]
                o.id = obstacle_id(o.object_id, o.part)
        self._object_pixels = {mapping[o]: p for o, p in self._object_pixels.items()}
        self._object_points = {mapping[o]: p for o, p in self._object_points.items()}
        self._object_centres = {mapping[o]: c for o, c in self._object_centres.items()}


def to_frame(shape: Superellipsoid, T: NDArray[np.float64], *, validate: bool = True) -> Superellipsoid:
    """A shape expressed in another frame: ``T`` maps the shape's frame to the new one (4x4).
    ``validate=False`` skips the shape's checks, for a ``T`` known to be rigid (the perception's own)."""
    R = T[:3, :3]
    center, rotation = R @ shape.center + T[:3, 3], R @ shape.rotation
    if validate:
        return Superellipsoid(center, shape.semi_axes, shape.exponent, rotation)
    return Superellipsoid.trusted(center, shape.semi_axes, shape.exponent, rotation)


def _check_frame(frame: RGBDFrame) -> NDArray[np.float64] | None:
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


def _free_space(
    z: NDArray[np.float32],
    valid: NDArray[np.bool_],
    intr: Intrinsics,
    stride: int,
    T_camera_table: NDArray[np.float64],
) -> Any:
    """Visibility test for the fitter: table-frame points the camera saw through or saw (the
    depth read at their pixel is beyond them, or on them within 5 mm + 1 %: a virtual point on the
    visible table under a lamp's shade is not inside anything); points out of view or without a
    reading are not free (unknown is treated as possibly solid)."""

    def free(points: NDArray[np.float64]) -> NDArray[np.bool_]:
        return seen_through(points, T_camera_table, intr, stride, z, valid, 0.005, 0.01)

    return free


def perceive_frame(
    frame: RGBDFrame, config: PerceptionConfig | None = None, *, prior: Plane | None = None
) -> PerceptionResult:
    """Perceive one frame: table slab and object obstacles in the base frame. Object ids are
    1, 2, ... in detection order (use :class:`Perceiver` for ids stable across frames).

    ``prior``: a table plane (camera frame) from an earlier frame, tried as a RANSAC hypothesis."""
    config = config or PerceptionConfig()
    t_start = time.perf_counter()
    T_given = _check_frame(frame)
    where = frame.source or f"frame {frame.index}"
    warnings: list[str] = []
    h_full, w_full = frame.depth.shape
    stride = max(1, int(config.stride))
    if h_full * w_full / stride**2 > config.max_pixels:
        stride = math.ceil(math.sqrt(h_full * w_full / config.max_pixels))
        warnings.append(
            f"{where}: {w_full}x{h_full} is larger than expected; processed every {stride}th pixel"
        )
    area = stride * stride  # full-resolution pixels per grid pixel
    intr = frame.intrinsics

    # -- cloud: grid depth and validity; points are built only where a stage needs them (perception.cloud)
    t = time.perf_counter()
    z = grid_depth(frame.depth, stride)
    valid = valid_mask(z, config.min_depth, config.max_depth)
    n_valid = int(np.count_nonzero(valid))
    if n_valid * area < config.min_valid:
        raise FrameError(
            f"{where}: no usable depth ({n_valid * area} readings in {config.min_depth:g}-{config.max_depth:g} m; "
            "all-zero, NaN or out of range)"
        )
    t_cloud = time.perf_counter() - t

    # -- table
    t = time.perf_counter()
    given = T_given is not None
    tcfg = config.table
    if stride > 1:  # keep the table's sampling in full-resolution pixels
        tcfg = replace(
            tcfg,
            sample_stride=max(1, tcfg.sample_stride // stride),
            refine_stride=max(1, tcfg.refine_stride // stride),
            region_stride=max(1, tcfg.region_stride // stride),
        )
    try:
        table = find_table(z, valid, intr, stride, T_given, tcfg, prior)
    except FrameError as exc:
        raise FrameError(f"{where}: {exc}") from None
    T_camera_table = table.T_camera_table
    T_base_camera = T_given if T_given is not None else invert(T_camera_table)
    T_base_table = T_base_camera @ T_camera_table
    t_table = time.perf_counter() - t

    # -- segment
    t = time.perf_counter()
    scfg = config.segment
    mask, n_grazing = object_mask(z, valid, intr, stride, table.plane.normal, table.plane.offset, scfg)
    n_outside = 0
    if config.workspace is not None:
        flat = np.flatnonzero(mask)
        pb = flat_points(z, flat, intr, stride, T_base_camera)
        lo, hi = np.asarray(config.workspace[0], np.float32), np.asarray(config.workspace[1], np.float32)
        out = ~np.all((pb >= lo) & (pb <= hi), axis=1)
        mask.reshape(-1)[flat[out]] = False
        n_outside = int(out.sum())
    segs = segment(mask, z, scfg)
    T_table_camera = invert(T_camera_table)
    pts_all = flat_points(z, segs.order, intr, stride, T_table_camera)  # grouped by component, table frame
    cam_in_table = T_table_camera[:3, 3]
    min_pixels = max(3, int(scfg.min_pixels / area))
    kept: list[
        tuple[NDArray[np.intp], NDArray[np.float32], NDArray[np.float64]]
    ] = []  # (grid pixels, table-frame points, centroid)
    n_noise = n_unsupported = 0
    for label in range(1, len(segs.counts)):
        count = int(segs.counts[label])
        if count < min_pixels:
            n_noise += count
            continue
        pts = pts_all[segs.starts[label] : segs.starts[label + 1]]
        pix = segs.pixels(label)
        probe = pts[:: max(1, count // 64), :2]
        inside = in_convex_hull(table.hull, probe, scfg.support_margin)
        mid = centroid(pts)
        centroid_in = in_convex_hull(table.hull, mid[None, :2], scfg.support_margin)[0]
        if inside.mean() < scfg.support_fraction and not centroid_in:
            n_unsupported += count
            continue
        groups = split_footprint(pts, scfg.footprint_cell, min_pixels)
        if groups.max() == 0:
            kept.append((pix, pts, mid))
        else:
            for g in range(int(groups.max()) + 1):
                sel = groups == g
                kept.append((pix[sel], pts[sel], centroid(pts[sel])))
    t_segment = time.perf_counter() - t

    # -- fit
    t = time.perf_counter()
    objects: list[PerceivedObstacle] = []
    obj_pix: dict[int, NDArray[np.intp]] = {}
    obj_pts: dict[int, NDArray[np.float32]] = {}
    obj_mid: dict[int, NDArray[np.float64]] = {}
    fit_ms: list[float] = []
    free = _free_space(z, valid, intr, stride, T_camera_table)
    for k, (pix, pts, mid) in enumerate(kept, start=1):
        fit = fit_object(pts, mid[:2] - cam_in_table[:2], config.fit, free)
        fit_ms.append(fit.ms)
        obj_pix[k] = pix
        obj_pts[k] = pts
        obj_mid[k] = transform(T_base_table, mid)
        for p, part in enumerate(fit.parts):
            stats = {
                "scale": part.scale,
                "mean_level": part.mean_level,
                "volume": part.shape.volume(),
                "support": part.support,
                "margin": config.fit.margin,
            }
            shape = to_frame(part.shape, T_base_table, validate=False)  # rigid by construction
            objects.append(PerceivedObstacle(obstacle_id(k, p), "object", shape, k, p, part.points, stats))
    t_fit = time.perf_counter() - t

    slab = to_frame(table.slab, T_base_table, validate=False)
    table_obs = PerceivedObstacle(
        "table",
        "table",
        slab,
        None,
        0,
        table.n_points * area,
        {"volume": slab.volume(), "planes_found": table.candidates},
    )
    n_obj_pts = sum(len(p) for p in obj_pts.values())
    stats: dict[str, Any] = {
        "stride": stride,
        "valid_points": n_valid,
        "table_points": table.n_points,
        "table_band": tcfg.inlier_threshold,
        "above_table_points": len(segs.order),
        "object_points": n_obj_pts,
        "noise_points": n_noise,
        "grazing_points": int(n_grazing),
        "unsupported_points": n_unsupported,
        "outside_workspace_points": n_outside,
        "objects": len(kept),
        "obstacles": len(objects) + 1,
        "fit_ms": [round(ms, 3) for ms in fit_ms],  # per object, in detection order
        "fit_ms_max": max(fit_ms, default=0.0),
        "fit_ms_mean": float(np.mean(fit_ms)) if fit_ms else 0.0,
        "table_height": table.plane.offset,
    }
    timings = {
        "cloud": t_cloud * 1e3,
        "table": t_table * 1e3,
        "segment": t_segment * 1e3,
        "fit": t_fit * 1e3,
        "total": (time.perf_counter() - t_start) * 1e3,
    }
    return PerceptionResult(
        frame.index,
        frame.name,
        float(frame.stamp),
        T_base_camera,
        "given" if given else "table",
        table_obs,
        objects,
        table.plane,
        stride,
        timings,
        stats,
        warnings,
        z,
        valid,
        intr,
        obj_pix,
        obj_pts,
        obj_mid,
        T_base_table,
    )


def containment(result: PerceptionResult, margin: float = 0.0) -> float:
    """Fraction of the observed object points inside (``level <= 1 + margin``) at least one obstacle
    of their own object; 1.0 when there are no object points."""
    total = inside = 0
    for oid, pts in result.object_points().items():
        ok = np.zeros(len(pts), dtype=bool)
        for o in result.objects:
            if o.object_id == oid:
                ok |= o.shape.contains(pts, margin)
        total += len(pts)
        inside += int(ok.sum())
    return 1.0 if total == 0 else inside / total


@dataclass
class _Track:
    id: int
    center: NDArray[np.float64]
    missed: int = 0


class Perceiver:
    """Perception over a stream: stable object ids (nearest tracked centre within
    ``track_distance``, greedy by distance; an unseen object keeps its id for ``track_keep``
    frames) and the last table plane reused as a RANSAC hypothesis."""

    def __init__(self, config: PerceptionConfig | None = None):
        self.config = config or PerceptionConfig()
        self.tracks: list[_Track] = []
        self.next_id = 1
        self.plane: Plane | None = None

    def perceive(self, frame: RGBDFrame) -> PerceptionResult:
        """Like :func:`perceive_frame`, with tracked ids. A frame that raises leaves the state as it was."""
        t0 = time.perf_counter()
        result = perceive_frame(frame, self.config, prior=self.plane)
        self.plane = result.plane
        self._track(result)
        result.timings["track"] = (time.perf_counter() - t0) * 1e3 - result.timings["total"]
        result.timings["total"] += result.timings["track"]
        return result

    def _track(self, result: PerceptionResult) -> None:
        centres = dict(result._object_centres)
        pairs = sorted(
            (float(np.linalg.norm(c - tr.center)), oid, k)
            for oid, c in centres.items()
            for k, tr in enumerate(self.tracks)
        )
        mapping: dict[int, int] = {}
        used: set[int] = set()
        for dist, oid, k in pairs:
            if dist > self.config.track_distance:
                break
            if oid in mapping or k in used:
                continue
            mapping[oid] = self.tracks[k].id
            used.add(k)
            self.tracks[k].center = centres[oid]
            self.tracks[k].missed = 0
        for k, tr in enumerate(self.tracks):
            if k not in used:
                tr.missed += 1
        self.tracks = [tr for tr in self.tracks if tr.missed <= self.config.track_keep]
        for oid in sorted(centres):
            if oid not in mapping:
                mapping[oid] = self.next_id
                self.tracks.append(_Track(self.next_id, centres[oid]))
                self.next_id += 1
        result.relabel(mapping)
        result.objects.sort(key=lambda o: (o.object_id, o.part))


def warm_up() -> None:
    """Compile (or load from the cache) every numba kernel of the pipeline for the argument types a
    real frame gives them, by perceiving a small rendered frame: a camera 0.8 m straight above a
    table, off its axis a 6 cm high L-shaped block (resting on the table, seen from an angle,
    split in two)."""
    intr = Intrinsics(96, 72, 70.0, 70.0, 47.5, 35.5, 1000.0)
    depth = np.full((intr.height, intr.width), 0.8, dtype=np.float32)
    depth[8:14, 56:88] = depth[8:40, 56:62] = 0.74
    T = np.diag([1.0, -1.0, -1.0, 1.0])  # camera z down the base's -z
    T[2, 3] = 0.8
    result = Perceiver().perceive(RGBDFrame(depth, intr, None, T, name="warm-up"))
    containment(result)
