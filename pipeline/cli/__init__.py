"""The ``ppc`` command: one sub-command per module in ``pipeline.cli``.

Each command module defines ``HELP`` (one line), ``add_arguments(parser)`` and ``run(args) -> int``
(the exit code). Errors become ``ppc <command>: <message>`` and exit 2 in one place,
:func:`pipeline.cli.options.run_command`. Command modules import their heavy dependencies inside ``run`` so that ``ppc --help``
and every other command start quickly.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from pipeline.cli.options import run_command

__all__ = ["COMMANDS", "build_parser", "main"]

# sub-command name -> module under pipeline.cli
COMMANDS = {
    "simulate": "simulate",
    "perceive": "perceive",
    "run": "run",
    "perception-node": "perception_node",
    "motion-node": "motion_node",
    "camera-node": "camera_node",
    "inspect": "inspect",
    "compare": "compare",
    "bench": "bench",
}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="ppc", description="Perception to prescribed-performance obstacle avoidance."
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name, module_name in COMMANDS.items():
        try:
            module = importlib.import_module(f"pipeline.cli.{module_name}")
        except ModuleNotFoundError as exc:
            if exc.name != f"pipeline.cli.{module_name}":
                raise
            continue  # command not built yet
        cmd = sub.add_parser(name, help=module.HELP, description=module.HELP)
        module.add_arguments(cmd)
        cmd.set_defaults(_run=module.run, _command=name)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return run_command(args._command, args._run, args)
    except KeyboardInterrupt:
        print("ppc: interrupted", file=sys.stderr)
        return 130
