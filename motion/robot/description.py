"""Robot descriptions: which URDF a model name means, and the arm's link geometry as capsules.

A model is a name of a bundled robot (``lwr4plus``, ``panda``, ``ur5``, ``planar2``: files in
``data/robots/``, found through ``ppc_data.data_path`` so an installed package loads them) or a path to
any URDF of a serial arm. The link capsules come, in this order of preference, from

1. a sidecar ``<robot>.capsules.json`` beside the URDF (the bundled Panda and UR5: capsules fitted
   once to the collision meshes by :mod:`motion.robot.bundle` and committed, so run time needs
   no mesh and no mesh library)::

       {"tool_frame": "tool", "locked": {"joint": value}, "source": "...",
        "capsules": [{"name": "...", "link": "...", "ends": [[x, y, z], [x, y, z]], "radius": r}]}

   (metres, in the named link's frame; ``locked``: joints held fixed, e.g. the Panda's fingers);
2. the URDF's ``<collision>`` elements: a cylinder is a capsule on its axis (slightly larger, so
   conservative), a ``<capsule>`` itself, a sphere a capsule of zero length, a box the capsule along its longest side that
   encloses it, a mesh the smallest enclosing capsule of its vertices (fitted at load, trimesh).

Every capsule encloses the geometry it stands for, so clearances measured on capsules are lower
bounds of the clearances of the links themselves.
"""

from __future__ import annotations

import json
import math
import os
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from motion.errors import RobotError
from motion.robot.capsule_fit import box_corners, fit_capsule, mesh_vertices
from motion.validation import check_keys, number, string, vector
from ppc_data import data_path

ROBOTS_DIR = data_path("robots")
SIDECAR_SUFFIX = ".capsules.json"
SIDECAR_KEYS = {"tool_frame", "locked", "source", "capsules"}
CAPSULE_KEYS = {"name", "link", "ends", "radius"}


@dataclass(frozen=True)
class CapsuleSpec:
    """One capsule: segment ``ends`` (2, 3) and ``radius`` (m), in the frame of URDF link ``link``."""

    name: str
    link: str
    ends: NDArray[np.float64]
    radius: float


@dataclass(frozen=True)
class Sidecar:
    """What a ``.capsules.json`` declares beside a URDF (see the module docstring)."""

    capsules: list[CapsuleSpec]
    tool_frame: str | None = None
    locked: dict[str, float] = field(default_factory=dict)
    source: str = ""


def robot_path(model: str | Path) -> Path:
    """The URDF of a model name (``"panda"`` -> data/robots/panda.urdf) or a path."""
    p = Path(model)
    if p.suffix.lower() != ".urdf" and p.parent == Path("."):
        return ROBOTS_DIR / f"{model}.urdf"
    return p


def available_robots() -> list[str]:
    """Model names shipped in data/robots/."""
    return sorted(p.stem for p in ROBOTS_DIR.glob("*.urdf"))


def sidecar_path(urdf: Path) -> Path:
    """``panda.urdf`` -> ``panda.capsules.json`` beside it."""
    return urdf.with_name(urdf.stem + SIDECAR_SUFFIX)


def read_sidecar(path: Path) -> Sidecar:
    """Read and check a capsule sidecar; RobotError naming the file and field at fault."""
    try:
        raw = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise RobotError(f"{path}: cannot read the capsule file: {exc}") from exc
    check_keys(f"{path}", raw, RobotError, SIDECAR_KEYS, {"capsules"})
    caps = raw["capsules"]
    if not isinstance(caps, list) or not caps:
        raise RobotError(f"{path}: capsules: expected a non-empty list")
    specs = []
    for i, c in enumerate(caps):
        where = f"{path}: capsules[{i}]"
        check_keys(where, c, RobotError, CAPSULE_KEYS, CAPSULE_KEYS)
        if not isinstance(c["ends"], list) or len(c["ends"]) != 2:
            raise RobotError(f"{where}.ends: expected two points [x, y, z]")
        ends = np.array([vector(f"{where}.ends[{k}]", e, RobotError, 3) for k, e in enumerate(c["ends"])])
        radius = number(f"{where}.radius", c["radius"], RobotError, minimum=0.0)
        specs.append(
            CapsuleSpec(
                string(f"{where}.name", c["name"], RobotError),
                string(f"{where}.link", c["link"], RobotError),
                ends,
                radius,
            )
        )
    locked = raw.get("locked", {})
    if not isinstance(locked, dict):
        raise RobotError(f"{path}: locked: expected an object {{joint: value}}")
    tool = raw.get("tool_frame")
    return Sidecar(
        specs,
        None if tool is None else string(f"{path}: tool_frame", tool, RobotError),
        {str(k): number(f"{path}: locked.{k}", v, RobotError) for k, v in locked.items()},
        str(raw.get("source", "")),
    )


