"""Perception and motion as two real processes on the bundled real dataset: ``ppc run`` end to end
with its recording read back, and the perception process killed and restarted mid-run."""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import pipeline.recording as R
from pipeline.bus import Bus, zenoh_config
from pipeline.protocol import Keys, ObstacleSet, State

REPO = Path(__file__).resolve().parents[2]
CANDIDATES = [REPO / "data" / "datasets" / "uois-tabletop", Path("/work/shared/data/uois-tabletop")]
DATASET = next((p for p in CANDIDATES if (p / "camera.json").is_file()), None)
pytestmark = pytest.mark.skipif(DATASET is None, reason="no uois-tabletop dataset")


def test_ppc_run_end_to_end_and_recording(tmp_path: Path) -> None:
    rrd, png = tmp_path / "run.rrd", tmp_path / "run.png"
    # (the default target takes ~50 s with the whole arm on this frame: the tool passes within 5-7 cm
    # of the tall box obj6, where its barrier slows the approach)
    proc = subprocess.run(
        [sys.executable, "-m", "pipeline.cli", "run", str(DATASET), "--frames", "0", "--timeout", "75", "--json",
         "--rerun", f"save:{rrd}", "--plot", str(png)],
        capture_output=True, text=True, timeout=180, cwd=REPO,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    s = json.loads(proc.stdout)
    for key in ("frames", "obstacles_per_frame", "reached", "final_distance", "penetrated", "min_level",
                "latency_ms_median", "rejected_messages", "recording"):  # fmt: skip
        assert key in s, key
    assert s["frames"] == 1 and len(s["obstacles_per_frame"]) == 1 and s["obstacles_per_frame"][0] >= 5
    assert s["reached"] is True and s["final_distance"] <= 0.006
    assert s["penetrated"] is False and s["min_clearance_level"] > 1.0
    assert "table" in s["min_level"] and len(s["min_level"]) == s["obstacles_per_frame"][0]
    assert s["latency_ms_median"] is not None and s["rejected_messages"] == 0
    assert s["recording"] == str(rrd) and png.stat().st_size > 10_000
    assert s["exit_codes"] == {"perception": 0, "motion": 0}

    # the recording, read back from the file: documented entities with plausible values
    entities = R.read_recording(rrd)
    for name in (R.WORLD, R.CAMERA, R.CAMERA_IMAGE, R.RGB, R.DEPTH, R.CLOUD, R.EE, R.EE_PATH, R.TARGET, R.SPEED,
                 R.LATENCY, R.OBSTACLE_COUNT, R.STATUS, R.SUMMARY, R.child(R.OBSTACLES, "table")):  # fmt: skip
        assert name in entities, name
    assert sum(k.startswith(f"{R.ROBOT}/joints/") for k in entities) == 7
    assert entities[R.RGB].values("Image:buffer")[0].size == 640 * 480 * 3
    ee = entities[R.EE].last("Points3D:positions")[0]
    assert np.allclose(ee, s["final_ee"], atol=0.01)
    assert np.allclose(entities[R.TARGET].last("Points3D:positions")[0], s["target"], atol=1e-6)
    speeds = np.concatenate(entities[R.SPEED].values("Scalars:scalars"))
    assert 0.01 < speeds.max() < 2.0 and speeds[-1] < 0.05
    clearance = np.concatenate(entities[R.child(R.CLEARANCE, "table")].values("Scalars:scalars"))
    assert clearance.min() > 0.0  # level - 1 > 0: never inside the table
    # the viewer layout travels in the file; the start, the labels and the one clearance plot are logged
    assert "workspace (robot base frame, m)" in R.read_blueprint(rrd)
    assert R.START in entities and R.LABELS in entities and R.CLEARANCE_MIN in entities
    lows = [
        v for v in entities[R.CLEARANCE_MIN].values("Scalars:scalars") if v is not None
    ]  # not the legend row
    assert np.concatenate(lows).min() > 0.0
    pts = entities[R.CLOUD].values("Points3D:positions")[0]
    assert len(pts) > 10_000 and np.median(pts[:, 2]) > -0.2  # the cloud sits on the table (z ~ 0)
    summary = R.summarize_recording(rrd)
    assert summary.frames == 1 and summary.obstacles_per_frame == {0: s["obstacles_per_frame"][0]}
    assert summary.reached is True and summary.final_status == "reached"
    assert summary.summary["recording"] == str(rrd)
    out = subprocess.run(
        [sys.executable, "-m", "pipeline.cli", "inspect", str(rrd), "--json"],
        capture_output=True,
        text=True,
        cwd=REPO,
    )
    assert out.returncode == 0 and json.loads(out.stdout)["reached"] is True


def test_perception_killed_then_restarted(ports, procs) -> None:
    pp, pm = ports(2)
    perception_argv = ["-m", "pipeline.cli", "perception-node", "--dataset", str(DATASET), "--frames", "0", "--stride", "2",
                       "--linger", "inf", "--listen", f"tcp/127.0.0.1:{pp}", "--connect", f"tcp/127.0.0.1:{pm}"]  # fmt: skip
    motion = procs.start("-m", "pipeline.cli", "motion-node", "--target", "0.45", "-0.35", "0.2", "--hold-timeout", "1.0",
                         "--listen", f"tcp/127.0.0.1:{pm}", "--connect", f"tcp/127.0.0.1:{pp}")  # fmt: skip
    perception = procs.start(*perception_argv)
    bus = Bus(zenoh_config([], [f"tcp/127.0.0.1:{pp}", f"tcp/127.0.0.1:{pm}"]), Keys(), "test")
    states: list[State] = []
    bus.subscribe("ppc/state", lambda p, k: states.append(State.from_bytes(p)))

    def wait(cond, timeout: float) -> State:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            for s in list(states):
                if cond(s):
                    return s
            time.sleep(0.02)
        raise AssertionError(f"timeout; last state {states[-1] if states else None}")

    try:
        moving = wait(lambda s: s.status == "moving" and len(s.obstacles) > 3, 60)
        # a late joiner gets the latest set from perception's queryable: the set the motion applies.
        # This session opened before the perception node listened, so its own link to it comes with
        # Zenoh's connect retry (backing off to seconds), possibly after the motion is moving: a
        # query before that link has no queryable to reach and returns at once with no reply (CI
        # runs under load). Asked again until the link is up, within 10 s.
        t_query = time.monotonic()
        replies = bus.get("ppc/obstacles", timeout=2.0)
        while not replies and time.monotonic() - t_query < 10.0:
            time.sleep(0.1)
            replies = bus.get("ppc/obstacles", timeout=2.0)
        assert len(replies) == 1, f"{len(replies)} replies in {time.monotonic() - t_query:.2f} s"
        latest = ObstacleSet.from_bytes(replies[0])
        assert set(latest.ids()) == set(moving.obstacles) and "table" in moving.obstacles
        perception.kill()
        perception.wait(5)
        t_kill = time.monotonic()
        held = wait(lambda s: s.status == "holding", 10)
        assert time.monotonic() - t_kill < 3.0 and "no obstacle set" in held.detail
        time.sleep(1.0)
        rest = states[-1]
        assert rest.status == "holding" and np.linalg.norm(rest.ee_velocity) < 0.05  # decelerated
        perception = procs.start(*perception_argv)
        resumed = wait(lambda s: s.seq > rest.seq and s.status in ("moving", "reached"), 60)
        assert resumed.obstacle_seq >= 0 and set(resumed.obstacles) == set(moving.obstacles)  # same ids again
        assert all(s.min_level is None or s.min_level > 1.0 for s in states)  # never inside an obstacle
    finally:
        bus.close()
    for p in (perception, motion):
        code, _, err = procs.stop(p)
        assert code == 0, err


def test_live_rgbd_frames_to_obstacles(ports, procs, nowhere, tmp_path: Path) -> None:
    """A camera publishing binary RGB-D frames on ppc/rgbd/<camera>; perception answers with obstacles."""
    from perception.frames import open_dataset
    from pipeline.protocol import RGBDMessage

    (pp,) = ports(1)
    summary = tmp_path / "perception.json"
    node = procs.start("-m", "pipeline.cli", "perception-node", "--rgbd-key", "ppc/rgbd/**", "--stride", "2",
                       "--listen", f"tcp/127.0.0.1:{pp}", "--connect", f"tcp/127.0.0.1:{nowhere}", "--summary", str(summary))  # fmt: skip
    frame = open_dataset(DATASET).read(0)
    depth_mm = np.round(frame.depth * 1000).astype(np.uint16)
    msg = RGBDMessage(frame.color, depth_mm, frame.intrinsics.fx, frame.intrinsics.fy, frame.intrinsics.cx, frame.intrinsics.cy,
                      1000.0, frame=42, stamp=time.time())  # fmt: skip
    bus = Bus(zenoh_config([], [f"tcp/127.0.0.1:{pp}"]), Keys(), "camera")
    sets: list[ObstacleSet] = []
    bus.subscribe("ppc/obstacles", lambda p, k: sets.append(ObstacleSet.from_bytes(p)))
    try:
        assert bus.wait_subscribed("ppc/rgbd/front", 30)
        bus.put("ppc/rgbd/front", msg.to_bytes()[:-10], block=True)  # truncated: rejected, the node goes on
        bus.put("ppc/rgbd/front", msg.to_bytes(), block=True)
        deadline = time.monotonic() + 60
        while not sets and time.monotonic() < deadline:
            time.sleep(0.05)
        assert sets, "no obstacle set for the live frame"
        got = sets[0]
        assert got.frame == 42 and got.ids()[0] == "table" and len(got.obstacles) > 3
        table = got.obstacles[0].shape
        assert abs(table.center[2] + 0.1) < 0.02  # the slab's top is the table plane, z = 0 in the base frame
    finally:
        bus.close()
    code, _, err = procs.stop(node)
    assert code == 0, err
    s = json.loads(summary.read_text())
    assert s["rejected_frames"] == 1 and s["published"] == 1


def ppc_run(*args: str, timeout: float = 150) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "pipeline.cli", "run", *args], capture_output=True, text=True,
                          timeout=timeout, cwd=REPO)  # fmt: skip


