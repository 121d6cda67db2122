"""Configuration-space obstacles (paper section II.B): task-space obstacles of a planar arm mapped to
joint space and enclosed in 2-D ellipses, so the generator can run on q.

Mapping: joint space is sampled on a grid; a configuration is *colliding* if any link capsule comes
within ``L_q * h`` of the obstacle, where h is the grid cell diagonal (rad) and L_q (m/rad) bounds how
fast any link point moves with q. That margin makes the sampled set cover the true C-obstacle: every
truly colliding configuration has all four corners of its grid cell flagged, so it lies in their
convex hull. Each connected region is enclosed in its minimum-volume ellipse (Khachiyan), then scaled
so every flagged sample is inside: containment of all sampled colliding configurations is exact.

The task-space obstacles of a joint-space scene live beside it in ``<scene>.obstacles.json``::

    {"robot": "planar2", "resolution": 181,
     "obstacles": [{"id": "disc1", "center": [x, y], "semi_axes": [a, b], "m": 1}, ...]}

(metres, robot base frame, the arm's plane z = 0). :func:`build_cspace_scene` regenerates the scene's
C-space obstacles from it.
"""

from __future__ import annotations

import json
import math
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from motion.robot.model import Robot, RobotError, capsule_clearance, load_robot, pack_shapes
from motion.superellipsoid import ShapeError, Superellipsoid

SIDECAR_SUFFIX = ".obstacles.json"


@dataclass(frozen=True)
class TaskObstacle:
    id: str
    shape: Superellipsoid  # 2-D, metres, base frame (plane z = 0)


@dataclass(frozen=True)
class TaskObstacles:
    robot: str
    resolution: int
    obstacles: list[TaskObstacle]


@dataclass(frozen=True)
class CSpaceRegion:
    """One connected C-space obstacle region: its enclosing ellipse and the samples it encloses."""

    id: str
    source: str  # the task-space obstacle it comes from
    shape: Superellipsoid  # 2-D, radians
    samples: NDArray[np.float64]  # (k, 2) flagged configurations


def sidecar_path(scene_path: str | Path) -> Path:
    p = Path(scene_path)
    return p.with_name(p.name[: -len(p.suffix)] + SIDECAR_SUFFIX if p.suffix else p.name + SIDECAR_SUFFIX)


def load_task_obstacles(path: str | Path) -> TaskObstacles:
    """Read a sidecar file (format in the module docstring); RobotError naming the field."""
    path = Path(path)
    try:
        data = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise RobotError(f"{path}: cannot read task-space obstacles: {exc}") from exc
    if (
        not isinstance(data, dict)
        or not isinstance(data.get("obstacles"), list)
        or not isinstance(data.get("robot"), str)
    ):
        raise RobotError(f"{path}: expected an object with 'robot' (string) and 'obstacles' (list)")
    out = []
    for k, o in enumerate(data["obstacles"]):
        try:
            shape = Superellipsoid.from_dict(o)
        except (ShapeError, TypeError, AttributeError) as exc:
            raise RobotError(f"{path}: obstacles[{k}]: {exc}") from exc
        if shape.dim != 2:
            raise RobotError(f"{path}: obstacles[{k}]: expected a 2-D shape in the arm's plane")
        out.append(TaskObstacle(str(o.get("id", f"obstacle{k}")), shape))
    res = data.get("resolution", 181)
    if not isinstance(res, int) or res < 11:
        raise RobotError(f"{path}: resolution: expected an integer >= 11, got {res!r}")
    return TaskObstacles(data["robot"], res, out)


def motion_bound(robot: Robot) -> NDArray[np.float64]:
    """rho_j (m/rad): no link point moves faster than rho_j per rad of joint j (chain bound), so
    a link point moves at most ||rho|| |dq| for a joint step dq."""
    origins = robot.joint_origins(np.zeros(robot.nq))[:-1]  # joint j+1 origin at index j
    links = np.linalg.norm(np.diff(origins, axis=0), axis=1)
    caps = robot.capsules
    rho = np.zeros(robot.nq)
    for c in range(len(caps)):
        jc = int(caps.joints[c])  # joint carrying the capsule (1-based; 0 = base, never moves)
        if jc == 0:
            continue
        reach = float(np.max(np.linalg.norm(caps.local[c], axis=1))) + float(caps.radii[c])
        for j in range(1, jc + 1):
            rho[j - 1] = max(rho[j - 1], float(np.sum(links[j - 1 : jc - 1])) + reach)
    return rho


def sample_collisions(
    robot: Robot, shapes: Sequence[Superellipsoid], resolution: int
) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """Grid over the joint ranges of a 2-joint arm: axes ((2, N) rad) and flags (K, N, N) True where
    the links come within the covering margin of shape k (see module docstring)."""
    if robot.nq != 2:
        raise RobotError(f"C-space mapping is implemented for 2-joint arms, {robot.name} has {robot.nq}")
    axes = np.array([np.linspace(robot.lower[j], robot.upper[j], resolution) for j in range(2)])
    h = math.hypot(axes[0, 1] - axes[0, 0], axes[1, 1] - axes[1, 0])
    margin = float(np.linalg.norm(motion_bound(robot))) * h
    q1, q2 = np.meshgrid(axes[0], axes[1], indexing="ij")
    qs = np.stack([q1.ravel(), q2.ravel()], axis=1)
    segs = np.concatenate([robot.link_segments(q) for q in qs])  # (N*N*L, 2, 3)
    radii = np.tile(robot.capsules.radii, len(qs))
    clear = capsule_clearance(segs, radii, pack_shapes(list(shapes)))  # (N*N*L, K)
    per_config = clear.reshape(len(qs), len(robot.capsules), -1).min(axis=1)  # (N*N, K)
    flags = (per_config <= margin).T.reshape(len(shapes), resolution, resolution)
    return axes, flags


