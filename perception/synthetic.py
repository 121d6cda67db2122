"""Synthetic tabletop scenes with ground truth: trimesh primitives ray cast by Open3D.

A scene is a table (top at z = 0 of the robot base frame), an optional floor, and objects made of
primitives (a lamp is a base, a pole and a shade). :func:`render` casts one ray per pixel (OpenCV
pinhole, pixel centres at integer coordinates like :mod:`perception.cloud`) and applies a depth
sensor model (:class:`NoiseModel`): axial noise growing with the square of the depth, dropout at
grazing incidence and at depth edges, flying pixels between foreground and background at edges,
random dropout, and millimetre quantisation. :func:`write_dataset` writes the project's folder
format plus ``ground_truth.json`` (each object's mesh in its own frame, ``meshes/NAME.ply``, and its
pose ``T_base_object``), and ``instances/NNNNNN.png`` (0 none, 1 table, 2 + k object k).
:func:`evaluate` scores a perception result against the ground truth.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from perception.errors import DatasetError
from perception.folder_writer import write_camera, write_frame, write_frames_meta
from perception.frames import Intrinsics

REALSENSE_640 = Intrinsics(640, 480, 612.937, 613.173, 322.549, 248.158, 1000.0)  # the bundled real camera


def _pose(xyz: ArrayLike, yaw_deg: float = 0.0) -> NDArray[np.float64]:
    T = np.eye(4)
    a = math.radians(yaw_deg)
    T[:3, :3] = np.array([[math.cos(a), -math.sin(a), 0.0], [math.sin(a), math.cos(a), 0.0], [0.0, 0.0, 1.0]])
    T[:3, 3] = xyz
    return T


@dataclass
class SceneObject:
    """An object: primitive parts (trimesh, object frame, z = 0 at its bottom), pose in the base frame."""

    name: str
    parts: list[Any]  # trimesh.Trimesh, object frame
    T_base_object: NDArray[np.float64]
    color: tuple[int, int, int]

    def mesh(self) -> Any:
        """All parts as one mesh in the object frame."""
        import trimesh

        return trimesh.util.concatenate(self.parts)

    def volume(self) -> float:
        """Sum of the parts' volumes (m^3); parts do not overlap."""
        return float(sum(p.volume for p in self.parts))


@dataclass
class Scene:
    """A tabletop: table top at z = 0 (base frame), centred at ``table_center`` with ``table_size``."""

    objects: list[SceneObject]
    table_center: tuple[float, float] = (0.45, 0.1)
    table_size: tuple[float, float] = (1.0, 1.4)
    table_thickness: float = 0.04
    floor_z: float | None = -0.75  # None: no floor
    name: str = "scene"
    # surfaces that are not objects of the ground truth, e.g. the robot arm (perception.synthetic_arm):
    # (trimesh in the base frame, instance id, colour)
    extra: list[tuple[Any, int, tuple[int, int, int]]] = field(default_factory=list)


def cylinder(r: float, h: float, z0: float, sections: int = 40) -> Any:
    """A vertical cylinder mesh of radius ``r`` and height ``h`` from ``z = z0`` (metres)."""
    import trimesh

    m = trimesh.creation.cylinder(radius=r, height=h, sections=sections)
    m.apply_translation([0, 0, z0 + h / 2])
    return m


def box(size: ArrayLike, at: ArrayLike) -> Any:
    """A box mesh of ``size`` whose bottom face is centred at ``at`` (metres)."""
    import trimesh

    size = np.asarray(size, float)
    m = trimesh.creation.box(size)
    m.apply_translation(np.asarray(at, float) + [0, 0, size[2] / 2])
    return m


def lamp(at: ArrayLike, name: str = "lamp") -> SceneObject:
    """A desk lamp: base disc, thin pole, and a wide shade on top (the paper's three-ellipsoid object)."""
    parts = [cylinder(0.07, 0.02, 0.0), cylinder(0.008, 0.28, 0.02, 16), cylinder(0.09, 0.10, 0.30)]
    xy = np.asarray(at, dtype=float)
    return SceneObject(name, parts, _pose([xy[0], xy[1], 0.0]), (230, 200, 60))


def paper_scene() -> Scene:
    """The paper's experiment: five objects on a table, one of them a lamp (positions in the base
    frame near the experiment's target [0.216, 0.383, 0.14] m)."""
    import trimesh

    ball = trimesh.creation.icosphere(subdivisions=3, radius=0.06)
    ball.apply_translation([0, 0, 0.06])
    objects = [
        lamp((0.45, 0.15)),
        SceneObject("box", [box([0.16, 0.06, 0.24], [0, 0, 0])], _pose([0.33, 0.55, 0], 30), (200, 40, 40)),
        SceneObject("can", [cylinder(0.04, 0.12, 0.0)], _pose([0.62, 0.45, 0]), (60, 90, 200)),
        SceneObject("ball", [ball], _pose([0.22, -0.12, 0]), (60, 180, 80)),
        SceneObject(
            "l_block",
            [box([0.20, 0.06, 0.08], [0, 0, 0]), box([0.06, 0.12, 0.08], [0.07, 0.09, 0])],
            _pose([0.64, -0.2, 0], -20),
            (150, 80, 170),
        ),
    ]
    return Scene(objects, name="paper")


