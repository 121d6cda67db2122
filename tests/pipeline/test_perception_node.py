"""The perception node in real processes over real Zenoh on loopback: ready when alive (a frame
sent the moment ``ppc/alive/perception`` appears is perceived), the frame's warnings on the wire,
the perception state (counts, rejections by reason, warnings, coverage, joints) published and
served, and the self-filter fed live by ``ppc/joint_state`` or the motion node's ``ppc/state``."""

from __future__ import annotations

import json
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from motion.robot import load_robot
from perception.frames import open_dataset
from perception.synthetic import paper_scene
from perception.synthetic_arm import write_arm_dataset
from pipeline.bus import Bus, zenoh_config
from pipeline.protocol import JointState, Keys, ObstacleSet, RGBDMessage, State
from pipeline.protocol.perception_state import PerceptionState

Q_IN_VIEW = np.radians([0, -40, 0, 70, 0, -50, 0])  # over the paper scene's table, clear of its objects


@pytest.fixture(scope="module")
def arm_dataset(tmp_path_factory) -> Path:
    """One frame of the paper scene with the LWR4+ in view (camera pose given, no joints in it)."""
    robot = load_robot("lwr4plus")
    root = tmp_path_factory.mktemp("arm") / "arm"
    return write_arm_dataset(root, paper_scene(), robot, Q_IN_VIEW, joints_known=False)


def _message(root: Path, stamp: float, index: int = 7) -> RGBDMessage:
    frame = open_dataset(root).read(0)
    i = frame.intrinsics
    depth = np.round(frame.depth * 1000).astype(np.uint16)
    return RGBDMessage(frame.color, depth, i.fx, i.fy, i.cx, i.cy, 1000.0, frame=index, stamp=stamp,
                       T_base_camera=frame.T_base_camera)  # fmt: skip


def _live_node(procs, port: int, nowhere: int, *extra: str):
    return procs.start("-m", "pipeline.cli", "perception-node", "--rgbd-key", "ppc/rgbd/**",
                       "--listen", f"tcp/127.0.0.1:{port}", "--connect", f"tcp/127.0.0.1:{nowhere}", *extra)  # fmt: skip


def _wait(cond, timeout: float) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if cond():
            return True
        time.sleep(0.01)
    return False


def _alive(client, procs, node, timeout: float = 180.0) -> None:
    """Wait for the node's token (its numba kernels may compile first on a loaded machine)."""
    deadline = time.monotonic() + timeout
    while not client.alive.wait(0.2):
        if node.poll() is not None or time.monotonic() > deadline:
            raise AssertionError(f"the perception node never became alive:\n{procs.stop(node)[2]}")


class Client:
    """A plain Zenoh session connected to the node: obstacle sets and perception states received."""

    def __init__(self, port: int) -> None:
        self.bus = Bus(zenoh_config([], [f"tcp/127.0.0.1:{port}"]), Keys(), "client")
        self.sets: list[ObstacleSet] = []
        self.states: list[PerceptionState] = []
        self.alive = threading.Event()
        self.bus.subscribe("ppc/obstacles", lambda p, k: self.sets.append(ObstacleSet.from_bytes(p)))
        self.bus.subscribe(
            "ppc/perception/state", lambda p, k: self.states.append(PerceptionState.from_bytes(p))
        )
        self.bus.watch_alive(lambda node, up: up and node == "perception" and self.alive.set())

    def close(self) -> None:
        self.bus.close()


def test_a_frame_sent_when_alive_appears_is_perceived(ports, procs, nowhere, arm_dataset) -> None:
    """Issue 14 item 4: the token is declared once the subscribers and queryables are up."""
    for attempt in range(3):
        (port,) = ports(1)
        client = Client(port)
        try:
            node = _live_node(procs, port, nowhere, "--stride", "2")
            _alive(client, procs, node)
            client.bus.put("ppc/rgbd/front", _message(arm_dataset, time.time(), attempt).to_bytes())
            if not _wait(client.sets.__len__, 30):
                raise AssertionError(f"attempt {attempt}: the first frame was lost:\n{procs.stop(node)[2]}")
            assert client.sets[0].frame == attempt
            replies = client.bus.get("ppc/perception/state", timeout=5.0)  # the state is served too
            assert replies and PerceptionState.from_bytes(replies[0]).frames == 1
        finally:
            client.close()
        code, _, err = procs.stop(node)
        assert code == 0, err