def test_bad_input_is_refused_before_any_node_starts(tmp_path: Path) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("")
    cases = [
        (["/nope"], "/nope: no such dataset"),
        ([str(DATASET), "--target", "nan", "0", "0.2"], "--target[0]"),
        ([str(DATASET), "--timeout", "-1"], "--timeout"),
        ([str(DATASET), "--plot", f"{blocker}/run.png"], "--plot"),
        ([str(DATASET), "--workdir", f"{blocker}/w"], "--workdir"),
        ([str(DATASET), "--rerun", f"save:{blocker}/x.rrd"], "--rerun"),
        ([str(DATASET), "--rerun", "connect:notaurl"], "not a Rerun URL"),
        ([str(DATASET), "--target-above", "obj1", "-0.1"], "HEIGHT"),
    ]
    for args, words in cases:
        t0 = time.monotonic()
        proc = ppc_run(*args)
        assert proc.returncode == 2 and "Traceback" not in proc.stderr, (args, proc.stderr)
        assert "ppc run: " in proc.stderr and words in proc.stderr, (args, proc.stderr)
        assert "motion node pid" not in proc.stderr and time.monotonic() - t0 < 15, args


def test_target_inside_the_table_ends_the_run_not_reached() -> None:
    t0 = time.monotonic()
    proc = ppc_run(str(DATASET), "--frames", "0", "--target", "0.45", "0", "-0.05", "--json")
    assert proc.returncode == 1, proc.stderr
    s = json.loads(proc.stdout)
    assert s["reached"] is False and s["status"] == "stopped" and "table" in s["detail"]
    assert "stopped for" in s["ended"] and time.monotonic() - t0 < 60  # not the 60 s timeout


