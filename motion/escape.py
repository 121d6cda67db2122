"""Local-minimum detection and escape for the PPC generator.

Detection: the motion has stalled when, for ``stall_time`` seconds, the speed stays below
``stall_ratio`` times the nominal approach speed ``(beta/alpha) |p - pT|`` of the second-order
system while the point is farther than the reach tolerance from its target. Nothing else watches
a motion that has not stalled, so a slow but progressing motion (the paper's scenes) is never
touched.

Escape, in order, each firing counted in ``Generator.escapes`` and logged as an ``escape`` event:

1. ``gains`` (the paper's suggestion), once per final target: raise every kh by 4x and eta by 2x
   and re-activate. This changes the potential's shape but not its symmetry: where start,
   obstacle centre and target are aligned (Remark 1) the equilibrium stays on the axis and this
   does not suffice. It is judged once, ``gains_watch`` time constants (alpha/beta) later: if the
   distance to the target has not shrunk by a tenth of what the nominal system would shrink it,
   the roadmap comes at once, without waiting for a second full stall (stalls after it are
   watched for half the time).
2. ``waypoints``: a sampled roadmap (free points around the point, the target and nearby
   obstacles, straight edges checked exactly against every obstacle, see ``segments_free``)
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

import heapq
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from motion.superellipsoid import levels

if TYPE_CHECKING:
    from motion.generator import Generator, GeneratorOptions

# Free levels (h^(1/2m)) required of roadmap nodes and of straight edges and sight lines.
NODE_LEVEL = 1.15
EDGE_LEVEL = 1.03
# Hard bound on the re-activations (sub-target or gain changes) of one pursuit before re-planning.
SUBTARGETS_PER_PLAN = 100


class EscapePlanner:
    """Watches a :class:`~motion.generator.Generator` and steers it out of local minima."""

    def __init__(self, generator: Generator, options: GeneratorOptions) -> None:
        self.gen = generator
        self.options = options
        self.rng = np.random.default_rng(options.seed)
        self.reset()

    def reset(self) -> None:
        """Forget any escape (a new final target): the scene's own gains, nothing tried yet."""
        self.gain_scale, self.eta_scale = 1.0, 1.0
        self._fired = 0  # escapes for the current final target (the budget is per target)
        self._stalled_for = 0.0
        self._path: NDArray[np.float64] | None = None
        self._gains_tried = False
        self._gains_watch: tuple[float, float] | None = None  # (time since the gains step, distance then)

    @property
    def escaping(self) -> bool:
        return self._path is not None

    def update(self, elapsed: float) -> None:
        """Called by the generator every few cycles with the simulated time elapsed (s)."""
        if self._path is not None:
            self._follow(elapsed)
            return
        watch = self.options.stall_time
        if self._gains_tried:
            watch *= 0.5  # the motion has been trapped once already on the way to this target
        if self._gains_watch is not None and self._gains_failed(elapsed):
            self._escape()
            return
        if self._stalling(elapsed, watch):
            self._escape()

    def _gains_failed(self, elapsed: float) -> bool:
        """One look, ``gains_watch`` time constants (alpha/beta s) after the gains step: has the
        distance to the target shrunk by a tenth of what the nominal system would shrink it?"""
        t, d0 = self._gains_watch
        t += elapsed
        dyn = self.gen.dynamics
        window = self.options.gains_watch * dyn.alpha / dyn.beta
        if t < window:
            self._gains_watch = (t, d0)
            return False
        self._gains_watch = None
        expected = d0 * (1.0 - np.exp(-self.options.gains_watch))
        return self.gen.distance_to_target() > d0 - 0.1 * expected

    # -- detection --------------------------------------------------------------------------------
    def _stalling(self, elapsed: float, watch: float) -> bool:
        gen = self.gen
        dist = float(np.linalg.norm(gen._p - gen._target))
        nominal = gen.dynamics.beta / gen.dynamics.alpha * dist
        slow = (
            dist > max(self.options.reach_tolerance, 1e-3)
            and float(np.linalg.norm(gen._v)) < self.options.stall_ratio * nominal
        )
        self._stalled_for = self._stalled_for + elapsed if slow else 0.0
        return self._stalled_for >= watch

    # -- strategies -------------------------------------------------------------------------------
    def _escape(self) -> None:
        gen = self.gen
        self._stalled_for = 0.0
        if self._fired >= self.options.max_escapes:
            return
        gen.escapes += 1
        self._fired += 1
        if not self._gains_tried:
            self._gains_tried = True
            self._gains_watch = (0.0, gen.distance_to_target())
            self.gain_scale *= 4.0
            self.eta_scale *= 2.0
            gen._set_current_target(gen._final_target)
            gen._log("escape", None, strategy="gains", gain_scale=self.gain_scale, eta_scale=self.eta_scale)
            return
        self._start_pursuit()

    def _start_pursuit(self) -> bool:
        """Plan from the current point and pursue the plan; False when no path was found."""
        gen = self.gen
        path = self.plan()
        if path is None:
            gen._log("escape", None, strategy="waypoints", found=False)
            return False
        self._path = path
        seg = np.linalg.norm(np.diff(path, axis=0), axis=1)
        self._cum = np.concatenate([[0.0], np.cumsum(seg)])
        self._lookahead = self.options.escape_lookahead * float(np.linalg.norm(gen._p - gen._final_target))
        self._s = 0.0  # arc length of the point's projection on the path
        self._carrot = -np.inf  # arc length of the current sub-target
        self._window_t, self._window_expect, self._window_s, self._held_for = 0.0, 0.0, 0.0, 0.0
        self._changes = 0  # re-activations of this pursuit
        self._stalled_for = 0.0
        self.gain_scale = min(self.gain_scale, self.options.follow_gain_scale)
        gen._log("escape", None, strategy="waypoints", found=True, waypoints=[w.tolist() for w in path[1:]])
        self._advance_carrot(force=True)
        return True

    def _follow(self, elapsed: float) -> None:
        gen = self.gen
        p = gen._p
        goal = gen._final_target
        shapes = [o.shape for o in gen._obstacles]
        self._s = self._project(p)
        # Handover: past every obstacle and in free sight of the target, or at the path's end.
        at_end = self._s >= self._cum[-1] - 0.25 * self._lookahead
        if at_end or (
            past_all(shapes, p[None, :], goal)[0]
            and segments_free(shapes, p[None, :], goal[None, :], _sight_level(shapes, p))[0]
        ):
            self._finish()
            return
        # Progress along the path against what the nominal system would make towards the
        # sub-target ((beta/alpha) |p - pT| per second), over windows of ``stall_time``.
        dyn = gen.dynamics
        self._window_t += elapsed
        self._window_expect += elapsed * dyn.beta / dyn.alpha * float(np.linalg.norm(p - gen._target))
        if self._window_t >= self.options.stall_time:
            if self._s - self._window_s < self.options.follow_progress * self._window_expect:
                self._held_for += self._window_t
                # The obstacle terms hold the point (they pull it towards each obstacle's
                # clearance at the sub-target): weaker terms, re-activated from here.
                self._lower_gains()
                self._changes += 1
                gen._set_current_target(gen._target)
            else:
                self._held_for = 0.0
            self._window_t, self._window_expect, self._window_s = 0.0, 0.0, self._s
        if self._held_for >= self.options.follow_timeout or self._changes >= SUBTARGETS_PER_PLAN:
            self._replan()
            return
        if self._stalling(elapsed, 0.5 * self.options.stall_time):
            # An undesired equilibrium around this sub-target: move the sub-target on along the
            # path (sight not required), as one passes a waypoint, with weaker terms.
            self._stalled_for = 0.0
            self._lower_gains()
            self._set_carrot(min(self._carrot + self._lookahead, self._cum[-1]))
            return
        self._advance_carrot()

    def _replan(self) -> None:
        """A new plan from the current point (one more escape), or the final target when the
        escapes are used up."""
        if self._fired < self.options.max_escapes:
            self.gen.escapes += 1
            self._fired += 1
            if self._start_pursuit():
                return
        self._finish()

    def _lower_gains(self) -> None:
        self.gain_scale = max(0.5 * self.gain_scale, self.options.follow_gain_scale / 64.0)

    def _finish(self) -> None:
        gen = self.gen
        # The gains step failed already (else no roadmap): the scene's own gains from here.
        self.gain_scale, self.eta_scale = 1.0, 1.0
        self._path = None
        self._stalled_for = 0.0
        gen._set_current_target(gen._final_target)
        gen._log("resume", None)

    def _project(self, p: NDArray[np.float64]) -> float:
        """Arc length of p's nearest point on the path, searched only a little ahead of the last
        projection (a path that turns back near itself must not be short-cut through a wall)."""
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
        k = np.clip(np.searchsorted(self._cum, s, side="right") - 1, 0, len(self._path) - 2)
        seg = self._cum[k + 1] - self._cum[k]
        t = np.clip((s - self._cum[k]) / np.maximum(seg, 1e-18), 0.0, 1.0)
        return self._path[k] + t[:, None] * (self._path[k + 1] - self._path[k])

    def _advance_carrot(self, force: bool = False) -> None:
        """Move the sub-target to the farthest point within the lookahead, among a few along the
        path and the path's corners, whose straight segment from the point is free."""
        gen = self.gen
        L = self._lookahead
        if not force and min(self._s + L, self._cum[-1]) < self._carrot + 0.25 * L:
            return
        ahead = np.minimum(self._s + L * np.array([1.0, 0.75, 0.5, 0.25, 0.0]), self._cum[-1])
        corners = self._cum[(self._cum > self._s) & (self._cum < self._s + L)]
        cand = np.unique(np.concatenate([ahead, corners]))[::-1]
        pts = self._point_at(cand)
        shapes = [o.shape for o in gen._obstacles]
        ok = segments_free(shapes, np.repeat(gen._p[None, :], len(pts), 0), pts, _sight_level(shapes, gen._p))
        if not ok.any() and not force:
            # The point was pushed off the path, behind an obstacle: a new plan from here.
            self._replan()
            return
        k = int(np.argmax(ok)) if ok.any() else len(cand) - 1
        # Each move advances by a quarter lookahead or onto a later corner: a bounded number.
        step = cand[k] >= self._carrot + 0.25 * L or (cand[k] > self._carrot and cand[k] in corners)
        if force or step:
            self._set_carrot(float(cand[k]))

    def _set_carrot(self, s: float) -> None:
        self._carrot = s
        self._changes += 1
        point = self._point_at(np.array([s]))[0]
        self.gen._set_current_target(point)
        self.gen._log("waypoint", None, target=point.tolist())

    # -- roadmap ----------------------------------------------------------------------------------
    def plan(self, samples: int = 400, neighbours: int = 12) -> NDArray[np.float64] | None:
        """Polyline (k, n) from the current point to a point past every obstacle (or the final
        target) along a shortest free roadmap path, or None when the roadmap does not connect."""
        gen = self.gen
        start, goal = gen._p.copy(), gen._final_target.copy()
        shapes = [o.shape for o in gen._obstacles]
        if not shapes:
            return None
        lo = np.minimum(start, goal)
        hi = np.maximum(start, goal)
        reach = np.linalg.norm(goal - start) + 0.1
        for s in shapes:
            extent = float(np.max(s.semi_axes))
            if np.linalg.norm(s.center - start) < reach + extent:
                # Obstacles huge compared with the motion (a table slab) only bound the box.
                extent = min(extent, reach)
                lo = np.minimum(lo, s.center - extent)
                hi = np.maximum(hi, s.center + extent)
        margin = 0.25 * (hi - lo) + 0.05
        lo, hi = lo - margin, hi + margin
        pts = self.rng.uniform(lo, hi, size=(samples, gen.dim))
        pts = pts[_free(shapes, pts, NODE_LEVEL)]
        nodes = np.vstack([start, goal, pts])
        n = len(nodes)
        dist = np.linalg.norm(nodes[:, None, :] - nodes[None, :, :], axis=-1)
        order = np.argsort(dist, axis=1)[:, 1 : neighbours + 1]
        pairs = {(min(i, j), max(i, j)) for i in range(n) for j in order[i]}
        pairs |= {(0, 1)}
        pairs = np.array(sorted(pairs))
        level = np.where(pairs[:, 0] == 0, _sight_level(shapes, start), EDGE_LEVEL)
        ok = segments_free(shapes, nodes[pairs[:, 0]], nodes[pairs[:, 1]], level)
        edges = pairs[ok]
        path = _dijkstra(n, edges, dist, 0, 1)
        if path is None:
            return None
        # Hand back to the final target only once past every obstacle (the second condition of
        # the paper's deactivation rule holds for all of them): from such a point the potential
        # has no reason to pull the motion back into the trap.
        past = past_all(shapes, nodes[path], goal)
        cut = int(np.flatnonzero(past)[0]) if past.any() else len(path) - 1
        keep = _shortcut(shapes, nodes, path[: cut + 1], _sight_level(shapes, start))
        return nodes[keep]


