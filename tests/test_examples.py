"""The scripts in examples/ run as a user would run them (a fresh interpreter, another working
directory) and print what their docstrings promise."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def run_example(name: str, cwd: Path, *args: str) -> subprocess.CompletedProcess[str]:
    proc = subprocess.run(
        [sys.executable, str(EXAMPLES / name), *args],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert "Traceback" not in proc.stderr, proc.stderr
    return proc


def test_every_example_is_indexed() -> None:
    index = (EXAMPLES / "README.md").read_text()
    scripts = sorted(p.name for p in EXAMPLES.glob("*.py"))
    assert len(scripts) == 3
    for name in scripts:
        assert f"({name})" in index, f"examples/README.md does not link {name}"


def test_point_generator_reaches_outside_every_obstacle(tmp_path: Path) -> None:
    proc = run_example("point_among_superellipsoids.py", tmp_path)
    assert proc.returncode == 0, proc.stderr
    out = proc.stdout
    assert "reached: True" in out
    levels = {m[1]: float(m[2]) for m in re.finditer(r"^min level (\w+): ([\d.]+)$", out, re.M)}
    assert set(levels) == {"sphere1", "sphere2", "sphere3", "sphere4", "box"}
    assert min(levels.values()) > 1.0
    final = re.search(r"^final distance: ([\d.]+) mm$", out, re.M)
    assert final is not None, out
    final_mm = float(final[1])
    assert final_mm <= 5.0  # the generator's default reach tolerance


def test_scene_on_the_arm_reaches_without_touching(tmp_path: Path) -> None:
    proc = run_example("scene_on_the_arm.py", tmp_path)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    summary = {
        key: json.loads(value)
        for key, value in (line.split(": ", 1) for line in proc.stdout.splitlines() if ": " in line)
    }
    assert summary["scene"] == "paper_a_robot"
    assert summary["robot"] == "lwr4plus"
    assert summary["reached"] is True and summary["penetrated"] is False
    assert len(summary["min_level"]) == 2 and min(summary["min_level"]) > 1.0
    assert summary["min_link_clearance"] > 0.0
    assert summary["joint_limit_violations"] == 0
    assert summary["final_distance"] < 0.005


def test_scene_on_the_arm_refuses_a_bad_path(tmp_path: Path) -> None:
    proc = run_example("scene_on_the_arm.py", tmp_path, str(tmp_path / "missing.json"))
    assert proc.returncode != 0
    assert "missing.json" in proc.stderr


def test_perceiving_the_bundled_dataset(tmp_path: Path) -> None:
    from perception import Perceiver, open_dataset
    from ppc_data import data_path

    proc = run_example("perceive_dataset.py", tmp_path)
    assert proc.returncode == 0, proc.stderr
    printed = [
        (m[1], int(m[2]), int(m[3]))
        for m in re.finditer(
            r"^frame (\S+): obstacles (\d+) \(table \+ \d+ parts of (\d+) objects\)", proc.stdout, re.M
        )
    ]
    assert re.search(r"^frames: 6, skipped: 0$", proc.stdout, re.M)
    assert len(printed) == 6
    # the same counts as perception itself gives in this process
    perceiver = Perceiver()
    expected = []
    for frame in open_dataset(data_path("datasets", "uois-tabletop")):
        result = perceiver.perceive(frame)
        expected.append((result.name, len(result.obstacles), len(result.object_ids)))
    assert printed == expected
    assert all(n_obstacles >= 2 and n_objects >= 1 for _, n_obstacles, n_objects in printed)


@pytest.mark.parametrize("name", ["perceive_dataset.py"])
def test_perceive_example_refuses_a_missing_dataset(tmp_path: Path, name: str) -> None:
    proc = run_example(name, tmp_path, str(tmp_path / "nowhere"))
    assert proc.returncode != 0
    assert "nowhere" in proc.stderr
