"""``ppc camera-node --realsense``: the bundled librealsense recording played as if live through the
SDK, end to end over Zenoh on loopback: camera node -> perception node -> obstacle sets -> motion node,
three real processes; and the refusals (no camera, no SDK)."""

from __future__ import annotations

import json
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from pipeline.bus import Bus, zenoh_config
from pipeline.protocol import Keys, ObstacleSet, RGBDMessage, State
from ppc_data import data_path

REPO = Path(__file__).resolve().parents[2]
RS_BAG = data_path("datasets", "realsense-d435-bag", "single_depth_color_640x480.bag")
rs = pytest.importorskip("pyrealsense2", reason="pyrealsense2 (extra 'realsense') is not installed")


def ep(port: int) -> str:
    return f"tcp/127.0.0.1:{port}"


FIRST_SET_WITHIN = 20.0  # s from the camera node's start to the first set applied by the motion node


def _ready(alive: dict[str, threading.Event], procs, nodes: dict, timeout: float = 180.0) -> None:
    """Both nodes' tokens (declared once warmed up: numba may compile for a minute on a cold cache)."""
    deadline = time.monotonic() + timeout
    for name, p in nodes.items():
        while not alive[name].wait(0.2):
            if p.poll() is not None or time.monotonic() > deadline:
                raise AssertionError(f"the {name} node never became ready:\n{procs.stop(p)[2]}")


