"""``ppc perception-node``: RGB-D frames -> superellipsoid obstacle sets on Zenoh."""

from __future__ import annotations

import argparse

HELP = "run the perception node: replay a dataset or perceive live RGB-D frames, publish obstacle sets"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from pipeline.nodes.process import add_node_arguments

    src = parser.add_mutually_exclusive_group(required=True)
    src.add_argument(
        "--dataset", metavar="PATH", help="recorded dataset (folder format, TUM RGB-D or a ROS bag)"
    )
    src.add_argument(
        "--rgbd-key", metavar="KEY", help="live frames on this key expression (e.g. ppc/rgbd/**)"
    )
    parser.add_argument(
        "--rate", type=float, help="replay rate, frames per second (default: the recorded stamps)"
    )
    parser.add_argument("--frames", metavar="SPEC", help="frames to replay: N, A:B or A,B,C (default: all)")
    parser.add_argument("--loop", action="store_true", help="replay the frames again and again")
    parser.add_argument(
        "--linger",
        type=float,
        default=float("inf"),  # started by hand, the motion node keeps its obstacles (issue 12)
        help="after the data ends, keep publishing the last set for this long, s (default: inf, until stopped)",
    )
    parser.add_argument(
        "--robot-pose",
        type=float,
        nargs=3,
        metavar=("X", "Y", "YAW"),
        default=(0.0, -0.45, 90.0),
        help="for frames without a camera pose: robot base in the table frame, m and deg (default: 0 -0.45 90)",
    )
    parser.add_argument("--table-gain", type=float, default=0.01, help="kh of the table slab (default: 0.01)")
    parser.add_argument("--object-gain", type=float, default=0.1, help="kh of the objects (default: 0.1)")
    parser.add_argument("--eta", type=float, default=0.1, help="eta of every obstacle (default: 0.1)")
    parser.add_argument("--stride", type=int, default=1, help="process every STRIDE-th pixel (default: 1)")
    from pipeline.cli.self_filter_options import add_self_filter_arguments

    g = add_self_filter_arguments(parser)
    g.add_argument(
        "--joints",
        default="auto",
        choices=("auto", "joint_state", "state", "none"),
        help="live joint positions of frames without their own: the driver's joint_state, the motion "
        "node's state, or auto (joint_state, else state; default)",
    )
    g.add_argument(
        "--joint-max-age",
        type=float,
        default=0.1,
        help="a joint sample farther than this from a frame's stamp is not used, s (default: 0.1)",
    )
    from perception.bag_options import add_bag_arguments  # ROS bags: --color-topic, --depth-topic, ...

    add_bag_arguments(parser)
    add_node_arguments(parser)


# long: option checks then the node start, in order
def run(args: argparse.Namespace) -> int:
    import math
    import sys

    from perception.bag_options import bag_options
    from perception.errors import PerceptionError
    from pipeline.bus import BusError, bus_from_args
    from pipeline.cli.self_filter_options import self_filter_config
    from pipeline.errors import NodeError
    from pipeline.nodes.perception_node import PerceptionNode, PerceptionNodeConfig
    from pipeline.nodes.process import stop_on_signals, write_summary
    from pipeline.protocol import ProtocolError
    from pipeline.recording import RecordingError, open_recording

    def err(msg: str) -> int:
        print(f"ppc perception-node: {msg}", file=sys.stderr, flush=True)
        return 2

    if args.rate is not None and not args.rate > 0:
        return err("--rate must be > 0")
    if not math.isfinite(args.joint_max_age) or not args.joint_max_age > 0:
        return err(f"--joint-max-age must be a number of seconds > 0, got {args.joint_max_age}")
    try:
        filter_config = self_filter_config(args, tuple(args.robot_pose))
    except PerceptionError as exc:
        return err(str(exc))
    config = PerceptionNodeConfig(
        dataset=args.dataset, rgbd_key=args.rgbd_key, rate=args.rate, frames=args.frames, loop=args.loop,
        linger=args.linger, robot_pose=tuple(args.robot_pose), table_gain=args.table_gain,
        object_gain=args.object_gain, eta=args.eta, stride=args.stride, epoch=args.epoch,
        self_filter=filter_config, joints=args.joints, joint_max_age=args.joint_max_age, bag=bag_options(args),
    )  # fmt: skip
    stop = stop_on_signals()
    try:
        bus = bus_from_args(args, "perception", alive=False)  # the node declares it when ready
    except (BusError, ProtocolError) as exc:
        return err(str(exc))
    try:
        recording = open_recording(args.rerun, recording_id=args.recording_id)
    except RecordingError as exc:
        bus.close()
        return err(str(exc))
    code = 0
    node = None
    try:
        from perception.warm import warm_up

        warm_up()  # compile the numba kernels before the first frame is due
        node = PerceptionNode(bus, recording, config)
        node.start()  # subscribers and queryables, then the liveliness token
        print(f"ppc perception-node: publishing on {bus.keys.obstacles}", file=sys.stderr, flush=True)
        if config.dataset:
            node.run_dataset(stop)
        else:
            node.run_live(stop)
    except (NodeError, PerceptionError) as exc:
        code = err(str(exc))
    finally:
        recording.close()
        bus.close()
    if node is not None:
        summary = node.summary()
        write_summary(
            args,
            summary,
            f"ppc perception-node: {summary['published']} obstacle sets from {summary['frames']} frames",
        )
    return code