def touching_scene() -> Scene:
    """Two boxes of different heights touching side by side, and a can touching a box."""
    objects = [
        SceneObject(
            "pair",
            [box([0.12, 0.10, 0.20], [-0.06, 0, 0]), box([0.12, 0.10, 0.06], [0.06, 0, 0])],
            _pose([0.45, 0.25, 0], 10),
            (200, 120, 40),
        ),
        SceneObject(
            "can_box",
            [cylinder(0.035, 0.15, 0.0), box([0.10, 0.08, 0.05], [0.085, 0, 0])],
            _pose([0.45, -0.15, 0], -30),
            (40, 160, 160),
        ),
    ]
    return Scene(objects, name="touching")


def look_at(eye: ArrayLike, target: ArrayLike, up: ArrayLike = (0, 0, 1)) -> NDArray[np.float64]:
    """``T_base_camera`` of an OpenCV camera (x right, y down, z forward) at ``eye`` looking at ``target``."""
    eye, target, up = (np.asarray(v, float) for v in (eye, target, up))
    z = target - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, up)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = x, y, z, eye
    return T


def default_camera(
    scene: Scene, distance: float = 0.95, tilt_deg: float = 50.0, azimuth_deg: float = 0.0
) -> NDArray[np.float64]:
    """A camera across the table from the robot, looking down at ``tilt_deg`` from the vertical."""
    target = np.array([scene.table_center[0], scene.table_center[1], 0.0])
    t, a = math.radians(tilt_deg), math.radians(azimuth_deg)
    eye = target + distance * np.array([math.sin(t) * math.cos(a), math.sin(t) * math.sin(a), math.cos(t)])
    return look_at(eye, target)


@dataclass(frozen=True)
class NoiseModel:
    """Depth sensor model (metres): sigma(z) = sigma0 + sigma2 * z^2 axial noise, dropouts, flying pixels."""

    sigma0: float = 0.0005
    sigma2: float = 0.0015
    grazing_cos: float = 0.2  # incidence cosine below which readings drop ...
    grazing_drop: float = 0.8  # ... with this probability
    edge_jump: float = 0.02  # depth edges: neighbours differing by more than this
    edge_drop: float = 0.4
    flying: float = 0.05  # probability that an edge pixel reads a mix of both sides
    random_drop: float = 0.01
    color_noise: float = 3.0  # grey levels


@dataclass
class Rendered:
    color: NDArray[np.uint8]
    depth: NDArray[np.float32]  # metres, 0 = no reading
    instances: NDArray[np.uint8]  # 0 none, 1 table, 2 + k object k


def _scene_meshes(scene: Scene) -> list[tuple[Any, int, tuple[int, int, int]]]:
    """(mesh in base frame, instance id, colour) per surface."""
    meshes = []
    cx, cy = scene.table_center
    sx, sy = scene.table_size
    meshes.append((box([sx, sy, scene.table_thickness], [cx, cy, -scene.table_thickness]), 1, (170, 120, 70)))
    if scene.floor_z is not None:
        meshes.append((box([8.0, 8.0, 0.01], [cx, cy, scene.floor_z - 0.01]), 0, (90, 90, 100)))
    for k, obj in enumerate(scene.objects):
        m = obj.mesh()
        m.apply_transform(obj.T_base_object)
        meshes.append((m, 2 + k, obj.color))
    meshes.extend(scene.extra)
    return meshes


