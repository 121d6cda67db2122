"""Rerun entity paths and timelines of a ppc recording: the one place that names them
(docs/recording.md documents them; change both together)."""

from __future__ import annotations

import re

WORLD = "world"  # robot base frame, metres, z up
CAMERA = "world/camera"  # pose of the camera in the base frame (Transform3D)
CAMERA_IMAGE = "world/camera/image"  # pinhole model
RGB = "world/camera/image/rgb"
DEPTH = "world/camera/image/depth"  # metres
CLOUD = "world/cloud"  # points in the base frame, class id = segment (0 = table, -1 none)
OBSTACLES = "world/obstacles"  # one child per obstacle id: OBSTACLES/<id> (table: OBSTACLES/table)
ROBOT = "world/robot"  # the URDF; joint transforms under ROBOT/joints/<joint name>
EE = "world/ee"  # current end-effector position
EE_PATH = "world/ee_path"  # end-effector path so far
TARGET = "world/target"
START = "world/start"  # where the end effector started (static marker)
LABELS = "world/labels"  # obstacle ids, one labelled point above each obstacle of the current set
SPEED = "plots/speed"  # end-effector speed, m/s
CLEARANCE = "plots/clearance"  # one child per obstacle id: level h^(1/2m) - 1 of the end effector
CLEARANCE_MIN = "plots/clearance_min"  # minimum over the obstacles of level - 1 (the one clearance plot)
LINK_CLEARANCE = "plots/link_clearance"  # minimum over links and obstacles of the link clearance, m
LATENCY = "plots/latency_ms"  # perception -> motion, milliseconds
OBSTACLE_COUNT = "plots/obstacles"  # size of the obstacle set applied by the motion node
STATUS = "status"  # TextLog: motion status on each change (moving, reached, holding, ...)
SUMMARY = "summary"  # TextDocument: the run's JSON summary, logged at the end

ENTITIES: dict[str, str] = {
    "world": WORLD,
    "camera": CAMERA,
    "camera_image": CAMERA_IMAGE,
    "rgb": RGB,
    "depth": DEPTH,
    "cloud": CLOUD,
    "obstacles": OBSTACLES,
    "robot": ROBOT,
    "ee": EE,
    "ee_path": EE_PATH,
    "target": TARGET,
    "start": START,
    "labels": LABELS,
    "speed": SPEED,
    "clearance": CLEARANCE,
    "clearance_min": CLEARANCE_MIN,
    "link_clearance": LINK_CLEARANCE,
    "latency": LATENCY,
    "obstacle_count": OBSTACLE_COUNT,
    "status": STATUS,
    "summary": SUMMARY,
}

# (H8) TextLog of the motion node: the applied obstacle set's perception warnings, on each change
PERCEPTION_WARNINGS = "perception/warnings"  # one WARN line per warning; INFO when they clear

FRAME_TIMELINE = "frame"
TIME_TIMELINE = "time"

# The workspace shown in a run's 3-D view, robot base frame, m: the arm's reach over the table.
# The cloud is cropped to it when logged (a camera sees out to 9 m; the view should not frame that).
WORKSPACE_LOW = (-0.6, -1.2, -0.25)
WORKSPACE_HIGH = (1.3, 1.2, 1.2)


def child(parent: str, label: str) -> str:
    """Entity path of a child named by a free-form label (an obstacle id), escaped as Rerun stores it,
    e.g. ``child(OBSTACLES, "box 1") == "world/obstacles/box\\ 1"``."""
    import rerun as rr

    return f"{parent}/{rr.escape_entity_path_part(str(label))}"


def path_parts(path: str) -> list[str]:
    """The parts of an entity path, split at unescaped slashes."""
    return re.split(r"(?<!\\)/", path)
