"""The self-filter: depth points on the robot's own body are not obstacles.

The robot's link geometry comes from its URDF (``motion.robot.load_robot``: every collision cylinder
or sphere as a capsule, a segment with a radius). At the frame's joint positions each capsule is
placed in the robot base frame (the compiled forward kinematics of ``Robot.link_segments``), grown
by ``padding``, and every valid depth point within it is excluded from perception (reason
``robot``). A point p is on capsule (a, b, r) when

    | p - (a + t (b - a)) | <= r + padding,   t = clip((p - a).(b - a) / |b - a|^2, 0, 1),

the distance to the nearest point of the segment. Perception calls the frame's
:class:`FrameMask` with the points it would otherwise have to cover (base frame, not on the
support) and marks those on the body ROBOT (``perception.perceive``'s ``robot_mask``). The test is
one compiled pass over the points; a point outside the bounding box of all capsules (most of
them) costs six comparisons, so the cost grows with the points near the arm, not the frame.

An object held in the gripper is removed with the hand when asked: a sphere of ``held_object``
metres (plus the padding) about the tool point moved ``held_offset`` along the tool's z axis.

Without joint positions, the links no joint can move (the base column: capsules whose segment is
the same at every configuration) are still placed and removed, and the arm is judged *in view* when
at least ``min_in_view`` of the points so removed lie more than ``mount_clearance`` above the
mounting plane (base z = 0, where the support it stands on may be seen): the frame then gets a
warning that the moving links are perceived as obstacles, not an error. An arm seen without its
base is not detected without joints (nothing else can tell it from an object).

Where the robot stands: obstacles are in the robot base frame when the camera pose is known; when
perception puts its base frame on the table (no camera pose), the robot base stands at
``robot_pose`` = (x, y, yaw) in that table frame (:func:`placement`).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any

import numba
import numpy as np
from numpy.typing import NDArray

from motion.robot import Robot, RobotError, load_robot
from motion.validation import number, string
from perception.errors import ConfigError
from perception.frames import RGBDFrame
from perception.geometry import invert
from perception.perceive import Perceiver, PerceptionResult

DEFAULT_ROBOT = "lwr4plus"


@dataclass(frozen=True)
class SelfFilterConfig:
    """Settings of the self-filter (metres, degrees where named)."""

    enabled: bool = True
    robot: str = DEFAULT_ROBOT  # model of frames that name none (data/robots/NAME.urdf or a path)
    padding: float = 0.025  # added to every link radius: calibration, joint-reading and depth errors
    held_object: float | None = None  # radius of a held object's sphere about the tool (None: none)
    held_offset: float = 0.0  # that sphere's centre along the tool z axis from the tool point
    robot_pose: tuple[float, float, float] = (0.0, -0.45, 90.0)  # x, y (m), yaw (deg) in the table frame
    min_in_view: int = 100  # points (of the processing grid) on the fixed links: "the robot is seen"
    mount_clearance: float = 0.03  # ... counted only this far above the mounting plane (base z = 0)

    def __post_init__(self) -> None:
        string("self_filter.robot", self.robot, ConfigError, max_len=4096)
        number("self_filter.padding", self.padding, ConfigError, minimum=0.0, maximum=0.5)
        if self.held_object is not None:
            number("self_filter.held_object", self.held_object, ConfigError, positive=True, maximum=1.0)
        number("self_filter.held_offset", self.held_offset, ConfigError, minimum=-1.0, maximum=1.0)
        if len(self.robot_pose) != 3:
            raise ConfigError(f"self_filter.robot_pose: expected x y yaw, got {self.robot_pose!r}")
        for name, v in zip(("x", "y", "yaw"), self.robot_pose):
            number(f"self_filter.robot_pose.{name}", v, ConfigError)
        if (
            isinstance(self.min_in_view, bool)
            or not isinstance(self.min_in_view, int)
            or self.min_in_view < 1
        ):
            raise ConfigError(f"self_filter.min_in_view: expected an integer >= 1, got {self.min_in_view!r}")
        number("self_filter.mount_clearance", self.mount_clearance, ConfigError, minimum=0.0)


def placement(robot_pose: tuple[float, float, float]) -> NDArray[np.float64]:
    """T_base_table (4x4): table frame -> robot base frame, for a base at (x, y) m with yaw (deg)
    about the table's z axis, on the table top (z = 0)."""
    x, y, yaw = robot_pose
    c, s = math.cos(math.radians(yaw)), math.sin(math.radians(yaw))
    T_table_base = np.array([[c, -s, 0.0, x], [s, c, 0.0, y], [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]])
    return invert(T_table_base)


