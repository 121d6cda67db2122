"""Acceptance of the commanded tool point: a cycle q -> q' moves the arm only if the actual tool
point stays outside every obstacle over the whole straight joint-space segment.

Certificate. For obstacle k let ``c_k(q)`` be a certified lower bound of the tool point's
clearance (m): the point-to-superellipsoid bound of :mod:`motion.robot.clearance` (a zero-length,
zero-radius capsule), the bounding-sphere bound ``|x - centre| - reach``, or a bound carried from
the last cycle. The tool point moves at most ``D = rho . |q' - q|`` on the segment (rho (nq,) m/rad,
:func:`tool_speed_bound`: joint j moves the point at most at its lever, the chain's rigid lengths
from joint j to the tool). At a fraction s of the way it is within ``s D`` of x(q) and within
``(1 - s) D`` of x(q'), so its clearance there is at least ``max(c(q) - s D, c(q') - (1 - s) D)
>= (c(q) + c(q') - D) / 2``. A cycle is accepted when, for every obstacle,

    c(q') > 0  and  c(q) + c(q') - D > 0            (the tool is outside at q)
    c(q') - D > c(q)                                 (already inside, e.g. an obstacle appeared
                                                      on the lagging tool: it may only get out)

(the bound must improve faster than the conservative motion bound, so in practice a tool inside
stays until the obstacle moves or vanishes); otherwise the motion is halved (up to ``max_halvings`` times), and the arm stays where it is (q
was accepted, so it is safe). By induction every commanded configuration and the straight motion
between consecutive ones keep the tool point out of every obstacle that was outside it. The test
is ``c(q') - D > 0`` relaxed by the start bound (twice the speed it allows close to a surface), and
certified all the same.

The tool point gets no margin (a target may lie a few mm from a surface): the generator's barrier
keeps the tool's *desired* motion out; this check is the certificate for the *commanded* one, so
it holds however far the arm lags the generator (joint speed limits, links holding it off).

Where it is used: the whole-arm acceptance (:func:`motion.robot.arm_kernels.accept`, links and
tool in one halving loop) and the tool-only mode (:class:`ToolGuard`, plain CLIK following the
generator: ``ppc``/``ppc-tool`` in :mod:`motion.scenes.arm_run` and the motion node's tool mode).
Obstacles counted: every 3-D obstacle of the generator, keep-out regions included.

Cost: ~0.1 us per obstacle far away (sphere bound), ~0.3 us per obstacle within ``evaluate``
(exact bound); a refused cycle repeats it per halving.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numba
import numpy as np
from numpy.typing import ArrayLike, NDArray

from motion.avoidance import Obstacle, ObstacleArrays
from motion.errors import RobotError
from motion.generator import Generator, GeneratorError
from motion.robot.chain import joint_frames
from motion.robot.clearance import PackedShapes, pack_shapes, pair_witness
from motion.robot.model import Robot
from motion.validation import integer, number

RESYNC = 0.01  # m: the generator restarts from the tool when the guard holds it this far off
ROUND_OFF = 1e-9  # m: a bound must exceed this to count as outside (the bound is exact up to round-off)
EVALUATE = 0.05  # m: below this bound the tool's clearance is evaluated exactly (else carried)


def resync_to_tool(
    gen: Generator, tool: NDArray[np.float64], velocity: NDArray[np.float64], distance: float = RESYNC
) -> bool:
    """Restart the generator from the tool (position m, velocity m/s, base frame) when the guard
    holds the tool more than ``distance`` (m) off the generated point, so the generator does not run
    ahead of an arm it cannot move; False when nearer, or when the generator refuses the tool's state
    (nearer an obstacle than its barrier admits: it keeps its own, certified state)."""
    gap = tool - gen.position
    if float(gap @ gap) <= distance * distance:
        return False
    try:
        gen.set_state(tool, velocity)
    except GeneratorError:
        return False
    return True


def tool_speed_bound(robot: Robot) -> NDArray[np.float64]:
    """rho (nq,) (m/rad): the tool point moves at most ``rho @ |q' - q|`` on the straight joint
    segment from q to q' (same chain bound as :meth:`Robot.link_speed_bound`)."""
    model = robot.model
    frame = model.frames[robot.tool_frame_id]
    rho = np.zeros(robot.nq)
    j = int(frame.parentJoint)
    lever = float(np.linalg.norm(frame.placement.translation))
    while j > 0:
        rho[model.joints[j].idx_q] = lever
        lever += float(np.linalg.norm(model.jointPlacements[j].translation))
        j = int(model.parents[j])
    return rho


def tool_shapes(obstacles: Sequence[Obstacle]) -> tuple[list[str], PackedShapes, NDArray[np.float64]]:
    """(ids, packed shapes, bounding radii (m)) of the obstacles the tool point is checked against:
    every 3-D one (keep-out regions included)."""
    counted = [o for o in obstacles if o.shape.dim == 3]
    reach = np.array([float(np.linalg.norm(o.shape.semi_axes)) for o in counted]).reshape(len(counted))
    return [o.id for o in counted], pack_shapes([o.shape for o in counted]), reach


