"""Figure of a whole-arm scene: the arm's path among the obstacles with the links drawn, tool-only
(the paper's method) beside whole-arm avoidance, in a side (x-z) and a top (x-y) view, and the
least link clearance over time of both.

Run: ``python -m pipeline.evaluation.arm_figure SCENE.json OUT.png`` (several scenes: repeat the
pairs). The links are the capsules' axes drawn with a width growing with their radius, at evenly spaced
moments of the run (faint early, solid late); obstacles are their projected outlines.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from motion.robot.model import Robot, load_robot
from motion.scenes.scene import Scene, load_scene
from motion.scenes.simulate import simulate
from pipeline.evaluation.plots import shape_outline

VIEWS = (("side (x-z)", (0, 2)), ("top (x-y)", (0, 1)))
SNAPSHOTS = 7


def _draw_arm(ax, robot: Robot, joints: np.ndarray, axes: tuple[int, int], color: str) -> None:
    idx = np.linspace(0, len(joints) - 1, SNAPSHOTS).astype(int)
    for n, i in enumerate(idx):
        seg = robot.link_segments(joints[i])
        alpha = 0.15 + 0.85 * n / (len(idx) - 1)
        for c, s in enumerate(seg):
            width = max(1.0, 80.0 * robot.capsules.radii[c])  # thinner than the capsule: see through it
            ax.plot(s[:, axes[0]], s[:, axes[1]], color=color, alpha=alpha, lw=width, solid_capstyle="round")


def arm_figure(scene: Scene, out: str | Path, methods: Sequence[str] = ("ppc", "ppc-arm")) -> Path:
    """Run ``methods`` on ``scene`` and save the figure (PNG) to ``out``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if scene.robot is None:
        raise ValueError(f"{scene.name}: not a robot scene")
    robot = load_robot(scene.robot.model)
    runs = {m: simulate(scene, m) for m in methods}
    joints = {m: np.asarray(r.joints) for m, r in runs.items()}  # robot runs always record joints
    colors = {"ppc": "tab:red", "ppc-arm": "tab:blue", "ppc-arm-null": "tab:green"}
    fig, axs = plt.subplots(1, 3, figsize=(15, 4.8), constrained_layout=True)
    for ax, (title, axes) in zip(axs[:2], VIEWS):
        for so in scene.obstacles:
            o = shape_outline(so.obstacle.shape, axes)
            ax.fill(o[:, 0], o[:, 1], color="0.6", alpha=0.5, zorder=0)
            ax.annotate(so.obstacle.id, so.obstacle.shape.center[list(axes)], fontsize=7, ha="center")
        for m, r in runs.items():
            _draw_arm(ax, robot, joints[m], axes, colors.get(m, "tab:gray"))
            ax.plot(r.positions[:, axes[0]], r.positions[:, axes[1]], color="k", lw=0.8)
        ax.plot(*scene.target[list(axes)], "k*", ms=10)
        pts = np.concatenate(
            [robot.link_segments(j[:: max(1, len(j) // 20)]).reshape(-1, 3) for j in joints.values()]
        )
        lo, hi = pts[:, list(axes)].min(axis=0) - 0.15, pts[:, list(axes)].max(axis=0) + 0.15
        ax.set_xlim(lo[0], hi[0])
        ax.set_ylim(lo[1], hi[1])
        ax.set_title(title, fontsize=9)
        ax.set_aspect("equal")
        ax.grid(alpha=0.3)
    shapes = [so.obstacle.shape for so in scene.obstacles]
    for m, r in runs.items():
        every = max(1, len(joints[m]) // 400)
        clear = robot.link_clearance(joints[m][::every], shapes).min(axis=(1, 2))
        s = r.summary
        label = f"{m}: {'reached' if s['reached'] else 'not reached'}, min {s['min_link_clearance']:.3f} m"
        axs[2].plot(r.times[::every], clear, color=colors.get(m, "tab:gray"), label=label)
    axs[2].axhline(0.0, color="k", lw=0.8)
    axs[2].set_xlabel("t [s]")
    axs[2].set_ylabel("least link clearance [m]")
    axs[2].legend(fontsize=8)
    axs[2].grid(alpha=0.3)
    fig.suptitle(
        f"{scene.name}: links of {robot.name} (red: tool-only ppc, blue: whole-arm ppc-arm)", fontsize=10
    )
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=100)
    plt.close(fig)
    return out


def main(argv: Sequence[str] | None = None) -> int:
    args = list(sys.argv[1:] if argv is None else argv)
    if not args or len(args) % 2:
        print("arm_figure: expected pairs SCENE.json OUT.png", file=sys.stderr)
        return 2
    for scene_path, out in zip(args[::2], args[1::2]):
        print(arm_figure(load_scene(scene_path), out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
