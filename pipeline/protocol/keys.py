"""Key expressions of the wire protocol under a prefix (docs/protocol.md, "Keys")."""

from __future__ import annotations

import re
from dataclasses import dataclass

from pipeline.errors import ProtocolError

_PREFIX = re.compile(r"^[A-Za-z0-9_\-.]+(/[A-Za-z0-9_\-.]+)*$")


@dataclass(frozen=True)
class Keys:
    """Key expressions under a prefix (default ``ppc``; e.g. ``lab1/ppc`` for a second robot)."""

    prefix: str = "ppc"

    def __post_init__(self) -> None:
        if not _PREFIX.match(self.prefix):
            raise ProtocolError(
                f"key prefix {self.prefix!r}: expected chunks of letters, digits, '_', '-', '.' separated by '/' "
                "(no wildcards, no leading or trailing '/')",
                field="prefix",
            )

    @property
    def obstacles(self) -> str:
        """perception -> motion: the obstacle set of one frame (queryable: the latest set)."""
        return f"{self.prefix}/obstacles"

    @property
    def target(self) -> str:
        """anyone -> motion: a new target."""
        return f"{self.prefix}/target"

    @property
    def state(self) -> str:
        """motion -> anyone: the motion node's state (queryable: the latest state)."""
        return f"{self.prefix}/state"

    @property
    def perception_state(self) -> str:
        """perception -> anyone: the perception node's state (queryable: the latest state)."""
        return f"{self.prefix}/perception/state"

    @property
    def joint_command(self) -> str:
        """motion -> robot driver."""
        return f"{self.prefix}/joint_command"

    @property
    def joint_state(self) -> str:
        """robot driver -> motion (``--external``)."""
        return f"{self.prefix}/joint_state"

    @property
    def rgbd(self) -> str:
        """cameras -> perception: every camera's RGB-D frames."""
        return f"{self.prefix}/rgbd/**"

    def rgbd_camera(self, name: str) -> str:
        return f"{self.prefix}/rgbd/{_chunk('camera', name)}"

    def alive(self, node: str) -> str:
        """Liveliness token of a node (``perception``, ``motion`` ...)."""
        return f"{self.prefix}/alive/{_chunk('node', node)}"

    def driver(self, instance: str) -> str:
        """Liveliness token of the motion node driving this prefix (one instance at a time)."""
        return f"{self.prefix}/driver/{_chunk('instance', instance)}"

    @property
    def drivers(self) -> str:
        return f"{self.prefix}/driver/*"

    @property
    def alive_all(self) -> str:
        return f"{self.prefix}/alive/*"


def _chunk(what: str, name: str) -> str:
    if not re.fullmatch(r"[A-Za-z0-9_\-.]+", name or ""):
        raise ProtocolError(f"{what} name {name!r}: letters, digits, '_', '-', '.' only", field=what)
    return name
