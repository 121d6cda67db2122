"""Perceiving a dataset: the bundled real RGB-D frames (``uois-tabletop``, six tabletop frames)
turned into the table as an m = 2 slab plus superellipsoids enclosing every object seen above it,
in the robot base frame, with ids kept stable across frames.

Run from anywhere: ``python examples/perceive_dataset.py [DATASET]`` (a folder-format or TUM
directory; default: the bundled one). Prints one line per frame: its name, the number of
obstacles (the table plus every object part), of distinct objects, and the time the frame took.
A frame that cannot be read or perceived is reported on stderr and skipped (exit code 1); exit
code 2 when the dataset itself is refused.
"""

from __future__ import annotations

import sys

from motion import PPCError
from perception import Perceiver, open_dataset
from ppc_data import data_path


def main(argv: list[str]) -> int:
    try:
        dataset = open_dataset(argv[0] if argv else data_path("datasets", "uois-tabletop"))
    except PPCError as exc:  # the message names the path at fault
        print(f"perceive_dataset: {exc}", file=sys.stderr)
        return 2
    print(dataset.describe())
    perceiver = Perceiver()
    skipped: list[str] = []

    def skip(exc: PPCError) -> None:
        print(f"perceive_dataset: skipped: {exc}", file=sys.stderr)
        skipped.append(str(exc))

    frames = 0
    for frame in dataset.frames(on_error=skip):
        try:
            result = perceiver.perceive(frame)
        except PPCError as exc:  # e.g. no table in view: report the frame and go on
            skip(exc)
            continue
        frames += 1
        print(
            f"frame {result.name}: obstacles {len(result.obstacles)} "
            f"(table + {len(result.objects)} parts of {len(result.object_ids)} objects), "
            f"{result.timings['total']:.1f} ms"
        )
    print(f"frames: {frames}, skipped: {len(skipped)}")
    return 0 if frames and not skipped else 1


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