@pytest.mark.serial  # time budgets from the camera start: run alone (Makefile)
def test_recording_played_through_camera_perception_and_motion_nodes(ports, procs, tmp_path: Path) -> None:
    """The sets reach the motion node fresh and are applied: the perception node warms up before it
    is ready (a first frame compiling kernels for 20 s gave a set 20 s old, refused as stale) and a
    looped playback whose SDK repeat stops is restarted (it went silent: no fresh set followed)."""
    if not RS_BAG.is_file():
        pytest.skip(f"{RS_BAG} not bundled")
    pp, pm, pc = ports(3)
    cam_summary, perc_summary = tmp_path / "camera.json", tmp_path / "perception.json"
    motion_summary = tmp_path / "motion.json"
    perception = procs.start("-m", "pipeline.cli", "perception-node", "--rgbd-key", "ppc/rgbd/**", "--stride", "2",
                             "--listen", ep(pp), "--connect", ep(pm), "--summary", str(perc_summary))  # fmt: skip
    motion = procs.start("-m", "pipeline.cli", "motion-node", "--target", "0.45", "-0.35", "0.2", "--hold-timeout", "5",
                         "--listen", ep(pm), "--connect", ep(pp), "--summary", str(motion_summary))  # fmt: skip
    bus = Bus(zenoh_config([], [ep(pp), ep(pm)]), Keys(), "test")
    alive = {"perception": threading.Event(), "motion": threading.Event()}
    bus.watch_alive(lambda node, up: up and node in alive and alive[node].set())
    sets: list[ObstacleSet] = []
    states: list[State] = []
    frames: list[RGBDMessage] = []  # the first one only (1.5 MB each), and every frame number
    numbers: set[int] = set()

    def on_frame(payload: bytes, key: str) -> None:
        msg = RGBDMessage.from_bytes(payload)
        numbers.add(msg.frame)
        if not frames:
            frames.append(msg)

    bus.subscribe("ppc/obstacles", lambda p, k: sets.append(ObstacleSet.from_bytes(p)))
    bus.subscribe("ppc/state", lambda p, k: states.append(State.from_bytes(p)))
    bus.subscribe("ppc/rgbd/**", on_frame)
    try:
        _ready(alive, procs, {"perception": perception, "motion": motion})
        t_camera = time.monotonic()
        camera = procs.start("-m", "pipeline.cli", "camera-node", "--realsense", "--playback", str(RS_BAG), "--loop",
                             "--camera", "d435", "--listen", ep(pc), "--connect", ep(pp), "--connect", ep(pm),
                             "--summary", str(cam_summary))  # fmt: skip
        deadline = t_camera + 90
        while time.monotonic() < deadline and not (
            sets and frames and any(s.obstacle_seq >= 0 for s in states)
        ):
            time.sleep(0.02)
        first_applied = time.monotonic() - t_camera
        applied = [s for s in states if s.obstacle_seq >= 0]
        assert sets and applied, (
            f"no obstacle set applied by the motion node ({len(sets)} sets on the wire); "
            f"last state {states[-1] if states else None}"
        )
        time.sleep(2.0)  # fresh sets keep coming: the playback loops, each set is applied
        later = [s for s in states if s.obstacle_seq > applied[-1].obstacle_seq]
    finally:
        bus.close()
    print(f"camera node start -> first set applied by the motion node: {first_applied:.2f} s")
    code, _, cam_err = procs.stop(camera)
    assert code == 0, cam_err
    for p in (perception, motion):
        code, _, err = procs.stop(p)
        assert code == 0, err
    assert first_applied < FIRST_SET_WITHIN, (
        f"first set applied {first_applied:.1f} s after the camera started"
    )
    assert later, "no newer set was applied in the 2 s after the first one"
    # the frames on the wire: depth aligned to colour by the SDK, so the colour intrinsics and size
    f = frames[0]
    assert f.color.shape == (480, 640, 3) and f.depth.shape == (480, 640) and f.depth.dtype.name == "uint16"
    assert f.fx == pytest.approx(613.204, abs=1e-3) and f.cx == pytest.approx(319.939, abs=1e-3)
    assert f.depth_scale == pytest.approx(1000.0, rel=1e-6) and f.T_base_camera is None
    assert (f.depth > 0).mean() > 0.5
    first = sets[0]
    assert first.ids()[0] == "table" and len(first.obstacles) >= 2 and first.frame in numbers
    assert applied[0].obstacles and set(applied[0].obstacles) <= {o.id for s in sets for o in s.obstacles}
    cam = json.loads(cam_summary.read_text())
    assert cam["published"] >= 1 and cam["key"] == "ppc/rgbd/d435" and cam["sizes"] == ["640x480"]
    perc = json.loads(perc_summary.read_text())
    assert perc["frames"] >= 1 and perc["published"] >= 1
    moved = json.loads(motion_summary.read_text())
    print(f"camera: {cam['published']} frames, {cam['playback_restarts']} playback restarts; perception: "
          f"{perc['frames']} frames, warm-up {perc['warm_up_s']} s, median {perc['perceive_ms_median']:.0f} ms; "
          f"motion: {moved.get('obstacle_sets_stale')} stale sets")  # fmt: skip


def test_without_a_camera_or_the_sdk_it_says_so_and_exits_2() -> None:
    ctx = rs.context()
    if len(ctx.query_devices()):
        pytest.skip("a RealSense camera is connected")
    ppc = [sys.executable, "-m", "pipeline.cli", "camera-node"]
    none = subprocess.run([*ppc, "--realsense"], capture_output=True, text=True, cwd=REPO, timeout=60)
    assert none.returncode == 2 and none.stderr.startswith("ppc camera-node: no RealSense camera connected")
    bad = subprocess.run([*ppc, "--realsense", "--playback", str(REPO / "README.md")], capture_output=True, text=True,
                         cwd=REPO, timeout=60)  # fmt: skip
    assert (
        bad.returncode == 2
        and "the RealSense SDK cannot start it" in bad.stderr
        and "Traceback" not in bad.stderr
    )
    hide = "import sys; sys.modules['pyrealsense2'] = None; from pipeline.cli import main; sys.exit(main(sys.argv[1:]))"
    nosdk = subprocess.run([sys.executable, "-c", hide, "camera-node", "--realsense"], capture_output=True, text=True,
                           cwd=REPO, timeout=60)  # fmt: skip
    assert (
        nosdk.returncode == 2
        and "pyrealsense2 (the RealSense SDK's Python wrapper) is not installed" in nosdk.stderr
    )
