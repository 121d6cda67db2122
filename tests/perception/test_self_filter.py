"""The self-filter: the robot's own body (URDF capsules at the frame's joints, padded) is removed
from perception, an object held in the gripper with it when asked, and a frame with the robot in
view but no joints gets a warning. Synthetic frames render the arm's link geometry at known
joints (perception.synthetic_arm); the real frame is ../shared/data/m2t2-robot-in-view."""

from __future__ import annotations

import json
import math
from pathlib import Path

import cv2
import numpy as np
import pytest

from motion.robot import load_robot
from perception.cloud import flat_points
from perception.errors import ConfigError, DatasetError
from perception.frames import open_dataset
from perception.geometry import invert
from perception.perceive import Perceiver, PerceptionConfig
from perception.self_filter import (
    SelfFilter,
    SelfFilterConfig,
    perceive_filtered,
    placement,
    points_in_capsules,
)
from perception.synthetic import paper_scene
from perception.synthetic_arm import (
    HELD_INSTANCE,
    ROBOT_INSTANCE,
    HeldBox,
    arm_meshes,
    arm_surface,
    held_mesh,
    write_arm_dataset,
)
from perception.table import TableConfig, slab_top
from perception.workspace import ROBOT

# the table slab's top: it contains the support band, where the base's foot stands (m, base z)
FOOT = slab_top(TableConfig(), PerceptionConfig().support_tolerance)

SHARED = Path(__file__).resolve().parents[3] / "shared" / "data"
M2T2 = SHARED / "m2t2-robot-in-view"
# arm configurations reaching over the paper scene's table, in view of its camera, clear of every object
IN_VIEW = {"over the lamp": [0, -40, 0, 70, 0, -50, 0], "to the side": [-25, -55, 10, 70, 0, -55, 30]}
HELD = HeldBox((0.06, 0.06, 0.06), 0.04)
HELD_RADIUS = 0.06  # covers the 6 cm box about its centre (half diagonal 0.052 m)


@pytest.fixture(scope="module")
def robot():
    return load_robot("lwr4plus")


@pytest.fixture(scope="module", params=sorted(IN_VIEW))
def arm_frame(request, robot, tmp_path_factory):
    """(frame, instances, q): the paper scene with the arm at q holding a box, joints in frames.json."""
    q = np.radians(IN_VIEW[request.param])
    scene = paper_scene()
    _clear_of_objects(robot, q, scene, 0.05)
    root = write_arm_dataset(tmp_path_factory.mktemp("arm"), scene, robot, q, held=HELD)
    frame = open_dataset(root).read(0)
    instances = cv2.imread(str(root / "instances" / "000000.png"), cv2.IMREAD_UNCHANGED)
    return frame, instances, q


def _clear_of_objects(robot, q, scene, gap):
    """The test's premise: every link capsule is more than ``gap`` m from every object surface."""
    segs = robot.link_segments(q)
    for obj in scene.objects:
        mesh = obj.mesh()
        mesh.apply_transform(obj.T_base_object)
        pts = mesh.sample(4000, seed=0)
        assert not points_in_capsules(pts, segs, robot.capsules.radii + gap).any(), obj.name


def _pixel_points(frame, instances, result, inst):
    """Valid depth points (base frame) of the pixels of instance ``inst``."""
    d = frame.depth
    valid = (d > 0.15) & (d < 3.0)
    flat = np.flatnonzero((instances == inst).reshape(-1) & valid.reshape(-1))
    return flat_points(d.astype(np.float32), flat, frame.intrinsics, 1, result.T_base_camera).astype(float)


def _on_surface(pts, mesh, tol=0.01):
    """The points within ``tol`` of the mesh's box (rendered depth noise; flying pixels between a
    surface and the background carry its label but lie anywhere along the ray)."""
    lo, hi = mesh.bounds
    return pts[np.all((pts >= lo - tol) & (pts <= hi + tol), axis=1)]


def _inside_any(shapes, pts):
    inside = np.zeros(len(pts), dtype=bool)
    for s in shapes:
        inside |= s.contains(pts)
    return inside


# -- the point test --------------------------------------------------------------------------------
def test_points_in_capsules_matches_the_distance_to_each_segment() -> None:
    rng = np.random.default_rng(1)
    segs = rng.uniform(-0.5, 0.5, (6, 2, 3))
    segs[2, 1] = segs[2, 0]  # a sphere (zero-length capsule)
    radii = rng.uniform(0.02, 0.15, 6)
    pts = rng.uniform(-0.8, 0.8, (20000, 3))
    a, b = segs[:, 0][None], segs[:, 1][None]
    ab = b - a
    t = np.clip(
        np.einsum("nkj,nkj->nk", pts[:, None] - a, ab) / np.maximum(np.sum(ab * ab, -1), 1e-300), 0, 1
    )
    dist = np.linalg.norm(pts[:, None] - (a + t[..., None] * ab), axis=-1)
    expected = (dist <= radii).any(axis=1)
    got = points_in_capsules(pts.astype(np.float32), segs, radii)
    near_edge = np.abs(dist - radii).min(axis=1) < 1e-6  # float32 points: leave the boundary out
    assert expected.any() and (~expected).any()
    assert np.array_equal(got[~near_edge], expected[~near_edge])
    assert not points_in_capsules(pts, segs[:0], radii[:0]).any()


