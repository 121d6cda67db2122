"""``ppc run``: perception and motion as two processes over Zenoh on loopback, one summary.

Exit codes: 0 the target was reached without penetration; 1 the run ended otherwise (not reached:
frames all bad, target inside an obstacle, timeout); 2 bad input or refused configuration (a
missing dataset, a non-finite target, an unwritable output, an object id that is not seen).
"""

from __future__ import annotations

import argparse

from pipeline.cli.options import add_rerun_argument, fail

HELP = "run perception and motion as two processes over Zenoh on a dataset; print a summary"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from pipeline.nodes.launch import DEFAULT_TARGET
    from pipeline.nodes.targets import DEFAULT_HEIGHT

    parser.add_argument("dataset", help="recorded RGB-D dataset (folder format, TUM RGB-D or a ROS bag)")
    where = parser.add_mutually_exclusive_group()
    where.add_argument(
        "--target", type=float, nargs=3, metavar=("X", "Y", "Z"), default=DEFAULT_TARGET,
        help="target of the end effector, m, robot base frame (default: %(default)s)",
    )  # fmt: skip
    where.add_argument(
        "--target-above", nargs="+", metavar=("ID", "HEIGHT"),
        help=f"target HEIGHT m (default {DEFAULT_HEIGHT}) above the seen object ID (e.g. obj2), "
        "resolved on the live obstacle set",
    )  # fmt: skip
    where.add_argument(
        "--target-near", type=float, nargs=3, metavar=("X", "Y", "Z"),
        help="target above the seen object nearest to this point (m, base frame); see --target-height",
    )  # fmt: skip
    parser.add_argument(
        "--target-height", type=float, default=DEFAULT_HEIGHT,
        help="with --target-near: height above the object's top, m (default: %(default)s)",
    )  # fmt: skip
    parser.add_argument("--frames", metavar="SPEC", help="frames to replay: N, A:B or A,B,C (default: all)")
    parser.add_argument(
        "--rate", type=float, help="replay rate, frames per second (default: recorded stamps)"
    )
    parser.add_argument("--loop", action="store_true", help="replay the frames in a loop")
    parser.add_argument(
        "--no-linger", action="store_true",
        help="end when the data ends (default: the last frame's obstacles stay until the motion ends)",
    )  # fmt: skip
    parser.add_argument(
        "--timeout", type=float, default=60.0, help="give up after this many seconds of motion (default: %(default)s)"
    )  # fmt: skip
    parser.add_argument(
        "--hold-timeout", type=float, default=1.0,
        help="motion holds when no obstacle set arrives for this long, s (default: %(default)s)",
    )  # fmt: skip
    parser.add_argument(
        "--robot-pose", type=float, nargs=3, metavar=("X", "Y", "YAW"),
        help="for datasets without a camera pose: robot base in the table frame, m and deg (default: 0 -0.45 90)",
    )  # fmt: skip
    parser.add_argument("--prefix", default="ppc", help="key expression prefix (default: %(default)s)")
    add_rerun_argument(parser)
    parser.add_argument(
        "--plot", metavar="PNG", help="write a figure of the run: 3-D path coloured by clearance, clearance over time"
    )  # fmt: skip
    parser.add_argument("--workdir", metavar="DIR", help="keep the nodes' logs and summaries here")
    parser.add_argument(  # (H8) forwarded to ppc motion-node
        "--avoid", choices=("arm", "tool"), default="arm", help="what avoids: every link (default) or the tool"
    )  # fmt: skip
    parser.add_argument(
        "--json", action="store_true", help="print the summary as one JSON object on stdout (no progress line)"
    )  # fmt: skip
    from perception.bag_options import add_bag_arguments  # ROS bags: --color-topic, --depth-topic, ...

    add_bag_arguments(parser)


def target_above(values: list[str] | None) -> tuple[str, float] | None:
    """``--target-above ID [HEIGHT]`` -> (id, height m)."""
    from pipeline.errors import LaunchError
    from pipeline.nodes.targets import DEFAULT_HEIGHT

    if values is None:
        return None
    if len(values) > 2:
        raise LaunchError(f"--target-above {' '.join(values)}: expected ID [HEIGHT]")
    try:
        return values[0], float(values[1]) if len(values) == 2 else DEFAULT_HEIGHT
    except ValueError:
        raise LaunchError(f"--target-above {' '.join(values)}: HEIGHT must be a number of metres") from None


def run(args: argparse.Namespace) -> int:
    import json

    from perception.bag_options import bag_argv, bag_options
    from pipeline.nodes.launch import RunOptions, exit_code, format_run_summary, run_pipeline

    opts = RunOptions(
        dataset=args.dataset, target=tuple(args.target), frames=args.frames, rate=args.rate, loop=args.loop,
        linger=not args.no_linger, timeout=args.timeout, rerun=args.rerun, prefix=args.prefix,
        robot_pose=tuple(args.robot_pose) if args.robot_pose else None, hold_timeout=args.hold_timeout,
        plot=args.plot, workdir=args.workdir, target_above=target_above(args.target_above),
        target_near=tuple(args.target_near) if args.target_near else None, target_height=args.target_height,
        progress=not args.json, perception_args=bag_argv(bag_options(args)), motion_args=["--avoid", args.avoid],
    )  # fmt: skip

    def show(summary: dict) -> None:
        print(json.dumps(summary) if args.json else format_run_summary(summary), flush=True)

    summary = run_pipeline(opts, on_summary=show)
    if summary.get("error"):
        return fail("run", summary["error"])
    return exit_code(summary)
