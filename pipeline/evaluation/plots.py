"""Figures of runs that tell the run: a 3-D view of the path among the obstacles, a top view with
the path coloured by its true clearance, and the clearance over time, with events marked.

Why not side and top projections alone: a path that passes 5 cm beside an obstacle looks as if it
crosses it in a projection. Here every path point is coloured by its true clearance (the minimum
over the obstacles present at that time of ``level - 1``: 0 on a surface, level homogeneous of
degree one so 0.1 is a tenth of the obstacle's size outside it), and the third panel plots it
against time with the events (obstacles appearing or vanishing, target changes, escapes) as
numbered marks that also sit on the path. Obstacles carry their presence window, so a run's figure
shows every obstacle it met, not only the last frame's. matplotlib is imported inside the
functions (Agg backend, no screen needed).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from motion.superellipsoid import Superellipsoid

COLORS = {"ppc": "tab:red", "mds": "tab:blue", "hqp": "tab:green"}
CLEARANCE_CMAP = "RdYlGn"
CLEARANCE_TOP = 0.5  # level - 1 at the top of the colour scale (greener is farther)
TABLE_ID = "table"
REFERENCE = "0.55"  # grey of a reference path (the generated one beside the arm's)


def _style(color: str) -> str:
    return "--" if color == REFERENCE else "-"


@dataclass(frozen=True)
class FigureObstacle:
    """An obstacle to draw, present from ``first`` to ``last`` s (None: the whole run)."""

    id: str
    shape: Superellipsoid
    first: float | None = None
    last: float | None = None

    def present(self, t: NDArray[np.float64]) -> NDArray[np.bool_]:
        lo = -np.inf if self.first is None else self.first
        hi = np.inf if self.last is None else self.last
        return (t >= lo) & (t <= hi)


@dataclass(frozen=True)
class PathEvent:
    """Something that happened at ``t`` s: ``kind`` is appear, vanish, target, escape or status."""

    t: float
    kind: str
    label: str


EVENT_STYLE = {"appear": "tab:purple", "vanish": "tab:gray", "target": "tab:blue", "escape": "tab:orange",
               "status": "tab:brown"}  # fmt: skip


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


def clearance(
    obstacles: Sequence[FigureObstacle], times: NDArray[np.float64], positions: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Per sample, the minimum over the obstacles present of ``level - 1`` (inf when none is)."""
    out = np.full(len(positions), np.inf)
    for o in obstacles:
        mask = o.present(times)
        if mask.any():
            out[mask] = np.minimum(out[mask], o.shape.level(positions[mask]) - 1.0)
    return out


def spread_labels(
    points: NDArray[np.float64], span: float, min_gap: float = 0.06, rounds: int = 60
) -> NDArray[np.float64]:
    """Label positions (k, 2) near ``points`` but at least ``min_gap * span`` apart: pairs too
    close are pushed apart along the line between them (a few rounds of pairwise repulsion)."""
    p = np.array(points, dtype=float).reshape(-1, 2)
    gap = min_gap * span
    rng = np.random.default_rng(0)
    for _ in range(rounds):
        d = p[:, None, :] - p[None, :, :]
        same = (np.linalg.norm(d, axis=2) < 1e-9) & ~np.eye(len(p), dtype=bool)
        d[same] = rng.normal(size=(int(same.sum()), 2)) * 1e-3 * span  # coincident: any direction
        dist = np.linalg.norm(d, axis=2) + np.eye(len(p))
        close = (dist < gap) & ~np.eye(len(p), dtype=bool)
        if not close.any():
            break
        push = (d / dist[..., None]) * ((gap - dist) / 2.0 * close)[..., None]
        p += push.sum(axis=1)
    return p


def view_angles(
    path: NDArray[np.float64], start: NDArray[np.float64], target: NDArray[np.float64]
) -> tuple[float, float]:
    """(elevation, azimuth) in degrees of a 3-D view that sees the path's detour from the straight
    line side-on: the eye looks along the normal of the plane holding that line and the point of
    the path farthest from it (from above; the default view when the path is straight)."""
    line = np.asarray(target, float) - np.asarray(start, float)
    if np.linalg.norm(line) < 1e-9 or len(path) < 2:
        return 28.0, -60.0
    u = line / np.linalg.norm(line)
    off = (path - start) - np.outer((path - start) @ u, u)
    far = off[int(np.argmax(np.linalg.norm(off, axis=1)))]
    if np.linalg.norm(far) < 1e-3:
        return 28.0, -60.0
    n = np.cross(u, far / np.linalg.norm(far))
    n = -n if n[2] < 0 else n
    # at most 50 degrees up and 20 degrees around, so the view stays a 3-D one next to the top view
    elev = float(np.clip(np.degrees(np.arcsin(np.clip(n[2], -1, 1))), 12.0, 50.0))
    return elev, float(np.degrees(np.arctan2(n[1], n[0]))) - 20.0


