"""The robot's joint positions of a bag (``sensor_msgs/JointState``), at a frame's stamp.

Every JointState message adds one sample per named joint (messages may name a subset: grippers
and arms are often published apart). At a stamp t each joint is interpolated linearly between its
two samples around t, held up to :data:`HOLD` seconds beyond its first or last sample, and unknown
further away (the frame then has no joint positions and the self-filter says so).

Names are matched to the robot model's joints (its URDF, through ``motion.robot``): exactly, or
else a unique bag name that, without a ``_joint`` suffix, ends in ``_<name>``, ``/<name>`` or
``-<name>`` (``lwr/a1``, ``kuka_a1_joint`` for the LWR4+'s ``a1``). When not every model joint
matches, the bag's own names are handed on unchanged (a self-filter configured with another
model can still use them) and a warning names what is missing.
"""

from __future__ import annotations

import logging
from collections import defaultdict

import numpy as np
from numpy.typing import NDArray

from motion.robot import RobotError, load_robot
from perception.errors import DatasetError

log = logging.getLogger("perception")

HOLD = 0.1  # s a joint keeps its first/last sample beyond the data


def match_names(bag: list[str], model: tuple[str, ...]) -> dict[str, str] | None:
    """model joint name -> bag joint name for every model joint, or None if one has no match."""
    out: dict[str, str] = {}
    for name in model:
        if name in bag:
            out[name] = name
            continue
        hits = [
            b for b in bag if any(b.removesuffix("_joint").endswith(sep + name) for sep in ("_", "/", "-"))
        ]
        if len(hits) != 1:
            return None
        out[name] = hits[0]
    return out


class JointTrack:
    """Joint samples per topic; after :meth:`finish`, :meth:`at` gives ``{name: rad}`` at a stamp."""

    def __init__(self, robot: str) -> None:
        self.robot = robot
        self.raw: dict[str, dict[str, list[tuple[float, float]]]] = defaultdict(lambda: defaultdict(list))
        self.names: dict[str, str] = {}  # output name -> bag name
        self.matched = False
        self.stamps: dict[str, NDArray[np.float64]] = {}
        self.values: dict[str, NDArray[np.float64]] = {}

    def add(self, topic: str, stamp: float, names: list[str], positions: NDArray[np.float64]) -> None:
        for n, q in zip(names, positions, strict=False):
            if np.isfinite(q):
                self.raw[topic][n].append((stamp, float(q)))

    def finish(self, where: str) -> None:
        """Choose the topic and the names (module docstring)."""
        if not self.raw:
            return
        try:
            model = load_robot(self.robot).joint_names
        except RobotError as exc:
            raise DatasetError(f"{where}: joint_states: robot model {self.robot!r}: {exc}") from exc
        best = None
        for topic in sorted(self.raw, key=lambda t: (t.rstrip("/").split("/")[-1] != "joint_states", t)):
            m = match_names(list(self.raw[topic]), model)
            if m is not None:
                best = (topic, m)
                break
        if best is None:
            topic = next(iter(self.raw))
            self.names = {n: n for n in self.raw[topic]}
            log.warning(
                "%s: joint_states on %s name %s, not the joints %s of robot %s: handed on by their own names",
                where, topic, ", ".join(self.raw[topic]), ", ".join(model), self.robot,
            )  # fmt: skip
        else:
            topic, self.names = best
            self.matched = True
        for out, bag in self.names.items():
            samples = sorted(self.raw[topic][bag])
            self.stamps[out] = np.array([s for s, _ in samples])
            self.values[out] = np.array([q for _, q in samples])

    def at(self, stamp: float) -> dict[str, float] | None:
        """Joint positions (rad) at ``stamp``, or None when some joint has no sample near it."""
        if not self.names:
            return None
        out = {}
        for name in self.names:
            t, q = self.stamps[name], self.values[name]
            j = int(np.searchsorted(t, stamp, side="left"))
            if j == 0 or j == len(t):
                k = 0 if j == 0 else len(t) - 1
                if abs(t[k] - stamp) > HOLD:
                    return None
                out[name] = float(q[k])
            else:
                s = (stamp - t[j - 1]) / (t[j] - t[j - 1]) if t[j] > t[j - 1] else 1.0
                out[name] = float((1 - s) * q[j - 1] + s * q[j])
        return out
