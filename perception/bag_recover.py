"""Reading what is left of a truncated or damaged ROS 1 bag or MCAP file, record by record.

A recorder that is killed, a full disk or a copy cut short leave a file without its index (ROS 1
writes its index, MCAP its summary and footer, at the end), which ``rosbags`` refuses as a whole.
Both formats are sequences of self-describing records, so a linear scan from the start recovers
every complete record before the damage:

* ROS 1 (v2.0): ``u32 header_len, header (u32 len + "name=value" fields, op = 1 byte), u32
  data_len, data``; chunks (op 5, compression none/bz2/lz4) hold connection (op 7) and message
  (op 2: conn, time) records; message definitions come with each connection.
* MCAP: magic, then ``u8 opcode, u64 length, content``; schemas (3), channels (4), messages (5:
  channel, sequence, log time, publish time, data) and chunks (6: ..., compression ""/lz4/zstd,
  records) holding them.

The scan stops at the first incomplete record or undecodable chunk. :class:`RecoveredBag` offers
the few reader methods :class:`perception.bag.BagDataset` uses (``connections``, ``messages``,
``deserialize``, ``is2``); messages are kept as (chunk, offset, length) references and a chunk is
decompressed again when one of its messages is read (the last one is cached). SQLite bags are not
scanned: SQLite commits transactionally, so a killed recorder leaves a readable file, and a cut
file is refused by SQLite as a whole.
"""

from __future__ import annotations

import bz2
import mmap
import struct
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import lz4.frame
from rosbags.typesys import Stores, TypesysError, get_types_from_msg, get_typestore

ROS1_MAGIC = b"#ROSBAG V2.0\n"
MCAP_MAGIC = b"\x89MCAP0\r\n"


@dataclass
class Conn:
    """A recovered connection (topic) with what the dataset asks of one."""

    id: int
    topic: str
    msgtype: str
    msgcount: int = 0


def _ros2_name(name: str) -> str:
    return name if "/msg/" in name else name.replace("/", "/msg/", 1)


def _zstd(data: bytes) -> bytes:
    try:
        from compression import zstd  # Python >= 3.14
    except ImportError:
        from backports import zstd  # installed with rosbags
    return bytes(zstd.decompress(data))


