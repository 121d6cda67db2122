"""Reading a ppc recording back: entities with their timelines and values, and the run summary
that ``ppc inspect`` prints."""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from pipeline.errors import RecordingError
from pipeline.recording.paths import (
    EE,
    FRAME_TIMELINE,
    OBSTACLES,
    STATUS,
    SUMMARY,
    TARGET,
    TIME_TIMELINE,
    path_parts,
)


@dataclass
class EntityData:
    """Everything logged to one entity: per row its ``frame`` (or -1) and ``time`` in seconds (or NaN),
    ``static`` flag, and per component (e.g. ``Points3D:positions``) the row values."""

    path: str
    frames: list[int] = field(default_factory=list)
    times: list[float] = field(default_factory=list)
    static: list[bool] = field(default_factory=list)
    components: dict[str, list[Any]] = field(default_factory=dict)
    row_ids: list[bytes] = field(
        default_factory=list
    )  # Rerun's row ids: chronological when compared as bytes

    def rows(self) -> int:
        return len(self.frames)

    def values(self, component: str) -> list[Any]:
        """Values of one component per row in time order (None where a row lacks it); numeric
        lists become numpy arrays."""
        col = self.components.get(component)
        if col is None:
            raise KeyError(f"{self.path}: no component {component!r} (has {sorted(self.components)})")
        order = self._order()
        return [col[i] for i in order]

    def _order(self) -> list[int]:
        # static rows first, then by time, frame and row id (for static data the row id decides, as in the viewer)
        return sorted(
            range(self.rows()),
            key=lambda i: (not self.static[i], _nan_low(self.times[i]), self.frames[i], self.row_ids[i]),
        )

    def last(self, component: str) -> Any:
        values = [v for v in self.values(component) if v is not None]
        return values[-1] if values else None


def _nan_low(t: float) -> float:
    return -np.inf if np.isnan(t) else t


def _column_values(col: Any) -> list[Any]:
    """Arrow column (one list per row) -> per-row numpy array, string, or None, without going through
    Python lists for big numeric buffers (images)."""
    import pyarrow as pa

    out: list[Any] = []
    typ = col.type
    if pa.types.is_list(typ) or pa.types.is_large_list(typ):
        inner = typ.value_type
        for i in range(len(col)):
            item = col[i]
            if not item.is_valid:
                out.append(None)
                continue
            values = item.values
            if pa.types.is_string(inner) or pa.types.is_large_string(inner):
                strings = values.to_pylist()
                out.append(strings[0] if len(strings) == 1 else strings)
            elif pa.types.is_primitive(inner) and not pa.types.is_boolean(inner):
                out.append(values.to_numpy(zero_copy_only=False))
            elif pa.types.is_fixed_size_list(inner) and pa.types.is_primitive(inner.value_type):
                flat = values.flatten().to_numpy(zero_copy_only=False)
                out.append(flat.reshape(len(values), inner.list_size))
            elif pa.types.is_list(inner) and pa.types.is_primitive(inner.value_type):
                out.append(values.flatten().to_numpy(zero_copy_only=False))  # blobs: image buffers
            else:
                out.append(values.to_pylist())
        return out
    return col.to_pylist()


def read_recording(path: str | Path) -> dict[str, EntityData]:
    """All entities of the first recording in an ``.rrd`` file, keyed by entity path (no leading ``/``)."""
    import pyarrow as pa
    from rerun.chunk import RrdReader

    path = Path(path)
    if not path.is_file():
        raise RecordingError(f"{path}: file not found")
    try:
        reader = RrdReader(path)
        chunks = list(reader.stream())
    except Exception as exc:  # the reader raises plain ValueError/IOError with a bare message
        raise RecordingError(f"{path}: not a readable Rerun file ({exc})") from exc
    entities: dict[str, EntityData] = {}
    for chunk in chunks:
        name = chunk.entity_path.lstrip("/")
        if name.startswith("__"):
            continue  # recording properties
        batch = chunk.to_record_batch()
        n = batch.num_rows
        data = entities.setdefault(name, EntityData(name))
        names = batch.schema.names
        frames = (
            batch.column(FRAME_TIMELINE).to_numpy(zero_copy_only=False) if FRAME_TIMELINE in names else None
        )
        if TIME_TIMELINE in names:
            t = batch.column(TIME_TIMELINE)
            times = t.cast(pa.int64()).to_numpy(zero_copy_only=False) / 1e9
        else:
            times = None
        start = data.rows()
        data.frames.extend([-1] * n if frames is None else [int(f) for f in frames])
        data.times.extend([float("nan")] * n if times is None else [float(x) for x in times])
        data.static.extend([chunk.is_static] * n)
        row_col = next(
            (f.name for f in batch.schema if (f.metadata or {}).get(b"rerun:kind") == b"control"), None
        )
        data.row_ids.extend(batch.column(row_col).to_pylist() if row_col else [b""] * n)
        for field_ in batch.schema:
            meta = field_.metadata or {}
            if meta.get(b"rerun:kind") != b"data":
                continue
            values = _column_values(batch.column(field_.name))
            col = data.components.setdefault(field_.name, [None] * start)
            col.extend(values)
        for col in data.components.values():
            col.extend([None] * (data.rows() - len(col)))
    return entities


