"""The motion node's whole-arm avoidance and perception warnings, as real processes over Zenoh (issue
11 item 4, issue 10 item 2): an obstacle where the forearm passes but the tool path is free 0.2 m
away; ``--avoid arm`` (the default) keeps every reported link clearance above zero, kinematic and
``--external``, ``--avoid tool`` drives the forearm into it. A set's warnings reach the state and
the recording; a set without clears them."""

from __future__ import annotations

import json
import threading
import time

import numpy as np
import pytest
from node_peer import TARGET, Peer, motion_argv, shape

import pipeline.recording as R
from motion.avoidance import Obstacle
from pipeline.protocol import JointState, ObstacleSet, State
from pipeline.recording import read_recording
from pipeline.recording.paths import PERCEPTION_WARNINGS

# the table the arm stands on (top at z = 0) and a ball where the forearm passes on the way from the
# default start to TARGET with the tool alone (measured: link_4_0 0.11 m deep at 3.75 s); the tool's
# straight path passes 0.21 m from its surface
TABLE = Obstacle("table", shape([0.5, 0.0, -0.1], [1.5, 1.5, 0.1], 2.0), gain=0.01)
ELBOW_CENTRE, ELBOW_RADIUS = np.array([0.29, -0.16, 0.55]), 0.05
ELBOW = Obstacle("elbow", shape(ELBOW_CENTRE, [ELBOW_RADIUS] * 3, 1.0), gain=0.1)
RUN = 8.0  # s of motion watched


def _moving(states: list[State]) -> list[State]:
    """States with both obstacles applied (link clearance measured against the ball)."""
    return [s for s in states if "elbow" in s.obstacles and s.min_link_clearance is not None]


def _link(s: State) -> float:
    assert s.min_link_clearance is not None
    return s.min_link_clearance


def _run(ports, procs, *extra: str) -> tuple[list[State], dict]:
    pm, pt = ports(2)
    motion = procs.start(*motion_argv(pm, pt, "--target", *map(str, TARGET), "--json", *extra))
    peer = Peer(pt, pm)
    try:
        first = peer.wait_state(lambda s: s.status == "moving", timeout=60, publish=(TABLE, ELBOW))
        end = time.monotonic() + RUN
        while time.monotonic() < end:
            peer.publish(TABLE, ELBOW)
            time.sleep(0.1)
        code, out, err = procs.stop(motion)
        assert code == 0, err
        return [s for s in peer.states if s.seq >= first.seq], json.loads(out)
    finally:
        peer.close()


def test_whole_arm_keeps_the_forearm_out_where_the_tool_alone_does_not(ports, procs) -> None:
    arm, arm_summary = _run(ports, procs)  # the default: --avoid arm
    tool, tool_summary = _run(ports, procs, "--avoid", "tool")
    for states in (arm, tool):
        assert len(_moving(states)) > 0.8 * 20 * RUN  # ~20 states/s, each with the link clearance
    # the tool's own path is free: >= 0.1 m from the ball in both modes
    for states in (arm, tool):
        assert min(np.linalg.norm(s.ee_position - ELBOW_CENTRE) - ELBOW_RADIUS for s in states) > 0.1
    low_arm = min(_link(s) for s in _moving(arm))
    low_tool = min(_moving(tool), key=_link)
    print("whole arm:", low_arm, arm_summary["min_link_clearance"], arm_summary["min_link_clearance_cycles"],
          "tool:", _link(low_tool), low_tool.min_link_clearance_at)  # fmt: skip
    assert all(s.avoid == "arm" for s in arm) and all(s.avoid == "tool" for s in tool)
    assert low_arm > 0.0, "a link entered an obstacle with whole-arm avoidance"
    assert arm_summary["min_link_clearance"] > 0.0 and arm_summary["min_link_clearance_cycles"] > 0.0
    assert not arm_summary["penetrated"]  # and the tool stayed out as well
    assert _link(low_tool) < -0.02, "the forearm was expected inside the ball"
    assert low_tool.min_link_clearance_at == {"link": "link_4_0", "obstacle": "elbow"}
    assert tool_summary["min_link_clearance"] < -0.02 and tool_summary["min_link_clearance_cycles"] is None
    # the whole arm made progress towards the target (it need not reach it around the ball)
    assert np.linalg.norm(arm[-1].ee_position - np.array(TARGET)) < 0.5 * np.linalg.norm(
        arm[0].ee_position - np.array(TARGET)
    )


