"""Scene files: what a run starts from, what it aims for and what happens on the way.

A scene is a JSON object with exactly the keys documented in the README (others are rejected):
``name``, ``space`` ("task" | "joint"), ``start``, ``target``, ``dt``, ``duration``, ``tolerance``,
``dynamics`` {alpha, beta}, ``obstacles`` [{id, center, semi_axes, m, rotation, gain, eta,
appear_at, vanish_at}], ``target_changes`` [{at, target}], ``robot`` {model, start_joints_deg}.
Times in seconds; positions in metres in the robot base frame (task space) or radians (joint space).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from motion.avoidance import Obstacle
from motion.errors import GeneratorError, SceneError, ShapeError
from motion.generator import Dynamics
from motion.superellipsoid import Superellipsoid
from motion.validation import check_keys, fail, number, point, string, vector

SCENE_KEYS = {
    "name",
    "space",
    "start",
    "target",
    "dt",
    "duration",
    "tolerance",
    "dynamics",
    "obstacles",
    "target_changes",
    "robot",
}
OBSTACLE_KEYS = {"id", "center", "semi_axes", "m", "rotation", "gain", "eta", "appear_at", "vanish_at"}
DYNAMICS_KEYS = {"alpha", "beta"}
TARGET_CHANGE_KEYS = {"at", "target"}
ROBOT_KEYS = {"model", "start_joints_deg", "orientation"}


@dataclass(frozen=True)
class SceneObstacle:
    """An obstacle of a scene and when it is present (``vanish_at`` None: until the end)."""

    obstacle: Obstacle
    appear_at: float = 0.0
    vanish_at: float | None = None

    def present(self, t: float) -> bool:
        return self.appear_at <= t and (self.vanish_at is None or t < self.vanish_at)


@dataclass(frozen=True)
class RobotSpec:
    """The arm a scene runs on. ``orientation``: "hold" keeps the tool's start orientation (6-D
    CLIK task), "free" controls the position only (3-D task)."""

    model: str
    start_joints_deg: list[float]
    orientation: str = "hold"


@dataclass
class Scene:
    name: str
    space: str
    start: NDArray[np.float64]
    target: NDArray[np.float64]
    dt: float = 0.001
    duration: float = 120.0
    tolerance: float = 0.005
    dynamics: Dynamics = field(default_factory=Dynamics)
    obstacles: list[SceneObstacle] = field(default_factory=list)
    target_changes: list[tuple[float, NDArray[np.float64]]] = field(default_factory=list)
    robot: RobotSpec | None = None
    path: Path | None = None

    @property
    def dim(self) -> int:
        return int(self.start.size)

    @property
    def final_target(self) -> NDArray[np.float64]:
        return self.target_changes[-1][1] if self.target_changes else self.target


def _number(where: str, value: Any, **bounds: Any) -> float:
    return number(where, value, SceneError, **bounds)


def _object(
    where: str, value: Any, allowed: set[str], required: set[str] | frozenset[str] = frozenset()
) -> dict[str, Any]:
    return check_keys(where, value, SceneError, allowed, required, sep=": ")


def parse_scene(data: Any, source: str = "<scene>") -> Scene:
    """Validate a scene dict; every error names ``source`` and the field at fault."""
    d = _object(source, data, SCENE_KEYS, {"name", "space", "start", "target"})
    name = string(f"{source}: name", d["name"], SceneError)
    if not name:
        fail(SceneError, f"{source}: name", "expected a non-empty string")
    if d["space"] not in ("task", "joint"):
        fail(SceneError, f"{source}: space", f"expected 'task' or 'joint', got {d['space']!r}")
    start = point(f"{source}: start", d["start"], SceneError, 3 if d["space"] == "task" else None)
    n = start.size
    target = point(f"{source}: target", d["target"], SceneError, n)
    dt = _number(f"{source}: dt", d.get("dt", 0.001), positive=True, maximum=0.1)  # coarser: not the dynamics
    duration = _number(f"{source}: duration", d.get("duration", 120.0), positive=True)
    tolerance = _number(f"{source}: tolerance", d.get("tolerance", 0.005), positive=True)
    dyn = _object(f"{source}: dynamics", d.get("dynamics", {}), DYNAMICS_KEYS)
    dynamics = Dynamics(
        alpha=_number(f"{source}: dynamics.alpha", dyn.get("alpha", 8.5), positive=True),
        beta=_number(f"{source}: dynamics.beta", dyn.get("beta", 1.0), positive=True),
    )
    scene = Scene(
        name,
        d["space"],
        start,
        target,
        dt,
        duration,
        tolerance,
        dynamics,
        _parse_obstacles(d.get("obstacles", []), source, n),
        _parse_target_changes(d.get("target_changes", []), source, n),
        _parse_robot(d.get("robot"), source),
    )
    check_scene(scene, source)
    return scene


def _parse_obstacles(raw_obstacles: Any, source: str, n: int) -> list[SceneObstacle]:
    if not isinstance(raw_obstacles, list):
        fail(SceneError, f"{source}: obstacles", "expected a list", "type")
    obstacles: list[SceneObstacle] = []
    seen: set[str] = set()
    for k, raw in enumerate(raw_obstacles):
        so = _parse_obstacle(raw, f"{source}: obstacles[{k}]", source, n)
        if so.obstacle.id in seen:
            fail(SceneError, f"{source}: obstacle {so.obstacle.id!r}", "id is not unique")
        seen.add(so.obstacle.id)
        obstacles.append(so)
    return obstacles


def _parse_obstacle(raw: Any, where: str, source: str, n: int) -> SceneObstacle:
    o = _object(where, raw, OBSTACLE_KEYS, {"id", "center", "semi_axes"})
    oid = o["id"]
    if not isinstance(oid, (str, int)) or isinstance(oid, bool) or str(oid) == "":
        fail(SceneError, f"{where}: id", f"expected a non-empty string or integer, got {oid!r}", "type")
    oid = str(oid)
    where = f"{source}: obstacle {oid!r}"
    center = vector(f"{where}: center", o["center"], SceneError, n)
    axes = vector(f"{where}: semi_axes", o["semi_axes"], SceneError, n, positive=True)
    rotation = o.get("rotation")
    if rotation is not None and n == 3:
        rotation = vector(f"{where}: rotation", rotation, SceneError, 4).tolist()
    try:
        shape = Superellipsoid.from_dict(
            {
                "center": center.tolist(),
                "semi_axes": axes.tolist(),
                "m": _number(f"{where}: m", o.get("m", 1.0), minimum=1.0),
                "rotation": rotation,
            }
        )
        obstacle = Obstacle(oid, shape, gain=o.get("gain", 0.02), eta=o.get("eta", 0.1))
    except (ShapeError, GeneratorError) as exc:  # the valid ranges (motion.validation)
        fail(SceneError, where, str(exc), getattr(exc, "reason", "value"))
    appear = _number(f"{where}: appear_at", o.get("appear_at", 0.0), minimum=0.0)
    vanish = o.get("vanish_at")
    if vanish is not None:
        vanish = _number(f"{where}: vanish_at", vanish, minimum=0.0)
        if vanish <= appear:
            fail(SceneError, f"{where}: vanish_at", f"({vanish}) must be after appear_at ({appear})")
    return SceneObstacle(obstacle, appear, vanish)


def _parse_target_changes(changes_raw: Any, source: str, n: int) -> list[tuple[float, NDArray[np.float64]]]:
    if not isinstance(changes_raw, list):
        fail(SceneError, f"{source}: target_changes", "expected a list", "type")
    changes: list[tuple[float, NDArray[np.float64]]] = []
    for k, raw in enumerate(changes_raw):
        where = f"{source}: target_changes[{k}]"
        c = _object(where, raw, TARGET_CHANGE_KEYS, TARGET_CHANGE_KEYS)
        changes.append(
            (
                _number(f"{where}: at", c["at"], minimum=0.0),
                point(f"{where}: target", c["target"], SceneError, n),
            )
        )
    if [t for t, _ in changes] != sorted(t for t, _ in changes):
        fail(SceneError, f"{source}: target_changes", "must be in time order")
    return changes


def _parse_robot(raw: Any, source: str) -> RobotSpec | None:
    if raw is None:
        return None
    r = _object(f"{source}: robot", raw, ROBOT_KEYS, {"model", "start_joints_deg"})
    model = string(f"{source}: robot.model", r["model"], SceneError)
    orientation = r.get("orientation", "hold")
    if orientation not in ("hold", "free"):
        fail(SceneError, f"{source}: robot.orientation", f"expected 'hold' or 'free', got {orientation!r}")
    joints = vector(f"{source}: robot.start_joints_deg", r["start_joints_deg"], SceneError).tolist()
    return RobotSpec(model, joints, orientation)


def check_scene(scene: Scene, source: str = "<scene>") -> None:
    """Refuse a scene whose start or any target is inside (or on) an obstacle present then."""
    targets = [(0.0, scene.target)] + scene.target_changes
    for so in scene.obstacles:
        shape, oid = so.obstacle.shape, so.obstacle.id
        if so.appear_at == 0.0 and shape.level(scene.start) <= 1.0:
            raise SceneError(f"{source}: start {scene.start.tolist()} is inside or on obstacle {oid!r}")
        for i, (t, target) in enumerate(targets):
            t_end = targets[i + 1][0] if i + 1 < len(targets) else math.inf
            overlaps = so.appear_at < t_end and (so.vanish_at is None or so.vanish_at > t)
            if overlaps and shape.level(target) <= 1.0:
                raise SceneError(f"{source}: target {target.tolist()} is inside or on obstacle {oid!r}")


def load_scene(path: str | Path) -> Scene:
    """Read and validate a scene file."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise SceneError(f"{path}: cannot read: {exc.strerror}") from exc
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise SceneError(
            f"{path}: not valid JSON: {exc.msg} at line {exc.lineno} column {exc.colno}"
        ) from exc
    scene = parse_scene(data, str(path))
    scene.path = path
    return scene


