"""Motion-generation methods by name. Every method class has the public API of
:class:`motion.generator.Generator` (constructor, ``step``, ``run``, events, ``levels``), so a
scene, the robot's CLIK and the comparison run any of them the same way."""

from __future__ import annotations

import importlib

# name -> "module:Class"; imported on first use so the baselines' solvers load only when asked for
METHODS = {
    "ppc": "motion.generator:Generator",
    "mds": "motion.baselines.mds:MdsGenerator",
    "hqp": "motion.baselines.hqp:HqpGenerator",
}


def method_class(name: str) -> type:
    """The generator class of a method name; ValueError naming the choices when unknown."""
    if name not in METHODS:
        raise ValueError(f"unknown method {name!r}; choose from {sorted(METHODS)}")
    module, cls = METHODS[name].split(":")
    try:
        return getattr(importlib.import_module(module), cls)
    except (ImportError, AttributeError) as exc:
        raise ValueError(f"method {name!r} is not available: {exc}") from exc
