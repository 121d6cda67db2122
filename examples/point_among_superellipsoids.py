"""A point generator among superellipsoids: the paper's scene B (four touching spheres whose
concave middle lies on the straight line from start to target) plus a rotated m = 2 box.

Run from anywhere: ``python examples/point_among_superellipsoids.py``. Prints whether the
target was reached, when, and the lowest level h^(1/2m) of the path per obstacle (1 is the
surface; above 1 is outside), checked here against the shapes themselves, independently of
the generator's own bookkeeping.
"""

from __future__ import annotations

import numpy as np

from motion import Generator, Obstacle, Superellipsoid

START = [-0.494, 0.285, 0.021]  # metres, robot base frame (the paper's p0)
TARGET = [0.220, 0.132, 0.121]  # the paper's scene B target
DT = 0.001  # s, one control cycle
MAX_SECONDS = 120.0


def obstacles() -> list[Obstacle]:
    """Scene B's four spheres (radius 0.1 m, kh 0.02, eta 0.1) and a box tilted 30 deg about z."""
    centres = np.array(
        [[-0.137, 0.148, 0.011], [-0.137, 0.268, 0.011], [-0.137, 0.268, 0.131], [-0.137, 0.148, 0.131]]
    )
    radius = np.full(3, 0.1)
    spheres = [
        Obstacle(f"sphere{i + 1}", Superellipsoid(c, radius), gain=0.02, eta=0.1)
        for i, c in enumerate(centres)
    ]
    half = np.radians(30.0) / 2
    box = Superellipsoid.from_quaternion(
        [-0.1, -0.07, 0.14], [0.05, 0.04, 0.06], 2.0, [np.cos(half), 0.0, 0.0, np.sin(half)]
    )
    return [*spheres, Obstacle("box", box, gain=0.02, eta=0.1)]


def main() -> None:
    obs = obstacles()
    gen = Generator(START, TARGET, obs, dt=DT)
    paths = [gen.position[None, :]]
    while gen.status != "reached" and gen.time < MAX_SECONDS:
        p, _ = gen.run(1000)  # one compiled call per simulated second
        paths.append(p)
    path = np.vstack(paths)
    print(f"reached: {gen.status == 'reached'}")
    print(f"time: {gen.time:.2f} s")
    print(f"final distance: {gen.distance_to_target() * 1e3:.3f} mm")
    print(f"escapes: {gen.escapes}")
    for o in obs:
        print(f"min level {o.id}: {float(o.shape.level(path).min()):.4f}")
    print(f"min level: {min(float(o.shape.level(path).min()) for o in obs):.4f}")


if __name__ == "__main__":
    main()
