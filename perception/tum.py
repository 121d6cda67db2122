"""TUM RGB-D sequences as datasets: ``rgb.txt`` and ``depth.txt`` lists associated by stamp.

Registered with :func:`perception.frames.register_reader`, so ``open_dataset(path)`` opens a
directory holding both lists.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from perception.errors import DatasetError
from perception.frames import (
    CAMERA_FILE,
    Dataset,
    Intrinsics,
    RGBDFrame,
    load_camera,
    make_frame,
    register_reader,
)

# TUM RGB-D: the ROS default intrinsics of the Freiburg sequences and the depth factor
TUM_DEFAULT = {
    "width": 640,
    "height": 480,
    "fx": 525.0,
    "fy": 525.0,
    "cx": 319.5,
    "cy": 239.5,
    "depth_scale": 5000.0,
}
TUM_MAX_DT = 0.02  # s, colour/depth association tolerance (as the TUM tools)


def _read_tum_list(path: Path) -> list[tuple[float, str]]:
    try:
        lines = path.read_text().splitlines()
    except OSError as exc:
        raise DatasetError(f"{path}: cannot read ({exc})") from exc
    out = []
    for n, line in enumerate(lines, 1):
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        parts = line.split()
        try:
            out.append((float(parts[0]), parts[1]))
        except (ValueError, IndexError) as exc:
            raise DatasetError(f"{path}: line {n}: expected 'timestamp filename', got {line!r}") from exc
    return out


class TumDataset(Dataset):
    """TUM RGB-D layout: ``rgb.txt`` and ``depth.txt`` (timestamp, file), associated by nearest
    timestamp within 20 ms; depth factor 5000. Intrinsics from a ``camera.json`` beside them if
    present, else the Freiburg ROS defaults (525, 525, 319.5, 239.5)."""

    kind = "tum"

    def __init__(self, root: str | Path):
        self.root = Path(root)
        rgb = _read_tum_list(self.root / "rgb.txt")
        depth = _read_tum_list(self.root / "depth.txt")
        cam = self.root / CAMERA_FILE
        if cam.exists():
            self.intrinsics, self.T_base_camera = load_camera(cam)
        else:
            self.intrinsics, self.T_base_camera = Intrinsics(**TUM_DEFAULT), None  # type: ignore[arg-type]
        self.pairs: list[tuple[float, str, str]] = []
        if rgb:
            t_rgb = np.array([t for t, _ in rgb])
            used: set[int] = set()
            for t, dfile in depth:
                j = int(np.argmin(np.abs(t_rgb - t)))
                if abs(t_rgb[j] - t) <= TUM_MAX_DT and j not in used:
                    used.add(j)
                    self.pairs.append((t, rgb[j][1], dfile))
        if not self.pairs:
            raise DatasetError(
                f"{self.root}: no colour/depth pairs within {TUM_MAX_DT * 1000:.0f} ms in rgb.txt and depth.txt"
            )
        self.t0 = self.pairs[0][0]

    def __len__(self) -> int:
        return len(self.pairs)

    def read(self, i: int) -> RGBDFrame:
        t, cfile, dfile = self.pairs[i]
        return make_frame(
            self.root / cfile,
            self.root / dfile,
            self.intrinsics,
            T_base_camera=self.T_base_camera,
            stamp=t - self.t0,
            index=i,
            name=Path(dfile).stem,
        )


def _is_tum(path: Path) -> bool:
    return (path / "rgb.txt").exists() and (path / "depth.txt").exists()


register_reader(_is_tum, lambda path, options: TumDataset(path))
