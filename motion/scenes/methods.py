"""Motion-generation methods by name. Every method class has the public API of
:class:`motion.generator.Generator` (constructor, ``step``, ``run``, events, ``levels``), so a
scene, the robot's CLIK and the comparison run any of them the same way.

On a robot scene, ``ppc`` (alias ``ppc-tool``) avoids with the tool point only (the paper's
method); ``ppc-arm`` adds the whole-arm link barriers with the qp combination, ``ppc-arm-null``
with the null-space one (:mod:`motion.robot.whole_arm`). Without a robot the three are the same
point generator."""

from __future__ import annotations

import importlib

# name -> "module:Class"; imported on first use so the baselines' solvers load only when asked for
METHODS = {
    "ppc": "motion.generator:Generator",
    "ppc-tool": "motion.generator:Generator",
    "ppc-arm": "motion.generator:Generator",
    "ppc-arm-null": "motion.generator:Generator",
    "mds": "motion.baselines.mds:MdsGenerator",
    "hqp": "motion.baselines.hqp:HqpGenerator",
}


# whole-arm methods: name -> motion.robot.whole_arm.ArmOptions.solver
ARM_SOLVERS = {"ppc-arm": "qp", "ppc-arm-null": "nullspace"}


def arm_solver(name: str) -> str | None:
    """The whole-arm solver of a method name, or None when it avoids with the tool only."""
    return ARM_SOLVERS.get(name)


def method_class(name: str) -> type:
    """The generator class of a method name; ValueError naming the choices when unknown."""
    if name not in METHODS:
        raise ValueError(f"unknown method {name!r}; choose from {sorted(METHODS)}")
    module, cls = METHODS[name].split(":")
    try:
        return getattr(importlib.import_module(module), cls)
    except (ImportError, AttributeError) as exc:
        raise ValueError(f"method {name!r} is not available: {exc}") from exc
