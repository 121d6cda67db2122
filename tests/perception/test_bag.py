"""ROS bags as datasets: real bags written with rosbags' own writers (ROS 2 MCAP and SQLite, ROS 1),
with the topic names and encodings of the RealSense ROS driver, read back through open_dataset."""

from __future__ import annotations

import math
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any, cast

import cv2
import numpy as np
import pytest
from rosbags.rosbag1 import Writer as Writer1
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Writer2
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from perception.bag import BagDataset
from perception.bag_options import BagOptions
from perception.errors import DatasetError
from perception.folder_writer import import_dataset
from perception.frames import open_dataset
from perception.perceive import Perceiver, PerceptionConfig
from perception.table import TableConfig, slab_top

REPO = Path(__file__).resolve().parents[2]
UOIS = REPO / "data" / "datasets" / "uois-tabletop"
RS_BAG = REPO / "data" / "datasets" / "realsense-d435-bag" / "single_depth_color_640x480.bag"
STORAGES = ("mcap", "sqlite3", "ros1")
opened = cast(Callable[..., Any], open_dataset)  # frames and datasets as Any: the tests read optional fields
CAM = "camera_color_optical_frame"
JOINTS = [f"lwr_a{k}_joint" for k in range(1, 8)]  # a driver's names for the model's a1..a7
T0 = 1_700_000_000.0  # Unix s of the first frame


def rot_z(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])


def pose(R: np.ndarray, p: Any) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, p
    return T


def quat_xyzw(R: np.ndarray) -> tuple[float, float, float, float]:
    w = math.sqrt(max(0.0, 1 + R[0, 0] + R[1, 1] + R[2, 2])) / 2
    if w > 1e-6:
        return (
            (R[2, 1] - R[1, 2]) / (4 * w),
            (R[0, 2] - R[2, 0]) / (4 * w),
            (R[1, 0] - R[0, 1]) / (4 * w),
            w,
        )
    x = math.sqrt(max(0.0, 1 + R[0, 0] - R[1, 1] - R[2, 2])) / 2
    return (x, (R[0, 1] + R[1, 0]) / (4 * x), (R[0, 2] + R[2, 0]) / (4 * x), (R[2, 1] - R[1, 2]) / (4 * x))


# camera looking down 50 deg at the table from 0.6 m up, in the base frame; optical frame below a link
T_BASE_LINK = pose(rot_z(0.3), [0.1, -0.6, 0.6])
R_LINK_OPT = np.array(
    [[0, 0, 1.0], [-1, 0, 0], [0, -1, 0]]
)  # optical (z fwd, x right, y down) in a link (x fwd)
R_TILT = np.array([[math.cos(0.87), 0, math.sin(0.87)], [0, 1, 0], [-math.sin(0.87), 0, math.cos(0.87)]])
T_LINK_OPT = pose(R_TILT @ R_LINK_OPT, [0.0, 0.015, 0.0])
T_BASE_CAMERA = T_BASE_LINK @ T_LINK_OPT