def _bounds(
    obstacles: Sequence[FigureObstacle],
    paths: Sequence[NDArray[np.float64]],
    extra: Sequence[NDArray[np.float64]],
):
    pts = [np.asarray(x, float).reshape(-1, 3) for x in (*paths, *extra)]
    pts += [o.shape.surface_mesh(8)[0] for o in obstacles if o.id != TABLE_ID]
    allp = np.vstack(pts)
    lo, hi = allp.min(0), allp.max(0)
    pad = 0.08 * max(float(np.max(hi - lo)), 0.1)
    return lo - pad, hi + pad


def _draw_3d(ax, obstacles, paths, levels, colors, start, targets, events_xyz, lo, hi) -> None:
    """The 3-D panel: translucent obstacles (those gone before the end fainter), the paths, the
    start, every target and the numbered events."""
    from mpl_toolkits.mplot3d.art3d import Line3DCollection, Poly3DCollection

    for k, o in enumerate(obstacles):
        if o.id == TABLE_ID:  # the slab is metres wide: draw its top face within the view
            top = float(o.shape.surface_mesh(8)[0][:, 2].max())
            if lo[2] - 0.05 <= top <= hi[2]:
                quad = [[lo[0], lo[1], top], [hi[0], lo[1], top], [hi[0], hi[1], top], [lo[0], hi[1], top]]
                ax.add_collection3d(Poly3DCollection([quad], facecolor="0.6", alpha=0.15, edgecolor="0.5"))
            continue
        v, f = o.shape.surface_mesh(14)
        gone = o.last is not None and o.last < max(p[0][-1] for p in paths.values()) - 1e-9
        ax.add_collection3d(
            Poly3DCollection(v[f], facecolor=f"C{k % 10}", alpha=0.10 if gone else 0.22, edgecolor="none")
        )
    for label, (_, path) in paths.items():
        if colors is None or colors.get(label) is None:  # the main path: coloured by clearance
            seg = np.stack([path[:-1], path[1:]], axis=1)
            lc = Line3DCollection(seg, cmap=CLEARANCE_CMAP, linewidths=2.2)
            lc.set_array(np.clip(levels[label][:-1], 0, CLEARANCE_TOP))
            lc.set_clim(0, CLEARANCE_TOP)
            ax.add_collection3d(lc)
            ax.plot([], [], color="tab:olive", lw=2.2, label=f"{label} (colour: clearance)")
        else:
            ax.plot(*path.T, color=colors[label], lw=1.6, label=label, ls=_style(colors[label]))
    ax.scatter(*start, color="k", s=30, marker="o", label="start", depthshade=False)
    for i, (t, target) in enumerate(targets):
        ax.scatter(*target, s=110, marker="*", color=f"C{i}" if i else "tab:blue", depthshade=False,
                   label="target" if i == 0 else f"target {i + 1}" + ("" if np.isnan(t) else f" (from {t:.1f} s)"))  # fmt: skip
    for n, (xyz, ev) in enumerate(events_xyz, 1):
        ax.scatter(*xyz, s=40, marker="D", color=EVENT_STYLE.get(ev.kind, "k"), depthshade=False)
        ax.text(*xyz, f" {n}", fontsize=8, color=EVENT_STYLE.get(ev.kind, "k"))
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_zlim(lo[2], hi[2])
    ax.set_box_aspect(tuple(np.maximum(hi - lo, 1e-3)))
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    elev, azim = view_angles(next(iter(paths.values()))[1], start, targets[-1][1] if targets else start)
    ax.view_init(elev=elev, azim=azim)
    ax.set_title("3-D view (robot base frame)", fontsize=9)


