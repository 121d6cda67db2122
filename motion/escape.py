"""Local-minimum detection and escape for the PPC generator.

Detection: the motion has stalled when, for ``stall_time`` seconds, the speed stays below
``stall_ratio`` times the nominal approach speed ``(beta/alpha) |p - pT|`` of the second-order
system while the point is farther than the reach tolerance from its target. Nothing else watches
a motion that has not stalled, so a slow but progressing motion (the paper's scenes) is never
touched.

The policy observes a read-only snapshot of the generator (:class:`Observation`: position,
velocity, final and current target, obstacle shapes, dynamics, time) and returns actions
(:class:`Retarget`: a sub-target or the final target with scaled gains and etas; :class:`Log`: an
event) that the generator applies; it never touches the generator itself. Each ``escape`` event
is one escape, counted in ``Generator.escapes``.

Escape, in order:

1. ``gains`` (the paper's suggestion), once per final target: raise every kh by 4x and eta by 2x
   and re-activate. This changes the potential's shape but not its symmetry: where start,
   obstacle centre and target are aligned (Remark 1) the equilibrium stays on the axis and this
   does not suffice. It is judged once, ``gains_watch`` time constants (alpha/beta) later: if the
   distance to the target has not shrunk by a tenth of what the nominal system would shrink it,
   the roadmap comes at once, without waiting for a second full stall (stalls after it are
   watched for half the time).
2. ``waypoints``: a sampled roadmap (free points around the point, the target and nearby
   obstacles, straight edges checked exactly against every obstacle, :mod:`motion.roadmap`)
   gives a polyline from the stalled point to the first point past every obstacle (the second
   condition of the paper's deactivation rule, ``past_all``). The generator pursues it: the
   sub-target is the farthest of a few path points within ``escape_lookahead`` ahead of the
   point's projection on the path (and the path's corners there) that is in free straight sight
   of the point; it moves on as the projection advances, so a sub-target is passed once the
   point is past it, not when within a radius of it (``waypoint`` events). While pursuing:

   - the obstacle gains are ``follow_gain_scale`` of their own. Each PPC term pulls the point
     towards the obstacle's clearance at the (sub-)target, which in corridors, cups and around
     wall edges holds the point off the free segment it pursues;
   - progress along the path is compared, over windows of ``stall_time``, with what the nominal
     system would make towards the sub-target; below ``follow_progress`` of it the gains are
     halved (down to 1/64 of the follow gains) and the obstacles re-activated;
   - a stall moves the sub-target one lookahead on (and halves the gains);
   - held progress for ``follow_timeout`` s, a point pushed out of sight of every path point
     (behind an obstacle), or ``SUBTARGETS_PER_PLAN`` re-activations: a new plan from where the
     point is (another escape).

   Past every obstacle with the final target in free sight, or at the end of the path, the
   final target and the scene's own gains (kh, eta) come back (``resume`` event).

Why the barrier guarantee holds throughout: every action above is a change of the current target
(a sub-target on a roadmap path, outside every obstacle) and/or of the gains kh and overshoots
eta, each followed at once by re-activation of every obstacle from the current state. That is the
paper's start-of-motion setup: the current position lies inside each new barrier set
(rho >= its clearance, eta > 0) and the barrier term grows without bound at the set's edges for
any kh > 0 (the gains are only ever scaled by positive factors, never to zero). Independently of
the gains, the integrator (motion.kernels) refuses any sub-step that would leave the admissible
set. Nothing here moves the state itself; free sight is asked only to choose good sub-targets.

Why it ends: the last target is always the final one, whose asymptotic stability the paper
proves for fixed gains, and the escape's actions are bounded: at most ``max_escapes`` escapes
(gains steps and plans) per final target (a new target brings a fresh budget), at most ``SUBTARGETS_PER_PLAN`` re-activations per plan;
with the escapes used up the final target is restored and the plain PPC dynamics run on.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from motion.roadmap import past_all, plan_path, segments_free, sight_level, sight_levels
from motion.superellipsoid import Superellipsoid

# Hard bound on the re-activations (sub-target or gain changes) of one pursuit before re-planning.
SUBTARGETS_PER_PLAN = 100
# How much the paper's gains step raises kh and eta.
GAINS_STEP, ETA_STEP = 4.0, 2.0


class EscapeConfig(Protocol):
    """The settings the policy reads (``motion.generator.GeneratorOptions`` has them)."""

    @property
    def max_escapes(self) -> int: ...
    @property
    def stall_time(self) -> float: ...
    @property
    def stall_ratio(self) -> float: ...
    @property
    def gains_watch(self) -> float: ...
    @property
    def escape_lookahead(self) -> float: ...
    @property
    def follow_gain_scale(self) -> float: ...
    @property
    def follow_timeout(self) -> float: ...
    @property
    def follow_progress(self) -> float: ...
    @property
    def reach_tolerance(self) -> float: ...
    @property
    def seed(self) -> int: ...


@dataclass(frozen=True)
class Observation:
    """What the policy sees of the generator: positions in the space's units, time in s,
    the nominal dynamics' alpha (1/s) and beta (1/s^2)."""

    time: float
    position: NDArray[np.float64]
    velocity: NDArray[np.float64]
    final_target: NDArray[np.float64]
    current_target: NDArray[np.float64]
    shapes: tuple[Superellipsoid, ...]
    alpha: float
    beta: float


