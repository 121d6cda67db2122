"""Seeded random scenes for the method comparison, written as ordinary scene files.

Every scene runs from a start to a target 0.5-0.9 m apart in a random direction (task space,
metres, robot base frame), with the paper's experiment dynamics (alpha 10.5, beta 4) and
obstacle parameters (kh 0.1, eta 0.1). Kinds, taken in turn so a suite of any size mixes them:

- ``clutter``: 1-12 superellipsoids of mixed exponent m (1-4), size and rotation around the
  straight line from start to target;
- ``cup``: a box-walled cup whose opening faces the start, the target behind its bottom (the
  straight line runs into the concave inside: a trap for methods that only ever advance);
- ``wall``: a wall across the line with a gap away from it, made of overlapping spheres or boxes;
- ``corridor``: a four-walled tube along the line with a block inside and the start off its axis;
- ``appear``: clutter plus 1-3 obstacles appearing mid-run ahead of the motion;
- ``retarget``: clutter and a target change mid-run.

Each scene is checked before it is kept: the start and every target are outside every obstacle
by a margin (level >= ``CLEARANCE``, beyond MDS's safety factor 1.1, so every method can reach
them) and a free path exists (a flood fill over a voxel grid, cells of ``VOXEL`` m, free where
every obstacle's level exceeds ``FREE_LEVEL``). Traps are thus escapable, never closed.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from motion.avoidance import Obstacle
from motion.generator import Dynamics
from motion.scenes.scene import Scene, SceneObstacle, save_scene
from motion.superellipsoid import Superellipsoid
from pipeline.errors import EvaluationError

KINDS = ("clutter", "cup", "wall", "corridor", "appear", "retarget")
CLEARANCE = 1.25
FREE_LEVEL = 1.15
VOXEL = 0.02
GAIN, ETA = 0.1, 0.1
DYNAMICS = Dynamics(alpha=10.5, beta=4.0)
DT, DURATION, TOLERANCE = 0.001, 40.0, 0.005
BOX_M = 4.0  # exponent used for walls: close to a box with slightly rounded edges


def frame(direction: NDArray[np.float64]) -> NDArray[np.float64]:
    """Rotation (3, 3) whose first column is ``direction`` (unit) and the others complete it."""
    u = direction / np.linalg.norm(direction)
    helper = np.eye(3)[int(np.argmin(np.abs(u)))]
    e1 = np.cross(u, helper)
    e1 /= np.linalg.norm(e1)
    return np.column_stack([u, e1, np.cross(u, e1)])


def _random_rotation(rng: np.random.Generator) -> NDArray[np.float64]:
    q = rng.normal(size=4)
    return Superellipsoid.from_quaternion(np.zeros(3), np.ones(3), 1.0, q).rotation


class _Draw:
    """One scene being drawn: the start-target frame and the obstacles placed so far."""

    def __init__(self, rng: np.random.Generator) -> None:
        self.rng = rng
        self.length = float(rng.uniform(0.5, 0.9))
        d = rng.normal(size=3)
        d[2] *= 0.5  # mostly horizontal motions, as on a table
        self.R = frame(d)
        self.mid = rng.uniform([-0.1, -0.1, 0.2], [0.1, 0.1, 0.4])
        self.start = self.at(-0.5)
        self.target = self.at(0.5)
        self.obstacles: list[SceneObstacle] = []
        self.target_changes: list[tuple[float, NDArray[np.float64]]] = []

    def at(self, s: float, lateral: tuple[float, float] = (0.0, 0.0)) -> NDArray[np.float64]:
        """Point at fraction s (-0.5 start .. 0.5 target) along the line plus a lateral offset (m)."""
        return self.mid + self.R @ np.array([s * self.length, lateral[0], lateral[1]])

    def add(self, center, semi_axes, m: float = 1.0, rotation=None, appear_at: float = 0.0) -> None:
        shape = Superellipsoid(np.asarray(center, float), np.asarray(semi_axes, float), float(m), rotation)
        oid = f"o{len(self.obstacles) + 1}"
        self.obstacles.append(SceneObstacle(Obstacle(oid, shape, gain=GAIN, eta=ETA), appear_at=appear_at))

    def clutter(self, k: int, span: tuple[float, float] = (-0.3, 0.3), appear_at: float = 0.0) -> None:
        rng = self.rng
        for _ in range(k):
            s = rng.uniform(*span)
            lateral = rng.normal(0.0, 0.06, 2)
            axes = rng.uniform(0.03, 0.12, 3)
            m = float(rng.choice([1.0, 1.5, 2.0, 3.0, 4.0]))
            self.add(self.at(s, tuple(lateral)), axes, m, _random_rotation(rng), appear_at)

    def box(self, center_local, half_local) -> None:
        """A wall piece given in the start-target frame (along, lateral 1, lateral 2)."""
        self.add(self.mid + self.R @ np.asarray(center_local, float), half_local, BOX_M, self.R)


def _clutter(d: _Draw) -> None:
    d.clutter(int(d.rng.integers(1, 13)))


def _cup(d: _Draw) -> None:
    rng = d.rng
    w = rng.uniform(0.09, 0.14)  # inner half-width
    depth = rng.uniform(0.08, 0.16)
    t = 0.015  # wall half-thickness
    s0 = rng.uniform(0.05, 0.15) * d.length  # bottom position along the line (metres from mid)
    off = rng.normal(0.0, 0.015, 2)
    d.box([s0, off[0], off[1]], [t, w + t, w + t])  # bottom, across the line
    centre = s0 - depth / 2
    for sign in (-1.0, 1.0):
        d.box([centre, off[0] + sign * (w + t), off[1]], [depth / 2 + t, t, w + t])
        d.box([centre, off[0], off[1] + sign * (w + t)], [depth / 2 + t, w + t, t])


def _wall(d: _Draw) -> None:
    rng = d.rng
    s0 = rng.uniform(-0.1, 0.1) * d.length
    if rng.random() < 0.5:
        # overlapping spheres on a 5 x 5 grid (spacing 1.4 r leaves no hole between four of them)
        r = rng.uniform(0.035, 0.05)
        gap = [int(rng.integers(0, 4)), int(rng.choice([0, 3]))]
        if rng.random() < 0.5:
            gap.reverse()
        for i in range(5):
            for j in range(5):
                if i in (gap[0], gap[0] + 1) and j in (gap[1], gap[1] + 1):
                    continue
                d.add(d.mid + d.R @ np.array([s0, (i - 2) * 1.4 * r, (j - 2) * 1.4 * r]), [r, r, r])
    else:
        # boxes: a wall of half-size h with a square hole of half-size g off the line
        h = rng.uniform(0.15, 0.22)
        g = rng.uniform(0.04, 0.06)
        t = 0.015
        c = rng.uniform(0.5, 0.7) * h * rng.choice([-1.0, 1.0])  # hole centre along lateral 1
        # keep the hole inside the wall (a narrow wall with a wide hole would leave no side piece)
        c = float(np.sign(c)) * min(abs(c), h - g - 0.004)
        lo, hi = c - g, c + g
        d.box([s0, (-h + lo) / 2, 0.0], [t, (lo + h) / 2, h])
        d.box([s0, (hi + h) / 2, 0.0], [t, (h - hi) / 2, h])
        d.box([s0, c, (h + g) / 2], [t, g, (h - g) / 2])
        d.box([s0, c, -(h + g) / 2], [t, g, (h - g) / 2])


def _corridor(d: _Draw) -> None:
    rng = d.rng
    w = rng.uniform(0.07, 0.1)  # inner half-width
    half_len = rng.uniform(0.15, 0.25) * d.length
    t = 0.015
    for sign in (-1.0, 1.0):
        d.box([0.0, sign * (w + t), 0.0], [half_len, t, w + 2 * t])
        d.box([0.0, 0.0, sign * (w + t)], [half_len, w + 2 * t, t])
    d.add(
        d.at(rng.uniform(-0.1, 0.1), tuple(rng.normal(0.0, 0.02, 2))),
        [0.04, 0.04, 0.04],
        float(rng.choice([1.0, 2.0])),
    )
    # start off the corridor's axis: enter it or go around
    d.start = d.start + d.R @ np.array([0.0, rng.choice([-1.0, 1.0]) * rng.uniform(0.05, 0.15), 0.0])


def _appear(d: _Draw) -> None:
    rng = d.rng
    d.clutter(int(rng.integers(1, 7)))
    # ahead of the motion, appearing while the point is still near the start (the nominal motion
    # has covered under a fifth of the way after 1 s with these gains)
    d.clutter(int(rng.integers(1, 4)), span=(0.05, 0.35), appear_at=round(float(rng.uniform(0.2, 1.0)), 3))


def _retarget(d: _Draw) -> None:
    rng = d.rng
    d.clutter(int(rng.integers(1, 9)))
    new = d.at(rng.uniform(0.2, 0.6), tuple(rng.uniform(-0.25, 0.25, 2)))
    d.target_changes.append((round(float(rng.uniform(1.0, 4.0)), 3), new))


_BUILDERS = {
    "clutter": _clutter,
    "cup": _cup,
    "wall": _wall,
    "corridor": _corridor,
    "appear": _appear,
    "retarget": _retarget,
}


def _nominal_position(d: _Draw, t: float) -> NDArray[np.float64]:
    """Obstacle-free second-order motion from rest at time t (closed form, distinct real roots)."""
    a, b = DYNAMICS.alpha, DYNAMICS.beta
    disc = np.sqrt(a * a - 4 * b)
    s1, s2 = (-a + disc) / 2, (-a - disc) / 2
    frac = 1.0 - (s2 * np.exp(s1 * t) - s1 * np.exp(s2 * t)) / (s2 - s1)
    return d.start + frac * (d.target - d.start)


def _valid(d: _Draw) -> bool:
    shapes = [so.obstacle.shape for so in d.obstacles]
    points = [d.start, d.target] + [t for _, t in d.target_changes]
    if any(s.level(p) < CLEARANCE for s in shapes for p in points):
        return False
    for so in d.obstacles:
        if so.appear_at > 0 and so.obstacle.shape.level(_nominal_position(d, so.appear_at)) < 1.5:
            return False
    return all(free_path_exists(shapes, d.start, goal) for goal in points[1:])


def free_path_exists(
    shapes: list[Superellipsoid], start: NDArray[np.float64], goal: NDArray[np.float64], voxel: float = VOXEL
) -> bool:
    """Whether start and goal are connected through voxels (edge ``voxel`` m) where every shape's
    level exceeds FREE_LEVEL, within the box around them and the nearby obstacles plus 0.15 m."""
    pts = [start, goal] + [s.center for s in shapes]
    lo = np.min(pts, axis=0) - 0.15 - max((float(np.max(s.semi_axes)) for s in shapes), default=0.0)
    hi = np.max(pts, axis=0) + 0.15 + max((float(np.max(s.semi_axes)) for s in shapes), default=0.0)
    axes = [np.arange(lo[i], hi[i] + voxel, voxel) for i in range(3)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1)
    free = np.ones(grid.shape[:3], dtype=bool)
    for s in shapes:
        free &= s.level(grid) > FREE_LEVEL
    index = lambda p: tuple(np.clip(np.round((p - lo) / voxel).astype(int), 0, np.array(free.shape) - 1))
    a, b = index(start), index(goal)
    free[a] = free[b] = True  # the end points are outside by CLEARANCE; their cells may clip an obstacle
    reached = np.zeros_like(free)
    reached[a] = True
    while True:
        grown = reached.copy()
        grown[1:] |= reached[:-1]
        grown[:-1] |= reached[1:]
        grown[:, 1:] |= reached[:, :-1]
        grown[:, :-1] |= reached[:, 1:]
        grown[:, :, 1:] |= reached[:, :, :-1]
        grown[:, :, :-1] |= reached[:, :, 1:]
        grown &= free
        if grown[b]:
            return True
        if np.array_equal(grown, reached):
            return False
        reached = grown


def random_scene(seed: int, index: int, kind: str | None = None, attempts: int = 200) -> Scene:
    """Scene ``index`` of the suite drawn with ``seed`` (kind: ``KINDS[index % 6]`` unless given)."""
    kind = kind or KINDS[index % len(KINDS)]
    if kind not in _BUILDERS:
        raise ValueError(f"kind: expected one of {KINDS}, got {kind!r}")
    rng = np.random.default_rng([seed, index])
    for _ in range(attempts):
        d = _Draw(rng)
        _BUILDERS[kind](d)
        if _valid(d):
            return Scene(
                name=f"random_{seed}_{index:03d}_{kind}",
                space="task",
                start=np.round(d.start, 6),
                target=np.round(d.target, 6),
                dt=DT,
                duration=DURATION,
                tolerance=TOLERANCE,
                dynamics=DYNAMICS,
                obstacles=d.obstacles,
                target_changes=[(t, np.round(x, 6)) for t, x in d.target_changes],
            )
    raise EvaluationError(f"no valid {kind!r} scene for seed {seed} index {index} in {attempts} attempts")


def write_suite(out_dir: str | Path, n: int, seed: int = 0) -> list[Path]:
    """Write ``n`` random scenes as ``<out_dir>/random_<seed>_<index>_<kind>.json``; returns the paths."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for i in range(n):
        scene = random_scene(seed, i)
        path = out / f"{scene.name}.json"
        save_scene(scene, path)
        paths.append(path)
    return paths


__all__ = ["KINDS", "EvaluationError", "frame", "free_path_exists", "random_scene", "write_suite"]
