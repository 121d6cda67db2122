"""The support plane (table) and its m = 2 slab.

The table is found by RANSAC on a sparse sample of the organised cloud (camera frame), restricted to
planes whose normal is near the expected up direction: the base z axis when the camera pose is
given, else any plane facing the camera (a top-down or a rolled camera has no preferred image
direction). Several such planes can exist (the floor, a chair seat, the tops of clutter, a wall
seen from a rolled camera); :mod:`perception.support` judges each on the sample (is it opaque,
does anything stand on it) and picks the support, or says why none can be trusted. The table
region is then the largest connected patch of inlier pixels and the patches that are one surface
with it (:mod:`perception.table_region`): the floor of a bin seen on both sides of a heap, but not
a coplanar chair seat next to the table.

The table frame: z along the table normal pointing up (towards the camera side), origin on the
table where the optical axis meets it (or under the camera if the axis misses it), x along the
camera's x axis projected on the table. When the camera pose is unknown this *is* the base frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from motion.superellipsoid import Superellipsoid
from perception.cloud import pixel_points, rays, sample_points
from perception.errors import FrameError
from perception.frames import Intrinsics
from perception.geometry import convex_hull, min_area_angle, oriented_box, rot_z
from perception.plane_fit import band_moments, sample_moments
from perception.ransac import ransac_planes
from perception.support import Choice, SupportConfig, choose, judge
from perception.table_region import plane_sides, table_region


@dataclass(frozen=True)
class Plane:
    """``normal . x + offset`` is the height (metres) of ``x`` above the plane; the normal is unit
    and points to the camera's side, so ``offset`` > 0 is the camera's height above the plane."""

    normal: NDArray[np.float64]
    offset: float

    def __post_init__(self) -> None:
        # one layout for the kernels (a column of an eigenvector matrix is strided: another compile)
        object.__setattr__(self, "normal", np.ascontiguousarray(self.normal, dtype=np.float64))

    def height(self, points: NDArray[np.floating]) -> NDArray[np.floating]:
        """Heights (...) of points (..., 3), camera frame."""
        n = self.normal.astype(points.dtype)
        return points @ n + points.dtype.type(self.offset)

    def height_grid(
        self, z: NDArray[np.float32], fu: NDArray[np.float32], fv: NDArray[np.float32]
    ) -> NDArray[np.float32]:
        """Heights (h, w) of the grid points ``z * (fu[col], fv[row], 1)`` (see :mod:`perception.cloud`),
        without building them: ``z * (n . ray) + offset``."""
        n = self.normal.astype(np.float32)
        factor = (n[1] * fv)[:, None] + (n[0] * fu + n[2])[None, :]
        factor *= z
        factor += np.float32(self.offset)
        return factor


@dataclass(frozen=True)
class TableConfig:
    """Table detection and slab parameters (metres, degrees)."""

    sample_stride: int = 10  # RANSAC on every 10th pixel of the processing grid (both axes)
    refine_stride: int = 4  # least-squares refinement on every 4th pixel
    region_stride: int = 2  # the table region (connected components) on every 2nd pixel
    hypotheses: int = 128
    inlier_threshold: float = 0.01  # m, plane inlier band (RANSAC and table region)
    up_tolerance_deg: float = (
        80.0  # pose unknown: any plane facing the camera within this of the optical axis
    )
    up_tolerance_given_deg: float = 25.0  # pose given: normal within this of the base z axis
    min_support: float = 0.05  # a plane needs this fraction of the valid sample points
    max_planes: int = 5
    merge_distance: float = 0.03  # m, parallel candidates closer than this are the same plane
    slab_c: float = 0.1  # m, slab half thickness (paper: c = 0.1, centre 0.1 m below the surface)
    slab_flatness: float = 0.005  # m, the slab's top stays within this of the plane over the visible table
    extent: str = "visible"  # "visible" (cover the visible table) or "paper" (a = b = 3 m)
    paper_semi_axis: float = 3.0
    seed: int = 0
    support: SupportConfig = SupportConfig()  # which candidate is the support, and is it trusted


@dataclass
class Table:
    """The detected table: plane (camera frame), table frame, visible region and slab."""

    plane: Plane
    T_camera_table: NDArray[np.float64]
    region: NDArray[np.bool_]  # table's visible region on every region_stride-th pixel of the processing grid
    hull: NDArray[np.float64]  # (k, 2) CCW convex hull of the region, table-frame xy (metres)
    slab: Superellipsoid  # table frame
    n_points: int
    candidates: int  # how many up-facing planes were found
    rect: tuple[
        float, float, float, float, float
    ]  # visible rectangle: centre x, y, yaw (rad), half x, y (table frame)
    choice: Choice  # trusted or not, and why not (perception.support)


def expected_up(T_base_camera: NDArray[np.float64] | None) -> NDArray[np.float64]:
    """Expected table normal in the camera frame: the base z axis if the pose is known, else the
    reversed optical axis (any plane facing the camera is then a candidate, whatever the roll)."""
    if T_base_camera is not None:
        return np.asarray(T_base_camera, float)[2, :3].copy()  # row 2 of R_bc = base z in camera frame
    return np.array([0.0, 0.0, -1.0])


def refine_plane(
    z: NDArray[np.float32],
    valid: NDArray[np.bool_],
    intr: Intrinsics,
    stride: int,
    step: int,
    plane: Plane,
    threshold: float,
    iterations: int = 2,
) -> Plane:
    """Least-squares plane through the inliers (within ``threshold``) among the valid grid pixels
    on every ``step``-th row and column, keeping the orientation; one pass over the pixels per
    iteration (first and second moments, float64: the scatter of a metre-sized table is well
    conditioned)."""
    fu, fv = rays(intr, stride)
    for _ in range(iterations):
        count, s, ss = band_moments(
            z, valid, fu, fv, int(step), plane.normal, float(plane.offset), float(threshold)
        )
        if count < 3:
            break
        centroid = s / count
        scatter = ss / count - np.outer(centroid, centroid)
        n = np.linalg.eigh(scatter)[1][:, 0]  # smallest eigenvector of the scatter matrix
        if n @ plane.normal < 0:
            n = -n
        plane = Plane(n, float(-n @ centroid))
    return plane


def table_frame(plane: Plane) -> NDArray[np.float64]:
    """``T_camera_table`` (see the module docstring)."""
    n = plane.normal
    if n[2] < -0.05:  # the optical axis (0, 0, t) meets the plane in front of the camera
        origin = np.array([0.0, 0.0, -plane.offset / n[2]])
    else:
        origin = -plane.offset * n
    x = np.array([1.0, 0.0, 0.0]) - n[0] * n
    if np.linalg.norm(x) < 1e-6:
        x = np.array([0.0, 0.0, 1.0]) - n[2] * n
    x /= np.linalg.norm(x)
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = x, np.cross(n, x), n, origin
    return T


def visible_rect(hull_xy: NDArray[np.float64]) -> tuple[float, float, float, float, float]:
    """The minimum-area rectangle around the table's hull (table frame): centre x, y, yaw (rad),
    half extents x, y (at least 5 cm)."""
    if len(hull_xy) < 3:
        centre = hull_xy.mean(axis=0) if len(hull_xy) else np.zeros(2)
        return float(centre[0]), float(centre[1]), 0.0, 0.05, 0.05
    angle = min_area_angle(hull_xy)
    centre, half = oriented_box(hull_xy, angle)
    half = np.maximum(half, 0.05)
    return float(centre[0]), float(centre[1]), float(angle), float(half[0]), float(half[1])


def slab_top(config: TableConfig, band: float) -> float:
    """Height (m) of the table slab's top above the support plane when it contains the support
    band up to ``band`` above the plane (:func:`table_slab`): 0 without a band."""
    return 0.0 if band <= 0 else band + config.slab_flatness + 1e-4


def table_slab(
    hull_xy: NDArray[np.float64], config: TableConfig, band: float = 0.0, grow: float = 0.0
) -> Superellipsoid:
    """The m = 2 slab (table frame): semi-axis ``c`` thick, centre ``c`` below its top.

    ``visible``: the slab's semi-axes are the visible rectangle's half extents grown by ``grow``
    times ``s = (2 / (1 - (1 - flatness/c)^4))^(1/4)``, the factor that keeps the rounded top of an
    m = 2 shape within ``flatness`` of its top out to the rectangle's corners. ``band`` = 0: the
    top is the plane. ``band`` > 0: the top is ``band + flatness + 0.1 mm`` above the plane, so
    every point of the grown rectangle at most ``band`` above the plane (and above the bottom) is
    strictly inside (level <= 1 - 3e-3 at the corners): with ``band`` the support tolerance the
    support band itself is inside the table obstacle (perception.workspace)."""
    c = config.slab_c
    flat = config.slab_flatness
    top = slab_top(config, band)
    cx, cy, angle, hx, hy = visible_rect(hull_xy)
    if config.extent == "paper" or len(hull_xy) < 3:
        a = config.paper_semi_axis
        return Superellipsoid(np.array([cx, cy, top - c]), np.array([a, a, c]), 2.0)
    s = (2.0 / (1.0 - (1.0 - flat / c) ** 4)) ** 0.25
    centre = np.array([cx, cy, top - c])
    return Superellipsoid(centre, np.array([(hx + grow) * s, (hy + grow) * s, c]), 2.0, rot_z(angle))


def refine_on_sample(sample: NDArray[np.float32], plane: Plane, band: float, iterations: int = 2) -> Plane:
    """Least-squares plane through the sample points (k, 3) within ``band`` of ``plane`` (a RANSAC
    hypothesis from three points is tilted by their noise), keeping the orientation."""
    pts = np.ascontiguousarray(sample, dtype=np.float32)
    for _ in range(iterations):
        count, s, ss = sample_moments(pts, plane.normal, float(plane.offset), float(band))
        if count < 3:
            break
        mid = s / count
        n = np.linalg.eigh(ss / count - np.outer(mid, mid))[1][:, 0]  # smallest eigenvector of the scatter
        if n @ plane.normal < 0:
            n = -n
        plane = Plane(n, float(-n @ mid))
    return plane


def candidate_planes(
    sample: NDArray[np.float32],
    T_base_camera: NDArray[np.float64] | None,
    config: TableConfig,
    prior: Plane | None,
) -> list[Plane]:
    """The distinct up-facing planes of the sample, best supported first, each refined on it."""
    up = expected_up(T_base_camera)
    tol = config.up_tolerance_given_deg if T_base_camera is not None else config.up_tolerance_deg
    rng = np.random.default_rng(config.seed)
    min_count = max(30, int(config.min_support * len(sample)))
    known = None if prior is None else (prior.normal, prior.offset)
    planes = ransac_planes(
        sample, up, tol, config.inlier_threshold, config.hypotheses, min_count, config.max_planes, rng, known
    )
    merged: list[Plane] = []  # near-duplicates of one plane: the best-supported wins
    for normal, offset, _ in planes:
        plane = refine_on_sample(sample, Plane(normal, offset), config.inlier_threshold)
        if not any(
            abs(plane.offset - q.offset) < config.merge_distance and plane.normal @ q.normal > 0.99
            for q in merged
        ):
            merged.append(plane)
    return merged


# long: candidate planes, their scores and the choice, in the order docs/perception.md gives
def find_table(
    z: NDArray[np.float32],
    valid: NDArray[np.bool_],
    intr: Intrinsics,
    stride: int,
    T_base_camera: NDArray[np.float64] | None,
    config: TableConfig,
    prior: Plane | None = None,
    slab_band: float = 0.0,
    slab_grow: float = 0.0,
) -> Table:
    """Detect the table in the organised grid depth ``z`` (h, w; metres, every ``stride``-th pixel of
    a camera with intrinsics ``intr``) with mask ``valid``; planes in the camera frame.

    ``prior`` (last frame's plane) is tried as one more hypothesis; ``slab_band`` and ``slab_grow``
    (m): see :func:`table_slab`. Raises :class:`FrameError` when no
    up-facing plane has enough support; ``Table.choice.trusted`` is False (with the reason) when
    the chosen plane cannot be trusted as the support (:mod:`perception.support`). (One pass
    through candidates, choice, refinement, region and slab: kept together.)"""
    sample = sample_points(z, valid, intr, stride, config.sample_stride)
    merged = candidate_planes(sample, T_base_camera, config, prior)
    choice = choose(
        judge(sample, [(p.normal, p.offset) for p in merged], config.support),
        T_base_camera is not None,
        config.support,
    )
    if choice.index is None:
        tol = config.up_tolerance_given_deg if T_base_camera is not None else config.up_tolerance_deg
        raise FrameError(
            f"no table in view: no plane within {tol:g} deg of the expected up direction has "
            f"{config.min_support:.0%} of the {len(sample)} sampled points"
        )
    plane = refine_plane(
        z, valid, intr, stride, config.refine_stride, merged[choice.index], config.inlier_threshold
    )

    g = config.region_stride
    fu, fv = rays(intr, stride)
    sides = plane_sides(z, valid, fu, fv, g, plane.normal, plane.offset, config.inlier_threshold)
    region, area = table_region(sides, z, valid, g)
    if area == 0:
        raise FrameError("no table in view: the chosen plane has no inlier pixels")
    T_ct = table_frame(plane)
    step = max(1, int(math.sqrt(area / 3000)))  # a few thousand points suffice for a hull
    rows, cols = np.nonzero(region[::step, ::step])
    pts = pixel_points(z, rows * (step * g), cols * (step * g), intr, stride).astype(np.float64)
    xy = (pts - T_ct[:3, 3]) @ T_ct[:3, :2]
    hull = convex_hull(xy)
    return Table(
        plane,
        T_ct,
        region,
        hull,
        table_slab(hull, config, slab_band, slab_grow),
        area * g * g,
        len(merged),
        visible_rect(hull),
        choice,
    )
