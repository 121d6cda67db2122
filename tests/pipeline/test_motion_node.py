"""The motion node as a real process over Zenoh: a plain client, malformed messages, a restart,
stopping safely, targets, and the external (robot driver) mode. The test process plays perception."""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap
import time

import numpy as np
from node_peer import shape

from motion.avoidance import Obstacle
from pipeline.bus import Bus, zenoh_config
from pipeline.protocol import JointCommand, JointState, Keys, ObstacleSet, State, Target

START_EE = np.array([0.5032, 0.0, 0.4641])  # tool position at the default start joints
TARGET = (0.45, -0.35, 0.2)
TABLE = Obstacle("table", shape([0.5, 0.0, -0.1], [1.5, 1.5, 0.1], 2.0), gain=0.01)
BOX = Obstacle("box", shape([0.48, -0.18, 0.3], [0.05, 0.05, 0.08], 2.0), gain=0.1)


def motion_argv(listen: int, connect: int, *extra: str) -> list[str]:
    return ["-m", "pipeline.cli", "motion-node", "--listen", f"tcp/127.0.0.1:{listen}", "--connect",
            f"tcp/127.0.0.1:{connect}", "--hold-timeout", "1.0", *extra]  # fmt: skip


class Peer:
    """The test's own Zenoh session: publishes obstacles/targets, serves the latest set, reads states."""

    def __init__(self, listen: int, connect: int) -> None:
        self.bus = Bus(
            zenoh_config([f"tcp/127.0.0.1:{listen}"], [f"tcp/127.0.0.1:{connect}"]), Keys(), "perception"
        )
        self.states: list[State] = []
        self.latest: bytes | None = None
        self.seq = 0
        self.bus.subscribe("ppc/state", lambda p, k: self.states.append(State.from_bytes(p)))
        self.bus.serve_latest("ppc/obstacles", lambda: self.latest)

    def publish(self, *obstacles: Obstacle) -> None:
        self.latest = ObstacleSet(tuple(obstacles), seq=self.seq, frame=self.seq).to_bytes(clock=time.time)
        self.seq += 1
        self.bus.put("ppc/obstacles", self.latest)

    def wait_state(self, cond, timeout: float = 15.0, publish=None) -> State:
        deadline = time.monotonic() + timeout
        next_pub = 0.0
        while time.monotonic() < deadline:
            if publish is not None and time.monotonic() >= next_pub:
                self.publish(*publish)
                next_pub = time.monotonic() + 0.1
            for s in list(self.states):
                if cond(s):
                    return s
            time.sleep(0.02)
        last = self.states[-1] if self.states else None
        raise AssertionError(f"no state matched within {timeout} s; last: {last}")

    def close(self) -> None:
        self.bus.close()


PLAIN_CLIENT = textwrap.dedent(
    """
    # A client written only against docs/protocol.md: zenoh + json, no project imports.
    import json, sys, time
    import zenoh

    conf = zenoh.Config()
    conf.insert_json5("mode", '"peer"')
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("listen/endpoints", json.dumps([]))
    conf.insert_json5("connect/endpoints", json.dumps([sys.argv[1]]))
    states = []
    with zenoh.open(conf) as s:
        sub = s.declare_subscriber("ppc/state", lambda sample: states.append(json.loads(sample.payload.to_bytes())))
        obstacles = {"schema": 1, "seq": 0, "obstacles": [
            {"id": "table", "center": [0.5, 0.0, -0.1], "semi_axes": [1.5, 1.5, 0.1], "m": 2, "gain": 0.01},
            {"id": "box", "center": [0.48, -0.18, 0.3], "semi_axes": [0.05, 0.05, 0.08], "m": 2, "gain": 0.1}]}
        target = {"schema": 1, "position": [0.45, -0.35, 0.2]}
        deadline = time.time() + 20
        seen = None
        while time.time() < deadline and seen is None:
            obstacles["seq"] += 1
            obstacles["sent"] = time.time()
            s.put("ppc/obstacles", json.dumps(obstacles))
            s.put("ppc/target", json.dumps(target))
            time.sleep(0.1)
            for st in states:
                if st["status"] == "moving" and st["obstacles"] == ["table", "box"]:
                    seen = st
        replies = [json.loads(r.ok.payload.to_bytes()) for r in s.get("ppc/state", timeout=2.0) if r.ok]
        sub.undeclare()
    print(json.dumps({"state": seen, "queried": replies[0] if replies else None}))
    """
)


