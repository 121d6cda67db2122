"""Run every method on every scene and write the evidence: a CSV, a Markdown table, figures.

Each (scene, method) pair is one :func:`motion.scenes.simulate.simulate` run in a worker process (the
runs are independent, so they spread over the cores). Success means reached within the scene's
tolerance, never penetrated (the path's own collision check in ``simulate``) and no error.

Outputs in ``out_dir``: ``results.csv`` (one row per run), ``results.md`` (the summary per method,
per scene group and per kind, then every run), ``figures/<scene>.png`` (side and top views of the
methods' paths, as the paper's Fig. 6 and 8) and ``figures/summary.png`` (success rate,
penetrations, time to reach and step time per method).
"""

from __future__ import annotations

import csv
import os
import sys
import time
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TextIO

import numpy as np

from motion.errors import PPCError
from motion.generator import GeneratorOptions
from motion.scenes.methods import METHODS
from motion.scenes.scene import Scene, load_scene
from pipeline.errors import EvaluationError

# Method names beyond the registry: variants of a registered method with other options.
VARIANTS: dict[str, tuple[str, dict[str, Any]]] = {"ppc-noescape": ("ppc", {"escape": False})}
DEFAULT_METHODS = ("ppc", "mds", "hqp")
FIGURE_EVERY = 20  # keep every 20th cycle of a path for the figures

COLUMNS = [
    "scene",
    "group",
    "kind",
    "method",
    "success",
    "reached",
    "penetrated",
    "min_level",
    "min_link_clearance",
    "min_link_at",
    "time_to_reach",
    "final_distance",
    "path_length",
    "steps",
    "escapes",
    "step_us_median",
    "wall_s",
    "error",
]


@dataclass
class Run:
    """One finished run: its CSV row and its path (every FIGURE_EVERY-th cycle, for figures)."""

    row: dict
    path: np.ndarray


def check_methods(methods: Sequence[str], option: str = "--methods") -> list[str]:
    """The method names, validated against the registry and the variants (EvaluationError if
    unknown or none)."""
    known = set(METHODS) | set(VARIANTS)
    if not methods:
        raise EvaluationError(f"{option}: no method given; choose from {', '.join(sorted(known))}")
    unknown = [m for m in methods if m not in known]
    if unknown:
        raise EvaluationError(f"{option}: unknown method(s) {unknown}; choose from {sorted(known)}")
    return list(dict.fromkeys(methods))


def discover(suite: str | Path) -> list[Path]:
    """Scene files (``*.json``) under a directory, recursively, in name order; or one file."""
    suite = Path(suite)
    if suite.is_file():
        return [suite]
    if not suite.is_dir():
        raise EvaluationError(f"--suite {suite}: no such scene file or directory")
    return sorted(suite.rglob("*.json"), key=lambda p: (p.parent.name != "paper", p.name))


def scene_group(scene: Scene) -> tuple[str, str]:
    """(group, kind): random suite scenes are named ``random_<seed>_<index>_<kind>``."""
    if scene.name.startswith("random_"):
        return "random", scene.name.rsplit("_", 1)[-1]
    if scene.name.startswith("arm_"):  # whole-arm suite: arm_<arm>_<kind>_<seed>
        return "arm", scene.name.rsplit("_", 2)[-2]
    return "paper", scene.name


def invalid_row(path: str, method: str, exc: Exception) -> Run:
    """The row of a scene file that does not load: reported as an error, the comparison goes on."""
    return Run(
        {**dict.fromkeys(COLUMNS), "scene": Path(path).stem, "group": "invalid", "kind": "invalid",
         "method": method, "success": False, "reached": False, "penetrated": False, "wall_s": 0.0,
         "error": f"invalid scene: {exc}"},
        np.zeros((0, 3)),
    )  # fmt: skip