def past_all(shapes, points: NDArray[np.float64], goal: NDArray[np.float64]) -> NDArray[np.bool_]:
    """|p - pT| < |f_i(p)(p - c_i) + c_i - pT| for every obstacle i, for each point (k, n)."""
    if not shapes:
        return np.ones(len(points), dtype=bool)
    centers = np.stack([s.center for s in shapes])[:, None, :]
    surface = centers + (points[None, :, :] - centers) / levels(shapes, points)[:, :, None]
    return np.all(np.linalg.norm(points - goal, axis=1) < np.linalg.norm(surface - goal, axis=2), axis=0)


def _sight_level(shapes, p: NDArray[np.float64]) -> float:
    """Free level asked of straight segments from the current point: EDGE_LEVEL, relaxed to
    halfway between the surface and the point when the point itself is closer than that (a
    segment from it cannot have more clearance than its start)."""
    here = float(levels(shapes, p[None, :]).min()) if shapes else np.inf
    return min(EDGE_LEVEL, 1.0 + 0.5 * (here - 1.0))


def _free(shapes, points: NDArray[np.float64], level: float) -> NDArray[np.bool_]:
    return np.all(levels(shapes, points) > level, axis=0)


def segments_free(shapes, a: NDArray[np.float64], b: NDArray[np.float64], level) -> NDArray[np.bool_]:
    """True for segments a[i]-b[i] whose minimum level over every shape exceeds ``level``
    (a scalar or one per segment).

    The level of a superellipsoid (m >= 1) is a convex function of position, hence convex along
    a segment, so a ternary search finds its exact minimum; sampling would miss thin walls. A
    shape lies within the ball of radius |semi-axes| around its centre (each |r_i| <= 1 inside),
    so only segments passing that ball grown by ``level`` are searched."""
    ok = np.ones(len(a), dtype=bool)
    level = np.broadcast_to(np.asarray(level, dtype=float), (len(a),))
    d = b - a
    dd = np.maximum(np.einsum("ij,ij->i", d, d), 1e-300)
    for s in shapes:
        t = np.clip(np.einsum("ij,ij->i", s.center - a, d) / dd, 0.0, 1.0)
        near = np.linalg.norm(a + t[:, None] * d - s.center, axis=1) <= level * float(
            np.linalg.norm(s.semi_axes)
        )
        idx = np.flatnonzero(near & ok)
        if not len(idx):
            continue
        ai, di = a[idx], d[idx]
        lo, hi = np.zeros(len(idx)), np.ones(len(idx))
        for _ in range(40):  # (2/3)^40 ~ 1e-7 of the segment
            t1, t2 = lo + (hi - lo) / 3.0, hi - (hi - lo) / 3.0
            lower = s.level(ai + t1[:, None] * di) < s.level(ai + t2[:, None] * di)
            hi = np.where(lower, t2, hi)
            lo = np.where(lower, lo, t1)
        ok[idx] = s.level(ai + (0.5 * (lo + hi))[:, None] * di) > level[idx]
    return ok


