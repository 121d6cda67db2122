"""A robot arm loaded from a URDF with Pinocchio: frames, limits, link capsules, clearance.

Everything about the arm (kinematics, joint ranges, speed limits, link geometry) comes from its
URDF (:mod:`motion.robot.description` says which file a name means and where the capsules come
from); this module only reads it. Positions are metres in the robot base frame, joint values
radians, joint speeds rad/s.

A URDF may hold more than the arm (a gripper's finger joints): every joint that is not on the chain
from the base to the tool frame is locked (at the sidecar's ``locked`` value, else 0 clipped to its
range) and Pinocchio's reduced model is what the arm is. Link geometry is capsules; their
clearance to superellipsoids is a certified lower bound (:mod:`motion.robot.clearance`).
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike, NDArray

from motion.errors import RobotError
from motion.robot.chain import capsule_points, capsule_points_many
from motion.robot.clearance import PackedShapes, capsule_clearance, pack_shapes
from motion.robot.description import (
    ROBOTS_DIR,
    available_robots,
    collision_capsules,
    collision_kind,
    read_sidecar,
    robot_path,
    sidecar_path,
)
from motion.robot.loading import (
    LinkCapsules,
    ancestors,
    capsules_from_geometry,
    capsules_from_specs,
    joint_axis,
    move_tool,
    reduce_model,
    speed_bound,
)
from motion.superellipsoid import Superellipsoid

__all__ = [
    "ROBOTS_DIR",
    "LinkCapsules",
    "PackedShapes",
    "PathClearance",
    "Robot",
    "RobotError",
    "available_robots",
    "capsule_clearance",
    "load_robot",
    "pack_shapes",
    "robot_path",
]


class Robot:
    """A fixed-base serial arm from a URDF: Pinocchio model + data, tool frame, limits, capsules.

    ``lower``/``upper`` joint ranges (rad), ``velocity_limit`` (rad/s), all from the URDF. The
    object owns one ``pin.Data``: its methods are not thread-safe (one Robot per thread)."""

    def __init__(
        self,
        model: pin.Model,
        geometry: pin.GeometryModel,
        *,
        name: str,
        source: Path,
        tool_frame: str = "tool",
        capsules: LinkCapsules | None = None,
    ):
        self.name = name
        self.source = source
        self.model = model
        self.data = model.createData()
        self.geometry = geometry
        if model.nq != model.nv:
            raise RobotError(
                f"{source}: only revolute/prismatic joints are supported (nq={model.nq}, nv={model.nv})"
            )
        if model.nq == 0:
            raise RobotError(f"{source}: the model has no movable joints")
        if not model.existFrame(tool_frame):
            raise RobotError(
                f"{source}: no frame named '{tool_frame}' (frames: {[f.name for f in model.frames]})"
            )
        self.tool_frame = tool_frame
        self.tool_frame_id = model.getFrameId(tool_frame)
        self.nq = model.nq
        self.joint_names = tuple(model.names[1:])
        self.lower = np.array(model.lowerPositionLimit, dtype=float)
        self.upper = np.array(model.upperPositionLimit, dtype=float)
        self.velocity_limit = np.array(model.velocityLimit, dtype=float)
        for arr in (self.lower, self.upper, self.velocity_limit):
            arr.setflags(write=False)
        if not (
            np.all(np.isfinite(self.lower))
            and np.all(np.isfinite(self.upper))
            and np.all(self.lower < self.upper)
        ):
            raise RobotError(
                f"{source}: every joint needs a finite range lower < upper (<limit lower upper>)"
            )
        if not (np.all(np.isfinite(self.velocity_limit)) and np.all(self.velocity_limit > 0)):
            raise RobotError(f"{source}: every joint needs a velocity limit > 0 (<limit velocity>)")
        self.capsules = capsules if capsules is not None else capsules_from_geometry(geometry, source)
        self.ancestors = ancestors(model)
        self.chain_parents = np.array(model.parents, dtype=np.int64)
        self.chain_placements = np.array([m.homogeneous for m in model.jointPlacements])
        self.chain_axes = np.array([np.zeros(3)] + [joint_axis(model, j) for j in range(1, model.njoints)])
        if not np.all(np.isfinite(self.chain_axes[1:])):
            raise RobotError(f"{source}: only revolute joints are supported")
        self._chain_work = np.empty((model.njoints, 4, 4))
        self._reach_joint, self._reach_radius = self._reach_bound()
        pin.forwardKinematics(model, self.data, pin.neutral(model))
        self._reach_center = self.data.oMi[self._reach_joint].translation.copy()
        self._link_speed_bound = speed_bound(model, self.capsules)
        self.speed_bound = self._link_speed_bound  # read-only (L, nq), see link_speed_bound
        for arr in (self.chain_parents, self.chain_placements, self.chain_axes):
            arr.setflags(write=False)
        self._inner_reach: float | None = None

    # -- limits -------------------------------------------------------------------------------
    def check_joints(self, q: ArrayLike, field: str = "q") -> NDArray[np.float64]:
        """``q`` (rad) as an array, or RobotError naming ``field`` if malformed or out of range."""
        try:
            arr = np.asarray(q, dtype=float)
        except (TypeError, ValueError) as exc:
            raise RobotError(f"{field}: expected {self.nq} numbers, got {q!r}") from exc
        if arr.shape != (self.nq,):
            raise RobotError(
                f"{field}: expected {self.nq} joint values for {self.name}, got shape {arr.shape}"
            )
        if not np.all(np.isfinite(arr)):
            raise RobotError(f"{field}: contains NaN or infinity")
        bad = np.flatnonzero((arr < self.lower - 1e-12) | (arr > self.upper + 1e-12))
        if bad.size:
            i = int(bad[0])
            raise RobotError(
                f"{field}: joint {self.joint_names[i]} = {math.degrees(arr[i]):.2f} deg is outside its range "
                f"[{math.degrees(self.lower[i]):.1f}, {math.degrees(self.upper[i]):.1f}] deg"
            )
        return arr

    def _reach_bound(self) -> tuple[int, float]:
        """(joint index k, radius r): the tool stays within r of joint k's origin for every q.

        k is the last joint whose origin lies on the axes of all joints before it (so no joint moves
        it, e.g. the LWR4+ shoulder); r sums the rigid distances between later joint origins."""
        model, data = self.model, self.data
        q = pin.neutral(model)
        pin.forwardKinematics(model, data, q)
        pin.updateFramePlacements(model, data)
        origins = [data.oMi[j].translation.copy() for j in range(1, model.njoints)]
        axes = [data.oMi[j].rotation @ joint_axis(model, j) for j in range(1, model.njoints)]
        k = 0
        for cand in range(1, len(origins)):
            if all(np.linalg.norm(np.cross(origins[cand] - origins[i], axes[i])) < 1e-9 for i in range(cand)):
                k = cand
            else:
                break
        chain = origins[k:] + [data.oMf[self.tool_frame_id].translation.copy()]
        radius = float(sum(np.linalg.norm(b - a) for a, b in zip(chain[:-1], chain[1:])))
        return k + 1, radius

    def check_reachable(self, p: ArrayLike, field: str = "target") -> None:
        """RobotError if position ``p`` (m, base frame) is beyond the arm's reach (a necessary
        condition only: joint ranges and the held orientation can still make it unreachable)."""
        dist = float(np.linalg.norm(np.asarray(p, dtype=float) - self._reach_center))
        if dist > self._reach_radius:
            raise RobotError(
                f"{field}: {np.round(np.asarray(p, float), 4).tolist()} is out of reach of {self.name}: "
                f"{dist:.3f} m from joint {self.joint_names[self._reach_joint - 1]}, reach {self._reach_radius:.3f} m"
            )

    # -- kinematics ---------------------------------------------------------------------------
    def forward(self, q: ArrayLike) -> None:
        """Update joint placements and the tool frame for ``q`` (rad) in ``self.data``."""
        pin.forwardKinematics(self.model, self.data, np.asarray(q, dtype=float))
        pin.updateFramePlacement(self.model, self.data, self.tool_frame_id)

    def tool_pose(self, q: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Tool rotation (3, 3) and position (3,) (m) in the base frame."""
        self.forward(q)
        m = self.data.oMf[self.tool_frame_id]
        return m.rotation.copy(), m.translation.copy()

    def tool_position(self, q: ArrayLike) -> NDArray[np.float64]:
        """Tool position (m, base frame)."""
        return self.tool_pose(q)[1]

    def tool_jacobian(self, q: ArrayLike) -> NDArray[np.float64]:
        """(6, nq) Jacobian of the tool frame: rows 0-2 the tool point's linear velocity, rows 3-5
        the angular velocity, both in base-frame axes (Pinocchio LOCAL_WORLD_ALIGNED)."""
        return pin.computeFrameJacobian(
            self.model, self.data, np.asarray(q, dtype=float), self.tool_frame_id, pin.LOCAL_WORLD_ALIGNED
        ).copy()

    def joint_origins(self, q: ArrayLike) -> NDArray[np.float64]:
        """Origins of every joint then the tool point, (nq + 1, 3) (m, base frame): for drawing."""
        self.forward(q)
        pts = [self.data.oMi[j].translation for j in range(1, self.model.njoints)]
        return np.array(pts + [self.data.oMf[self.tool_frame_id].translation])

    def link_segments(self, q: ArrayLike) -> NDArray[np.float64]:
        """Capsule axis end points (L, 2, 3) (m, base frame) at ``q`` (nq,) (rad); for a batch
        ``q`` (k, nq), (k, L, 2, 3).

        Composes the URDF's joint placements and axes (read from the Pinocchio model at load) in
        one compiled call: reading 8 placements back out of ``pin.Data`` costs ~15 us in Python,
        this ~1 us. tests/motion/test_robot.py checks it against Pinocchio's own kinematics."""
        qs = np.asarray(q, dtype=float)
        if qs.ndim == 1:
            out = np.empty((len(self.capsules), 2, 3))
            capsule_points(
                self.chain_parents,
                self.chain_placements,
                self.chain_axes,
                qs,
                self.capsules.joints,
                self.capsules.local,
                self._chain_work,
                out,
            )
            return out
        out = np.empty((qs.shape[0], len(self.capsules), 2, 3))
        capsule_points_many(
            self.chain_parents,
            self.chain_placements,
            self.chain_axes,
            np.ascontiguousarray(qs),
            self.capsules.joints,
            self.capsules.local,
            self._chain_work,
            out,
        )
        return out

    def link_clearance(
        self, q: ArrayLike, shapes: Sequence[Superellipsoid] | PackedShapes
    ) -> NDArray[np.float64]:
        """Signed clearance (m) of every link capsule to every shape, (L, K) at ``q`` (nq,), or
        (k, L, K) for a batch ``q`` (k, nq); see capsule_clearance."""
        segments = self.link_segments(q)
        if segments.ndim == 3:
            return capsule_clearance(segments, self.capsules.radii, shapes)
        k, n_links = segments.shape[:2]
        flat = capsule_clearance(segments.reshape(-1, 2, 3), np.tile(self.capsules.radii, k), shapes)
        return flat.reshape(k, n_links, -1)

    @property
    def reach_center(self) -> NDArray[np.float64]:
        """The point no joint moves (m, base frame; the LWR4+ shoulder): the centre of the reach
        sphere of :meth:`check_reachable`."""
        return self._reach_center.copy()

    def inner_reach(self) -> float:
        """Least distance (m) from :attr:`reach_center` the tool can be brought to within the joint
        ranges (the LWR4+: 0.307 m, |A4| <= 120 deg keeps the wrist 0.395 m from the shoulder).

        Found once (then cached) by projected gradient descent on the distance from 16 seeded random
        starts (~40 ms): an estimate from above, used to explain a lost target, not to refuse one."""
        if self._inner_reach is None:
            rng = np.random.default_rng(0)
            best = math.inf
            for _ in range(16):
                q = rng.uniform(self.lower, self.upper)
                for _ in range(300):
                    lin = self.tool_jacobian(q)[:3]  # also updates the tool placement
                    away = self.data.oMf[self.tool_frame_id].translation - self._reach_center
                    # gradient of |p - c|^2 / 2, unit step: J ~ 0.5 m/rad keeps it well under a radian
                    q = np.clip(q - lin.T @ away, self.lower, self.upper)
                best = min(best, float(np.linalg.norm(self.tool_position(q) - self._reach_center)))
            self._inner_reach = best
        return self._inner_reach

    def link_speed_bound(self) -> NDArray[np.float64]:
        """rho (L, nq) (m/rad): no point of capsule c's axis moves faster than rho[c, j] per rad/s
        of joint j, for any q. So between two configurations every such point moves at most
        ``rho[c] @ |q' - q|`` (integrate along the straight joint-space line), and the clearance
        of capsule c drops by at most that much.

        Chain bound: joint j moves a point x at |omega_j x (x - o_j)| <= |x - o_j|, and |x - o_j|
        is at most the sum of the (rigid) distances between the joint origins from j to the
        capsule's joint, plus x's distance from that joint's origin."""
        return self._link_speed_bound.copy()

    def path_clearance(
        self,
        joints: ArrayLike,
        shapes: Sequence[Superellipsoid] | PackedShapes,
        present: ArrayLike | None = None,
        *,
        check_every: int = 20,
    ) -> PathClearance:
        """The least link clearance (m) over a joint path ``joints`` (S, nq) (rad), sample by sample,
        without evaluating every sample: a branch and bound on :meth:`link_speed_bound`.

        ``present`` (S, K) bool: shape k counts at sample i only where True (None: always).
        Every ``check_every``-th sample (and the last) is evaluated; the samples between two checks
        a, b are bounded below by ``min(C_a, C_b) - max_i min(D_ia, D_ib)`` (D: the motion bound
        from the nearer check), and a window is evaluated sample by sample only if that bound is
        below the least clearance found so far, in increasing order of bound. The result is a
        certified lower bound of the true clearance at every sample, like evaluating them all (it
        equals that minimum unless the search of capsule_clearance is less tight at a skipped
        sample than the bound; it is never larger than the true clearance)."""
        qs = np.asarray(joints, dtype=float)
        if qs.ndim != 2 or qs.shape[1] != self.nq:
            raise RobotError(f"joints: expected shape (S, {self.nq}), got {qs.shape}")
        packed = shapes if isinstance(shapes, PackedShapes) else pack_shapes(shapes)
        n_samples, k = qs.shape[0], len(packed)
        mask = np.ones((n_samples, k), dtype=bool) if present is None else np.asarray(present, dtype=bool)
        if mask.shape != (n_samples, k):
            raise RobotError(f"present: expected shape ({n_samples}, {k}), got {mask.shape}")
        if check_every < 1:
            raise RobotError(f"check_every: expected an integer >= 1, got {check_every!r}")
        result = PathClearance(math.inf, None, None, None, 0)
        if n_samples == 0 or k == 0:
            return result
        checks = np.arange(0, n_samples, check_every)
        if checks[-1] != n_samples - 1:
            checks = np.append(checks, n_samples - 1)
        clear = self.link_clearance(qs[checks], packed)  # (M, L, K)
        result = _improve(result, clear, mask[checks], checks)
        if len(checks) > 1:
            starts = checks[:-1]
            window = np.repeat(np.arange(len(starts)), np.diff(checks))  # window of samples 0 .. S-2
            body = qs[:-1]
            rho = self._link_speed_bound
            d_prev = np.abs(body - qs[checks[window]]) @ rho.T  # (S-1, L)
            d_next = np.abs(body - qs[checks[window + 1]]) @ rho.T
            d_max = np.maximum.reduceat(np.minimum(d_prev, d_next), starts, axis=0)  # (W, L)
            seen = np.logical_or.reduceat(mask[:-1], starts, axis=0)  # (W, K)
            bound = np.minimum(clear[:-1], clear[1:]) - d_max[:, :, None]
            bound = np.where(seen[:, None, :], bound, np.inf).min(axis=(1, 2))  # (W,)
            for w in np.argsort(bound, kind="stable"):
                if not bound[w] < result.clearance:
                    break  # this window and all later ones cannot hold a smaller clearance
                idx = np.arange(checks[w] + 1, checks[w + 1])
                if idx.size:
                    result = _improve(result, self.link_clearance(qs[idx], packed), mask[idx], idx)
        return result