class BagWriter:
    """rosbags' writer for one storage, with the messages a camera driver and robot publish."""

    def __init__(self, path: Path, storage: str) -> None:
        self.ros1 = storage == "ros1"
        self.ts = get_typestore(Stores.ROS1_NOETIC if self.ros1 else Stores.ROS2_HUMBLE)
        if self.ros1:
            self.ts.register(
                get_types_from_msg("geometry_msgs/TransformStamped[] transforms", "tf2_msgs/msg/TFMessage")
            )
            self.w: Any = Writer1(path)
        else:
            plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
            self.w = Writer2(path, version=9, storage_plugin=plugin)
        self.conns: dict[str, Any] = {}
        self.seq = 0

    def __enter__(self) -> BagWriter:
        self.w.open()
        return self

    def __exit__(self, *exc: Any) -> None:
        self.w.close()

    def write(self, topic: str, msgtype: str, msg: Any, t: float) -> None:
        if topic not in self.conns:
            self.conns[topic] = self.w.add_connection(topic, msgtype, typestore=self.ts)
        ser = self.ts.serialize_ros1 if self.ros1 else self.ts.serialize_cdr
        self.w.write(self.conns[topic], int(round(t * 1e9)), ser(msg, msgtype))

    def header(self, stamp: float, frame_id: str) -> Any:
        sec = int(math.floor(stamp))
        t = self.ts.types["builtin_interfaces/msg/Time"](sec=sec, nanosec=int(round((stamp - sec) * 1e9)))
        kw = {"seq": self.seq} if self.ros1 else {}
        self.seq += 1
        return self.ts.types["std_msgs/msg/Header"](stamp=t, frame_id=frame_id, **kw)

    def image(self, topic: str, stamp: float, arr: np.ndarray, encoding: str, frame_id: str = CAM,
              pad: int = 0, big: bool = False, log: float | None = None) -> None:  # fmt: skip
        a = np.ascontiguousarray(arr)
        if big:
            a = a.astype(a.dtype.newbyteorder(">"))
        h, w = a.shape[:2]
        rows = a.view(np.uint8).reshape(h, -1)
        step = rows.shape[1] + pad
        data = np.zeros((h, step), np.uint8)
        data[:, : rows.shape[1]] = rows
        msg = self.ts.types["sensor_msgs/msg/Image"](
            header=self.header(stamp, frame_id), height=h, width=w, encoding=encoding,
            is_bigendian=int(big), step=step, data=data.reshape(-1),
        )  # fmt: skip
        self.write(topic, "sensor_msgs/msg/Image", msg, stamp + 0.003 if log is None else log)

    def compressed(self, topic: str, stamp: float, data: bytes, fmt: str, frame_id: str = CAM) -> None:
        msg = self.ts.types["sensor_msgs/msg/CompressedImage"](
            header=self.header(stamp, frame_id), format=fmt, data=np.frombuffer(data, np.uint8)
        )
        self.write(topic, "sensor_msgs/msg/CompressedImage", msg, stamp + 0.004)

    def info(self, topic: str, stamp: float, intr: Any, frame_id: str = CAM) -> None:
        K = np.array([intr.fx, 0, intr.cx, 0, intr.fy, intr.cy, 0, 0, 1.0])
        P = np.array([intr.fx, 0, intr.cx, 0, 0, intr.fy, intr.cy, 0, 0, 0, 1.0, 0])
        names = ("D", "K", "R", "P") if self.ros1 else ("d", "k", "r", "p")
        roi = self.ts.types["sensor_msgs/msg/RegionOfInterest"](
            x_offset=0, y_offset=0, height=0, width=0, do_rectify=False
        )
        msg = self.ts.types["sensor_msgs/msg/CameraInfo"](
            header=self.header(stamp, frame_id), height=intr.height, width=intr.width, distortion_model="plumb_bob",
            binning_x=0, binning_y=0, roi=roi, **dict(zip(names, (np.zeros(5), K, np.eye(3).reshape(-1), P), strict=True)),
        )  # fmt: skip
        self.write(topic, "sensor_msgs/msg/CameraInfo", msg, stamp + 0.002)

    def tf(self, topic: str, stamp: float, edges: list[tuple[str, str, np.ndarray]]) -> None:
        ty = self.ts.types
        out = []
        for parent, child, T in edges:
            x, y, z, w = quat_xyzw(T[:3, :3])
            tr = ty["geometry_msgs/msg/Transform"](
                translation=ty["geometry_msgs/msg/Vector3"](x=T[0, 3], y=T[1, 3], z=T[2, 3]),
                rotation=ty["geometry_msgs/msg/Quaternion"](x=x, y=y, z=z, w=w),
            )
            out.append(
                ty["geometry_msgs/msg/TransformStamped"](
                    header=self.header(stamp, parent), child_frame_id=child, transform=tr
                )
            )
        self.write(topic, "tf2_msgs/msg/TFMessage", ty["tf2_msgs/msg/TFMessage"](transforms=out), stamp)

    def joints(self, stamp: float, names: list[str], q: Any) -> None:
        msg = self.ts.types["sensor_msgs/msg/JointState"](
            header=self.header(stamp, ""),
            name=names,
            position=np.asarray(q, float),
            velocity=np.zeros(0),
            effort=np.zeros(0),
        )
        self.write("/joint_states", "sensor_msgs/msg/JointState", msg, stamp + 0.001)


def q_at(t: float) -> np.ndarray:
    """The recorded arm's joints (rad) at time t (s since T0): each moves linearly."""
    return np.array([0.1, -0.3, 0.0, 1.2, 0.0, -0.9, 0.2]) + 0.05 * t * np.arange(1, 8)


