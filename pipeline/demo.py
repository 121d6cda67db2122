"""``make demo``: the main job on the bundled data, with its figures and recordings in one folder.

1. ``ppc run`` on the bundled real RGB-D dataset (its first frame): perception and motion as two
   processes over Zenoh on loopback, the LWR4+ reaching down between the real objects, behind the
   tallest box from where it starts (the straight line runs through that box, so the avoidance
   shows); one Rerun recording (with its viewer layout) and a PNG of the run.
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
# base frame, m: on the table between the box in front of the arm (obj6 of frame 0) and the can
# beside it (obj12); the straight line from the start crosses the box (level 0.56 along it)
RUN_FRAMES = "0"
RUN_TARGET = ("0.25", "-0.36", "0.07")


def _lowest(levels) -> float:
    """Smallest level in a summary's ``min_level`` (a list, or a dict by obstacle id)."""
    values = levels.values() if isinstance(levels, dict) else levels
    return min(v for v in values if v is not None)


def ppc(*args: str) -> subprocess.CompletedProcess[str]:
    """A ``ppc`` command run with this interpreter, its output captured."""
    return subprocess.run([sys.executable, "-m", "pipeline.cli", *args], capture_output=True, text=True)


def run_job(out: Path) -> bool:
    """``ppc run`` on the bundled real frame; True when reached without penetration."""
    dataset = data_path("datasets", "uois-tabletop")
    proc = ppc("run", str(dataset), "--frames", RUN_FRAMES, "--target", *RUN_TARGET, "--json",
               "--rerun", f"save:{out / 'run.rrd'}", "--plot", str(out / "run.png"))  # fmt: skip
    try:
        s = json.loads(proc.stdout)
        print(
            f"{'ppc run ' + dataset.name:18s} reached={s['reached']!s:5s} frames={s['frames']} obstacles/frame={s['obstacles_per_frame']} "
            f"final_distance={s['final_distance'] * 1000:.1f} mm penetrated={s['penetrated']!s:5s} min_level={_lowest(s['min_level']):.3f} "
            f"latency_median={s['latency_ms_median']:.2f} ms -> {s['recording']}"
        )
        return bool(s["reached"] and not s["penetrated"])
    except (json.JSONDecodeError, KeyError, TypeError, ValueError):
        print(f"ppc run failed (exit {proc.returncode}):\n{proc.stderr[-2000:]}", file=sys.stderr)
        return False


def simulate_job(out: Path, name: str) -> bool:
    """``ppc simulate`` on one bundled scene; True when reached without penetration."""
    scene = data_path("scenes", f"{name}.json")
    proc = ppc(
        "simulate",
        str(scene),
        "--json",
        "--plot",
        str(out / f"{name}.png"),
        "--rerun",
        f"save:{out / name}.rrd",
    )
    try:
        s = json.loads(proc.stdout)
    except json.JSONDecodeError:
        print(f"ppc simulate {name} failed (exit {proc.returncode}):\n{proc.stderr[-2000:]}", file=sys.stderr)
        return False
    ttr = "never" if s["time_to_reach"] is None else f"{s['time_to_reach']:.1f} s"
    print(
        f"{name:18s} reached={s['reached']!s:5s} time_to_reach={ttr:8s} penetrated={s['penetrated']!s:5s} "
        f"min_level={_lowest(s['min_level']):.3f} path_length={s['path_length']:.3f} m escapes={s['escapes']}"
    )
    return bool(s["reached"] and not s["penetrated"])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m pipeline.demo")
    parser.add_argument("--out", default="out/demo")
    args = parser.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    failures = 0 if run_job(out) else 1
    failures += sum(not simulate_job(out, name) for name in SCENES)
    print(f"figures and recordings in {out}/ (open a recording with: rerun {out / 'run.rrd'})")
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
