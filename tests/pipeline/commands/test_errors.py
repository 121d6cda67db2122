"""Every command, given bad paths and values: ``ppc <command>: <message>`` on stderr, the documented
exit code, never a traceback (real ``ppc`` processes; none of these starts a long run)."""

from __future__ import annotations

import json
import socket
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[3]
SCENES = REPO / "data" / "scenes"
DATASET = REPO / "data" / "datasets" / "uois-tabletop"


def ppc(*args: str, cwd: Path = REPO, timeout: float = 120) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "pipeline.cli", *args],
        capture_output=True,
        text=True,
        cwd=cwd,
        timeout=timeout,
    )


def refused(proc: subprocess.CompletedProcess[str], command: str, *words: str) -> None:
    assert proc.returncode == 2, (proc.returncode, proc.stdout, proc.stderr)
    assert "Traceback" not in proc.stderr, proc.stderr
    assert f"ppc {command}: " in proc.stderr, proc.stderr
    for w in words:
        assert w in proc.stderr, (w, proc.stderr)


@pytest.fixture
def a_file(tmp_path: Path) -> Path:
    f = tmp_path / "file"
    f.write_text("not a folder")
    return f


def _closed_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_simulate_refuses_bad_outputs_before_running(a_file: Path) -> None:
    scene = str(SCENES / "paper_a.json")
    refused(ppc("simulate", scene, "--plot", f"{a_file}/x.png"), "simulate", "--plot")
    refused(ppc("simulate", scene, "--rerun", f"save:{a_file}/x.rrd"), "simulate", "--rerun")
    refused(ppc("simulate", scene, "--rerun", "connect:notaurl"), "simulate", "not a Rerun URL")
    port = _closed_port()
    refused(ppc("simulate", scene, "--rerun", f"connect:rerun+http://127.0.0.1:{port}/proxy", timeout=20),
            "simulate", "no Rerun viewer answers")  # fmt: skip
    refused(ppc("simulate", "/nope.json"), "simulate", "/nope.json")


def test_simulate_accepts_the_methods_compare_accepts(tmp_path: Path) -> None:
    proc = ppc("simulate", str(SCENES / "paper_a.json"), "--method", "ppc-noescape", "--json")
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout)["method"] == "ppc-noescape"


def test_an_obstacle_appearing_on_the_point_is_refused_not_penetrated(tmp_path: Path) -> None:
    scene = tmp_path / "appear.json"
    scene.write_text(json.dumps({
        "name": "appear_on_point", "space": "task", "start": [0, 0, 0], "target": [1, 0, 0], "duration": 5,
        "obstacles": [{"id": "late", "center": [0.2, 0, 0], "semi_axes": [0.3, 0.3, 0.3], "appear_at": 1.0}],
    }))  # fmt: skip
    proc = ppc("simulate", str(scene), "--json")
    assert proc.returncode == 1 and "Traceback" not in proc.stderr
    s = json.loads(proc.stdout)
    assert s["penetrated"] is False and "late" in s["error"] and s["reached"] is False
    text = ppc("simulate", str(scene)).stdout
    assert "refused:" in text and "penetrated: False" in text


def test_compare_errors_and_an_invalid_scene_in_a_suite(tmp_path: Path, a_file: Path) -> None:
    refused(ppc("compare", "--methods", ""), "compare", "no method given")
    refused(ppc("compare", "--methods", "ppc,nosuch"), "compare", "nosuch")
    refused(ppc("compare", "--suite", "/nope"), "compare", "/nope")
    refused(ppc("compare", "--out", f"{a_file}/out"), "compare", "--out")
    suite = tmp_path / "suite"
    suite.mkdir()
    (suite / "paper_a.json").write_text((SCENES / "paper_a.json").read_text())
    (suite / "broken.json").write_text('{"name": "broken", "space": "task"}')
    proc = ppc("compare", "--suite", str(suite), "--methods", "ppc", "--out", str(tmp_path / "out"), "--no-figures",
               timeout=300)  # fmt: skip
    assert proc.returncode == 0 and "Traceback" not in proc.stderr, proc.stderr
    assert "ppc compare: broken: invalid scene" in proc.stderr
    assert "| ppc | 2 | 1 (50.0 %)" in proc.stdout  # paper_a still ran


def test_compare_defaults_under_out_and_finds_the_bundled_suite() -> None:
    help_text = " ".join(ppc("compare", "--help").stdout.split())
    assert "out/compare" in help_text and "instead of the default suite" in help_text
    from pipeline.cli.compare import DEFAULT_SUITE

    assert DEFAULT_SUITE.is_dir() and any(DEFAULT_SUITE.rglob("*.json"))


def test_other_commands_refuse_bad_paths(a_file: Path) -> None:
    refused(ppc("inspect", "/nope.rrd"), "inspect", "/nope.rrd")
    refused(ppc("bench", "perception", "--dataset", "/nope"), "bench", "/nope")
    refused(ppc("bench", "pipeline", "--seconds", "-1"), "bench", "--seconds")
    refused(ppc("perceive", str(DATASET), "--rerun", f"save:{a_file}/x.rrd"), "perceive", "--rerun")


def test_help_lists_off_and_defaults() -> None:
    for command in ("simulate", "perceive", "run", "perception-node", "motion-node"):
        text = " ".join(ppc(command, "--help").stdout.split())
        assert "| off (default: off)" in text, command  # the one shared --rerun helper
    assert "(default: rule)" in " ".join(ppc("simulate", "--help").stdout.split())
    assert "default: 30" in " ".join(ppc("bench", "--help").stdout.split())
