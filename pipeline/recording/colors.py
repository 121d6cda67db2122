"""Colours of a recording: a fixed colour per segment id (the same object keeps its colour across
frames and processes), the table's, and how translucent the obstacles are drawn."""

from __future__ import annotations

import colorsys

import numpy as np
from numpy.typing import ArrayLike, NDArray

TABLE_ID = "table"  # the obstacle id of the table slab (perception names it so)
TABLE_RGBA = np.array([150, 150, 160, 70], dtype=np.uint8)
OBSTACLE_ALPHA = 150
TABLE_POINTS = np.array([196, 170, 130], dtype=np.uint8)  # the table's cloud points
PATH_RADIUS = 0.004  # m: the tool path is drawn as a tube this thick


def segment_colors(ids: ArrayLike) -> NDArray[np.uint8]:
    """A fixed colour (RGB uint8) per integer id: grey for negative ids, a light wood colour for 0
    (the table), golden-ratio hues otherwise, so the same segment keeps its colour across frames
    and processes."""
    ids = np.asarray(ids, dtype=np.int64)
    hues = (ids * 0.618033988749895) % 1.0
    table = {h: colorsys.hsv_to_rgb(h, 0.65, 0.95) for h in np.unique(hues)}
    rgb = np.array([table[h] for h in hues.ravel()], dtype=float).reshape(ids.shape + (3,))
    out = np.round(rgb * 255).astype(np.uint8)
    out[ids < 0] = 128
    out[ids == 0] = TABLE_POINTS
    return out


__all__ = ["OBSTACLE_ALPHA", "PATH_RADIUS", "TABLE_ID", "TABLE_POINTS", "TABLE_RGBA", "segment_colors"]
