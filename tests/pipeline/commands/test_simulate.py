"""`ppc simulate --rerun`: the recording read back holds the obstacles, the path and the summary."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np

from pipeline.recording import EE, OBSTACLES, summarize_recording

SCENES = Path(__file__).resolve().parents[3] / "data" / "scenes"


def test_recording_of_an_inserted_obstacle_scene(tmp_path):
    rrd = tmp_path / "a.rrd"
    out = subprocess.run(
        [
            sys.executable,
            "-m",
            "pipeline.cli",
            "simulate",
            str(SCENES / "paper_a_insert.json"),
            "--json",
            "--rerun",
            f"save:{rrd}",
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert out.returncode == 0, out.stderr
    summary = json.loads(out.stdout)
    assert summary["recording"] == str(rrd)
    s = summarize_recording(rrd)
    assert f"{OBSTACLES}/1" in s.entities and f"{OBSTACLES}/2" in s.entities and EE in s.entities
    assert s.reached is True and s.summary["scene"] == "paper_a_insert"
    assert np.linalg.norm(np.array(s.final_ee) - [-0.495, -0.3, 0.18]) < 0.005
    assert s.time_span[1] >= summary["time_to_reach"]