def write_sidecar(path: Path, sidecar: Sidecar) -> None:
    """Write a capsule sidecar (rounded to 0.1 mm upwards for radii, so it stays enclosing)."""
    doc = {
        "source": sidecar.source,
        "tool_frame": sidecar.tool_frame,
        "locked": sidecar.locked,
        "capsules": [
            {
                "name": c.name,
                "link": c.link,
                "ends": np.round(c.ends, 5).tolist(),
                "radius": math.ceil(c.radius * 1e4) / 1e4 + 1e-4,  # + rounding of the ends
            }
            for c in sidecar.capsules
        ],
    }
    path.write_text(json.dumps(doc, indent=1) + "\n")


def _origin(elem: ET.Element | None) -> NDArray[np.float64]:
    """4x4 transform of a URDF ``<origin xyz rpy>`` (identity when absent)."""
    t = np.eye(4)
    if elem is None:
        return t
    xyz = [float(v) for v in elem.get("xyz", "0 0 0").split()]
    r, p, y = (float(v) for v in elem.get("rpy", "0 0 0").split())
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    t[:3, :3] = np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )
    t[:3, 3] = xyz
    return t


def resolve_mesh(filename: str, urdf: Path) -> Path:
    """A mesh file of a URDF: ``package://pkg/rest`` searched in ROS_PACKAGE_PATH and the folders
    above the URDF; ``file://`` and relative paths from the URDF's folder."""
    if filename.startswith("package://"):
        pkg, _, rest = filename[len("package://") :].partition("/")
        roots = [Path(p) for p in os.environ.get("ROS_PACKAGE_PATH", "").split(os.pathsep) if p]
        roots += list(urdf.resolve().parents)
        for root in roots:
            for cand in (root / pkg / rest, root / rest):
                if cand.is_file():
                    return cand
            if root.name == pkg and (root / rest).is_file():
                return root / rest
        raise RobotError(
            f"{urdf}: mesh {filename} not found (set ROS_PACKAGE_PATH to the folder holding {pkg})"
        )
    p = Path(filename[len("file://") :] if filename.startswith("file://") else filename)
    p = p if p.is_absolute() else urdf.parent / p
    if not p.is_file():
        raise RobotError(f"{urdf}: mesh {filename} not found")
    return p


def collision_kind(col: ET.Element) -> tuple[str, ET.Element]:
    """(tag, element) of a ``<collision>``'s geometry ("" and the collision itself when empty)."""
    geo = col.find("geometry")
    if geo is None or len(geo) == 0:
        return "", col
    return geo[0].tag, geo[0]


def collision_capsules(urdf: Path, root: ET.Element) -> list[CapsuleSpec]:
    """Capsules enclosing every ``<collision>`` of the URDF, in their links' frames: one per
    cylinder or sphere, and one per link for the union of its boxes and meshes (fitted to the
    box corners and mesh vertices, so a link of many small boxes costs one capsule)."""
    out = []
    for link in root.iter("link"):
        lname = str(link.get("name"))
        cloud = []
        for n, col in enumerate(link.findall("collision")):
            t = _origin(col.find("origin"))
            kind, shape = collision_kind(col)
            if kind in ("cylinder", "capsule"):  # <capsule>: the SDF/urdfdom extension, same fields
                half = 0.5 * float(shape.get("length", 0))
                ends = np.array([[0, 0, -half], [0, 0, half]]) @ t[:3, :3].T + t[:3, 3]
                out.append(CapsuleSpec(f"{lname}_{n}", lname, ends, float(shape.get("radius", 0))))
            elif kind == "sphere":
                out.append(
                    CapsuleSpec(
                        f"{lname}_{n}", lname, np.tile(t[:3, 3], (2, 1)), float(shape.get("radius", 0))
                    )
                )
            elif kind == "box":
                cloud.append(
                    box_corners([float(v) for v in shape.get("size", "0 0 0").split()]) @ t[:3, :3].T
                    + t[:3, 3]
                )
            elif kind == "mesh":
                scale = [float(v) for v in shape.get("scale", "1 1 1").split()]
                verts = mesh_vertices(resolve_mesh(shape.get("filename", ""), urdf), scale)
                cloud.append(verts @ t[:3, :3].T + t[:3, 3])
            else:
                raise RobotError(f"{urdf}: link {lname!r}: unsupported collision geometry {kind!r}")
        if cloud:
            ends, radius = fit_capsule(np.vstack(cloud))
            out.append(CapsuleSpec(lname, lname, ends, radius))
    if not out:
        raise RobotError(
            f"{urdf}: no <collision> geometry and no {SIDECAR_SUFFIX} beside it: clearance cannot be measured"
        )
    return out