def test_warnings_and_state_on_the_wire(ports, procs, nowhere, arm_dataset, tmp_path) -> None:
    """The arm is in view and no joints are known: the set carries the warning, and so does the
    perception state; a malformed RGB-D message is counted there by reason."""
    (port,) = ports(1)
    summary = tmp_path / "perception.json"
    client = Client(port)
    try:
        node = _live_node(procs, port, nowhere, "--joints", "none", "--summary", str(summary))
        _alive(client, procs, node)
        client.bus.put("ppc/rgbd/front", b"PPCD-not-a-frame", block=True)
        assert _wait(lambda: any(s.rejected for s in client.states), 10)
        client.bus.put("ppc/rgbd/front", _message(arm_dataset, time.time()).to_bytes(), block=True)
        assert _wait(lambda: client.sets, 30)
        got = client.sets[0]
        assert any("in view" in w and "joint positions are not known" in w for w in got.warnings)
        assert _wait(lambda: any(s.frames == 1 for s in client.states), 10)
        state = [s for s in client.states if s.frames == 1][-1]
        assert state.rejected == 1 and sum(state.rejected_by_reason.values()) == 1
        assert state.joints == "none" and state.last_frame == 7 and state.warnings == got.warnings
        assert state.coverage is not None and 0.99 <= state.coverage <= 1.0
        assert state.robot_points is not None and state.robot_points > 500  # the base column, always
    finally:
        client.close()
    code, _, err = procs.stop(node)
    assert code == 0, err
    s = json.loads(summary.read_text())
    assert s["rejected_frames"] == 1 and s["warned_frames"] == 1 and s["published"] == 1


@pytest.mark.parametrize("source", ["joint_state", "state"])
def test_live_joints_remove_the_arm(ports, procs, nowhere, arm_dataset, source) -> None:
    """Joint positions from the driver (joint_state) or the motion node (state), matched to the
    frame's stamp: the whole arm is removed and no warning is given; a frame stamped long before
    any joint sample gets the warning instead."""
    (port,) = ports(1)
    client = Client(port)
    stop = threading.Event()

    def publish_joints() -> None:
        seq = 0
        while not stop.is_set():
            now = time.time()
            if source == "joint_state":
                payload = JointState(Q_IN_VIEW, seq=seq, stamp=now).to_bytes()
            else:
                zeros = np.zeros(3)
                payload = State(0.0, "waiting", Q_IN_VIEW, zeros, zeros, seq=seq, stamp=now).to_bytes()
            client.bus.put(f"ppc/{source}", payload)
            seq += 1
            time.sleep(0.01)

    thread = threading.Thread(target=publish_joints, daemon=True)
    try:
        node = _live_node(procs, port, nowhere, "--joints", source)
        _alive(client, procs, node)
        thread.start()
        time.sleep(0.5)  # joint samples around the frame's stamp
        client.bus.put("ppc/rgbd/front", _message(arm_dataset, time.time() - 0.2, 1).to_bytes(), block=True)
        assert _wait(lambda: client.sets, 30)
        assert not [w for w in client.sets[0].warnings if "robot" in w], client.sets[0].warnings
        assert _wait(lambda: any(s.frames == 1 for s in client.states), 10)
        state = [s for s in client.states if s.frames == 1][-1]
        assert state.joints == source and state.robot_points is not None and state.robot_points > 3000
        client.bus.put("ppc/rgbd/front", _message(arm_dataset, time.time() - 60.0, 2).to_bytes(), block=True)
        assert _wait(lambda: len(client.sets) == 2, 30)
        assert any("joint positions are not known" in w for w in client.sets[1].warnings)
    finally:
        stop.set()
        if thread.is_alive():
            thread.join(timeout=5)  # its last put before the session closes (no put on a closed one)
        client.close()
    code, _, err = procs.stop(node)
    assert code == 0, err


def test_bad_self_filter_options_exit_2(ports, procs) -> None:
    for args, needle in (
        (["--padding", "-0.01"], "--padding"),
        (["--held-object", "0"], "--held-object"),
        (["--joint-max-age", "0"], "--joint-max-age"),
        (["--robot", "no_such_robot"], "no_such_robot"),
    ):
        p = procs.start("-m", "pipeline.cli", "perception-node", "--rgbd-key", "ppc/rgbd/**",
                        "--listen", f"tcp/127.0.0.1:{ports(1)[0]}", *args)  # fmt: skip
        code, _, err = _finish(p)
        assert code == 2, (args, err)
        assert err.startswith("ppc perception-node: ") and needle in err and "Traceback" not in err


def _finish(p):
    out, err = p.communicate(timeout=60)
    return p.returncode, out, err