@numba.njit(cache=True, nogil=True)
def _points_in_capsules(points, seg, reach2, lo, hi, out):  # pragma: no cover - numba
    """out[n] = point n within sqrt(reach2[k]) of segment k for some k; ``lo``/``hi`` (K + 1, 3):
    each capsule's bounding box, then (last row) the box of them all, tested first."""
    last = seg.shape[0]
    for n in range(points.shape[0]):
        px, py, pz = np.float64(points[n, 0]), np.float64(points[n, 1]), np.float64(points[n, 2])
        if px < lo[last, 0] or px > hi[last, 0] or py < lo[last, 1] or py > hi[last, 1]:
            continue
        if pz < lo[last, 2] or pz > hi[last, 2]:
            continue
        for k in range(last):
            if (
                px < lo[k, 0]
                or px > hi[k, 0]
                or py < lo[k, 1]
                or py > hi[k, 1]
                or pz < lo[k, 2]
                or pz > hi[k, 2]
            ):
                continue
            ax, ay, az = seg[k, 0, 0], seg[k, 0, 1], seg[k, 0, 2]
            dx, dy, dz = seg[k, 1, 0] - ax, seg[k, 1, 1] - ay, seg[k, 1, 2] - az
            dd = dx * dx + dy * dy + dz * dz
            wx, wy, wz = px - ax, py - ay, pz - az
            t = (wx * dx + wy * dy + wz * dz) / dd if dd > 0.0 else 0.0
            t = min(1.0, max(0.0, t))
            ex, ey, ez = wx - t * dx, wy - t * dy, wz - t * dz
            if ex * ex + ey * ey + ez * ez <= reach2[k]:
                out[n] = True
                break


def points_in_capsules(
    points: NDArray[np.floating], segments: NDArray[np.floating], radii: NDArray[np.floating]
) -> NDArray[np.bool_]:
    """Which points (n, 3) lie in at least one capsule (segments (K, 2, 3), radii (K,)), all in
    one frame (m). Vectorised per point in one compiled pass; a point outside the capsules'
    common bounding box costs six comparisons."""
    seg = np.ascontiguousarray(segments, dtype=np.float64).reshape(-1, 2, 3)
    r = np.asarray(radii, dtype=np.float64).reshape(-1)
    out = np.zeros(len(points), dtype=np.bool_)
    if not len(seg) or not len(points):
        return out
    lo = seg.min(axis=1) - r[:, None]
    hi = seg.max(axis=1) + r[:, None]
    lo = np.ascontiguousarray(np.vstack([lo, lo.min(axis=0)]))
    hi = np.ascontiguousarray(np.vstack([hi, hi.max(axis=0)]))
    _points_in_capsules(np.ascontiguousarray(points), seg, r * r, lo, hi, out)
    return out


class _Model:
    """A loaded robot with the capsules no joint moves (their segments are the same at every q)."""

    def __init__(self, robot: Robot) -> None:
        self.robot = robot
        rng = np.random.default_rng(0)
        qs = rng.uniform(robot.lower, robot.upper, size=(8, robot.nq))
        segs = robot.link_segments(qs)  # (8, L, 2, 3)
        self.fixed = np.flatnonzero(np.all(np.abs(segs - segs[:1]) < 1e-9, axis=(0, 2, 3)))
        self.fixed_segments = segs[0, self.fixed]


