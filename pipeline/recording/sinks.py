"""Where a recording goes: ``--rerun`` specs checked before anything runs, recordings opened on
them with their viewer layout, and the parts of a multi-process run merged into one file.

``--rerun`` specs:
    ``save:PATH.rrd`` (or a bare ``PATH.rrd``)  write a file (its folder must exist and be writable)
    ``spawn``                                   start a viewer (the ``rerun`` executable) and stream to it
    ``connect[:URL]``                           stream to a running viewer (``rerun+http://HOST:PORT/proxy``;
                                                default ``rerun+http://127.0.0.1:9876/proxy``)
    ``off`` / ``None``                          log nothing

Every spec is checked up front (:func:`check_spec`): a path in a missing or read-only folder, a URL
that is not a Rerun URL or where no viewer answers within a second, a viewer that is not installed,
each is a :class:`RecordingError` naming the spec, before a run starts rather than after it.
"""

from __future__ import annotations

import os
import shutil
import socket
import subprocess
import sys
import tempfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

from pipeline.errors import RecordingError
from pipeline.recording.blueprint import layout
from pipeline.recording.writer import Recording

DEFAULT_URL = "rerun+http://127.0.0.1:9876/proxy"
URL_SCHEMES = {"rerun": 443, "rerun+http": 80, "rerun+https": 443}  # scheme -> port when none is given
CONNECT_TIMEOUT = 1.0  # s: a viewer on loopback or the LAN answers well within this
SPAWN_TIMEOUT = 10.0  # s for a spawned viewer to listen
APP_LAYOUTS = {"ppc-simulate": "simulate", "ppc-perceive": "perceive"}  # default: "run"


def parse_spec(spec: str | None) -> tuple[str, str | None]:
    """``--rerun`` spec -> (kind, argument): ("save", path) | ("spawn", None) | ("connect", url|None) | ("off", None)."""
    if spec is None:
        return "off", None
    text = str(spec).strip()
    if text in ("", "off", "none"):
        return "off", None
    if text == "spawn":
        return "spawn", None
    if text.startswith("save:"):
        path = text[len("save:") :]
        if not path:
            raise RecordingError(f"--rerun {spec!r}: save needs a path, e.g. save:run.rrd")
        return "save", path
    if text == "connect" or text.startswith("connect:"):
        url = text[len("connect:") :] if text.startswith("connect:") else ""
        return "connect", url or None
    if text.endswith(".rrd"):
        return "save", text
    raise RecordingError(f"--rerun {spec!r}: expected save:PATH.rrd, PATH.rrd, spawn, connect:URL or off")


def viewer_executable() -> str | None:
    """The ``rerun`` viewer: beside this interpreter (a virtual environment's bin/), else on PATH."""
    beside = Path(sys.executable).parent / "rerun"
    if beside.is_file() and os.access(beside, os.X_OK):
        return str(beside)
    return shutil.which("rerun")


def check_spec(spec: str | None) -> tuple[str, str | None]:
    """:func:`parse_spec`, then check that the sink can work (see the module docstring)."""
    kind, arg = parse_spec(spec)
    if kind == "save":
        path = Path(arg)  # type: ignore[arg-type]
        folder = path.parent if str(path.parent) else Path(".")
        if path.is_dir():
            raise RecordingError(f"--rerun save:{arg}: is a directory, expected a file name")
        if not folder.is_dir():
            raise RecordingError(f"--rerun save:{arg}: directory {folder} does not exist")
        if not os.access(folder, os.W_OK | os.X_OK) or (path.exists() and not os.access(path, os.W_OK)):
            raise RecordingError(f"--rerun save:{arg}: cannot write in {folder}")
    elif kind == "spawn" and viewer_executable() is None:
        raise RecordingError(
            "--rerun spawn: the Rerun viewer `rerun` is not installed here (not beside "
            f"{sys.executable}, not on PATH); use save:PATH.rrd and open the file later"
        )
    elif (
        kind == "spawn"
        and sys.platform.startswith("linux")
        and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))
    ):
        raise RecordingError(
            "--rerun spawn: no display (DISPLAY and WAYLAND_DISPLAY unset); use save:PATH.rrd"
        )
    elif kind == "connect":
        host, port = url_address(arg or DEFAULT_URL)
        try:
            socket.create_connection((host, port), timeout=CONNECT_TIMEOUT).close()
        except OSError as exc:
            raise RecordingError(
                f"--rerun connect:{arg or DEFAULT_URL}: no Rerun viewer answers at {host}:{port} "
                f"({exc.strerror or exc}); start one with `rerun`, or use save:PATH.rrd"
            ) from None
    return kind, arg


def _wait_for_viewer(url: str, timeout: float) -> None:
    """Until a viewer listens at ``url``; RecordingError when none does within ``timeout`` s."""
    import time

    host, port = url_address(url)
    deadline = time.monotonic() + timeout
    while True:
        try:
            socket.create_connection((host, port), timeout=CONNECT_TIMEOUT).close()
            return
        except OSError:
            if time.monotonic() > deadline:
                raise RecordingError(
                    f"--rerun spawn: the viewer did not start listening at {host}:{port} within {timeout:g} s "
                    "(no display?); use save:PATH.rrd"
                ) from None
            time.sleep(0.2)