@dataclass(frozen=True)
class PathClearance:
    """Least link clearance over a path: ``clearance`` (m; inf if nothing was measured), at sample
    ``sample`` between capsule ``link`` and shape ``obstacle`` (indices); ``evaluated``: how many
    configurations were evaluated (the cost)."""

    clearance: float
    sample: int | None
    link: int | None
    obstacle: int | None
    evaluated: int


def _improve(
    best: PathClearance, clear: NDArray[np.float64], mask: NDArray[np.bool_], samples: NDArray[np.int64]
) -> PathClearance:
    """``best`` updated with clearances (n, L, K) of ``samples`` (n,), shapes counted where ``mask`` (n, K)."""
    masked = np.where(mask[:, None, :], clear, np.inf)
    i, link, obstacle = np.unravel_index(int(np.argmin(masked)), masked.shape)
    value = float(masked[i, link, obstacle])
    evaluated = best.evaluated + len(samples)
    if value < best.clearance:
        return PathClearance(value, int(samples[i]), int(link), int(obstacle), evaluated)
    return PathClearance(best.clearance, best.sample, best.link, best.obstacle, evaluated)


def load_robot(
    model: str | Path, *, tool_frame: str | None = None, tool_offset: float | None = None
) -> Robot:
    """Load a robot by name (see :func:`available_robots`: lwr4plus, panda, ur5, planar2) or URDF path.

    ``tool_frame``: the frame the CLIK controls (default: the sidecar's, else ``"tool"``).
    ``tool_offset`` (m), when given, moves ``tool_frame`` to that distance beyond the ``flange``
    frame along its z axis (the URDF's own offset is used otherwise). Raises RobotError naming the
    file for a missing or malformed URDF."""
    path = robot_path(model)
    if not path.is_file():
        hint = f" (available: {', '.join(available_robots())})" if not Path(model).suffix else ""
        raise RobotError(f"robot model '{model}': file {path} not found{hint}")
    try:
        tree = ET.parse(path)
    except ET.ParseError as exc:
        raise RobotError(f"{path}: malformed URDF XML: {exc}") from exc
    side = sidecar_path(path)
    sidecar = read_sidecar(side) if side.is_file() else None
    tool_frame = tool_frame or (sidecar.tool_frame if sidecar and sidecar.tool_frame else "tool")
    collisions = [c for link in tree.getroot().iter("link") for c in link.findall("collision")]
    primitive = all(collision_kind(c)[0] in ("cylinder", "sphere") for c in collisions)
    try:
        if primitive and sidecar is None:
            pmodel, collision, _visual = pin.buildModelsFromUrdf(str(path))
        else:  # meshes or a sidecar: Pinocchio reads the kinematics, the capsules come from elsewhere
            pmodel, collision = pin.buildModelFromUrdf(str(path)), pin.GeometryModel()
    except (ValueError, RuntimeError) as exc:
        raise RobotError(f"{path}: Pinocchio could not read the URDF: {exc}") from exc
    if primitive and sidecar is None and len(collision.geometryObjects) != len(collisions):
        # urdfdom silently drops a link's collision elements when one of them does not parse
        raise RobotError(
            f"{path}: {len(collisions)} <collision> elements but {len(collision.geometryObjects)} were read "
            "(unsupported geometry? use <cylinder> or <sphere>)"
        )
    if not pmodel.existFrame(tool_frame):
        raise RobotError(f"{path}: no frame named '{tool_frame}' (frames: {[f.name for f in pmodel.frames]})")
    pmodel, collision = reduce_model(pmodel, collision, tool_frame, sidecar.locked if sidecar else {}, path)
    capsules = None
    if sidecar is not None:
        capsules = capsules_from_specs(pmodel, sidecar.capsules, side)
    elif not primitive:
        capsules = capsules_from_specs(pmodel, collision_capsules(path, tree.getroot()), path)
    if tool_offset is not None:
        move_tool(pmodel, path, tool_frame, tool_offset)
    return Robot(
        pmodel,
        collision,
        name=pmodel.name or path.stem,
        source=path,
        tool_frame=tool_frame,
        capsules=capsules,
    )
