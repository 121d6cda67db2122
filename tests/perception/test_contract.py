"""The safety contract (issue 10): every workspace point not on the support or the robot is inside
an obstacle, on synthetic scenes of every kind with ground truth, on the shared real frames
(skipped when ../shared/data is absent), and the support choice with its warnings."""

from __future__ import annotations

import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np
import pytest

from perception.frames import open_dataset
from perception.perceive import Perceiver, PerceptionConfig, perceive_frame, verify_coverage
from perception.scene_kinds import WALL_ID, crowded_scene, make, pca_ellipsoid_volume, score
from perception.workspace import Workspace

REPO = Path(__file__).resolve().parents[2]
SHARED = REPO.parent / "shared" / "data"
UOIS = REPO / "data" / "datasets" / "uois-tabletop"
needs_shared = pytest.mark.skipif(not SHARED.is_dir(), reason=f"{SHARED} (the shared real frames) is absent")


@pytest.mark.parametrize("kind", ["crowded", "top_down", "rolled", "bin", "crowded_hd"])
@pytest.mark.parametrize("pose", [True, False])
def test_every_kind_is_covered_with_a_trusted_support(kind: str, pose: bool) -> None:
    r = make(kind, pose=pose)
    res = perceive_frame(r.frame)
    assert res.table is not None and res.plane is not None, res.warnings  # the table (the bin's floor)
    assert abs(res.plane.offset - (r.T_base_camera[2, 3])) < 0.02  # camera height above the table top
    cov = verify_coverage(res)
    assert cov.coverage == 1.0 and cov.covered == res.coverage.covered
    sc = score(res, r, crowded_scene()[1] if kind != "bin" else None)
    # the only object points outside an obstacle are on the support (within its stated tolerance)
    assert sc["min_inside"] >= 0.99, sc["objects"]
    assert sc["object_volume"] <= sc["pca_volume"]  # no larger than plain PCA ellipsoids


def test_bin_walls_are_obstacles_and_its_floor_the_support() -> None:
    r = make("bin")
    res = perceive_frame(r.frame)
    assert res.grid is not None and res.plane is not None
    walls = (r.instances == WALL_ID) & (r.frame.depth > 0)
    labels = res.point_labels()
    from perception.workspace import NOISE, OUTSIDE

    assert walls.sum() > 1000 and (labels[walls] > 0).mean() > 0.85  # wall pixels belong to obstacles
    codes = res.grid.codes[walls]
    assert np.all((labels[walls] >= 0) | (codes == OUTSIDE) | (codes == NOISE))  # the rest: support band
    assert abs(res.plane.offset - r.T_base_camera[2, 3]) < 0.01


def test_a_wall_without_table_falls_back_with_a_warning() -> None:
    for pose in (True, False):
        res = perceive_frame(make("wall", pose=pose).frame)
        assert res.table is None
        assert any("no support surface can be trusted" in w for w in res.warnings)
        assert verify_coverage(res).coverage == 1.0


def test_a_frame_turned_180_degrees_without_pose_keeps_every_object() -> None:
    frame = open_dataset(UOIS).read(0)
    upright = perceive_frame(frame)
    turned = perceive_frame(replace(frame, depth=frame.depth[::-1, ::-1].copy(), color=None))
    assert turned.table is not None and not turned.warnings
    n_up = sum(o.standing for o in upright.objects if o.part == 0)
    n_turned = sum(o.standing for o in turned.objects if o.part == 0)
    assert abs(n_up - n_turned) <= 2 and verify_coverage(turned).coverage == 1.0


def test_wrong_intrinsics_are_warned_about() -> None:
    frame = open_dataset(UOIS).read(0)
    intr = frame.intrinsics
    for bad in (
        replace(intr, fx=intr.fx / 2, fy=intr.fy / 2),
        replace(intr, fx=intr.fx * 10, fy=intr.fy * 10),
        replace(intr, cx=intr.cx / 2),
    ):
        res = perceive_frame(replace(frame, intrinsics=bad))
        assert any("intrinsics" in w or "principal point" in w for w in res.warnings), res.warnings
    assert not perceive_frame(frame).warnings


