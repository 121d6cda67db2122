"""perception: RGB-D frames to superellipsoid obstacles in the robot base frame.

A frame becomes a point cloud; the support surface is found and represented by a flat m = 2
slab; everything else in view is enclosed by superellipsoids that contain every observed point
(docs/perception.md states the contract and why it holds). Imports ``motion`` for the shape
type only, never Zenoh or Rerun.
"""

from motion.version import __version__
from perception.errors import ConfigError, DatasetError, FrameError, PerceptionError
from perception.frames import Intrinsics, RGBDFrame, open_dataset
from perception.perceive import (
    PerceivedObstacle,
    Perceiver,
    PerceptionConfig,
    PerceptionResult,
    perceive_frame,
)

__all__ = [
    "ConfigError",
    "DatasetError",
    "FrameError",
    "Intrinsics",
    "PerceivedObstacle",
    "PerceptionConfig",
    "PerceptionError",
    "PerceptionResult",
    "Perceiver",
    "RGBDFrame",
    "__version__",
    "open_dataset",
    "perceive_frame",
]
