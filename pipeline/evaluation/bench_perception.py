"""Perception benchmark: per-stage and total milliseconds per frame (cloud to fitted obstacles) on
the synthetic paper scene and on the bundled real frames, fitting time per object, the fit quality
against the synthetic ground truth, and the segmentation stage against Open3D DBSCAN on the same
above-table points.

    python -m pipeline.evaluation.bench_perception [--repeat 7] [--seconds S] [--dataset DIR] [--frames N] [--stride 1]
                               [--grid-pixels N] [--dbscan-runs 1] [--no-dbscan]
    ppc bench perception [--seconds S] [--dataset DIR]

The machine is shared: every figure is a median (and a minimum) over passes, printed with the load
average; the CPU-time row is this process's CPU time per frame (it equals the wall time when no
library spins extra threads). A fit time "per object" is that object's median over the passes.
Entry point for ``ppc bench perception``: :func:`main` (an argv list or the command's Namespace).
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from motion.errors import PPCError
from ppc_data import data_path

SYNTHETIC = data_path("datasets", "synthetic-paper")
REAL = data_path("datasets", "uois-tabletop")
SHARED = Path(__file__).resolve().parents[2].parent / "shared" / "data"  # ../shared/data beside the repo
STAGES = ("cloud", "table", "segment", "fit", "full_res", "track", "total")  # full_res: stride > 1
GOAL_FRAME_MS = 33.0  # >= 30 frames per second, cloud to fitted obstacles (1280x720)
GOAL_VGA_MS = 25.0  # at 640x480 and below
GOAL_OBJECT_MS = 5.0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="pipeline.evaluation.bench_perception", description="perception speed and quality"
    )
    p.add_argument("--repeat", type=int, default=7, help="passes over each dataset (default 7)")
    p.add_argument(
        "--seconds",
        type=float,
        default=None,
        help="instead of --repeat: passes for about this long per dataset",
    )
    p.add_argument(
        "--dataset",
        default=None,
        help="measure only this dataset (default: the synthetic paper scene and the real frames)",
    )
    p.add_argument("--frames", type=int, default=None, help="frames per dataset at most")
    p.add_argument(
        "--stride",
        type=int,
        default=1,
        help="processing stride (default 1: every pixel, or PerceptionConfig.grid_pixels' coarser grid)",
    )
    p.add_argument(
        "--grid-pixels",
        type=int,
        default=None,
        help="PerceptionConfig.grid_pixels (0: every frame at --stride; default: the config's)",
    )
    p.add_argument("--synthetic", type=Path, default=SYNTHETIC, help="synthetic dataset with ground truth")
    p.add_argument("--real", type=Path, default=REAL, help="real dataset")
    p.add_argument(
        "--dbscan-runs",
        type=int,
        default=1,
        help="timed Open3D DBSCAN runs per dataset (default 1; ~1 s each)",
    )
    p.add_argument("--no-dbscan", action="store_true", help="skip the Open3D DBSCAN comparison")
    return p


def options(argv: list[str] | argparse.Namespace | None) -> argparse.Namespace:
    """The benchmark's options from an argv list, or from another command's Namespace (``ppc bench
    perception`` passes ``target``, ``seconds``, ``dataset``): its attributes that are set override
    the defaults, the others keep them."""
    if not isinstance(argv, argparse.Namespace):
        return build_parser().parse_args(argv)
    args = build_parser().parse_args([])
    for key, value in vars(argv).items():
        if value is not None:
            setattr(args, key.replace("-", "_"), value)
    return args


def load() -> str:
    one, five, fifteen = os.getloadavg()
    return f"load average {one:.2f} {five:.2f} {fifteen:.2f} on {os.cpu_count()} cores"


@dataclass
class Run:
    """Timings of a dataset over several passes."""

    name: str
    root: Path
    frames: list[Any]
    passes: int = 0
    stages: dict[str, list[float]] = field(default_factory=lambda: {s: [] for s in STAGES})
    cpu: list[float] = field(default_factory=list)
    fit: dict[tuple[int, int], list[float]] = field(default_factory=dict)  # (frame, object) -> ms per pass
    results: list[tuple[Any, Any, float]] = field(
        default_factory=list
    )  # first pass: frame, result, containment
    load: str = ""
    coverage: list[Any] = field(default_factory=list)  # first pass: verified Coverage per frame
    read_ms: list[float] = field(default_factory=list)  # reading each frame from the dataset, once

    def median(self, stage: str) -> float:
        return statistics.median(self.stages[stage])

    def object_ms(self) -> list[float]:
        """Each object's median fit time over the passes."""
        return [statistics.median(v) for v in self.fit.values()]