def _draw_top(ax, obstacles, paths, levels, colors, start, targets, events_xyz, lo, hi):
    """The top view (x-y): obstacle outlines with their ids spread apart, the paths coloured by
    true clearance (one path) or by method; returns the colour-mapped artist (or None)."""
    from matplotlib.collections import LineCollection
    from matplotlib.patches import Polygon

    objects = [(k, o) for k, o in enumerate(obstacles) if o.id != TABLE_ID]
    for k, o in objects:
        gone = o.last is not None and o.last < max(p[0][-1] for p in paths.values()) - 1e-9
        ax.add_patch(Polygon(shape_outline(o.shape, (0, 1)), closed=True, facecolor=f"C{k % 10}",
                             alpha=0.12 if gone else 0.25, edgecolor="k", lw=0.6, ls="--" if gone else "-"))  # fmt: skip
    if objects and len(objects) <= 40:
        centres = np.array([o.shape.center[:2] for _, o in objects])
        spots = spread_labels(centres, float(np.max(hi[:2] - lo[:2])))
        for (_, o), c, spot in zip(objects, centres, spots):
            moved = np.linalg.norm(spot - c) > 1e-6
            ax.annotate(o.id, c, xytext=spot, fontsize=7, ha="center", va="center", alpha=0.85,
                        arrowprops={"arrowstyle": "-", "lw": 0.4, "color": "0.4"} if moved else None)  # fmt: skip
    mapped = None
    for label, (_, path) in paths.items():
        if colors is None or colors.get(label) is None:
            seg = np.stack([path[:-1, :2], path[1:, :2]], axis=1)
            mapped = LineCollection(seg, cmap=CLEARANCE_CMAP, linewidths=2.2)
            mapped.set_array(np.clip(levels[label][:-1], 0, CLEARANCE_TOP))
            mapped.set_clim(0, CLEARANCE_TOP)
            ax.add_collection(mapped)
        else:
            ax.plot(
                path[:, 0], path[:, 1], color=colors[label], lw=1.6, label=label, ls=_style(colors[label])
            )
    ax.plot(*start[:2], "ko", ms=5)
    for i, (_, target) in enumerate(targets):
        ax.plot(*np.asarray(target)[:2], "*", ms=12, color=f"C{i}" if i else "tab:blue")
    for n, (xyz, ev) in enumerate(events_xyz, 1):
        ax.plot(*xyz[:2], "D", ms=5, color=EVENT_STYLE.get(ev.kind, "k"))
        ax.annotate(str(n), xyz[:2], xytext=(4, 4), textcoords="offset points", fontsize=8,
                    color=EVENT_STYLE.get(ev.kind, "k"))  # fmt: skip
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_aspect("equal", adjustable="box")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.grid(alpha=0.3)
    coloured = colors is None or None in colors.values()
    ax.set_title(
        "top view (x-y), path coloured by true clearance" if coloured else "top view (x-y)", fontsize=9
    )
    return mapped


def _draw_clearance(ax, paths, levels, colors, events) -> None:
    """Clearance over time per path, events as numbered vertical lines."""
    for label, (t, _) in paths.items():
        color = "k" if colors is None or colors.get(label) is None else colors[label]
        ax.plot(t, levels[label], color=color, lw=1.3, label=label, ls=_style(color))
    finite = np.concatenate([v[np.isfinite(v)] for v in levels.values()] or [np.zeros(1)])
    finite = finite if finite.size else np.zeros(1)
    # near the surface is what matters: far values are cut at one obstacle size (level - 1 = 1)
    top = max(float(finite.max()) * 1.1, 0.1)
    cut = finite.min() < 0.8 and top > 1.0
    top = 1.0 if cut else top
    ax.set_ylim(min(0.0, float(finite.min())) - 0.02, top)
    ax.axhline(0.0, color="tab:red", lw=0.8, ls=":")
    ax.annotate("surface", (0.01, 0.0), xycoords=("axes fraction", "data"), fontsize=7, color="tab:red",
                va="bottom")  # fmt: skip
    for n, ev in enumerate(events, 1):
        color = EVENT_STYLE.get(ev.kind, "k")
        ax.axvline(ev.t, color=color, lw=0.9, alpha=0.8)
        ax.annotate(str(n), (ev.t, 1.0 - 0.05 * ((n - 1) % 4)), xycoords=("data", "axes fraction"),
                    fontsize=8, va="top", ha="left", color=color, xytext=(2, 0), textcoords="offset points")  # fmt: skip
    if events:
        shown = events[:12]
        text = "\n".join(f"{n}  {ev.t:.1f} s  {ev.label}" for n, ev in enumerate(shown, 1))
        text += f"\n... {len(events) - len(shown)} more" if len(events) > len(shown) else ""
        ax.text(0.98, 0.04, text, transform=ax.transAxes, fontsize=7, ha="right", va="bottom",
                bbox={"facecolor": "white", "alpha": 0.85, "edgecolor": "0.7"})  # fmt: skip
    ax.set_xlabel("time [s]")
    ax.set_ylabel("min over obstacles of level - 1")
    ax.set_title("clearance over time (0 = on a surface" + (", cut at 1)" if cut else ")"), fontsize=9)
    ax.grid(alpha=0.3)