def write_driver_bag(path: Path, storage: str, frames: list[Any], *, compressed: bool = False,
                     period: float = 1 / 15) -> Path:  # fmt: skip
    """The frames as realsense2_camera records them (align_depth on): colour, aligned depth, both
    camera_infos, the unaligned depth's camera_info, tf_static base -> link -> optical, joint_states."""
    with BagWriter(path, storage) as w:
        w.tf("/tf_static", T0, [("base_link", "camera_link", T_BASE_LINK), ("camera_link", CAM, T_LINK_OPT)])
        for k, f in enumerate(frames):
            t = T0 + k * period
            w.joints(t - 0.01, JOINTS, q_at(t - 0.01 - T0))
            w.joints(t + 0.01, JOINTS, q_at(t + 0.01 - T0))
            w.info("/camera/color/camera_info", t, f.intrinsics)
            w.info("/camera/aligned_depth_to_color/camera_info", t + 0.001, f.intrinsics)
            depth_mm = np.round(f.depth * 1000).astype(np.uint16)
            if compressed:
                ok, png = cv2.imencode(".png", cv2.cvtColor(f.color, cv2.COLOR_RGB2BGR))
                w.compressed(
                    "/camera/color/image_raw/compressed", t, png.tobytes(), "rgb8; png compressed bgr8"
                )
                ok, dpng = cv2.imencode(".png", depth_mm)
                head = np.array([1], "<i4").tobytes() + np.zeros(2, "<f4").tobytes()
                w.compressed("/camera/aligned_depth_to_color/image_raw/compressedDepth", t + 0.002,
                             head + dpng.tobytes(), "16UC1; compressedDepth png")  # fmt: skip
            else:
                w.image("/camera/color/image_raw", t, f.color, "rgb8")
                w.image("/camera/aligned_depth_to_color/image_raw", t + 0.002, depth_mm, "16UC1")
    return path


@pytest.fixture(scope="module")
def uois_frames() -> list[Any]:
    return list(opened(UOIS).frames())


def posed(frames: list[Any]) -> list[Any]:
    """The folder frames with the camera pose the bag's tf gives."""
    for f in frames:
        f.T_base_camera = T_BASE_CAMERA
    return frames


def obstacles(frames: Any) -> list[list[tuple[str, np.ndarray]]]:
    p = Perceiver(PerceptionConfig())
    out = []
    for f in frames:
        r = p.perceive(f)
        out.append(
            [
                (
                    o.id,
                    np.concatenate(
                        [o.shape.center, o.shape.semi_axes, o.shape.rotation.reshape(-1), [o.shape.exponent]]
                    ),
                )
                for o in r.obstacles
            ]
        )
    return out


@pytest.mark.parametrize("storage", STORAGES)
def test_bag_gives_the_folder_frames_and_obstacles(
    tmp_path: Path, storage: str, uois_frames: list[Any]
) -> None:
    bag = write_driver_bag(tmp_path / ("b.bag" if storage == "ros1" else "b"), storage, uois_frames)
    ds = opened(bag)
    assert type(ds) is BagDataset
    assert len(ds) == len(uois_frames) and ds.unpaired == (0, 0)
    assert ds.color is not None and ds.color.topic == "/camera/color/image_raw"
    assert ds.depth.topic == "/camera/aligned_depth_to_color/image_raw"
    errors: list[DatasetError] = []
    frames: list[Any] = list(ds.frames(on_error=errors.append))
    assert not errors
    for f, g in zip(frames, uois_frames, strict=True):
        assert np.array_equal(f.depth, g.depth) and np.array_equal(f.color, g.color)
        assert f.intrinsics == g.intrinsics
        np.testing.assert_allclose(f.T_base_camera, T_BASE_CAMERA, atol=1e-9)
        assert f.robot == "lwr4plus" and sorted(f.joint_positions) == [f"a{k}" for k in range(1, 8)]
        np.testing.assert_allclose(
            [f.joint_positions[f"a{k}"] for k in range(1, 8)], q_at(f.stamp - T0), atol=1e-9
        )
    assert frames[2].stamp == pytest.approx(T0 + 2 / 15, abs=1e-6)
    got, want = obstacles(frames), obstacles(posed(uois_frames))
    assert [[i for i, _ in fr] for fr in got] == [[i for i, _ in fr] for fr in want]
    for fa, fb in zip(got, want, strict=True):
        for (_, a), (_, b) in zip(fa, fb, strict=True):  # the tf pose is T_BASE_CAMERA to ~1e-15
            np.testing.assert_allclose(a, b, atol=1e-9)
    ds.close()