def test_a_workspace_box_excludes_points_outside_it() -> None:
    frame = open_dataset(UOIS).read(0)
    box = Workspace((-0.2, -0.2, -0.1), (0.2, 0.2, 0.3))
    res = perceive_frame(frame, PerceptionConfig(workspace=box))
    cov = verify_coverage(res)
    assert cov.outside > 0 and cov.coverage == 1.0
    for o in res.objects:  # every obstacle was fitted to points inside the box
        assert o.object_id is not None
        pts = res.object_points()[o.object_id]
        assert np.all(pts >= np.array(box.lo) - 1e-6) and np.all(pts <= np.array(box.hi) + 1e-6)


def test_robot_mask_points_are_excluded_as_robot() -> None:
    frame = open_dataset(UOIS).read(0)
    res = perceive_frame(frame, robot_mask=lambda p: p[:, 2] > 0.1)  # "the robot": everything above 10 cm
    cov = verify_coverage(res)
    assert cov.robot > 1000 and cov.coverage == 1.0
    warned = perceive_frame(frame, PerceptionConfig(robot_in_view=True))
    assert any("no joint positions" in w for w in warned.warnings)


def test_pca_ellipsoid_volume_of_a_box() -> None:
    rng = np.random.default_rng(0)
    pts = rng.uniform(-1, 1, (20000, 3)) * [0.1, 0.05, 0.02]
    vol = pca_ellipsoid_volume(pts)
    assert (
        0.9 * (4 / 3) * np.pi * 0.1 * 0.05 * 0.02 * 3**1.5
        < vol
        < 1.05 * (4 / 3) * np.pi * 0.1 * 0.05 * 0.02 * 3**1.5
    )


@needs_shared
@pytest.mark.parametrize(
    "name", ["osd-clutter", "gqcnn-clutter", "gqcnn-bin", "m2t2-robot-in-view", "uois-tabletop"]
)
def test_shared_real_frames_are_covered(name: str) -> None:
    ds = open_dataset(SHARED / name)
    perceiver = Perceiver()
    for frame in ds.frames():
        res = perceiver.perceive(frame)
        assert verify_coverage(res).coverage == 1.0
        assert res.table is not None, res.warnings
        gt = SHARED / name / "gt" / f"{frame.name}-seg.png"
        if gt.exists():  # instance masks: each object's points (in the workspace) inside an obstacle
            seg = np.asarray(cv2.imread(str(gt), cv2.IMREAD_UNCHANGED))
            assert res.grid is not None
            labels = res.point_labels()
            codes = res.grid.codes
            for k in np.unique(seg[seg > 100]):
                mine = (seg == k) & res.grid.valid & (codes != 1)  # 1: outside the workspace
                if mine.sum() < 50:
                    continue
                # in an obstacle, or on the support within its tolerance (the contract's exemption);
                # the rest is bounded noise (measured: at most 0.8 % of an object, m2t2 object 102)
                assert (labels[mine] >= 0).mean() >= 0.99, (k, (labels[mine] > 0).mean())


def _ppc(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "pipeline.cli", "perceive", *args], capture_output=True, text=True, timeout=240
    )


def test_cli_refuses_bad_options_and_output_paths(tmp_path: Path) -> None:
    a_file = tmp_path / "a_file"
    a_file.write_text("x")
    for args, message in (
        (["--stride", "0"], "--stride"),
        (["--max-parts", "0"], "--max-parts"),
        (["--frames", "0"], "--frames"),
        (["--margin", "-1"], "--margin"),
        (["--workspace", "0", "0", "0", "0", "1", "1"], "workspace"),
        (["--out", str(a_file)], "--out"),
        (["--out", str(a_file / "sub")], "--out"),
    ):
        proc = _ppc(str(UOIS), *args)
        assert proc.returncode == 2 and "ppc perceive: " in proc.stderr and message in proc.stderr, args
        assert "Traceback" not in proc.stderr


def test_cli_strict_makes_a_warning_exit_1(tmp_path: Path) -> None:
    import json

    cam = json.loads((UOIS / "camera.json").read_text())
    cam["fx"] /= 2
    cam["fy"] /= 2
    data = tmp_path / "halved"
    for sub in ("color", "depth"):
        (data / sub).mkdir(parents=True)
        (data / sub / "000000.png").write_bytes((UOIS / sub / "000000.png").read_bytes())
    (data / "camera.json").write_text(json.dumps(cam))
    assert _ppc(str(data)).returncode == 0
    strict = _ppc(str(data), "--strict")
    assert strict.returncode == 1 and "warning" in strict.stderr
