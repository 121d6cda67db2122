"""``ppc inspect FILE.rrd``: what a recording holds, read from the file itself."""

from __future__ import annotations

import argparse

HELP = (
    "summarise a Rerun recording: entities, frames, time span, obstacles per frame, final position, "
    "reached, viewer layout"
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("recording", help="a .rrd file written with --rerun save:PATH.rrd")
    parser.add_argument("--json", action="store_true", help="print the summary as one JSON object")


def run(args: argparse.Namespace) -> int:
    import json

    from pipeline.recording import format_summary, read_blueprint, summarize_recording

    summary = summarize_recording(args.recording)
    views = read_blueprint(args.recording)
    if args.json:
        print(json.dumps(summary.to_dict() | {"layout": views}))
    else:
        print(format_summary(summary))
        names = (
            ", ".join(f"{name} ({v['class']})" for name, v in views.items()) or "none (Rerun's automatic one)"
        )
        print(f"viewer layout: {names}")
    return 0
