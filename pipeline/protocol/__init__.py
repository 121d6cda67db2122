"""The wire protocol, version 1 (docs/protocol.md): key expressions under a prefix
(:mod:`.keys`), JSON messages (:mod:`.messages`: obstacle sets, target, state, joint command and
state) and the binary RGB-D frame (:mod:`.rgbd`). Decoding is strict: anything malformed raises
:class:`ProtocolError` naming the field, with the ``reason`` a receiver counts."""

from pipeline.errors import ProtocolError
from pipeline.protocol.keys import Keys
from pipeline.protocol.messages import (
    MAX_OBSTACLES,
    SCHEMA,
    STATUSES,
    JointCommand,
    JointState,
    ObstacleSet,
    State,
    Target,
    obstacle_from_wire,
    obstacle_to_wire,
)
from pipeline.protocol.rgbd import RGBD_HEADER, RGBDMessage

__all__ = [
    "MAX_OBSTACLES",
    "RGBD_HEADER",
    "SCHEMA",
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
