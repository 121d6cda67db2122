"""What every node process shares: its command-line options, stopping on signals, its summary."""

from __future__ import annotations

import argparse
import json
import signal
import sys
import threading
from typing import Any

from pipeline.bus import add_bus_arguments
from pipeline.cli.options import add_rerun_argument


def add_node_arguments(parser: argparse.ArgumentParser) -> None:
    """--epoch, --rerun, --recording-id, --summary, --json and the Zenoh options."""
    parser.add_argument(
        "--epoch", type=float, help="Unix time of t = 0 in the recording (shared by the processes of a run)"
    )
    add_rerun_argument(parser)  # the one --rerun of every command (pipeline.cli.options)
    parser.add_argument("--recording-id", help="Rerun recording id (the processes of one run share it)")
    parser.add_argument("--summary", metavar="FILE", help="write the summary JSON here")
    parser.add_argument("--json", action="store_true", help="print the summary as one JSON object on stdout")
    add_bus_arguments(parser)


def stop_on_signals() -> threading.Event:
    """An event set by SIGINT or SIGTERM: the node finishes its cycle, closes its session and exits."""
    stop = threading.Event()
    signal.signal(signal.SIGINT, lambda s, f: stop.set())
    signal.signal(signal.SIGTERM, lambda s, f: stop.set())
    return stop


def write_summary(args: argparse.Namespace, summary: dict[str, Any], line: str) -> None:
    """The summary to --summary FILE, as JSON on stdout with --json, else ``line`` on stderr."""
    if args.summary:
        with open(args.summary, "w") as f:
            json.dump(summary, f, indent=2)
    if args.json:
        print(json.dumps(summary))
    else:
        print(line, file=sys.stderr)
