"""The paper's cases and the trap scenes, run end to end as ``ppc simulate`` does."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

from motion.generator import GeneratorOptions
from motion.scenes.scene import load_scene
from motion.scenes.simulate import simulate

SCENES = Path(__file__).resolve().parents[2] / "data" / "scenes"


@pytest.mark.parametrize("name", ["paper_a", "paper_a_insert", "paper_a_retarget", "paper_b"])
def test_paper_cases_reach_without_penetration(name):
    s = simulate(load_scene(SCENES / f"{name}.json")).summary
    assert s["reached"] and s["final_distance"] <= 0.005
    assert not s["penetrated"] and all(v > 1.0 for v in s["min_level"])
    assert s["escapes"] == 0  # the paper's cases need no escape


def test_inserted_obstacle_is_only_checked_from_its_appearance():
    result = simulate(load_scene(SCENES / "paper_a_insert.json"))
    assert result.events[0]["event"] == "appear" and result.events[0]["t"] == pytest.approx(2.0)


@pytest.mark.parametrize("name", ["trap_wall", "trap_cup"])
def test_traps_need_the_escape_and_are_escaped(name):
    scene = load_scene(SCENES / f"{name}.json")
    stuck = simulate(scene, options=GeneratorOptions(escape=False)).summary
    assert not stuck["reached"] and not stuck["penetrated"]
    gains_only = simulate(scene, options=GeneratorOptions(max_escapes=1)).summary
    assert not gains_only["reached"], "raising kh and eta alone escapes this trap"
    free = simulate(scene).summary
    assert free["reached"] and not free["penetrated"] and 1 <= free["escapes"] <= 12


def run_cli(*args):
    return subprocess.run(
        [sys.executable, "-m", "pipeline.cli", *args], capture_output=True, text=True, timeout=120
    )


def test_cli_json_summary_has_the_documented_keys(tmp_path):
    out = run_cli("simulate", str(SCENES / "paper_a.json"), "--json", "--plot", str(tmp_path / "a.png"))
    assert out.returncode == 0, out.stderr
    summary = json.loads(out.stdout)
    for key in (
        "scene",
        "method",
        "reached",
        "time_to_reach",
        "final_distance",
        "penetrated",
        "min_level",
        "path_length",
        "steps",
        "escapes",
        "step_us_median",
    ):
        assert key in summary
    assert summary["method"] == "ppc" and len(summary["min_level"]) == 2
    assert (tmp_path / "a.png").stat().st_size > 10_000


def test_cli_rejects_bad_scene_with_exit_code_2(tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text(
        json.dumps(
            {
                "name": "x",
                "space": "task",
                "start": [0, 0, 0],
                "target": [1, 0, 0],
                "obstacles": [{"id": "o", "center": [1, 0, 0], "semi_axes": [0.2, 0.2, 0.2]}],
            }
        )
    )
    out = run_cli("simulate", str(bad), "--json")
    assert out.returncode == 2
    assert "target" in out.stderr and "'o'" in out.stderr and out.stdout == ""


def test_small_step_and_large_step_agree_on_safety():
    scene = load_scene(SCENES / "paper_b.json")
    scene.dt = 0.01
    s = simulate(scene).summary
    assert s["reached"] and not s["penetrated"]
