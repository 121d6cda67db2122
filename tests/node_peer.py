"""The test side of a motion node over real Zenoh (tests/pipeline/test_motion_node*.py): it plays
perception, a client and a robot driver."""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np

from motion.avoidance import Obstacle
from motion.superellipsoid import Superellipsoid
from pipeline.bus import Bus, zenoh_config
from pipeline.protocol import JointCommand, Keys, ObstacleSet, State

START_Q = np.radians([0.0, -20.0, 0.0, 90.0, 0.0, -70.0, 0.0])
START_EE = np.array([0.5032, 0.0, 0.4641])  # tool position at the default start joints
TARGET = (0.45, -0.35, 0.2)


def shape(center: object, axes: object, m: float = 1.0) -> Superellipsoid:
    """A superellipsoid from plain lists (m, base frame)."""
    return Superellipsoid(np.asarray(center, float), np.asarray(axes, float), m)


def motion_argv(listen: int, connect: int, *extra: str) -> list[str]:
    return ["-m", "pipeline.cli", "motion-node", "--listen", f"tcp/127.0.0.1:{listen}", "--connect",
            f"tcp/127.0.0.1:{connect}", "--hold-timeout", "1.0", *extra]  # fmt: skip


class Peer:
    """Publishes obstacles/targets/joint states, serves the latest set, collects states and commands."""

    def __init__(self, listen: int, connect: int, *, commands: bool = False) -> None:
        self.bus = Bus(
            zenoh_config([f"tcp/127.0.0.1:{listen}"], [f"tcp/127.0.0.1:{connect}"]),
            Keys(),
            "perception",
        )
        self.states: list[State] = []
        self.arrivals: list[float] = []
        self.commands: list[JointCommand] = []
        self.latest: bytes | None = None
        self.seq = 0
        self.bus.subscribe("ppc/state", self._on_state)
        if commands:
            self.bus.subscribe(
                "ppc/joint_command", lambda p, k: self.commands.append(JointCommand.from_bytes(p, 7))
            )
        self.bus.serve_latest("ppc/obstacles", lambda: self.latest)

    def _on_state(self, payload: bytes, key: str) -> None:
        self.states.append(State.from_bytes(payload))
        self.arrivals.append(time.monotonic())

    def publish(self, *obstacles: Obstacle, sent: float | None = None) -> None:
        msg = ObstacleSet(tuple(obstacles), seq=self.seq, frame=self.seq, sent=sent or 0.0)
        self.latest = msg.to_bytes() if sent is not None else msg.to_bytes(clock=time.time)
        self.seq += 1
        self.bus.put("ppc/obstacles", self.latest)

    def wait_state(
        self,
        cond: Callable[[State], bool],
        timeout: float = 15.0,
        publish: tuple[Obstacle, ...] | None = None,
    ) -> State:
        deadline = time.monotonic() + timeout
        next_pub = 0.0
        seen = 0
        while time.monotonic() < deadline:
            if publish is not None and time.monotonic() >= next_pub:
                self.publish(*publish)
                next_pub = time.monotonic() + 0.1
            states = list(self.states)
            for s in states[seen:]:
                if cond(s):
                    return s
            seen = len(states)
            time.sleep(0.01)
        last = self.states[-1] if self.states else None
        raise AssertionError(f"no state matched within {timeout} s; last: {last}")

    def close(self) -> None:
        self.bus.close()
