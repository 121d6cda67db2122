"""The whole-arm scene suite: scenes where the tool's path is free and a link would collide.

Each scene is made from a tool-only reference run of the arm (no obstacle): a link capsule's
position at some moment of that run is where an obstacle goes, sized and placed so that

- the tool's straight path stays at least ``TOOL_CLEAR`` (0.10 m) from every obstacle;
- the arm at the start and at the end of the reference run is clear of every obstacle by
  ``END_CLEAR`` (the start and the goal configuration are free);
- the reference run's links collide (tool-only avoidance would put a link inside an obstacle).

Kinds: ``sphere`` (an ellipsoid on the elbow's way), ``box`` (a rotated box, m = 2), ``tall`` (a tall
box standing beside the reach), ``shelf`` (a thin slab above), ``table`` (a slab under the forearm,
when the reference dips a link below the tool's path), ``appear`` (an ellipsoid appearing next to a
link mid-run). ``python -m motion.scenes.arm_suite`` rewrites data/scenes/arm/.
"""

from __future__ import annotations

import json
import math
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from motion.generator import Dynamics, Generator
from motion.robot.clearance import capsule_clearance
from motion.robot.clik import Clik
from motion.robot.model import Robot, load_robot
from motion.superellipsoid import Superellipsoid, matrix_to_quaternion, quaternion_to_matrix

TOOL_CLEAR = 0.10
END_CLEAR = 0.03
MIN_REACH = 0.3  # targets at least this far from the base's vertical axis (m)
DYNAMICS = Dynamics(alpha=6.0, beta=9.0)  # critically damped, ~2 s to the target
KINDS = ("sphere", "box", "tall", "shelf", "table", "appear")
# arms of the suite: model, orientation, start joints (deg)
ARMS = {
    "lwr_hold": ("lwr4plus", "hold", [-30, 70, 0, -80, 0, 30, 0]),
    "lwr_free": ("lwr4plus", "free", [-30, 70, 0, -80, 0, 30, 0]),
    "panda": ("panda", "hold", [0, -30, 0, -130, 0, 100, 45]),
    "ur5": ("ur5", "hold", [0, -100, 100, -90, -90, 0]),
}


def reference_run(
    robot: Robot, q0: NDArray[np.float64], target: NDArray[np.float64], mode: str, seconds: float = 3.0
):
    """Tool-only run without obstacles: joints (S, nq) every 10 ms, tool positions, reached."""
    gen = Generator(robot.tool_position(q0), target, [], dynamics=DYNAMICS)
    clik = Clik(robot, orientation_mode=mode)
    q, qs, ps = q0.copy(), [], []
    for k in range(int(seconds * 1000)):
        p_des = gen.position
        gen.step()
        q, _ = clik.step(q, p_des, (gen.position - p_des) / 0.001)
        if k % 10 == 9:
            qs.append(q.copy())
            ps.append(robot.tool_position(q))
    ps_arr = np.array(ps)
    return np.array(qs), ps_arr, bool(np.linalg.norm(ps_arr[-1] - target) < 0.003)


def _shape(kind: str, x: NDArray[np.float64], rng: np.random.Generator, tool_path) -> Superellipsoid:
    """An obstacle of ``kind`` at link point x (m, base frame), rounded as the scene file stores it."""
    yaw = rng.uniform(-math.pi, math.pi)
    quat: list[float] = [math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)]
    m = 2
    centre: ArrayLike
    axes: ArrayLike
    if kind in ("sphere", "appear"):
        centre, axes, m, quat = x, rng.uniform(0.03, 0.07, 3), 1, [1.0, 0.0, 0.0, 0.0]
    elif kind == "box":
        centre, axes = x, rng.uniform(0.03, 0.06, 3)
    elif kind == "tall":
        centre, axes = x - [0, 0, 0.05], [*rng.uniform(0.03, 0.05, 2), 0.25]
    elif kind == "shelf":
        centre, axes = x + [0, 0, 0.02], [rng.uniform(0.05, 0.12), rng.uniform(0.05, 0.12), 0.015]
    else:  # table: a wide slab TOOL_CLEAR under the whole tool path (x is unused)
        top = float(tool_path[:, 2].min()) - TOOL_CLEAR - 0.005
        centre = np.array([tool_path[:, 0].mean(), tool_path[:, 1].mean(), top - 0.05])
        axes, quat = [1.0, 1.0, 0.05], [1.0, 0.0, 0.0, 0.0]
    q = np.round(quat, 6)
    return Superellipsoid(
        np.round(centre, 4), np.round(axes, 4), exponent=m, rotation=quaternion_to_matrix(q)
    )


def _clearances(robot: Robot, qs, shape: Superellipsoid) -> NDArray[np.float64]:
    return robot.link_clearance(qs, [shape]).min(axis=(1, 2))