def _components(mask: NDArray[np.bool_]) -> list[NDArray[np.int64]]:
    """4-connected components of a boolean grid, as (k, 2) index arrays."""
    seen = np.zeros_like(mask)
    out = []
    n0, n1 = mask.shape
    for i, j in zip(*np.nonzero(mask)):
        if seen[i, j]:
            continue
        queue, cells = deque([(i, j)]), []
        seen[i, j] = True
        while queue:
            a, b = queue.popleft()
            cells.append((a, b))
            for da, db in ((1, 0), (-1, 0), (0, 1), (0, -1)):
                c, d = a + da, b + db
                if 0 <= c < n0 and 0 <= d < n1 and mask[c, d] and not seen[c, d]:
                    seen[c, d] = True
                    queue.append((c, d))
        out.append(np.array(cells, dtype=np.int64))
    return out


def enclosing_ellipse(points: NDArray[np.float64], tol: float = 1e-4) -> Superellipsoid:
    """Ellipse (m = 1, rotation a 2x2 matrix) containing all ``points`` (k, 2): Khachiyan's
    minimum-volume ellipse, then scaled by the largest level so containment is exact."""
    pts = np.unique(np.asarray(points, dtype=float), axis=0)
    if len(pts) < 3:
        pts = np.vstack([pts, pts + 1e-6 * np.array([[1.0, 0.0]]), pts + 1e-6 * np.array([[0.0, 1.0]])])
    n, d = pts.shape
    lifted = np.hstack([pts, np.ones((n, 1))]).T  # (3, n)
    u = np.full(n, 1.0 / n)
    for _ in range(2000):
        x = lifted @ (u[:, None] * lifted.T)
        m = np.einsum("ij,ji->i", lifted.T, np.linalg.solve(x, lifted))
        j = int(np.argmax(m))
        step = (m[j] - d - 1.0) / ((d + 1.0) * (m[j] - 1.0))
        if step < tol:
            break
        u *= 1.0 - step
        u[j] += step
    center = pts.T @ u
    cov = (pts - center).T @ (u[:, None] * (pts - center))
    shape_matrix = np.linalg.inv(cov) / d  # (p - c)^T A (p - c) <= 1
    evals, evecs = np.linalg.eigh(shape_matrix)
    if np.linalg.det(evecs) < 0:
        evecs[:, 1] *= -1.0
    ellipse = Superellipsoid(center, 1.0 / np.sqrt(evals), 1.0, evecs)
    scale = float(np.max(ellipse.level(pts)))
    return ellipse.scaled(max(scale, 1.0) * (1.0 + 1e-9))


def fit_cspace_obstacles(
    robot: Robot, obstacles: Sequence[TaskObstacle], resolution: int = 181
) -> list[CSpaceRegion]:
    """C-space regions of task-space obstacles (one ellipse per connected region, ids
    ``<obstacle id>`` or ``<obstacle id>_<k>`` when one obstacle gives several regions)."""
    axes, flags = sample_collisions(robot, [o.shape for o in obstacles], resolution)
    regions = []
    for o, mask in zip(obstacles, flags):
        comps = _components(mask)
        for k, cells in enumerate(comps):
            samples = np.stack([axes[0][cells[:, 0]], axes[1][cells[:, 1]]], axis=1)
            rid = o.id if len(comps) == 1 else f"{o.id}_{k + 1}"
            regions.append(CSpaceRegion(rid, o.id, enclosing_ellipse(samples), samples))
    return regions


def build_cspace_scene(
    sidecar: str | Path,
    *,
    name: str,
    start_deg: Sequence[float],
    target_deg: Sequence[float],
    duration: float = 60.0,
    gain: float = 0.02,
    eta: float = 0.1,
) -> dict:
    """The joint-space scene dict (scene file format) for the task obstacles of ``sidecar``."""
    task = load_task_obstacles(sidecar)
    robot = load_robot(task.robot)
    regions = fit_cspace_obstacles(robot, task.obstacles, task.resolution)
    return {
        "name": name,
        "space": "joint",
        "start": np.radians(start_deg).tolist(),
        "target": np.radians(target_deg).tolist(),
        "dt": 0.001,
        "duration": duration,
        "tolerance": 0.005,
        "dynamics": {"alpha": 8.5, "beta": 1.0},
        "obstacles": [{"id": r.id, **r.shape.to_dict(), "gain": gain, "eta": eta} for r in regions],
        "robot": {"model": task.robot, "start_joints_deg": list(map(float, start_deg))},
    }