@pytest.mark.parametrize("storage", ("mcap", "ros1"))
def test_compressed_topics_decode_to_the_same_frames(
    tmp_path: Path, storage: str, uois_frames: list[Any]
) -> None:
    bag = write_driver_bag(
        tmp_path / ("c.bag" if storage == "ros1" else "c"), storage, uois_frames[:2], compressed=True
    )
    ds = opened(bag)
    assert (
        ds.depth.topic.endswith("compressedDepth") and ds.color.msgtype == "sensor_msgs/msg/CompressedImage"
    )
    for f, g in zip(ds.frames(), uois_frames[:2], strict=True):
        assert np.array_equal(f.depth, g.depth) and np.array_equal(f.color, g.color)


def test_storage_file_alone_and_import_to_folder(tmp_path: Path, uois_frames: list[Any]) -> None:
    bag = write_driver_bag(tmp_path / "b", "mcap", uois_frames[:3])
    (tmp_path / "b" / "metadata.yaml").unlink()  # the .mcap file alone
    mcap = next((tmp_path / "b").glob("*.mcap"))
    n = import_dataset(mcap, tmp_path / "folder")
    assert n == 3
    back = opened(tmp_path / "folder")
    meta = __import__("json").loads((tmp_path / "folder" / "frames.json").read_text())["frames"]
    assert meta[1]["stamp"] == pytest.approx(T0 + 1 / 15, abs=1e-6)
    assert meta[1]["robot"] == "lwr4plus" and set(meta[1]["joint_positions"]) == {
        f"a{k}" for k in range(1, 8)
    }
    for f, g in zip(back.frames(), uois_frames[:3], strict=True):
        assert np.array_equal(f.depth, g.depth) and np.array_equal(f.color, g.color)
        np.testing.assert_allclose(f.T_base_camera, T_BASE_CAMERA, atol=1e-9)
        assert f.joint_positions is not None and f.robot == "lwr4plus"
    assert bag.exists()


# -- synthetic small frames: encodings, tf, pairing, refusals -------------------------------------------
W, H = 32, 24


class Intr:
    width, height, fx, fy, cx, cy = W, H, 30.0, 30.0, 15.5, 11.5


def small(w: BagWriter, t: float, color_enc: str = "rgb8", depth: str = "16UC1", **kw: Any) -> None:
    """One small colour + depth frame on the driver's topics at stamp t."""
    rgb = (np.arange(W * H * 3) % 251).astype(np.uint8).reshape(H, W, 3)
    conv = {"rgb8": rgb, "bgr8": rgb[..., ::-1], "mono8": rgb[..., 0],
            "rgba8": np.dstack([rgb, np.full((H, W), 7, np.uint8)]), "bgra8": np.dstack([rgb[..., ::-1], np.full((H, W), 7, np.uint8)])}  # fmt: skip
    w.image(
        "/camera/color/image_raw",
        t,
        conv[color_enc],
        color_enc,
        log=kw.get("log"),
        **{k: v for k, v in kw.items() if k != "log"},
    )
    mm = (800 + np.arange(W * H) % 400).astype(np.uint16).reshape(H, W)
    arr = mm if depth == "16UC1" else mm.astype(np.float32) / 1000
    log = kw.pop("log", None)
    w.image("/camera/aligned_depth_to_color/image_raw", t + 0.001, arr, depth, log=log, **kw)


def small_bag(
    path: Path, storage: str = "mcap", stamps: tuple[float, ...] = (0.0, 0.1, 0.2), **kw: Any
) -> BagWriter:
    w = BagWriter(path.with_suffix(".bag") if storage == "ros1" else path, storage)
    w.__enter__()
    w.info("/camera/color/camera_info", T0, Intr)
    for s in stamps:
        small(w, T0 + s, **kw)
    return w


@pytest.mark.parametrize("enc", ["rgb8", "bgr8", "rgba8", "bgra8", "mono8"])
@pytest.mark.parametrize("depth", ["16UC1", "32FC1"])
def test_image_encodings_padding_and_byte_order(tmp_path: Path, enc: str, depth: str) -> None:
    w = small_bag(tmp_path / "e", "ros1" if enc == "bgr8" else "sqlite3", (0.0,), color_enc=enc, depth=depth,
                  pad=3 if enc == "rgba8" else 0, big=depth == "32FC1")  # fmt: skip
    w.__exit__()
    f = opened(tmp_path / ("e.bag" if enc == "bgr8" else "e")).read(0)
    rgb = (np.arange(W * H * 3) % 251).astype(np.uint8).reshape(H, W, 3)
    want = np.repeat(rgb[..., :1], 3, axis=2) if enc == "mono8" else rgb
    assert np.array_equal(f.color, want)
    mm = (800 + np.arange(W * H) % 400).reshape(H, W)
    np.testing.assert_allclose(f.depth, mm / 1000, rtol=1e-6)
    assert f.T_base_camera is None and f.joint_positions is None


