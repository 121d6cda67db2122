"""Figures of runs: side (x-z) and top (x-y) views of paths among obstacles, as the paper's
Fig. 6 and 8. matplotlib is imported inside the functions (Agg backend, no screen needed)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from motion.superellipsoid import Superellipsoid

VIEWS = (("side view (x-z)", (0, 2)), ("top view (x-y)", (0, 1)))
COLORS = {"ppc": "tab:red", "mds": "tab:blue", "hqp": "tab:green"}


def convex_outline(points: NDArray[np.float64], directions: int = 180) -> NDArray[np.float64]:
    """Outline (k, 2) of the convex hull of 2-D points, counter-clockwise: for each of
    ``directions`` evenly spaced directions the farthest point (the support point), in one
    vectorised pass. Exact at the sampled directions, which is all a figure needs."""
    angles = np.linspace(0.0, 2.0 * np.pi, directions, endpoint=False)
    u = np.stack([np.cos(angles), np.sin(angles)])
    support = np.argmax(points @ u, axis=0)
    keep = np.concatenate([[True], support[1:] != support[:-1]])
    return points[support[keep]]


def shape_outline(shape: Superellipsoid, axes: tuple[int, int], resolution: int = 24) -> NDArray[np.float64]:
    """Outline of a convex superellipsoid (m >= 1) projected on two coordinate axes."""
    if shape.dim == 3:
        vertices, _ = shape.surface_mesh(resolution)
    else:
        t = np.linspace(0, 2 * np.pi, 8 * resolution, endpoint=False)
        vertices = shape.surface_points(np.stack([np.cos(t), np.sin(t)], 1))
    return convex_outline(vertices[:, list(axes)])


def draw_views(
    axes_pair: Sequence,
    obstacles: Sequence[tuple[str, Superellipsoid]],
    paths: Mapping[str, NDArray[np.float64]],
    start: NDArray[np.float64],
    target: NDArray[np.float64],
    extra_targets: Sequence[NDArray[np.float64]] = (),
) -> None:
    """Draw the two views on two matplotlib axes."""
    from matplotlib.patches import Polygon

    for ax, (title, idx) in zip(axes_pair, VIEWS):
        for k, (oid, shape) in enumerate(obstacles):
            outline = shape_outline(shape, idx)
            ax.add_patch(
                Polygon(outline, closed=True, facecolor=f"C{k % 10}", alpha=0.25, edgecolor="k", lw=0.8)
            )
            ax.annotate(oid, shape.center[list(idx)], ha="center", va="center", fontsize=7, alpha=0.7)
        for label, path in paths.items():
            ax.plot(path[:, idx[0]], path[:, idx[1]], color=COLORS.get(label, None), lw=1.6, label=label)
        ax.plot(*start[list(idx)], "o", color="tab:red", ms=6, label="start")
        ax.plot(*target[list(idx)], "*", color="tab:blue", ms=11, label="target")
        for t in extra_targets:
            ax.plot(*np.asarray(t)[list(idx)], "*", color="tab:cyan", ms=9)
        ax.set_title(title, fontsize=9)
        ax.set_xlabel(f"{'xyz'[idx[0]]} [m]")
        ax.set_ylabel(f"{'xyz'[idx[1]]} [m]")
        ax.set_aspect("equal", adjustable="datalim")
        ax.grid(alpha=0.3)


def save_path_figure(
    out: str | Path,
    title: str,
    obstacles: Sequence[tuple[str, Superellipsoid]],
    paths: Mapping[str, NDArray[np.float64]],
    start: NDArray[np.float64],
    target: NDArray[np.float64],
    extra_targets: Sequence[NDArray[np.float64]] = (),
) -> Path:
    """Write a PNG with the side and top views of ``paths`` (label -> (k, 3) positions)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 5), constrained_layout=True)
    draw_views(axes, obstacles, paths, np.asarray(start, float), np.asarray(target, float), extra_targets)
    axes[0].legend(fontsize=8, loc="best")
    fig.suptitle(title, fontsize=11)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out
