"""What perceiving one frame yields: obstacles in the robot base frame, the contract's figures,
the warnings, and the per-pixel classes (for point labels, verification and display)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from motion.superellipsoid import Superellipsoid
from perception.cloud import flat_points
from perception.clusters import Cluster, FrameState
from perception.frames import Intrinsics, RGBDFrame
from perception.geometry import transform
from perception.table import Plane
from perception.workspace import SLAB, SUPPORT, Coverage


@dataclass
class PerceivedObstacle:
    """One superellipsoid obstacle in the robot base frame."""

    id: str
    label: str  # "table" or "object" (anything in the workspace that is not the support; the boxes
    # around isolated noise, ids "noise1", ... and no object_id: perception.clusters.cover_noise)
    shape: Superellipsoid
    object_id: int | None = None  # objects: the tracked object it belongs to
    part: int = 0  # index of the part within its object (lowest first)
    points: int = 0  # observed points it was fitted to
    stats: dict[str, float] = field(default_factory=dict)
    standing: bool = True  # objects: stands on the support (bottom and hidden back filled)

    def to_dict(self) -> dict[str, Any]:
        """Scene-file obstacle keys (``id``, ``center``, ``semi_axes``, ``m``, ``rotation`` [w, x, y, z])
        plus ``label``, ``object``, ``part``, ``standing``, ``points`` and ``fit`` statistics."""
        out: dict[str, Any] = {"id": self.id, **self.shape.to_dict()}
        out.setdefault("rotation", [1.0, 0.0, 0.0, 0.0])
        out["label"] = self.label
        if self.object_id is not None:
            out["object"] = self.object_id
            out["part"] = self.part
            out["standing"] = self.standing
        out["points"] = self.points
        out["fit"] = {k: round(float(v), 6) for k, v in self.stats.items()}
        return out


def obstacle_id(object_id: int, part: int) -> str:
    """``obj3`` for an object's first part, ``obj3.1``, ``obj3.2`` ... for the others."""
    return f"obj{object_id}" if part == 0 else f"obj{object_id}.{part}"


@dataclass
class Grid:
    """The pixel grid the contract is reported and verified on (for labels, verification and
    display): the full-resolution image (stride 1) when a frame processed on a coarser grid was
    topped up per pixel (perception.full_res), else the processing grid."""

    depth: NDArray[np.float32]  # (h, w) metres (may share the frame's depth array)
    valid: NDArray[np.bool_]
    codes: NDArray[np.uint8]  # (h, w) class of each pixel (perception.workspace)
    intrinsics: Intrinsics
    stride: int


@dataclass
class PerceptionResult:
    """What one frame yields. Positions in the robot base frame (metres)."""

    index: int
    name: str
    stamp: float
    T_base_camera: NDArray[np.float64]  # the pose used: given, estimated from the table, or the camera's
    pose_source: str  # "given", "table" (base frame on the table, z up) or "camera" (no pose, no table)
    table: PerceivedObstacle | None  # None: no support surface trusted (every workspace point an obstacle)
    objects: list[PerceivedObstacle]
    plane: Plane | None  # support plane in the camera frame (None: none trusted)
    stride: int
    timings: dict[str, float]  # milliseconds per stage and "total"
    stats: dict[str, Any]
    coverage: Coverage
    warnings: list[str] = field(default_factory=list)
    grid: Grid | None = None  # full resolution after the top-up; ``stride``: the processing grid's
    object_pixels: dict[int, NDArray[np.intp]] = field(default_factory=dict)  # id -> flat indices in grid
    object_points_fit: dict[int, NDArray[np.float32]] = field(
        default_factory=dict
    )  # fitted (grid), fit frame
    object_centres: dict[int, NDArray[np.float64]] = field(default_factory=dict)  # centroids, base frame
    T_base_fit: NDArray[np.float64] = field(default_factory=lambda: np.eye(4))  # fit frame -> base
    noise: list[PerceivedObstacle] = field(default_factory=list)  # boxes around isolated noise
    noise_pixels: list[NDArray[np.intp]] = field(default_factory=list)  # each one's grid pixels

    @property
    def obstacles(self) -> list[PerceivedObstacle]:
        """The table (when trusted) first, then every object part, then the noise boxes."""
        return ([self.table] if self.table is not None else []) + self.objects + self.noise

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
            "coverage": self.coverage.to_dict(),
            "timings_ms": {k: round(v, 3) for k, v in self.timings.items()},
            "stats": self.stats,
            "warnings": self.warnings,
        }

    def object_points(self) -> dict[int, NDArray[np.float64]]:
        """Observed points of each object (object id -> (k, 3), base frame)."""
        T = self.T_base_fit
        return {
            oid: np.asarray(transform(T, p.astype(np.float64)), dtype=np.float64)
            for oid, p in self.object_points_fit.items()
        }

    def point_labels(self) -> NDArray[np.int32]:
        """(h, w) per processing-grid pixel: object id (>= 1), 0 support (on it or inside the
        slab), -1 other."""
        assert self.grid is not None
        codes = self.grid.codes
        out = np.full(codes.shape, -1, dtype=np.int32)
        out[(codes == SUPPORT) | (codes == SLAB)] = 0
        flat = out.reshape(-1)
        for oid, pix in self.object_pixels.items():
            flat[pix] = oid
        return out

    def cloud(self) -> tuple[NDArray[np.float32], NDArray[np.int32]]:
        """Valid points (k, 3) in the base frame and their labels (see :meth:`point_labels`)."""
        assert self.grid is not None
        g = self.grid
        labels = self.point_labels()[g.valid]
        pts = flat_points(g.depth, np.flatnonzero(g.valid), g.intrinsics, g.stride, self.T_base_camera)
        return pts, labels

    def relabel(self, mapping: dict[int, int]) -> None:
        """Rename object ids (old -> new), e.g. after tracking."""
        for o in self.objects:
            if o.object_id is not None:
                o.object_id = mapping[o.object_id]
                o.id = obstacle_id(o.object_id, o.part)
        self.object_pixels = {mapping[o]: p for o, p in self.object_pixels.items()}
        self.object_points_fit = {mapping[o]: p for o, p in self.object_points_fit.items()}
        self.object_centres = {mapping[o]: c for o, c in self.object_centres.items()}