@numba.njit(cache=True)
def tool_point(work, tool_joint, tool_local, x):  # pragma: no cover - numba
    """x (3,) <- the tool point (m, world) from the joint poses ``work``."""
    t = work[tool_joint]
    for r in range(3):
        x[r] = t[r, 0] * tool_local[0, 3] + t[r, 1] * tool_local[1, 3] + t[r, 2] * tool_local[2, 3] + t[r, 3]


@numba.njit(cache=True)
def point_bounds(
    x, centers, rotations, semi_axes, exponents, reach, carried, motion, threshold, seg, radius, out
):  # pragma: no cover - numba
    """out[k] <- a certified lower bound (m) of point x's clearance to obstacle k: the larger of
    ``carried[k] - motion`` (the bound at the last configuration, the point having moved at most
    ``motion``) and the bounding-sphere bound; the exact point bound when that is <= threshold.
    ``seg`` (1, 2, 3) and ``radius`` (1,) = 0 are scratch. Returns the least bound (inf if none)."""
    wn = np.empty(3)
    for r in range(3):
        seg[0, 0, r] = x[r]
        seg[0, 1, r] = x[r]
    best = np.inf
    for k in range(centers.shape[0]):
        d2 = 0.0
        for r in range(3):
            d2 += (x[r] - centers[k, r]) ** 2
        bound = max(carried[k] - motion, math.sqrt(d2) - reach[k])
        if bound <= threshold:
            bound, _ = pair_witness(seg, radius, centers, rotations, semi_axes, exponents, 0, k, wn)
        out[k] = bound
        best = min(best, bound)
    return best


@numba.njit(cache=True)
def point_admits(before, after, motion):  # pragma: no cover - numba
    """The acceptance test of the module docstring for every obstacle: bounds ``before`` at q and
    ``after`` at q', tool motion bound ``motion`` (m)."""
    for k in range(before.shape[0]):
        if before[k] > 0.0:
            if not (after[k] > ROUND_OFF and before[k] + after[k] - motion > ROUND_OFF):
                return False
        elif not after[k] - motion > before[k]:
            return False
    return True


@numba.njit(cache=True)
def guard_step(
    q,
    qdot,
    dt,
    max_halvings,
    parents,
    placements,
    axes,
    tool_joint,
    tool_local,
    rho,
    centers,
    rotations,
    semi_axes,
    exponents,
    reach,
    clear,
    threshold,
    work,
    q_out,
):  # pragma: no cover - numba
    """q_out <- q + s qdot dt for the largest s in {1, 1/2, ..., 2^-max_halvings} the tool point's
    acceptance admits (q itself if none); ``clear`` (K,) holds the bounds at q on entry, at q_out on
    return. Returns s (0: stayed)."""
    n = q.shape[0]
    k = centers.shape[0]
    x = np.empty(3)
    seg = np.empty((1, 2, 3))
    radius = np.zeros(1)
    trial = np.empty(k)
    scale = 1.0
    for _ in range(max_halvings + 1):
        motion = 0.0
        for j in range(n):
            q_out[j] = q[j] + scale * qdot[j] * dt
            motion += rho[j] * abs(q_out[j] - q[j])
        joint_frames(parents, placements, axes, q_out, work)
        tool_point(work, tool_joint, tool_local, x)
        point_bounds(
            x, centers, rotations, semi_axes, exponents, reach, clear, motion, threshold, seg, radius, trial
        )
        if point_admits(clear, trial, motion):
            for i in range(k):
                clear[i] = trial[i]
            return scale
        scale *= 0.5
    for j in range(n):
        q_out[j] = q[j]
    return 0.0


@numba.njit(cache=True)
def guard_evaluate(q, parents, placements, axes, tool_joint, tool_local, centers, rotations, semi_axes,
                   exponents, reach, threshold, work, clear):  # fmt: skip  # pragma: no cover - numba
    """clear (K,) <- the tool point's bounds at q, from scratch; returns the least (inf if none)."""
    x = np.empty(3)
    seg = np.empty((1, 2, 3))
    radius = np.zeros(1)
    carried = np.full(centers.shape[0], -np.inf)
    joint_frames(parents, placements, axes, q, work)
    tool_point(work, tool_joint, tool_local, x)
    return point_bounds(
        x, centers, rotations, semi_axes, exponents, reach, carried, 0.0, threshold, seg, radius, clear
    )


