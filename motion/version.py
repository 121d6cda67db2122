"""The distribution's version, read from its installed metadata."""

from __future__ import annotations

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("ppc-pipeline")
except PackageNotFoundError:  # a checkout on sys.path without the distribution installed
    __version__ = "0.0.0+unknown"

__all__ = ["__version__"]