class RecoveredBag:
    """The complete records of a damaged ROS 1 bag or MCAP file (module docstring)."""

    def __init__(self, path: Path) -> None:
        self.path = path
        with path.open("rb") as f:  # mapped, not read: a damaged bag may be many GB
            self.data: Any = mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ)
        self.conns: dict[int, Conn] = {}
        self.chunks: list[tuple[int, int, str]] = []  # (offset, length, compression) in the file
        self.refs: list[
            tuple[int, int, int, int, int]
        ] = []  # (log time ns, conn, chunk or -1, offset, length)
        self.is2 = self.data[:13] != ROS1_MAGIC
        self.typestore = get_typestore(Stores.ROS2_HUMBLE if self.is2 else Stores.ROS1_NOETIC)
        self._cache: tuple[int, bytes] = (-2, b"")
        try:  # the scan ends at the first incomplete or undecodable record: that is the damage
            if self.is2:
                self._scan_mcap()
            else:
                self._scan_ros1()
        except (struct.error, IndexError, ValueError, OSError, EOFError, RuntimeError) as exc:
            self.stopped = f"{type(exc).__name__}: {exc}"
        else:
            self.stopped = ""
        self.refs.sort(key=lambda r: r[0])
        self.connections = list(self.conns.values())

    # -- ROS 1 -------------------------------------------------------------------------------------
    @staticmethod
    def _fields(header: bytes) -> dict[str, bytes]:
        out, i = {}, 0
        while i < len(header):
            (n,) = struct.unpack_from("<I", header, i)
            name, _, value = header[i + 4 : i + 4 + n].partition(b"=")
            out[name.decode()] = value
            i += 4 + n
        return out

    def _records_ros1(self, buf: Any, start: int) -> Iterator[tuple[dict[str, bytes], int, int]]:
        """(header fields, data offset, data length) of each complete record of ``buf``."""
        i = start
        while i + 4 <= len(buf):
            (hlen,) = struct.unpack_from("<I", buf, i)
            (dlen,) = struct.unpack_from("<I", buf, i + 4 + hlen)
            end = i + 8 + hlen + dlen
            if end > len(buf):
                raise EOFError(f"record at byte {i} runs past the end ({end} > {len(buf)})")
            yield self._fields(buf[i + 4 : i + 4 + hlen]), i + 8 + hlen, dlen
            i = end

    def _scan_ros1(self) -> None:
        for fields, off, n in self._records_ros1(self.data, len(ROS1_MAGIC)):
            op = fields.get("op", b"\0")[0]
            if op == 5:  # chunk
                comp = fields["compression"].decode()
                self.chunks.append((off, n, comp))
                k = len(self.chunks) - 1
                for f2, off2, n2 in self._records_ros1(self._chunk(k), 0):
                    self._take_ros1(f2, off2, n2, k)
            else:
                self._take_ros1(fields, off, n, -1)

    def _take_ros1(self, fields: dict[str, bytes], off: int, n: int, chunk: int) -> None:
        op = fields.get("op", b"\0")[0]
        if op == 7:  # connection: its data is another header with type and definition
            (cid,) = struct.unpack("<I", fields["conn"])
            buf = self.data if chunk < 0 else self._chunk(chunk)
            info = self._fields(buf[off : off + n])
            msgtype = _ros2_name(info["type"].decode())
            if cid not in self.conns:
                self._register(info["message_definition"].decode(), msgtype)
                self.conns[cid] = Conn(cid, fields["topic"].decode(), msgtype)
        elif op == 2:  # message data
            (cid,) = struct.unpack("<I", fields["conn"])
            sec, nsec = struct.unpack("<II", fields["time"])
            if cid in self.conns:
                self.conns[cid].msgcount += 1
                self.refs.append((sec * 1_000_000_000 + nsec, cid, chunk, off, n))

    # -- MCAP --------------------------------------------------------------------------------------
    def _scan_mcap(self) -> None:
        if self.data[:8] != MCAP_MAGIC:
            raise ValueError("not an MCAP file (no magic)")
        self.schemas: dict[int, str] = {}
        self._records_mcap(self.data, 8, -1)

    def _records_mcap(self, buf: bytes, i: int, chunk: int) -> None:
        while i + 9 <= len(buf):
            op, n = struct.unpack_from("<BQ", buf, i)
            start, i = i + 9, i + 9 + n
            if i > len(buf):
                raise EOFError(f"record at byte {start - 9} runs past the end")
            if op == 0x03:  # schema
                sid, ln = struct.unpack_from("<HI", buf, start)
                name = buf[start + 6 : start + 6 + ln].decode()
                (le,) = struct.unpack_from("<I", buf, start + 6 + ln)
                p = start + 10 + ln + le
                (ld,) = struct.unpack_from("<I", buf, p)
                self.schemas[sid] = name
                self._register(bytes(buf[p + 4 : p + 4 + ld]).decode(), _ros2_name(name))
            elif op == 0x04:  # channel
                cid, sid, lt = struct.unpack_from("<HHI", buf, start)
                topic = buf[start + 8 : start + 8 + lt].decode()
                self.conns.setdefault(cid, Conn(cid, topic, _ros2_name(self.schemas.get(sid, ""))))
            elif op == 0x05:  # message
                cid, _, logtime, _ = struct.unpack_from("<HIQQ", buf, start)
                if cid in self.conns:
                    self.conns[cid].msgcount += 1
                    self.refs.append((logtime, cid, chunk, start + 22, n - 22))
            elif op == 0x06:  # chunk
                (lc,) = struct.unpack_from("<I", buf, start + 28)
                comp = buf[start + 32 : start + 32 + lc].decode()
                (lr,) = struct.unpack_from("<Q", buf, start + 32 + lc)
                self.chunks.append((start + 40 + lc, lr, comp))
                self._records_mcap(self._chunk(len(self.chunks) - 1), 0, len(self.chunks) - 1)

    def _register(self, definition: str, msgtype: str) -> None:
        """The bag's own definition of ``msgtype``; the store's one stays when they clash or it
        does not parse (an IDL schema)."""
        try:
            self.typestore.register(get_types_from_msg(definition, msgtype))
        except TypesysError:
            pass

    # -- reading -----------------------------------------------------------------------------------
    def _chunk(self, k: int) -> bytes:
        if self._cache[0] == k:
            return self._cache[1]
        off, n, comp = self.chunks[k]
        raw = self.data[off : off + n]
        if len(raw) < n:
            raise EOFError(f"chunk at byte {off} is cut short")
        if comp in ("", "none"):
            out = bytes(raw)
        elif comp == "bz2":
            out = bz2.decompress(raw)
        elif comp == "lz4":
            out = lz4.frame.decompress(raw)
        elif comp == "zstd":
            out = _zstd(raw)
        else:
            raise ValueError(f"chunk compression {comp!r} unknown")
        self._cache = (k, out)
        return out

    def messages(self, connections: Any = (), start: int | None = None, stop: int | None = None
                 ) -> Iterator[tuple[Conn, int, bytes]]:  # fmt: skip
        """(connection, log time ns, serialised message) in log-time order, as rosbags gives them."""
        ids = {c.id for c in connections} if connections else set(self.conns)
        for t, cid, chunk, off, n in self.refs:
            if cid in ids and (start is None or t >= start) and (stop is None or t < stop):
                buf = self.data if chunk < 0 else self._chunk(chunk)
                yield self.conns[cid], t, buf[off : off + n]

    def deserialize(self, raw: bytes, msgtype: str) -> Any:
        if self.is2:
            return self.typestore.deserialize_cdr(raw, msgtype)
        return self.typestore.deserialize_ros1(raw, msgtype)

    def close(self) -> None:
        self._cache = (-2, b"")
        self.data.close()
