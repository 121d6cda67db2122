"""``ppc motion-node --external`` as a real process over Zenoh, the test playing the robot driver:
no motion without a target (issue 14 item 2), an empty obstacle set starts a motion (item 6), a
stuck arm is noticed and held (item 3), stale joint states hold (item 10)."""

from __future__ import annotations

import json
import time

import numpy as np
from node_peer import START_Q, TARGET, Peer, motion_argv

from pipeline.protocol import JointState, Target

OFFSET_Q = START_Q + np.array([0.15, -0.1, 0.2, 0.12, -0.18, 0.1, 0.2])  # 0.1-0.2 rad from the default start
VMAX = np.radians([110.0, 110.0, 128.0, 128.0, 204.0, 184.0, 184.0])  # LWR4+ URDF speed limits


def drive(peer: Peer, seconds: float, q: np.ndarray, follow: bool = False, stamp_offset: float = 0.0) -> None:
    """A driver at ~500 Hz: reports ``q`` (frozen) or follows each command exactly."""
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        if follow and peer.commands:
            q = peer.commands[-1].positions
        peer.bus.put("ppc/joint_state", JointState(q, stamp=time.time() + stamp_offset).to_bytes())
        time.sleep(0.002)


def test_no_target_commands_the_measured_state_then_an_empty_set_starts(ports, procs) -> None:
    pm, pt = ports(2)
    motion = procs.start(*motion_argv(pm, pt, "--external"))
    peer = Peer(pt, pm, commands=True)
    try:
        peer.wait_state(lambda s: s.status == "waiting" and "joint state" in s.detail)
        drive(peer, 1.5, OFFSET_Q)
        assert len(peer.commands) > 1000
        for c in peer.commands:  # every command: exactly the measured joints, at rest
            assert np.array_equal(c.positions, OFFSET_Q) and not np.any(c.velocities)
        st = peer.states[-1]
        assert st.status == "waiting" and "target" in st.detail

        # an empty obstacle set and a target: the motion starts from where the arm is
        n0 = len(peer.commands)
        assert peer.bus.wait_subscribed("ppc/target", 10)
        peer.bus.put(
            "ppc/obstacles",
            json.dumps({"schema": 1, "seq": 1, "sent": time.time(), "obstacles": []}).encode(),
        )
        peer.bus.put("ppc/target", Target(np.array(TARGET)).to_bytes())
        drive(peer, 1.5, follow=True, q=OFFSET_Q)
        moved = peer.commands[n0:]
        assert any(s.status == "moving" for s in peer.states), [s.detail for s in peer.states[-3:]]
        q = np.array([c.positions for c in moved])
        first = np.argmax(np.any(q != OFFSET_Q, axis=1))
        steps = np.abs(np.diff(q[first - 1 :], axis=0))
        # a command against the one published just before it (consecutive seq: the test's own
        # subscriber may lose a few under load, and a step over a lost one spans several periods)
        seq = np.array([c.seq for c in moved[first - 1 :]])
        next_one = np.diff(seq) == 1
        assert next_one.mean() > 0.9, "the driver lost more than 10 % of the commands"
        assert np.all(steps[next_one] <= VMAX * 0.001 * 1.05 + 1e-9), (
            "a command moved a joint faster than its limit"
        )
        assert np.max(np.abs(q[first] - OFFSET_Q)) < 0.005  # no jump at the start
        assert np.linalg.norm(moved[-1].positions - OFFSET_Q) > 0.01  # and it does move
        code, _, err = procs.stop(motion)
        assert code == 0, err
    finally:
        peer.close()


def test_stuck_arm_is_held_and_stale_joint_states_hold(ports, procs) -> None:
    pm, pt = ports(2)
    motion = procs.start(*motion_argv(pm, pt, "--external", "--no-wait", "--target", *map(str, TARGET)))
    peer = Peer(pt, pm, commands=True)
    try:
        peer.wait_state(lambda s: s.status == "waiting")
        drive(peer, 2.0, START_Q)  # fresh joint states, frozen: the arm does not follow
        held = [s for s in peer.states if s.status == "holding" and "does not follow" in s.detail]
        assert held, [(s.status, s.detail) for s in peer.states[-5:]]
        assert "0.05 rad" in held[0].detail and held[0].inputs["gap_faults"] >= 1
        gap = max(float(np.max(np.abs(c.positions - START_Q))) for c in peer.commands)
        assert gap <= 0.05 + 0.004  # never more than the threshold (plus one cycle) from the arm

        # joint states stamped 5 s ago are too old: holding, whatever their arrival time
        peer.states.clear()
        drive(peer, 0.5, START_Q, stamp_offset=-5.0)
        st = peer.wait_state(lambda s: s.status == "holding" and "old" in s.detail)
        assert "joint state" in st.detail
        code, _, err = procs.stop(motion)
        assert code == 0, err
    finally:
        peer.close()