@dataclass
class RecordingSummary:
    """What ``ppc inspect`` prints."""

    path: str
    entities: dict[str, int]  # entity path -> rows
    frames: int
    time_span: tuple[float, float] | None  # seconds on the ``time`` timeline
    obstacles_per_frame: dict[int, int]  # frame index -> obstacles shown (table included)
    final_ee: list[float] | None  # metres, base frame
    target: list[float] | None
    final_status: str | None
    reached: bool | None
    summary: dict[str, Any] | None  # the run's own summary, if it logged one

    def to_dict(self) -> dict[str, Any]:
        out = asdict(self)
        out["obstacles_per_frame"] = {str(k): v for k, v in self.obstacles_per_frame.items()}
        return out


def summarize_recording(path: str | Path) -> RecordingSummary:
    """Read a recording and summarise it (see :class:`RecordingSummary`)."""
    entities = read_recording(path)
    frames: set[int] = set()
    times: list[float] = []
    for e in entities.values():
        frames.update(f for f in e.frames if f >= 0)
        times.extend(t for t in e.times if not np.isnan(t))
    per_frame: dict[int, set[str]] = {f: set() for f in frames}
    prefix = OBSTACLES + "/"
    for name, e in entities.items():
        if not name.startswith(prefix) or len(path_parts(name)) != len(path_parts(OBSTACLES)) + 1:
            continue
        meshes = e.components.get("Mesh3D:vertex_positions", [])
        for f, v in zip(e.frames, meshes):
            if f >= 0 and v is not None:
                per_frame.setdefault(f, set()).add(name)
    final_ee = _last_point(entities.get(EE))
    target = _last_point(entities.get(TARGET))
    status = None
    if STATUS in entities:
        text = entities[STATUS].last("TextLog:text")
        status = None if text is None else str(text).split(":", 1)[0]
    summary = None
    if SUMMARY in entities:
        doc = entities[SUMMARY].last("TextDocument:text")
        try:
            summary = json.loads(doc) if doc else None
        except json.JSONDecodeError:
            summary = None
    reached = None if status is None else status == "reached"
    if summary is not None and "reached" in summary:
        reached = bool(summary["reached"])
    return RecordingSummary(
        path=str(path),
        entities={k: v.rows() for k, v in sorted(entities.items())},
        frames=len(frames),
        time_span=(min(times), max(times)) if times else None,
        obstacles_per_frame={f: len(per_frame[f]) for f in sorted(per_frame)},
        final_ee=final_ee,
        target=target,
        final_status=status,
        reached=reached,
        summary=summary,
    )


def _last_point(e: EntityData | None) -> list[float] | None:
    if e is None or "Points3D:positions" not in e.components:
        return None
    p = e.last("Points3D:positions")
    return None if p is None else [float(x) for x in np.asarray(p).reshape(-1, 3)[-1]]


def format_summary(s: RecordingSummary) -> str:
    """The summary as text a person reads."""
    lines = [f"recording: {s.path}"]
    if s.time_span is not None:
        lines.append(
            f"time: {s.time_span[0]:.3f} s .. {s.time_span[1]:.3f} s ({s.time_span[1] - s.time_span[0]:.3f} s)"
        )
    lines.append(f"frames: {s.frames}")
    if s.obstacles_per_frame:
        counts = " ".join(f"{f}:{n}" for f, n in s.obstacles_per_frame.items())
        lines.append(f"obstacles per frame (frame:count, table included): {counts}")
    if s.final_ee is not None:
        lines.append("final end effector: [" + ", ".join(f"{x:.4f}" for x in s.final_ee) + "] m")
    if s.target is not None:
        lines.append("target: [" + ", ".join(f"{x:.4f}" for x in s.target) + "] m")
    if s.final_status is not None:
        lines.append(f"final status: {s.final_status}")
    lines.append(f"reached: {'unknown' if s.reached is None else ('yes' if s.reached else 'no')}")
    lines.append(f"entities ({len(s.entities)}):")
    lines += [f"  {name}  ({rows} rows)" for name, rows in s.entities.items()]
    return "\n".join(lines)


def read_blueprint(path: str | Path) -> dict[str, dict[str, Any]]:
    """The viewer layout stored in an ``.rrd`` file: view name -> {``class`` (e.g. ``3D``,
    ``TimeSeries``), ``origin``, ``contents`` (entity path queries)}; empty when the file has none."""
    from rerun.chunk import RrdReader

    path = Path(path)
    if not path.is_file():
        raise RecordingError(f"{path}: file not found")
    try:
        reader = RrdReader(path)
        stores = reader.blueprints()
        chunks = [c for s in stores for c in reader.stream(store=s)]
    except Exception as exc:  # the reader raises plain ValueError/IOError with a bare message
        raise RecordingError(f"{path}: not a readable Rerun file ({exc})") from exc
    fields: dict[str, dict[str, Any]] = {}
    for chunk in chunks:
        batch = chunk.to_record_batch()
        row = fields.setdefault(chunk.entity_path.lstrip("/"), {})
        for f in batch.schema:
            if (f.metadata or {}).get(b"rerun:kind") == b"data":
                values = [v for v in batch.column(f.name).to_pylist() if v is not None]
                if values:
                    row[f.name.split(":")[-1]] = values[-1]
    views: dict[str, dict[str, Any]] = {}
    for entity, row in fields.items():
        if not entity.startswith("view/") or "class_identifier" not in row:
            continue
        contents = fields.get(f"{entity}/ViewContents", {}).get("query", [])
        views[str(_scalar(row.get("display_name", entity)))] = {
            "class": str(_scalar(row["class_identifier"])),
            "origin": str(_scalar(row.get("space_origin", ""))),
            "contents": [str(x) for x in (contents if isinstance(contents, list) else [contents])],
        }
    return views


def _scalar(v: Any) -> Any:
    return v[0] if isinstance(v, list) and len(v) == 1 else v
