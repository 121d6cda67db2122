"""``ppc inspect FILE.rrd``: what a recording holds, read from the file itself."""

from __future__ import annotations

import argparse

HELP = (
    "summarise a Rerun recording: entities, frames, time span, obstacles per frame, final position, reached"
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("recording", help="a .rrd file written with --rerun save:PATH.rrd")
    parser.add_argument("--json", action="store_true", help="print the summary as one JSON object")


def run(args: argparse.Namespace) -> int:
    import json
    import sys

    from pipeline.recording import RecordingError, format_summary, summarize_recording

    try:
        summary = summarize_recording(args.recording)
    except RecordingError as exc:
        print(f"ppc inspect: {exc}", file=sys.stderr)
        return 2
    print(json.dumps(summary.to_dict()) if args.json else format_summary(summary))
    return 0