def scene_to_dict(scene: Scene) -> dict[str, Any]:
    """The scene as a JSON-ready dict in the file format (defaults written out)."""
    obstacles = []
    for so in scene.obstacles:
        o = {
            "id": so.obstacle.id,
            **so.obstacle.shape.to_dict(),
            "gain": so.obstacle.gain,
            "eta": so.obstacle.eta,
        }
        if so.appear_at:
            o["appear_at"] = so.appear_at
        if so.vanish_at is not None:
            o["vanish_at"] = so.vanish_at
        obstacles.append(o)
    out: dict[str, Any] = {
        "name": scene.name,
        "space": scene.space,
        "start": scene.start.tolist(),
        "target": scene.target.tolist(),
        "dt": scene.dt,
        "duration": scene.duration,
        "tolerance": scene.tolerance,
        "dynamics": {"alpha": scene.dynamics.alpha, "beta": scene.dynamics.beta},
        "obstacles": obstacles,
    }
    if scene.target_changes:
        out["target_changes"] = [{"at": t, "target": x.tolist()} for t, x in scene.target_changes]
    if scene.robot is not None:
        out["robot"] = {
            "model": scene.robot.model,
            "start_joints_deg": list(scene.robot.start_joints_deg),
            "orientation": scene.robot.orientation,
        }
    return out


def save_scene(scene: Scene, path: str | Path) -> None:
    Path(path).write_text(json.dumps(scene_to_dict(scene), indent=2) + "\n")