# long: the ray-casting setup and one pass over the hits
def render(
    scene: Scene,
    intr: Intrinsics,
    T_base_camera: ArrayLike,
    rng: np.random.Generator | None = None,
    noise: NoiseModel | None = NoiseModel(),
) -> Rendered:
    """Ray cast the scene from ``T_base_camera``; ``noise=None`` gives exact depth."""
    import open3d as o3d

    rng = rng or np.random.default_rng(0)
    T = np.asarray(T_base_camera, float)
    rc = o3d.t.geometry.RaycastingScene()
    info = []
    for mesh, inst, color in _scene_meshes(scene):
        rc.add_triangles(
            o3d.core.Tensor(np.asarray(mesh.vertices, np.float32)),  # type: ignore[call-overload]
            o3d.core.Tensor(np.asarray(mesh.faces, np.uint32)),  # type: ignore[call-overload]
        )
        info.append((inst, color))
    # Open3D puts pixel centres at u + 0.5; shift the principal point so they match ours
    K = np.array([[intr.fx, 0, intr.cx + 0.5], [0, intr.fy, intr.cy + 0.5], [0, 0, 1.0]])
    world_to_cam = np.linalg.inv(T)
    # open3d's stubs do not declare Tensor(numpy array)
    rays = rc.create_rays_pinhole(
        o3d.core.Tensor(K),  # type: ignore[call-overload]
        o3d.core.Tensor(world_to_cam),  # type: ignore[call-overload]
        intr.width,
        intr.height,
    )
    hit = rc.cast_rays(rays)
    depth = hit["t_hit"].numpy().astype(np.float32)  # ray directions have unit z in the camera: t = depth
    gid = hit["geometry_ids"].numpy()
    normals = hit["primitive_normals"].numpy()
    miss = ~np.isfinite(depth)
    depth[miss] = 0.0
    gid = np.where(miss, 0, gid).astype(np.int64)
    inst_lut = np.array([i for i, _ in info], dtype=np.uint8)
    col_lut = np.array([c for _, c in info], dtype=np.float32)
    instances = np.where(miss, 0, inst_lut[gid]).astype(np.uint8)
    dirs = rays.numpy()[..., 3:]
    dirs = dirs / np.linalg.norm(dirs, axis=-1, keepdims=True)
    cosi = np.abs(np.sum(dirs * normals, axis=-1))
    light = np.array([0.3, -0.2, 0.93])
    shade = 0.35 + 0.65 * np.abs(normals @ light)
    color = col_lut[gid] * shade[..., None]
    color[miss] = 0.0
    if noise is not None:
        color += rng.normal(0.0, noise.color_noise, color.shape)
        z = depth.astype(np.float64)
        z_noisy = z + rng.normal(0.0, 1.0, z.shape) * (noise.sigma0 + noise.sigma2 * z * z)
        edge = np.zeros(z.shape, dtype=bool)
        for axis in (0, 1):
            jump = np.abs(np.diff(z, axis=axis)) > noise.edge_jump
            sl_a = [slice(None)] * 2
            sl_b = [slice(None)] * 2
            sl_a[axis], sl_b[axis] = slice(None, -1), slice(1, None)
            edge[tuple(sl_a)] |= jump
            edge[tuple(sl_b)] |= jump
        # flying pixels: an edge pixel reads a blend of itself and its far neighbour
        fly = edge & (rng.random(z.shape) < noise.flying)
        far = np.maximum(
            np.maximum(np.roll(z, 1, 0), np.roll(z, -1, 0)), np.maximum(np.roll(z, 1, 1), np.roll(z, -1, 1))
        )
        w = rng.random(z.shape)
        z_noisy = np.where(fly, w * z + (1 - w) * far, z_noisy)
        drop = rng.random(z.shape) < noise.random_drop
        drop |= (cosi < noise.grazing_cos) & (rng.random(z.shape) < noise.grazing_drop)
        drop |= edge & ~fly & (rng.random(z.shape) < noise.edge_drop)
        z_noisy[drop | miss] = 0.0
        depth = (np.round(z_noisy * intr.depth_scale) / intr.depth_scale).astype(np.float32)  # sensor units
    return Rendered(np.clip(color, 0, 255).astype(np.uint8), depth, instances)


def write_dataset(
    root: str | Path,
    scene: Scene,
    frames: int = 3,
    *,
    intr: Intrinsics = REALSENSE_640,
    T_base_camera: ArrayLike | None = None,
    pose_given: bool = True,
    seed: int = 0,
    noise: NoiseModel | None = NoiseModel(),
) -> Path:
    """Render ``frames`` noisy frames of a static scene into the folder format with ground truth.

    ``pose_given=False`` leaves ``T_base_camera`` out of ``camera.json`` (perception must then find
    the base frame on the table; the ground truth stays in the true base frame)."""
    import cv2

    root = Path(root)
    T = default_camera(scene) if T_base_camera is None else np.asarray(T_base_camera, float)
    write_camera(root, intr, T if pose_given else None)
    (root / "meshes").mkdir(parents=True, exist_ok=True)
    (root / "instances").mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    entries = []
    for i in range(frames):
        out = render(scene, intr, T, rng, noise)
        name = f"{i:06d}"
        write_frame(root, name, out.color, out.depth, intr)
        cv2.imwrite(str(root / "instances" / f"{name}.png"), out.instances)
        entries.append({"name": name, "stamp": i / 30.0})
    write_frames_meta(root, entries)
    gt: dict[str, Any] = {
        "frame": "robot base, metres, z up; table top at z = 0",
        "scene": scene.name,
        "T_base_camera": T.round(9).tolist(),
        "table": {"center": list(scene.table_center), "size": list(scene.table_size), "top_z": 0.0},
        "objects": [],
    }
    for k, obj in enumerate(scene.objects):
        mesh_path = f"meshes/{obj.name}.ply"
        obj.mesh().export(root / mesh_path)
        gt["objects"].append(
            {
                "name": obj.name,
                "instance": 2 + k,
                "mesh": mesh_path,
                "T_base_object": obj.T_base_object.round(9).tolist(),
                "volume": obj.volume(),
                "parts": len(obj.parts),
            }
        )
    (root / "ground_truth.json").write_text(json.dumps(gt, indent=1) + "\n")
    return root