def run_one(path: str, method: str) -> Run:
    """Simulate one scene file with one method (a worker's job); errors become a failed row."""
    from motion.scenes.simulate import simulate

    try:
        scene = load_scene(path)
    except PPCError as exc:
        return invalid_row(path, method, exc)
    group, kind = scene_group(scene)
    base, overrides = VARIANTS.get(method, (method, {}))
    options = GeneratorOptions(reach_tolerance=scene.tolerance, **overrides)
    t0 = time.perf_counter()
    try:
        result = simulate(scene, base, options=options)
        s = result.summary
        path_xyz = np.vstack([scene.start, result.positions[::FIGURE_EVERY], result.positions[-1:]])
    except Exception as exc:  # a method that crashes on a scene is a failure to report, not a crash
        s = {"reached": False, "penetrated": False, "min_level": [], "error": f"{type(exc).__name__}: {exc}"}
        path_xyz = np.asarray([scene.start])
    levels = [x for x in s.get("min_level", []) if x is not None]
    error = s.get("error", "")
    link = s.get("min_link_clearance")  # robot scenes: certified, <= 0 means a link entered an obstacle
    link_at = s.get("min_link_clearance_at") or {}
    row = {
        "scene": scene.name,
        "group": group,
        "kind": kind,
        "method": method,
        "success": bool(s["reached"] and not s["penetrated"] and not error and (link is None or link > 0)),
        "reached": bool(s["reached"]),
        "penetrated": bool(s["penetrated"]),
        "min_level": min(levels) if levels else None,
        "min_link_clearance": link,
        "min_link_at": f"{link_at.get('link')}/{link_at.get('obstacle')}" if link_at else None,
        "time_to_reach": s.get("time_to_reach"),
        "final_distance": s.get("final_distance"),
        "path_length": s.get("path_length"),
        "steps": s.get("steps"),
        "escapes": s.get("escapes"),
        "step_us_median": s.get("step_us_median"),
        "wall_s": time.perf_counter() - t0,
        "error": error,
    }
    return Run(row, path_xyz)


def figure_one(path: str, runs: dict[str, np.ndarray], outcome: dict[str, str], out: str) -> str:
    """Side and top views of every method's path on one scene (a worker's job)."""
    from pipeline.evaluation.plots import save_path_figure

    scene = load_scene(path)
    title = f"{scene.name}: " + ", ".join(f"{m} {outcome[m]}" for m in runs)
    obstacles = [(so.obstacle.id, so.obstacle.shape) for so in scene.obstacles]
    save_path_figure(
        out, title, obstacles, runs, scene.start, scene.target, [t for _, t in scene.target_changes],
        dt=FIGURE_EVERY * scene.dt,
    )  # fmt: skip
    return out


class Progress:
    """A one-line progress bar on a text stream (stderr)."""

    def __init__(self, total: int, label: str, stream: TextIO | None = None) -> None:
        self.total, self.label, self.stream = total, label, stream or sys.stderr
        self.done = 0
        self.t0 = time.perf_counter()

    def advance(self, note: str = "") -> None:
        self.done += 1
        frac = self.done / max(self.total, 1)
        bar = "#" * int(30 * frac) + "-" * (30 - int(30 * frac))
        elapsed = time.perf_counter() - self.t0
        end = "\n" if self.done == self.total else ""
        self.stream.write(
            f"\r{self.label} [{bar}] {self.done}/{self.total} {elapsed:6.1f} s {note[:40]:<40}{end}"
        )
        self.stream.flush()


