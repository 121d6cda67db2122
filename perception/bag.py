"""ROS bags as datasets: ROS 1 ``.bag``, ROS 2 bags (MCAP or SQLite ``.db3``, a folder with its
``metadata.yaml`` or the storage file alone), read with ``rosbags`` (pure Python, no ROS install).

Opening a bag indexes it in one pass: the header stamps of every colour and depth message (read
from the serialised bytes, the images are not decoded), every camera_info, tf/tf_static and
joint_states message. ``read(i)`` then fetches and decodes just frame i's two messages (the
storages index messages by time, so this is a seek, not a scan).

* **Topics**: :mod:`perception.bag_topics` (types, encodings, usual driver names; several cameras
  are refused with the candidate list; unregistered depth is refused).
* **Pairing**: each colour image with the nearest depth image by header stamp within
  ``tolerance`` (20 ms), each used at most once, closest pairs first; the unpaired are counted and
  reported. A message whose header stamp does not increase on its topic is reported and dropped.
* **Intrinsics**: the latest camera_info at or before the frame's stamp (the first one before it).
* **Pose**: ``T_base_camera`` from tf at the colour stamp (:mod:`perception.bag_tf`), base frame
  ``base_frame`` or the root of the camera frame's tf tree; none without tf (perception then
  puts its base frame on the table).
* **Joints**: ``joint_states`` interpolated linearly at the stamp (held 0.1 s beyond the ends),
  names matched to the robot model's joints: exactly, or a unique bag name ending in
  ``_<name>`` / ``/<name>`` (``_joint`` suffix ignored); without a match the bag's own names are
  handed on and the self-filter's model must use them.

Problems found while indexing (non-monotonic stamps, unpaired images, a damaged chunk) are passed
to ``frames(on_error=...)`` before the first frame; frame-level ones (undecodable image, size
mismatch, no tf path) as each frame is read. A ROS 1 or MCAP file that rosbags refuses (cut short:
no index or summary) is read record by record up to the damage (:mod:`perception.bag_recover`).
Options and the command-line flags: :mod:`perception.bag_options`.
"""

from __future__ import annotations

import bisect
import logging
from collections import defaultdict
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

from perception import bag_topics as T
from perception.bag_images import COMPRESSED, IMAGE, decode_color, decode_depth, header_stamp
from perception.bag_joints import JointTrack
from perception.bag_options import BagOptions
from perception.bag_recover import RecoveredBag
from perception.bag_tf import TfTree
from perception.errors import DatasetError
from perception.frames import Dataset, Intrinsics, RGBDFrame, register_reader

log = logging.getLogger("perception")

BAG_SUFFIXES = (".bag", ".mcap", ".db3")
TF_TYPES = ("tf2_msgs/msg/TFMessage", "tf/msg/tfMessage")
JOINT_STATE = "sensor_msgs/msg/JointState"
MsgRef = tuple[Any, int, int]  # (connection, log time ns, n-th message of that connection at that time)


def is_bag(path: Path) -> bool:
    """A ROS 1 bag or ROS 2 storage file, or a ROS 2 bag folder (``metadata.yaml``)."""
    name = path.name.lower()
    if path.is_file() and (path.suffix.lower() in BAG_SUFFIXES or name.endswith(".bag.active")):
        return True  # .bag.active: ROS 1 rosbag's file while recording (left so when killed)
    return (path / "metadata.yaml").is_file()


def _reader_path(path: Path) -> Path:
    """ROS 2 storage files are read through their folder when it has the metadata."""
    if path.suffix.lower() in (".db3", ".mcap") and (path.parent / "metadata.yaml").is_file():
        return path.parent
    return path