@dataclass
class GroundTruth:
    objects: list[dict[str, Any]]  # name, instance, volume, mesh (trimesh, base frame)
    T_base_camera: NDArray[np.float64]
    root: Path
    data: dict[str, Any] = field(default_factory=dict)


def load_ground_truth(root: str | Path) -> GroundTruth:
    """``ground_truth.json`` with each object's mesh loaded and moved to the base frame."""
    import trimesh

    root = Path(root)
    path = root / "ground_truth.json"
    try:
        data = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise DatasetError(f"{path}: cannot read ground truth ({exc})") from exc
    objects = []
    for entry in data["objects"]:
        mesh = trimesh.load(root / entry["mesh"], force="mesh")
        mesh.apply_transform(np.asarray(entry["T_base_object"], float))
        objects.append({**entry, "mesh": mesh})
    return GroundTruth(objects, np.asarray(data["T_base_camera"], float), root, data)


# long: every ground-truth figure of a frame in one place
def evaluate(
    result: Any,
    gt: GroundTruth,
    instances: NDArray[np.uint8] | None = None,
    samples: int = 3000,
    seed: int = 0,
) -> dict[str, Any]:
    """Score a :class:`perception.perceive.PerceptionResult` against the ground truth (base frame).

    If perception estimated the base frame from the table, fitted shapes are first mapped into the
    true base frame through the camera (``T_true_base_camera @ inv(T_base_camera_used)``).

    Returns per object: ``surface_inside`` (fraction of points sampled on the true surface, all sides,
    inside some fitted object obstacle), ``volume_ratio`` (fitted volume of the objects whose points
    mostly belong to it over its true volume) and ``found``; overall ``observed_inside`` (fraction
    of observed object points inside their obstacles: 1.0 by construction), ``tightness`` (all
    fitted object volume / all true object volume), ``found``/``present``."""
    import trimesh

    from motion.superellipsoid import Superellipsoid
    from perception.geometry import invert
    from perception.perceive import containment

    fix = gt.T_base_camera @ invert(result.T_base_camera)
    R, t = fix[:3, :3], fix[:3, 3]
    shapes = [
        Superellipsoid(R @ o.shape.center + t, o.shape.semi_axes, o.shape.exponent, R @ o.shape.rotation)
        for o in result.objects
    ]
    rng = np.random.default_rng(seed)
    labels = result.point_labels()
    inst = None
    if instances is not None:
        s = result.grid.stride if result.grid is not None else result.stride  # the labels' grid
        inst = instances[::s, ::s][: labels.shape[0], : labels.shape[1]]
    per: list[dict[str, Any]] = []
    for entry in gt.objects:
        pts = trimesh.sample.sample_surface(entry["mesh"], samples, seed=int(rng.integers(1 << 31)))[0]
        inside = np.zeros(len(pts), dtype=bool)
        for sh in shapes:
            inside |= sh.contains(pts)
        row: dict[str, Any] = {
            "name": entry["name"],
            "surface_inside": float(inside.mean()),
            "true_volume": entry["volume"],
        }
        if inst is not None:
            mine = labels[inst == entry["instance"]]
            obj_ids = mine[mine > 0]
            row["visible_pixels"] = int(mine.size)
            row["found"] = bool(mine.size > 0 and obj_ids.size >= 0.5 * mine.size)
            if obj_ids.size:
                ids, counts = np.unique(obj_ids, return_counts=True)
                main = ids[np.argmax(counts)]
                vol = sum(o.shape.volume() for o in result.objects if o.object_id == main)
                row["volume_ratio"] = float(vol / entry["volume"])
        per.append(row)
    true_vol = sum(e["volume"] for e in gt.objects)
    fitted_vol = sum(o.shape.volume() for o in result.objects)
    out: dict[str, Any] = {
        "objects": per,
        "observed_inside": containment(result),
        "tightness": float(fitted_vol / true_vol) if true_vol > 0 else math.nan,
        "present": len(gt.objects),
    }
    if inst is not None:
        out["found"] = int(sum(r.get("found", False) for r in per))
    return out
