"""The perception package's one exception family; every message names the file, field or frame at fault."""

from __future__ import annotations

from motion.errors import PPCError


class PerceptionError(PPCError):
    """Base of every error raised by ``perception`` (catch this to skip a frame and go on)."""


class DatasetError(PerceptionError):
    """A dataset, camera file or image is missing, truncated, mis-sized or malformed."""


class FrameError(PerceptionError):
    """A frame was read but cannot be perceived (no valid depth, no table in view, ...)."""


class ConfigError(PerceptionError):
    """A configuration value is out of range (the message names the field)."""
