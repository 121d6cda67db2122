"""The PPC motion generator: second-order dynamical system + avoidance signal + events.

    p' = v,   v' = -alpha v - beta (p - pT) + u_h(p)          (METHOD.md section 1)

One :class:`Generator` per motion. ``step()`` advances one control cycle of ``dt`` seconds;
``run(n)`` advances many in one compiled call. Positions are in the space's units (metres in the
robot base frame for task space, radians for configuration space), velocities per second.

Events, all of which keep the barrier guarantee because each one (re-)activates obstacles from the
current state, exactly as the paper does at the start of a motion:

- an obstacle appears: activated with the current position as p0;
- an obstacle moves: re-activated; one vanishes: its term is removed;
- the target changes: every obstacle is re-activated;
- obstacles left behind are deactivated by the paper's rule (or faded), and re-activated if the
  motion comes back towards them;
- a local minimum (the motion stalls away from the target) is escaped, see :mod:`motion.escape`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from motion import kernels
from motion.avoidance import Barrier, Obstacle, ObstacleArrays, geometry, transformed_error
from motion.errors import GeneratorError
from motion.escape import EscapePlanner
from motion.superellipsoid import levels as shape_levels


@dataclass(frozen=True)
class Dynamics:
    """Damping ``alpha`` (1/s) and stiffness ``beta`` (1/s^2) of the nominal system."""

    alpha: float = 8.5
    beta: float = 1.0


@dataclass(frozen=True)
class GeneratorOptions:
    """Behaviour switches; defaults are the product's.

    deactivation: "rule" (the paper's), "fade" (the term decays with ``fade_time`` while the rule
    holds) or "off". reactivate_gap: an inactive obstacle approached closer than this (ray
    clearance, space units) is re-activated. max_halvings: how finely a cycle may be subdivided
    before the step is refused (velocity zeroed, position kept).

    escape: detect and escape local minima (:mod:`motion.escape` has the strategy, its safety and
    its bounds), at most ``max_escapes`` times per final target. A stall is a speed below
    ``stall_ratio`` times the nominal approach speed (beta/alpha)|p - pT| for ``stall_time`` s.
    gains_watch: how long after the paper's gains step (in time constants alpha/beta) its
    progress is judged. escape_lookahead: how far the pursued sub-target runs ahead on the
    roadmap path, as a fraction of the distance from the stall to the target. follow_gain_scale
    (> 0): obstacle gains while pursuing, as a fraction of their own. follow_progress: progress
    along the path, as a fraction of the nominal system's, under which the gains are lowered;
    follow_timeout: seconds of such held progress before re-planning. seed: the roadmap's.
    """

    deactivation: str = "rule"
    fade_time: float = 0.5
    reactivate_gap: float = 0.02
    escape: bool = True
    max_escapes: int = 12
    stall_time: float = 1.0
    stall_ratio: float = 0.05
    gains_watch: float = 0.5
    escape_lookahead: float = 0.3
    follow_gain_scale: float = 0.25
    follow_timeout: float = 4.0
    follow_progress: float = 0.25
    reach_tolerance: float = 0.005
    max_halvings: int = 16
    seed: int = 0

    def __post_init__(self) -> None:
        if self.deactivation not in ("rule", "fade", "off"):
            raise ValueError(f"deactivation: expected 'rule', 'fade' or 'off', got {self.deactivation!r}")
        for name in (
            "stall_time",
            "stall_ratio",
            "gains_watch",
            "escape_lookahead",
            "follow_gain_scale",
            "follow_timeout",
            "follow_progress",
        ):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name}: must be a finite number > 0, got {value!r}")
        if self.max_escapes < 0:
            raise ValueError(f"max_escapes: must be >= 0, got {self.max_escapes!r}")


_DEACTIVATION = {"off": 0, "rule": 1, "fade": 2}
# how many cycles pass between two looks of the local-minimum watcher
ESCAPE_CHECK_EVERY = 50


def _vector(name: str, value: ArrayLike, n: int | None = None) -> NDArray[np.float64]:
    arr = np.array(value, dtype=float).reshape(-1)
    if n is not None and arr.size != n:
        raise GeneratorError(f"{name}: expected {n} values, got {arr.size}")
    if not np.all(np.isfinite(arr)):
        raise GeneratorError(f"{name}: contains NaN or infinity")
    return arr


class Generator:
    """PPC generator for a point in R^n (task space or configuration space)."""

    method = "ppc"

    def __init__(
        self,
        start: ArrayLike,
        target: ArrayLike,
        obstacles: Sequence[Obstacle] = (),
        *,
        dynamics: Dynamics = Dynamics(),
        options: GeneratorOptions = GeneratorOptions(),
        dt: float = 0.001,
        time: float = 0.0,
    ) -> None:
        if not (math.isfinite(dt) and dt > 0):
            raise GeneratorError(f"dt: must be > 0, got {dt!r}")
        self.dynamics = dynamics
        self.options = options
        self.dt = float(dt)
        self.time = float(time)
        p = _vector("start", start)
        self.dim = p.size
        # p, v, current target, cached avoidance signal (see motion.kernels for the layout)
        self._state = np.zeros((4, self.dim))
        self._p, self._v, self._target, self._u = self._state
        self._p[:] = p
        self._final_target = _vector("target", target, self.dim)
        self._target[:] = self._final_target
        self._row_p = np.empty((1, self.dim))
        self._row_v = np.empty((1, self.dim))
        self._since_check = 0
        self._cfg = np.array(
            [
                dynamics.alpha,
                dynamics.beta,
                self.dt,
                _DEACTIVATION[options.deactivation],
                1.0 / options.fade_time,
                options.reactivate_gap,
                options.max_halvings,
            ]
        )
        self._obstacles: list[Obstacle] = []
        self._counters = np.zeros(4, dtype=np.int64)
        self.events: list[dict] = []
        self.escapes = 0
        self._escape = EscapePlanner(self, options) if options.escape else None
        ids = [o.id for o in obstacles]
        if len(set(ids)) != len(ids):
            raise GeneratorError(f"obstacle ids must be unique, got {ids}")
        for o in obstacles:
            self._check_outside(o, self._p, "start")
            self._check_outside(o, self._final_target, "target")
        self._obstacles = list(obstacles)
        self._rebuild()
        self._min_level = np.full(len(self._obstacles), np.inf)
        self._record_levels()

    # -- state ----------------------------------------------------------------------------------
    @property
    def position(self) -> NDArray[np.float64]:
        return self._p.copy()

    @property
    def velocity(self) -> NDArray[np.float64]:
        return self._v.copy()

    @property
    def target(self) -> NDArray[np.float64]:
        """The final target (a temporary escape sub-target is in ``current_target``)."""
        return self._final_target.copy()

    @property
    def current_target(self) -> NDArray[np.float64]:
        return self._target.copy()

    @property
    def obstacles(self) -> list[Obstacle]:
        return list(self._obstacles)

    @property
    def active(self) -> dict[str, bool]:
        return {o.id: bool(a > 0.5) for o, a in zip(self._obstacles, self._active)}

    @property
    def counters(self) -> dict[str, int]:
        """Rejected sub-steps, refused steps, deactivations and re-activations so far."""
        c = self._counters
        return {
            "subdivisions": int(c[0]),
            "stops": int(c[1]),
            "deactivations": int(c[2]),
            "reactivations": int(c[3]),
        }

    @property
    def status(self) -> str:
        if self.distance_to_target() <= self.options.reach_tolerance:
            return "reached"
        if self._escape is not None and self._escape.escaping:
            return "escaping"
        return "moving"

    def distance_to_target(self) -> float:
        return float(np.linalg.norm(self._p - self._final_target))

    def levels(self) -> NDArray[np.float64]:
        """h^(1/(2m)) of the current position for every obstacle (1 on the surface)."""
        return shape_levels([o.shape for o in self._obstacles], self._p[None, :])[:, 0]

    def min_levels(self) -> dict[str, float]:
        """Minimum level seen per obstacle id since it was added."""
        return {o.id: float(v) for o, v in zip(self._obstacles, self._min_level)}

    def set_state(self, position: ArrayLike, velocity: ArrayLike | None = None) -> None:
        """Continue from a measured state (e.g. the robot's actual end effector)."""
        p = _vector("position", position, self.dim)
        for o in self._obstacles:
            self._check_outside(o, p, "position")
        self._p[:] = p
        self._v[:] = 0.0 if velocity is None else _vector("velocity", velocity, self.dim)
        if not self._refresh():
            self._activate(np.arange(len(self._obstacles)))

    # -- events ---------------------------------------------------------------------------------
    def add_obstacle(self, obstacle: Obstacle) -> None:
        """An obstacle appears: activated with the current position as p0."""
        if any(o.id == obstacle.id for o in self._obstacles):
            raise GeneratorError(f"obstacle {obstacle.id!r}: already present")
        self._check_outside(obstacle, self._p, "current position")
        self._check_outside(obstacle, self._final_target, "target")
        self._obstacles.append(obstacle)
        self._min_level = np.append(self._min_level, np.inf)
        self._rebuild(keep=len(self._obstacles) - 1)
        self._record_levels()
        self._log("appear", obstacle.id)

    def remove_obstacle(self, obstacle_id: str) -> None:
        """An obstacle vanishes: its term is removed."""
        idx = self._index(obstacle_id)
        del self._obstacles[idx]
        self._min_level = np.delete(self._min_level, idx)
        self._rebuild(keep=None, removed=idx)
        self._log("vanish", obstacle_id)

    def update_obstacle(self, obstacle: Obstacle) -> None:
        """An obstacle moved (or changed shape): replaced and re-activated from the current state."""
        idx = self._index(obstacle.id)
        self._check_outside(obstacle, self._p, "current position")
        self._check_outside(obstacle, self._final_target, "target")
        self._obstacles[idx] = obstacle
        self._rebuild(keep=idx)
        self._log("move", obstacle.id)

    def set_obstacles(self, obstacles: Sequence[Obstacle]) -> dict[str, list[str]]:
        """Apply a whole obstacle set by id (live perception): new ids appear, missing ids vanish,
        changed ones move. Checks every new or moved obstacle first so a refused set changes
        nothing, then restacks once. Returns the ids added, removed and moved."""
        new = {o.id: o for o in obstacles}
        if len(new) != len(obstacles):
            raise GeneratorError("obstacle ids must be unique within a set")
        old = {o.id: o for o in self._obstacles}
        added = [i for i in new if i not in old]
        removed = [i for i in old if i not in new]
        moved = [i for i in new if i in old and not _same_obstacle(old[i], new[i])]
        for i in added + moved:
            self._check_outside(new[i], self._p, "current position")
            self._check_outside(new[i], self._final_target, "target")
        if not (added or removed or moved):
            return {"added": [], "removed": [], "moved": []}
        keep = [k for k, o in enumerate(self._obstacles) if o.id in new]
        prev_par, prev_min = self._par[keep], self._min_level[keep]
        self._obstacles = [new[o.id] for o in self._obstacles if o.id in new] + [new[i] for i in added]
        self._arr = ObstacleArrays.stack(self._obstacles, self.dim)
        self._set_par(prev_par)
        self._min_level = np.concatenate([prev_min, np.full(len(added), np.inf)])
        index = {o.id: k for k, o in enumerate(self._obstacles)}
        self._activate(np.array([index[i] for i in moved + added], dtype=np.int64))
        self._record_levels()
        for kind, ids in (("vanish", removed), ("move", moved), ("appear", added)):
            for i in ids:
                self._log(kind, i)
        return {"added": added, "removed": removed, "moved": moved}

    def set_target(self, target: ArrayLike) -> None:
        """The target changes: every obstacle is re-activated with the current state."""
        t = _vector("target", target, self.dim)
        for o in self._obstacles:
            self._check_outside(o, t, "target")
        self._final_target = t
        if self._escape is not None:
            self._escape.reset()
        self._set_current_target(t)
        self._log("target", None, target=t.tolist())

    def _set_current_target(self, target: NDArray[np.float64]) -> None:
        """Internal target change (final target or an escape sub-target)."""
        self._target[:] = target
        self._activate(np.arange(len(self._obstacles)))

    # -- stepping -------------------------------------------------------------------------------
    def step(self) -> None:
        """Advance one control cycle of ``dt`` seconds."""
        kernels.advance(
            self._state,
            self._arr.center,
            self._arr.semi_axes,
            self._arr.rotation,
            self._par,
            self._cfg,
            1,
            self._row_p,
            self._row_v,
            self._min_level,
            self._counters,
        )
        self.time += self.dt
        if self._escape is not None:
            self._since_check += 1
            if self._since_check >= ESCAPE_CHECK_EVERY:
                self._escape.update(self._since_check * self.dt)
                self._since_check = 0

    def run(self, n_steps: int, record: bool = True) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Advance ``n_steps`` cycles; returns the positions and velocities after each cycle
        ((n_steps, n) arrays; empty when ``record`` is False)."""
        out_p = np.empty((n_steps if record else 1, self.dim))
        out_v = np.empty_like(out_p)
        done = 0
        while done < n_steps:
            # Stall checks need a look every few cycles, not every cycle.
            chunk = (
                n_steps - done
                if self._escape is None
                else min(n_steps - done, ESCAPE_CHECK_EVERY - self._since_check)
            )
            dest_p = out_p[done : done + chunk] if record else out_p
            dest_v = out_v[done : done + chunk] if record else out_v
            kernels.advance(
                self._state,
                self._arr.center,
                self._arr.semi_axes,
                self._arr.rotation,
                self._par,
                self._cfg,
                chunk,
                dest_p,
                dest_v,
                self._min_level,
                self._counters,
            )
            self.time += chunk * self.dt
            done += chunk
            if self._escape is not None:
                self._since_check += chunk
                if self._since_check >= ESCAPE_CHECK_EVERY:
                    self._escape.update(self._since_check * self.dt)
                    self._since_check = 0
        if not record:
            return out_p[:0], out_v[:0]
        return out_p, out_v

    def signal(self, position: ArrayLike | None = None) -> NDArray[np.float64]:
        """Avoidance signal u_h (n,) of the active obstacles at a position (default: current)."""
        p = self._p if position is None else _vector("position", position, self.dim)
        u = np.zeros(self.dim)
        kernels.signal_at(p, self._arr.center, self._arr.semi_axes, self._arr.rotation, self._par, u)
        return u

    def lyapunov(self) -> float:
        """V = 1/2 beta |p - pT|^2 + 1/2 sum kh xi^2 + 1/2 |v|^2 over active obstacles."""
        xi = transformed_error(self._arr, Barrier(self._rho, self._gap_target), self._p)
        active = self._active > 0.5
        pot = float(np.sum((self._gain * self._weight * xi**2)[active]))
        return 0.5 * (
            self.dynamics.beta * float(np.sum((self._p - self._target) ** 2)) + pot + float(self._v @ self._v)
        )

    # -- internals ------------------------------------------------------------------------------
    def _index(self, obstacle_id: str) -> int:
        for i, o in enumerate(self._obstacles):
            if o.id == obstacle_id:
                return i
        raise GeneratorError(f"obstacle {obstacle_id!r}: not present")

    def _check_outside(self, obstacle: Obstacle, point: NDArray[np.float64], what: str) -> None:
        if obstacle.shape.dim != self.dim:
            raise GeneratorError(
                f"obstacle {obstacle.id!r}: has dimension {obstacle.shape.dim}, the space has {self.dim}"
            )
        level = float(obstacle.shape.level(point))
        if not level > 1.0 + 1e-9:
            raise GeneratorError(
                f"{what} {np.round(point, 4).tolist()} is inside or on obstacle {obstacle.id!r} (level {level:.4f} <= 1)"
            )

    def _rebuild(self, keep: int | None = None, removed: int | None = None) -> None:
        """Restack the obstacle arrays after a change of the set; activation of the others is kept,
        ``keep`` (an index) is (re-)activated from the current state."""
        old = getattr(self, "_par", None)
        if old is not None and removed is not None:
            old = np.delete(old, removed, axis=0)
        self._arr = ObstacleArrays.stack(self._obstacles, self.dim)
        self._set_par(old)
        if old is None:
            self._activate(np.arange(len(self._obstacles)))
        elif keep is not None:
            self._activate(np.array([keep]))
        else:
            self._refresh()

    def _set_par(self, previous: NDArray[np.float64] | None) -> None:
        """New per-obstacle parameter table for the stacked obstacles; the first rows take the
        activation state of ``previous`` (obstacles kept, in order), the others start fresh."""
        k = len(self._obstacles)
        par = np.zeros((k, 8))
        par[:, kernels.PAR_W] = 1.0
        par[:, kernels.PAR_ACTIVE] = 1.0
        par[:, kernels.PAR_GAP_OFF] = np.inf
        if previous is not None:
            par[: len(previous)] = previous[:k]
        par[:, kernels.PAR_M] = self._arr.exponent
        par[:, kernels.PAR_ETA] = self._arr.eta
        self._par = par
        # named views of the columns
        self._gain, self._gap_target, self._rho = (
            par[:, kernels.PAR_GAIN],
            par[:, kernels.PAR_GT],
            par[:, kernels.PAR_RHO],
        )
        self._weight, self._active = par[:, kernels.PAR_W], par[:, kernels.PAR_ACTIVE]

    def _activate(self, idx: NDArray[np.int64]) -> None:
        """(Re-)activate obstacles idx with p0 = current position and the current target."""
        gain_scale = self._escape.gain_scale if self._escape else 1.0
        eta_scale = self._escape.eta_scale if self._escape else 1.0
        if len(idx):
            gap0 = geometry(self._arr, self._p).gap[idx]
            gap_t = geometry(self._arr, self._target).gap[idx]
            self._gap_target[idx] = gap_t
            self._rho[idx] = np.maximum(gap0, gap_t) + self._arr.eta[idx] * eta_scale
            self._gain[idx] = self._arr.gain[idx] * gain_scale
            self._weight[idx] = 1.0
            self._active[idx] = 1.0
            self._par[idx, kernels.PAR_GAP_OFF] = np.inf
        self._refresh()

    def _refresh(self) -> bool:
        """Recompute the cached signal after an event; False if the state is not admissible."""
        return bool(
            kernels.refresh(self._state, self._arr.center, self._arr.semi_axes, self._arr.rotation, self._par)
        )

    def _record_levels(self) -> None:
        np.minimum(self._min_level, self.levels(), out=self._min_level)

    def _log(self, kind: str, obstacle_id: str | None, **extra: object) -> None:
        event = {"t": round(self.time, 6), "event": kind}
        if obstacle_id is not None:
            event["obstacle"] = obstacle_id
        event.update(extra)
        self.events.append(event)


def _same_obstacle(a: Obstacle, b: Obstacle) -> bool:
    sa, sb = a.shape, b.shape
    return (
        sa.dim == sb.dim
        and a.gain == b.gain
        and a.eta == b.eta
        and sa.exponent == sb.exponent
        and np.array_equal(sa.center, sb.center)
        and np.array_equal(sa.semi_axes, sb.semi_axes)
        and np.array_equal(sa.rotation, sb.rotation)
    )
