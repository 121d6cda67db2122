"""One RGB-D frame -> the table slab and superellipsoid obstacles in the robot base frame, with the
safety contract's figures (docs/perception.md).

Stages (each timed, milliseconds in ``PerceptionResult.timings``):

    cloud    grid depth, validity, intrinsics sanity (points are built later, only where used)
    table    support plane (RANSAC, judged by perception.support), table frame, slab; or none trusted
    segment  every pixel classified (perception.workspace); the robot's body removed; the rest of
             the workspace -> depth-aware connected components; bounded noise counted
    fit      superellipsoids per component (containment by construction, splitting); components
             standing on the support get their hidden bottom and back filled
    full_res (stride > 1 only) the contract per full-resolution pixel (perception.full_res)
    (track)  stable ids across frames: :class:`Perceiver`

Why the contract holds: every workspace pixel gets exactly one class; a CANDIDATE or GRAZING
pixel not removed as the robot belongs to exactly one component; a component is either noise
(bounded size, counted) or fitted, and the fit contains every one of its points (perception.fit);
SLAB pixels are inside the slab by the classification's own test. ``coverage`` is the fraction of
the required points so covered, and :func:`perception.result.verify_coverage` recomputes it from
the obstacles themselves. When no support surface can be trusted there is no SUPPORT class: every
workspace point is then inside an obstacle or counted as noise (the safe fallback, with a warning).

Bad frames raise :class:`perception.errors.FrameError` with the frame's path; catch
:class:`perception.errors.PerceptionError` to skip a frame and go on.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import NDArray

from motion.validation import integer, number
from perception.classify import classify, classify_segments
from perception.cloud import flat_points, grid_depth, keep_freed_memory, rays, valid_mask
from perception.clusters import Cluster, ClusterOptions, FrameState, components, cover_noise
from perception.errors import ConfigError, FrameError
from perception.fit import FitConfig
from perception.fit_frame import fit_clusters, noise_obstacles
from perception.flying import settle
from perception.frames import RGBDFrame
from perception.full_res import full_resolution
from perception.geometry import invert
from perception.pool import default_workers
from perception.result import (
    PerceivedObstacle,
    PerceptionResult,
    build_result,
    containment,
    to_frame,
    verify_coverage,
)
from perception.sanity import check_frame, intrinsics_warnings, pose_tilt_warning, upright_camera
from perception.segment import SegmentConfig
from perception.table import Plane, Table, TableConfig, find_table
from perception.workspace import (
    CANDIDATE,
    GRAZING,
    NOISE,
    OBJECT,
    OUTSIDE,
    ROBOT,
    SLAB,
    SUPPORT,
    Coverage,
    Workspace,
    count_classes,
)

__all__ = [
    "PerceivedObstacle",
    "Perceiver",
    "PerceptionConfig",
    "PerceptionResult",
    "RobotMask",
    "containment",
    "perceive_frame",
    "to_frame",
    "verify_coverage",
]

RobotMask = Callable[[NDArray[np.float32]], NDArray[np.bool_]]
"""Base-frame points (N, 3) -> True where a point is on the robot's body (the self-filter)."""


