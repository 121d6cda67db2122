"""Synthetic frames with the robot arm in view at known joints, for testing the self-filter.

The arm is drawn from its URDF's link geometry as the project reads it (``motion.robot``: every
collision cylinder or sphere as a capsule, placed by the compiled forward kinematics at ``q``), so
the rendered surface is exactly the body the self-filter removes before its padding. An optional
held object (a box) hangs at the tool. Both are added to a :class:`perception.synthetic.Scene` as
extra surfaces (instance ids :data:`ROBOT_INSTANCE` and :data:`HELD_INSTANCE`, never objects of
the ground truth) and ray cast with the scene's noise model; ``frames.json`` then carries the
frame's ``joint_positions`` and ``robot``.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from motion.robot import Robot
from perception.frames import FRAMES_FILE, Intrinsics
from perception.synthetic import REALSENSE_640, NoiseModel, Scene, write_dataset

ROBOT_INSTANCE = 250  # instance id of the arm's pixels in ``instances/NNNNNN.png``
HELD_INSTANCE = 251  # ... and of the held object's
ARM_COLOR = (235, 120, 30)
HELD_COLOR = (40, 200, 220)
SENSOR = NoiseModel()  # the synthetic scenes' default depth sensor


@dataclass(frozen=True)
class HeldBox:
    """A box held at the tool: edge lengths (m), its centre ``offset`` m along the tool z axis."""

    size: tuple[float, float, float] = (0.06, 0.06, 0.06)
    offset: float = 0.04


def _segment_pose(a: NDArray[np.float64], b: NDArray[np.float64]) -> NDArray[np.float64]:
    """A pose whose z axis runs from a to b, centred between them."""
    d = b - a
    n = float(np.linalg.norm(d))
    z = d / n if n > 1e-12 else np.array([0.0, 0.0, 1.0])
    helper = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = x, np.cross(z, x), z, (a + b) / 2
    return T


def arm_meshes(robot: Robot, q: ArrayLike) -> list[Any]:
    """The arm's capsules at joints ``q`` (rad) as trimesh meshes in the robot base frame."""
    import trimesh

    segs = robot.link_segments(np.asarray(q, dtype=float))
    out = []
    for (a, b), r in zip(segs, robot.capsules.radii):
        length = float(np.linalg.norm(b - a))
        mesh = trimesh.creation.capsule(height=length, radius=float(r), count=[24, 24])
        mesh.apply_transform(_segment_pose(a, b))
        out.append(mesh)
    return out


def held_mesh(robot: Robot, q: ArrayLike, held: HeldBox) -> Any:
    """The held box at the tool (robot base frame)."""
    import trimesh

    R, p = robot.tool_pose(np.asarray(q, dtype=float))
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, p + held.offset * R[:, 2]
    mesh = trimesh.creation.box(held.size)
    mesh.apply_transform(T)
    return mesh


def with_arm(scene: Scene, robot: Robot, q: ArrayLike, held: HeldBox | None = None) -> Scene:
    """A copy of ``scene`` with the arm at ``q`` (and the held box) among its surfaces."""
    import trimesh

    extra = list(scene.extra)
    extra.append((trimesh.util.concatenate(arm_meshes(robot, q)), ROBOT_INSTANCE, ARM_COLOR))
    if held is not None:
        extra.append((held_mesh(robot, q, held), HELD_INSTANCE, HELD_COLOR))
    return replace(scene, extra=extra)


def arm_surface(robot: Robot, q: ArrayLike, per_capsule: int = 400, seed: int = 0) -> NDArray[np.float64]:
    """Points (n, 3) spread over the surface of every link capsule at ``q`` (robot base frame)."""
    import trimesh

    rng = np.random.default_rng(seed)
    pts = [
        trimesh.sample.sample_surface(m, per_capsule, seed=int(rng.integers(1 << 31)))[0]
        for m in arm_meshes(robot, q)
    ]
    return np.concatenate(pts)


def write_arm_dataset(
    root: str | Path,
    scene: Scene,
    robot: Robot,
    q: ArrayLike,
    *,
    held: HeldBox | None = None,
    frames: int = 1,
    joints_known: bool = True,
    intr: Intrinsics = REALSENSE_640,
    T_base_camera: ArrayLike | None = None,
    pose_given: bool = True,
    seed: int = 0,
    noise: NoiseModel | None = SENSOR,
) -> Path:
    """:func:`perception.synthetic.write_dataset` of the scene with the arm at ``q`` (rad) in
    view; ``frames.json`` gets ``joint_positions`` {name: rad} and ``robot`` unless
    ``joints_known`` is False. ``ground_truth.json`` gains ``robot``: model, joints, instances."""
    root = Path(root)
    q = np.asarray(q, dtype=float)
    write_dataset(
        root,
        with_arm(scene, robot, q, held),
        frames,
        intr=intr,
        T_base_camera=T_base_camera,
        pose_given=pose_given,
        seed=seed,
        noise=noise,
    )
    joints = {n: float(v) for n, v in zip(robot.joint_names, q)}
    meta_path = root / FRAMES_FILE
    meta = json.loads(meta_path.read_text())
    if joints_known:
        for entry in meta["frames"]:
            entry.update(joint_positions=joints, robot=robot.name)
        meta_path.write_text(json.dumps(meta, indent=1) + "\n")
    gt_path = root / "ground_truth.json"
    gt = json.loads(gt_path.read_text())
    gt["robot"] = {
        "model": robot.name,
        "joint_positions": joints,
        "instance": ROBOT_INSTANCE,
        "held_instance": HELD_INSTANCE if held is not None else None,
        "held_box": None if held is None else {"size": list(held.size), "offset": held.offset},
    }
    gt_path.write_text(json.dumps(gt, indent=1) + "\n")
    return root
