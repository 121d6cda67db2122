"""Random scenes for property tests: obstacles of mixed size, exponent and rotation, with start
and target outside all of them."""

from __future__ import annotations

import numpy as np

from motion.avoidance import Obstacle
from motion.superellipsoid import Superellipsoid


def random_obstacles(rng: np.random.Generator, k: int, dim: int = 3) -> list[Obstacle]:
    out = []
    for i in range(k):
        axes = rng.uniform(0.03, 0.25, dim)
        m = float(rng.choice([1.0, 2.0, 3.0]))
        if dim == 3:
            shape = Superellipsoid.from_quaternion(rng.uniform(-0.4, 0.4, 3), axes, m, rng.normal(size=4))
        else:
            q, _ = np.linalg.qr(rng.normal(size=(dim, dim)))
            shape = Superellipsoid(rng.uniform(-0.4, 0.4, dim), axes, m, q)
        out.append(
            Obstacle(f"o{i}", shape, gain=float(rng.uniform(0.005, 0.05)), eta=float(rng.uniform(0.05, 0.2)))
        )
    return out


def free_point(
    rng: np.random.Generator, obstacles: list[Obstacle], dim: int = 3, clearance: float = 1.05
) -> np.ndarray:
    for _ in range(10_000):
        p = rng.uniform(-0.7, 0.7, dim)
        if all(o.shape.level(p) > clearance for o in obstacles):
            return p
    raise RuntimeError("no free point found")
