"""Building an arm from a Pinocchio model: the serial chain to the tool, its capsules in joint
frames, joint axes, which joint moves which, and the link speed bound.

Every joint off the chain from the base to the tool frame is locked (Pinocchio's reduced model):
a gripper's fingers become rigid parts of the last link. Capsules declared in link frames are
re-expressed in the frames of the joints that carry those links.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from motion.errors import RobotError
from motion.robot.description import CapsuleSpec


@dataclass(frozen=True)
class LinkCapsules:
    """The arm's link geometry as capsules, expressed in the frames of their parent joints.

    ``names`` (L,), ``joints`` (L,) Pinocchio joint indices (0: the fixed base), ``local`` (L, 2, 3)
    segment end points in the parent joint frame (m), ``radii`` (L,) (m)."""

    names: tuple[str, ...]
    joints: NDArray[np.int64]
    local: NDArray[np.float64]
    radii: NDArray[np.float64]

    def __len__(self) -> int:
        return len(self.names)


# ---------------------------------------------------------------------------------------------
# The robot
# ---------------------------------------------------------------------------------------------


def speed_bound(model: pin.Model, capsules: LinkCapsules) -> NDArray[np.float64]:
    """See :meth:`Robot.link_speed_bound`."""
    rho = np.zeros((len(capsules), model.nq))
    for c in range(len(capsules)):
        j = int(capsules.joints[c])
        lever = float(np.max(np.linalg.norm(capsules.local[c], axis=1)))  # farthest axis point from joint j
        while j > 0:  # up the chain: joint j moves every point of the capsule
            rho[c, model.joints[j].idx_q] = lever
            lever += float(np.linalg.norm(model.jointPlacements[j].translation))  # |o_j - o_parent(j)|
            j = int(model.parents[j])
    rho.setflags(write=False)
    return rho


def joint_axis(model: pin.Model, j: int) -> NDArray[np.float64]:
    """Rotation axis of revolute joint j in its own frame (z for the URDF revolute joints here)."""
    short = model.joints[j].shortname()
    table = {"JointModelRX": (1, 0, 0), "JointModelRY": (0, 1, 0), "JointModelRZ": (0, 0, 1)}
    if short in table:
        return np.array(table[short], dtype=float)
    if short == "JointModelRevoluteUnaligned":
        return np.array(model.joints[j].extract().axis, dtype=float)
    # prismatic or other: no fixed point; give an axis that never passes through later origins
    return np.array([np.nan, np.nan, np.nan])


def capsules_from_geometry(geometry: pin.GeometryModel, source: Path) -> LinkCapsules:
    names, joints, local, radii = [], [], [], []
    for g in geometry.geometryObjects:
        shape = g.geometry
        kind = type(shape).__name__
        if kind == "Cylinder":
            half = float(shape.halfLength)
        elif kind == "Sphere":
            half = 0.0
        else:
            raise RobotError(
                f"{source}: collision geometry '{g.name}' is a {kind}; use <cylinder> or <sphere>"
            )
        ends = np.array([[0.0, 0.0, -half], [0.0, 0.0, half]])
        local.append(ends @ g.placement.rotation.T + g.placement.translation)
        names.append(g.name)
        joints.append(int(g.parentJoint))
        radii.append(float(shape.radius))
    if not names:
        raise RobotError(f"{source}: no <collision> geometry: clearance cannot be measured")
    arr = np.array(local).reshape(-1, 2, 3)
    out = LinkCapsules(tuple(names), np.array(joints, dtype=np.int64), arr, np.array(radii))
    for a in (out.joints, out.local, out.radii):
        a.setflags(write=False)
    return out


def ancestors(model: pin.Model) -> NDArray[np.bool_]:
    """(nj, nj) bool: [c, i] when joint i moves joint c (i == c included; joint 0 never)."""
    out = np.zeros((model.njoints, model.njoints), dtype=bool)
    for c in range(1, model.njoints):
        j = c
        while j > 0:
            out[c, j] = True
            j = int(model.parents[j])
    out.setflags(write=False)
    return out


def capsules_from_specs(model: pin.Model, specs: Sequence[CapsuleSpec], source: Path) -> LinkCapsules:
    """Capsules given in link frames, expressed in their parent joints' frames."""
    names, joints, local, radii = [], [], [], []
    for c in specs:
        if not model.existFrame(c.link):
            raise RobotError(f"{source}: capsule {c.name!r}: no link named {c.link!r} in the model")
        frame = model.frames[model.getFrameId(c.link)]
        rot, trans = frame.placement.rotation, frame.placement.translation
        names.append(c.name)
        joints.append(int(frame.parentJoint))
        local.append(c.ends @ rot.T + trans)
        radii.append(c.radius)
    out = LinkCapsules(
        tuple(names), np.array(joints, dtype=np.int64), np.array(local).reshape(-1, 2, 3), np.array(radii)
    )
    for a in (out.joints, out.local, out.radii):
        a.setflags(write=False)
    return out


def chain_to(model: pin.Model, frame: str) -> set[int]:
    """Joint indices from the base to the joint carrying ``frame``."""
    j = int(model.frames[model.getFrameId(frame)].parentJoint)
    chain = set()
    while j > 0:
        chain.add(j)
        j = int(model.parents[j])
    return chain


def reduce_model(
    model: pin.Model, geometry: pin.GeometryModel, tool_frame: str, locked: dict[str, float], path: Path
):
    """The arm alone: joints off the base-to-tool chain locked (see the module docstring)."""
    chain = chain_to(model, tool_frame)
    lock = [j for j in range(1, model.njoints) if j not in chain]
    if not lock:
        return model, geometry
    q = pin.neutral(model)
    for j in lock:
        name, idx = model.names[j], model.joints[j].idx_q
        lo, hi = model.lowerPositionLimit[idx], model.upperPositionLimit[idx]
        q[idx] = min(hi, max(lo, locked.get(name, 0.0)))
    unknown = sorted(set(locked) - {model.names[j] for j in lock})
    if unknown:
        raise RobotError(f"{path}: locked joints {unknown} are not joints off the arm's chain")
    if len(geometry.geometryObjects):
        reduced, geom = pin.buildReducedModel(model, geometry, lock, q)
        return reduced, geom
    return pin.buildReducedModel(model, lock, q), geometry


def move_tool(pmodel: pin.Model, path: Path, tool_frame: str, tool_offset: float) -> None:
    """Put ``tool_frame`` ``tool_offset`` (m) beyond ``flange`` along its z axis."""
    if not pmodel.existFrame("flange") or not pmodel.existFrame(tool_frame):
        raise RobotError(f"{path}: tool_offset needs frames 'flange' and '{tool_frame}'")
    if not math.isfinite(tool_offset):
        raise RobotError(f"tool_offset: expected a finite number of metres, got {tool_offset!r}")
    flange = pmodel.frames[pmodel.getFrameId("flange")]
    tool = pmodel.frames[pmodel.getFrameId(tool_frame)]
    if tool.parentJoint != flange.parentJoint:
        raise RobotError(
            f"{path}: '{tool_frame}' and 'flange' must hang on the same joint to set tool_offset"
        )
    tool.placement = flange.placement * pin.SE3(np.eye(3), np.array([0.0, 0.0, float(tool_offset)]))
    pmodel.frames[pmodel.getFrameId(tool_frame)] = tool
