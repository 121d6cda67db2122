"""``ppc perceive``: RGB-D dataset -> table slab and superellipsoid obstacles per frame."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

HELP = "perceive an RGB-D dataset: the table slab and superellipsoid obstacles per frame (base frame)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "dataset", help="folder-format or TUM RGB-D directory; or a colour image with --depth and --camera"
    )
    parser.add_argument(
        "--depth", metavar="PNG", help="single pair: the depth image (DATASET is then its colour image)"
    )
    parser.add_argument("--camera", metavar="JSON", help="single pair: its camera.json")
    parser.add_argument("--json", action="store_true", help="one JSON line per frame on stdout")
    parser.add_argument(
        "--out", metavar="DIR", help="write frames/NNNNNN.json, overlay/NNNNNN.png and summary.json"
    )
    parser.add_argument(
        "--rerun", metavar="SPEC", help="log to Rerun: save:PATH.rrd (or PATH.rrd), spawn, connect:URL"
    )
    parser.add_argument("--frames", type=int, metavar="N", help="perceive at most N frames")
    parser.add_argument(
        "--stride", type=int, default=1, help="process every STRIDE-th pixel (default 1: full resolution)"
    )
    parser.add_argument(
        "--margin", type=float, default=0.05, help="relative safety margin of the containment (default 0.05)"
    )
    parser.add_argument(
        "--max-parts", type=int, default=4, help="superellipsoids per object at most (default 4)"
    )
    parser.add_argument(
        "--table-extent",
        choices=("visible", "paper"),
        default="visible",
        help="table slab over the visible table, or the paper's a = b = 3 m",
    )


def run(args: argparse.Namespace) -> int:
    from dataclasses import replace

    import numpy as np

    from perception.errors import PerceptionError
    from perception.frames import open_dataset
    from perception.perceive import Perceiver, PerceptionConfig, containment, warm_up

    def err(msg: str) -> None:
        print(f"ppc perceive: {msg}", file=sys.stderr, flush=True)

    try:
        dataset = open_dataset(args.dataset, depth=args.depth, camera=args.camera)
        config = PerceptionConfig(stride=max(1, args.stride))
        config = replace(
            config,
            fit=replace(config.fit, margin=args.margin, max_parts=max(1, args.max_parts)),
            table=replace(config.table, extent=args.table_extent),
        )
    except PerceptionError as exc:
        err(str(exc))
        return 2
    out = Path(args.out) if args.out else None
    if out is not None:
        (out / "frames").mkdir(parents=True, exist_ok=True)
        (out / "overlay").mkdir(parents=True, exist_ok=True)
    rec = None
    if args.rerun:
        import pipeline.recording as R
        from pipeline.recording import RecordingError, open_recording

        try:
            rec = open_recording(args.rerun, "ppc-perceive")
        except RecordingError as exc:
            err(str(exc))
            return 2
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
            record = result.to_dict()
            inside = containment(result)
            record["stats"]["observed_inside"] = inside
            if args.json:
                print(json.dumps(record), flush=True)
            else:
                print(
                    f"frame {frame.index} ({frame.name}): table + {len(result.object_ids)} objects, "
                    f"{len(result.objects)} superellipsoids, {result.timings['total']:.1f} ms, "
                    f"observed points inside: {inside:.2%}",
                    flush=True,
                )
            if out is not None:
                import cv2

                from perception.overlay import draw_overlay

                (out / "frames" / f"{frame.name}.json").write_text(json.dumps(record, indent=1) + "\n")
                cv2.imwrite(
                    str(out / "overlay" / f"{frame.name}.png"),
                    cv2.cvtColor(draw_overlay(frame, result), cv2.COLOR_RGB2BGR),
                )
            if rec is not None:
                rec.set_time(frame.stamp)
                R.log_perception(rec, frame, result)
            per_frame.append(
                {
                    "frame": frame.index,
                    "name": frame.name,
                    "objects": len(result.object_ids),
                    "obstacles": len(result.obstacles),
                    "observed_inside": inside,
                    "pose_source": result.pose_source,
                    "total_ms": result.timings["total"],
                }
            )
    finally:
        if rec is not None:
            rec.close()
    summary = {
        "dataset": dataset.describe(),
        "frames_perceived": len(per_frame),
        "frames_skipped": len(skipped),
        "skipped": skipped,
        "frames": per_frame,
        "mean_total_ms": float(np.mean([f["total_ms"] for f in per_frame])) if per_frame else None,
        "min_observed_inside": min((f["observed_inside"] for f in per_frame), default=None),
    }
    if out is not None:
        (out / "summary.json").write_text(json.dumps(summary, indent=1) + "\n")
    if not args.json:
        print(f"{len(per_frame)} frames perceived, {len(skipped)} skipped", flush=True)
    return 0 if per_frame else 1
