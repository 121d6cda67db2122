"""Figure of a joint-space run of the planar arm, like the paper's Fig. 4: (a) the arm in task space
with its task-space obstacles, (b) the C-space path with the fitted ellipses (matplotlib, Agg)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from numpy.typing import NDArray

from motion.robot.model import Robot
from motion.superellipsoid import Superellipsoid
from pipeline.evaluation.plots import shape_outline


def plot_cspace_run(
    path: str | Path,
    robot: Robot,
    joints: NDArray[np.float64],
    cspace_obstacles: Sequence[Superellipsoid],
    task_obstacles: Sequence[Superellipsoid],
    target: NDArray[np.float64] | None = None,
    snapshots: int = 8,
    title: str = "",
) -> Path:
    """Write the two-panel figure to ``path`` (PNG); ``joints`` (k, 2) rad along the run."""
    path = Path(path)
    fig, (ax_t, ax_c) = plt.subplots(1, 2, figsize=(11, 5))
    for s in task_obstacles:
        ax_t.fill(*shape_outline(s, (0, 1)).T, color="0.3", alpha=0.8)
    idx = np.linspace(0, len(joints) - 1, snapshots).astype(int)
    for n, i in enumerate(idx):
        pts = robot.joint_origins(joints[i])[:, :2]
        ax_t.plot(pts[:, 0], pts[:, 1], "-o", color=plt.cm.viridis(n / max(1, snapshots - 1)), lw=3, ms=3)
    tool = np.array([robot.joint_origins(q)[-1, :2] for q in joints[:: max(1, len(joints) // 400)]])
    ax_t.plot(tool[:, 0], tool[:, 1], "r-", lw=1, label="tool path")
    ax_t.set_aspect("equal")
    ax_t.set_title("(a) task space")
    ax_t.set_xlabel("x [m]")
    ax_t.set_ylabel("y [m]")
    ax_t.legend(loc="lower left")
    for s in cspace_obstacles:
        ax_c.fill(*np.degrees(shape_outline(s, (0, 1))).T, color="0.6", alpha=0.6)
    deg = np.degrees(joints)
    ax_c.plot(deg[:, 0], deg[:, 1], "r-", lw=1.5, label="path")
    ax_c.plot(*deg[0], "ro", label="start")
    if target is not None:
        ax_c.plot(*np.degrees(target), "bo", label="target")
    ax_c.set_xlim(np.degrees(robot.lower[0]), np.degrees(robot.upper[0]))
    ax_c.set_ylim(np.degrees(robot.lower[1]), np.degrees(robot.upper[1]))
    ax_c.set_xlabel(f"{robot.joint_names[0]} [deg]")
    ax_c.set_ylabel(f"{robot.joint_names[1]} [deg]")
    ax_c.set_title("(b) C-space")
    ax_c.legend(loc="lower left")
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
