"""The safety contract's bookkeeping: the workspace box, each depth point's class, the coverage.

**Contract** (docs/perception.md): every valid depth point inside the workspace (a box in the
robot base frame) that is not on the support surface (within ``support_tolerance`` of its plane,
over its visible rectangle grown by ``support_margin``) and not on the robot's body lies inside an
obstacle; the only other points left out are isolated noise (a depth-connected component of fewer
than ``noise_pixels`` pixels spanning at most ``noise_extent``), counted.

:func:`perception.classify.classify` gives every processing-grid pixel one class in one pass (the
point is built from its depth and ray, moved to the base and the table frame, and tested):

    INVALID   no depth reading in range
    OUTSIDE   outside the workspace box
    SUPPORT   on the support surface (exempt by the contract)
    BAND      on the support surface but more than BAND_LOW above its plane: exempt too, unless it
              touches an object (the bottom rim of every object), which then takes it in
    SLAB      below the surface and inside the table slab (covered by the table obstacle)
    CANDIDATE everything else: must end inside an object obstacle
    GRAZING   a candidate seen nearly edge-on (a "flying pixel"): segmented on its own

The later stages mark ROBOT (self-filter), NOISE and OBJECT (fitted, covered by construction).
:class:`Coverage` holds the counts reported per frame.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numba
import numpy as np
from numpy.typing import NDArray

from motion.validation import number
from perception.errors import ConfigError

INVALID, OUTSIDE, SUPPORT, SLAB, CANDIDATE, GRAZING, ROBOT, NOISE, OBJECT, BAND = range(10)
BAND_LOW = 0.004  # m: support points higher than this above the plane are BAND

REACH = 0.9  # m: the LWR4+ reaches 0.878 m (0.4 + 0.39 + 0.078 + 0.01) from its shoulder ...
SHOULDER = 0.31  # ... which is this high above its base


@dataclass(frozen=True)
class Workspace:
    """An axis-aligned box in the robot base frame (metres): ``lo`` <= p <= ``hi``."""

    lo: tuple[float, float, float]
    hi: tuple[float, float, float]

    def __post_init__(self) -> None:
        for k in range(3):
            lo = number(f"workspace.lo[{k}]", self.lo[k], ConfigError)
            hi = number(f"workspace.hi[{k}]", self.hi[k], ConfigError)
            if not hi > lo:
                raise ConfigError(f"workspace: max {hi:g} must exceed min {lo:g} on axis {'xyz'[k]}")

    @classmethod
    def reach(cls, reach: float = REACH, shoulder: float = SHOULDER) -> Workspace:
        """The box around the arm's reach about its base at the origin (the default)."""
        return cls((-reach, -reach, shoulder - reach), (reach, reach, shoulder + reach))

    @classmethod
    def everything(cls) -> Workspace:
        """Every point the camera sees (the fallback without a pose or a table)."""
        big = 1e6
        return cls((-big, -big, -big), (big, big, big))

    def to_list(self) -> list[float]:
        return [*self.lo, *self.hi]


@dataclass(frozen=True)
class Coverage:
    """Per-frame figures of the contract, in depth points: every full-resolution pixel (a frame
    processed on a coarser grid is topped up per pixel, :mod:`perception.full_res`), or every
    stride-th one with ``PerceptionConfig(full_res=False)``."""

    valid: int
    outside: int
    support: int  # on the support surface: inside the table slab, so counted in ``covered`` too
    robot: int
    noise: int
    covered: int  # inside an obstacle (the table slab, support points included, or an object's)
    noise_max_extent: float = 0.0  # m, the largest noise component's bounding-box diagonal

    @property
    def workspace(self) -> int:
        return self.valid - self.outside

    @property
    def required(self) -> int:
        """Workspace points the contract requires inside an obstacle (the support's included)."""
        return self.workspace - self.robot - self.noise

    @property
    def coverage(self) -> float:
        return 1.0 if self.required <= 0 else self.covered / self.required

    def to_dict(self) -> dict[str, Any]:
        return {
            "workspace_points": self.workspace,
            "covered": self.covered,
            "support": self.support,  # of the covered: on the support surface, inside the slab
            "excluded": {"outside": self.outside, "robot": self.robot, "noise": self.noise},
            "uncovered": self.required - self.covered,
            "coverage": round(self.coverage, 6),
            "noise_max_extent": round(self.noise_max_extent, 4),
        }


@numba.njit(cache=True, nogil=True)
def _count(codes: NDArray[np.uint8]) -> NDArray[np.int64]:
    out = np.zeros((4, 256), dtype=np.int64)  # four histograms: no store-to-load chain per byte
    n = len(codes)
    m = n - n % 4
    for i in range(0, m, 4):
        out[0, codes[i]] += 1
        out[1, codes[i + 1]] += 1
        out[2, codes[i + 2]] += 1
        out[3, codes[i + 3]] += 1
    for i in range(m, n):
        out[0, codes[i]] += 1
    return (out[0] + out[1] + out[2] + out[3])[:10]


def count_classes(codes: NDArray[np.uint8]) -> NDArray[np.int64]:
    """Pixels per class (10,) (numba: ``np.bincount`` widens the bytes first, 10x slower)."""
    return _count(codes.reshape(-1))
