"""A scene on the arm: the paper's scene A run on the KUKA LWR4+ (Pinocchio model from the
bundled URDF, closed-loop inverse kinematics holding the start orientation, 1 ms cycle).

Run from anywhere: ``python examples/scene_on_the_arm.py [SCENE.json]`` (default: the bundled
``paper_a_robot.json``). Prints the run's summary, one ``key: value`` line each; ``min_level``
is per obstacle (above 1 is outside) and ``min_link_clearance`` (m) is a certified lower bound
of every link's distance to every obstacle. Exit code 0 when the target was reached without
penetration, 1 when it ran but did not, 2 when the scene was refused.
"""

from __future__ import annotations

import json
import sys

from motion import PPCError
from motion.scenes import load_scene, simulate
from ppc_data import data_path


def main(argv: list[str]) -> int:
    path = argv[0] if argv else data_path("scenes", "paper_a_robot.json")
    try:
        result = simulate(load_scene(path))
    except PPCError as exc:  # a refused scene: its message names the file and field
        print(f"scene_on_the_arm: {exc}", file=sys.stderr)
        return 2
    for key, value in result.summary.items():
        print(f"{key}: {json.dumps(value)}")
    return 0 if result.summary["reached"] and not result.summary["penetrated"] else 1


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
