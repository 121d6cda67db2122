"""``ppc run``: perception and motion as two processes over Zenoh on loopback, one summary."""

from __future__ import annotations

import argparse

HELP = "run perception and motion as two processes over Zenoh on a dataset; print a summary"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from pipeline.nodes.launch import DEFAULT_TARGET

    parser.add_argument("dataset", help="recorded RGB-D dataset (folder format or TUM RGB-D)")
    parser.add_argument(
        "--target",
        type=float,
        nargs=3,
        metavar=("X", "Y", "Z"),
        default=DEFAULT_TARGET,
        help="target of the end effector, m, robot base frame (default: %(default)s)",
    )
    parser.add_argument("--frames", metavar="SPEC", help="frames to replay: N, A:B or A,B,C (default: all)")
    parser.add_argument(
        "--rate", type=float, help="replay rate, frames per second (default: recorded stamps)"
    )
    parser.add_argument("--loop", action="store_true", help="replay the frames in a loop")
    parser.add_argument(
        "--no-linger",
        action="store_true",
        help="end when the data ends (default: the last frame's obstacles stay until the motion ends)",
    )
    parser.add_argument(
        "--timeout", type=float, default=60.0, help="give up after this many seconds of motion (default: 60)"
    )
    parser.add_argument(
        "--hold-timeout",
        type=float,
        default=1.0,
        help="motion holds when no obstacle set arrives for this long, s",
    )
    parser.add_argument(
        "--robot-pose",
        type=float,
        nargs=3,
        metavar=("X", "Y", "YAW"),
        help="for datasets without a camera pose: robot base in the table frame, m and deg (default: 0 -0.45 90)",
    )
    parser.add_argument("--prefix", default="ppc", help="key expression prefix (default: ppc)")
    parser.add_argument(
        "--rerun", default="off", help="save:PATH.rrd | spawn | connect:URL | off (default: off)"
    )
    parser.add_argument(
        "--plot", metavar="PNG", help="write a figure of the end-effector path among the obstacles"
    )
    parser.add_argument("--workdir", metavar="DIR", help="keep the nodes' logs and summaries here")
    parser.add_argument("--json", action="store_true", help="print the summary as one JSON object on stdout")


def run(args: argparse.Namespace) -> int:
    import json
    import sys

    from pipeline.nodes.launch import LaunchError, RunOptions, format_run_summary, run_pipeline
    from pipeline.recording import RecordingError

    opts = RunOptions(
        dataset=args.dataset, target=tuple(args.target), frames=args.frames, rate=args.rate, loop=args.loop,
        linger=not args.no_linger, timeout=args.timeout, rerun=args.rerun, prefix=args.prefix,
        robot_pose=tuple(args.robot_pose) if args.robot_pose else None, hold_timeout=args.hold_timeout,
        plot=args.plot, workdir=args.workdir,
    )  # fmt: skip
    try:
        summary = run_pipeline(opts)
    except (LaunchError, RecordingError) as exc:
        print(f"ppc run: {exc}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(summary))
    else:
        print(format_run_summary(summary))
    codes = summary["exit_codes"]
    return 0 if all(c in (0, -2, 130) for c in codes.values()) else 1
