"""motion: the prescribed-performance obstacle avoidance of Stavridis, Papageorgiou and Doulgeri
(RA-L 2017) on a second-order dynamical system, with a barrier-safe integrator.

The ground floor of ppc-pipeline: it imports nothing of the project above it, and never Open3D,
OpenCV, Zenoh or Rerun. The arm lives in :mod:`motion.robot`, scene files and their runs in
:mod:`motion.scenes`, the comparison methods in :mod:`motion.baselines`.
"""

from motion.avoidance import Barrier, Obstacle, ppc_signal
from motion.errors import GeneratorError, MotionError, PPCError, SceneError, ShapeError
from motion.generator import Dynamics, Generator, GeneratorOptions
from motion.superellipsoid import Superellipsoid
from motion.version import __version__

__all__ = [
    "Barrier",
    "Dynamics",
    "Generator",
    "GeneratorError",
    "GeneratorOptions",
    "MotionError",
    "Obstacle",
    "PPCError",
    "SceneError",
    "ShapeError",
    "Superellipsoid",
    "__version__",
    "ppc_signal",
]