def test_all_frames_bad_exits_1_with_the_cause_on_the_terminal(tmp_path: Path) -> None:
    bad = tmp_path / "bad"
    for sub in ("color", "depth"):
        (bad / sub).mkdir(parents=True)
        for name in sorted((DATASET / sub).iterdir())[:2]:
            (bad / sub / name.name).write_bytes(name.read_bytes()[:300])  # truncated images
    (bad / "camera.json").write_bytes((DATASET / "camera.json").read_bytes())
    proc = ppc_run(str(bad), "--json")
    assert proc.returncode == 1, proc.stderr
    s = json.loads(proc.stdout)
    assert s["frames"] == 0 and s["reached"] is False
    assert "truncated" in proc.stderr  # the perception node's reason, repeated by ppc run


def test_targets_from_what_was_seen() -> None:
    unknown = ppc_run(str(DATASET), "--frames", "0", "--target-above", "nosuch")
    assert unknown.returncode == 2 and "Traceback" not in unknown.stderr, unknown.stderr
    assert "ppc run: --target-above nosuch: no object 'nosuch'" in unknown.stderr and "obj1" in unknown.stderr
    # above the object nearest to a point over the middle of the table, 0.1 m over its top (the
    # tool avoids: 16 s to the target instead of 60 s; the whole arm's run is the end-to-end test's)
    proc = ppc_run(str(DATASET), "--frames", "0", "--target-near", "0.55", "-0.06", "0.2", "--target-height", "0.1",
                   "--avoid", "tool", "--json")  # fmt: skip
    assert proc.returncode in (0, 1) and "Traceback" not in proc.stderr, proc.stderr
    s = json.loads(proc.stdout)
    assert s["target_object"] and s["error"] is None
    assert f"above {s['target_object']}" in proc.stderr
    assert s["reached"] is True, s["detail"]
    assert np.linalg.norm(np.array(s["final_ee"]) - s["target"]) < 0.01
