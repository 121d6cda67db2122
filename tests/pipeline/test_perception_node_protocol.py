"""The perception node's parts of the wire protocol: an obstacle set's optional ``warnings`` and
the perception state message (docs/protocol.md), encoded and decoded strictly."""

from __future__ import annotations

import json

import pytest

from motion.avoidance import Obstacle
from motion.superellipsoid import Superellipsoid
from pipeline.errors import ProtocolError
from pipeline.protocol import Keys, ObstacleSet
from pipeline.protocol.perception_state import PerceptionState


def _set(**kw) -> ObstacleSet:
    box = Obstacle("obj1", Superellipsoid([0.5, 0.1, 0.1], [0.05, 0.05, 0.1], 2.0))
    return ObstacleSet((box,), seq=3, **kw)


def test_obstacle_set_warnings_round_trip_and_stay_optional() -> None:
    msg = _set(warnings=("frame 3: no support surface can be trusted", "frame 3: the robot is in view"))
    back = ObstacleSet.from_bytes(msg.to_bytes())
    assert back.warnings == msg.warnings
    plain = _set().to_bytes()
    assert b"warnings" not in plain and ObstacleSet.from_bytes(plain).warnings == ()
    d = json.loads(plain)
    d["warnings"] = None  # null: absent
    assert ObstacleSet.from_bytes(json.dumps(d)).warnings == ()


@pytest.mark.parametrize(
    ("value", "reason"),
    [("one string", "type"), ([1, 2], "type"), (["x" * 1001], "length"), (["w"] * 33, "length")],
)
def test_malformed_warnings_are_rejected(value, reason) -> None:
    d = json.loads(_set().to_bytes())
    d["warnings"] = value
    with pytest.raises(ProtocolError, match="obstacles.warnings") as err:
        ObstacleSet.from_bytes(json.dumps(d))
    assert err.value.reason == reason


def test_perception_state_round_trip_and_strictness() -> None:
    s = PerceptionState(seq=4, stamp=1.5, frames=3, published=3, failed=1, rejected=2,
                        rejected_by_reason={"size": 1, "value": 1}, dropped=5, last_frame=9,
                        warnings=("w",), coverage=0.9995, robot_points=1234, joints="state",
                        perceive_ms=21.5, last_failure="frame 2: no usable depth")  # fmt: skip
    assert PerceptionState.from_bytes(s.to_bytes()) == s
    assert PerceptionState.from_bytes(PerceptionState().to_bytes()) == PerceptionState()
    for key, value, reason in (
        ("joints", "somewhere", "value"),
        ("coverage", 1.5, "value"),
        ("frames", -1, "value"),
        ("extra", 1, "value"),
        ("warnings", "w", "type"),
    ):
        d = json.loads(s.to_bytes())
        d[key] = value
        with pytest.raises(ProtocolError) as err:
            PerceptionState.from_bytes(json.dumps(d))
        assert err.value.reason == reason, key
    assert Keys("lab/arm1").perception_state == "lab/arm1/perception/state"