def test_jpeg_colour_and_inverse_depth_png(tmp_path: Path) -> None:
    w = BagWriter(tmp_path / "j", "mcap")
    w.__enter__()
    w.info("/camera/color/camera_info", T0, Intr)
    rgb = np.zeros((H, W, 3), np.uint8)
    rgb[:, :, 0] = 200  # red
    ok, jpg = cv2.imencode(".jpg", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    w.compressed("/camera/color/image_raw/compressed", T0, jpg.tobytes(), "rgb8; jpeg compressed bgr8")
    z = np.full((H, W), 1.25, np.float32)
    z[0, 0] = 0
    a, b = 100.0, 10.0  # compressed_depth_image_transport: v = a / z + b, 0 = no reading
    v = np.where(z > 0, a / np.maximum(z, 1e-6) + b, 0).round().astype(np.uint16)
    head = np.array([0], "<i4").tobytes() + np.array([a, b], "<f4").tobytes()
    w.compressed("/camera/depth/image_raw/compressedDepth", T0 + 0.005,
                 head + cv2.imencode(".png", v)[1].tobytes(), "32FC1; compressedDepth png")  # fmt: skip
    ok, d16 = cv2.imencode(
        ".png", np.full((H, W), 1234, np.uint16)
    )  # compressed_image_transport's 16-bit PNG
    w.compressed(
        "/camera/aligned_depth_to_color/image_raw/compressed",
        T0 + 0.002,
        d16.tobytes(),
        "16UC1; png compressed ",
    )
    w.__exit__()
    ds16 = opened(
        tmp_path / "j", options=BagOptions(depth_topic="/camera/aligned_depth_to_color/image_raw/compressed")
    )
    assert np.all(ds16.read(0).depth == np.float32(1234) * np.float32(0.001))
    auto = opened(tmp_path / "j")  # of the two depth topics, the aligned one
    assert auto.depth.topic == "/camera/aligned_depth_to_color/image_raw/compressed"
    f = opened(
        tmp_path / "j", options=BagOptions(depth_topic="/camera/depth/image_raw/compressedDepth")
    ).read(0)
    assert abs(int(f.color[5, 5, 0]) - 200) <= 3 and f.color[5, 5, 1] <= 3
    assert f.depth[0, 0] == 0
    np.testing.assert_allclose(f.depth[1:, 1:], a / (np.round(a / 1.25 + b) - b), rtol=1e-6)


def test_tf_interpolated_at_the_frame_stamp(tmp_path: Path) -> None:
    """A camera on a moving link (dynamic /tf at 10 Hz) below a static chain: the pose at a frame
    between two tf messages is the slerp/lerp of the two."""
    w = small_bag(tmp_path / "t", "sqlite3", (0.025, 0.05))
    w.tf(
        "/tf_static",
        T0,
        [("world", "base_link", pose(np.eye(3), [1.0, 0, 0])), ("base_link", "arm", np.eye(4))],
    )
    for k in range(3):
        w.tf("/tf", T0 + 0.1 * k, [("arm", CAM, pose(rot_z(0.4 * k), [0.1 * k, 0, 0.5]))])
    w.__exit__()
    ds = opened(tmp_path / "t", options=BagOptions(base_frame="base_link"))
    f0, f1 = ds.read(0), ds.read(1)
    np.testing.assert_allclose(f0.T_base_camera, pose(rot_z(0.1), [0.025, 0, 0.5]), atol=1e-5)
    np.testing.assert_allclose(f1.T_base_camera, pose(rot_z(0.2), [0.05, 0, 0.5]), atol=1e-5)
    f_world = opened(tmp_path / "t").read(1)  # default base: the tree's root, 'world'
    np.testing.assert_allclose(f_world.T_base_camera, pose(rot_z(0.2), [1.05, 0, 0.5]), atol=1e-5)


def test_tf_without_a_path_and_non_monotonic_stamps_are_reported(tmp_path: Path) -> None:
    w = small_bag(tmp_path / "p", "mcap", (0.0, 0.1, 0.2))
    small(w, T0 + 0.05, log=T0 + 0.3)  # recorded after the others, stamped before: goes back in time
    w.tf("/tf_static", T0, [("world", "base_link", np.eye(4)), ("other", CAM, np.eye(4))])
    w.__exit__()
    ds = opened(tmp_path / "p", options=BagOptions(base_frame="base_link"))
    errors: list[DatasetError] = []
    frames = list(ds.frames(on_error=errors.append))
    assert frames == []
    msgs = [str(e) for e in errors]
    assert any(
        "non-monotonic" in m and "/camera/color/image_raw" in m and f"{T0 + 0.05:.6f}" in m for m in msgs
    )
    assert (
        sum(
            "no path from camera frame 'camera_color_optical_frame' to base frame 'base_link'" in m
            for m in msgs
        )
        == 3
    )
    assert all(str(tmp_path / "p") in m for m in msgs)


def test_pairing_tolerance_and_size_mismatch(tmp_path: Path) -> None:
    w = small_bag(tmp_path / "s", "ros1", (0.0, 0.1))
    w.image(
        "/camera/color/image_raw", T0 + 0.3, np.zeros((H, W, 3), np.uint8), "rgb8"
    )  # no depth within 20 ms
    w.image("/camera/aligned_depth_to_color/image_raw", T0 + 0.33, np.zeros((H, W), np.uint16), "16UC1")
    w.image(
        "/camera/color/image_raw", T0 + 0.4, np.zeros((H + 2, W, 3), np.uint8), "rgb8"
    )  # not the info's size
    w.image("/camera/aligned_depth_to_color/image_raw", T0 + 0.41, np.zeros((H + 2, W), np.uint16), "16UC1")
    w.__exit__()
    ds = opened(tmp_path / "s.bag")
    assert len(ds) == 3 and ds.unpaired == (1, 1)
    errors: list[DatasetError] = []
    assert len(list(ds.frames(on_error=errors.append))) == 2
    assert "have no partner within 20 ms" in str(errors[0]) and f"{T0 + 0.3:.6f}" in str(errors[0])
    assert "size mismatch" in str(errors[1]) and f"{T0 + 0.4:.6f}" in str(errors[1])
    assert len(opened(tmp_path / "s.bag", options=BagOptions(tolerance=0.05))) == 4


def test_several_cameras_are_refused_unless_chosen(tmp_path: Path) -> None:
    w = small_bag(tmp_path / "m", "mcap", (0.0,))
    for cam in ("/cam_left", "/cam_right"):
        w.image(f"{cam}/color/image_raw", T0, np.zeros((H, W, 3), np.uint8), "rgb8")
    w.__exit__()
    with pytest.raises(
        DatasetError, match="several color topics.*cameras /cam_left, /cam_right, /camera.*--color-topic"
    ):
        opened(tmp_path / "m")
    ds = opened(tmp_path / "m", options=BagOptions(color_topic="/camera/color/image_raw"))
    assert len(ds) == 1
    with pytest.raises(DatasetError, match="--depth-topic /nope: no such image topic"):
        opened(
            tmp_path / "m", options=BagOptions(color_topic="/cam_left/color/image_raw", depth_topic="/nope")
        )


def test_unregistered_depth_and_unknown_encoding_are_refused(tmp_path: Path) -> None:
    w = BagWriter(tmp_path / "u", "sqlite3")
    w.__enter__()
    w.info("/camera/color/camera_info", T0, Intr)
    w.image("/camera/color/image_raw", T0, np.zeros((H, W, 3), np.uint8), "rgb8")
    w.image(
        "/camera/depth/image_rect_raw",
        T0,
        np.zeros((H, W), np.uint16),
        "16UC1",
        frame_id="camera_depth_optical_frame",
    )
    w.image("/camera/infra1/image_rect_raw", T0, np.zeros((H, W, 2), np.uint8), "yuv422")
    w.__exit__()
    with pytest.raises(DatasetError, match="not registered to colour.*frame_id 'camera_depth_optical_frame'"):
        opened(tmp_path / "u")
    with pytest.raises(DatasetError, match="encoding 'yuv422' is not a depth encoding"):
        opened(tmp_path / "u", options=BagOptions(depth_topic="/camera/infra1/image_rect_raw"))


def test_librealsense_recording_is_refused_with_the_way_to_play_it() -> None:
    if not RS_BAG.exists():
        pytest.skip(f"{RS_BAG} not bundled")
    with pytest.raises(
        DatasetError, match="not registered to colour.*fx 390.431.*ppc camera-node --realsense --playback"
    ):
        opened(RS_BAG)


@pytest.mark.parametrize("storage", STORAGES)
def test_truncated_bag_keeps_its_complete_frames(
    tmp_path: Path, storage: str, uois_frames: list[Any]
) -> None:
    """A recording cut at 60 %: ROS 1 and MCAP are read record by record up to the cut; SQLite
    refuses a cut file as a whole, which is reported naming the bag."""
    bag = write_driver_bag(tmp_path / ("t.bag" if storage == "ros1" else "t"), storage, uois_frames)
    data = bag if storage == "ros1" else next(p for p in bag.iterdir() if p.suffix in (".mcap", ".db3"))
    raw = data.read_bytes()
    data.write_bytes(raw[: int(len(raw) * 0.6)])
    if storage == "sqlite3":
        with pytest.raises(DatasetError, match=f"{bag}: cannot open as a ROS bag .*malformed"):
            opened(bag)
        return
    ds = opened(bag)
    errors: list[DatasetError] = []
    frames = list(ds.frames(on_error=errors.append))
    assert 2 <= len(frames) < len(uois_frames)
    assert f"{bag}: damaged or truncated" in str(errors[0]) and "read record by record" in str(errors[0])
    for f in frames:  # the frames that survive are the recorded ones, with their pose and joints
        assert np.array_equal(f.depth, uois_frames[f.index].depth)
        assert np.array_equal(f.color, uois_frames[f.index].color)
        np.testing.assert_allclose(f.T_base_camera, T_BASE_CAMERA, atol=1e-9)
        assert f.joint_positions is not None
    if storage == "ros1":  # rosbag record's name while recording, left so when the recorder is killed
        active = tmp_path / "rec.bag.active"
        active.write_bytes(data.read_bytes())
        assert len(list(opened(active).frames(on_error=lambda e: None))) == len(frames)
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"\x89MCAP0\r\n" + b"\x05" * 40)
    with pytest.raises(DatasetError, match="cannot open as a ROS bag"):
        opened(junk)


