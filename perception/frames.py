"""RGB-D frames and the dataset readers: the project's folder format, TUM RGB-D, a single pair.

The project's folder format (``docs/perception.md``)::

    DATASET/
      camera.json          width, height, fx, fy, cx, cy (pixels), depth_scale (depth units per metre),
                           optional T_base_camera (4x4 row-major, camera pose in the robot base frame)
      color/NNNNNN.png     8-bit RGB
      depth/NNNNNN.png     16-bit, 0 = no reading
      frames.json          optional: {"frames": [{"name": "000000", "stamp": s, "T_base_camera": 4x4}, ...]}
                           per frame, for the self-filter: "joint_positions" {name: rad}, "robot", "T_base_tool"
      ground_truth.json    optional (synthetic datasets): meshes and poses in the base frame

The camera frame is OpenCV's: x right, y down, z forward (metres). Readers list the frame names when
opened and read each frame only when asked (``read(i)`` raises :class:`DatasetError`; ``frames()``
reports a bad frame with its path through ``on_error`` and goes on to the next one).
"""

from __future__ import annotations

import json
import logging
import math
import struct
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from perception.errors import DatasetError

log = logging.getLogger("perception")

CAMERA_FILE = "camera.json"
FRAMES_FILE = "frames.json"
DEFAULT_RATE_HZ = 30.0  # stamps of frames without frames.json: index / 30 s
MAX_IMAGE_PIXELS = 50_000_000  # refuse to decode anything larger (a corrupt or hostile header)


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics (pixels) and the depth image scale (depth units per metre)."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    depth_scale: float = 1000.0

    @classmethod
    def from_dict(cls, data: Any, source: str = CAMERA_FILE) -> Intrinsics:
        """Validate and build from the ``camera.json`` keys; errors name ``source`` and the key."""
        if not isinstance(data, dict):
            raise DatasetError(
                f"{source}: expected a JSON object with width, height, fx, fy, cx, cy, depth_scale"
            )
        values: dict[str, float] = {}
        for key in ("width", "height", "fx", "fy", "cx", "cy", "depth_scale"):
            if key not in data:
                if key == "depth_scale":
                    values[key] = 1000.0
                    continue
                raise DatasetError(f"{source}: missing key '{key}'")
            v = data[key]
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise DatasetError(f"{source}: key '{key}' must be a finite number, got {v!r}")
            values[key] = float(v)
        for key in ("width", "height"):
            if values[key] != int(values[key]) or not 1 <= values[key] <= 100_000:
                raise DatasetError(f"{source}: key '{key}' must be a positive integer, got {data[key]!r}")
        for key in ("fx", "fy", "depth_scale"):
            if values[key] <= 0:
                raise DatasetError(f"{source}: key '{key}' must be > 0, got {data[key]!r}")
        return cls(
            int(values["width"]),
            int(values["height"]),
            values["fx"],
            values["fy"],
            values["cx"],
            values["cy"],
            values["depth_scale"],
        )

    def to_dict(self) -> dict[str, Any]:
        return {k: getattr(self, k) for k in ("width", "height", "fx", "fy", "cx", "cy", "depth_scale")}

    @property
    def matrix(self) -> NDArray[np.float64]:
        """The 3x3 camera matrix K."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])


@dataclass
class RGBDFrame:
    """One registered colour + depth frame.

    ``color`` (H, W, 3) uint8 RGB or None; ``depth`` (H, W) float32 metres along the optical axis,
    0 or NaN = no reading; ``T_base_camera`` 4x4 camera pose in the robot base frame, or None when
    unknown (perception then places the base frame on the table); ``stamp`` seconds."""

    depth: NDArray[np.float32]
    intrinsics: Intrinsics
    color: NDArray[np.uint8] | None = None
    T_base_camera: NDArray[np.float64] | None = None
    stamp: float = 0.0
    index: int = 0
    name: str = ""
    source: str = ""  # where it came from (the depth image path), for messages
    # -- the robot at this frame, for the self-filter (perception.self_filter); frames.json keys
    joint_positions: dict[str, float] | None = None  # joint name -> rad at the frame's stamp
    robot: str | None = None  # robot model name (data/robots/NAME.urdf) or URDF path
    T_base_tool: NDArray[np.float64] | None = None  # tool pose (4x4, base frame) when joints are unknown

    @property
    def shape(self) -> tuple[int, int]:
        return int(self.depth.shape[0]), int(self.depth.shape[1])


# -- validation helpers ---------------------------------------------------------------------------
def parse_pose(value: Any, where: str) -> NDArray[np.float64]:
    """A 4x4 rigid transform (nested lists, row-major) validated; errors name ``where``."""
    try:
        T = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise DatasetError(f"{where}: expected a 4x4 matrix of numbers") from exc
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise DatasetError(f"{where}: expected a finite 4x4 matrix, got shape {T.shape}")
    R = T[:3, :3]
    if (
        not np.allclose(R.T @ R, np.eye(3), atol=1e-4)
        or np.linalg.det(R) < 0
        or not np.allclose(T[3], [0, 0, 0, 1])
    ):
        raise DatasetError(f"{where}: not a rigid transform (rotation must be orthonormal, last row 0 0 0 1)")
    return T


def parse_robot_meta(
    meta: dict[str, Any], where: str
) -> tuple[dict[str, float] | None, str | None, NDArray[np.float64] | None]:
    """The robot keys of a ``frames.json`` entry: ``joint_positions`` {joint name: rad},
    ``robot`` (model name or URDF path), ``T_base_tool`` (4x4); each optional (None)."""
    joints = meta.get("joint_positions")
    if joints is not None:
        if not isinstance(joints, dict) or not joints:
            raise DatasetError(
                f"{where}: 'joint_positions' must be an object {{joint name: rad}}, got {joints!r}"
            )
        for key, v in joints.items():
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise DatasetError(
                    f"{where}: joint_positions.{key} must be a finite number of rad, got {v!r}"
                )
        joints = {str(k): float(v) for k, v in joints.items()}
    robot = meta.get("robot")
    if robot is not None and (not isinstance(robot, str) or not robot):
        raise DatasetError(f"{where}: 'robot' must be a model name or URDF path, got {robot!r}")
    tool = meta.get("T_base_tool")
    return joints, robot, None if tool is None else parse_pose(tool, f"{where} T_base_tool")


def _read_json(path: Path) -> Any:
    try:
        return json.loads(path.read_text())
    except FileNotFoundError as exc:
        raise DatasetError(f"{path}: file not found") from exc
    except (OSError, UnicodeDecodeError) as exc:
        raise DatasetError(f"{path}: cannot read ({exc})") from exc
    except json.JSONDecodeError as exc:
        raise DatasetError(f"{path}: invalid JSON ({exc.msg} at line {exc.lineno})") from exc


def load_camera(path: str | Path) -> tuple[Intrinsics, NDArray[np.float64] | None]:
    """``camera.json`` -> (intrinsics, T_base_camera or None)."""
    path = Path(path)
    data = _read_json(path)
    intr = Intrinsics.from_dict(data, str(path))
    pose = data.get("T_base_camera")
    return intr, None if pose is None else parse_pose(pose, f"{path}: T_base_camera")


def _png_size(data: bytes) -> tuple[int, int, int, int] | None:
    """(width, height, bit depth, colour type) from a PNG header, or None if not a PNG."""
    if len(data) < 26 or data[:8] != b"\x89PNG\r\n\x1a\n" or data[12:16] != b"IHDR":
        return None
    w, h = struct.unpack(">II", data[16:24])
    return w, h, data[24], data[25]


def read_image(path: str | Path, kind: str, size: tuple[int, int] | None = None) -> NDArray[Any]:
    """Read a colour (``kind="color"``: (H, W, 3) uint8 RGB) or depth (``"depth"``: (H, W) uint16)
    image, checking size ``(width, height)`` from the header before decoding anything."""
    import cv2

    path = Path(path)
    try:
        data = path.read_bytes()
    except FileNotFoundError as exc:
        raise DatasetError(f"{path}: {kind} image not found") from exc
    except OSError as exc:
        raise DatasetError(f"{path}: cannot read {kind} image ({exc})") from exc
    header = _png_size(data)
    if header is not None:
        w, h, bits, ctype = header
        if size is not None and (w, h) != tuple(size):
            raise DatasetError(
                f"{path}: {kind} image is {w}x{h}, expected {size[0]}x{size[1]} (camera intrinsics)"
            )
        if w * h > MAX_IMAGE_PIXELS:
            raise DatasetError(f"{path}: {kind} image is {w}x{h}, larger than {MAX_IMAGE_PIXELS} pixels")
        if kind == "depth" and (bits != 16 or ctype != 0):
            raise DatasetError(
                f"{path}: depth image must be 16-bit single-channel PNG (bit depth {bits}, colour type {ctype})"
            )
    img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED) if data else None
    if img is None:
        raise DatasetError(f"{path}: {kind} image is truncated or not a decodable image")
    if size is not None and (img.shape[1], img.shape[0]) != tuple(size):
        raise DatasetError(
            f"{path}: {kind} image is {img.shape[1]}x{img.shape[0]}, expected {size[0]}x{size[1]} (camera intrinsics)"
        )
    if kind == "depth":
        if img.ndim != 2 or img.dtype != np.uint16:
            raise DatasetError(
                f"{path}: depth image must be 16-bit single-channel, got {img.dtype} with shape {img.shape}"
            )
        return img
    if img.dtype != np.uint8:
        raise DatasetError(f"{path}: colour image must be 8-bit, got {img.dtype}")
    if img.ndim == 2:
        return cv2.cvtColor(img, cv2.COLOR_GRAY2RGB)
    if img.shape[2] == 4:
        return cv2.cvtColor(img, cv2.COLOR_BGRA2RGB)
    return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)


def make_frame(
    color_path: Path | None,
    depth_path: Path,
    intr: Intrinsics,
    *,
    T_base_camera: NDArray[np.float64] | None = None,
    stamp: float = 0.0,
    index: int = 0,
    name: str = "",
) -> RGBDFrame:
    """Read one colour/depth pair into a frame (depth converted to metres)."""
    size = (intr.width, intr.height)
    depth_raw = read_image(depth_path, "depth", size)
    color = None if color_path is None else read_image(color_path, "color", size)
    depth = depth_raw.astype(np.float32) * np.float32(1.0 / intr.depth_scale)
    return RGBDFrame(depth, intr, color, T_base_camera, stamp, index, name, str(depth_path))


# -- datasets -------------------------------------------------------------------------------------
class Dataset:
    """A sequence of frames read lazily. Subclasses set ``root`` and implement ``__len__``, ``read``."""

    root: Path
    kind: str = "dataset"

    def __len__(self) -> int:
        raise NotImplementedError

    def read(self, i: int) -> RGBDFrame:
        """Frame ``i``; raises :class:`DatasetError` naming the path at fault."""
        raise NotImplementedError

    def frames(
        self, on_error: Callable[[DatasetError], None] | None = None, limit: int | None = None
    ) -> Iterator[RGBDFrame]:
        """Every readable frame in order; a bad one is passed to ``on_error`` (default: logged as
        a warning) and skipped. ``limit`` caps the number of frames attempted."""
        n = len(self) if limit is None else min(len(self), max(0, int(limit)))
        for i in range(n):
            try:
                frame = self.read(i)
            except DatasetError as exc:
                if on_error is None:
                    log.warning("skipping frame %d: %s", i, exc)
                else:
                    on_error(exc)
                continue
            yield frame

    def __iter__(self) -> Iterator[RGBDFrame]:
        return self.frames()

    def describe(self) -> str:
        return f"{self.kind} dataset {self.root} ({len(self)} frames)"


class FolderDataset(Dataset):
    """The project's folder format (see the module docstring)."""

    kind = "folder"

    def __init__(self, root: str | Path):
        self.root = Path(root)
        if not self.root.is_dir():
            raise DatasetError(f"{self.root}: dataset directory not found")
        self.intrinsics, self.T_base_camera = load_camera(self.root / CAMERA_FILE)
        names = {p.stem for sub in ("color", "depth") for p in (self.root / sub).glob("*.png")}
        if not names:
            raise DatasetError(f"{self.root}: no frames (expected color/NNNNNN.png and depth/NNNNNN.png)")
        self.names = sorted(names)
        self.meta: dict[str, dict[str, Any]] = {}
        meta_path = self.root / FRAMES_FILE
        if meta_path.exists():
            data = _read_json(meta_path)
            entries = data.get("frames") if isinstance(data, dict) else None
            if not isinstance(entries, list):
                raise DatasetError(
                    f'{meta_path}: expected {{"frames": [{{"name": ..., "stamp": ...}}, ...]}}'
                )
            for k, entry in enumerate(entries):
                if not isinstance(entry, dict) or "name" not in entry:
                    raise DatasetError(f"{meta_path}: frames[{k}] needs a 'name'")
                self.meta[str(entry["name"])] = entry

    def __len__(self) -> int:
        return len(self.names)

    def read(self, i: int) -> RGBDFrame:
        name = self.names[i]
        meta = self.meta.get(name, {})
        where = f"{self.root / FRAMES_FILE}: frame {name}"
        pose = (
            parse_pose(meta["T_base_camera"], f"{where} T_base_camera")
            if meta.get("T_base_camera") is not None
            else self.T_base_camera
        )
        stamp = meta.get("stamp", i / DEFAULT_RATE_HZ)
        if isinstance(stamp, bool) or not isinstance(stamp, (int, float)) or not math.isfinite(stamp):
            raise DatasetError(f"{where}: 'stamp' must be a number of seconds, got {stamp!r}")
        color = self.root / "color" / f"{name}.png"
        frame = make_frame(
            color,
            self.root / "depth" / f"{name}.png",
            self.intrinsics,
            T_base_camera=pose,
            stamp=float(stamp),
            index=i,
            name=name,
        )
        frame.joint_positions, frame.robot, frame.T_base_tool = parse_robot_meta(meta, where)
        return frame