@pytest.mark.serial  # a 500 Hz driver thread: a CPU-starved 0.1 s pause is a stale joint state (run alone)
def test_whole_arm_external_driver_following_the_commands(ports, procs) -> None:
    pm, pt = ports(2)
    # the node at normal priority: its SCHED_FIFO loop and callback threads starved this test's
    # driver (a normal-priority Python thread) for up to 0.1 s on 2 cores, a stale joint state or
    # a lagging echo (measured: 1 run in 4 failed with them, none in 8 without)
    argv = motion_argv(pm, pt, "--external", "--no-realtime", "--target", *map(str, TARGET), "--json")
    motion = procs.start(*argv)
    peer = Peer(pt, pm, commands=True)
    stop = threading.Event()

    def driver() -> None:  # a position-controlled arm at ~500 Hz that follows each command exactly
        q = np.radians([0.0, -20.0, 0.0, 90.0, 0.0, -70.0, 0.0])
        while not stop.is_set():
            if peer.commands:
                q = peer.commands[-1].positions
            peer.bus.put("ppc/joint_state", JointState(q, stamp=time.time()).to_bytes())
            time.sleep(0.002)

    thread = threading.Thread(target=driver, daemon=True)
    try:
        thread.start()
        first = peer.wait_state(lambda s: s.status == "moving", timeout=60, publish=(TABLE, ELBOW))
        end = time.monotonic() + RUN
        while time.monotonic() < end:
            peer.publish(TABLE, ELBOW)
            time.sleep(0.1)
        stop.set()
        thread.join(2)
        code, out, err = procs.stop(motion)
        assert code == 0, err
        summary = json.loads(out)
        states = _moving([s for s in peer.states if s.seq >= first.seq])
        assert len(states) > 0.8 * 20 * RUN
        assert all(s.status in ("moving", "reached") for s in states), {s.detail for s in states}
        assert min(_link(s) for s in states) > 0.0  # measured on the reported joints
        assert summary["min_link_clearance"] > 0.0 and summary["min_link_clearance_cycles"] > 0.0
        assert summary["gap_faults"] == 0
        travelled = np.linalg.norm(states[-1].ee_position - states[0].ee_position)
        assert travelled > 0.1, "the driven arm did not move"
    finally:
        stop.set()
        peer.close()


def test_perception_warnings_reach_the_state_and_the_recording(ports, procs, tmp_path) -> None:
    pm, pt = ports(2)
    rrd = tmp_path / "motion.rrd"
    motion = procs.start(
        *motion_argv(pm, pt, "--target", *map(str, TARGET), "--rerun", f"save:{rrd}", "--json")
    )
    peer = Peer(pt, pm)
    warned = ("support surface doubtful: no plane within 45 deg of up", "robot in view without joints")

    def publish(warnings: tuple[str, ...]) -> None:
        msg = ObstacleSet((TABLE,), seq=peer.seq, frame=peer.seq, warnings=warnings)
        peer.latest = msg.to_bytes(clock=time.time)
        peer.seq += 1
        peer.bus.put("ppc/obstacles", peer.latest)

    def wait(cond, warnings: tuple[str, ...]) -> State:
        end = time.monotonic() + 30
        while time.monotonic() < end:
            publish(warnings)
            time.sleep(0.1)
            for s in list(peer.states):
                if cond(s):
                    return s
        raise AssertionError(f"no state matched; last {peer.states[-1] if peer.states else None}")

    try:
        st = wait(lambda s: s.perception_warnings == warned and s.obstacle_seq >= 0, warned)
        assert st.status in ("moving", "reached", "waiting")
        n = len(peer.states)
        cleared = wait(lambda s: s.obstacle_seq >= 0 and not s.perception_warnings and s.seq > st.seq, ())
        assert all(s.perception_warnings in (warned, ()) for s in peer.states[n:])
        again = wait(lambda s: s.perception_warnings == warned[:1] and s.seq > cleared.seq, warned[:1])
        end = time.monotonic() + 1.0  # a second of motion for the recording's link clearance plot
        while time.monotonic() < end:
            publish(warned[:1])
            time.sleep(0.1)
        code, out, err = procs.stop(motion)
        assert code == 0, err
        assert json.loads(out)["perception_warnings"] == [warned[0]]
        assert again.perception_warnings == warned[:1]
    finally:
        peer.close()
    entities = read_recording(rrd)
    texts = [str(t) for t in entities[PERCEPTION_WARNINGS].values("TextLog:text") if t is not None]
    # warned, cleared, warned again: the lines in that order (logged on change only)
    assert texts == [*warned, "no perception warnings", warned[0]], texts
    links = [v for v in entities[R.LINK_CLEARANCE].values("Scalars:scalars") if v is not None]
    speeds = [v for v in entities[R.SPEED].values("Scalars:scalars") if v is not None]
    assert len(links) == len(speeds) > 25 and min(float(np.min(v)) for v in links) > 0.0
