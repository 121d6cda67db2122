"""``ppc perceive`` end to end in a real subprocess: JSON lines, --out files, a Rerun file read back,
and a bad frame skipped with its path while the others are perceived."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

from pipeline.recording import read_recording


def _ppc(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "pipeline.cli", "perceive", *args], capture_output=True, text=True, timeout=240
    )


def test_perceive_json_out_rerun_and_a_bad_frame(paper_dir: Path, tmp_path: Path) -> None:
    data = tmp_path / "data"
    shutil.copytree(paper_dir, data)
    bad = data / "depth" / "000001.png"
    bad.write_bytes(bad.read_bytes()[:100])  # truncated
    shutil.copy(data / "color" / "000000.png", data / "color" / "000002.png")
    shutil.copy(data / "depth" / "000000.png", data / "depth" / "000002.png")
    out, rrd = tmp_path / "out", tmp_path / "run.rrd"
    proc = _ppc(str(data), "--json", "--out", str(out), "--rerun", str(rrd))
    assert proc.returncode == 1, (
        proc.stderr
    )  # issue 10: a skipped frame exits 1 (0 only when all are perceived)
    lines = [json.loads(x) for x in proc.stdout.splitlines()]
    assert [x["frame"] for x in lines] == [0, 2]
    assert "depth/000001.png" in proc.stderr and "truncated" in proc.stderr
    first = lines[0]
    assert len(first["T_base_camera"]) == 4 and first["pose_source"] == "given"
    obstacles = first["obstacles"]
    assert obstacles[0]["id"] == "table" and obstacles[0]["m"] == 2.0
    assert {o["label"] for o in obstacles[1:]} == {"object"}
    assert {o["id"] for o in obstacles} == {o["id"] for o in lines[1]["obstacles"]}  # same scene, same ids
    assert first["stats"]["object_points_inside"] == 1.0  # was observed_inside
    assert first["coverage"]["coverage"] == 1.0 and first["coverage"]["uncovered"] == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["frames_perceived"] == 2 and summary["frames_skipped"] == 1
    assert (out / "overlay" / "000000.png").stat().st_size > 10_000 and (
        out / "frames" / "000002.json"
    ).exists()
    entities = read_recording(rrd)
    assert "world/cloud" in entities and "world/camera/image/rgb" in entities
    shown = {name for name in entities if name.startswith("world/obstacles/")}
    assert "world/obstacles/table" in shown and len(shown) == len(obstacles)


def test_perceive_missing_dataset_is_a_clear_error(tmp_path: Path) -> None:
    proc = _ppc(str(tmp_path / "nowhere"))
    assert proc.returncode == 2 and "nowhere: dataset not found" in proc.stderr
