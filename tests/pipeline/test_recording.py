"""Recordings: write a real .rrd with every kind of entity, read it back with Rerun's file reader."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import pipeline.recording as R
from motion.superellipsoid import Superellipsoid

REPO = Path(__file__).resolve().parents[2]
LWR_URDF = REPO / "data" / "robots" / "lwr4plus.urdf"

MINI_URDF = """<?xml version="1.0"?>
<robot name="mini">
  <link name="base_link"><visual><geometry><cylinder radius="0.05" length="0.1"/></geometry></visual></link>
  <link name="link1"><visual><origin xyz="0 0 0.1"/><geometry><box size="0.05 0.05 0.2"/></geometry></visual></link>
  <link name="tool"/>
  <joint name="j1" type="revolute"><parent link="base_link"/><child link="link1"/>
    <origin xyz="0 0 0.1"/><axis xyz="0 0 1"/><limit lower="-2" upper="2" effort="1" velocity="1"/></joint>
  <joint name="tool_joint" type="fixed"><parent link="link1"/><child link="tool"/><origin xyz="0 0 0.2"/></joint>
</robot>
"""


def test_parse_spec() -> None:
    assert R.parse_spec(None) == ("off", None)
    assert R.parse_spec("off") == ("off", None)
    assert R.parse_spec("save:a/b.rrd") == ("save", "a/b.rrd")
    assert R.parse_spec("run.rrd") == ("save", "run.rrd")
    assert R.parse_spec("spawn") == ("spawn", None)
    assert R.parse_spec("connect:rerun+http://127.0.0.1:9876/proxy") == (
        "connect",
        "rerun+http://127.0.0.1:9876/proxy",
    )
    assert R.parse_spec("connect") == ("connect", None)
    for bad in ("save:", "rerun", "foo.txt"):
        with pytest.raises(R.RecordingError, match="--rerun"):
            R.parse_spec(bad)


def test_off_recording_does_nothing(tmp_path: Path) -> None:
    rec = R.open_recording("off")
    assert not rec.enabled
    rec.set_frame(3)
    rec.log_point(R.EE, [0, 0, 0])
    rec.log_superellipsoids(R.OBSTACLES, [Superellipsoid([0, 0, 0], [1, 1, 1])])
    rec.log_robot([0.0])  # no model needed when off
    rec.close()
    assert list(tmp_path.iterdir()) == []


def test_save_directory_must_exist(tmp_path: Path) -> None:
    with pytest.raises(R.RecordingError, match="does not exist"):
        R.open_recording(f"save:{tmp_path}/missing/run.rrd")


def _write_run(path: Path, urdf: Path) -> tuple[list[Superellipsoid], list[str]]:
    table = Superellipsoid([0.6, 0.0, -0.02], [0.4, 0.3, 0.02], 2.0)
    box = Superellipsoid.from_quaternion([0.5, 0.1, 0.08], [0.04, 0.05, 0.08], 4.0, [0.966, 0.0, 0.0, 0.259])
    rng = np.random.default_rng(0)
    rec = R.open_recording(f"save:{path}")
    assert rec.enabled and rec.recording_id
    joints = rec.log_robot_model(urdf)
    rec.log_camera(612.9, 613.2, 322.5, 248.2, 64, 48, np.eye(4))
    for f in range(4):
        rec.set_frame(f)
        rec.set_time(0.5 * f)
        rec.log_image(R.RGB, np.full((48, 64, 3), 10 * f, np.uint8))
        rec.log_depth(R.DEPTH, np.full((48, 64), 0.6))
        rec.log_points(R.CLOUD, rng.random((200, 3)), class_ids=rng.integers(-1, 3, 200))
        shapes, labels = ([table, box], ["table", "box 1"]) if f < 2 else ([table], ["table"])
        rec.log_superellipsoids(R.OBSTACLES, shapes, labels=labels)
        rec.log_point(R.TARGET, [0.5, -0.3, 0.3])
        rec.log_point(R.EE, [0.5, 0.3 - 0.2 * f, 0.3])
        rec.log_path(R.EE_PATH, [[0.5, 0.3 - 0.2 * k, 0.3] for k in range(f + 1)])
        rec.log_scalar(R.SPEED, 0.1 * f)
        rec.log_scalar(R.child(R.CLEARANCE, "box 1"), 1.0 - 0.1 * f)
        rec.log_robot(np.full(len(joints), 0.2 * f))
        rec.log_status("moving" if f < 3 else "reached")
    rec.log_summary({"reached": True, "final_distance": np.float64(0.001)})
    rec.close()
    rec.close()  # idempotent
    return [table, box], joints


def test_recording_round_trip(tmp_path: Path) -> None:
    urdf = tmp_path / "mini.urdf"
    urdf.write_text(MINI_URDF)
    path = tmp_path / "run.rrd"
    (table, box), joints = _write_run(path, urdf)
    assert joints == ["j1"]

    entities = R.read_recording(path)
    for name in (
        R.WORLD,
        R.CAMERA,
        R.CAMERA_IMAGE,
        R.RGB,
        R.DEPTH,
        R.CLOUD,
        R.EE,
        R.EE_PATH,
        R.TARGET,
        R.SPEED,
        R.STATUS,
        R.SUMMARY,
    ):
        assert name in entities, name
    assert R.child(R.OBSTACLES, "table") == "world/obstacles/table"
    assert R.child(R.OBSTACLES, "box 1") in entities and "world/obstacles/table" in entities
    assert "world/robot/joints/j1" in entities
    assert any(k.startswith("world/robot/mini/visual_geometries") for k in entities)

    # images: the right size and the values written
    rgb = entities[R.RGB]
    assert rgb.rows() == 4 and rgb.values("Image:buffer")[3].size == 48 * 64 * 3
    assert np.all(rgb.values("Image:buffer")[3] == 30)
    depth = entities[R.DEPTH].values("DepthImage:buffer")[0].view(np.float32)
    assert np.allclose(depth, 0.6)

    # shapes: parameters recoverable, mesh on the surface, cleared when gone
    e = entities[R.child(R.OBSTACLES, "box 1")]
    # two meshes, then one Clear at frame 2 (chunks are stored in whatever order the batcher flushed them)
    assert sorted(e.frames) == [0, 1, 2]
    centers = [c for c in e.values("center") if c is not None]
    assert np.allclose(centers[0], box.center)
    back = Superellipsoid.from_quaternion(
        centers[0], e.last("semi_axes"), float(e.last("m")[0]), e.last("quaternion")
    )
    assert np.allclose(back.rotation, box.rotation, atol=1e-9)
    vertices = e.last("Mesh3D:vertex_positions")
    assert np.allclose(box.level(vertices), 1.0, atol=1e-4)
    assert e.last("Clear:is_recursive") is not None

    # cloud coloured by segment, grey for "no segment"
    cloud = entities[R.CLOUD]
    ids = cloud.values("Points3D:class_ids")[0]
    colors = cloud.values("Points3D:colors")[0]
    assert ids.size == 200 and colors.size == 200

    # joint transform follows the value logged: rotation about z by 0.6 rad at frame 3
    q = entities["world/robot/joints/j1"].last("Transform3D:quaternion")[0]  # x y z w
    assert np.isclose(2 * np.arctan2(q[2], q[3]), 0.6, atol=1e-5)

    s = R.summarize_recording(path)
    assert s.frames == 4
    assert s.time_span == (0.0, 1.5)
    assert s.obstacles_per_frame == {0: 2, 1: 2, 2: 1, 3: 1}
    assert np.allclose(s.final_ee, [0.5, -0.3, 0.3], atol=1e-6)
    assert np.allclose(s.target, [0.5, -0.3, 0.3], atol=1e-6)
    assert s.final_status == "reached" and s.reached is True
    assert s.summary == {"reached": True, "final_distance": 0.001}
    text = R.format_summary(s)
    assert "frames: 4" in text and "reached: yes" in text and R.child(R.OBSTACLES, "box 1") in text


def test_two_processes_merge_into_one_recording(tmp_path: Path) -> None:
    """Each process of a run writes its own part with the shared recording id; the parts merge."""
    rid = "0123456789abcdef0123456789abcdef"
    code = (
        "import sys\nfrom pipeline.recording import *\n"
        "r = open_recording('save:' + sys.argv[1], recording_id=sys.argv[2])\n"
        "r.set_frame(int(sys.argv[3])); r.set_time(float(sys.argv[3])); r.log_scalar(sys.argv[4], 1.0); r.close()\n"
    )
    parts = [tmp_path / "a.rrd", tmp_path / "b.rrd"]
    for part, frame, entity in zip(parts, (0, 1), (R.LATENCY, R.SPEED)):
        subprocess.run([sys.executable, "-c", code, str(part), rid, str(frame), entity], check=True, cwd=REPO)
    out = R.merge_recordings(parts, tmp_path / "run.rrd")
    assert not parts[0].exists() and not parts[1].exists()
    from rerun.chunk import RrdReader

    reader = RrdReader(out)
    assert len(reader.recordings()) == 1 and len(reader.blueprints()) == 1  # the parts' own layouts dropped
    assert "workspace (robot base frame, m)" in R.read_blueprint(out)
    s = R.summarize_recording(out)
    assert {R.LATENCY, R.SPEED} <= set(s.entities)
    assert s.frames == 2 and s.time_span == (0.0, 1.0)


def test_unreadable_file_is_a_recording_error(tmp_path: Path) -> None:
    bad = tmp_path / "bad.rrd"
    bad.write_bytes(b"not a rerun file")
    with pytest.raises(R.RecordingError, match="bad.rrd"):
        R.read_recording(bad)
    with pytest.raises(R.RecordingError, match="not found"):
        R.read_recording(tmp_path / "none.rrd")


@pytest.mark.skipif(not LWR_URDF.is_file(), reason="data/robots/lwr4plus.urdf not written yet")
def test_lwr4plus_urdf_logs(tmp_path: Path) -> None:
    rec = R.open_recording(f"save:{tmp_path / 'arm.rrd'}")
    joints = rec.log_robot_model(LWR_URDF)
    assert len(joints) == 7
    rec.set_time(0.0)
    rec.log_robot(np.zeros(7))
    rec.close()
    entities = R.read_recording(tmp_path / "arm.rrd")
    assert sum(k.startswith(f"{R.ROBOT}/joints/") for k in entities) == 7


def test_every_recording_carries_its_layout(tmp_path: Path) -> None:
    """The blueprint is in the file: one 3-D view of the world (depth left out of it), colour and
    depth as two separate 2-D views, ONE clearance plot of the minimum, speed, latency, count."""
    run, sim = tmp_path / "run.rrd", tmp_path / "sim.rrd"
    R.open_recording(f"save:{run}").close()
    R.open_recording(f"save:{sim}", app_id="ppc-simulate", focus=([0, 0, 0], [1, 1, 1])).close()
    views = R.read_blueprint(run)
    by_class: dict[str, list[str]] = {}
    for name, v in views.items():
        by_class.setdefault(v["class"], []).append(name)
    assert len(by_class["3D"]) == 1 and len(by_class["2D"]) == 2 and len(by_class["TextLog"]) == 1
    world = views[by_class["3D"][0]]
    assert world["origin"] == R.WORLD and f"- {R.DEPTH}" in world["contents"]
    cameras = sorted(views[n]["contents"][0] for n in by_class["2D"])
    assert cameras == sorted([R.RGB, R.DEPTH])  # depth is its own view, never drawn over colour
    plotted = [c for n in by_class["TimeSeries"] for c in views[n]["contents"]]
    assert sorted(plotted) == sorted(
        [R.CLEARANCE_MIN, R.LINK_CLEARANCE, R.SPEED, R.LATENCY, R.OBSTACLE_COUNT]
    )
    assert not any(c.startswith(R.CLEARANCE + "/") for c in plotted)  # no plot per obstacle id
    sim_views = R.read_blueprint(sim)
    assert {v["class"] for v in sim_views.values()} == {"3D", "TimeSeries", "TextLog"}


def test_specs_are_checked_before_anything_runs(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import socket
    import time

    with pytest.raises(R.RecordingError, match="not a Rerun URL"):
        R.check_spec("connect:notaurl")
    with socket.socket() as s:  # a port with nothing listening
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    t0 = time.monotonic()
    with pytest.raises(R.RecordingError, match="no Rerun viewer answers"):
        R.open_recording(f"connect:rerun+http://127.0.0.1:{port}/proxy")
    assert time.monotonic() - t0 < 3.0  # fails fast, not after Rerun's own 12 s
    with pytest.raises(R.RecordingError, match="is a directory"):
        R.check_spec(f"save:{tmp_path}")
    (tmp_path / "file").write_text("")
    with pytest.raises(R.RecordingError, match="does not exist"):
        R.check_spec(f"save:{tmp_path}/file/x.rrd")
    monkeypatch.setattr(sys, "executable", str(tmp_path / "nowhere" / "python"))
    monkeypatch.setenv("PATH", str(tmp_path))
    with pytest.raises(R.RecordingError, match="viewer `rerun` is not installed"):
        R.check_spec("spawn")
