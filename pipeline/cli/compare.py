"""``ppc compare``: every method on every scene of a suite, with a table and figures.

    ppc compare [--suite DIR | --random N --seed S] [--methods ppc,mds,hqp] [--out DIR]

``--suite`` (default ``data/scenes/suite``) runs the scene files under DIR; ``--random N`` first
writes N random scenes (seed S) into ``OUT/scenes`` and runs those; both together run the suite
plus the new scenes. Prints the summary table (Markdown) on stdout, the progress on stderr.
Exit codes: 0 done, 2 bad arguments (unknown method, missing suite, no scenes).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ppc_data import data_path

HELP = "compare motion methods (ppc, mds, hqp) on a scene suite: CSV, Markdown table and figures"
DEFAULT_SUITE = data_path("scenes", "suite")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--suite", metavar="DIR", help=f"directory of scene files (default {DEFAULT_SUITE} unless --random)"
    )
    parser.add_argument(
        "--random", metavar="N", type=int, default=0, help="also generate and run N random scenes"
    )
    parser.add_argument(
        "--seed", metavar="S", type=int, default=0, help="seed of the random scenes (default 0)"
    )
    parser.add_argument(
        "--methods",
        default="ppc,mds,hqp",
        help="comma-separated: ppc, mds, hqp, ppc-noescape (default ppc,mds,hqp)",
    )
    parser.add_argument(
        "--out", metavar="DIR", default="compare", help="output directory (default ./compare)"
    )
    parser.add_argument(
        "--workers", type=int, default=None, help="worker processes (default: the number of cores)"
    )
    parser.add_argument("--no-figures", action="store_true", help="skip the per-scene PNGs")


def run(args: argparse.Namespace) -> int:
    import time

    from pipeline.evaluation.compare import check_methods, compare, discover, summary_table
    from pipeline.evaluation.suite import write_suite

    try:
        methods = check_methods([m.strip() for m in args.methods.split(",") if m.strip()])
    except ValueError as exc:
        print(f"ppc compare: --methods: {exc}", file=sys.stderr)
        return 2
    if args.random < 0:
        print("ppc compare: --random: must be >= 0", file=sys.stderr)
        return 2
    out = Path(args.out)
    scenes: list[Path] = []
    if args.suite or not args.random:
        suite = Path(args.suite) if args.suite else DEFAULT_SUITE
        try:
            scenes += discover(suite)
        except FileNotFoundError as exc:
            print(f"ppc compare: --suite: {exc}", file=sys.stderr)
            return 2
    if args.random:
        scenes += write_suite(out / "scenes", args.random, args.seed)
    if not scenes:
        print("ppc compare: no scene files found", file=sys.stderr)
        return 2
    t0 = time.perf_counter()
    rows = compare(scenes, methods, out, workers=args.workers, figures=not args.no_figures)
    elapsed = time.perf_counter() - t0
    print(summary_table(rows, methods), end="")
    print(
        f"\n{len(scenes)} scenes x {len(methods)} methods in {elapsed:.0f} s; results in {out}/results.md, results.csv, figures/",
        file=sys.stderr,
    )
    return 0