def test_fixed_links_and_placement(robot) -> None:
    assert SelfFilter().fixed_links("lwr4plus") == ("base_link_0", "link_1_0")
    T = placement((0.1, -0.45, 90.0))  # table -> base: the base origin sits at (0.1, -0.45) of the table
    assert np.allclose(invert(T)[:3, 3], [0.1, -0.45, 0.0])
    assert np.allclose(invert(T)[:3, 0], [0.0, 1.0, 0.0])  # base x along the table's y (yaw 90 deg)


def test_config_is_range_checked() -> None:
    with pytest.raises(ConfigError, match="self_filter.padding"):
        SelfFilterConfig(padding=-0.01)
    with pytest.raises(ConfigError, match="self_filter.held_object"):
        SelfFilterConfig(held_object=0.0)
    with pytest.raises(ConfigError, match="self_filter.robot_pose.yaw"):
        SelfFilterConfig(robot_pose=(0.0, 0.0, math.nan))
    with pytest.raises(ConfigError, match="no_such_robot"):
        SelfFilter(SelfFilterConfig(robot="no_such_robot")).model()


def test_frames_json_joint_positions_are_validated(tmp_path, arm_frame) -> None:
    frame, _, q = arm_frame
    assert frame.robot == "lwr4plus" and len(frame.joint_positions) == 7
    assert np.allclose(list(frame.joint_positions.values()), q)
    root = Path(frame.source).parents[1]
    meta = json.loads((root / "frames.json").read_text())
    meta["frames"][0]["joint_positions"] = {"a1": "zero"}
    bad = tmp_path / "bad"
    bad.mkdir()
    for sub in ("color", "depth"):
        (bad / sub).symlink_to(root / sub)
    (bad / "camera.json").write_text((root / "camera.json").read_text())
    (bad / "frames.json").write_text(json.dumps(meta))
    with pytest.raises(DatasetError, match="joint_positions.a1"):
        open_dataset(bad).read(0)


# -- synthetic frames with the arm in view ---------------------------------------------------------------
def test_arm_with_joints_is_never_inside_an_obstacle(robot, arm_frame) -> None:
    frame, instances, q = arm_frame
    sf = SelfFilter(SelfFilterConfig(held_object=HELD_RADIUS, held_offset=HELD.offset))
    result = perceive_filtered(Perceiver(), frame, sf)
    assert result.stats["robot_source"] == "joints" and result.stats["robot_points"] > 3000
    assert not [w for w in result.warnings if "robot" in w]
    shapes = [o.shape for o in result.obstacles]
    surface = arm_surface(robot, q, per_capsule=600)
    surface = surface[surface[:, 2] > FOOT]  # the base's bottom rests on the table top (the support)
    assert not _inside_any(shapes, surface).any(), "an obstacle contains the arm's surface"
    assert not _inside_any(shapes, robot.tool_position(q)[None]).any(), "an obstacle contains the tool"
    box = held_mesh(robot, q, HELD)
    assert not _inside_any(shapes, box.sample(3000, seed=0)).any(), "the held box is still an obstacle"
    held = _on_surface(_pixel_points(frame, instances, result, HELD_INSTANCE), box)
    assert len(held) > 1000 and not _inside_any(shapes, held).any(), "seen points of the held box remain"
    seen = _pixel_points(frame, instances, result, ROBOT_INSTANCE)
    seen = seen[points_in_capsules(seen, robot.link_segments(q), robot.capsules.radii + 0.01)]
    seen = seen[seen[:, 2] > FOOT]  # (noisy readings of the base's foot dip into the table slab)
    assert len(seen) > 3000 and not _inside_any(shapes, seen).any(), "seen points of the arm remain"
    for k in range(len(paper_scene().objects)):  # every object stays covered
        pts = _pixel_points(frame, instances, result, 2 + k)
        assert _inside_any([o.shape for o in result.objects], pts).mean() >= 0.995, f"object {k}"


def test_without_the_held_object_option_the_held_box_stays_an_obstacle(robot, arm_frame) -> None:
    frame, instances, q = arm_frame
    result = perceive_filtered(Perceiver(), frame, SelfFilter())
    held = _on_surface(_pixel_points(frame, instances, result, HELD_INSTANCE), held_mesh(robot, q, HELD))
    assert _inside_any([o.shape for o in result.objects], held).mean() >= 0.99


