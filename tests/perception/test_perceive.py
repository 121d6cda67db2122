"""End to end on synthetic ground truth and the bundled real frames; bad input; stable ids."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np
import pytest

from perception.errors import FrameError
from perception.frames import RGBDFrame, open_dataset
from perception.perceive import Perceiver, PerceptionConfig, containment, perceive_frame, verify_coverage
from perception.synthetic import evaluate, load_ground_truth
from perception.table import TableConfig, slab_top

UOIS = Path(__file__).resolve().parents[2] / "data" / "datasets" / "uois-tabletop"


def _instances(root: Path, name: str) -> np.ndarray:
    return np.asarray(cv2.imread(str(root / "instances" / f"{name}.png"), cv2.IMREAD_UNCHANGED))


def test_paper_scene_against_ground_truth(paper_dir: Path) -> None:
    ds, gt = open_dataset(paper_dir), load_ground_truth(paper_dir)
    perceiver = Perceiver()
    ids = []
    for frame in ds.frames():
        r = perceiver.perceive(frame)
        ev = evaluate(r, gt, _instances(paper_dir, frame.name))
        assert ev["observed_inside"] == 1.0  # by construction
        assert ev["found"] == ev["present"] == 5
        for obj in ev["objects"]:
            assert obj["surface_inside"] > 0.75, obj  # true surface, all sides, incl. the unseen ones
        assert 1.0 < ev["tightness"] < 4.0
        lamp = next(o for o in ev["objects"] if o["name"] == "lamp")
        assert lamp["surface_inside"] > 0.8
        assert r.pose_source == "given"
        assert r.table is not None
        assert r.table.label == "table" and r.table.shape.exponent == 2.0
        # slab centre 0.1 m below its top, which is the support band's top (17 mm above the plane z = 0)
        top = slab_top(TableConfig(), PerceptionConfig().support_tolerance)
        assert abs(r.table.shape.center[2] - (top - 0.1)) < 0.01
        ids.append(sorted(o.id for o in r.objects))
    assert ids[0] == ids[1]  # static scene: the same ids


def test_lamp_gets_several_superellipsoids(paper_dir: Path) -> None:
    r = perceive_frame(open_dataset(paper_dir).read(0))
    gt = load_ground_truth(paper_dir)
    lamp = next(o for o in gt.objects if o["name"] == "lamp")
    x, y = lamp["T_base_object"][0][3], lamp["T_base_object"][1][3]
    near = [o for o in r.objects if np.hypot(o.shape.center[0] - x, o.shape.center[1] - y) < 0.05]
    assert len(near) >= 2


def test_touching_objects_are_split(touching_dir: Path) -> None:
    r = perceive_frame(open_dataset(touching_dir).read(0))
    ev = evaluate(r, load_ground_truth(touching_dir), _instances(touching_dir, "000000"))
    assert ev["observed_inside"] == 1.0 and ev["found"] == 2
    assert len(r.objects) >= 4  # each pair needs at least two superellipsoids
    assert ev["tightness"] < 4.0


def test_without_pose_the_base_frame_is_on_the_table(paper_nopose_dir: Path) -> None:
    frame = open_dataset(paper_nopose_dir).read(0)
    assert frame.T_base_camera is None
    r = perceive_frame(frame)
    assert r.pose_source == "table"
    T = r.T_base_camera
    # the camera is above the table (z up) and the origin is where the optical axis meets it
    assert T[2, 3] > 0.3
    axis_hit = T[:3, 3] + T[:3, 2] * (-T[2, 3] / T[2, 2])
    assert np.allclose(axis_hit, 0.0, atol=1e-6)
    ev = evaluate(r, load_ground_truth(paper_nopose_dir), _instances(paper_nopose_dir, "000000"))
    assert ev["found"] == 5 and min(o["surface_inside"] for o in ev["objects"]) > 0.7


def test_floor_is_larger_but_the_table_is_chosen() -> None:
    r = perceive_frame(open_dataset(UOIS).read(4))  # a coffee table on a carpet
    assert r.plane is not None
    assert 0.35 < r.plane.offset < 0.6  # camera height above the table, not the floor (~1 m)
    assert len(r.object_ids) >= 3


def test_chair_seat_beside_the_table_is_not_the_table() -> None:
    r = perceive_frame(open_dataset(UOIS).read(3))
    assert r.plane is not None
    assert r.plane.offset > 0.35  # the seat's plane is ~8 cm higher (offset ~0.30)
    assert len(r.object_ids) >= 4


def test_real_frames_are_fully_covered() -> None:
    perceiver = Perceiver()
    for frame in open_dataset(UOIS).frames():
        r = perceiver.perceive(frame)
        assert containment(r) == 1.0
        # every workspace point is now an obstacle (floor, chair, walls: non-standing objects);
        # the objects standing on the table are counted as before
        standing = {o.object_id for o in r.objects if o.standing}
        assert 3 <= len(standing) <= 16
        assert verify_coverage(r).coverage == 1.0
        d = r.to_dict()
        assert d["obstacles"][0]["id"] == "table"
        for o in d["obstacles"]:
            assert {"id", "center", "semi_axes", "m", "rotation", "label", "points"} <= set(o)
            assert len(o["rotation"]) == 4


def _frame(depth: np.ndarray, like: RGBDFrame) -> RGBDFrame:
    return replace(like, depth=depth.astype(np.float32), color=None)


@pytest.fixture(scope="module")
def real0() -> RGBDFrame:
    return open_dataset(UOIS).read(0)


def test_all_zero_and_nan_depth(real0: RGBDFrame) -> None:
    for depth in (np.zeros_like(real0.depth), np.full_like(real0.depth, np.nan)):
        with pytest.raises(FrameError, match=r"depth/000000.png: no usable depth"):
            perceive_frame(_frame(depth, real0))


def test_no_table_in_view(real0: RGBDFrame) -> None:
    # walls: a plane facing the camera, and one seen obliquely from the side; nothing could stand on
    # them. Issue 10: not an error any more but a warning and the safe fallback (every point an obstacle)
    intr = real0.intrinsics
    u = (np.arange(intr.width) - intr.cx) / intr.fx
    n = np.array([-0.7, 0.0, -0.7]) / np.hypot(0.7, 0.7)
    side = np.broadcast_to(1.0 / -(n[0] * u + n[2]), real0.depth.shape)
    for wall in (np.full_like(real0.depth, 1.2), side):
        r = perceive_frame(_frame(wall, real0))
        assert r.table is None and r.pose_source == "camera"
        assert any("no support surface can be trusted" in w for w in r.warnings)
        cov = verify_coverage(r)
        assert cov.coverage == 1.0 and cov.support == 0 and cov.covered > 0.99 * cov.workspace


def test_empty_table(paper_dir: Path) -> None:
    frame = open_dataset(paper_dir).read(0)
    r = perceive_frame(frame)
    labels = r.point_labels()
    depth = frame.depth.copy()
    depth[labels > 0] = 0.0  # remove every object reading
    r2 = perceive_frame(replace(frame, depth=depth))
    assert r2.objects == [] and r2.table is not None and r2.table.label == "table"


def test_huge_frame_is_decimated_with_a_warning(real0: RGBDFrame) -> None:
    big = np.repeat(np.repeat(real0.depth, 3, axis=0), 3, axis=1)
    intr = replace(
        real0.intrinsics,
        width=1920,
        height=1440,
        fx=real0.intrinsics.fx * 3,
        fy=real0.intrinsics.fy * 3,
        cx=real0.intrinsics.cx * 3 + 1,
        cy=real0.intrinsics.cy * 3 + 1,
    )
    r = perceive_frame(replace(real0, depth=big, color=None, intrinsics=intr))
    assert r.stride >= 2 and "larger than expected" in r.warnings[0]
    assert containment(r) == 1.0 and len(r.object_ids) >= 3


def test_wrong_intrinsics_for_the_image(real0: RGBDFrame) -> None:
    bad = replace(real0, intrinsics=replace(real0.intrinsics, width=320))
    with pytest.raises(FrameError, match="intrinsics say 320x480"):
        perceive_frame(bad)


def test_a_bad_frame_leaves_tracking_intact(paper_dir: Path) -> None:
    ds = open_dataset(paper_dir)
    perceiver = Perceiver()
    first = sorted(o.id for o in perceiver.perceive(ds.read(0)).objects)
    with pytest.raises(FrameError):
        perceiver.perceive(_frame(np.zeros_like(ds.read(1).depth), ds.read(1)))
    again = sorted(o.id for o in perceiver.perceive(ds.read(1)).objects)
    assert again == first


def test_margin_is_respected(paper_dir: Path) -> None:
    r = perceive_frame(open_dataset(paper_dir).read(0), PerceptionConfig().with_margin(0.2))
    for oid, pts in r.object_points().items():
        levels = np.min([o.shape.level(pts) for o in r.objects if o.object_id == oid], axis=0)
        assert np.all(levels * 1.2 <= 1.0 + 1e-6)


def test_a_pose_that_is_not_rigid_is_a_clear_error(paper_dir: Path) -> None:
    frame = open_dataset(paper_dir).read(0)
    assert frame.T_base_camera is not None
    skewed = frame.T_base_camera.copy()
    skewed[:3, 0] *= 1.1  # a stretched axis
    with pytest.raises(FrameError, match="T_base_camera is not a rigid transform"):
        perceive_frame(replace(frame, T_base_camera=skewed))
    nearly = frame.T_base_camera.copy()
    nearly[:3, :3] *= 1 + 2e-5  # within the readers' 1e-4: used, as the nearest rotation
    r = perceive_frame(replace(frame, T_base_camera=nearly))
    R = r.T_base_camera[:3, :3]
    assert np.allclose(R.T @ R, np.eye(3), atol=1e-12) and containment(r) == 1.0
    for o in r.objects:
        assert np.allclose(o.shape.rotation.T @ o.shape.rotation, np.eye(3), atol=1e-12)