# long: assembles every field of the result in one place
def build_result(
    frame: RGBDFrame,
    f: FrameState,
    clusters: list[Cluster],
    objects: list[PerceivedObstacle],
    fit_ms: list[float],
    codes: NDArray[np.uint8],
    coverage: Coverage,
    timings: dict[str, float],
    table_band: float,
    support_tolerance: float,
) -> PerceptionResult:
    """Assemble a frame's result (perception.perceive): the table obstacle, statistics, internals
    for labels and checks; ``table_band`` and ``support_tolerance`` (m) are reported. (Long only
    by the list of statistics it fills.)"""
    T_base_fit = f.T_base_camera @ f.T_camera_fit
    table_obs = None
    if f.table is not None:
        slab = to_frame(f.table.slab, T_base_fit, validate=False)
        table_obs = PerceivedObstacle(
            "table",
            "table",
            slab,
            None,
            0,
            f.table.n_points * f.area,
            {"volume": slab.volume(), "planes_found": f.table.candidates},
        )
    stats: dict[str, Any] = {
        "stride": f.stride,
        "valid_points": coverage.valid,
        "support": "trusted" if f.table is not None else "none",
        "table_points": 0 if f.table is None else f.table.n_points,
        "table_band": table_band,
        "support_tolerance": support_tolerance,
        "object_points": int(sum(len(c.points) for c in clusters)),
        "objects": len(clusters),
        "standing_objects": sum(c.standing for c in clusters),
        "obstacles": len(objects) + (table_obs is not None),
        "exponents": [o.shape.exponent for o in objects],
        "fit_ms": [round(ms, 3) for ms in fit_ms],  # per object, in detection order
        "fit_ms_max": max(fit_ms, default=0.0),
        "fit_ms_mean": float(np.mean(fit_ms)) if fit_ms else 0.0,
        "table_height": None if f.table is None else f.table.plane.offset,
    }
    return PerceptionResult(
        frame.index,
        frame.name,
        float(frame.stamp),
        f.T_base_camera,
        f.pose_source,
        table_obs,
        objects,
        None if f.table is None else f.table.plane,
        f.stride,
        timings,
        stats,
        coverage,
        f.warnings,
        Grid(f.z, f.valid, codes, f.intr, f.stride),
        {k: c.pixels for k, c in enumerate(clusters, start=1)},
        {k: c.points for k, c in enumerate(clusters, start=1)},
        {
            k: np.asarray(transform(T_base_fit, c.mid), dtype=np.float64)
            for k, c in enumerate(clusters, start=1)
        },
        T_base_fit,
    )


def to_frame(shape: Superellipsoid, T: NDArray[np.float64], *, validate: bool = True) -> Superellipsoid:
    """A shape expressed in another frame: ``T`` maps the shape's frame to the new one (4x4).
    ``validate=False`` skips the shape's checks, for a ``T`` known to be rigid (the perception's own)."""
    R = T[:3, :3]
    center, rotation = R @ shape.center + T[:3, 3], R @ shape.rotation
    if validate:
        return Superellipsoid(center, shape.semi_axes, shape.exponent, rotation)
    return Superellipsoid.trusted(center, shape.semi_axes, shape.exponent, rotation)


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


def verify_coverage(result: PerceptionResult) -> Coverage:
    """The contract's figures recomputed from the obstacles in the base frame (not from the
    fitter's bookkeeping): every point the result counts as covered (on the support or inside
    the slab, or an object's point) is tested against the obstacles; ``covered`` is how many really are inside.
    The points are those of ``result.grid``: every full-resolution pixel of a frame processed on a
    coarser grid (perception.full_res), so the check is per depth point either way."""
    assert result.grid is not None
    g, cov = result.grid, result.coverage
    covered = 0
    flat_codes = g.codes.reshape(-1)
    slab_pix = np.flatnonzero((flat_codes == SLAB) | (flat_codes == SUPPORT))
    if len(slab_pix) and result.table is not None:
        pts = flat_points(g.depth, slab_pix, g.intrinsics, g.stride, result.T_base_camera)
        covered += int(result.table.shape.contains(pts.astype(np.float64)).sum())
    for oid, pix in result.object_pixels.items():
        pts = flat_points(g.depth, pix, g.intrinsics, g.stride, result.T_base_camera).astype(np.float64)
        ok = np.zeros(len(pts), dtype=bool)
        for o in result.objects:
            if o.object_id == oid:
                ok |= o.shape.contains(pts)
        covered += int(ok.sum())
    for box, pix in zip(result.noise, result.noise_pixels):
        pts = flat_points(g.depth, pix, g.intrinsics, g.stride, result.T_base_camera).astype(np.float64)
        covered += int(box.shape.contains(pts).sum())
    return Coverage(cov.valid, cov.outside, cov.support, cov.robot, cov.noise, covered, cov.noise_max_extent)
