"""The tf tree of a bag (``tf`` and ``tf_static``), looked up at a stamp.

Each edge parent -> child holds its transforms ``T_parent_child`` in time order (translation in
metres, unit quaternion). A lookup at stamp t interpolates each dynamic edge between the two
messages around t (translation linearly, rotation by slerp, as tf2 does) and holds it constant up
to :data:`EXTRAPOLATION` seconds beyond its first or last message; a static edge holds for all
time. ``T_base_camera`` is the product along the tree's path: up from the camera to the common
ancestor, then down to the base (inverted). tf is a tree (every child has one parent), so that
path is unique when it exists.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from perception.errors import DatasetError

EXTRAPOLATION = 0.1  # s a dynamic edge is held beyond its first/last message


@dataclass
class Edge:
    """One parent -> child link: stamps (s) with translations (n, 3) and quaternions (n, 4) xyzw."""

    parent: str
    static: bool = False
    stamps: list[float] = field(default_factory=list)
    translations: list[tuple[float, float, float]] = field(default_factory=list)
    rotations: list[tuple[float, float, float, float]] = field(default_factory=list)

    def at(self, t: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """(translation, quaternion xyzw) at stamp ``t``; raises DatasetError outside the data."""
        if self.static or len(self.stamps) == 1:
            k = len(self.stamps) - 1
            if not self.static and abs(t - self.stamps[k]) > EXTRAPOLATION:
                raise DatasetError(f"only one tf message at stamp {self.stamps[k]:.3f}")
            return np.array(self.translations[k]), np.array(self.rotations[k])
        j = bisect.bisect_left(self.stamps, t)
        if j == 0 or j == len(self.stamps):
            k = 0 if j == 0 else len(self.stamps) - 1
            if abs(t - self.stamps[k]) > EXTRAPOLATION:
                raise DatasetError(f"tf data spans {self.stamps[0]:.3f}..{self.stamps[-1]:.3f} s")
            return np.array(self.translations[k]), np.array(self.rotations[k])
        t0, t1 = self.stamps[j - 1], self.stamps[j]
        s = 0.0 if t1 <= t0 else (t - t0) / (t1 - t0)
        p = (1 - s) * np.array(self.translations[j - 1]) + s * np.array(self.translations[j])
        return p, slerp(np.array(self.rotations[j - 1]), np.array(self.rotations[j]), s)


def slerp(q0: NDArray[np.float64], q1: NDArray[np.float64], s: float) -> NDArray[np.float64]:
    """Spherical interpolation of unit quaternions (shortest arc), ``s`` in [0, 1]."""
    d = float(np.dot(q0, q1))
    if d < 0:
        q1, d = -q1, -d
    if d > 0.9995:
        q = q0 + s * (q1 - q0)
        return q / np.linalg.norm(q)
    theta = math.acos(min(1.0, d))
    return (math.sin((1 - s) * theta) * q0 + math.sin(s * theta) * q1) / math.sin(theta)


def transform(p: NDArray[np.float64], q_xyzw: NDArray[np.float64]) -> NDArray[np.float64]:
    """4x4 homogeneous transform from a translation and a quaternion (x, y, z, w)."""
    x, y, z, w = q_xyzw / np.linalg.norm(q_xyzw)
    T = np.eye(4)
    T[:3, :3] = [
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ]
    T[:3, 3] = p
    return T


def invert(T: NDArray[np.float64]) -> NDArray[np.float64]:
    out = np.eye(4)
    out[:3, :3] = T[:3, :3].T
    out[:3, 3] = -T[:3, :3].T @ T[:3, 3]
    return out


class TfTree:
    """Every tf edge of a bag; :meth:`lookup` gives ``T_base_camera`` at a stamp."""

    def __init__(self) -> None:
        self.edges: dict[str, Edge] = {}  # child frame -> its edge
        self.order: list[str] = []  # frames in the order first seen (parents before children)
        self._static: dict[tuple[str, str], NDArray[np.float64]] = {}  # lookups along static edges only

    def add(self, parent: str, child: str, stamp: float, p: tuple[float, float, float],
            q: tuple[float, float, float, float], static: bool) -> None:  # fmt: skip
        """Record one transform ``T_parent_child`` (frame names without a leading '/')."""
        parent, child = parent.lstrip("/"), child.lstrip("/")
        self._static.clear()
        for name in (parent, child):
            if name not in self.order:
                self.order.append(name)
        edge = self.edges.get(child)
        if edge is None or edge.parent != parent:  # a re-parented frame: tf keeps the latest
            edge = self.edges[child] = Edge(parent, static)
        edge.static = edge.static or static
        if static:
            edge.stamps, edge.translations, edge.rotations = [stamp], [p], [q]
            return
        k = bisect.bisect_right(edge.stamps, stamp)
        edge.stamps.insert(k, stamp)
        edge.translations.insert(k, p)
        edge.rotations.insert(k, q)

    def __bool__(self) -> bool:
        return bool(self.edges)

    def roots(self) -> list[str]:
        """Frames that are nobody's child, in the order first seen."""
        return [f for f in self.order if f not in self.edges]

    def chain(self, frame: str) -> list[str]:
        """``frame`` and its ancestors up to its root."""
        out = [frame]
        while out[-1] in self.edges and len(out) <= len(self.order):
            out.append(self.edges[out[-1]].parent)
        return out

    def root_of(self, frame: str) -> str | None:
        frame = frame.lstrip("/")
        return self.chain(frame)[-1] if frame in self.order else None

    def lookup(self, base: str, camera: str, stamp: float) -> NDArray[np.float64]:
        """T_base_camera (4x4) at ``stamp``; DatasetError naming both frames when there is no path
        or an edge on it has no data near the stamp."""
        base, camera = base.lstrip("/"), camera.lstrip("/")
        up, down = self.chain(camera), self.chain(base)
        common = next((f for f in up if f in down), None)
        if common is None:
            raise DatasetError(
                f"tf: no path from camera frame '{camera}' to base frame '{base}' "
                f"(roots: {', '.join(self.roots()) or 'none'})"
            )
        path = up[: up.index(common)] + down[: down.index(common)]
        static = all(self.edges[f].static for f in path)
        if static and (base, camera) in self._static:  # a fixed camera: the same pose every frame
            return self._static[(base, camera)].copy()
        T_common_camera = self._along(up[: up.index(common)], stamp)
        T_common_base = self._along(down[: down.index(common)], stamp)
        T = invert(T_common_base) @ T_common_camera
        if static:
            self._static[(base, camera)] = T.copy()
        return T

    def _along(self, frames: list[str], stamp: float) -> NDArray[np.float64]:
        """T_ancestor_frames[0] through the listed frames (child first)."""
        T = np.eye(4)
        for child in frames:
            edge = self.edges[child]
            try:
                p, q = edge.at(stamp)
            except DatasetError as exc:
                raise DatasetError(
                    f"tf: no transform '{edge.parent}' -> '{child}' at stamp {stamp:.3f} ({exc})"
                ) from exc
            T = transform(p, q) @ T
        return T
