"""The processes of a run: the motion node (generator + CLIK at 1 kHz), the perception node
(frames to obstacle sets), their process plumbing, and ``ppc run`` launching both."""

from pipeline.nodes.launch import RunOptions, run_pipeline
from pipeline.nodes.motion_config import MotionNodeConfig
from pipeline.nodes.motion_node import MotionNode
from pipeline.nodes.perception_node import PerceptionNode, PerceptionNodeConfig

__all__ = [
    "MotionNode",
    "MotionNodeConfig",
    "PerceptionNode",
    "PerceptionNodeConfig",
    "RunOptions",
    "run_pipeline",
]
