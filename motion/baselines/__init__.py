"""Baselines the paper compares PPC against (docs/method.md, section 6): the modulated dynamical
system (MDS) of Khansari-Zadeh and Billard, and a two-level hierarchical QP (HQP). Both are
generators with the :class:`motion.Generator` interface."""

from motion.baselines.hqp import HqpGenerator, HqpOptions
from motion.baselines.mds import MdsGenerator, MdsOptions
from motion.errors import SolverError

__all__ = ["HqpGenerator", "HqpOptions", "MdsGenerator", "MdsOptions", "SolverError"]