def _event_points(events: Sequence[PathEvent], paths) -> list[tuple[NDArray[np.float64], PathEvent]]:
    """Each event at the position of the first path at its time."""
    t, path = next(iter(paths.values()))
    out = []
    for ev in events:
        i = int(np.clip(np.searchsorted(t, ev.t), 0, len(path) - 1))
        out.append((path[i], ev))
    return out


def save_run_figure_of(
    out: str | Path,
    title: str,
    obstacles: Sequence[FigureObstacle],
    paths: Mapping[str, tuple[NDArray[np.float64], NDArray[np.float64]]],
    start: NDArray[np.float64],
    targets: Sequence[tuple[float, NDArray[np.float64]]],
    events: Sequence[PathEvent] = (),
    highlight: str | None = None,
) -> Path:
    """Write the three-panel PNG. ``paths``: label -> (times (k,) s, positions (k, 3) m); one path
    is coloured by clearance, several by method (or ``highlight`` by clearance, the others grey). ``targets``: (from time s, position) in order."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    paths = {k: (np.asarray(t, float), np.asarray(p, float).reshape(-1, 3)) for k, (t, p) in paths.items()}
    levels = {k: clearance(obstacles, t, p) for k, (t, p) in paths.items()}
    if highlight is not None:  # that path by clearance, the others as thin grey references
        colors: dict[str, str | None] | None = {k: None if k == highlight else REFERENCE for k in paths}
    else:
        colors = (
            None
            if len(paths) == 1
            else {k: COLORS.get(k.split(" ")[0].split("-")[0], f"C{i}") for i, k in enumerate(paths)}
        )
    start = np.asarray(start, float)
    lo, hi = _bounds(obstacles, [p for _, p in paths.values()], [start, *(np.asarray(x) for _, x in targets)])
    ev_xyz = _event_points(events, paths)
    fig = plt.figure(figsize=(16, 5.4), constrained_layout=True)
    grid = fig.add_gridspec(1, 3, width_ratios=[1.25, 1.0, 1.1])
    ax3 = fig.add_subplot(grid[0], projection="3d")
    _draw_3d(ax3, obstacles, paths, levels, colors, start, targets, ev_xyz, lo, hi)
    top = fig.add_subplot(grid[1])
    mapped = _draw_top(top, obstacles, paths, levels, colors, start, targets, ev_xyz, lo, hi)
    if mapped is not None:
        fig.colorbar(mapped, ax=top, shrink=0.8, label=f"level - 1 (clipped at {CLEARANCE_TOP})")
    _draw_clearance(fig.add_subplot(grid[2]), paths, levels, colors, events)
    ax3.legend(fontsize=7, loc="upper left")
    fig.suptitle(title, fontsize=11)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=100)
    plt.close(fig)
    return out


def save_path_figure(
    out: str | Path,
    title: str,
    obstacles: Sequence[tuple[str, Superellipsoid]],
    paths: Mapping[str, NDArray[np.float64]],
    start: NDArray[np.float64],
    target: NDArray[np.float64],
    extra_targets: Sequence[NDArray[np.float64]] = (),
    *,
    dt: float = 1.0,
) -> Path:
    """The figure of paths without a time base (``paths``: label -> (k, 3) positions, one sample
    every ``dt`` s) among obstacles present throughout; see :func:`save_run_figure_of`."""
    timed = {k: (np.arange(len(p), dtype=float) * dt, np.asarray(p, dtype=float)) for k, p in paths.items()}
    targets = [(0.0, np.asarray(target))] + [(float("nan"), np.asarray(t)) for t in extra_targets]
    figure_obstacles = [FigureObstacle(oid, shape) for oid, shape in obstacles]
    return save_run_figure_of(out, title, figure_obstacles, timed, start, targets)