def test_plain_client_malformed_messages_restart_and_safe_stop(ports, procs) -> None:
    pm, pt = ports(2)
    # 1. a plain Zenoh client drives the node: obstacles + target in, state out
    motion = procs.start(*motion_argv(pm, pt))
    client = subprocess.run(
        [sys.executable, "-c", PLAIN_CLIENT, f"tcp/127.0.0.1:{pm}"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert client.returncode == 0, client.stderr
    out = json.loads(client.stdout)
    st = out["state"]
    assert st is not None, "the plain client never saw the motion moving with its obstacles"
    assert st["schema"] == 1 and st["target"] == [0.45, -0.35, 0.2] and len(st["joint_positions"]) == 7
    assert out["queried"]["schema"] == 1 and out["queried"]["status"] in ("moving", "holding", "reached")

    peer = Peer(pt, pm)
    try:
        # 2. 100 malformed messages of different kinds: counted by reason, the node keeps going
        good = json.loads(ObstacleSet((TABLE, BOX), seq=1).to_bytes())
        bad: list[bytes] = []
        for i in range(100):
            kind = i % 10
            d = json.loads(json.dumps(good))
            if kind == 0:
                raw = b"{not json" + bytes([i])
            elif kind == 1:
                raw = bytes([0xFF, 0xFE, i])
            elif kind == 2:
                d["schema"] = 2
            elif kind == 3:
                del d["seq"]
            elif kind == 4:
                d["obstacles"][1]["center"] = [0.1, 0.2]
            elif kind == 5:
                d["obstacles"][1]["semi_axes"] = [0.1, -1, 0.1]
            elif kind == 6:
                raw = json.dumps(d).replace("0.48", "NaN", 1).encode()
            elif kind == 7:
                d["obstacles"][1]["center"][0] = "x"
            elif kind == 8:
                d["obstacles"].append(d["obstacles"][1])  # duplicate id
            else:
                raw = b'{"schema": 1, "position": [1, 2]}'  # a target with 2 numbers
            if kind not in (0, 1, 6, 9):
                raw = json.dumps(d).encode()
            bad.append(raw)
        assert peer.bus.wait_subscribed("ppc/obstacles", 10)
        for i, raw in enumerate(bad):
            peer.bus.put("ppc/target" if i % 10 == 9 else "ppc/obstacles", raw, block=True)
            time.sleep(0.002)
        st = peer.wait_state(lambda s: s.rejected >= 100, publish=(TABLE, BOX))
        assert st.rejected == 100
        assert st.rejected_by_reason == {
            "parse": 20,
            "schema": 10,
            "missing": 10,
            "length": 20,
            "value": 20,
            "nonfinite": 10,
            "type": 10,
        }
        assert st.last_rejection.startswith("ppc/")
        assert motion.poll() is None and st.status in ("moving", "reached")

        # 3. a new obstacle around the current position: stop safely and say so; resume without it
        here = peer.states[-1].ee_position
        trap = Obstacle("trap", shape(here, [0.05, 0.05, 0.05], 1.0))
        st = peer.wait_state(lambda s: s.status == "stopped", publish=(TABLE, BOX, trap))
        assert "trap" in st.detail and "inside" in st.detail
        assert "trap" not in st.obstacles and "box" in st.obstacles  # the others stay avoided
        time.sleep(0.5)
        v = peer.wait_state(lambda s: s.seq > st.seq + 5, publish=(TABLE, BOX, trap))
        assert v.status == "stopped" and np.linalg.norm(v.ee_velocity) < 0.02  # at rest
        peer.wait_state(lambda s: s.status in ("moving", "reached") and s.seq > v.seq, publish=(TABLE, BOX))

        # 4. restart: the new process takes the current obstacles from the queryable at once
        peer.latest = ObstacleSet((TABLE, BOX), seq=99, frame=7).to_bytes(clock=time.time)  # no more puts
        motion.kill()
        motion.wait(5)
        peer.states.clear()
        motion = procs.start(*motion_argv(pm, pt, "--target", *map(str, TARGET)))
        first = peer.wait_state(lambda s: True)
        assert first.obstacles == ("table", "box") and first.obstacle_seq == 99 and first.obstacle_frame == 7
        # and with no obstacle set arriving it holds after the timeout
        st = peer.wait_state(lambda s: s.status == "holding", timeout=10)
        assert "no obstacle set" in st.detail
        # data returns: it resumes
        peer.wait_state(lambda s: s.status in ("moving", "reached") and s.seq > st.seq, publish=(TABLE, BOX))

        # 5. a new target at any time
        assert peer.bus.wait_subscribed("ppc/target", 10)
        peer.bus.put("ppc/target", Target(np.array([0.55, 0.3, 0.25])).to_bytes())
        st = peer.wait_state(lambda s: np.allclose(s.target, [0.55, 0.3, 0.25]), publish=(TABLE, BOX))
        assert st.status in ("moving", "reached")
        code, _, err = procs.stop(motion)
        assert code == 0, err
    finally:
        peer.close()


def test_external_robot_driver(ports, procs) -> None:
    """--external: nothing is commanded before the robot reports; then commands follow the motion."""
    pm, pt = ports(2)
    motion = procs.start(*motion_argv(pm, pt, "--external", "--no-wait", "--target", *map(str, TARGET)))
    peer = Peer(pt, pm)
    commands: list[JointCommand] = []
    peer.bus.subscribe("ppc/joint_command", lambda p, k: commands.append(JointCommand.from_bytes(p, 7)))
    try:
        st = peer.wait_state(lambda s: s.status == "waiting" and "joint state" in s.detail)
        time.sleep(0.3)
        assert commands == []
        q = np.radians([0.0, -20.0, 0.0, 90.0, 0.0, -70.0, 0.0])
        deadline = time.monotonic() + 20
        while time.monotonic() < deadline:  # a driver that follows each command exactly, at 500 Hz
            if commands:
                q = commands[-1].positions
            peer.bus.put("ppc/joint_state", JointState(q).to_bytes())
            time.sleep(0.002)
            if len(commands) > 1500:
                break
        assert len(commands) > 1500
        st = peer.wait_state(lambda s: s.status == "holding" and "joint state" in s.detail)  # driver stopped
        assert st.distance_to_target < 0.7
        seqs = [c.seq for c in commands[-100:]]
        assert seqs == sorted(seqs)
        code, _, err = procs.stop(motion)
        assert code == 0, err
    finally:
        peer.close()


def test_bad_start_is_a_clear_error(procs) -> None:
    p = procs.start(
        "-m", "pipeline.cli", "motion-node", "--start-joints-deg", "0", "200", "0", "0", "0", "0", "0"
    )
    _, err = p.communicate(timeout=60)
    code = p.returncode
    assert code == 2 and "start_joints_deg" in err and "outside its range" in err