def test_ppc_perceive_exit_codes_on_bags(tmp_path: Path) -> None:
    w = small_bag(tmp_path / "x", "mcap", (0.0, 0.1))
    w.__exit__()
    ppc = [sys.executable, "-m", "pipeline.cli"]
    bad = subprocess.run(
        [*ppc, "perceive", str(tmp_path / "x"), "--depth-topic", "/nope"], capture_output=True, text=True
    )
    assert bad.returncode == 2 and bad.stderr.startswith("ppc perceive: ") and "Traceback" not in bad.stderr
    (tmp_path / "junk.bag").write_bytes(b"#ROSBAG V2.0\n" + b"\0" * 100)
    junk = subprocess.run([*ppc, "perceive", str(tmp_path / "junk.bag")], capture_output=True, text=True)
    assert (
        junk.returncode == 2 and "cannot open as a ROS bag" in junk.stderr and "Traceback" not in junk.stderr
    )


def test_self_filter_removes_the_arm_with_the_bag_joint_states(tmp_path: Path) -> None:
    """The arm in view at known joints (perception.synthetic_arm), recorded as a driver would: the
    joints only on /joint_states under the driver's names, the camera pose only on /tf_static."""
    from motion.robot import load_robot
    from perception.self_filter import SelfFilter, perceive_filtered
    from perception.synthetic import paper_scene
    from perception.synthetic_arm import arm_surface, write_arm_dataset

    robot = load_robot("lwr4plus")
    q = np.radians([0, -40, 0, 70, 0, -50, 0])
    root = write_arm_dataset(tmp_path / "arm", paper_scene(), robot, q)
    folder: Any = opened(root)
    frame = folder.read(0)
    with BagWriter(tmp_path / "arm.bag", "ros1") as w:
        w.tf("/tf_static", T0, [("base_link", CAM, folder.T_base_camera)])
        w.joints(T0 - 0.02, JOINTS, q)
        w.joints(T0 + 0.02, JOINTS, q)
        w.info("/camera/color/camera_info", T0, frame.intrinsics)
        w.image("/camera/color/image_raw", T0, frame.color, "rgb8")
        w.image(
            "/camera/aligned_depth_to_color/image_raw",
            T0,
            np.round(frame.depth * 1000).astype(np.uint16),
            "16UC1",
        )
    got = opened(tmp_path / "arm.bag").read(0)
    assert got.robot == "lwr4plus"
    assert got.joint_positions == pytest.approx(dict(zip(robot.joint_names, q, strict=True)), abs=1e-12)
    np.testing.assert_allclose(got.T_base_camera, folder.T_base_camera, atol=1e-9)
    result = perceive_filtered(Perceiver(), got, SelfFilter())
    assert result.stats["robot_source"] == "joints" and result.stats["robot_points"] > 3000
    shapes = [o.shape for o in result.obstacles]
    surface = arm_surface(robot, q, per_capsule=600)
    # the base's foot stands in the support band, which the table slab contains
    surface = surface[surface[:, 2] > slab_top(TableConfig(), PerceptionConfig().support_tolerance)]
    inside = np.zeros(len(surface), dtype=bool)
    for s in shapes:
        inside |= s.contains(surface)
    assert not inside.any(), "an obstacle contains the arm's surface"
    want = perceive_filtered(Perceiver(), frame, SelfFilter())  # the same frame from the folder
    assert [o.id for o in result.obstacles] == [o.id for o in want.obstacles]
    for a, b in zip(result.obstacles, want.obstacles, strict=True):
        np.testing.assert_allclose(a.shape.center, b.shape.center, atol=1e-9)
        np.testing.assert_allclose(a.shape.semi_axes, b.shape.semi_axes, atol=1e-9)


