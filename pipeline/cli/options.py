"""What every ``ppc`` command shares: the ``--rerun`` option, output folders, and the one place
where a refusal becomes ``ppc <command>: <message>`` on stderr and exit code 2.

Exit codes of every command: 0 the job succeeded, 1 it ran but did not succeed (target not reached,
frames skipped), 2 bad input or a refused configuration (no traceback: any
:class:`motion.errors.PPCError`, and an ``OSError`` naming the file it could not read or write).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable

from motion.errors import PPCError
from pipeline.outputs import writable_dir, writable_file

RERUN_HELP = (
    "Rerun recording: save:PATH.rrd (or PATH.rrd) | spawn (start a viewer) | connect[:URL] "
    "(a running viewer, e.g. connect:rerun+http://127.0.0.1:9876/proxy) | off (default: %(default)s)"
)


def add_rerun_argument(parser: argparse.ArgumentParser) -> None:
    """``--rerun SPEC`` with the same spelling, default and help on every command."""
    parser.add_argument("--rerun", metavar="SPEC", default="off", help=RERUN_HELP)


def fail(command: str, message: object) -> int:
    """Print ``ppc <command>: <message>`` on stderr; the exit code of a refusal (2)."""
    print(f"ppc {command}: {message}", file=sys.stderr, flush=True)
    return 2


def run_command(
    command: str, run: Callable[[argparse.Namespace], int | None], args: argparse.Namespace
) -> int:
    """Run a sub-command; a project error or an I/O error on a named file becomes a message and 2."""
    try:
        return int(run(args) or 0)
    except PPCError as exc:
        return fail(command, exc)
    except OSError as exc:
        if exc.filename is None:
            raise
        return fail(command, f"{exc.filename}: {exc.strerror or exc}")


__all__ = ["RERUN_HELP", "add_rerun_argument", "fail", "run_command", "writable_dir", "writable_file"]
