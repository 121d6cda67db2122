"""Rebuild the bundled Panda and UR5 (data/robots/) from the ``example-robot-data`` package.

``python -m motion.robot.bundle [PATH]`` (PATH: the package's share/example-robot-data folder;
default: where pip installs it in this environment). For each arm: the URDF with its visual and
collision elements removed (run time needs no mesh), frames ``flange`` and ``tool`` added, the
licence copied, and ``<arm>.capsules.json`` with one capsule per link fitted to its collision
meshes and boxes (:mod:`motion.robot.capsule_fit`). example-robot-data (~414 MB installed) is
needed only here, never at run time.
"""

from __future__ import annotations

import sys
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from pathlib import Path

from motion.robot.description import Sidecar, collision_capsules, write_sidecar

# where pip puts example-robot-data's files (a cmeel package) in this environment
DEFAULT_SOURCE = Path(sys.prefix).joinpath(
    "lib", f"python{sys.version_info.major}.{sys.version_info.minor}", "site-packages", "cmeel.prefix", "share",
    "example-robot-data",
)  # fmt: skip
BUNDLE = {
    # model: (example-robot-data URDF, tool link, flange link, locked joints, licence file)
    "panda": (
        "panda_description/urdf/panda.urdf",
        "panda_hand_tcp",
        "panda_link8",
        {"panda_finger_joint1": 0.02, "panda_finger_joint2": 0.02},
        "panda_description/LICENSE",
    ),
    "ur5": ("ur_description/urdf/ur5_robot.urdf", "tool0", "tool0", {}, None),
}


def _bundle_one(name: str, erd: Path, out_dir: Path) -> None:
    rel, tool, flange, locked, licence = BUNDLE[name]
    src = erd / "robots" / rel
    tree = ET.parse(src)
    root = tree.getroot()
    caps = collision_capsules(src, root)
    for link in root.iter("link"):  # run time needs no mesh: the capsules replace them
        for tag in ("visual", "collision"):
            for e in link.findall(tag):
                link.remove(e)
    root.set("name", name)
    for new, parent in (("flange", flange), ("tool", tool)):
        ET.SubElement(root, "link", name=new)
        j = ET.SubElement(root, "joint", name=f"{new}_joint", type="fixed")
        ET.SubElement(j, "parent", link=parent)
        ET.SubElement(j, "child", link=new)
        ET.SubElement(j, "origin", xyz="0 0 0", rpy="0 0 0")
    note = (
        f" {name}: kinematics and limits from example-robot-data 6.0.0 robots/{rel}"
        f" (licence: {name}.LICENSE); "
        f"visual/collision meshes removed, link capsules fitted to the collision meshes in {name}.capsules.json "
        "(python -m motion.robot.bundle). Frames 'flange' and 'tool' added. "
    )
    root.insert(0, ET.Comment(note))
    ET.indent(tree)
    tree.write(out_dir / f"{name}.urdf", encoding="unicode", xml_declaration=True)
    write_sidecar(
        out_dir / f"{name}.capsules.json",
        Sidecar(caps, "tool", locked, f"fitted to example-robot-data 6.0.0 robots/{rel}"),
    )
    if licence:
        text = (erd / "robots" / licence).read_text()
    else:  # upstream ur_description is BSD; the package that ships it is BSD-3-Clause
        from importlib.metadata import distribution

        text = (
            f"{name}: from ros-industrial/universal_robot ur_description (BSD), as shipped by example-robot-data,\n"
            "whose licence follows.\n\n"
            + (distribution("example-robot-data").read_text("licenses/LICENSE") or "")
        )
    (out_dir / f"{name}.LICENSE").write_text(text)


def main(argv: Sequence[str] | None = None) -> int:
    """Rebuild data/robots/{panda,ur5}.urdf and their capsule files; returns 0, 2 if
    example-robot-data is not installed."""
    from ppc_data import data_path

    args = list(sys.argv[1:] if argv is None else argv)
    erd = Path(args[0]) if args else DEFAULT_SOURCE
    if not (erd / "robots").is_dir():
        print(
            f"bundle: example-robot-data not found at {erd} (pip install example-robot-data)",
            file=sys.stderr,
        )
        return 2
    out = Path(str(data_path("robots")))
    for name in BUNDLE:
        _bundle_one(name, erd, out)
        print(f"wrote {out / name}.urdf and {name}.capsules.json")
    return 0


if __name__ == "__main__":
    sys.exit(main())
