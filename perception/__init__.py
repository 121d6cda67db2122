"""perception: RGB-D frames to superellipsoid obstacles in the robot base frame.

A frame becomes a point cloud; the support surface is found (or, when none can be trusted, said
so in the warnings) and represented by a flat m = 2 slab; every other point of the workspace is
enclosed by superellipsoids, and the coverage is reported per frame (docs/perception.md states the
contract and why it holds). Imports ``motion`` for the shape
type only, never Zenoh or Rerun.
"""

from motion.version import __version__
from perception.bag import BagDataset  # registers ROS bags with open_dataset
from perception.bag_options import BagOptions
from perception.errors import ConfigError, DatasetError, FrameError, PerceptionError
from perception.folder_writer import import_dataset
from perception.frames import Intrinsics, RGBDFrame, open_dataset
from perception.perceive import (
    PerceivedObstacle,
    Perceiver,
    PerceptionConfig,
    PerceptionResult,
    perceive_frame,
    verify_coverage,
)
from perception.tum import TumDataset  # registers TUM RGB-D sequences with open_dataset
from perception.workspace import Coverage, Workspace

__all__ = [
    "BagDataset",
    "BagOptions",
    "ConfigError",
    "Coverage",
    "DatasetError",
    "FrameError",
    "Intrinsics",
    "PerceivedObstacle",
    "Perceiver",
    "PerceptionConfig",
    "PerceptionError",
    "PerceptionResult",
    "RGBDFrame",
    "TumDataset",
    "Workspace",
    "__version__",
    "import_dataset",
    "open_dataset",
    "perceive_frame",
    "verify_coverage",
]
