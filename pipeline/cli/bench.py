"""``ppc bench motion|perception|pipeline``: speed figures (benchmarks print, tests check)."""

from __future__ import annotations

import argparse
import importlib

HELP = "print speed figures of the motion step, the perception stages or the Zenoh pipeline"

TARGETS = {
    "motion": "pipeline.evaluation.bench_motion",
    "perception": "pipeline.evaluation.bench_perception",
    "pipeline": "pipeline.evaluation.bench_pipeline",
}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("target", choices=sorted(TARGETS), help="what to measure")
    parser.add_argument(
        "--seconds", type=float, default=None, help="duration of the timed loop, s (pipeline; default: 30)"
    )
    parser.add_argument(
        "--dataset", default=None, help="dataset to measure (perception; default: the bundled ones)"
    )
    parser.add_argument(
        "--json", action="store_true", help="print the figures as JSON (pipeline; no progress)"
    )


def run(args: argparse.Namespace) -> int:
    from pipeline.errors import EvaluationError

    if args.seconds is not None and not args.seconds > 0:
        raise EvaluationError(f"--seconds {args.seconds}: must be > 0")
    module = importlib.import_module(TARGETS[args.target])
    return int(module.main(args) or 0)