def test_arm_in_view_without_joints_is_warned_about_not_stopped(robot, arm_frame) -> None:
    frame, instances, q = arm_frame
    frame.joint_positions = None
    try:
        result = perceive_filtered(Perceiver(), frame, SelfFilter())
    finally:
        frame.joint_positions = dict(zip(robot.joint_names, q))
    assert result.stats["robot_source"] == "base"
    assert any("in view" in w and "joint positions are not known" in w for w in result.warnings)
    # the base column (which no joint moves) is still removed
    base = robot.link_segments(q)[:2]
    shapes = [o.shape for o in result.obstacles]
    seen = _pixel_points(frame, instances, result, ROBOT_INSTANCE)
    on_base = points_in_capsules(seen, base, robot.capsules.radii[:2]) & (seen[:, 2] > FOOT)
    assert on_base.sum() > 500 and not _inside_any(shapes, seen[on_base]).any()


def test_no_camera_pose_uses_the_robot_pose_on_the_table(robot, tmp_path) -> None:
    """Without a camera pose the base frame is the table frame and the robot stands at robot_pose."""
    q = np.radians(IN_VIEW["over the lamp"])
    scene = paper_scene()
    root = write_arm_dataset(tmp_path / "nopose", scene, robot, q, pose_given=False)
    frame = open_dataset(root).read(0)
    assert frame.T_base_camera is None
    T_true = np.asarray(json.loads((root / "ground_truth.json").read_text())["T_base_camera"])
    table_frame = perceive_filtered(Perceiver(), frame, None).T_base_camera  # camera in the table frame
    T_table_base = table_frame @ invert(T_true)
    assert abs(T_table_base[2, 3]) < 0.01 and T_table_base[2, 2] > 0.999  # the base stands on the table
    yaw = math.degrees(math.atan2(T_table_base[1, 0], T_table_base[0, 0]))
    pose = (float(T_table_base[0, 3]), float(T_table_base[1, 3]), yaw)
    result = perceive_filtered(Perceiver(), frame, SelfFilter(SelfFilterConfig(robot_pose=pose)))
    assert result.pose_source == "table" and result.stats["robot_points"] > 3000
    surface = arm_surface(robot, q)
    surface = surface[surface[:, 2] > FOOT] @ T_table_base[:3, :3].T + T_table_base[:3, 3]
    assert not _inside_any([o.shape for o in result.obstacles], surface).any()


def test_synthetic_arm_meshes_are_the_capsules(robot) -> None:
    q = np.radians(IN_VIEW["to the side"])
    for mesh, (a, b), r in zip(arm_meshes(robot, q), robot.link_segments(q), robot.capsules.radii):
        v = np.asarray(mesh.vertices)
        assert points_in_capsules(v, np.array([[a, b]]), np.array([r + 1e-6])).all()
        assert not points_in_capsules(v, np.array([[a, b]]), np.array([r * 0.9])).any()


# -- a real frame: a Franka arm in view holding a box, no joints given ---------------------------------
@pytest.mark.skipif(not M2T2.is_dir(), reason=f"{M2T2} is absent (the shared real frames are not here)")
def test_m2t2_robot_in_view_warned_and_held_sphere_removed() -> None:
    frame = open_dataset(M2T2).read(0)
    ee = np.asarray(json.loads((M2T2 / "gt" / "000000-meta.json").read_text())["ee_pose"])
    robot = "panda" if "panda" in _robots() else "lwr4plus"
    plain = perceive_filtered(Perceiver(), frame, SelfFilter(SelfFilterConfig(robot=robot)))
    assert any("in view" in w and "joint positions are not known" in w for w in plain.warnings)
    frame.T_base_tool = ee  # the gripper pose, no joints
    radius = 0.1
    sf = SelfFilter(SelfFilterConfig(robot=robot, held_object=radius))
    result = perceive_filtered(Perceiver(), frame, sf)
    assert result.stats["robot_source"] == "tool"
    assert any("in view" in w for w in result.warnings)  # the arm itself is still not removed
    g = result.grid
    assert g is not None
    flat = np.flatnonzero(g.valid)
    pts = flat_points(g.depth, flat, g.intrinsics, g.stride, result.T_base_camera).astype(float)
    near = np.linalg.norm(pts - ee[:3, 3], axis=1) < radius
    assert near.sum() > 2000  # the gripper and the box are in view
    codes = g.codes.reshape(-1)[flat[near]]
    assert np.all(codes == ROBOT), "points at the gripper were left to the obstacles"
    assert result.stats["robot_points"] >= plain.stats["robot_points"] + near.sum() // 2


def _robots() -> list[str]:
    from motion.robot import available_robots

    return available_robots()


def test_no_pose_and_no_support_leaves_the_robot_unplaced() -> None:
    """A wall in front of the camera, no pose: the robot cannot be placed, so nothing is removed."""
    from perception.frames import RGBDFrame
    from perception.synthetic import REALSENSE_640

    depth = np.full((480, 640), 1.0, np.float32)
    joints = {f"a{i}": 0.0 for i in range(1, 8)}
    frame = RGBDFrame(depth, REALSENSE_640, None, None, name="wall", joint_positions=joints)
    result = perceive_filtered(Perceiver(), frame, SelfFilter())
    assert result.pose_source == "camera" and result.stats["robot_points"] == 0
    assert any("the robot cannot be placed" in w for w in result.warnings)
