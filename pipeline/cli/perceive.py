"""``ppc perceive``: RGB-D dataset -> table slab and superellipsoid obstacles per frame, with the
safety contract's coverage figures (docs/perception.md).

Exit codes: 0 every frame perceived (and, with ``--strict``, no warning); 1 frames skipped (or a
warning under ``--strict``); 2 bad input or a refused configuration (``ppc perceive: <message>``).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from pipeline.cli.options import add_rerun_argument, writable_dir

HELP = "perceive an RGB-D dataset: the table slab and superellipsoid obstacles per frame (base frame)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "dataset",
        help="folder-format or TUM RGB-D directory, a ROS bag (.bag, .mcap, .db3 or a ROS 2 bag folder); "
        "or a colour image with --depth and --camera",
    )
    parser.add_argument(
        "--depth", metavar="PNG", help="single pair: the depth image (DATASET is then its colour image)"
    )
    parser.add_argument("--camera", metavar="JSON", help="single pair: its camera.json")
    parser.add_argument("--json", action="store_true", help="one JSON line per frame on stdout")
    parser.add_argument(
        "--out", metavar="DIR", help="write frames/NNNNNN.json, overlay/NNNNNN.png and summary.json"
    )
    add_rerun_argument(parser)  # the one --rerun of every command (pipeline.cli.options)
    parser.add_argument("--frames", type=int, metavar="N", help="perceive at most N frames (N >= 1)")
    parser.add_argument(
        "--stride", type=int, default=1, help="process every STRIDE-th pixel (>= 1; default 1: every pixel)"
    )
    parser.add_argument(
        "--margin",
        type=float,
        default=0.05,
        help="relative safety margin of the containment (>= 0; default 0.05)",
    )
    parser.add_argument(
        "--max-parts", type=int, default=6, help="superellipsoids per object at most (>= 1; default 6)"
    )
    parser.add_argument(
        "--table-extent",
        choices=("visible", "paper"),
        default="visible",
        help="table slab over the visible table, or the paper's a = b = 3 m",
    )
    parser.add_argument(
        "--workspace",
        type=float,
        nargs=6,
        metavar=("XMIN", "YMIN", "ZMIN", "XMAX", "YMAX", "ZMAX"),
        help="the workspace box in the robot base frame, metres (default: the arm's reach around its base)",
    )
    parser.add_argument(
        "--strict",
        action="store_true",
        help="exit 1 when any frame has a warning (doubtful support, intrinsics, ...)",
    )
    from perception.bag_options import add_bag_arguments  # ROS bags: --color-topic, --depth-topic, ...

    add_bag_arguments(parser)


def _config(args: argparse.Namespace) -> Any:
    """The PerceptionConfig of the options, every value range-checked (ConfigError names it)."""
    from dataclasses import replace

    from motion.validation import integer, number
    from perception.errors import ConfigError
    from perception.perceive import PerceptionConfig
    from perception.workspace import Workspace

    if args.frames is not None:
        integer("--frames", args.frames, ConfigError, minimum=1)
    integer("--stride", args.stride, ConfigError, minimum=1)
    integer("--max-parts", args.max_parts, ConfigError, minimum=1)
    number("--margin", args.margin, ConfigError, minimum=0.0, maximum=1.0)
    workspace = None
    if args.workspace is not None:
        w = [number(f"--workspace[{k}]", v, ConfigError) for k, v in enumerate(args.workspace)]
        workspace = Workspace((w[0], w[1], w[2]), (w[3], w[4], w[5]))
    config = PerceptionConfig(stride=args.stride, workspace=workspace)
    return replace(
        config,
        fit=replace(config.fit, margin=args.margin, max_parts=args.max_parts),
        table=replace(config.table, extent=args.table_extent),
    )


def _outputs(out: Path | None) -> None:
    """Create and check the output folders before any work (exit 2 when they cannot be written)."""
    from perception.errors import ConfigError

    if out is not None:
        writable_dir(out, "--out", ConfigError)
        writable_dir(out / "frames", "--out", ConfigError)
        writable_dir(out / "overlay", "--out", ConfigError)


def _write(out: Path, name: str, text: str) -> None:
    from perception.errors import ConfigError

    try:
        (out / name).write_text(text)
    except OSError as exc:
        raise ConfigError(f"--out {out}: cannot write {name} ({exc.strerror or exc})") from None


def _line(frame: Any, result: Any) -> str:
    cov = result.coverage
    return (
        f"frame {frame.index} ({frame.name}): {'table' if result.table is not None else 'NO support'} + "
        f"{len(result.object_ids)} objects, {len(result.objects)} superellipsoids, "
        f"{result.timings['total']:.1f} ms; workspace {cov.workspace} points: covered {cov.covered}, "
        f"support {cov.support}, robot {cov.robot}, noise {cov.noise}, coverage {cov.coverage:.2%}"
    )


def run(args: argparse.Namespace) -> int:
    """Perceive every frame; see the module docstring for the exit codes."""
    from perception.errors import PerceptionError
    from perception.frames import open_dataset
    from perception.perceive import Perceiver
    from perception.warm import warm_up

    def err(msg: str) -> None:
        print(f"ppc perceive: {msg}", file=sys.stderr, flush=True)

    config = _config(args)  # a ConfigError becomes "ppc perceive: ..." and exit 2 (run_command)
    from perception.bag_options import bag_options

    dataset = open_dataset(args.dataset, depth=args.depth, camera=args.camera, options=bag_options(args))
    out = Path(args.out) if args.out else None
    _outputs(out)
    rec = None
    if args.rerun and args.rerun != "off":
        from pipeline.recording import open_recording

        rec = open_recording(args.rerun, "ppc-perceive")
    warm_up()
    perceiver = Perceiver(config)
    skipped: list[dict[str, Any]] = []
    per_frame: list[dict[str, Any]] = []

    def on_read_error(exc: PerceptionError) -> None:
        err(f"skipped: {exc}")
        skipped.append({"error": str(exc)})

    try:
        for frame in dataset.frames(on_error=on_read_error, limit=args.frames):
            try:
                result = perceiver.perceive(frame)
            except PerceptionError as exc:
                err(f"frame {frame.index} skipped: {exc}")
                skipped.append({"frame": frame.index, "name": frame.name, "error": str(exc)})
                continue
            for w in result.warnings:
                err(f"warning: {w}")
            per_frame.append(_report(args, out, rec, frame, result))
    finally:
        if rec is not None:
            rec.close()
    warned = sum(f["warnings"] > 0 for f in per_frame)
    if out is not None:
        _write(out, "summary.json", json.dumps(_summary(dataset, per_frame, skipped), indent=1) + "\n")
    if not args.json:
        print(
            f"{len(per_frame)} frames perceived, {len(skipped)} skipped, {warned} with warnings", flush=True
        )
    if skipped or not per_frame:
        return 1
    return 1 if args.strict and warned else 0


def _report(args: argparse.Namespace, out: Path | None, rec: Any, frame: Any, result: Any) -> dict[str, Any]:
    """Print, save and record one perceived frame; its row of the summary. The coverage printed
    is recomputed from the obstacles themselves (``verify_coverage``), not the bookkeeping."""
    from perception.result import containment, verify_coverage

    checked = verify_coverage(result)
    record = result.to_dict()
    record["coverage"] = checked.to_dict()
    record["stats"]["object_points_inside"] = containment(result)
    print(json.dumps(record) if args.json else _line(frame, result), flush=True)
    if out is not None:
        _save(out, frame, result, record)
    if rec is not None:
        import pipeline.recording as R

        rec.set_time(frame.stamp)
        R.log_perception(rec, frame, result)
    return {
        "frame": frame.index,
        "name": frame.name,
        "objects": len(result.object_ids),
        "obstacles": len(result.obstacles),
        "support": result.stats["support"],
        "coverage": checked.coverage,
        "workspace_points": checked.workspace,
        "warnings": len(result.warnings),
        "pose_source": result.pose_source,
        "total_ms": result.timings["total"],
    }


def _summary(dataset: Any, per_frame: list[dict[str, Any]], skipped: list[dict[str, Any]]) -> dict[str, Any]:
    """``summary.json``."""
    import numpy as np

    return {
        "dataset": dataset.describe(),
        "frames_perceived": len(per_frame),
        "frames_skipped": len(skipped),
        "frames_with_warnings": sum(f["warnings"] > 0 for f in per_frame),
        "skipped": skipped,
        "frames": per_frame,
        "mean_total_ms": float(np.mean([f["total_ms"] for f in per_frame])) if per_frame else None,
        "min_coverage": min((f["coverage"] for f in per_frame), default=None),
    }


def _save(out: Path, frame: Any, result: Any, record: dict[str, Any]) -> None:
    """``frames/NAME.json`` and ``overlay/NAME.png``."""
    import cv2

    from perception.errors import ConfigError
    from perception.overlay import draw_overlay

    _write(out, f"frames/{frame.name}.json", json.dumps(record, indent=1) + "\n")
    path = out / "overlay" / f"{frame.name}.png"
    if not cv2.imwrite(str(path), cv2.cvtColor(draw_overlay(frame, result), cv2.COLOR_RGB2BGR)):
        raise ConfigError(f"--out {out}: cannot write {path}")
