"""The motion node's intake in one process (no Zenoh): the newest set of a burst is applied first,
the older ones are still validated and counted, and only a backlog beyond ``QUEUE`` is shed."""

from __future__ import annotations

import json
import time

import pytest

from motion.robot.model import load_robot
from pipeline.nodes.intake import QUEUE, Intake
from pipeline.protocol import ObstacleSet


@pytest.fixture(scope="module")
def robot():
    return load_robot("lwr4plus")


def payload(seq: int, m: float = 4.0) -> bytes:
    obstacle = {"id": "a", "center": [0.5, 0.3, 0.3], "semi_axes": [0.05, 0.05, 0.05], "m": m}
    return json.dumps({"schema": 1, "seq": seq, "sent": time.time(), "obstacles": [obstacle]}).encode()


def make_intake(robot, during_apply=None) -> tuple[Intake, list[int]]:
    """An intake whose ``apply_set`` records the applied seq and then calls ``during_apply(intake)``
    (a set arriving while one is applied)."""
    applied: list[int] = []

    def apply_set(msg: ObstacleSet, latency_ms: float | None, age: float) -> None:
        applied.append(msg.seq)
        if during_apply is not None:
            during_apply(intake)

    intake = Intake(robot, apply_set, lambda target: None, move_tolerance=0.0, max_set_age=5.0)
    return intake, applied


def test_a_burst_applies_the_newest_and_counts_every_malformed_one(robot) -> None:
    intake, applied = make_intake(robot)
    bad = {2, 5, 7}
    for seq in range(10):
        intake.on_obstacles(payload(seq, m=300.0 if seq in bad else 4.0), "ppc/obstacles")
    intake.process()
    assert applied == [9]  # only the newest set acts on the arm
    assert sum(intake.rejected.values()) == len(bad) and set(intake.rejected) == {"value"}
    assert intake.counts["obstacle_sets_shed"] == 0


def test_the_backlog_waits_while_newer_sets_arrive(robot) -> None:
    newer = iter([payload(99)])
    intake, applied = make_intake(robot, lambda i: [i.on_obstacles(p, "k") for p in newer])
    for seq in range(4):
        intake.on_obstacles(payload(seq, m=300.0 if seq < 3 else 4.0), "ppc/obstacles")
    intake.process()  # set 3 applied; set 99 arrives meanwhile: the malformed 0-2 wait
    assert applied == [3] and not intake.rejected
    intake.process()  # set 99 applied, then the backlog is validated
    assert applied == [3, 99]
    assert sum(intake.rejected.values()) == 3 and intake.counts["obstacle_sets_shed"] == 0


def test_only_a_backlog_beyond_the_queue_is_shed(robot) -> None:
    seq = iter(range(10_000))
    # every applied set brings a newer one: the backlog is never validated, so it must be bounded
    intake, applied = make_intake(robot, lambda i: i.on_obstacles(payload(next(seq)), "k"))
    for _ in range(3):
        for _ in range(QUEUE):
            intake.on_obstacles(payload(next(seq)), "ppc/obstacles")
        intake.process()
    received = intake.counts["obstacle_sets_received"]
    waiting = 1  # the set that arrived during the last apply
    # nothing lost unaccounted: every set was applied, shed or is still waiting to be validated
    assert len(applied) + intake.counts["obstacle_sets_shed"] + QUEUE + waiting == received
    assert intake.counts["obstacle_sets_shed"] > 0 and not intake.rejected
