"""The PPC motion generator: second-order dynamical system + avoidance signal + events.

    p' = v,   v' = -alpha v - beta (p - pT) + u_h(p)          (docs/method.md section 1)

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
- a local minimum (the motion stalls away from the target) is escaped: the policy of
  :mod:`motion.escape` observes a snapshot of the state and returns actions (a sub-target or the
  final target with scaled gains, an event) that the generator applies, each a target or gain
  change followed by re-activation from the current state.

Every path that moves a point (``step``, ``run``: the motion node, ``ppc simulate``, the arm runs)
goes through one integrator, :func:`motion.kernels.advance`, which certifies each segment outside
every obstacle whatever dt and the speed, and bounds speed and acceleration (motion.options).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from motion import kernels
from motion.avoidance import (
    Barrier,
    Obstacle,
    ObstacleArrays,
    check_obstacles,
    check_outside,
    gaps,
    point_levels,
    transformed_error,
)
from motion.errors import GeneratorError
from motion.escape import Action, EscapePolicy, Log, Observation, Retarget
from motion.options import DEACTIVATION_MODES, Dynamics, GeneratorOptions
from motion.superellipsoid import levels as shape_levels
from motion.validation import DIM_MAX, fail, number, point, vector

DEFAULT_DYNAMICS, DEFAULT_OPTIONS = Dynamics(), GeneratorOptions()
# how many cycles pass between two looks of the local-minimum watcher
ESCAPE_CHECK_EVERY = 50


class Generator:
    """PPC generator for a point in R^n (task space or configuration space)."""

    method = "ppc"
    _par: NDArray[np.float64]  # per-obstacle parameter table, columns kernels.PAR_*

    def __init__(
        self,
        start: ArrayLike,
        target: ArrayLike,
        obstacles: Sequence[Obstacle] = (),
        *,
        dynamics: Dynamics = DEFAULT_DYNAMICS,
        options: GeneratorOptions = DEFAULT_OPTIONS,
        dt: float = 0.001,
        time: float = 0.0,
    ) -> None:
        number("dt", dt, GeneratorError, positive=True)
        number("dynamics.alpha", dynamics.alpha, GeneratorError, positive=True)
        number("dynamics.beta", dynamics.beta, GeneratorError, positive=True)
        self.dynamics = dynamics
        self.options = options
        self.dt = float(dt)
        self.time = float(time)
        p = point("start", start, GeneratorError)
        self.dim = p.size
        if self.dim > DIM_MAX:
            fail(GeneratorError, "start", f"expected at most {DIM_MAX} numbers, got {self.dim}", "length")
        # p, v, current target, cached avoidance signal (see motion.kernels for the layout)
        self._state = np.zeros((4, self.dim))
        self._p, self._v, self._target, self._u = self._state
        self._p[:] = p
        self._final_target = point("target", target, GeneratorError, self.dim)
        self._target[:] = self._final_target
        self._row_p = np.empty((1, self.dim))
        self._row_v = np.empty((1, self.dim))
        self._since_check = 0
        self._cfg = kernels.config(
            alpha=dynamics.alpha,
            beta=dynamics.beta,
            dt=self.dt,
            mode=DEACTIVATION_MODES[options.deactivation],
            fade_rate=1.0 / options.fade_time,
            reactivate_gap=options.reactivate_gap,
            max_halvings=options.max_halvings,
            max_speed=options.max_speed,
            max_accel=options.max_acceleration,
        )
        self._obstacles: list[Obstacle] = []
        self._counters = np.zeros(4, dtype=np.int64)
        self.events: list[dict] = []
        self._escapes = 0
        # obstacle gains and etas while an escape pursues a sub-target (scaled by the policy)
        self._gain_scale, self._eta_scale = 1.0, 1.0
        self._here = np.zeros((0, self.dim + kernels.HERE_GRAD))
        self._escape = EscapePolicy(options) if options.escape else None
        ids = [o.id for o in obstacles]
        if len(set(ids)) != len(ids):
            raise GeneratorError(f"obstacle ids must be unique, got {ids}")
        check_obstacles(obstacles, self.dim, (("start", self._p), ("target", self._final_target)))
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
    def escapes(self) -> int:
        """Escapes fired so far (each logged as an ``escape`` event)."""
        return self._escapes

    @property
    def gains(self) -> dict[str, float]:
        """The kh each obstacle's term uses now (its own, or scaled during an escape)."""
        return {o.id: float(g) for o, g in zip(self._obstacles, self._gain)}

    def observation(self) -> Observation:
        """A read-only snapshot of the state for :class:`motion.escape.EscapePolicy`."""
        return Observation(
            time=self.time,
            position=self._p.copy(),
            velocity=self._v.copy(),
            final_target=self._final_target.copy(),
            current_target=self._target.copy(),
            shapes=tuple(o.shape for o in self._obstacles),
            alpha=self.dynamics.alpha,
            beta=self.dynamics.beta,
        )

    @property
    def counters(self) -> dict[str, int]:
        """Rejected sub-steps, refused steps, deactivations and re-activations so far."""
        names = ("subdivisions", "stops", "deactivations", "reactivations")
        return {name: int(c) for name, c in zip(names, self._counters)}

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
        """Continue from a measured state (e.g. the robot's actual end effector); a velocity
        faster than ``max_speed`` is scaled down to it."""
        p = point("position", position, GeneratorError, self.dim)
        check_outside(self._obstacles, (("position", p),))
        v = np.zeros(self.dim)
        if velocity is not None:
            flat = velocity.reshape(-1) if isinstance(velocity, np.ndarray) else velocity
            v = vector("velocity", flat, GeneratorError, self.dim)
        speed = float(np.linalg.norm(v))
        if speed > self.options.max_speed:
            v *= self.options.max_speed / speed
        self._p[:] = p
        self._v[:] = v
        if not self._refresh():
            self._activate(np.arange(len(self._obstacles)))

    # -- events ---------------------------------------------------------------------------------
    def add_obstacle(self, obstacle: Obstacle) -> None:
        """An obstacle appears: activated with the current position as p0."""
        if any(o.id == obstacle.id for o in self._obstacles):
            raise GeneratorError(f"obstacle {obstacle.id!r}: already present")
        check_obstacles([obstacle], self.dim, self._here_and_target())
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
        check_obstacles([obstacle], self.dim, self._here_and_target())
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
        moved = [i for i in new if i in old and old[i] is not new[i] and not old[i].same_as(new[i])]
        check_obstacles([new[i] for i in added + moved], self.dim, self._here_and_target())
        if not (added or removed or moved):
            return {"added": [], "removed": [], "moved": []}
        if not (added or removed):
            self._move_rows(new, moved)
            return {"added": [], "removed": [], "moved": moved}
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

    def _move_rows(self, new: dict[str, Obstacle], moved: list[str]) -> None:
        """The same ids, some moved: their rows rewritten in place and only they re-activated
        (~20 us for 64 obstacles instead of a ~300 us restack; the result is the restack's)."""
        index = {o.id: k for k, o in enumerate(self._obstacles)}
        self._obstacles = [new[o.id] for o in self._obstacles]
        a, idx = self._arr, np.array([index[i] for i in moved], dtype=np.int64)
        a.write(idx, [self._obstacles[k] for k in idx])
        self._par[idx, kernels.PAR_M], self._par[idx, kernels.PAR_ETA] = a.exponent[idx], a.eta[idx]
        self._activate(idx)
        self._record_levels()
        for i in moved:
            self._log("move", i)

    def set_target(self, target: ArrayLike) -> None:
        """The target changes: every obstacle is re-activated with the current state."""
        t = point("target", target, GeneratorError, self.dim)
        check_outside(self._obstacles, (("target", t),))
        self._final_target = t
        if self._escape is not None:
            self._escape.reset()
        self._gain_scale, self._eta_scale = 1.0, 1.0
        self._set_current_target(t)
        self._log("target", None, target=t.tolist())

    def _set_current_target(self, target: NDArray[np.float64]) -> None:
        """Internal target change (final target or an escape sub-target)."""
        self._target[:] = target
        self._activate(np.arange(len(self._obstacles)))

    # -- stepping -------------------------------------------------------------------------------
    def step(self) -> None:
        """Advance one control cycle of ``dt`` seconds."""
        # _advance inlined: this is the 1 kHz call, a Python frame is a tenth of its cost
        kernels.advance(*self._kernel_args, 1, self._row_p, self._row_v, self._min_level, self._counters)
        self.time += self.dt
        if self._escape is not None:
            self._since_check += 1
            if self._since_check >= ESCAPE_CHECK_EVERY:
                self._apply(self._escape.update(self.observation(), self._since_check * self.dt))
                self._since_check = 0

    def _advance(self, n: int, out_p: NDArray[np.float64], out_v: NDArray[np.float64]) -> None:
        """n cycles through the one integrator, :func:`motion.kernels.advance` (its arrays are
        bound once per event in ``_refresh``: a 1 kHz step costs microseconds)."""
        kernels.advance(*self._kernel_args, n, out_p, out_v, self._min_level, self._counters)
        self.time += n * self.dt

    def run(self, n_steps: int, record: bool = True) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Advance ``n_steps`` cycles; returns the positions and velocities after each cycle
        ((n_steps, n) arrays; empty when ``record`` is False)."""
        out_p = np.empty((n_steps if record else 1, self.dim))
        out_v = np.empty_like(out_p)
        done = 0
        while done < n_steps:
            # Stall checks need a look every few cycles, not every cycle.
            left = n_steps - done
            chunk = left if self._escape is None else min(left, ESCAPE_CHECK_EVERY - self._since_check)
            dest_p = out_p[done : done + chunk] if record else out_p
            dest_v = out_v[done : done + chunk] if record else out_v
            self._advance(chunk, dest_p, dest_v)
            done += chunk
            if self._escape is not None:
                self._since_check += chunk
                if self._since_check >= ESCAPE_CHECK_EVERY:
                    self._apply(self._escape.update(self.observation(), self._since_check * self.dt))
                    self._since_check = 0
        return (out_p, out_v) if record else (out_p[:0], out_v[:0])

    def signal(self, position: ArrayLike | None = None) -> NDArray[np.float64]:
        """Avoidance signal u_h (n,) of the active obstacles at a position (default: current)."""
        p = self._p if position is None else point("position", position, GeneratorError, self.dim)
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

    def _here_and_target(self) -> tuple[tuple[str, NDArray[np.float64]], ...]:
        return (("current position", self._p), ("target", self._final_target))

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
        par[:, kernels.PAR_GAP_OFF] = 0.0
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
        gain_scale, eta_scale = self._gain_scale, self._eta_scale
        if len(idx):
            gap0, gap_t = gaps(self._arr, self._p, idx), gaps(self._arr, self._target, idx)
            self._gap_target[idx] = gap_t
            self._rho[idx] = np.maximum(gap0, gap_t) + self._arr.eta[idx] * eta_scale
            self._gain[idx] = self._arr.gain[idx] * gain_scale
            self._weight[idx] = 1.0
            self._active[idx] = 1.0
            self._par[idx, kernels.PAR_GAP_OFF] = 0.0
        self._refresh()

    def _refresh(self) -> bool:
        """Recompute the cached signal after an event; False if the state is not admissible."""
        if len(self._here) != len(self._obstacles):
            self._here = np.zeros((len(self._obstacles), self.dim + kernels.HERE_GRAD))
        a = self._arr
        self._kernel_args = (self._state, a.center, a.semi_axes, a.rotation, self._par, self._here, self._cfg)
        # (refresh takes the stepping kernel's arrays, then the acceleration bound)
        return bool(kernels.refresh(*self._kernel_args[:6], self.options.max_acceleration))

    def _apply(self, actions: list[Action]) -> None:
        """Apply the escape policy's actions in order."""
        for action in actions:
            if isinstance(action, Retarget):
                self._gain_scale, self._eta_scale = action.gain_scale, action.eta_scale
                self._set_current_target(self._final_target if action.target is None else action.target)
            elif isinstance(action, Log):
                if action.kind == "escape":
                    self._escapes += 1
                self._log(action.kind, None, **action.fields)

    def _record_levels(self) -> None:
        np.minimum(self._min_level, point_levels(self._arr, self._p), out=self._min_level)

    def _log(self, kind: str, obstacle_id: str | None, **extra: object) -> None:
        event = {"t": round(self.time, 6), "event": kind}
        if obstacle_id is not None:
            event["obstacle"] = obstacle_id
        event.update(extra)
        self.events.append(event)