def _far_point(robot: Robot, qs, rng: np.random.Generator) -> tuple[NDArray[np.float64], float]:
    """A point some middle link passes through during the run, as far as possible from the whole
    arm at the start and at the end; and that distance (m)."""
    cands = []
    for _ in range(80):
        i = int(rng.integers(len(qs) // 5, 4 * len(qs) // 5))
        seg = robot.link_segments(qs[i])
        c = int(rng.integers(1, max(2, len(seg) - 2)))  # not the base, not the wrist/tool
        cands.append(seg[c, 0] + rng.uniform(0, 1) * (seg[c, 1] - seg[c, 0]))
    dots = [Superellipsoid(x, np.full(3, 1e-3)) for x in cands]
    ends = robot.link_clearance(np.stack([qs[0], qs[-1]]), dots).min(axis=(0, 1))  # (candidates,)
    best = int(np.argmax(ends))
    return cands[best], float(ends[best])


def make_scene(arm: str, kind: str, seed: int) -> dict | None:
    """One scene dict of the suite (None if no valid placement was found in a few tries)."""
    model, mode, q_deg = ARMS[arm]
    robot = load_robot(model)
    rng = np.random.default_rng(seed)
    q0 = np.radians(q_deg)
    p0 = robot.tool_position(q0)
    for _ in range(12):
        direction = rng.normal(size=3) * [1.0, 1.0, 0.3]
        target = p0 + rng.uniform(0.3, 0.6) * direction / np.linalg.norm(direction)
        if np.linalg.norm(target[:2]) < MIN_REACH:
            continue  # in front of the arm, not against its base column
        qs, ps, reached = reference_run(robot, q0, target, mode)
        if not reached:
            continue
        x, room = _far_point(robot, np.vstack([q0, qs]), rng)
        if room < END_CLEAR + 0.03:
            continue
        for _ in range(10):
            shapes = [_shape("box" if kind == "table" else kind, x, rng, ps)]
            if kind == "table":  # the table is under everything; the box on the link's way collides
                shapes.append(_shape("table", x, rng, ps))
            tool = capsule_clearance(np.stack([ps, ps], axis=1), np.zeros(len(ps)), shapes).min()
            along = _clearances(robot, qs, shapes[0])
            clear_ends = robot.link_clearance(np.stack([q0, qs[-1]]), shapes).min()
            if kind == "table" and robot.link_clearance(qs, shapes[1:]).min() < END_CLEAR:
                continue  # the reference run's links stay off the table: the box is what collides
            if tool < TOOL_CLEAR or clear_ends < END_CLEAR or along.min() >= 0.0:
                continue
            appear = None
            if kind == "appear":
                first = int(np.argmax(along < END_CLEAR))
                j = max(0, first - 40)  # appears 0.4 s before the link would reach it
                if first < 10 or along[: j + 1].min() < END_CLEAR:
                    continue
                appear = round(0.01 * (j + 1), 3)
            return _scene_dict(arm, kind, seed, robot, q_deg, mode, p0, target, shapes, appear)
    return None


def _scene_dict(arm, kind, seed, robot, q_deg, mode, p0, target, shapes, appear) -> dict:
    obstacles = []
    for n, shape in enumerate(shapes):
        obstacle = {
            "id": "table" if n else ("box1" if kind == "table" else f"{kind}1"),
            "center": np.round(shape.center, 4).tolist(),
            "semi_axes": np.round(shape.semi_axes, 4).tolist(),
            "m": int(shape.exponent),
            "gain": 0.01 if n else 0.02,
            "eta": 0.1,
        }
        if not np.allclose(shape.rotation, np.eye(3)):
            obstacle["rotation"] = np.round(matrix_to_quaternion(shape.rotation), 6).tolist()
        if appear is not None:
            obstacle["appear_at"] = appear
        obstacles.append(obstacle)
    return {
        "name": f"arm_{arm}_{kind}_{seed}",
        "space": "task",
        "start": np.round(p0, 6).tolist(),
        "target": np.round(target, 4).tolist(),
        "dt": 0.001,
        "duration": 20.0,
        "tolerance": 0.005,
        "dynamics": {"alpha": DYNAMICS.alpha, "beta": DYNAMICS.beta},
        "obstacles": obstacles,
        "robot": {"model": robot.name, "start_joints_deg": list(q_deg), "orientation": mode},
    }


def write_suite(
    out: Path, arms: Sequence[str] = tuple(ARMS), per_kind: int = 2, seeds: int = 14
) -> list[Path]:
    """Write up to ``per_kind`` scenes per (arm, kind), trying seeds 1..``seeds``; returns the files."""
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for arm in arms:
        for kind in KINDS:
            found = 0
            for seed in range(1, seeds + 1):
                doc = make_scene(arm, kind, seed)
                if doc is None:
                    continue
                path = out / f"{doc['name']}.json"
                path.write_text(json.dumps(doc, indent=2) + "\n")
                written.append(path)
                found += 1
                if found == per_kind:
                    break
    return written


if __name__ == "__main__":
    from ppc_data import data_path

    files = write_suite(Path(str(data_path("scenes", "arm"))))
    print("\n".join(str(f) for f in files))
    sys.exit(0)
