"""Random obstacle sets across the whole valid ranges (and just outside them), changing every few
milliseconds, sent to one real motion node process (issue 14 items 1, 5): it never crashes, every
set outside the ranges is rejected with reason ``value``/``type``/``nonfinite`` and counted, and
the arm's tool never enters an obstacle it was given."""

from __future__ import annotations

import json
import time

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from node_peer import TARGET, Peer, motion_argv

from pipeline.protocol import ObstacleSet, ProtocolError

pytestmark = pytest.mark.serial  # real-time figures: run alone (Makefile)


def log_uniform(lo: float, hi: float) -> st.SearchStrategy[float]:
    import math

    return st.floats(math.log10(lo), math.log10(hi)).map(lambda e: 10.0**e)


VALID = {
    "center": st.lists(st.floats(-1e3, 1e3) | st.floats(-1.0, 1.0), min_size=3, max_size=3),
    "semi_axes": st.lists(log_uniform(1e-3, 1e3), min_size=3, max_size=3),
    "m": st.floats(1.0, 20.0),
    "gain": log_uniform(1e-6, 1e3),
    "eta": log_uniform(1e-4, 1e3),
}
INVALID = st.sampled_from(
    [
        ("m", 20.5),
        ("m", 300),
        ("eta", 1e-20),
        ("gain", 1e6),
        ("semi_axes", [1e-308, 1.0, 1.0]),
        ("center", [1e308, 0.0, 0.0]),
        ("center", [1e200, 0.0, 0.0]),
        ("m", True),
        ("id", ["x"]),
        ("semi_axes", [10**400, 1, 1]),
    ]  # fmt: skip
)


@st.composite
def obstacle(draw: st.DrawFn, i: int) -> dict:
    o = {"id": f"r{i}", **{k: draw(s) for k, s in VALID.items()}}
    if draw(st.booleans()):
        o["rotation"] = draw(st.lists(st.floats(-1.0, 1.0), min_size=4, max_size=4).filter(lambda q: sum(x * x for x in q) > 0.01))  # fmt: skip
    if draw(st.integers(0, 9)) == 0:
        key, value = draw(INVALID)
        o[key] = value
    return o


def test_random_sets_across_the_ranges(ports, procs) -> None:
    pm, pt = ports(2)
    motion = procs.start(*motion_argv(pm, pt, "--target", *map(str, TARGET), "--json", "--hold-timeout", "0"))
    peer = Peer(pt, pm)
    sent = {"n": 0, "rejected": 0}
    try:
        peer.wait_state(lambda s: s.status in ("waiting", "moving"), timeout=60)
        assert peer.bus.wait_subscribed("ppc/obstacles", 10)

        @settings(max_examples=300, deadline=None, suppress_health_check=list(HealthCheck), database=None)
        @given(st.integers(0, 6).flatmap(lambda n: st.tuples(*[obstacle(i) for i in range(n)])))
        def send(obstacles: tuple[dict, ...]) -> None:
            msg = json.dumps(
                {"schema": 1, "seq": sent["n"], "sent": time.time(), "obstacles": list(obstacles)}
            )
            try:
                ObstacleSet.from_bytes(msg)
            except ProtocolError:
                sent["rejected"] += 1
            peer.bus.put("ppc/obstacles", msg.encode(), block=True)
            sent["n"] += 1
            time.sleep(0.01)  # 100 sets/s: the rate the node sustains without shedding (docs/protocol.md)

        send()
        time.sleep(1.0)
        seen = peer.states[-1].seq
        st_ = peer.wait_state(lambda s: s.seq > seen)
        assert motion.poll() is None, "the node died"
        # every set was read (none shed unread), so every malformed one was rejected and counted
        assert st_.inputs.get("obstacle_sets_shed", 0) == 0, st_.inputs
        assert st_.rejected == sent["rejected"], (st_.rejected_by_reason, st_.last_rejection)
        assert set(st_.rejected_by_reason) <= {"value", "type", "nonfinite"}
        assert st_.inputs.get("intake_errors", 0) == 0 and "internal error" not in st_.detail
        code, out, err = procs.stop(motion)
        assert code == 0, err
        assert "Traceback" not in err
        summary = json.loads(out)
        assert not summary["penetrated"], summary["min_level"]
        assert summary["obstacle_sets_received"] == sent["n"]
    finally:
        peer.close()
