"""``make demo``: the main job on the bundled data, with its figures and recordings in one folder.

1. ``ppc run`` on the bundled real RGB-D dataset: perception and motion as two processes over
   Zenoh on loopback, the LWR4+ reaching a target beside the objects; one Rerun recording and a
   PNG of the result.
2. ``ppc simulate`` on the paper's scenes and the trap scenes (figures and recordings).

Prints a line per job and where everything went."""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

from ppc_data import data_path

SCENES = ["paper_a", "paper_a_insert", "paper_a_retarget", "paper_b", "trap_wall", "trap_cup"]


def _lowest(levels) -> float:
    """Smallest level in a summary's ``min_level`` (a list, or a dict by obstacle id)."""
    values = levels.values() if isinstance(levels, dict) else levels
    return min(v for v in values if v is not None)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m pipeline.demo")
    parser.add_argument("--out", default="out/demo")
    args = parser.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    failures = 0
    dataset = data_path("datasets", "uois-tabletop")
    cmd = [
        sys.executable,
        "-m",
        "pipeline.cli",
        "run",
        str(dataset),
        "--json",
        "--rerun",
        f"save:{out / 'run.rrd'}",
        "--plot",
        str(out / "run.png"),
    ]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    try:
        s = json.loads(proc.stdout)
        print(
            f"{'ppc run ' + dataset.name:18s} reached={s['reached']!s:5s} frames={s['frames']} obstacles/frame={s['obstacles_per_frame']} "
            f"penetrated={s['penetrated']!s:5s} min_level={_lowest(s['min_level']):.3f} latency_ms_median={s['latency_ms_median']:.2f} -> {s['recording']}"
        )
        failures += not (s["reached"] and not s["penetrated"])
    except (json.JSONDecodeError, KeyError):
        print(f"ppc run failed (exit {proc.returncode}):\n{proc.stderr[-2000:]}", file=sys.stderr)
        failures += 1
    for name in SCENES:
        scene = data_path("scenes", f"{name}.json")
        cmd = [
            sys.executable,
            "-m",
            "pipeline.cli",
            "simulate",
            str(scene),
            "--json",
            "--plot",
            str(out / f"{name}.png"),
            "--rerun",
            f"save:{out / name}.rrd",
        ]
        proc = subprocess.run(cmd, capture_output=True, text=True)
        if proc.returncode == 2:
            print(proc.stderr, file=sys.stderr)
            failures += 1
            continue
        s = json.loads(proc.stdout)
        ttr = "never" if s["time_to_reach"] is None else f"{s['time_to_reach']:.1f} s"
        print(
            f"{name:18s} reached={s['reached']!s:5s} time_to_reach={ttr:8s} penetrated={s['penetrated']!s:5s} "
            f"min_level={_lowest(s['min_level']):.3f} escapes={s['escapes']}"
        )
        failures += not (s["reached"] and not s["penetrated"])
    print(f"figures and recordings in {out}/")
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