def compare(
    scene_paths: Sequence[str | Path],
    methods: Sequence[str] = DEFAULT_METHODS,
    out_dir: str | Path = "out/compare",
    *,
    workers: int | None = None,
    figures: bool = True,
    stream: TextIO | None = None,
) -> list[dict]:
    """Run ``methods`` on every scene over ``workers`` processes (default: the cores); write the
    CSV, Markdown and figures in ``out_dir``; return the rows (scene order, then method order)."""
    methods = check_methods(methods)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = [str(p) for p in scene_paths]
    workers = workers or os.cpu_count() or 1
    # the baselines are the slow ones: start them first so the pool ends evenly
    jobs = sorted(((p, m) for p in paths for m in methods), key=lambda j: j[1] == "ppc")
    runs: dict[tuple[str, str], Run] = {}
    with ProcessPoolExecutor(max_workers=workers) as pool:
        bar = Progress(len(jobs), "runs   ", stream)
        futures = {pool.submit(run_one, p, m): (p, m) for p, m in jobs}
        for fut in as_completed(futures):
            runs[futures[fut]] = run = fut.result()
            bar.advance(f"{run.row['method']} {run.row['scene']}")
        if figures:
            bar = Progress(len(paths), "figures", stream)
            fig_jobs = []
            for p in paths:
                if runs[(p, methods[0])].row["group"] == "invalid":
                    bar.advance("(invalid scene: no figure)")
                    continue
                name = runs[(p, methods[0])].row["scene"]
                outcome = {m: _outcome(runs[(p, m)].row) for m in methods}
                fig_jobs.append(
                    pool.submit(
                        figure_one,
                        p,
                        {m: runs[(p, m)].path for m in methods},
                        outcome,
                        str(out / "figures" / f"{name}.png"),
                    )
                )
            for fig in as_completed(fig_jobs):
                bar.advance(Path(fig.result()).stem)
    rows = [runs[(p, m)].row for p in paths for m in methods]
    write_csv(rows, out / "results.csv")
    (out / "results.md").write_text(markdown_report(rows, methods))
    if figures:
        summary_figure(rows, methods, out / "figures" / "summary.png")
    return rows


def _outcome(row: dict) -> str:
    if row["error"]:
        return "error"
    if row["penetrated"]:
        return "penetrated" + (" (reached)" if row["reached"] else "")
    link = row.get("min_link_clearance")
    if link is not None and link <= 0:
        return f"link in obstacle {link:.3f} m" + (" (reached)" if row["reached"] else "")
    return f"reached {row['time_to_reach']:.1f} s" if row["reached"] else "not reached"


def write_csv(rows: Iterable[dict], path: str | Path) -> None:
    with open(path, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=COLUMNS)
        w.writeheader()
        for r in rows:
            w.writerow(
                {
                    k: ("" if r[k] is None else (f"{r[k]:.6g}" if isinstance(r[k], float) else r[k]))
                    for k in COLUMNS
                }
            )


def method_summary(rows: Sequence[dict], method: str) -> dict:
    """Aggregate figures of one method over ``rows``."""
    mine = [r for r in rows if r["method"] == method]
    n = len(mine)
    reach_t = [r["time_to_reach"] for r in mine if r["success"] and r["time_to_reach"] is not None]
    steps = [r["step_us_median"] for r in mine if r["step_us_median"] is not None]
    levels = [r["min_level"] for r in mine if r["min_level"] is not None]
    links = [r["min_link_clearance"] for r in mine if r.get("min_link_clearance") is not None]
    return {
        "method": method,
        "scenes": n,
        "success": sum(r["success"] for r in mine),
        "reached": sum(r["reached"] for r in mine),
        "penetrated": sum(r["penetrated"] for r in mine),
        "errors": sum(bool(r["error"]) for r in mine),
        "min_level": min(levels) if levels else None,
        "link_collisions": sum(x <= 0 for x in links),
        "min_link_clearance": min(links) if links else None,
        "time_to_reach_median": float(np.median(reach_t)) if reach_t else None,
        "step_us_median": float(np.median(steps)) if steps else None,
    }


def _fmt(x, spec: str) -> str:
    return "-" if x is None else format(x, spec)


