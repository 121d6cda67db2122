"""The wire protocol, version 1 (docs/protocol.md): key expressions under a prefix
(:mod:`.keys`), JSON messages (:mod:`.wire`: the rules every one follows; :mod:`.obstacles`: obstacle
sets; :mod:`.messages`: target, state, joint command and state) and the binary RGB-D frame (:mod:`.rgbd`). Decoding is strict: anything malformed raises
:class:`ProtocolError` naming the field, with the ``reason`` a receiver counts."""

from pipeline.errors import ProtocolError
from pipeline.protocol.keys import Keys
from pipeline.protocol.messages import STATUSES, JointCommand, JointState, State, Target
from pipeline.protocol.obstacles import (
    CENTER_LIMIT,
    ETA_RANGE,
    EXPONENT_RANGE,
    GAIN_RANGE,
    MAX_OBSTACLES,
    SEMI_AXIS_RANGE,
    ObstacleSet,
    obstacle_from_wire,
    obstacle_to_wire,
)
from pipeline.protocol.rgbd import RGBD_HEADER, RGBDMessage
from pipeline.protocol.wire import SCHEMA

__all__ = [
    "CENTER_LIMIT",
    "ETA_RANGE",
    "EXPONENT_RANGE",
    "GAIN_RANGE",
    "MAX_OBSTACLES",
    "RGBD_HEADER",
    "SCHEMA",
    "SEMI_AXIS_RANGE",
    "STATUSES",
    "JointCommand",
    "JointState",
    "Keys",
    "ObstacleSet",
    "ProtocolError",
    "RGBDMessage",
    "State",
    "Target",
    "obstacle_from_wire",
    "obstacle_to_wire",
]
