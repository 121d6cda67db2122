"""Synthetic scenes of the kinds real users point the camera at, with ground truth, and the
scores the safety contract is judged by.

Kinds (:data:`KINDS`, each a function returning the scene, the camera pose and the intrinsics):
a crowded table (two boxes touching, a row of cans and boxes 2 cm apart), a top-down camera, a
camera rolled by 120 deg, a bin with walls (its floor is the support, the walls obstacles), a
wall with no table, and the crowded table at 1280x720. Rendered with
:func:`perception.synthetic.render` (the same sensor noise model).

:func:`score` measures, per frame: the fraction of each ground-truth object's observed points
inside an obstacle (the issue's 99.5 % criterion; the table slab holds the support band) and
the fraction left out as bounded noise, the object obstacles' total volume against
plain PCA ellipsoids around the points of each perceived object holding one, the pairs of objects 2 cm or more apart that
share one obstacle (``merged``), the obstacle volume over the free gaps between them, and the width
of the widest slot through each gap that no obstacle enters (``gap_free``).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from perception.frames import Intrinsics, RGBDFrame
from perception.free_space import inside_any
from perception.synthetic import (
    REALSENSE_640,
    NoiseModel,
    Scene,
    SceneObject,
    box,
    cylinder,
    default_camera,
    look_at,
    render,
)
from perception.workspace import NOISE

HD = Intrinsics(1280, 720, 912.7, 912.7, 639.5, 359.5, 1000.0)
GAP = 0.02  # m, the free gap between neighbours in the crowded row
SENSOR = NoiseModel()  # the default sensor model of the renderings
WALL_ID = 200  # instance id of surfaces that are not ground-truth objects (bin walls, a wall)


def _pose(x: float, y: float, yaw_deg: float = 0.0) -> NDArray[np.float64]:
    a = math.radians(yaw_deg)
    T = np.eye(4)
    T[:2, :2] = [[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]]
    T[:2, 3] = x, y
    return T


def crowded_scene() -> tuple[Scene, list[tuple[int, int]]]:
    """Two boxes touching, and a row of five objects (boxes, cans, a ball) 2 cm apart along y
    (across the view of :func:`perception.synthetic.default_camera`); the list of the object index
    pairs that are 2 cm apart."""
    import trimesh

    ball = trimesh.creation.icosphere(subdivisions=3, radius=0.04)
    ball.apply_translation([0, 0, 0.04])
    objs = [
        SceneObject("tall_box", [box([0.08, 0.08, 0.18], [0, 0, 0])], _pose(0.30, 0.35), (200, 40, 40)),
        SceneObject("flat_box", [box([0.08, 0.08, 0.06], [0, 0, 0])], _pose(0.38, 0.35), (40, 200, 40)),
    ]
    row = [("can_a", 0.035), ("box_a", 0.04), ("ball", 0.04), ("can_b", 0.03), ("box_b", 0.045)]
    y = -0.10
    for name, r in row:
        y += r
        part = box([2 * r, 2 * r, 0.12], [0, 0, 0]) if name.startswith("box") else cylinder(r, 0.14, 0.0)
        if name == "ball":
            part = ball
        objs.append(SceneObject(name, [part], _pose(0.50, y), (60, 90, 200)))
        y += r + GAP
    pairs = [(k, k + 1) for k in range(2, 2 + len(row) - 1)]
    return Scene(objs, table_center=(0.45, 0.15), table_size=(0.9, 0.9), name="crowded"), pairs


def bin_scene() -> Scene:
    """A 40 x 30 cm bin (its floor is the table top, z = 0) with 15 cm walls, four objects in it."""
    import trimesh

    walls = [
        box([0.42, 0.01, 0.15], [0.45, 0.15 - 0.155, 0.0]),
        box([0.42, 0.01, 0.15], [0.45, 0.15 + 0.155, 0.0]),
        box([0.01, 0.30, 0.15], [0.45 - 0.205, 0.15, 0.0]),
        box([0.01, 0.30, 0.15], [0.45 + 0.205, 0.15, 0.0]),
    ]
    objs = [
        SceneObject("box", [box([0.10, 0.06, 0.08], [0, 0, 0])], _pose(0.36, 0.10, 20), (200, 40, 40)),
        SceneObject("can", [cylinder(0.03, 0.10, 0.0)], _pose(0.52, 0.20), (40, 200, 40)),
        SceneObject("flat", [box([0.12, 0.08, 0.03], [0, 0, 0])], _pose(0.50, 0.06, -15), (60, 90, 200)),
        SceneObject("cube", [box([0.05, 0.05, 0.05], [0, 0, 0])], _pose(0.37, 0.23), (200, 200, 40)),
    ]
    extra = [(trimesh.util.concatenate(walls), WALL_ID, (120, 120, 120))]
    return Scene(
        objs,
        table_center=(0.45, 0.15),
        table_size=(0.40, 0.30),
        table_thickness=0.01,
        extra=extra,
        name="bin",
    )


def random_bin(rng: np.random.Generator) -> tuple[Scene, NDArray[np.float64]]:
    """A bin of random size (30-60 x 25-45 cm, walls 6-20 cm high and 0.5-2 cm thick; its floor is
    the table top, z = 0) holding 1-4 boxes and cans at random, and a camera 1.2-1.8 times the bin's
    longer side from its centre (the bin fills most of the view, as in bin picking), 5-40 deg from
    the vertical, from any side: the bin kind over its range."""
    import trimesh

    w, d, h, t = (
        rng.uniform(0.30, 0.60),
        rng.uniform(0.25, 0.45),
        rng.uniform(0.06, 0.20),
        rng.uniform(0.005, 0.02),
    )
    cx, cy = 0.45, 0.10
    walls = [
        box([w, t, h], [cx, cy - d / 2 + t / 2, 0.0]),
        box([w, t, h], [cx, cy + d / 2 - t / 2, 0.0]),
        box([t, d - 2 * t, h], [cx - w / 2 + t / 2, cy, 0.0]),
        box([t, d - 2 * t, h], [cx + w / 2 - t / 2, cy, 0.0]),
    ]
    objs = []
    for k in range(int(rng.integers(1, 5))):
        a, b = rng.uniform(0.03, 0.06, 2)  # half sizes in plan
        x = rng.uniform(cx - w / 2 + t + a + 0.005, cx + w / 2 - t - a - 0.005)
        y = rng.uniform(cy - d / 2 + t + b + 0.005, cy + d / 2 - t - b - 0.005)
        if rng.random() < 0.5:
            part = box([2 * a, 2 * b, rng.uniform(0.03, 0.12)], [0, 0, 0])
        else:
            part = cylinder(min(a, b), rng.uniform(0.04, 0.12), 0.0)
        objs.append(
            SceneObject(f"object{k}", [part], _pose(x, y, rng.uniform(0, 90)), (200, 40 + 50 * k, 40))
        )
    scene = Scene(
        objs,
        table_center=(cx, cy),
        table_size=(w, d),
        table_thickness=0.01,
        extra=[(trimesh.util.concatenate(walls), WALL_ID, (120, 120, 120))],
        name="bin",
    )
    distance = rng.uniform(1.2, 1.8) * max(w, d)  # the bin fills most of the view, as in bin picking
    camera = default_camera(scene, distance, rng.uniform(5.0, 40.0), rng.uniform(-180.0, 180.0))
    return scene, camera


def wall_scene() -> Scene:
    """No table: a wall 1.2 m in front of the camera (the table is far out of view)."""
    wall = box([0.02, 3.0, 3.0], [1.6, 0.0, -1.5])
    return Scene(
        [],
        table_center=(50.0, 50.0),
        table_size=(0.1, 0.1),
        floor_z=None,
        extra=[(wall, WALL_ID, (200, 200, 200))],
        name="wall",
    )


def rolled(T: NDArray[np.float64], roll_deg: float) -> NDArray[np.float64]:
    """The camera pose turned by ``roll_deg`` about its optical axis."""
    a = math.radians(roll_deg)
    R = np.eye(4)
    R[:2, :2] = [[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]]
    return np.asarray(T, float) @ R


def top_down(scene: Scene, height: float = 0.8) -> NDArray[np.float64]:
    """A camera ``height`` above the table centre looking straight down."""
    c = np.array([*scene.table_center, 0.0])
    return look_at(c + [0.0, 0.0, height], c, up=(1.0, 0.0, 0.0))


Kind = Callable[[], tuple[Scene, NDArray[np.float64], Intrinsics]]


def _crowded() -> tuple[Scene, NDArray[np.float64], Intrinsics]:
    s = crowded_scene()[0]
    return s, default_camera(s, 0.85), REALSENSE_640


def _top() -> tuple[Scene, NDArray[np.float64], Intrinsics]:
    s = crowded_scene()[0]
    return s, top_down(s), REALSENSE_640


def _roll() -> tuple[Scene, NDArray[np.float64], Intrinsics]:
    s = crowded_scene()[0]
    return s, rolled(default_camera(s, 0.85), 120.0), REALSENSE_640


def _bin() -> tuple[Scene, NDArray[np.float64], Intrinsics]:
    s = bin_scene()
    return s, default_camera(s, 0.75, tilt_deg=25.0), REALSENSE_640


def _wall() -> tuple[Scene, NDArray[np.float64], Intrinsics]:
    return wall_scene(), look_at([0.4, 0.0, 0.3], [1.6, 0.0, 0.3]), REALSENSE_640


def _hd() -> tuple[Scene, NDArray[np.float64], Intrinsics]:
    s = crowded_scene()[0]
    return s, default_camera(s, 0.85), HD


KINDS: dict[str, Kind] = {
    "crowded": _crowded,
    "top_down": _top,
    "rolled": _roll,
    "bin": _bin,
    "wall": _wall,
    "crowded_hd": _hd,
}


@dataclass
class Rendering:
    """One frame of a kind: the frame (pose given or not), the scene, the true pose, the instances."""

    frame: RGBDFrame
    scene: Scene
    T_base_camera: NDArray[np.float64]
    instances: NDArray[np.uint8]


def make(kind: str, *, pose: bool = True, seed: int = 0, noise: NoiseModel | None = SENSOR) -> Rendering:
    """Render one frame of ``kind`` (see :data:`KINDS`) with the sensor model ``noise`` (None:
    exact depth); ``pose=False`` leaves the pose out."""
    scene, T, intr = KINDS[kind]()
    return make_scene(scene, T, intr, pose=pose, seed=seed, noise=noise)


def make_scene(
    scene: Scene,
    T: NDArray[np.float64],
    intr: Intrinsics,
    *,
    pose: bool = True,
    seed: int = 0,
    noise: NoiseModel | None = SENSOR,
) -> Rendering:
    """Render ``scene`` from the camera pose ``T`` (base frame) as :func:`make` renders a kind."""
    out = render(scene, intr, T, np.random.default_rng(seed), noise)
    frame = RGBDFrame(out.depth, intr, out.color, T if pose else None, name=scene.name)
    return Rendering(frame, scene, T, out.instances)


def pca_ellipsoid_volume(points: NDArray[np.floating]) -> float:
    """Volume of the plain PCA ellipsoid around points (k, 3): principal axes, semi-axes the
    standard deviations scaled until every point is inside."""
    p = np.asarray(points, float)
    if len(p) < 4:
        return 0.0
    c = p - p.mean(axis=0)
    w, V = np.linalg.eigh(np.cov(c.T))
    sd = np.sqrt(np.maximum(w, 1e-6))  # at least 1 mm: a flat patch still has a thickness
    q = (c @ V) / sd
    k = float(np.sqrt((q * q).sum(axis=1).max()))
    return float(4.0 / 3.0 * math.pi * np.prod(sd * k))


def score(result: Any, r: Rendering, pairs: list[tuple[int, int]] | None = None) -> dict[str, Any]:
    """The contract's scores of a perception result on a rendering (see the module docstring).
    Points are the rendered frame's own depth points (true base frame)."""
    from perception.cloud import flat_points
    from perception.geometry import invert

    fix = r.T_base_camera @ invert(result.T_base_camera)  # perception's base frame -> the true one
    g = result.grid
    inst = r.instances[:: g.stride, :: g.stride]
    labels = result.point_labels()
    per: list[dict[str, Any]] = []
    owner: dict[int, int] = {}
    for k, obj in enumerate(r.scene.objects):
        pix = np.flatnonzero((inst.reshape(-1) == 2 + k) & g.valid.reshape(-1))
        if len(pix) == 0:
            continue
        pts = flat_points(g.depth, pix, g.intrinsics, g.stride, result.T_base_camera).astype(np.float64)
        inside = inside_any([o.shape for o in result.obstacles], pts)
        noise = (g.codes.reshape(-1)[pix] == NOISE) & ~inside  # left out as bounded noise
        per.append(
            {
                "name": obj.name,
                "points": len(pts),
                "inside": float(inside.mean()),
                "noise": float(noise.mean()),
            }
        )
        ids, counts = np.unique(labels.reshape(-1)[pix], return_counts=True)
        owner[k] = int(ids[np.argmax(counts)])
    clusters = {o for o in owner.values() if o > 0}  # the perceived objects holding true ones
    observed = result.object_points()
    pca = sum(pca_ellipsoid_volume(observed[o]) for o in clusters)
    object_volume = sum(o.shape.volume() for o in result.objects if o.object_id in clusters)
    merged = [
        (r.scene.objects[a].name, r.scene.objects[b].name)
        for a, b in (pairs or [])
        if a in owner and b in owner and owner[a] == owner[b] > 0
    ]
    to_perceived = np.asarray(
        np.linalg.inv(fix), dtype=np.float64
    )  # the gap samples are placed in the true base frame
    return {
        "objects": per,
        "min_inside": min((float(o["inside"]) for o in per), default=1.0),
        "object_volume": object_volume,
        "pca_volume": pca,
        "merged": merged,
        "gap_volume": _gap_volume(result, r, pairs or [], to_perceived),
        "gap_free": [_gap_free_width(result, r, p, to_perceived) for p in pairs or []],
    }