@dataclass(frozen=True)
class PerceptionConfig:
    """All perception parameters (metres unless stated); every field is range-checked."""

    stride: int = 1  # process every stride-th pixel (1 = full resolution, or coarser: grid_pixels)
    # stride 1, a larger frame: processed at the stride bringing it under this (400_000: 2 at 1280x720),
    # topped up per pixel; 0: never (measured: the top-up costs most of what it saves, docs/perception.md)
    grid_pixels: int = 0
    full_res: bool = True  # a frame processed at stride > 1: contract verified and topped up per pixel
    min_depth: float = 0.15
    max_depth: float = 3.0
    max_pixels: int = 1_300_000  # larger frames are processed at a coarser stride (with a warning)
    min_valid: int = 500  # fewer valid depth readings than this: the frame is unusable
    workspace: Workspace | None = None  # base-frame box; None: the arm's reach (Workspace.reach)
    support_tolerance: float = 0.012  # points this close to the support plane are on it (exempt)
    noise_extent: float = 0.10  # m, a noise component spans at most this (and < segment.min_pixels)
    noise_attach: float = 0.01  # m, a noise piece this near a component's point joins it (half a 2 cm gap)
    flying_apart: float = 0.005  # m, an object point no neighbour is this near in depth: fit apart; 0: never
    robot_in_view: bool = False  # the robot can be in view: warn when a frame comes without its joints
    table: TableConfig = field(default_factory=TableConfig)
    segment: SegmentConfig = field(default_factory=SegmentConfig)
    fit: FitConfig = field(default_factory=FitConfig)
    track_distance: float = 0.06  # m, an object within this of a tracked one keeps its id
    track_keep: int = 5  # frames an unseen object keeps its id
    workers: int = 0  # threads classifying a large frame and fitting its objects; 0: $PPC_PERCEPTION_WORKERS, else one per CPU

    def __post_init__(self) -> None:
        integer("stride", self.stride, ConfigError, minimum=1)
        integer("max_pixels", self.max_pixels, ConfigError, minimum=1)
        integer("grid_pixels", self.grid_pixels, ConfigError, minimum=0)
        integer("min_valid", self.min_valid, ConfigError, minimum=1)
        integer("track_keep", self.track_keep, ConfigError, minimum=0)
        integer("workers", self.workers, ConfigError, minimum=0)
        number("min_depth", self.min_depth, ConfigError, positive=True)
        number("max_depth", self.max_depth, ConfigError, minimum=self.min_depth)
        number("support_tolerance", self.support_tolerance, ConfigError, positive=True, maximum=0.1)
        number("noise_extent", self.noise_extent, ConfigError, minimum=0.0, maximum=0.5)
        number("noise_attach", self.noise_attach, ConfigError, minimum=0.0, maximum=0.05)
        number("flying_apart", self.flying_apart, ConfigError, minimum=0.0, maximum=0.05)
        number("track_distance", self.track_distance, ConfigError, positive=True)
        if self.workspace is not None and not isinstance(self.workspace, Workspace):
            raise ConfigError(f"workspace: expected a Workspace box, got {self.workspace!r}")

    def with_margin(self, margin: float) -> PerceptionConfig:
        return replace(self, fit=replace(self.fit, margin=margin))


def _cloud(frame: RGBDFrame, config: PerceptionConfig) -> FrameState:
    """Processing stride, grid depth and validity; intrinsics warnings."""
    T_given = check_frame(frame)
    where = frame.source or f"frame {frame.index}"
    warnings = intrinsics_warnings(frame.intrinsics, where)
    h_full, w_full = frame.depth.shape
    stride = int(config.stride)
    if h_full * w_full / stride**2 > config.max_pixels:
        stride = math.ceil(math.sqrt(h_full * w_full / config.max_pixels))
        warnings.append(
            f"{where}: {w_full}x{h_full} is larger than expected; processed every {stride}th pixel"
        )
    elif stride == 1 and 0 < config.grid_pixels < h_full * w_full:  # not a warning: topped up per pixel
        stride = math.ceil(math.sqrt(h_full * w_full / config.grid_pixels))
    z = grid_depth(frame.depth, stride)
    valid = valid_mask(z, config.min_depth, config.max_depth)
    n_valid = int(np.count_nonzero(valid)) * stride * stride
    if n_valid < config.min_valid:
        raise FrameError(
            f"{where}: no usable depth ({n_valid} readings in {config.min_depth:g}-{config.max_depth:g} m; "
            "all-zero, NaN or out of range)"
        )
    return FrameState(where, z, valid, frame.intrinsics, stride, warnings, T_given)