def url_address(url: str) -> tuple[str, int]:
    """(host, port) of a Rerun URL ``rerun+http://HOST:PORT/proxy``, or RecordingError."""
    parts = urlsplit(url)
    if parts.scheme not in URL_SCHEMES or not parts.hostname:
        raise RecordingError(
            f"--rerun connect:{url}: not a Rerun URL; expected rerun+http://HOST:PORT/proxy "
            f"(schemes {', '.join(sorted(URL_SCHEMES))})"
        )
    try:
        port = parts.port or URL_SCHEMES[parts.scheme]
    except ValueError:
        raise RecordingError(f"--rerun connect:{url}: the port is not a number") from None
    return parts.hostname, port


def open_recording(
    spec: str | None,
    app_id: str = "ppc",
    *,
    recording_id: str | None = None,
    view: str | None = None,
    focus: tuple[Sequence[float], Sequence[float]] | None = None,
) -> Recording:
    """Open a recording from a ``--rerun`` spec, checked first (:func:`check_spec`), with the viewer
    layout ``view`` (:func:`pipeline.recording.blueprint.layout`; default by ``app_id``: ``run``
    for the nodes, ``simulate``, ``perceive``) framed on ``focus``.

    Processes of one run pass the same ``recording_id`` so that a viewer merges their streams."""
    kind, arg = check_spec(spec)
    if kind == "off":
        return Recording(None)
    import rerun as rr  # heavy; only when recording

    blueprint = layout(view or APP_LAYOUTS.get(app_id, "run"), focus)
    rec = rr.RecordingStream(app_id, recording_id=recording_id)
    path = None
    try:
        if kind == "save":
            path = Path(arg)  # type: ignore[arg-type]
            rec.save(str(path), default_blueprint=blueprint)
        elif kind == "spawn":
            rr.spawn(recording=rec, default_blueprint=blueprint, executable_path=viewer_executable())
            _wait_for_viewer(DEFAULT_URL, SPAWN_TIMEOUT)
        else:
            rec.connect_grpc(arg or DEFAULT_URL, default_blueprint=blueprint)
    except (RuntimeError, OSError) as exc:  # Rerun's own errors are bare RuntimeErrors
        raise RecordingError(f"--rerun {spec}: {exc}") from None
    return Recording(rec, path=path)


def merge_recordings(
    parts: Sequence[str | Path],
    out: str | Path,
    *,
    delete_parts: bool = True,
    view: str = "run",
    focus: tuple[Sequence[float], Sequence[float]] | None = None,
) -> Path:
    """Merge the files written by the processes of one run (same recording id) into ``out``, with
    one viewer layout (the parts' own layouts are dropped, so the file holds exactly one)."""
    from rerun.chunk import LazyChunkStream, RrdReader

    readers = [RrdReader(p) for p in parts if Path(p).is_file()]
    if not readers:
        raise RecordingError(f"merge_recordings: none of {[str(p) for p in parts]} exists")
    store = readers[0].recordings()
    if not store:
        raise RecordingError(f"{parts[0]}: no recording in the file")
    out = Path(out)
    app_id, rid = store[0].application_id, store[0].recording_id
    with tempfile.TemporaryDirectory(prefix="ppc-merge-", dir=out.parent) as tmp:
        data = Path(tmp) / "data.rrd"
        LazyChunkStream.merge(*(r.stream() for r in readers)).write_rrd(
            data, application_id=app_id, recording_id=rid
        )
        bp = Path(tmp) / "blueprint.rrd"
        _blueprint_file(bp, app_id, rid, layout(view, focus))
        # Rerun's own merge keeps each store's kind (the Python writer writes recordings only)
        proc = subprocess.run(
            [sys.executable, "-m", "rerun_cli", "rrd", "merge", str(data), str(bp), "-o", str(out)],
            capture_output=True,
            text=True,
        )
        if proc.returncode != 0:
            raise RecordingError(f"{out}: merging the recording parts failed: {proc.stderr.strip()[-500:]}")
    if delete_parts:
        for p in parts:
            if Path(p).resolve() != out.resolve():
                Path(p).unlink(missing_ok=True)
    return out


def _blueprint_file(path: Path, app_id: str, recording_id: str, blueprint: Any) -> None:
    import rerun as rr

    rec = rr.RecordingStream(app_id, recording_id=recording_id)
    rec.save(str(path), default_blueprint=blueprint)
    rec.flush(timeout_sec=10.0)
    rec.disconnect()


__all__ = [
    "DEFAULT_URL",
    "check_spec",
    "merge_recordings",
    "open_recording",
    "parse_spec",
    "url_address",
    "viewer_executable",
]
