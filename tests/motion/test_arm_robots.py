"""The Panda and the UR5 beside the LWR4+: bundled files load from the package, limits come from
the URDF, capsules enclose the collision meshes they were fitted to, any serial URDF loads."""

from __future__ import annotations

import json

import numpy as np
import pytest

from motion.robot.bundle import DEFAULT_SOURCE
from motion.robot.capsule_fit import box_corners, fit_capsule, mesh_vertices
from motion.robot.description import resolve_mesh, sidecar_path
from motion.robot.model import ROBOTS_DIR, RobotError, available_robots, load_robot
from ppc_data import data_path

ERD = DEFAULT_SOURCE
needs_erd = pytest.mark.skipif(
    not (ERD / "robots").is_dir(),
    reason="example-robot-data is not installed (only needed to re-fit capsules)",
)


def test_bundled_robots_are_package_data():
    assert {"lwr4plus", "panda", "ur5"} <= set(available_robots())
    assert ROBOTS_DIR == data_path("robots")
    for name in ("panda", "ur5"):
        assert (ROBOTS_DIR / f"{name}.urdf").is_file() and sidecar_path(ROBOTS_DIR / f"{name}.urdf").is_file()
        assert "<mesh" not in (ROBOTS_DIR / f"{name}.urdf").read_text()  # run time needs no mesh
    assert "Apache License" in (ROBOTS_DIR / "panda.LICENSE").read_text()


def test_panda_is_the_arm_with_its_hand_locked():
    panda = load_robot("panda")
    assert panda.nq == 7 and panda.joint_names[0] == "panda_joint1"
    assert np.allclose(panda.lower[[1, 3, 5]], [-1.7628, -3.0718, -0.0175])
    assert np.allclose(panda.velocity_limit, [2.175] * 4 + [2.61] * 3)
    assert {"panda_hand", "panda_leftfinger", "panda_rightfinger"} <= set(panda.capsules.names)
    # the tool (TCP) is 0.1034 m beyond the flange along its z axis
    rot, p = panda.tool_pose(np.zeros(7))
    panda.forward(np.zeros(7))
    flange = panda.data.oMf[panda.model.getFrameId("flange")]
    assert np.allclose(p, flange.translation + 0.1034 * flange.rotation[:, 2], atol=1e-9)


def test_ur5_limits_and_tool():
    ur5 = load_robot("ur5")
    assert ur5.nq == 6 and ur5.joint_names[2] == "elbow_joint"
    assert np.allclose(np.degrees(ur5.upper), [360, 360, 180, 360, 360, 360])
    assert np.allclose(ur5.velocity_limit, [3.15] * 3 + [3.2] * 3)
    assert np.allclose(ur5.tool_position(np.zeros(6)), [0.81725, 0.19145, -0.005491], atol=1e-5)


def test_fit_capsule_encloses_its_points():
    rng = np.random.default_rng(0)
    for _ in range(5):
        pts = rng.normal(size=(300, 3)) * rng.uniform(0.01, 0.2, 3) @ np.linalg.qr(rng.normal(size=(3, 3)))[0]
        ends, r = fit_capsule(pts)
        d = ends[1] - ends[0]
        t = np.clip((pts - ends[0]) @ d / max(d @ d, 1e-300), 0, 1)
        assert np.max(np.linalg.norm(pts - ends[0] - t[:, None] * d, axis=1)) <= r + 1e-12
    ends, r = fit_capsule(box_corners([0.4, 0.1, 0.1]))
    assert r == pytest.approx(np.hypot(0.05, 0.05), rel=0.05)


@needs_erd
@pytest.mark.parametrize("name", ["panda", "ur5"])
def test_committed_capsules_enclose_the_collision_meshes(name):
    """Every collision-mesh vertex of every link lies inside one of that link's capsules."""
    robot = load_robot(name)
    side = json.loads(sidecar_path(ROBOTS_DIR / f"{name}.urdf").read_text())
    rel = side["source"].split("robots/", 1)[1]
    import xml.etree.ElementTree as ET

    src = ERD / "robots" / rel
    for link in ET.parse(src).getroot().iter("link"):
        meshes = [c.find("geometry/mesh") for c in link.findall("collision")]
        meshes = [m for m in meshes if m is not None]
        if not meshes:
            continue
        caps = [c for c in side["capsules"] if c["link"] == link.get("name")]
        verts = np.vstack([mesh_vertices(resolve_mesh(m.get("filename"), src)) for m in meshes])
        inside = np.zeros(len(verts), dtype=bool)
        for c in caps:
            a, b = np.array(c["ends"])
            d = b - a
            t = np.clip((verts - a) @ d / max(d @ d, 1e-300), 0, 1)
            inside |= np.linalg.norm(verts - a - t[:, None] * d, axis=1) <= c["radius"]
        assert inside.all(), f"{name} {link.get('name')}: {np.count_nonzero(~inside)} vertices outside"
    assert len(robot.capsules) == len(side["capsules"])


@needs_erd
def test_any_serial_urdf_with_meshes_loads_with_fitted_capsules():
    """The upstream Panda URDF (meshes, package:// paths, finger joints) loads as a 7-joint arm;
    its capsules are fitted at load and agree with the committed ones."""
    src = ERD / "robots" / "panda_description" / "urdf" / "panda.urdf"
    arm = load_robot(src, tool_frame="panda_hand_tcp")
    bundled = load_robot("panda")
    assert arm.nq == 7
    q = np.radians([0, -30, 0, -130, 0, 100, 45])
    assert np.allclose(arm.tool_position(q), bundled.tool_position(q), atol=1e-9)
    ours = dict(zip(arm.capsules.names, arm.capsules.radii))
    assert ours["panda_link3"] == pytest.approx(
        dict(zip(bundled.capsules.names, bundled.capsules.radii))["panda_link3"], abs=2e-4
    )


def test_bad_sidecar_and_missing_mesh_are_clear_errors(tmp_path):
    urdf = tmp_path / "arm.urdf"
    urdf.write_text((ROBOTS_DIR / "panda.urdf").read_text())
    (tmp_path / "arm.capsules.json").write_text(
        '{"capsules": [{"name": "a", "link": "nowhere", "ends": [[0,0,0],[0,0,1]], "radius": 0.1}]}'
    )
    with pytest.raises(RobotError, match="capsule 'a': no link named 'nowhere'"):
        load_robot(urdf)
    (tmp_path / "arm.capsules.json").write_text(
        '{"capsules": [{"name": "a", "link": "panda_link1", "ends": [[0,0,0]], "radius": 0.1}]}'
    )
    with pytest.raises(RobotError, match=r"capsules\[0\].ends: expected two points"):
        load_robot(urdf)
    (tmp_path / "arm.capsules.json").unlink()
    text = (ROBOTS_DIR / "planar2.urdf").read_text()
    mesh = tmp_path / "mesh.urdf"
    mesh.write_text(
        text.replace('<cylinder radius="0.02" length="0.5"/>', '<mesh filename="package://nopkg/x.stl"/>')
    )
    with pytest.raises(RobotError, match="mesh package://nopkg/x.stl not found"):
        load_robot(mesh)