def _support(f: FrameState, config: PerceptionConfig, prior: Plane | None) -> None:
    """The support surface and the frames: sets ``table`` (None when none is trusted, with a
    warning), ``T_base_camera``, ``T_camera_fit`` and ``pose_source``."""
    tcfg = config.table
    # the table's sampling strides are in full-resolution pixels of a 640x480 image: a larger image
    # is sampled as sparsely (as many points: RANSAC, refinement, region cost what they do at 640x480)
    scale = max(1.0, math.sqrt(f.z.size * f.area / (640 * 480)))  # full-resolution pixels
    strides = (tcfg.sample_stride, tcfg.refine_stride, tcfg.region_stride)
    sample, refine, region = (max(1, int(s * scale / f.stride)) for s in strides)
    if (sample, refine, region) != strides:
        tcfg = replace(tcfg, sample_stride=sample, refine_stride=refine, region_stride=region)
    doubt = ""
    try:
        table: Table | None = find_table(
            f.z,
            f.valid,
            f.intr,
            f.stride,
            f.T_given,
            tcfg,
            prior,
            slab_band=config.support_tolerance,  # the support band is inside the slab
            slab_grow=config.segment.support_margin,
        )
        assert table is not None
        if not table.choice.trusted:
            doubt, table = table.choice.reason, None
    except FrameError as exc:
        doubt, table = str(exc), None
    if table is None:
        f.warnings.append(
            f"{f.where}: no support surface can be trusted ({doubt}): every workspace point is an obstacle"
        )
        f.T_base_camera = f.T_given if f.T_given is not None else upright_camera()
        f.T_camera_fit = invert(f.T_base_camera)  # fit in the base frame (z up when the pose is given)
        f.pose_source = "given" if f.T_given is not None else "camera"
        return
    f.table = table
    f.T_camera_fit = table.T_camera_table
    if f.T_given is not None:
        f.T_base_camera, f.pose_source = f.T_given, "given"
        f.warnings += pose_tilt_warning(table.plane.normal, f.T_given, f.where)
    else:
        f.T_base_camera, f.pose_source = invert(table.T_camera_table), "table"


def _workspace(f: FrameState, config: PerceptionConfig) -> Workspace:
    """The workspace box: the configured one, else the arm's reach (every point without a pose)."""
    if config.workspace is not None:
        return config.workspace
    return Workspace.everything() if f.pose_source == "camera" else Workspace.reach()


def _classes(f: FrameState, config: PerceptionConfig, robot_mask: RobotMask | None) -> NDArray[np.uint8]:
    """Every grid pixel's class (perception.workspace), the robot's body marked ROBOT."""
    workspace = _workspace(f, config)
    fu, fv = rays(f.intr, f.stride)
    scfg = config.segment
    grazing = (2.0 * f.stride / f.intr.fx, 2.0 * f.stride / f.intr.fy, max(scfg.max_grazing_tan, 0.0))
    if robot_mask is not None and f.pose_source == "camera":  # (H1b) no pose, no table: the robot
        f.warnings.append(f"{f.where}: no camera pose and no support surface: the robot cannot be placed")
        robot_mask = None  # would be placed at random: its body is not removed (it becomes obstacles)
    args = (f.z, f.valid, fu, fv, f.T_base_camera, workspace, f.table, config.support_tolerance)
    if robot_mask is None:  # the candidates labelled in the same pass (perception.clusters uses them)
        codes, f.labelled = classify_segments(
            *args, scfg.support_margin, grazing, (scfg.jump_abs, scfg.jump_rel), config.workers
        )
    else:  # the self-filter changes codes: labelled afterwards
        codes = classify(*args, scfg.support_margin, grazing, config.workers)
    if robot_mask is not None:
        flat = codes.reshape(-1)
        cand = np.flatnonzero((flat == CANDIDATE) | (flat == GRAZING))
        on_robot = np.asarray(robot_mask(flat_points(f.z, cand, f.intr, f.stride, f.T_base_camera)), bool)
        flat[cand[on_robot]] = ROBOT
    elif config.robot_in_view:
        f.warnings.append(
            f"{f.where}: the robot may be in view but this frame has no joint positions: "
            "its body is not filtered out (it becomes obstacles)"
        )
    return codes


