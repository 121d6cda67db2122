"""The benchmark runs from ``ppc bench perception``'s Namespace and prints its figures."""

from __future__ import annotations

import argparse
from pathlib import Path

import pytest

from pipeline.evaluation.bench_perception import main, options


def test_options_from_the_ppc_namespace() -> None:
    args = options(argparse.Namespace(target="perception", seconds=2.5, dataset=None))
    assert args.seconds == 2.5 and args.dataset is None and args.repeat == 7 and not args.no_dbscan


def test_bench_prints_stages_goal_and_dbscan_ratio(
    paper_dir: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(argparse.Namespace(target="perception", seconds=0.0, dataset=str(paper_dir))) == 0
    out = capsys.readouterr().out
    for word in (
        "cloud",
        "table",
        "segment",
        "fit",
        "total",
        "load average",
        "frames/s",
        "fit per object",
        "goal <= ",
        "safety contract per frame (verified): coverage",
        "exponent m of the object superellipsoids (count): m=",
        "ground truth",
        "Open3D DBSCAN",
        "faster than DBSCAN",
    ):
        assert word in out, word
    assert "observed points inside their obstacles: min 100.0000%" in out