class PairDataset(Dataset):
    """One colour/depth pair given on the command line, with its ``camera.json``."""

    kind = "pair"

    def __init__(self, color: str | Path | None, depth: str | Path, camera: str | Path):
        self.color = None if color is None else Path(color)
        self.depth = Path(depth)
        self.root = self.depth.parent
        self.intrinsics, self.T_base_camera = load_camera(camera)

    def __len__(self) -> int:
        return 1

    def read(self, i: int) -> RGBDFrame:
        if i != 0:
            raise IndexError(i)
        return make_frame(
            self.color, self.depth, self.intrinsics, T_base_camera=self.T_base_camera, name=self.depth.stem
        )


# -- dataset kinds defined in modules built on this one (perception.bag: ROS bags) ----------------
# They import this module, so they register here instead of being imported (no import circle);
# perception/__init__.py imports them, so every `import perception...` has them registered.
READERS: list[tuple[Callable[[Path], bool], Callable[[Path, Any], Dataset]]] = []


def register_reader(probe: Callable[[Path], bool], opener: Callable[[Path, Any], Dataset]) -> None:
    """``open_dataset(path, options=...)`` returns ``opener(path, options)`` when ``probe(path)``."""
    READERS.append((probe, opener))


def open_dataset(
    path: str | Path,
    *,
    depth: str | Path | None = None,
    camera: str | Path | None = None,
    options: Any = None,
) -> Dataset:
    """The reader for ``path``: a folder-format directory (has ``camera.json`` and ``depth/``), a TUM
    directory (has ``rgb.txt`` and ``depth.txt``), a registered kind (a ROS bag; ``options``: its
    reader's options, e.g. ``perception.bag.BagOptions``), or, with ``depth`` and ``camera`` given,
    a single pair whose colour image is ``path``."""
    p = Path(path)
    if depth is not None:
        if camera is None:
            raise DatasetError(f"{depth}: a single colour/depth pair needs --camera camera.json")
        return PairDataset(p, depth, camera)
    if not p.exists():
        raise DatasetError(f"{p}: dataset not found")
    for probe, opener in READERS:
        if probe(p):
            return opener(p, options)
    if (p / CAMERA_FILE).exists() or (p / "depth").is_dir():
        return FolderDataset(p)
    raise DatasetError(
        f"{p}: not a dataset (expected camera.json + color/ + depth/, or TUM rgb.txt + depth.txt)"
    )
