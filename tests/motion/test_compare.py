"""``pipeline.evaluation.compare`` and ``ppc compare``: real runs of every method over two worker processes,
the CSV, the Markdown table and the figures they write."""

from __future__ import annotations

import csv
import json

import pytest

from pipeline.cli import main
from pipeline.errors import EvaluationError
from pipeline.evaluation.compare import check_methods, compare, markdown_report, summary_table


def write_scene(path, name: str, target_y: float) -> None:
    scene = {
        "name": name,
        "space": "task",
        "start": [-0.3, 0.0, 0.0],
        "target": [0.3, target_y, 0.0],
        "dt": 0.001,
        "duration": 15.0,
        "tolerance": 0.01,
        "dynamics": {"alpha": 10.5, "beta": 4.0},
        "obstacles": [
            {
                "id": "s",
                "center": [0.0, 0.0, 0.0],
                "semi_axes": [0.08, 0.08, 0.08],
                "m": 1,
                "gain": 0.1,
                "eta": 0.1,
            }
        ],
    }
    path.write_text(json.dumps(scene))


@pytest.fixture(scope="module")
def suite(tmp_path_factory):
    d = tmp_path_factory.mktemp("suite")
    write_scene(d / "a.json", "side", 0.12)
    write_scene(d / "b.json", "behind", 0.0)
    return d


def test_compare_writes_table_csv_and_figures(suite, tmp_path) -> None:
    rows = compare(sorted(suite.glob("*.json")), ["ppc", "mds", "hqp"], tmp_path, workers=2)
    assert [(r["scene"], r["method"]) for r in rows] == [
        (s, m) for s in ("side", "behind") for m in ("ppc", "mds", "hqp")
    ]
    for r in rows:
        assert r["success"] == (r["reached"] and not r["penetrated"] and not r["error"])
        assert r["steps"] > 0 and r["step_us_median"] > 0
    side_ppc = next(r for r in rows if r["scene"] == "side" and r["method"] == "ppc")
    assert side_ppc["success"] and side_ppc["min_level"] > 1.0
    with open(tmp_path / "results.csv") as fh:
        table = list(csv.DictReader(fh))
    assert len(table) == 6 and table[0]["scene"] == "side"
    md = (tmp_path / "results.md").read_text()
    assert "| ppc | 2 |" in md and "## Every run" in md
    for name in ("side", "behind", "summary"):
        assert (tmp_path / "figures" / f"{name}.png").stat().st_size > 10_000


def test_summary_table_counts() -> None:
    base = {
        "group": "random",
        "kind": "cup",
        "min_level": 1.2,
        "step_us_median": 2.0,
        "error": "",
        "penetrated": False,
    }
    rows = [
        {**base, "scene": "x", "method": "ppc", "success": True, "reached": True, "time_to_reach": 3.0},
        {
            **base,
            "scene": "y",
            "method": "ppc",
            "success": False,
            "reached": True,
            "time_to_reach": 5.0,
            "penetrated": True,
            "min_level": 0.9,
        },
    ]
    table = summary_table(rows, ["ppc"])
    assert "| ppc | 2 | 1 (50.0 %) | 2 | 1 | 0 | 0 | 0.9000 | - | 3.0 | 2.0 |" in table  # + link columns (H3)
    assert "| cup | 2 | 1/2 |" in markdown_report(rows, ["ppc"])


def test_unknown_method() -> None:
    with pytest.raises(EvaluationError, match="unknown method"):
        check_methods(["ppc", "rrt"])


def test_cli(suite, tmp_path, capsys) -> None:
    assert (
        main(
            [
                "compare",
                "--suite",
                str(suite),
                "--methods",
                "ppc,mds",
                "--out",
                str(tmp_path),
                "--no-figures",
                "--workers",
                "1",
            ]
        )
        == 0
    )
    out = capsys.readouterr()
    assert out.out.startswith("| method |") and "| mds | 2 |" in out.out
    assert "runs" in out.err  # the progress bar
    assert main(["compare", "--suite", str(suite), "--methods", "ppc,nope", "--out", str(tmp_path)]) == 2
    assert main(["compare", "--suite", str(tmp_path / "missing"), "--out", str(tmp_path)]) == 2
