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
    parser.add_argument("--seconds", type=float, default=None, help="duration of timed loops (pipeline)")
    parser.add_argument("--dataset", default=None, help="dataset to measure (perception)")


def run(args: argparse.Namespace) -> int:
    module = importlib.import_module(TARGETS[args.target])
    return int(module.main(args) or 0)