class BagDataset(Dataset):
    """A ROS bag read lazily as RGB-D frames (module docstring). ``problems`` holds what indexing
    found wrong; ``unpaired`` counts (colour, depth) images left without a partner."""

    kind = "bag"

    def __init__(self, path: str | Path, options: BagOptions | None = None) -> None:
        self.root = Path(path)
        self.options = options or BagOptions()
        self.problems: list[DatasetError] = []
        self.T_base_camera = None
        self.reader: Any
        try:  # rosbags raises its own and low-level errors on damaged files: one message for all
            self.reader = AnyReader(
                [_reader_path(self.root)], default_typestore=get_typestore(Stores.ROS2_HUMBLE)
            )
            self.reader.open()
        except Exception as exc:
            self.reader = self._recover(f"{type(exc).__name__}: {exc}")
        try:
            self._choose_topics()
            self._index()
        except Exception:
            self.close()
            raise
        self.intrinsics = self._info_at(self.pairs[0][0])

    def _recover(self, why: str) -> RecoveredBag:
        """The complete records of a ROS 1 or MCAP file rosbags refused (bag_recover), or the
        refusal when there is no such file or nothing in it."""
        files = [self.root] if self.root.is_file() else sorted(self.root.glob("*.mcap"))
        found = None
        if len(files) == 1 and files[0].suffix.lower() in (".bag", ".mcap", ".active"):
            try:  # a file that is no bag at all fails here in its own ways
                found = RecoveredBag(files[0])
            except (OSError, ValueError) as exc:
                why += f"; record by record: {exc}"
        if found is None or not found.refs:
            stopped = f"; record by record: {found.stopped}" if found is not None and found.stopped else ""
            raise DatasetError(f"{self.root}: cannot open as a ROS bag ({why}{stopped})")
        t_end = found.refs[-1][0] * 1e-9
        self.problems.append(
            DatasetError(
                f"{self.root}: damaged or truncated ({why}); read record by record: {len(found.refs)} "
                f"messages up to log time {t_end:.6f} s recovered"
                + (f", the rest lost ({found.stopped})" if found.stopped else "")
            )
        )
        return found

    # -- opening -----------------------------------------------------------------------------------
    def _first(self, conns: list[Any]) -> Any:
        for conn, _, raw in self.reader.messages(connections=conns):
            return self.reader.deserialize(raw, conn.msgtype)
        return None

    def _choose_topics(self) -> None:
        """Colour, depth and camera_info topics, checked for registration (bag_topics)."""
        o, path = self.options, str(self.root)
        self.conns: dict[str, list[Any]] = defaultdict(list)
        for c in self.reader.connections:
            self.conns[c.topic].append(c)
        images = []
        for topic, conns in self.conns.items():
            if conns[0].msgtype in (IMAGE, COMPRESSED):
                first = self._first(conns)
                if first is not None:
                    images.append(
                        T.image_topic_info(topic, conns[0].msgtype, first, sum(c.msgcount for c in conns))
                    )
        self.color = T.choose_image(images, "color", o.color_topic, path)
        depth = T.choose_image(images, "depth", o.depth_topic, path, self.color)
        if depth is None:
            listing = "; ".join(T.describe_topic(t) for t in images) or "none"
            raise DatasetError(
                f"{path}: no depth image topic (16UC1, mono16, 32FC1 or compressedDepth png) "
                f"{'for camera ' + T.camera_of(self.color.topic) if self.color else ''}; image topics: {listing}"
            )
        self.depth: T.TopicInfo = depth
        self.camera_frame = (self.color or depth).frame_id  # the image header's frame_id: the camera in tf
        infos = [t for t, cs in self.conns.items() if cs[0].msgtype == T.CAMERA_INFO]
        main = self.color or self.depth
        self.info_topic = T.choose_info(infos, main.topic, o.info_topic, path)
        if self.color is not None:
            try:  # the depth's own camera_info, if it has one apart from the colour's
                depth_info: str | None = T.choose_info(infos, self.depth.topic, None, path)
            except DatasetError:
                depth_info = None
            depth_info = None if depth_info == self.info_topic else depth_info
            T.check_registered(
                path, self.color, self.depth, self._first(self.conns[self.info_topic]),
                None if depth_info is None else self._first(self.conns[depth_info]), depth_info,
            )  # fmt: skip

    def _index(self) -> None:
        """One pass over the bag: image stamps, camera infos, tf, joint states; then pairing."""
        images = {t.topic: t for t in (self.color, self.depth) if t is not None}
        self.tf = TfTree()
        self.infos: list[tuple[float, Any]] = []
        self.joints = JointTrack(self.options.robot)
        wanted = [c for t in images for c in self.conns[t]] + list(self.conns[self.info_topic])
        wanted += [c for cs in self.conns.values() for c in cs if c.msgtype in TF_TYPES + (JOINT_STATE,)]
        refs: dict[str, list[tuple[float, MsgRef]]] = {t: [] for t in images}
        last: dict[tuple[Any, int], int] = defaultdict(int)
        try:  # a truncated or damaged file: keep what was read before the damage
            for conn, logtime, raw in self.reader.messages(connections=wanted):
                if conn.topic in images:
                    nth = last[(conn.id, logtime)]
                    last[(conn.id, logtime)] += 1
                    stamp = header_stamp(raw, self.reader.is2) or logtime * 1e-9  # unstamped: log time
                    refs[conn.topic].append((stamp, (conn, logtime, nth)))
                else:
                    self._take(conn, logtime, self.reader.deserialize(raw, conn.msgtype))
        except Exception as exc:
            self.problems.append(
                DatasetError(
                    f"{self.root}: bag damaged or truncated ({type(exc).__name__}: {exc}); "
                    "frames before the damage are used"
                )  # fmt: skip
            )
        self.infos.sort(key=lambda e: e[0])
        self.info_stamps = [s for s, _ in self.infos]
        if not self.infos:
            raise DatasetError(f"{self.root}: topic {self.info_topic}: no readable camera_info message")
        stamps = {t: self._monotonic(t, r) for t, r in refs.items()}
        self._pair(stamps)
        self._set_base()
        self.joints.finish(str(self.root))

    def _take(self, conn: Any, logtime: int, msg: Any) -> None:
        """File one non-image message (camera_info, tf, joint_states)."""
        if conn.msgtype == T.CAMERA_INFO:
            s = msg.header.stamp
            self.infos.append((s.sec + s.nanosec * 1e-9, msg))
        elif conn.msgtype in TF_TYPES:
            static = conn.topic.rstrip("/").endswith("tf_static")
            for tr in msg.transforms:
                s, tt, q = tr.header.stamp, tr.transform.translation, tr.transform.rotation
                self.tf.add(tr.header.frame_id, tr.child_frame_id, s.sec + s.nanosec * 1e-9,
                            (tt.x, tt.y, tt.z), (q.x, q.y, q.z, q.w), static)  # fmt: skip
        elif conn.msgtype == JOINT_STATE:
            s = msg.header.stamp
            stamp = s.sec + s.nanosec * 1e-9 if (s.sec or s.nanosec) else logtime * 1e-9
            self.joints.add(conn.topic, stamp, list(msg.name), np.asarray(msg.position, float))

    def _monotonic(self, topic: str, refs: list[tuple[float, MsgRef]]) -> list[tuple[float, MsgRef]]:
        """The messages of ``topic`` whose header stamp increases; the others reported, dropped."""
        out: list[tuple[float, MsgRef]] = []
        for stamp, ref in refs:
            if out and stamp <= out[-1][0]:
                self.problems.append(DatasetError(
                    f"{self.root}: topic {topic}: header stamp {stamp:.6f} s is not after the previous "
                    f"{out[-1][0]:.6f} s (non-monotonic stamps): message dropped"
                ))  # fmt: skip
                continue
            out.append((stamp, ref))
        return out

    def _pair(self, stamps: dict[str, list[tuple[float, MsgRef]]]) -> None:
        """Colour/depth pairs by header stamp within the tolerance, closest first."""
        depth = stamps[self.depth.topic]
        if self.color is None:
            self.pairs: list[tuple[float, MsgRef | None, MsgRef]] = [(s, None, r) for s, r in depth]
            self.unpaired = (0, 0)
            if not self.pairs:
                raise DatasetError(f"{self.root}: topic {self.depth.topic}: no readable depth image")
            return
        color = stamps[self.color.topic]
        td = np.array([s for s, _ in depth])
        cands = []
        for i, (s, _) in enumerate(color):
            j = int(np.searchsorted(td, s))
            for k in (j - 1, j):
                if 0 <= k < len(td) and abs(td[k] - s) <= self.options.tolerance:
                    cands.append((abs(td[k] - s), i, k))
        used_c, used_d, pairs = set(), set(), []
        for _, i, k in sorted(cands):
            if i not in used_c and k not in used_d:
                used_c.add(i)
                used_d.add(k)
                pairs.append((color[i][0], color[i][1], depth[k][1]))
        self.pairs = sorted(pairs, key=lambda p: p[0])
        self.unpaired = (len(color) - len(pairs), len(depth) - len(pairs))
        if any(self.unpaired):
            lost = [f"{color[i][0]:.6f}" for i in range(len(color)) if i not in used_c][:5]
            self.problems.append(DatasetError(
                f"{self.root}: {self.unpaired[0]} colour images on {self.color.topic} and {self.unpaired[1]} depth "
                f"images on {self.depth.topic} (of {len(color)} and {len(depth)}) have no partner within "
                f"{self.options.tolerance * 1000:.0f} ms" + (f" (colour stamps {', '.join(lost)}...)" if lost else "")
            ))  # fmt: skip
        if not self.pairs:
            raise DatasetError(
                f"{self.root}: no colour/depth pair within {self.options.tolerance * 1000:.0f} ms on "
                f"{self.color.topic} and {self.depth.topic}"
            )

    def _set_base(self) -> None:
        """The tf base frame: the option, else the root of the camera frame's tree."""
        o = self.options
        cam = self.camera_frame
        if not self.tf:
            if o.base_frame is not None:
                raise DatasetError(
                    f"{self.root}: --base-frame {o.base_frame}: the bag has no tf or tf_static"
                )
            self.base = None
            return
        roots = self.tf.roots()
        self.base = o.base_frame or self.tf.root_of(cam) or (roots[0] if roots else None)
        if not cam:
            log.warning(
                "%s: image header frame_id is empty: the camera pose cannot be taken from tf", self.root
            )
            self.base = None

    # -- reading -----------------------------------------------------------------------------------
    def close(self) -> None:
        self.reader.close()

    def __len__(self) -> int:
        return len(self.pairs)

    def frames(
        self, on_error: Callable[[DatasetError], None] | None = None, limit: int | None = None
    ) -> Iterator[RGBDFrame]:
        """As :meth:`Dataset.frames`, with the problems found while indexing reported first."""
        for exc in self.problems:
            if on_error is None:
                log.warning("%s", exc)
            else:
                on_error(exc)
        yield from super().frames(on_error=on_error, limit=limit)

    def describe(self) -> str:
        topics = ", ".join(t.topic for t in (self.color, self.depth) if t is not None)
        return f"bag {self.root} ({len(self)} frames; {topics}; unpaired colour/depth {self.unpaired[0]}/{self.unpaired[1]})"

    def _messages(self, refs: list[MsgRef]) -> list[Any]:
        """The deserialised messages of ``refs`` (a frame's colour and depth), fetched in one pass
        over the storage between their log times: they sit in the same chunk, read once."""
        want = {(r[0].id, r[1], r[2]): k for k, r in enumerate(refs)}
        out: list[Any] = [None] * len(refs)
        seen: dict[tuple[Any, int], int] = defaultdict(int)
        start, stop = min(r[1] for r in refs), max(r[1] for r in refs) + 1
        conns = list({r[0].id: r[0] for r in refs}.values())
        for conn, logtime, raw in self.reader.messages(connections=conns, start=start, stop=stop):
            nth = seen[(conn.id, logtime)]
            seen[(conn.id, logtime)] += 1
            k = want.get((conn.id, logtime, nth))
            if k is not None:
                out[k] = self.reader.deserialize(raw, conn.msgtype)
        for r, msg in zip(refs, out, strict=True):
            if msg is None:
                raise DatasetError(f"{self.root}: topic {r[0].topic}: message at {r[1]} ns not found again")
        return out

    def _info_at(self, stamp: float) -> Intrinsics:
        k = max(0, bisect.bisect_right(self.info_stamps, stamp) - 1)
        s, msg = self.infos[k]
        K = T.camera_matrix(msg)
        if K.shape != (9,) or not np.all(np.isfinite(K)) or K[0] <= 0 or K[4] <= 0:
            raise DatasetError(
                f"{self.root}: topic {self.info_topic} at stamp {s:.6f}: K {K.tolist()} is not a camera matrix"
            )
        w, h = int(msg.width), int(msg.height)
        if not (w and h):  # a driver leaving the size out: the image's own, from its first message
            w, h = (self.color or self.depth).size
        return Intrinsics(max(w, 1), max(h, 1), float(K[0]), float(K[4]), float(K[2]), float(K[5]), 1000.0)

    def read(self, i: int) -> RGBDFrame:
        stamp, cref, dref = self.pairs[i]
        d_topic = self.depth.topic
        try:
            msgs = self._messages([dref] if cref is None else [dref, cref])
            depth = decode_depth(
                dref[0].msgtype, msgs[0], f"{self.root}: topic {d_topic} at stamp {stamp:.6f}"
            )
            color = None
            if cref is not None:
                where = f"{self.root}: topic {cref[0].topic} at stamp {stamp:.6f}"
                color = decode_color(cref[0].msgtype, msgs[1], where)
        except DatasetError:
            raise
        except Exception as exc:  # a damaged message: rosbags' deserialiser fails in many ways
            raise DatasetError(
                f"{self.root}: frame {i} at stamp {stamp:.6f}: unreadable message ({exc})"
            ) from exc
        intr = self._info_at(stamp)
        self._check_size(depth, color, intr, stamp)
        joints = self.joints.at(stamp)
        return RGBDFrame(
            depth, intr, color, self._pose(stamp), stamp, i, f"{i:06d}", f"{self.root}:{d_topic}@{stamp:.6f}",
            joint_positions=joints, robot=self.joints.robot if joints is not None and self.joints.matched else None,
        )  # fmt: skip

    def _check_size(
        self, depth: NDArray[Any], color: NDArray[Any] | None, intr: Intrinsics, stamp: float
    ) -> None:
        want = (intr.height, intr.width)
        for topic, arr in ((self.depth.topic, depth), (getattr(self.color, "topic", ""), color)):
            if arr is not None and arr.shape[:2] != want:
                raise DatasetError(
                    f"{self.root}: topic {topic} at stamp {stamp:.6f}: image is {arr.shape[1]}x{arr.shape[0]}, "
                    f"camera_info {self.info_topic} says {intr.width}x{intr.height} (size mismatch)"
                )

    def _pose(self, stamp: float) -> NDArray[np.float64] | None:
        if self.base is None:
            return None
        cam = self.camera_frame
        try:
            return self.tf.lookup(self.base, cam, stamp)
        except DatasetError as exc:
            raise DatasetError(f"{self.root}: frame at stamp {stamp:.6f}: {exc}") from exc


register_reader(is_bag, lambda path, options: BagDataset(path, options))