def _in_objects(
    result: Any, points: NDArray[np.float64], to_perceived: NDArray[np.float64]
) -> NDArray[np.bool_]:
    """Which points (k, 3; true base frame) are inside an object obstacle of ``result``;
    ``to_perceived``: true base frame -> perception's."""
    return inside_any(
        [o.shape for o in result.objects], points @ to_perceived[:3, :3].T + to_perceived[:3, 3]
    )


def _gap_slab(r: Rendering, a: int, b: int) -> tuple[float, float, float]:
    """The free gap between paired objects ``a`` and ``b`` of the crowded row: (x of the row, y of
    a's side, y of b's side), true base frame."""
    oa, ob = r.scene.objects[a], r.scene.objects[b]
    right = oa.T_base_object[1, 3] + oa.mesh().bounds[1][1]
    left = ob.T_base_object[1, 3] + ob.mesh().bounds[0][1]
    return float(oa.T_base_object[0, 3]), float(right), float(left)


def _gap_free_width(
    result: Any, r: Rendering, pair: tuple[int, int], to_perceived: NDArray[np.float64]
) -> float:
    """Width (m) of the widest slot through the gap between the pair that no object obstacle
    enters: planes across the gap every 0.5 mm, each sampled on a 6 cm (along x) by 5 cm (1 cm to
    6 cm above the table) grid every 5 mm; the longest run of planes with no sample inside."""
    x, right, left = _gap_slab(r, *pair)
    ys = np.arange(right, left + 1e-9, 0.0005)
    gx, gz = np.meshgrid(np.arange(x - 0.03, x + 0.03 + 1e-9, 0.005), np.arange(0.01, 0.06 + 1e-9, 0.005))
    n = gx.size
    pts = np.column_stack([np.tile(gx.ravel(), len(ys)), np.repeat(ys, n), np.tile(gz.ravel(), len(ys))])
    inside = _in_objects(result, pts, to_perceived)
    free = np.asarray(~inside.reshape(len(ys), n).any(axis=1), dtype=bool).tolist()
    best = run = 0
    for f in free:
        run = run + 1 if f else 0
        best = max(best, run)
    return max(best - 1, 0) * 0.0005


def _gap_volume(
    result: Any, r: Rendering, pairs: list[tuple[int, int]], to_perceived: NDArray[np.float64]
) -> float:
    """Obstacle volume (m^3, Monte Carlo) in the free slabs between the paired objects: the
    middle 1 cm of each gap (along y), 1 cm to 6 cm above the table, 6 cm along x."""
    rng = np.random.default_rng(0)
    total = 0.0
    for a, b in pairs:
        x, right, left = _gap_slab(r, a, b)
        mid = 0.5 * (right + left)
        lo = np.array([x - 0.03, mid - 0.005, 0.01])
        hi = np.array([x + 0.03, mid + 0.005, 0.06])
        inside = _in_objects(result, lo + rng.random((2000, 3)) * (hi - lo), to_perceived)
        total += float(inside.mean()) * float(np.prod(hi - lo))
    return total
