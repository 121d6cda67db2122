"""``ppc compare``: every method on every scene of a suite, with a table and figures.

    ppc compare [--suite DIR | --random N --seed S] [--methods ppc,mds,hqp] [--out DIR]

``--suite`` (default: the bundled ``scenes/suite`` of ``ppc_data``) runs the scene files under
DIR; ``--random N`` writes N random scenes (seed S) into ``OUT/scenes`` and runs those instead of
the default suite (with ``--suite`` as well: both). A scene file that does not load is reported
as an error row and the comparison goes on. Prints the summary table (Markdown) on stdout, the
progress on stderr. Exit codes: 0 done, 2 bad arguments (unknown method, missing suite, no scenes,
unwritable output).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ppc_data import data_path

HELP = "compare motion methods (ppc, mds, hqp) on a scene suite: CSV, Markdown table and figures"
DEFAULT_SUITE = data_path("scenes", "suite")
DEFAULT_OUT = "out/compare"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--suite",
        metavar="DIR",
        help="directory of scene files (default: the bundled suite, unless --random)",
    )
    parser.add_argument(
        "--random", metavar="N", type=int, default=0,
        help="generate N random scenes and run them instead of the default suite (with --suite: as well)",
    )  # fmt: skip
    parser.add_argument(
        "--seed", metavar="S", type=int, default=0, help="seed of the random scenes (default: %(default)s)"
    )
    parser.add_argument(
        "--methods", default="ppc,mds,hqp",
        help="comma-separated: ppc, mds, hqp, ppc-noescape (default: %(default)s)",
    )  # fmt: skip
    parser.add_argument(
        "--out", metavar="DIR", default=DEFAULT_OUT, help="output directory (default: %(default)s)"
    )
    parser.add_argument(
        "--workers", type=int, default=None, help="worker processes (default: the number of cores)"
    )
    parser.add_argument("--no-figures", action="store_true", help="skip the per-scene PNGs")


def run(args: argparse.Namespace) -> int:
    import time

    from pipeline.errors import EvaluationError
    from pipeline.evaluation.compare import check_methods, compare, discover, summary_table
    from pipeline.evaluation.suite import write_suite
    from pipeline.outputs import writable_dir

    methods = check_methods([m.strip() for m in args.methods.split(",") if m.strip()])
    if args.random < 0:
        raise EvaluationError(f"--random {args.random}: must be >= 0")
    if args.workers is not None and args.workers < 1:
        raise EvaluationError(f"--workers {args.workers}: must be >= 1")
    out = writable_dir(args.out, "--out", EvaluationError)
    scenes: list[Path] = []
    if args.suite or not args.random:
        scenes += discover(Path(args.suite) if args.suite else DEFAULT_SUITE)
    if args.random:
        scenes += write_suite(out / "scenes", args.random, args.seed)
    if not scenes:
        raise EvaluationError(f"--suite {args.suite or DEFAULT_SUITE}: no scene files (*.json) found")
    t0 = time.perf_counter()
    rows = compare(scenes, methods, out, workers=args.workers, figures=not args.no_figures)
    elapsed = time.perf_counter() - t0
    print(summary_table(rows, methods), end="")
    invalid = sorted({r["scene"] for r in rows if r["group"] == "invalid"})
    for name in invalid:
        error = next(r["error"] for r in rows if r["scene"] == name)
        print(f"ppc compare: {name}: {error}", file=sys.stderr)
    print(
        f"\n{len(scenes)} scenes x {len(methods)} methods in {elapsed:.0f} s"
        + (f" ({len(invalid)} invalid, reported above)" if invalid else "")
        + f"; results in {out}/results.md, results.csv, figures/",
        file=sys.stderr,
    )
    return 0
