"""Output paths checked before a job runs: a run that would end by failing to write its results is
refused up front (``ppc <command>: --out DIR: ...``, exit 2) instead of losing them after the work."""

from __future__ import annotations

import os
from pathlib import Path

from motion.errors import PPCError
from pipeline.errors import PipelineError


def writable_dir(path: str | Path, option: str, error: type[PPCError] = PipelineError) -> Path:
    """``path`` as a directory that exists (created if missing) and can be written, or ``error``
    naming ``option`` and the path."""
    out = Path(path)
    if out.exists() and not out.is_dir():
        raise error(f"{option} {path}: exists and is not a directory")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise error(f"{option} {path}: cannot create the directory ({exc.strerror or exc})") from None
    if not out.is_dir():
        raise error(f"{option} {path}: not a directory")
    if not os.access(out, os.W_OK | os.X_OK):
        raise error(f"{option} {path}: directory is not writable")
    return out


def writable_file(path: str | Path, option: str, error: type[PPCError] = PipelineError) -> Path:
    """``path`` as a file that can be written: its folder exists (created if missing) and is
    writable, and the path is not a directory; else ``error`` naming ``option``."""
    out = Path(path)
    if out.is_dir():
        raise error(f"{option} {path}: is a directory, expected a file name")
    writable_dir(out.parent if str(out.parent) else Path("."), option, error)
    if out.exists() and not os.access(out, os.W_OK):
        raise error(f"{option} {path}: file is not writable")
    return out


__all__ = ["writable_dir", "writable_file"]