def run(name: str, root: Path, args: argparse.Namespace, config: Any) -> Run:
    """Perceive every frame of ``root`` ``args.repeat`` times (or for ``args.seconds``)."""
    from perception.frames import open_dataset
    from perception.perceive import Perceiver, containment, verify_coverage

    dataset = open_dataset(root)
    frames = list(dataset.frames(limit=args.frames))
    if not frames:
        raise SystemExit(f"pipeline.evaluation.bench_perception: {root}: no readable frames")
    out = Run(name, root, frames, load=load())
    for frame in frames:  # the reader's own cost: fetch and decode one stored frame (a bag's: issue 13)
        t0 = time.perf_counter()
        dataset.read(frame.index)
        out.read_ms.append((time.perf_counter() - t0) * 1e3)
    deadline = None if args.seconds is None else time.perf_counter() + float(args.seconds)
    while True:
        perceiver = Perceiver(config)
        for frame in frames:
            c0 = time.process_time()
            r = perceiver.perceive(frame)
            out.cpu.append((time.process_time() - c0) * 1e3)
            for s in STAGES:
                out.stages[s].append(r.timings.get(s, 0.0))
            for k, ms in enumerate(r.stats["fit_ms"]):
                out.fit.setdefault((frame.index, k), []).append(ms)
            if out.passes == 0:  # outside the timed call
                out.results.append((frame, r, containment(r)))
                out.coverage.append(verify_coverage(r))
        out.passes += 1
        if deadline is None and out.passes >= max(1, args.repeat):
            break
        if deadline is not None and time.perf_counter() >= deadline:
            break
    return out


def report(r: Run, stride: int) -> None:
    h, w = r.frames[0].depth.shape
    used = sorted({res.stride for _, res, _ in r.results})  # grid_pixels may coarsen a large frame
    print(
        f"\n== {r.name}: {r.root}, {len(r.frames)} frames {w}x{h}, stride {stride} (used {used}), "
        f"{r.passes} passes, {r.load}"
    )
    print("   stage       median ms    min ms")
    for s in STAGES:
        print(f"   {s:<9} {r.median(s):>12.2f} {min(r.stages[s]):>9.2f}")
    print(f"   cpu       {statistics.median(r.cpu):>12.2f} {min(r.cpu):>9.2f}   (process CPU time per frame)")
    if r.read_ms:
        print(
            f"   read      {statistics.median(r.read_ms):>12.2f} {min(r.read_ms):>9.2f}   (reading one frame)"
        )
    med = r.median("total")
    goal = GOAL_FRAME_MS if w * h > 640 * 480 else GOAL_VGA_MS
    print(
        f"   -> {1000.0 / med:.1f} frames/s (median), {1000.0 / min(r.stages['total']):.1f} frames/s (best)"
    )
    per_object = r.object_ms()
    if per_object:
        samples = [ms for v in r.fit.values() for ms in v]
        print(
            f"   fit per object ({len(per_object)} objects, each its median over the passes): mean {statistics.mean(per_object):.2f} ms, "
            f"worst {max(per_object):.2f} ms; worst single sample {max(samples):.2f} ms"
        )
    counts = [len(res.object_ids) for _, res, _ in r.results]
    parts = [len(res.objects) for _, res, _ in r.results]
    inside = [c for _, _, c in r.results]
    print(
        f"   objects per frame {counts}, superellipsoids {parts}; observed points inside their obstacles: min {min(inside):.4%}"
    )
    covs = r.coverage
    print(
        "   safety contract per frame (verified): coverage "
        + ", ".join(f"{c.coverage:.2%}" for c in covs)
        + f"; workspace points {[c.workspace for c in covs]}, support {[c.support for c in covs]}, "
        f"noise {[c.noise for c in covs]}; support trusted {[res.table is not None for _, res, _ in r.results]}"
        + ("; every full-resolution point" if used != [1] else "")
    )
    print(
        "   noise boxes per frame (isolated pixels outside every other obstacle) "
        + str([len(res.noise) for _, res, _ in r.results])
        + ", volume "
        + str([round(sum(o.shape.volume() for o in res.noise) * 1e6, 1) for _, res, _ in r.results])
        + " cm^3"
    )
    from perception.free_space import seen_free_taken

    free = [seen_free_taken(res) for _, res, _ in r.results]
    print(
        "   seen-free table the obstacles take (support rays 1 / 2 / 4 cm above it, perception.free_space) "
        + str([[round(100 * t, 1) for t in f.taken] for f in free])
        + " %"
    )
    exps: dict[float, int] = {}
    for _, res, _ in r.results:
        for o in res.objects:
            exps[float(o.shape.exponent)] = exps.get(float(o.shape.exponent), 0) + 1
    print(
        "   exponent m of the object superellipsoids (count): "
        + (", ".join(f"m={m:g}: {n}" for m, n in sorted(exps.items())) or "none")
    )
    worst = max(per_object, default=0.0)
    print(
        f"   goal <= {goal:g} ms per frame: {'met' if med <= goal else 'NOT met'} (median {med:.1f} ms); "
        f"fit <= {GOAL_OBJECT_MS:g} ms per object: {'met' if worst <= GOAL_OBJECT_MS else 'NOT met'} (worst object {worst:.2f} ms)"
    )


