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
from motion.errors import SceneError
from motion.generator import Dynamics
from motion.superellipsoid import ShapeError, Superellipsoid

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


def _number(where: str, value: Any, *, positive: bool = False, minimum: float | None = None) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise SceneError(f"{where}: expected a number, got {value!r}")
    x = float(value)
    if not math.isfinite(x):
        raise SceneError(f"{where}: must be finite, got {value!r}")
    if positive and x <= 0:
        raise SceneError(f"{where}: must be > 0, got {value!r}")
    if minimum is not None and x < minimum:
        raise SceneError(f"{where}: must be >= {minimum}, got {value!r}")
    return x


def _vector(where: str, value: Any, n: int | None) -> NDArray[np.float64]:
    if not isinstance(value, list) or not all(
        isinstance(x, (int, float)) and not isinstance(x, bool) for x in value
    ):
        raise SceneError(f"{where}: expected a list of numbers, got {value!r}")
    arr = np.asarray(value, dtype=float)
    if arr.size == 0:
        raise SceneError(f"{where}: is empty")
    if n is not None and arr.size != n:
        raise SceneError(f"{where}: expected {n} values (the space's dimension), got {arr.size}")
    if not np.all(np.isfinite(arr)):
        raise SceneError(f"{where}: contains NaN or infinity")
    return arr


def _object(where: str, value: Any, allowed: set[str], required: set[str] = frozenset()) -> dict[str, Any]:
    if not isinstance(value, dict):
        raise SceneError(f"{where}: expected an object, got {type(value).__name__}")
    unknown = sorted(set(value) - allowed)
    if unknown:
        raise SceneError(f"{where}: unknown key(s) {unknown}; allowed: {sorted(allowed)}")
    missing = sorted(required - set(value))
    if missing:
        raise SceneError(f"{where}: missing key(s) {missing}")
    return value


def parse_scene(data: Any, source: str = "<scene>") -> Scene:
    """Validate a scene dict; every error names ``source`` and the field at fault."""
    d = _object(source, data, SCENE_KEYS, {"name", "space", "start", "target"})
    if not isinstance(d["name"], str) or not d["name"]:
        raise SceneError(f"{source}: name: expected a non-empty string")
    if d["space"] not in ("task", "joint"):
        raise SceneError(f"{source}: space: expected 'task' or 'joint', got {d['space']!r}")
    start = _vector(f"{source}: start", d["start"], 3 if d["space"] == "task" else None)
    n = start.size
    target = _vector(f"{source}: target", d["target"], n)
    dt = _number(f"{source}: dt", d.get("dt", 0.001), positive=True)
    duration = _number(f"{source}: duration", d.get("duration", 120.0), positive=True)
    tolerance = _number(f"{source}: tolerance", d.get("tolerance", 0.005), positive=True)
    if dt > 0.1:
        raise SceneError(f"{source}: dt: {dt} s is too coarse for the dynamics (at most 0.1 s)")
    dyn = _object(f"{source}: dynamics", d.get("dynamics", {}), DYNAMICS_KEYS)
    dynamics = Dynamics(
        alpha=_number(f"{source}: dynamics.alpha", dyn.get("alpha", 8.5), positive=True),
        beta=_number(f"{source}: dynamics.beta", dyn.get("beta", 1.0), positive=True),
    )
    raw_obstacles = d.get("obstacles", [])
    if not isinstance(raw_obstacles, list):
        raise SceneError(f"{source}: obstacles: expected a list")
    obstacles: list[SceneObstacle] = []
    seen: set[str] = set()
    for k, raw in enumerate(raw_obstacles):
        where = f"{source}: obstacles[{k}]"
        o = _object(where, raw, OBSTACLE_KEYS, {"id", "center", "semi_axes"})
        oid = o["id"]
        if not isinstance(oid, (str, int)) or isinstance(oid, bool) or str(oid) == "":
            raise SceneError(f"{where}: id: expected a non-empty string or integer, got {oid!r}")
        oid = str(oid)
        where = f"{source}: obstacle {oid!r}"
        if oid in seen:
            raise SceneError(f"{where}: id is not unique")
        seen.add(oid)
        center = _vector(f"{where}: center", o["center"], n)
        axes = _vector(f"{where}: semi_axes", o["semi_axes"], n)
        m = _number(f"{where}: m", o.get("m", 1.0), minimum=1.0)
        rotation = o.get("rotation")
        if rotation is not None and n == 3:
            rotation = _vector(f"{where}: rotation", rotation, 4).tolist()
        try:
            shape = Superellipsoid.from_dict(
                {"center": center.tolist(), "semi_axes": axes.tolist(), "m": m, "rotation": rotation}
            )
        except ShapeError as exc:
            raise SceneError(f"{where}: {exc}") from exc
        appear = _number(f"{where}: appear_at", o.get("appear_at", 0.0), minimum=0.0)
        vanish = o.get("vanish_at")
        if vanish is not None:
            vanish = _number(f"{where}: vanish_at", vanish, minimum=0.0)
            if vanish <= appear:
                raise SceneError(f"{where}: vanish_at ({vanish}) must be after appear_at ({appear})")
        obstacle = Obstacle(
            oid,
            shape,
            gain=_number(f"{where}: gain", o.get("gain", 0.02), positive=True),
            eta=_number(f"{where}: eta", o.get("eta", 0.1), positive=True),
        )
        obstacles.append(SceneObstacle(obstacle, appear, vanish))
    changes_raw = d.get("target_changes", [])
    if not isinstance(changes_raw, list):
        raise SceneError(f"{source}: target_changes: expected a list")
    changes: list[tuple[float, NDArray[np.float64]]] = []
    for k, raw in enumerate(changes_raw):
        where = f"{source}: target_changes[{k}]"
        c = _object(where, raw, TARGET_CHANGE_KEYS, TARGET_CHANGE_KEYS)
        changes.append(
            (_number(f"{where}: at", c["at"], minimum=0.0), _vector(f"{where}: target", c["target"], n))
        )
    if [t for t, _ in changes] != sorted(t for t, _ in changes):
        raise SceneError(f"{source}: target_changes: must be in time order")
    robot = None
    if d.get("robot") is not None:
        r = _object(f"{source}: robot", d["robot"], ROBOT_KEYS, {"model", "start_joints_deg"})
        if not isinstance(r["model"], str):
            raise SceneError(f"{source}: robot.model: expected a string")
        if r.get("orientation", "hold") not in ("hold", "free"):
            raise SceneError(
                f"{source}: robot.orientation: expected 'hold' or 'free', got {r['orientation']!r}"
            )
        robot = RobotSpec(
            r["model"],
            _vector(f"{source}: robot.start_joints_deg", r["start_joints_deg"], None).tolist(),
            r.get("orientation", "hold"),
        )
    scene = Scene(
        d["name"], d["space"], start, target, dt, duration, tolerance, dynamics, obstacles, changes, robot
    )
    check_scene(scene, source)
    return scene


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