class SelfFilter:
    """The self-filter of :mod:`perception.self_filter` (robot models loaded once, on first use)."""

    def __init__(self, config: SelfFilterConfig | None = None) -> None:
        self.config = config or SelfFilterConfig()
        self._models: dict[str, _Model] = {}

    def model(self, name: str | None = None) -> Robot:
        """The robot model ``name`` (default: the config's), loaded once."""
        return self._model(name or self.config.robot).robot

    def _model(self, name: str) -> _Model:
        if name not in self._models:
            try:
                self._models[name] = _Model(load_robot(name))
            except RobotError as exc:
                raise ConfigError(f"self-filter robot: {exc}") from exc
        return self._models[name]

    def fixed_links(self, name: str | None = None) -> tuple[str, ...]:
        """Names of the link capsules no joint moves (removed even without joint positions)."""
        m = self._model(name or self.config.robot)
        return tuple(m.robot.capsules.names[i] for i in m.fixed)

    def for_frame(self, frame: RGBDFrame) -> FrameMask:
        """The frame's :class:`FrameMask` (perception.perceive's ``robot_mask``), placed in the
        robot base frame when the frame has a camera pose, else at ``robot_pose`` in the table
        frame. Raises ConfigError for an unknown robot model."""
        c = self.config
        m = self._model(frame.robot or c.robot)
        segs, radii, source, warnings = self._body(m, frame)
        T = np.eye(4) if frame.T_base_camera is not None else invert(placement(c.robot_pose))
        R, t = T[:3, :3], T[:3, 3]  # robot base frame -> perception's base frame
        where = frame.source or f"frame {frame.index}"
        fixed = (m.fixed_segments @ R.T + t, np.asarray(m.robot.capsules.radii)[m.fixed] + c.padding)
        return FrameMask(segs @ R.T + t, radii, fixed, T, source, warnings, c, where, m.robot.name)

    def _body(
        self, m: _Model, frame: RGBDFrame
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], str, list[str]]:
        """The padded capsules (segments (K, 2, 3), radii (K,); robot base frame, m) known for this
        frame, their source (see :class:`FrameMask`) and warnings about the frame's joints."""
        c, robot = self.config, m.robot
        warnings: list[str] = []
        q = None
        if frame.joint_positions is not None:
            missing = [n for n in robot.joint_names if n not in frame.joint_positions]
            bad = [n for n, v in frame.joint_positions.items() if not math.isfinite(v)]
            if bad:
                warnings.append(
                    f"joint_positions {', '.join(bad)} not finite: only the fixed links are removed"
                )
            elif missing:
                warnings.append(
                    f"joint_positions lack {', '.join(missing)} of {robot.name}: only its fixed links are removed"
                )
            else:
                q = np.array([frame.joint_positions[n] for n in robot.joint_names])
        tool = None
        if q is not None:
            segs, radii, source = robot.link_segments(q), np.asarray(robot.capsules.radii), "joints"
            if c.held_object is not None:
                tool = robot.tool_pose(q)
        else:
            segs, radii, source = m.fixed_segments, np.asarray(robot.capsules.radii)[m.fixed], "base"
            if frame.T_base_tool is not None and c.held_object is not None:
                T = np.asarray(frame.T_base_tool, dtype=float)
                tool, source = (T[:3, :3], T[:3, 3]), "tool"
        radii = radii + c.padding
        if tool is not None and c.held_object is not None:
            centre = tool[1] + c.held_offset * tool[0][:, 2]
            segs = np.concatenate([segs, np.stack([centre, centre])[None]])
            radii = np.append(radii, c.held_object + c.padding)
        return np.asarray(segs, dtype=float), radii, source, warnings


class FrameMask:
    """One frame's self-filter, called by perception with base-frame points (N, 3): True where a
    point is on the robot's (padded) body. After the call: ``points`` removed, ``base_points``
    of them on the fixed links above the mount, ``warnings``, ``ms``. ``source``: ``"joints"``
    (every link), ``"tool"`` (fixed links and the held object from a tool pose), ``"base"``
    (fixed links only)."""

    def __init__(
        self,
        segments: NDArray[np.float64],
        radii: NDArray[np.float64],
        fixed: tuple[NDArray[np.float64], NDArray[np.float64]],
        T_perception_robot: NDArray[np.float64],
        source: str,
        warnings: list[str],
        config: SelfFilterConfig,
        where: str,
        robot: str,
    ) -> None:
        self.segments, self.radii, self.fixed = segments, radii, fixed
        self.T_perception_robot = T_perception_robot
        self.source, self.config, self.where, self.robot = source, config, where, robot
        self.warnings = [f"{where}: {w}" for w in warnings]
        self.points = self.base_points = 0
        self.ms = 0.0

    def __call__(self, points: NDArray[np.floating]) -> NDArray[np.bool_]:
        t0 = time.perf_counter()
        on = points_in_capsules(points, self.segments, self.radii)
        self.points = int(np.count_nonzero(on))
        # the fixed links' points above the mounting plane: the robot is seen
        hits = np.asarray(points)[on]
        on_fixed = points_in_capsules(hits, *self.fixed)
        T = invert(self.T_perception_robot)
        height = hits[:, :3] @ T[2, :3] + T[2, 3]  # robot base frame z
        self.base_points = int(np.count_nonzero(on_fixed & (height > self.config.mount_clearance)))
        if self.source != "joints" and self.base_points >= self.config.min_in_view:
            self.warnings.append(
                f"{self.where}: the robot ({self.robot}) is in view ({self.base_points} points on its base) "
                "but its joint positions are not known: its arm is perceived as obstacles"
            )
        self.ms = (time.perf_counter() - t0) * 1e3
        return on

    def stats(self) -> dict[str, Any]:
        """The self-filter's figures for a result's ``stats``."""
        return {
            "robot_points": self.points,
            "robot_source": self.source,
            "robot_base_points": self.base_points,
            "self_filter_ms": round(self.ms, 3),
        }


def perceive_filtered(
    perceiver: Perceiver, frame: RGBDFrame, self_filter: SelfFilter | None
) -> PerceptionResult:
    """``perceiver.perceive(frame)`` with the robot's body removed (no filter: as it is); the
    self-filter's warnings and figures are added to the result's."""
    if self_filter is None or not self_filter.config.enabled:
        return perceiver.perceive(frame)
    mask = self_filter.for_frame(frame)
    result = perceiver.perceive(frame, mask)
    result.warnings.extend(mask.warnings)
    result.stats.update(mask.stats())
    return result