def perceive_frame(
    frame: RGBDFrame,
    config: PerceptionConfig | None = None,
    *,
    prior: Plane | None = None,
    robot_mask: RobotMask | None = None,
) -> PerceptionResult:
    """Perceive one frame: table slab and obstacles in the base frame, with the contract's figures.
    Object ids are 1, 2, ... in detection order (use :class:`Perceiver` for ids stable across frames).

    ``prior``: a table plane (camera frame) from an earlier frame, tried as a RANSAC hypothesis;
    ``robot_mask``: the self-filter for this frame's joints (base-frame points -> on the robot)."""
    config = config or PerceptionConfig()
    keep_freed_memory()  # once per process (perception.cloud)
    t_start = time.perf_counter()
    f = _cloud(frame, config)
    t_cloud = time.perf_counter()
    _support(f, config, prior)
    t_table = time.perf_counter()
    codes = _classes(f, config, robot_mask)
    sizes = (config.noise_extent, config.noise_attach)
    opts = ClusterOptions(
        config.segment,
        config.fit.small_points,
        config.fit.rest_height,
        *sizes,
        margin=config.fit.margin,
        flying_apart=config.flying_apart,
        workers=default_workers(config.workers),
    )
    clusters, n_noise, noise_span = components(f, codes, opts)
    t_segment = time.perf_counter()
    objects, fit_ms, apart = fit_clusters(f, clusters, config.fit, config.workers, codes, config.flying_apart)
    n_noise += settle(f, codes, clusters, objects, apart, config.fit.margin)
    noise: list[PerceivedObstacle] = []
    boxed: list[Cluster] = []
    if n_noise:  # the noise inside an obstacle joins it, the rest is boxed (perception.clusters)
        T_base_fit = f.T_base_camera @ f.T_camera_fit
        shapes = [(o.object_id or 0, o.shape) for o in objects]
        if f.table is not None:
            shapes.insert(0, (0, to_frame(f.table.slab, T_base_fit, validate=False)))
        boxed = cover_noise(f, codes, clusters, shapes, opts)
        noise = noise_obstacles(boxed, T_base_fit, config.fit)  # perception.fit's fit_box, batched
        for c in boxed:
            codes.reshape(-1)[c.pixels] = OBJECT  # covered by its box (verify_coverage tests it)
    t_fit = time.perf_counter()
    full = None
    if f.stride > 1 and config.full_res:  # the contract per full-resolution pixel (perception.full_res)
        use_robot = robot_mask if f.pose_source != "camera" else None
        full = full_resolution(
            frame, _workspace(f, config), f, config, codes, clusters, objects, noise, boxed, use_robot
        )
    t_full = time.perf_counter()
    counts = count_classes(codes if full is None else full.codes)
    n_noise = int(counts[NOISE])
    covered = int(counts[SUPPORT] + counts[SLAB] + counts[OBJECT])
    outside, support, robot = (int(counts[c]) for c in (OUTSIDE, SUPPORT, ROBOT))
    span = max(noise_span, 0.0 if full is None else full.noise_span) if n_noise else 0.0
    coverage = Coverage(int(counts[1:].sum()), outside, support, robot, n_noise, covered, span)
    timings = {
        "cloud": (t_cloud - t_start) * 1e3,
        "table": (t_table - t_cloud) * 1e3,
        "segment": (t_segment - t_table) * 1e3,
        "fit": (t_fit - t_segment) * 1e3,
        **({"full_res": (t_full - t_fit) * 1e3} if full is not None else {}),  # a coarser grid only
        "total": (time.perf_counter() - t_start) * 1e3,
    }
    result = build_result(
        frame,
        f,
        clusters,
        objects,
        fit_ms,
        codes,
        coverage,
        timings,
        *(config.table.inlier_threshold, config.support_tolerance),
    )
    result.noise, result.noise_pixels = noise, [c.pixels for c in boxed]
    if full is not None:  # verified and reported per full-resolution pixel
        full.apply(result)
    result.stats["noise_boxes"] = len(noise)
    result.stats["obstacles"] += len(noise)
    return result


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

    def perceive(self, frame: RGBDFrame, robot_mask: RobotMask | None = None) -> PerceptionResult:
        """Like :func:`perceive_frame`, with tracked ids. A frame that raises leaves the state as it was."""
        t0 = time.perf_counter()
        result = perceive_frame(frame, self.config, prior=self.plane, robot_mask=robot_mask)
        if result.plane is not None:
            self.plane = result.plane
        self._track(result)
        result.timings["track"] = (time.perf_counter() - t0) * 1e3 - result.timings["total"]
        result.timings["total"] += result.timings["track"]
        return result

    def _track(self, result: PerceptionResult) -> None:
        centres = dict(result.object_centres)
        oids = list(centres)
        pairs: list[tuple[float, int, int]] = []
        if oids and self.tracks:
            a = np.array([centres[o] for o in oids])
            b = np.array([tr.center for tr in self.tracks])
            dist = np.sqrt(((a[:, None, :] - b[None, :, :]) ** 2).sum(axis=2))
            near = np.argwhere(dist <= self.config.track_distance)
            pairs = sorted((float(dist[i, k]), oids[i], int(k)) for i, k in near)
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
