"""Stops and surfaces on a real motion node process over Zenoh: "stopped" is at rest (issue 14
item 7), a stop is released when its condition clears, not by the move tolerance (item 15), and
targets and starts 0-5 mm from a surface neither penetrate nor command absurd speeds (item 12)."""

from __future__ import annotations

import time

import numpy as np
from node_peer import START_EE, TARGET, Peer, motion_argv, shape

from motion.avoidance import Obstacle
from pipeline.protocol import Target

TABLE = Obstacle("table", shape([0.5, 0.0, -0.1], [1.5, 1.5, 0.1], 2.0), gain=0.01)


def test_stopped_is_at_rest_and_released_when_the_condition_clears(ports, procs) -> None:
    pm, pt = ports(2)
    motion = procs.start(*motion_argv(pm, pt, "--target", *map(str, TARGET)))
    peer = Peer(pt, pm)
    try:
        peer.wait_state(
            lambda s: s.status == "moving" and bool(np.linalg.norm(s.ee_velocity) > 0.05), publish=(TABLE,)
        )
        here = peer.states[-1].ee_position
        trap = Obstacle("trap", shape(here, [0.05] * 3, 1.0))  # around the moving tool
        t0 = time.monotonic()
        st = peer.wait_state(lambda s: s.status == "stopped", publish=(TABLE, trap))
        i = peer.states.index(st)
        assert peer.arrivals[i] - t0 < 0.5 + 0.3  # braking lasts at most brake_time (0.5 s)
        assert "trap" in st.detail and "inside" in st.detail
        braking = [s for s in peer.states[:i] if s.status == "holding" and s.detail.startswith("braking: ")]
        assert braking and "trap" in braking[0].detail  # while braking it says so, and not "stopped"
        time.sleep(1.0)
        rest = peer.wait_state(lambda s: s.seq > st.seq + 10, publish=(TABLE, trap))
        assert rest.status == "stopped"
        after = [s for s in peer.states if s.seq >= st.seq]
        assert max(np.linalg.norm(s.ee_position - st.ee_position) for s in after) < 1e-6  # at rest
        assert all(not np.any(s.ee_velocity) for s in after)

        # now a trap whose surface is 1 mm beyond the resting tool: it stays stopped ...
        here = rest.ee_position
        trap = Obstacle("trap", shape(here + [0.049, 0.0, 0.0], [0.05] * 3, 1.0))
        st = peer.wait_state(lambda s: s.status == "stopped" and s.seq > rest.seq + 5, publish=(TABLE, trap))
        assert "trap" in st.detail
        # ... until it moves 1.5 mm (below the 2 mm move tolerance) and no longer contains the tool
        moved = Obstacle("trap", shape(here + [0.0505, 0.0, 0.0], [0.05] * 3, 1.0))
        assert moved.shape.level(rest.ee_position) > 1.0
        peer.wait_state(lambda s: s.status == "moving" and s.seq > st.seq, publish=(TABLE, moved))
        code, _, err = procs.stop(motion)
        assert code == 0, err
    finally:
        peer.close()


def _safe(states: list, name: str) -> None:
    run = [s for s in states if name in s.obstacles and s.min_level is not None]
    assert run, f"no state with {name}: {[(s.status, s.detail, s.obstacles) for s in states[-3:]]}"
    assert min(s.min_level for s in run) >= 1.0, "the arm's tool entered the obstacle"
    assert max(np.linalg.norm(s.ee_velocity) for s in run) < 2.0, "absurd commanded speed"


def test_targets_and_starts_near_a_surface(ports, procs) -> None:
    """A target 1 mm outside a sphere of radius 0.125 m (gain 0.1); then starts 0.5-5 mm from one."""
    pm, pt = ports(2)
    target = np.array(TARGET)
    direction = (START_EE - target) / np.linalg.norm(START_EE - target)
    centre = target - direction * (0.125 + 0.001)  # beyond the target, seen from the start
    ball = Obstacle("ball", shape(centre, [0.125] * 3, 1.0), gain=0.1)
    assert 1.0 < ball.shape.level(target) <= 1.0 + 0.001 / 0.125 + 1e-9
    # the tool point's barrier near a surface: with the whole arm the flange housing (a capsule of
    # radius 0.04 m ending 10 mm behind the tool point) keeps its margin from the ball, and a
    # target 1 mm from the surface is out of its reach by construction (tested in test_motion_node_arm)
    motion = procs.start(*motion_argv(pm, pt, "--target", *map(str, TARGET), "--json", "--avoid", "tool"))
    peer = Peer(pt, pm)
    try:
        peer.wait_state(lambda s: s.status == "reached", timeout=40, publish=(ball,))
        _safe(peer.states, "ball")
        assert peer.bus.wait_subscribed("ppc/target", 10)
        goal = np.array([0.55, 0.3, 0.25])
        for gap in (0.0005, 0.002, 0.005):
            # no set for the hold timeout: at rest, where the next motion starts from exactly
            rest = peer.wait_state(lambda s: s.status == "holding" and not s.detail.startswith("braking"))
            here = rest.ee_position
            away = goal - here + np.array([0.0, 0.0, 0.05])  # not aligned with the target: no trap
            away /= np.linalg.norm(away)
            near = Obstacle("near", shape(here + away * (0.06 + gap), [0.06] * 3, 1.0), gain=0.1)
            assert 0.0 < near.shape.level(here) - 1.0 < gap / 0.06 + 1e-9
            n0 = len(peer.states)
            peer.publish(near)
            peer.bus.put("ppc/target", Target(goal).to_bytes())
            end = time.monotonic() + 4.0
            while time.monotonic() < end:
                peer.publish(near)
                time.sleep(0.05)
            _safe(peer.states[n0:], "near")
            assert any(s.status == "moving" for s in peer.states[n0:])
            peer.bus.put("ppc/target", Target(target).to_bytes())
            peer.wait_state(
                lambda s: s.status == "reached" and np.allclose(s.target, TARGET), timeout=40, publish=(ball,)
            )
        code, _, err = procs.stop(motion)
        assert code == 0, err
    finally:
        peer.close()