def quality(r: Run) -> None:
    """Found/present, tightness and true-surface coverage against ``ground_truth.json``."""
    import cv2

    from perception.synthetic import evaluate, load_ground_truth

    gt = load_ground_truth(r.root)
    print(
        "   ground truth (per frame): found/present, tightness (fitted/true volume), surface inside per object"
    )
    for frame, res, _ in r.results:
        inst = np.asarray(
            cv2.imread(str(r.root / "instances" / f"{frame.name}.png"), cv2.IMREAD_UNCHANGED), np.uint8
        )
        ev = evaluate(res, gt, inst)
        per = ", ".join(f"{o['name']} {o['surface_inside']:.1%}" for o in ev["objects"])
        print(
            f"   {frame.name}: {ev.get('found')}/{ev['present']}, tightness {ev['tightness']:.2f}, observed inside "
            f"{ev['observed_inside']:.2%}; {per}"
        )


def above_table(frame: Any, config: Any) -> tuple[Any, Any]:
    """The segmentation stage's input of a frame: the above-table mask (grid) and the grid depth."""
    from perception.cloud import grid_depth, valid_mask
    from perception.perceive import check_frame
    from perception.segment import object_mask
    from perception.table import find_table

    intr, stride, scfg = frame.intrinsics, config.stride, config.segment
    z = grid_depth(frame.depth, stride)
    valid = valid_mask(z, config.min_depth, config.max_depth)
    table = find_table(z, valid, intr, stride, check_frame(frame), config.table)
    mask, _ = object_mask(z, valid, intr, stride, table.plane.normal, table.plane.offset, scfg)
    return mask, z


def dbscan(r: Run, config: Any, runs: int) -> None:
    """The segment stage and its grid labelling against Open3D DBSCAN on the same points (first frame)."""
    import open3d as o3d

    from perception.cloud import flat_points
    from perception.segment import label_grid

    frame = r.frames[0]
    mask, z = above_table(frame, config)
    pts = flat_points(z, np.flatnonzero(mask), frame.intrinsics, config.stride).astype(np.float64)
    cfg = config.segment
    grid = []
    for _ in range(10):
        t = time.perf_counter()
        k_grid = label_grid(mask, z, cfg.jump_abs, cfg.jump_rel)[1]
        grid.append((time.perf_counter() - t) * 1e3)
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts))
    db = []
    for _ in range(max(1, runs)):
        t = time.perf_counter()
        k_db = int(np.asarray(pcd.cluster_dbscan(eps=0.01, min_points=10)).max() + 1)
        db.append((time.perf_counter() - t) * 1e3)
    t_grid, t_db = statistics.median(grid), min(db)
    stage = [
        s for k, s in enumerate(r.stages["segment"]) if k % len(r.frames) == 0
    ]  # the same frame, every pass
    t_stage = statistics.median(stage)
    print(f"   segmentation of the {len(pts)} above-table points of {frame.name} ({load()}):")
    print(f"     segment stage (median over passes)   {t_stage:9.2f} ms")
    print(f"     grid labelling alone (numba, median) {t_grid:9.2f} ms, {k_grid} components")
    print(f"     Open3D DBSCAN eps 1 cm, 10 points    {t_db:9.2f} ms, {k_db} clusters (best of {len(db)})")
    print(
        f"     -> the segment stage is {t_db / max(t_stage, 1e-6):.0f}x faster than DBSCAN (labelling alone {t_db / max(t_grid, 1e-6):.0f}x)"
    )


def main(argv: list[str] | argparse.Namespace | None = None) -> int:
    """Run the benchmark and print the figures; returns 0."""
    from perception.perceive import PerceptionConfig
    from perception.synthetic import paper_scene, write_dataset
    from perception.warm import warm_up

    args = options(argv)
    warm_up()
    # (validated by PerceptionConfig: a stride < 1 or a negative grid_pixels is refused, naming it)
    config = replace(PerceptionConfig(), stride=int(args.stride))
    if args.grid_pixels is not None:
        config = replace(config, grid_pixels=int(args.grid_pixels))
    tmp = None
    if args.dataset is not None:
        targets = [("dataset", Path(args.dataset))]
    else:
        synthetic = Path(args.synthetic)
        if not (synthetic / "ground_truth.json").exists():  # not bundled here: render it (a few seconds)
            tmp = tempfile.TemporaryDirectory()
            synthetic = write_dataset(Path(tmp.name) / "paper", paper_scene(), frames=3)
        targets = [("synthetic paper scene", synthetic)]
        if Path(args.real).exists():
            targets.append(("real frames", Path(args.real)))
        if SHARED.is_dir():  # the shared real frames (not bundled): every kind, 516x386 to 1280x720
            targets += [
                (f"real frames ({d.name})", d) for d in sorted(SHARED.iterdir()) if (d / "depth").is_dir()
            ]
    try:
        for name, root in targets:
            r = run(name, root, args, config)
            report(r, config.stride)
            if (root / "ground_truth.json").exists():
                quality(r)
            if not args.no_dbscan:
                dbscan(r, config, args.dbscan_runs)
    finally:
        if tmp is not None:
            tmp.cleanup()
    return 0


if __name__ == "__main__":  # (``ppc bench perception`` reports errors through the ppc command)
    try:
        raise SystemExit(main())
    except PPCError as exc:
        print(f"bench_perception: {exc}", file=sys.stderr)
        raise SystemExit(2) from None