@pytest.mark.parametrize(
    ("storage", "compression"), [("ros1", "LZ4"), ("ros1", "BZ2"), ("sqlite3", "file"), ("mcap", "message")]
)
def test_compressed_storage(tmp_path: Path, storage: str, compression: str, uois_frames: list[Any]) -> None:
    """rosbag record --lz4/--bz2 chunks; ros2 bag record --compression-mode file/message (zstd)."""
    from rosbags.rosbag2 import CompressionFormat, CompressionMode

    class Compressed(BagWriter):
        def __enter__(self) -> BagWriter:
            if self.ros1:
                self.w.set_compression(Writer1.CompressionFormat[compression])
            else:
                self.w.set_compression(CompressionMode[compression.upper()], CompressionFormat.ZSTD)
            return super().__enter__()

    path = tmp_path / ("z.bag" if storage == "ros1" else "z")
    with Compressed(path, storage) as w:
        for k, f in enumerate(uois_frames[:2]):
            w.info("/camera/color/camera_info", T0 + k, f.intrinsics)
            w.image("/camera/color/image_raw", T0 + k, f.color, "rgb8")
            w.image(
                "/camera/aligned_depth_to_color/image_raw",
                T0 + k,
                np.round(f.depth * 1000).astype(np.uint16),
                "16UC1",
            )
    for f, g in zip(opened(path).frames(), uois_frames[:2], strict=True):
        assert np.array_equal(f.depth, g.depth) and np.array_equal(f.color, g.color)


