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

from perception.cloud import flat_points
from perception.frames import open_dataset
from perception.perceive import (
    Perceiver,
    PerceptionConfig,
    PerceptionResult,
    containment,
    perceive_frame,
    verify_coverage,
)
from perception.scene_kinds import WALL_ID, crowded_scene, make, pca_ellipsoid_volume, score
from perception.workspace import NOISE, OUTSIDE, ROBOT, SLAB, SUPPORT, Workspace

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
    assert cov.support > 0 and cov.covered >= cov.support  # the support band is inside the slab
    sc = score(res, r, crowded_scene()[1] if kind != "bin" else None)
    # every object's points are inside an obstacle, the support band included (the table slab
    # holds it); isolated pixels (an occluded sliver of the crowded flat box, 3 of its 477 points)
    # are inside their obstacle or a small noise box (perception.clusters.cover_noise)
    assert sc["min_inside"] >= 0.995, sc["objects"]
    # the noise counted is exactly what is left out of every obstacle
    assert res.grid is not None and cov.noise == int((res.grid.codes == NOISE).sum())
    assert sc["object_volume"] <= sc["pca_volume"]  # no larger than plain PCA ellipsoids


@pytest.mark.parametrize("kind", ["crowded", "top_down", "rolled", "crowded_hd"])
def test_every_2cm_gap_keeps_a_free_slot_with_exact_depth(kind: str) -> None:
    """Neighbours 2 cm apart: with exact depth (no flying pixels to cover) a slot at least 5 mm
    wide through each gap, 6 cm deep and 1-6 cm above the table, is free of every obstacle; the
    cans' box-like shapes face their neighbours (perception.fit, orientation)."""
    r = make(kind, noise=None)
    res = perceive_frame(r.frame)
    sc = score(res, r, crowded_scene()[1])
    assert not sc["merged"] and min(sc["gap_free"]) >= 0.005, sc["gap_free"]
    assert verify_coverage(res).coverage == 1.0


def test_bin_walls_are_obstacles_and_its_floor_the_support() -> None:
    r = make("bin")
    res = perceive_frame(r.frame)
    assert res.grid is not None and res.plane is not None
    walls = (r.instances == WALL_ID) & (r.frame.depth > 0)
    labels = res.point_labels()

    assert walls.sum() > 1000 and (labels[walls] > 0).mean() > 0.85  # wall pixels belong to obstacles
    codes = res.grid.codes[walls]
    boxed = np.zeros(res.grid.codes.size, dtype=bool)  # isolated pixels inside their noise boxes
    for pix in res.noise_pixels:
        boxed[pix] = True
    boxed = boxed.reshape(res.grid.codes.shape)[walls]
    assert np.all((labels[walls] >= 0) | (codes == OUTSIDE) | (codes == NOISE) | boxed)  # rest: support band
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
            for k, inside in object_coverage(res, seg).items():
                # inside an obstacle (the support band is in the table slab); the rest is bounded
                # noise (measured: m2t2 object 107, 0.12 %)
                assert inside >= 0.995, (k, inside)


def object_coverage(res: PerceptionResult, seg: np.ndarray) -> dict[int, float]:
    """Per ground-truth instance (labels > 100 of ``seg``): the fraction of its valid depth points
    in the workspace inside an obstacle (instances with fewer than 50 such points skipped)."""
    assert res.grid is not None
    g = res.grid
    out: dict[int, float] = {}
    for k in np.unique(seg[:: g.stride, :: g.stride][seg[:: g.stride, :: g.stride] > 100]):
        mine = (seg[:: g.stride, :: g.stride] == k) & g.valid & (g.codes != OUTSIDE)
        if mine.sum() < 50:
            continue
        pts = flat_points(g.depth, np.flatnonzero(mine), g.intrinsics, g.stride, res.T_base_camera)
        inside = np.zeros(len(pts), dtype=bool)
        for o in res.obstacles:
            inside |= o.shape.contains(pts.astype(np.float64))
        out[int(k)] = float(inside.mean())
    return out


@needs_shared
def test_every_m2t2_object_is_covered_with_the_support_band() -> None:
    """The flat cable on the table (object 106, within 4 mm of it) and every other object of the
    real frame: at least 99.5 % of its points inside an obstacle."""
    root = SHARED / "m2t2-robot-in-view"
    seg = np.asarray(cv2.imread(str(root / "gt" / "000000-seg.png"), cv2.IMREAD_UNCHANGED))
    res = Perceiver().perceive(open_dataset(root).read(0))
    cover = object_coverage(res, seg)
    assert set(cover) == set(range(101, 113)), sorted(cover)
    assert min(cover.values()) >= 0.995, cover
    assert cover[106] >= 0.999  # the cable: 75 % when the support band was exempt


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


@pytest.mark.parametrize("pose", [True, False])
def test_a_coarser_grid_keeps_the_contract_per_full_resolution_point(pose: bool) -> None:
    """1280x720 processed at stride 2 (grid_pixels), then topped up per pixel (perception.full_res):
    every full-resolution workspace point is inside an obstacle, verified from the obstacles, and
    each object's full-resolution points are >= 99.5 % inside; no neighbours merged."""
    r = make("crowded_hd", pose=pose)
    res = perceive_frame(r.frame, PerceptionConfig(grid_pixels=400_000))
    assert res.stride == 2 and res.grid is not None and res.grid.stride == 1
    assert res.grid.codes.shape == r.frame.depth.shape  # the contract's figures per full-res pixel
    cov = verify_coverage(res)
    assert cov.coverage == 1.0 and cov.covered == res.coverage.covered
    assert cov.workspace == int(((res.grid.codes != OUTSIDE) & res.grid.valid).sum())
    assert res.timings["full_res"] > 0
    sc = score(res, r, crowded_scene()[1])
    assert sc["min_inside"] >= 0.995, sc["objects"]
    assert not sc["merged"] and sc["object_volume"] <= sc["pca_volume"]
    assert containment(res) == 1.0  # grown parts still hold every fitted (grid) point


def test_a_coarser_grid_removes_the_robot_at_every_pixel() -> None:
    """The self-filter applies to the full-resolution candidates too: no point it marks is left
    to the obstacles, and the rest is covered."""
    r = make("crowded_hd")

    def robot(p: np.ndarray) -> np.ndarray:  # "the robot": everything above 10 cm
        return np.asarray(p[:, 2] > 0.1)

    res = perceive_frame(r.frame, PerceptionConfig(grid_pixels=400_000), robot_mask=robot)
    g = res.grid
    assert g is not None and g.stride == 1
    flat = np.flatnonzero(g.valid & (g.codes != OUTSIDE))
    pts = flat_points(g.depth, flat, g.intrinsics, 1, res.T_base_camera)
    codes = g.codes.reshape(-1)[flat]
    on = np.asarray(robot(pts))
    on_support = np.isin(codes, (SUPPORT, SLAB))  # classified before the filter, as on the grid
    assert np.all((codes[on] == ROBOT) | on_support[on])
    assert verify_coverage(res).coverage == 1.0 and res.coverage.robot > 1000
