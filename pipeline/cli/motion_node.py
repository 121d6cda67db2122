"""``ppc motion-node``: the PPC generator + CLIK at 1 kHz on the LWR4+, every moving link avoiding
(``--avoid arm``, the default) or the tool point only (``--avoid tool``), over Zenoh."""

from __future__ import annotations

import argparse

HELP = "run the motion node: PPC generator + whole-arm avoidance + CLIK at 1 kHz, over Zenoh"


# long: argument declarations only
def add_arguments(parser: argparse.ArgumentParser) -> None:
    from pipeline.nodes.process import add_node_arguments

    parser.add_argument(
        "--robot", default="lwr4plus", help="robot model name or URDF path (default: lwr4plus)"
    )
    parser.add_argument(
        "--start-joints-deg",
        type=float,
        nargs="+",
        metavar="DEG",
        help="start configuration (default: 0 -20 0 90 0 -70 0)",
    )
    parser.add_argument(
        "--target",
        type=float,
        nargs=3,
        metavar=("X", "Y", "Z"),
        help="target (m, base frame); else wait for <prefix>/target",
    )
    parser.add_argument("--rate", type=float, default=1000.0, help="control rate, Hz (default: 1000)")
    parser.add_argument(
        "--alpha", type=float, default=10.5, help="damping of the dynamics, 1/s (default: 10.5)"
    )
    parser.add_argument(
        "--beta", type=float, default=4.0, help="stiffness of the dynamics, 1/s^2 (default: 4)"
    )
    parser.add_argument(
        "--hold-timeout",
        type=float,
        default=1.0,
        help="hold when no obstacle set arrives for this long, s (0: never; default: 1)",
    )
    parser.add_argument(
        "--no-wait", action="store_true", help="move without waiting for a first obstacle set"
    )
    parser.add_argument(
        "--move-tolerance",
        type=float,
        default=0.002,
        help="obstacle changes below this (m) are noise (default: 0.002)",
    )
    parser.add_argument(
        "--external",
        action="store_true",
        help="drive a robot: read <prefix>/joint_state, publish <prefix>/joint_command",
    )
    parser.add_argument(
        "--joint-state-timeout",
        type=float,
        default=0.1,
        help="with --external: hold when the joint state is older, s",
    )
    parser.add_argument(
        "--max-set-age",
        type=float,
        default=0.5,
        help="obstacle sets older than this (by stamp, else sent) are not applied, s (default: 0.5)",
    )
    parser.add_argument(
        "--max-command-gap",
        type=float,
        default=0.05,
        help="with --external: hold when a measured joint is further than this from its command, rad",
    )
    parser.add_argument(
        "--avoid",
        choices=("arm", "tool"),  # motion_config.AVOID_MODES (not imported here: it loads the robot stack)
        default="arm",
        help="what avoids obstacles: every moving link of the arm (default) or the tool point only",
    )
    parser.add_argument(
        "--state-rate", type=float, default=20.0, help="state messages per second (default: 20)"
    )
    parser.add_argument("--duration", type=float, help="stop after this many seconds")
    parser.add_argument("--exit-when-reached", action="store_true", help="stop once the target is reached")
    parser.add_argument(
        "--no-realtime", action="store_true", help="do not try SCHED_FIFO for the control loop"
    )
    parser.add_argument(
        "--no-keep-awake", action="store_true",
        help="let the CPUs idle between control cycles (by default an idle-priority poller per CPU "
        "keeps them running: a halted virtual CPU wakes late and cache-cold)",
    )  # fmt: skip
    parser.add_argument(
        "--no-recover", action="store_true", help="do not ask for the latest obstacle set at start"
    )
    add_node_arguments(parser)


# long: option checks then the node start, in order
def run(args: argparse.Namespace) -> int:
    import sys

    from motion.generator import Dynamics
    from pipeline.bus import BusError, bus_from_args
    from pipeline.errors import NodeError
    from pipeline.nodes.motion_config import DEFAULT_START_DEG, MotionNodeConfig
    from pipeline.nodes.motion_run import run_motion_node
    from pipeline.nodes.process import stop_on_signals, write_summary
    from pipeline.protocol import ProtocolError
    from pipeline.recording import RecordingError, open_recording

    try:
        config = MotionNodeConfig(
            robot=args.robot,
            start_joints_deg=tuple(args.start_joints_deg) if args.start_joints_deg else DEFAULT_START_DEG,
            target=tuple(args.target) if args.target else None,
            rate=args.rate,
            dynamics=Dynamics(args.alpha, args.beta),
            hold_timeout=args.hold_timeout,
            wait_for_obstacles=not args.no_wait,
            move_tolerance=args.move_tolerance,
            external=args.external,
            joint_state_timeout=args.joint_state_timeout,
            max_set_age=args.max_set_age,
            max_command_gap=args.max_command_gap,
            avoid=args.avoid,
            state_rate=args.state_rate,
            duration=args.duration,
            exit_when_reached=args.exit_when_reached,
            epoch=args.epoch,
            recover=not args.no_recover,
            realtime=not args.no_realtime,
            keep_awake=not args.no_keep_awake,
        )
        bus = bus_from_args(args, "motion", alive=False)
    except (NodeError, BusError, ProtocolError, ValueError) as exc:
        print(f"ppc motion-node: {exc}", file=sys.stderr)
        return 2
    stop = stop_on_signals()
    try:
        recording = open_recording(args.rerun, recording_id=args.recording_id)
    except RecordingError as exc:
        bus.close()
        print(f"ppc motion-node: {exc}", file=sys.stderr)
        return 2
    try:
        print(
            f"ppc motion-node: running at {args.rate:g} Hz, prefix {bus.keys.prefix}",
            file=sys.stderr,
            flush=True,
        )
        summary = run_motion_node(bus, recording, config, stop)
    except NodeError as exc:
        print(f"ppc motion-node: {exc}", file=sys.stderr)
        return 2
    finally:
        recording.close()
        bus.close()
    write_summary(
        args,
        summary,
        f"ppc motion-node: {summary['status']}, distance {summary['final_distance']}, "
        f"{summary['obstacle_sets_applied']} obstacle sets, {summary['rejected_messages']} rejected, "
        f"missed {summary['missed_deadlines']}/{summary['cycles']} deadlines",
    )
    return 0
