"""Which of the up-facing planes is the support surface, and whether it can be trusted.

RANSAC finds several planes near the expected up direction: the table, the floor, the tops of
clutter, a box's top face in a bin, a wall seen from a rolled camera. Each candidate is judged on
the sparse sample of camera-frame points with two tests that need no pose:

* **opaque** (the camera geometry): a real support surface hides what is under it, so within the
  convex hull of its own inliers (projected on the plane) almost no point may lie 2-30 cm *below*
  it. The plane through the tops of clutter fails: the table is seen between the objects, below
  it, inside its hull; so does a box top coplanar with other objects' tops. (A point seen past a
  convex table's far edge projects outside its hull; points seen 40-75 cm below, a floor under a
  table seen from low, are outside the band.)
* **supports something**: points 2-40 cm above it inside its hull that are not on another
  candidate plane (objects stand on a table; on an empty table or a wall nothing does).

The support is then the *highest* opaque candidate (nearest the camera along its normal) among
those that support something, with a quarter of the inliers of the best of them (if none supports
anything: among all opaque ones, with a quarter of the best one's): the floor is larger but the
table stands on it; a chair seat is higher but small; a bin's floor holding the heap is the
support however much empty floor around the bin is in view. Without a camera
pose there is no gravity to tell a table seen from a rolled or top-down camera from a wall, so a
plane on which nothing stands is not trusted, and two non-parallel opaque candidates that both
support things (a table and a wall with as much against it) contradict each other: the caller gets
``trusted = False`` with the reason and falls back to the safe answer (every point an obstacle).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from perception.geometry import convex_hull, in_convex_hull


@dataclass(frozen=True)
class SupportConfig:
    """Thresholds of the support choice (metres, fractions of sample points)."""

    band: float = 0.01  # m, inlier band of a candidate plane
    below_min: float = 0.02  # m: "below" means this far under the plane ...
    below_max: float = 0.30  # ... and no further
    above_min: float = 0.02  # m: "standing on it" means this far above ...
    above_max: float = 0.40  # ... and no further
    max_see_through: float = 0.2  # opaque: below-in-hull / (inliers + below-in-hull) at most this
    min_standing: int = 5  # sample points standing on a plane for it to support something
    relative_support: float = 0.25  # inliers at least this fraction of the best opaque candidate's
    parallel_deg: float = 20.0  # candidates closer than this in normal are one hypothesis of "up"
    contradiction: float = 0.5  # a non-parallel rival scoring this fraction of the choice: doubtful


@dataclass(frozen=True)
class Candidate:
    """One up-facing plane (camera frame: ``normal . p + offset`` is the height above it) judged."""

    normal: NDArray[np.float64]
    offset: float
    inliers: int  # sample points within ``band``
    below: int  # sample points 2-30 cm under it inside its hull
    standing: int  # sample points 2-40 cm above it inside its hull, on no other candidate
    see_through: float

    @property
    def score(self) -> int:
        return self.inliers + self.standing


@dataclass(frozen=True)
class Choice:
    """The chosen candidate's index (None: no plane at all), whether it can be trusted and why not."""

    index: int | None
    trusted: bool
    reason: str = ""


def plane_basis(normal: NDArray[np.float64]) -> NDArray[np.float64]:
    """(3, 2) orthonormal in-plane axes of a plane with unit ``normal``."""
    a = np.array([1.0, 0.0, 0.0]) if abs(normal[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    u = a - (a @ normal) * normal
    u /= np.linalg.norm(u)
    return np.stack([u, np.cross(normal, u)], axis=1)


def judge(
    sample: NDArray[np.float32], planes: list[tuple[NDArray[np.float64], float]], config: SupportConfig
) -> list[Candidate]:
    """Opacity and standing counts of each plane (normal, offset) on the sample points (k, 3)."""
    pts = np.asarray(sample, dtype=np.float64)
    heights = [pts @ n + d for n, d in planes]
    on_some = np.zeros(len(pts), dtype=bool)
    for h in heights:
        on_some |= np.abs(h) < config.band
    out = []
    for (n, d), h in zip(planes, heights):
        inl = np.abs(h) < config.band
        xy = pts @ plane_basis(n)
        hull = convex_hull(xy[inl]) if inl.sum() >= 3 else np.zeros((0, 2))
        below = (h < -config.below_min) & (h > -config.below_max)
        above = (h > config.above_min) & (h < config.above_max) & ~on_some
        n_below = int(in_convex_hull(hull, xy[below]).sum()) if below.any() else 0
        n_above = int(in_convex_hull(hull, xy[above]).sum()) if above.any() else 0
        n_in = int(inl.sum())
        see = n_below / max(n_in + n_below, 1)
        out.append(Candidate(np.asarray(n, float), float(d), n_in, n_below, n_above, see))
    return out


def choose(candidates: list[Candidate], pose_given: bool, config: SupportConfig) -> Choice:
    """The support among judged candidates (see the module docstring)."""
    if not candidates:
        return Choice(None, False, "no up-facing plane in view")
    opaque = [k for k, c in enumerate(candidates) if c.see_through <= config.max_see_through]
    if not opaque:
        return Choice(
            int(np.argmax([c.inliers for c in candidates])),
            False,
            "every up-facing plane has points seen under it (tops of clutter, no table in view)",
        )
    # the quarter is of the best candidate that holds something, if any does: a bin's floor
    # holding the heap is the support however much of the empty floor around the bin is in view
    holding = [k for k in opaque if candidates[k].standing >= config.min_standing]
    best = max(candidates[k].inliers for k in (holding or opaque))
    pool = [k for k in (holding or opaque) if candidates[k].inliers >= config.relative_support * best]
    pick = min(pool, key=lambda k: candidates[k].offset)  # the highest: nearest the camera
    if not holding and not pose_given:
        return Choice(
            pick,
            False,
            "nothing stands on the only plane(s) in view and there is no camera pose: a wall or an "
            "empty table cannot be told apart",
        )
    chosen = candidates[pick]
    cos_par = math.cos(math.radians(config.parallel_deg))
    for k in holding:
        rival = candidates[k]
        if abs(rival.normal @ chosen.normal) < cos_par and rival.score >= config.contradiction * chosen.score:
            return Choice(
                pick,
                False,
                f"contradictory support candidates: two planes {math.degrees(math.acos(min(1.0, abs(float(rival.normal @ chosen.normal))))):.0f} deg "
                "apart both hold objects",
            )
    return Choice(pick, True)
