"""Writing frames in the project's folder format (``camera.json``, ``color/``, ``depth/``,
``frames.json``; docs/perception.md), and converting any readable dataset into it."""

from __future__ import annotations

import json
import shutil
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from perception.errors import DatasetError
from perception.frames import CAMERA_FILE, FRAMES_FILE, Intrinsics, open_dataset


def write_camera(root: str | Path, intr: Intrinsics, T_base_camera: ArrayLike | None = None) -> Path:
    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    data = intr.to_dict()
    if T_base_camera is not None:
        data["T_base_camera"] = np.asarray(T_base_camera, float).round(9).tolist()
    path = root / CAMERA_FILE
    path.write_text(json.dumps(data, indent=1) + "\n")
    return path


def write_frame(
    root: str | Path, name: str, color: NDArray[np.uint8] | None, depth_m: ArrayLike, intr: Intrinsics
) -> None:
    """Write ``color/NAME.png`` (RGB) and ``depth/NAME.png`` (metres -> uint16 units of 1/depth_scale;
    invalid = 0)."""
    import cv2

    root = Path(root)
    (root / "depth").mkdir(parents=True, exist_ok=True)
    d = np.asarray(depth_m, dtype=np.float64) * intr.depth_scale
    raw = np.where(np.isfinite(d) & (d > 0), np.clip(np.round(d), 0, 65535), 0).astype(np.uint16)
    if not cv2.imwrite(str(root / "depth" / f"{name}.png"), raw):
        raise DatasetError(f"{root / 'depth' / name}.png: cannot write")
    if color is not None:
        (root / "color").mkdir(parents=True, exist_ok=True)
        if not cv2.imwrite(
            str(root / "color" / f"{name}.png"), cv2.cvtColor(np.asarray(color, np.uint8), cv2.COLOR_RGB2BGR)
        ):
            raise DatasetError(f"{root / 'color' / name}.png: cannot write")


def write_frames_meta(root: str | Path, entries: Sequence[dict[str, Any]]) -> Path:
    path = Path(root) / FRAMES_FILE
    path.write_text(json.dumps({"frames": list(entries)}, indent=1) + "\n")
    return path


def import_dataset(
    src: str | Path,
    dst: str | Path,
    *,
    attribution: Sequence[str] = ("README.md", "LICENSE"),
    options: Any = None,
) -> int:
    """Convert any readable dataset at ``src`` (``options`` as for :func:`open_dataset`) into the
    folder format at ``dst`` (frames renumbered ``000000``..., depth re-encoded losslessly; per-frame
    poses, joint positions and robot in ``frames.json``) and copy its attribution files. Bad frames
    are reported and skipped. Returns the number of frames written."""
    ds = open_dataset(src, options=options)
    dst = Path(dst)
    ds_pose = getattr(ds, "T_base_camera", None)
    write_camera(dst, ds.intrinsics, ds_pose)  # type: ignore[attr-defined]
    entries = []
    for k, frame in enumerate(ds.frames()):
        name = f"{k:06d}"
        write_frame(dst, name, frame.color, frame.depth.astype(np.float64), frame.intrinsics)
        entry: dict[str, Any] = {"name": name, "stamp": frame.stamp, "source": Path(frame.source).name}
        if frame.T_base_camera is not None and (
            ds_pose is None or not np.array_equal(frame.T_base_camera, ds_pose)
        ):
            entry["T_base_camera"] = np.asarray(frame.T_base_camera, float).round(12).tolist()
        if frame.joint_positions is not None:
            entry["joint_positions"] = frame.joint_positions
        if frame.robot is not None:
            entry["robot"] = frame.robot
        entries.append(entry)
    write_frames_meta(dst, entries)
    for fname in attribution:
        if (Path(src) / fname).exists():
            shutil.copy2(Path(src) / fname, dst / fname)
    return len(entries)