@dataclass(frozen=True)
class Retarget:
    """Pursue ``target`` (None: the final target) with every obstacle's kh scaled by
    ``gain_scale`` and eta by ``eta_scale`` (both > 0), re-activating every obstacle from the
    current state."""

    target: NDArray[np.float64] | None
    gain_scale: float
    eta_scale: float


@dataclass(frozen=True)
class Log:
    """An event for the generator's log: ``kind`` "escape" (one escape), "waypoint" or "resume"."""

    kind: str
    fields: dict[str, Any] = field(default_factory=dict)


Action = Retarget | Log


class EscapePolicy:
    """Watches a generator through :class:`Observation` snapshots and returns the actions that
    steer it out of local minima (module doc)."""

    def __init__(self, config: EscapeConfig) -> None:
        self.config = config
        self.rng = np.random.default_rng(config.seed)
        self.reset()

    def reset(self) -> None:
        """Forget any escape (a new final target): the scene's own gains, nothing tried yet."""
        self.gain_scale, self.eta_scale = 1.0, 1.0
        self._fired = 0  # escapes for the current final target (the budget is per target)
        self._stalled_for = 0.0
        self._path: NDArray[np.float64] | None = None
        self._gains_tried = False
        self._gains_watch: tuple[float, float] | None = None  # (time since the gains step, distance then)
        self._actions: list[Action] = []

    @property
    def escaping(self) -> bool:
        return self._path is not None

    def update(self, obs: Observation, elapsed: float) -> list[Action]:
        """Called every few cycles with the simulated time elapsed (s); the actions to apply."""
        self._obs = obs
        self._actions = []
        if self._path is not None:
            self._follow(elapsed)
            return self._actions
        watch = self.config.stall_time
        if self._gains_tried:
            watch *= 0.5  # the motion has been trapped once already on the way to this target
        if self._gains_watch is not None and self._gains_failed(elapsed):
            self._escape()
        elif self._stalling(elapsed, watch):
            self._escape()
        return self._actions

    # -- actions ----------------------------------------------------------------------------------
    def _retarget(self, target: NDArray[np.float64] | None) -> None:
        self._actions.append(
            Retarget(None if target is None else target.copy(), self.gain_scale, self.eta_scale)
        )

    def _log(self, kind: str, **fields: Any) -> None:
        self._actions.append(Log(kind, fields))

    def _distance_to_goal(self) -> float:
        return float(np.linalg.norm(self._obs.position - self._obs.final_target))

    def _gains_failed(self, elapsed: float) -> bool:
        """One look, ``gains_watch`` time constants (alpha/beta s) after the gains step: has the
        distance to the target shrunk by a tenth of what the nominal system would shrink it?"""
        assert self._gains_watch is not None
        t, d0 = self._gains_watch
        t += elapsed
        window = self.config.gains_watch * self._obs.alpha / self._obs.beta
        if t < window:
            self._gains_watch = (t, d0)
            return False
        self._gains_watch = None
        expected = d0 * (1.0 - np.exp(-self.config.gains_watch))
        return self._distance_to_goal() > d0 - 0.1 * expected

    # -- detection --------------------------------------------------------------------------------
    def _stalling(self, elapsed: float, watch: float) -> bool:
        obs = self._obs
        dist = float(np.linalg.norm(obs.position - obs.current_target))
        nominal = obs.beta / obs.alpha * dist
        slow = (
            dist > max(self.config.reach_tolerance, 1e-3)
            and float(np.linalg.norm(obs.velocity)) < self.config.stall_ratio * nominal
        )
        self._stalled_for = self._stalled_for + elapsed if slow else 0.0
        return self._stalled_for >= watch

    # -- strategies -------------------------------------------------------------------------------
    def _escape(self) -> None:
        self._stalled_for = 0.0
        if self._fired >= self.config.max_escapes:
            return
        self._fired += 1
        if not self._gains_tried:
            self._gains_tried = True
            self._gains_watch = (0.0, self._distance_to_goal())
            self.gain_scale *= GAINS_STEP
            self.eta_scale *= ETA_STEP
            self._retarget(None)
            self._log("escape", strategy="gains", gain_scale=self.gain_scale, eta_scale=self.eta_scale)
            return
        self._start_pursuit()

    def _start_pursuit(self) -> bool:
        """Plan from the current point and pursue the plan; False when no path was found."""
        obs = self._obs
        path = self.plan(obs)
        if path is None:
            self._log("escape", strategy="waypoints", found=False)
            return False
        self._path = path
        seg = np.linalg.norm(np.diff(path, axis=0), axis=1)
        self._cum = np.concatenate([[0.0], np.cumsum(seg)])
        self._lookahead = self.config.escape_lookahead * self._distance_to_goal()
        self._s = 0.0  # arc length of the point's projection on the path
        self._sub_target = -np.inf  # arc length of the current sub-target
        self._window_t, self._window_expect, self._window_s, self._held_for = 0.0, 0.0, 0.0, 0.0
        self._changes = 0  # re-activations of this pursuit
        self._stalled_for = 0.0
        self.gain_scale = min(self.gain_scale, self.config.follow_gain_scale)
        self._log("escape", strategy="waypoints", found=True, waypoints=[w.tolist() for w in path[1:]])
        self._advance_sub_target(force=True)
        return True

    def _follow(self, elapsed: float) -> None:
        obs = self._obs
        p, goal, shapes = obs.position, obs.final_target, obs.shapes
        self._s = self._project(p)
        # Handover: past every obstacle and in free sight of the target, or at the path's end.
        at_end = self._s >= self._cum[-1] - 0.25 * self._lookahead
        if at_end or (
            past_all(shapes, p[None, :], goal)[0]
            and segments_free(
                shapes, p[None, :], goal[None, :], sight_levels(shapes, np.stack([p, goal])).min()
            )[0]
        ):
            self._finish()
            return
        # Progress along the path against what the nominal system would make towards the
        # sub-target ((beta/alpha) |p - pT| per second), over windows of ``stall_time``.
        self._window_t += elapsed
        self._window_expect += elapsed * obs.beta / obs.alpha * float(np.linalg.norm(p - obs.current_target))
        if self._window_t >= self.config.stall_time:
            if self._s - self._window_s < self.config.follow_progress * self._window_expect:
                self._held_for += self._window_t
                # The obstacle terms hold the point (they pull it towards each obstacle's
                # clearance at the sub-target): weaker terms, re-activated from here.
                self._lower_gains()
                self._changes += 1
                self._retarget(obs.current_target)
            else:
                self._held_for = 0.0
            self._window_t, self._window_expect, self._window_s = 0.0, 0.0, self._s
        if self._held_for >= self.config.follow_timeout or self._changes >= SUBTARGETS_PER_PLAN:
            self._replan()
            return
        if self._stalling(elapsed, 0.5 * self.config.stall_time):
            # An undesired equilibrium around this sub-target: move the sub-target on along the
            # path (sight not required), as one passes a waypoint, with weaker terms.
            self._stalled_for = 0.0
            self._lower_gains()
            self._set_sub_target(min(self._sub_target + self._lookahead, self._cum[-1]))
            return
        self._advance_sub_target()

    def _replan(self) -> None:
        """A new plan from the current point (one more escape), or the final target when the
        escapes are used up."""
        if self._fired < self.config.max_escapes:
            self._fired += 1
            if self._start_pursuit():
                return
        self._finish()

    def _lower_gains(self) -> None:
        self.gain_scale = max(0.5 * self.gain_scale, self.config.follow_gain_scale / 64.0)

    def _finish(self) -> None:
        # The gains step failed already (else no roadmap): the scene's own gains from here.
        self.gain_scale, self.eta_scale = 1.0, 1.0
        self._path = None
        self._stalled_for = 0.0
        self._retarget(None)
        self._log("resume")

    def _project(self, p: NDArray[np.float64]) -> float:
        """Arc length of p's nearest point on the path, searched only a little ahead of the last
        projection (a path that turns back near itself must not be short-cut through a wall)."""
        assert self._path is not None
        a, b = self._path[:-1], self._path[1:]
        d = b - a
        t = np.clip(
            np.einsum("ij,ij->i", p - a, d) / np.maximum(np.einsum("ij,ij->i", d, d), 1e-18), 0.0, 1.0
        )
        s = self._cum[:-1] + t * (self._cum[1:] - self._cum[:-1])
        dist = np.linalg.norm(a + t[:, None] * d - p, axis=1)
        window = (s >= self._s) & (s <= self._s + 1.5 * self._lookahead)
        if not window.any():
            return self._s
        k = int(np.argmin(np.where(window, dist, np.inf)))
        return max(self._s, float(s[k]))

    def _point_at(self, s: NDArray[np.float64]) -> NDArray[np.float64]:
        assert self._path is not None
        k = np.clip(np.searchsorted(self._cum, s, side="right") - 1, 0, len(self._path) - 2)
        seg = self._cum[k + 1] - self._cum[k]
        t = np.clip((s - self._cum[k]) / np.maximum(seg, 1e-18), 0.0, 1.0)
        return self._path[k] + t[:, None] * (self._path[k + 1] - self._path[k])

    def _advance_sub_target(self, force: bool = False) -> None:
        """Move the sub-target to the farthest point within the lookahead, among a few along the
        path and the path's corners, whose straight segment from the point is free."""
        L = self._lookahead
        if not force and min(self._s + L, self._cum[-1]) < self._sub_target + 0.25 * L:
            return
        ahead = np.minimum(self._s + L * np.array([1.0, 0.75, 0.5, 0.25, 0.0]), self._cum[-1])
        corners = self._cum[(self._cum > self._s) & (self._cum < self._s + L)]
        cand = np.unique(np.concatenate([ahead, corners]))[::-1]
        pts = self._point_at(cand)
        p, shapes = self._obs.position, self._obs.shapes
        level = np.minimum(sight_level(shapes, p), sight_levels(shapes, pts))
        ok = segments_free(shapes, np.repeat(p[None, :], len(pts), 0), pts, level)
        if not ok.any() and not force:
            # The point was pushed off the path, behind an obstacle: a new plan from here.
            self._replan()
            return
        k = int(np.argmax(ok)) if ok.any() else len(cand) - 1
        # Each move advances by a quarter lookahead or onto a later corner: a bounded number.
        step = cand[k] >= self._sub_target + 0.25 * L or (cand[k] > self._sub_target and cand[k] in corners)
        if force or step:
            self._set_sub_target(float(cand[k]))

    def _set_sub_target(self, s: float) -> None:
        self._sub_target = s
        self._changes += 1
        point = self._point_at(np.array([s]))[0]
        self._retarget(point)
        self._log("waypoint", target=point.tolist())

    # -- roadmap ----------------------------------------------------------------------------------
    def plan(self, obs: Observation, samples: int = 400, neighbours: int = 12) -> NDArray[np.float64] | None:
        """Polyline (k, n) from the observed point to a point past every obstacle (or the final
        target) along a shortest free roadmap path (:func:`motion.roadmap.plan_path`), or None."""
        return plan_path(obs.shapes, obs.position, obs.final_target, self.rng, samples, neighbours)
