"""What a motion node process accepts, over real Zenoh: values outside the method's ranges and the
malformed messages of issue 14 (items 1, 5) rejected and counted by reason while it keeps moving;
stale sets not applied (item 10); nothing lost when its token appears, the target recovered after a
restart (item 4); a second node on a driven prefix refuses to start (item 14)."""

from __future__ import annotations

import json
import time

import numpy as np
from node_peer import TARGET, Peer, motion_argv, shape

from motion.avoidance import Obstacle
from pipeline.protocol import ObstacleSet, Target

TABLE = Obstacle("table", shape([0.5, 0.0, -0.1], [1.5, 1.5, 0.1], 2.0), gain=0.01)
BOX = Obstacle("box", shape([0.48, -0.18, 0.3], [0.05, 0.05, 0.08], 2.0), gain=0.1)
X = {"id": "x", "center": [0.5, 0.3, 0.3], "semi_axes": [0.05, 0.05, 0.05]}
ONE = Obstacle("one", shape([0.8, 0.4, 0.6], [0.05, 0.05, 0.05], 1.0), gain=1.0)  # m = 1, gain = 1
BIG = "1" + "0" * 399  # a 400-digit integer


def _set(seq: int, extra: dict | None = None, raw: str | None = None) -> bytes:
    good = json.loads(ObstacleSet((TABLE, BOX, ONE), seq=seq).to_bytes(clock=time.time))
    if extra is not None:
        good["obstacles"].append({**X, **extra})
    text = json.dumps(good)
    return (text.replace('"X"', raw) if raw else text).encode()


# (obstacle fields added to a valid set, or a raw literal for the "X" placeholder) -> reason
CASES: list[tuple[dict, str | None, str]] = [
    ({"m": 300}, None, "value"),
    ({"eta": 1e-20}, None, "value"),
    ({"semi_axes": [1e-200, 0.05, 0.05]}, None, "value"),
    ({"center": [1e200, 0.3, 0.3]}, None, "value"),
    ({"center": [1e308, 0.3, 0.3]}, None, "value"),
    ({"center": [3.0, 0.3, 0.3], "semi_axes": [1e-308, 1e-308, 1e-308]}, None, "value"),
    ({"gain": 1e6}, None, "value"),
    ({"id": ["x"]}, None, "type"),
    ({"id": {"x": 1}}, None, "type"),
    ({"center": "X"}, f"[{BIG}, 0.3, 0.3]", "nonfinite"),
    ({"semi_axes": "X"}, f"[0.05, {BIG}, 0.05]", "nonfinite"),
    ({"m": True}, None, "type"),
    ({"gain": False}, None, "type"),
    ({"appear_at": 1.0}, None, "value"),  # scene-file keys do not belong on the wire
    ({"center": "X"}, "[0.5, 0.3, 1e999]", "nonfinite"),
]


def test_out_of_range_and_malformed_sets_are_counted_while_moving(ports, procs) -> None:
    pm, pt = ports(2)
    motion = procs.start(*motion_argv(pm, pt, "--target", *map(str, TARGET)))
    peer = Peer(pt, pm)
    try:
        peer.wait_state(lambda s: s.status == "moving", publish=(TABLE, BOX, ONE))
        for i, (extra, raw, _) in enumerate(CASES):
            peer.bus.put("ppc/obstacles", _set(1000 + i, extra, raw), block=True)
            time.sleep(0.03)
            peer.publish(TABLE, BOX, ONE)
        # the current obstacles again with `true` where a number equal to it (1) was: never reused
        cached = json.loads(ObstacleSet((TABLE, BOX, ONE), seq=2000).to_bytes(clock=time.time))
        assert cached["obstacles"][2]["m"] == 1 and cached["obstacles"][2]["gain"] == 1
        cached["obstacles"][2]["m"] = True
        peer.bus.put("ppc/obstacles", json.dumps(cached).encode(), block=True)
        peer.bus.put("ppc/obstacles", b'{"schema": 1, "seq": 1e999, "obstacles": []}', block=True)
        peer.bus.put("ppc/obstacles", f'{{"schema": 1, "seq": {BIG}, "obstacles": []}}'.encode(), block=True)
        expected: dict[str, int] = {}
        for _, _, reason in CASES:
            expected[reason] = expected.get(reason, 0) + 1
        expected["type"] += 1  # the boolean of ``cached``
        expected["nonfinite"] += 1  # seq 1e999
        expected["value"] += 1  # seq of 400 digits
        total = sum(expected.values())
        st = peer.wait_state(lambda s: s.rejected >= total, publish=(TABLE, BOX, ONE))
        time.sleep(0.3)
        st = peer.wait_state(lambda s: s.seq > st.seq + 2, publish=(TABLE, BOX, ONE))
        assert st.rejected_by_reason == expected, st.last_rejection
        assert motion.poll() is None and st.status in ("moving", "reached")
        assert st.obstacles == ("table", "box", "one") and st.inputs.get("obstacle_sets_stale", 0) == 0

        # a set sent 5 s ago is not applied (and not counted as a latency of 5 s)
        gone = st.inputs.get("obstacle_sets_stale", 0)
        peer.publish(TABLE, sent=time.time() - 5.0)
        st = peer.wait_state(lambda s: s.inputs.get("obstacle_sets_stale", 0) > gone)
        assert st.obstacles == ("table", "box", "one") and (st.latency_ms or 0) < 1000
        assert "old" in st.last_rejection
        code, _, err = procs.stop(motion)
        assert code == 0, err
        assert "Traceback" not in err
    finally:
        peer.close()