def test_other_drivers_topic_names(tmp_path: Path) -> None:
    """Azure Kinect (/rgb, /depth_to_rgb beside the unregistered /depth) and openni2 (/camera/rgb,
    /camera/depth_registered beside /camera/depth): the registered pair is chosen."""
    layouts = {
        "k4a": ("/rgb/image_raw", "/depth_to_rgb/image_raw", "/depth/image_raw", "/rgb/camera_info", "rgb_camera_link"),
        "openni": ("/camera/rgb/image_raw", "/camera/depth_registered/image_raw", "/camera/depth/image_raw",
                   "/camera/rgb/camera_info", "camera_rgb_optical_frame"),
    }  # fmt: skip
    for name, (color, registered, raw, info, frame) in layouts.items():
        with BagWriter(tmp_path / name, "mcap") as w:
            w.info(info, T0, Intr, frame_id=frame)
            w.info(
                raw.replace("image_raw", "camera_info"),
                T0,
                type("D", (Intr,), {"fx": 20.0}),
                frame_id="depth",
            )
            w.image(color, T0, np.zeros((H, W, 4), np.uint8), "bgra8", frame_id=frame)
            w.image(registered, T0, np.full((H, W), 900, np.uint16), "16UC1", frame_id=frame)
            w.image(raw, T0, np.full((H, W), 700, np.uint16), "16UC1", frame_id="depth")
        ds = opened(tmp_path / name)
        assert (ds.color.topic, ds.depth.topic, ds.info_topic) == (color, registered, info), name
        assert np.all(ds.read(0).depth == np.float32(900) * np.float32(0.001))