def summary_table(rows: Sequence[dict], methods: Sequence[str]) -> str:
    """Markdown table: success rate, reached, penetrations, errors, deepest level, time to reach
    and step time per method."""
    lines = [
        "| method | scenes | success | reached | penetrated | link collisions | errors | min level | min link clearance (m) | time to reach (median, s) | step (median, µs) |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for m in methods:
        s = method_summary(rows, m)
        rate = 100.0 * s["success"] / s["scenes"] if s["scenes"] else 0.0
        lines.append(
            f"| {m} | {s['scenes']} | {s['success']} ({rate:.1f} %) | {s['reached']} | {s['penetrated']} | "
            f"{s['link_collisions']} | {s['errors']} | {_fmt(s['min_level'], '.4f')} | {_fmt(s['min_link_clearance'], '.4f')} | "
            f"{_fmt(s['time_to_reach_median'], '.1f')} | {_fmt(s['step_us_median'], '.1f')} |"
        )
    return "\n".join(lines) + "\n"


def markdown_report(rows: Sequence[dict], methods: Sequence[str]) -> str:
    """The whole Markdown report: overall and per-group summaries, success per kind, every run."""
    out = [
        "# Method comparison",
        "",
        "Success = reached within tolerance, never penetrated, no link inside an obstacle (robot scenes), no error.",
        "",
        "## All scenes",
        "",
        summary_table(rows, methods),
    ]
    for group in ("paper", "random", "arm"):
        sub = [r for r in rows if r["group"] == group]
        if sub:
            out += [f"## {group.capitalize()} scenes", "", summary_table(sub, methods)]
    out += _kind_table(rows, methods, "random") + _kind_table(rows, methods, "arm")
    out += ["## Every run", "", "| scene | " + " | ".join(methods) + " |", "|---|" + "---|" * len(methods)]
    by_scene: dict[str, dict[str, dict]] = {}
    for r in rows:
        by_scene.setdefault(r["scene"], {})[r["method"]] = r
    for name, per in by_scene.items():
        out.append(f"| {name} | " + " | ".join(_outcome(per[m]) if m in per else "-" for m in methods) + " |")
    return "\n".join(out) + "\n"


def _kind_table(rows: Sequence[dict], methods: Sequence[str], group: str) -> list[str]:
    """Success per scene kind of one group (random: the generator's kinds; arm: the whole-arm ones)."""
    out: list[str] = []
    kinds = sorted({r["kind"] for r in rows if r["group"] == group})
    if kinds:
        out += [
            f"## Success per kind ({group} scenes)",
            "",
            "| kind | scenes | " + " | ".join(methods) + " |",
            "|---|---:|" + "---:|" * len(methods),
        ]
        for k in kinds:
            sub = [r for r in rows if r["group"] == group and r["kind"] == k]
            n = len(sub) // len(methods)
            cells = [f"{sum(r['success'] for r in sub if r['method'] == m)}/{n}" for m in methods]
            out.append(f"| {k} | {n} | " + " | ".join(cells) + " |")
        out.append("")
    return out


def summary_figure(rows: Sequence[dict], methods: Sequence[str], path: str | Path) -> Path:
    """Bar charts per method: success rate, penetrations, median time to reach, median step time."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from pipeline.evaluation.plots import COLORS

    stats = [method_summary(rows, m) for m in methods]
    panels: list[tuple[str, Callable[[dict], float]]] = [
        ("success rate [%]", lambda s: 100.0 * s["success"] / max(s["scenes"], 1)),
        ("runs that penetrated", lambda s: s["penetrated"]),
        ("time to reach, median [s]", lambda s: s["time_to_reach_median"] or 0.0),
        ("step time, median [µs]", lambda s: s["step_us_median"] or 0.0),
    ]
    fig, axes = plt.subplots(1, 4, figsize=(14, 3.6), constrained_layout=True)
    for ax, (title, value) in zip(axes, panels):
        vals = [value(s) for s in stats]
        ax.bar(methods, vals, color=[COLORS.get(m.split("-")[0], "tab:gray") for m in methods])
        for i, v in enumerate(vals):
            ax.annotate(f"{v:.3g}", (i, v), ha="center", va="bottom", fontsize=8)
        ax.set_title(title, fontsize=9)
        ax.grid(axis="y", alpha=0.3)
    fig.suptitle(f"{len({r['scene'] for r in rows})} scenes", fontsize=10)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