def test_ready_when_alive_target_recovered_and_one_driver_per_prefix(ports, procs) -> None:
    pm, pt, p2 = ports(3)
    peer = Peer(pt, pm)
    target = Target(np.array([0.5, 0.2, 0.3]))
    served: list[bytes] = []
    peer.bus.serve_latest("ppc/target", lambda: served[-1] if served else None)  # the client keeps it
    try:
        alive: list[bool] = []
        peer.bus.watch_alive(lambda node, up: alive.append(up) if node == "motion" else None)
        for attempt in range(2):
            alive.clear()
            motion = procs.start(*motion_argv(pm, pt, "--no-recover"))
            deadline = time.monotonic() + 30
            while not any(alive) and time.monotonic() < deadline:
                time.sleep(0.001)
            assert any(alive), "the motion node never became alive"
            # sent exactly once, the moment the token appears: nothing may be lost
            peer.publish(TABLE)
            peer.bus.put("ppc/target", target.to_bytes())
            st = peer.wait_state(lambda s: s.status == "moving" and np.allclose(s.target, target.position))
            assert st.obstacles == ("table",), attempt
            procs.stop(motion)
            peer.states.clear()

        # the node serves the target it pursues; a restarted node recovers it from the client's queryable
        motion = procs.start(*motion_argv(pm, pt))
        peer.bus.wait_for("motion", 30)
        peer.bus.put("ppc/target", target.to_bytes())
        peer.wait_state(lambda s: np.allclose(s.target, target.position), publish=(TABLE,))
        replies = [json.loads(r) for r in peer.bus.get("ppc/target", timeout=2.0)]
        assert any(r.get("position") == [0.5, 0.2, 0.3] for r in replies), replies
        served.append(target.to_bytes())
        motion.kill()
        motion.wait(5)
        peer.states.clear()
        motion = procs.start(*motion_argv(pm, pt))
        first = peer.wait_state(lambda s: True)
        assert np.allclose(first.target, target.position)  # no re-send needed
        peer.wait_state(lambda s: s.status == "moving", publish=(TABLE,))

        # a second motion node on the same prefix: refused, with the reason; the first keeps going
        second = procs.start(*motion_argv(p2, pt))
        _, err = second.communicate(timeout=60)
        assert second.returncode == 2 and "already driven" in err, err
        assert motion.poll() is None
        code, _, err = procs.stop(motion)
        assert code == 0, err
    finally:
        peer.close()


def test_two_nodes_started_at_once_leave_one_driver(ports, procs) -> None:
    pa, pb, pt = ports(3)
    peer = Peer(pt, pa)
    try:
        a = procs.start(*motion_argv(pa, pt, "--connect", f"tcp/127.0.0.1:{pb}"))
        b = procs.start(*motion_argv(pb, pt, "--connect", f"tcp/127.0.0.1:{pa}"))
        deadline = time.monotonic() + 60
        while a.poll() is None and b.poll() is None and time.monotonic() < deadline:
            time.sleep(0.1)
        time.sleep(2.0)  # the survivor keeps running
        codes = [p.poll() for p in (a, b)]
        assert codes.count(None) == 1 and codes.count(2) == 1, codes
        loser = a if codes[0] == 2 else b
        _, err = loser.communicate(timeout=10)
        assert "already driven" in err, err
        survivor = b if loser is a else a
        code, _, err = procs.stop(survivor)
        assert code == 0, err
    finally:
        peer.close()