def _shortcut(shapes, nodes: NDArray[np.float64], path: list[int], start_level: float) -> list[int]:
    """Greedy shortcutting: from each kept node jump to the farthest later node in free sight
    (``start_level`` is the free level asked of segments from the first node)."""
    out = [path[0]]
    i = 0
    while i < len(path) - 1:
        later = np.array(path[i + 1 :])
        level = start_level if i == 0 else EDGE_LEVEL
        ok = segments_free(shapes, np.repeat(nodes[path[i]][None, :], len(later), 0), nodes[later], level)
        j = i + 1 + int(np.flatnonzero(ok)[-1]) if ok.any() else i + 1
        out.append(path[j])
        i = j
    return out


def _dijkstra(
    n: int, edges: NDArray[np.int64], dist: NDArray[np.float64], src: int, dst: int
) -> list[int] | None:
    adj: list[list[int]] = [[] for _ in range(n)]
    for i, j in edges:
        adj[i].append(j)
        adj[j].append(i)
    best = np.full(n, np.inf)
    prev = np.full(n, -1)
    best[src] = 0.0
    heap = [(0.0, src)]
    while heap:
        c, i = heapq.heappop(heap)
        if i == dst:
            break
        if c > best[i]:
            continue
        for j in adj[i]:
            nc = c + dist[i, j]
            if nc < best[j]:
                best[j], prev[j] = nc, i
                heapq.heappush(heap, (nc, j))
    if not np.isfinite(best[dst]):
        return None
    path = [dst]
    while path[-1] != src:
        path.append(int(prev[path[-1]]))
    return path[::-1]
