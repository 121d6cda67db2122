"""What the baselines share (docs/method.md, section 6).

MDS and HQP are generators with the public API of :class:`motion.generator.Generator` (same constructor,
events, ``step``/``run``, ``levels``, ``status``...), so ``motion.scenes.simulate`` and the robot's CLIK run
any of them. What they share lives here: the nominal second-order system with ``u_h = 0``,
integrated from the actual position, whose velocity each method then reshapes:

    v_n' = -alpha v_n - beta (p - pT)           (docs/method.md section 1, u_h = 0)
    p'   = F(p, v_n)                            MDS: M(p) v_n;   HQP: the QP's solution

Semi-implicit Euler as in the PPC generator: ``v_n += dt v_n'`` then ``p += dt F(p, v_n)``. The
reported ``velocity`` is ``F`` (what the robot follows). Neither has PPC's barrier-safe step:
how safe each is, is said in its module and measured by ``ppc compare``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import fields
from typing import ClassVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

from motion.avoidance import Obstacle
from motion.generator import Dynamics, Generator, GeneratorOptions


def baseline_options(options: GeneratorOptions | None, cls: type[GeneratorOptions]) -> GeneratorOptions:
    """``options`` as the baseline's option class ``cls``, keeping the shared fields, escape off:
    the escape planner re-shapes PPC's barrier, and the baselines are run as published."""
    if isinstance(options, cls) and not options.escape:
        return options
    shared = {f.name: getattr(options, f.name) for f in fields(options)} if options is not None else {}
    if not isinstance(options, cls):
        names = {f.name for f in fields(cls)}
        shared = {k: v for k, v in shared.items() if k in names}
    shared["escape"] = False
    return cls(**shared)


class BaselineGenerator(Generator):
    """What the baselines share: options conversion and the nominal velocity state ``v_n``.

    ``step`` and ``run`` are replaced; the events (appear, vanish, move, target, set_state) are
    the Generator's own. A subclass defines ``_advance(n, out_p, out_v)``: advance ``self._p``,
    ``self._vn`` and the output ``self._v`` by n cycles in place, fill out_p/out_v (n, dim) and
    lower ``self._min_level`` to the levels visited; ``run`` adds to ``self.time``."""

    options_class: ClassVar[type[GeneratorOptions]] = GeneratorOptions

    def __init__(
        self,
        start: ArrayLike,
        target: ArrayLike,
        obstacles: Sequence[Obstacle] = (),
        *,
        dynamics: Dynamics = Dynamics(),
        options: GeneratorOptions | None = None,
        dt: float = 0.001,
        time: float = 0.0,
    ) -> None:
        opts = baseline_options(options, self.options_class)
        super().__init__(start, target, obstacles, dynamics=dynamics, options=opts, dt=dt, time=time)
        self._vn = self._v.copy()

    @property
    def nominal_velocity(self) -> NDArray[np.float64]:
        """v_n, the state of the unmodified second-order system (per second)."""
        return self._vn.copy()

    def set_state(self, position: ArrayLike, velocity: ArrayLike | None = None) -> None:
        """Continue from a measured state; the nominal velocity restarts from it too."""
        super().set_state(position, velocity)
        self._vn = self._v.copy()

    def step(self) -> None:
        """Advance one control cycle of ``dt`` seconds."""
        self.run(1, record=False)

    def run(self, n_steps: int, record: bool = True) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Advance ``n_steps`` cycles; returns the positions and velocities after each cycle
        ((n_steps, n) arrays; empty when ``record`` is False)."""
        out_p = np.empty((n_steps, self.dim))
        out_v = np.empty_like(out_p)
        self._advance(n_steps, out_p, out_v)
        self.time += n_steps * self.dt
        if not record:
            return out_p[:0], out_v[:0]
        return out_p, out_v

    def _advance(self, n: int, out_p: NDArray[np.float64], out_v: NDArray[np.float64]) -> None:
        raise NotImplementedError
