"""``ppc camera-node``: a RealSense camera (or a librealsense recording) -> RGB-D frames on Zenoh."""

from __future__ import annotations

import argparse

HELP = "publish a RealSense camera's frames (depth aligned to colour) on <prefix>/rgbd/<camera>"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from pipeline.nodes.process import add_node_arguments

    parser.add_argument("--realsense", action="store_true", help="an Intel RealSense camera (pyrealsense2)")
    parser.add_argument("--serial", metavar="S", help="the camera's serial number (default: the first one)")
    parser.add_argument("--playback", metavar="FILE.bag", help="play a librealsense recording as if live")
    parser.add_argument("--loop", action="store_true", help="with --playback: play it again and again")
    parser.add_argument(
        "--camera", metavar="NAME", help="key name: <prefix>/rgbd/NAME (default: realsense-SERIAL)"
    )
    parser.add_argument("--size", type=int, nargs=2, default=(640, 480), metavar=("W", "H"),
                        help="live stream size, pixels (default: 640 480)")  # fmt: skip
    parser.add_argument("--fps", type=int, default=30, help="live frame rate, Hz (default: 30)")
    parser.add_argument("--camera-pose", type=float, nargs=7, metavar=("X", "Y", "Z", "QW", "QX", "QY", "QZ"),
                        help="camera pose in the robot base frame: m, quaternion camera -> base")  # fmt: skip
    parser.add_argument(
        "--calibration", metavar="JSON", help='file with the camera pose: {"T_base_camera": 4x4}'
    )
    parser.add_argument("--max-frames", type=int, metavar="N", help="stop after N frames")
    parser.add_argument("--wait-subscriber", type=float, default=10.0, metavar="S",
                        help="with --playback: wait this long for a subscriber before playing (default: 10)")  # fmt: skip
    add_node_arguments(parser)


def run(args: argparse.Namespace) -> int:
    import sys

    from pipeline.bus import BusError, bus_from_args
    from pipeline.errors import NodeError
    from pipeline.nodes.camera_node import (
        CameraNode,
        CameraNodeConfig,
        RealSense,
        pose_from_args,
        realsense_sdk,
    )
    from pipeline.nodes.process import stop_on_signals, write_summary
    from pipeline.protocol import ProtocolError

    def err(msg: object) -> int:
        print(f"ppc camera-node: {msg}", file=sys.stderr, flush=True)
        return 2

    if not args.realsense:
        return err("choose a camera: --realsense (the only kind supported)")
    if args.camera_pose is not None and args.calibration is not None:
        return err("--camera-pose and --calibration: give one of them")
    try:
        config = CameraNodeConfig(
            serial=args.serial, playback=args.playback, loop=args.loop, camera=args.camera, width=args.size[0],
            height=args.size[1], fps=args.fps, T_base_camera=pose_from_args(args.camera_pose, args.calibration),
            max_frames=args.max_frames, wait_subscriber=args.wait_subscriber,
        )  # fmt: skip
        rs = realsense_sdk()
        camera = RealSense(rs, config)
    except NodeError as exc:
        return err(exc)
    stop = stop_on_signals()
    try:
        bus = bus_from_args(args, "camera")
    except (BusError, ProtocolError) as exc:
        camera.close()
        return err(exc)
    try:
        node = CameraNode(bus, camera, config)
        print(f"ppc camera-node: publishing on {node.key}", file=sys.stderr, flush=True)
        node.run(stop)
    except ProtocolError as exc:
        return err(exc)
    finally:
        camera.close()
        bus.close()
    summary = node.summary()
    write_summary(args, summary, f"ppc camera-node: {summary['published']} frames on {summary['key']}, "
                  f"{summary['dropped_frames']} dropped")  # fmt: skip
    return 0 if node.published else 1