class ToolGuard:
    """The tool point's acceptance for a plain CLIK loop (the tool-only mode; the whole arm has it
    inside :class:`motion.robot.whole_arm.WholeArm`).

    Each cycle: ``q_next, scale = guard.admit(q, qdot)`` with the CLIK's joint velocity ``qdot``
    (rad/s) at the commanded joints ``q`` (rad); command ``q_next`` (and ``qdot * scale``).
    :meth:`set_obstacles` after every change of the generator's obstacle set (or :meth:`sync` with
    ``generator.obstacles`` every cycle, which re-packs only on a change). The guard keeps the
    bounds of the configuration it last returned; a ``q`` that differs (the command was reset to
    the measured joints) is evaluated from scratch first. Not thread-safe (one per control loop)."""

    def __init__(
        self,
        robot: Robot,
        obstacles: Sequence[Obstacle] = (),
        *,
        dt: float = 0.001,
        max_halvings: int = 6,
        evaluate: float = EVALUATE,
    ) -> None:
        self.robot = robot
        self.dt = number("guard.dt", dt, RobotError, positive=True)
        self.max_halvings = integer("guard.max_halvings", max_halvings, RobotError, minimum=0)
        if self.max_halvings > 30:
            raise RobotError(f"guard.max_halvings: expected an integer <= 30, got {max_halvings!r}")
        self.evaluate = number("guard.evaluate", evaluate, RobotError, positive=True)
        frame = robot.model.frames[robot.tool_frame_id]
        self._tool_joint = int(frame.parentJoint)
        self._tool_local = np.array(frame.placement.homogeneous)
        self._rho = tool_speed_bound(robot)
        self._chain = (robot.chain_parents, robot.chain_placements, robot.chain_axes)
        self._work = np.empty((robot.model.njoints, 4, 4))
        self._q: NDArray[np.float64] | None = None  # the configuration ``_clear`` belongs to
        self.refused = 0  # cycles refused outright (the arm stayed)
        self.halved = 0  # cycles applied at a fraction
        self.set_obstacles(obstacles)

    def set_obstacles(self, obstacles: Sequence[Obstacle], stacked: ObstacleArrays | None = None) -> None:
        """The obstacle set changed (the generator's ``obstacles``): the bounds are re-evaluated.
        ``stacked``: the same obstacles already stacked in 3-D (``ObstacleArrays.stack(obstacles,
        3)``), taken as they are (vectorised: ~10 us for 64, against ~0.2 ms packing them one by one)."""
        self._source = list(obstacles)
        if stacked is not None and len(stacked.exponent) == len(self._source):
            self._ids = [o.id for o in self._source]
            self._reach = np.sqrt(np.sum(stacked.semi_axes**2, axis=1))
            packed = PackedShapes(stacked.center, stacked.rotation, stacked.semi_axes, stacked.exponent)
        else:
            self._ids, packed, self._reach = tool_shapes(obstacles)
        self._shapes = (packed.centers, packed.rotations, packed.semi_axes, packed.exponents, self._reach)
        self._clear = np.full(len(self._ids), -np.inf)
        self._q = None

    def sync(self, obstacles: Sequence[Obstacle]) -> bool:
        """:meth:`set_obstacles` if ``obstacles`` are not the very objects last set (the generator
        replaces an obstacle object when it appears, moves or changes); True if it did. ~1 us for
        64 obstacles: cheap enough to call every cycle with ``generator.obstacles``."""
        src = self._source
        if len(obstacles) == len(src) and all(a is b for a, b in zip(obstacles, src)):
            return False
        self.set_obstacles(obstacles)
        return True

    def _evaluate(self, q: NDArray[np.float64]) -> None:
        guard_evaluate(q, *self._chain, self._tool_joint, self._tool_local, *self._shapes, self.evaluate,
                       self._work, self._clear)  # fmt: skip
        self._q = q.copy()

    def admit(
        self, q: ArrayLike, qdot: ArrayLike, span: float | None = None
    ) -> tuple[NDArray[np.float64], float]:
        """(q_next (rad), scale): q + scale qdot span with the largest scale in {1, 1/2, ...} whose
        straight joint motion keeps the tool point out of every obstacle (scale 0: stay at q).
        ``span`` (s) defaults to dt (several cycles at once after a missed deadline)."""
        q_arr = np.asarray(q, dtype=float)
        qd = np.asarray(qdot, dtype=float)
        dt = self.dt if span is None else float(span)
        if not self._ids:
            return q_arr + qd * dt, 1.0
        if self._q is None or not np.array_equal(q_arr, self._q):
            self._evaluate(q_arr)
        out = np.empty_like(q_arr)
        scale = guard_step(q_arr, qd, dt, self.max_halvings, *self._chain, self._tool_joint, self._tool_local,
                           self._rho, *self._shapes, self._clear, self.evaluate, self._work, out)  # fmt: skip
        self._q = out.copy()
        if scale < 1.0:
            self.refused += scale == 0.0
            self.halved += scale > 0.0
        return out, scale

    @property
    def clearance(self) -> float:
        """Least certified tool clearance (m) at the configuration last returned (inf if none)."""
        return float(np.min(self._clear)) if len(self._clear) and self._q is not None else math.inf

    @property
    def obstacle(self) -> str | None:
        """The obstacle holding :attr:`clearance`."""
        if not len(self._clear) or self._q is None:
            return None
        return self._ids[int(np.argmin(self._clear))]
