"""Dataset readers: the folder format, TUM, single pairs, and bad input reported with its path."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from perception.errors import DatasetError
from perception.folder_writer import import_dataset, write_camera, write_frame
from perception.frames import FolderDataset, Intrinsics, PairDataset, open_dataset
from perception.tum import TumDataset

INTR = Intrinsics(64, 48, 50.0, 50.0, 32.0, 24.0, 1000.0)


def _dataset(root: Path, n: int = 3) -> Path:
    write_camera(root, INTR)
    rng = np.random.default_rng(0)
    for i in range(n):
        write_frame(
            root,
            f"{i:06d}",
            rng.integers(0, 255, (48, 64, 3), dtype=np.uint8),
            np.full((48, 64), 0.5 + 0.1 * i),
            INTR,
        )
    return root


def test_folder_reads_lazily_and_converts_depth(tmp_path: Path) -> None:
    ds = open_dataset(_dataset(tmp_path))
    assert isinstance(ds, FolderDataset) and len(ds) == 3
    frames = list(ds.frames())
    assert [f.index for f in frames] == [0, 1, 2]
    assert frames[2].depth.dtype == np.float32 and np.allclose(frames[2].depth, 0.7)
    assert frames[0].color.shape == (48, 64, 3) and frames[0].T_base_camera is None
    assert frames[1].stamp == pytest.approx(1 / 30)


def test_frames_json_gives_stamps_and_poses(tmp_path: Path) -> None:
    root = _dataset(tmp_path, 2)
    T = np.eye(4)
    T[:3, 3] = [0.1, 0.2, 0.3]
    (root / "frames.json").write_text(
        json.dumps({"frames": [{"name": "000001", "stamp": 4.5, "T_base_camera": T.tolist()}]})
    )
    f = open_dataset(root).read(1)
    assert f.stamp == 4.5 and np.allclose(f.T_base_camera, T)


@pytest.mark.parametrize(
    "camera, key",
    [
        ({"width": 64, "height": 48, "fx": 50, "fy": 50, "cx": 32}, "cy"),
        ({"width": 64, "height": 48, "fx": -1, "fy": 50, "cx": 32, "cy": 24}, "fx"),
        ({"width": "64", "height": 48, "fx": 50, "fy": 50, "cx": 32, "cy": 24}, "width"),
        ({"width": 64.5, "height": 48, "fx": 50, "fy": 50, "cx": 32, "cy": 24}, "width"),
    ],
)
def test_wrong_intrinsics_file_names_file_and_key(tmp_path: Path, camera: dict, key: str) -> None:
    root = _dataset(tmp_path, 1)
    (root / "camera.json").write_text(json.dumps(camera))
    with pytest.raises(DatasetError, match=rf"camera.json: .*'{key}'"):
        open_dataset(root)


def test_bad_json_and_missing_dataset(tmp_path: Path) -> None:
    root = _dataset(tmp_path, 1)
    (root / "camera.json").write_text("{width: 1")
    with pytest.raises(DatasetError, match="camera.json: invalid JSON"):
        open_dataset(root)
    with pytest.raises(DatasetError, match="not found"):
        open_dataset(tmp_path / "nope")


def test_bad_frames_are_reported_with_path_and_skipped(tmp_path: Path) -> None:
    root = _dataset(tmp_path, 5)
    (root / "depth" / "000001.png").unlink()  # missing
    data = (root / "depth" / "000002.png").read_bytes()
    (root / "depth" / "000002.png").write_bytes(data[: len(data) // 2])  # truncated
    cv2.imwrite(str(root / "color" / "000003.png"), np.zeros((480, 640, 3), np.uint8))  # mis-sized
    errors: list[str] = []
    frames = list(open_dataset(root).frames(on_error=lambda e: errors.append(str(e))))
    assert [f.name for f in frames] == ["000000", "000004"]
    assert len(errors) == 3
    assert "depth/000001.png" in errors[0] and "not found" in errors[0]
    assert "depth/000002.png" in errors[1] and "truncated" in errors[1]
    assert "color/000003.png" in errors[2] and "640x480, expected 64x48" in errors[2]


def test_huge_image_is_refused_from_its_header(tmp_path: Path) -> None:
    root = _dataset(tmp_path, 1)
    # a PNG header claiming 100000 x 100000 pixels, followed by garbage: never decoded
    png = (root / "depth" / "000000.png").read_bytes()
    header = png[:16] + (100000).to_bytes(4, "big") * 2 + png[24:]
    (root / "depth" / "000000.png").write_bytes(header)
    with pytest.raises(DatasetError, match=r"depth/000000.png: depth image is 100000x100000, expected 64x48"):
        open_dataset(root).read(0)


def test_8bit_depth_is_rejected(tmp_path: Path) -> None:
    root = _dataset(tmp_path, 1)
    cv2.imwrite(str(root / "depth" / "000000.png"), np.zeros((48, 64), np.uint8))
    with pytest.raises(DatasetError, match="16-bit"):
        open_dataset(root).read(0)


def test_tum_associates_by_timestamp(tmp_path: Path) -> None:
    (tmp_path / "rgb").mkdir()
    (tmp_path / "depth").mkdir()
    rgb_lines, depth_lines = ["# rgb"], ["# depth"]
    for k, t in enumerate([1.0, 1.033, 1.066]):
        cv2.imwrite(str(tmp_path / "rgb" / f"{t:.3f}.png"), np.zeros((480, 640, 3), np.uint8))
        cv2.imwrite(
            str(tmp_path / "depth" / f"{t + 0.005:.3f}.png"), np.full((480, 640), 5000 * (1 + k), np.uint16)
        )
        rgb_lines.append(f"{t:.3f} rgb/{t:.3f}.png")
        depth_lines.append(f"{t + 0.005:.3f} depth/{t + 0.005:.3f}.png")
    depth_lines.append("5.0 depth/none.png")  # no colour within 20 ms: not a pair
    (tmp_path / "rgb.txt").write_text("\n".join(rgb_lines))
    (tmp_path / "depth.txt").write_text("\n".join(depth_lines))
    ds = open_dataset(tmp_path)
    assert isinstance(ds, TumDataset) and len(ds) == 3
    f = ds.read(2)
    assert np.allclose(f.depth, 3.0)  # factor 5000
    assert f.stamp == pytest.approx(0.066) and f.intrinsics.fx == 525.0


def test_single_pair(tmp_path: Path) -> None:
    root = _dataset(tmp_path, 1)
    ds = open_dataset(
        root / "color" / "000000.png", depth=root / "depth" / "000000.png", camera=root / "camera.json"
    )
    assert isinstance(ds, PairDataset) and len(ds) == 1
    assert np.allclose(ds.read(0).depth, 0.5)
    with pytest.raises(DatasetError, match="--camera"):
        open_dataset(root / "color" / "000000.png", depth=root / "depth" / "000000.png")


def test_import_is_lossless_and_keeps_attribution(tmp_path: Path) -> None:
    src = _dataset(tmp_path / "src", 2)
    (src / "README.md").write_text("credits")
    (src / "LICENSE").write_text("MIT")
    dst = tmp_path / "dst"
    assert import_dataset(src, dst) == 2
    for sub in ("color", "depth"):
        for name in ("000000", "000001"):
            a = cv2.imread(str(src / sub / f"{name}.png"), cv2.IMREAD_UNCHANGED)
            b = cv2.imread(str(dst / sub / f"{name}.png"), cv2.IMREAD_UNCHANGED)
            assert np.array_equal(a, b)
    assert (dst / "README.md").read_text() == "credits" and (dst / "LICENSE").exists()


def test_bundled_real_dataset_is_readable() -> None:
    uois = Path(__file__).resolve().parents[2] / "data" / "datasets" / "uois-tabletop"
    ds = open_dataset(uois)
    assert len(ds) == 6 and ds.intrinsics.width == 640
    assert (uois / "LICENSE").exists() and "Chris Xie" in (uois / "README.md").read_text()
