"""The project's data files, installed as the package ``ppc_data``.

``robots/`` the arm models (URDF), ``scenes/`` the scene files and suites, ``datasets/`` the
bundled RGB-D recordings. Found through :mod:`importlib.resources`, so an installed wheel works
from any directory, as a checkout does.
"""

from __future__ import annotations

from importlib.resources import files
from pathlib import Path

__all__ = ["data_path"]


def data_path(*parts: str) -> Path:
    """The path of a bundled data file or folder, e.g. ``data_path("robots", "lwr4plus.urdf")``."""
    return Path(str(files(__name__).joinpath(*parts)))
