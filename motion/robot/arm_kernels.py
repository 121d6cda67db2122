"""Compiled per-cycle kernels of the whole-arm controller (:mod:`motion.robot.whole_arm` has the
maths and the guarantee): pair bounds, link barrier terms, the small QP, and the acceptance check.

Pairs (capsule c, obstacle k) are flattened ``p = c * K + k``. Per pair the controller keeps

- ``lb`` (P,): a certified lower bound (m) of the clearance at the current configuration; *exact*
  (``exact[p] = 1``) when the clearance search ran there, with its witness ``normal`` (P, 3) (world
  frame) and segment parameter ``tpar`` (P,); otherwise the bound carried from the last exact value
  minus the motion bound since (or the bounding-sphere bound), always below the true clearance;
- ``active`` (P,) and ``rho`` (P,): the PPC barrier state (activation flag, band upper bound);
- ``mask`` (P,): whether obstacle k counts for the links at all (present, not a keep-out region).

The tool point is accepted in the same halving loop (:mod:`motion.robot.acceptance`), against its
own obstacle set (keep-out regions included) and without the links' margin.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from motion.robot.acceptance import point_admits, point_bounds, tool_point
from motion.robot.chain import capsule_ends, joint_frames, point_jacobian, world_axes
from motion.robot.clearance import pair_witness, sphere_bound

# cfg layout (float64 array) shared by the kernels
CFG_GSTAR, CFG_ETA, CFG_GAIN, CFG_RATE, CFG_MARGIN, CFG_EVAL, CFG_MAXREP, CFG_TOOL_ZONE = range(8)
CFG_SIZE = 8
APPROACH = 5.0  # the final approach, in tool zones (link_terms)


@numba.njit(cache=True)
def evaluate_pairs(
    seg, radii, centers, rotations, semi_axes, exponents, reach, lb, exact, normal, tpar, mask, threshold
):  # pragma: no cover - numba
    """Refresh every counted pair at the configuration of ``seg``: exact clearance (with witness)
    where neither ``lb`` nor the bounding-sphere bound exceeds ``threshold``, else the larger bound.
    Returns the index of the least bound (-1 if no pair counts)."""
    n_obs = centers.shape[0]
    best = np.inf
    arg = -1
    wn = np.empty(3)
    for c in range(seg.shape[0]):
        for k in range(n_obs):
            p = c * n_obs + k
            if mask[p] == 0:
                continue
            bound = max(lb[p], sphere_bound(seg, radii, c, centers[k], reach[k]))
            if bound > threshold:
                lb[p] = bound
                exact[p] = 0
            else:
                g, t = pair_witness(seg, radii, centers, rotations, semi_axes, exponents, c, k, wn)
                lb[p] = g
                exact[p] = 1
                tpar[p] = t
                normal[p, 0], normal[p, 1], normal[p, 2] = wn[0], wn[1], wn[2]
            if lb[p] < best:
                best = lb[p]
                arg = p
    return arg


@numba.njit(cache=True)
def near_tool(seg, radii, c, tool, zone):  # pragma: no cover - numba
    """Factor in [0, 1] on capsule c's margin and repulsion: 0 while the capsule's surface is
    within ``zone`` (m) of ``tool`` (3,), rising linearly to 1 at 2 zone (a capsule whose distance
    changes with q sees no jump in its constraint); 1 when zone <= 0."""
    if zone <= 0.0:
        return 1.0
    dd, wa, num = 0.0, 0.0, 0.0
    for r in range(3):
        e = seg[c, 1, r] - seg[c, 0, r]
        dd += e * e
        num += (tool[r] - seg[c, 0, r]) * e
    t = min(max(num / dd, 0.0), 1.0) if dd > 1e-18 else 0.0
    for r in range(3):
        x = seg[c, 0, r] + t * (seg[c, 1, r] - seg[c, 0, r]) - tool[r]
        wa += x * x
    return min(max((math.sqrt(wa) - radii[c]) / zone - 1.0, 0.0), 1.0)


@numba.njit(cache=True)  # long: one compiled pass over the capsule-obstacle pairs
def link_terms(
    seg,
    cap_joints,
    ancestors,
    work,
    zaxes,
    n_obs,
    lb,
    exact,
    normal,
    tpar,
    mask,
    active,
    rho,
    cfg,
    radii,
    tool,
    target,
    rows,
    b,
    z,
):  # pragma: no cover - numba
    """Barrier bookkeeping and the link terms at the current configuration (long: one pass over the
    pairs does activation, the constraint rows and the repulsion, to stay within the cycle budget).

    For each exactly evaluated pair within ``CFG_EVAL``: a = n^T J_x (the gradient of the certified
    bound, x the witness point); constraint row ``a qdot >= -rate (g - margin s_c)``; and, while the
    pair is active and g < g*, the one-sided PPC repulsion ``z += -s_c gain xi dT/deps a`` (norm
    capped); s_c = :func:`near_tool` of the distance (m) from the tool point ``tool`` (3,) to
    capsule c's surface (``radii``) now: a capsule next to the tool point may come as near a
    surface as the tool itself (ArmOptions.tool_zone), only on the final approach (the tool
    within APPROACH tool zones of ``target``): elsewhere a capsule pressed to zero clearance
    leaves the acceptance check no room and the arm sticks to the surface.
    Activation: a pair approached below g* is (re-)activated with rho = max(g, g*) + eta; an active
    pair beyond its band (g >= rho) is deactivated (left behind). Returns the number of rows."""
    n = z.shape[0]
    jx = np.empty((3, n))
    x = np.empty(3)
    gstar, eta = cfg[CFG_GSTAR], cfg[CFG_ETA]
    m = 0
    # the final approach: the tool within APPROACH tool zones of its target
    left = 0.0
    for r in range(3):
        left += (tool[r] - target[r]) ** 2
    approach = math.sqrt(left) < APPROACH * cfg[CFG_TOOL_ZONE]
    for p in range(lb.shape[0]):
        if mask[p] == 0:
            continue
        g = lb[p]
        if active[p] > 0.5:
            if g >= rho[p]:
                active[p] = 0.0
        elif g < gstar:
            active[p] = 1.0
            rho[p] = max(g, gstar) + eta
        if exact[p] == 0 or g > cfg[CFG_EVAL]:
            continue
        c = p // n_obs
        t = tpar[p]
        for r in range(3):
            x[r] = seg[c, 0, r] + t * (seg[c, 1, r] - seg[c, 0, r])
        point_jacobian(x, cap_joints[c], ancestors, work, zaxes, jx)
        for j in range(n):
            rows[m, j] = normal[p, 0] * jx[0, j] + normal[p, 1] * jx[1, j] + normal[p, 2] * jx[2, j]
        near = near_tool(seg, radii, c, tool, cfg[CFG_TOOL_ZONE]) if approach else 1.0
        b[m] = -cfg[CFG_RATE] * (g - cfg[CFG_MARGIN] * near)
        if active[p] > 0.5 and g < gstar:
            eps = g - gstar
            upper = rho[p] - gstar
            gg = max(g, 1e-6)
            xi = math.log((gg / gstar) / (1.0 - eps / upper))
            dxi = 1.0 / gg + 1.0 / (upper - eps)
            coef = -cfg[CFG_GAIN] * near * xi * dxi
            for j in range(n):
                z[j] += coef * rows[m, j]
        m += 1
        if m >= rows.shape[0]:
            break
    zn = 0.0
    for j in range(n):
        zn += z[j] * z[j]
    zn = math.sqrt(zn)
    if zn > cfg[CFG_MAXREP]:
        for j in range(n):
            z[j] *= cfg[CFG_MAXREP] / zn
    return m


@numba.njit(cache=True)
def _solve_chol(low, rhs, out):  # pragma: no cover - numba
    n = low.shape[0]
    for i in range(n):
        s = rhs[i]
        for k in range(i):
            s -= low[i, k] * out[k]
        out[i] = s / low[i, i]
    for i in range(n - 1, -1, -1):
        s = out[i]
        for k in range(i + 1, n):
            s -= low[k, i] * out[k]
        out[i] = s / low[i, i]


@numba.njit(cache=True)
def project_qp(task_jac, mu, rows, b, m, qdot, iterations):  # pragma: no cover - numba
    """qdot <- argmin (x - qdot)^T H (x - qdot) subject to rows[:m] x >= b[:m], with the metric
    H = J^T J + mu I (J: the tool task's rows): the constraints are kept first, and the tool task
    is given up as little as possible (moving along the task's null space costs only mu).
    Hildreth's dual coordinate ascent; returns the largest constraint violation left (m/s)."""
    n = qdot.shape[0]
    h = np.empty((n, n))
    for i in range(n):
        for k in range(i, n):
            s = 0.0
            for r in range(task_jac.shape[0]):
                s += task_jac[r, i] * task_jac[r, k]
            h[i, k] = s
            h[k, i] = s
        h[i, i] += mu
    low = np.zeros((n, n))
    for i in range(n):
        for j in range(i + 1):
            s = h[i, j]
            for k in range(j):
                s -= low[i, k] * low[j, k]
            low[i, j] = math.sqrt(max(s, 1e-300)) if i == j else s / low[j, j]
    w = np.empty((m, n))
    for i in range(m):
        _solve_chol(low, rows[i], w[i])
    gram = np.empty((m, m))
    slack = np.empty(m)
    for i in range(m):
        for j in range(m):
            s = 0.0
            for k in range(n):
                s += rows[i, k] * w[j, k]
            gram[i, j] = s
        s = 0.0
        for k in range(n):
            s += rows[i, k] * qdot[k]
        slack[i] = s
    lam = np.zeros(m)
    for _ in range(iterations):
        change = 0.0
        for i in range(m):
            if gram[i, i] <= 1e-14:
                continue
            new = max(0.0, lam[i] + (b[i] - slack[i]) / gram[i, i])
            d = new - lam[i]
            if d != 0.0:
                lam[i] = new
                for j in range(m):
                    slack[j] += gram[j, i] * d
                change = max(change, abs(d) * gram[i, i])
        if change < 1e-9:
            break
    for i in range(m):
        if lam[i] != 0.0:
            for k in range(n):
                qdot[k] += w[i, k] * lam[i]
    worst = 0.0
    for i in range(m):
        worst = max(worst, b[i] - slack[i])
    return worst


@numba.njit(cache=True)  # long: the acceptance loop (halvings x pairs) compiled as one kernel
def accept(
    q,
    qdot,
    dt,
    max_halvings,
    parents,
    placements,
    axes,
    cap_joints,
    cap_local,
    radii,
    speed_bound,
    centers,
    rotations,
    semi_axes,
    exponents,
    reach,
    lb,
    exact,
    normal,
    tpar,
    mask,
    threshold,
    work,
    zaxes,
    seg,
    tool_joint,
    tool_local,
    tool_rho,
    t_centers,
    t_rotations,
    t_semi_axes,
    t_exponents,
    t_reach,
    tool_clear,
    tool_threshold,
):  # pragma: no cover - numba
    """Move q by qdot dt if every counted pair keeps a certified clearance above zero over the whole
    cycle, and the tool point stays out of every tool obstacle (``t_*``; its bounds ``tool_clear``
    (K_t,) at q, see :mod:`motion.robot.acceptance`); otherwise halve the motion (up to
    ``max_halvings`` times), else stay. Updates q, the pair state, ``tool_clear``, the joint frames
    ``work``/``zaxes`` and segments ``seg`` to the accepted configuration.

    A cycle from q to q' = q + dq is accepted when, for every pair (c, k) with D_c = speed_bound[c]
    . |dq| (no point of capsule c moves farther than D_c on the straight joint-space segment):
    exact pairs: g(q') - D_c > 0 (or, for a pair already at g(q) <= 0, g(q') - D_c > g(q): it only
    gets out); other pairs: lb(q) - D_c > threshold > 0. Every configuration between q and q' is then
    within D_c of q' or q for that capsule, so its clearance is above zero too.
    Returns the fraction of qdot applied (0: stayed)."""
    n = q.shape[0]
    n_pairs = lb.shape[0]
    n_obs = centers.shape[0]
    q_new = np.empty(n)
    dq = np.empty(n)
    lb_try = np.empty(n_pairs)
    ex_try = np.empty(n_pairs, dtype=np.int64)
    nrm_try = np.empty((n_pairs, 3))
    t_try = np.empty(n_pairs)
    motion = np.empty(cap_joints.shape[0])
    x = np.empty(3)
    point_seg = np.empty((1, 2, 3))
    point_radius = np.zeros(1)
    tool_try = np.empty(t_centers.shape[0])
    scale = 1.0
    for _ in range(max_halvings + 1):
        tool_motion = 0.0
        for j in range(n):
            dq[j] = scale * qdot[j] * dt
            q_new[j] = q[j] + dq[j]
            tool_motion += tool_rho[j] * abs(dq[j])
        joint_frames(parents, placements, axes, q_new, work)
        if t_centers.shape[0] > 0:  # the tool first: one point, cheaper than the links
            tool_point(work, tool_joint, tool_local, x)
            point_bounds(x, t_centers, t_rotations, t_semi_axes, t_exponents, t_reach, tool_clear, tool_motion,
                         tool_threshold, point_seg, point_radius, tool_try)  # fmt: skip
            if not point_admits(tool_clear, tool_try, tool_motion):
                scale *= 0.5
                continue
        for c in range(cap_joints.shape[0]):
            s = 0.0
            for j in range(n):
                s += speed_bound[c, j] * abs(dq[j])
            motion[c] = s
        for p in range(n_pairs):
            lb_try[p] = lb[p] - motion[p // n_obs]
        capsule_ends(work, cap_joints, cap_local, seg)
        evaluate_pairs(
            seg,
            radii,
            centers,
            rotations,
            semi_axes,
            exponents,
            reach,
            lb_try,
            ex_try,
            nrm_try,
            t_try,
            mask,
            threshold,
        )
        ok = True
        for p in range(n_pairs):
            if mask[p] == 0:
                continue
            d = motion[p // n_obs]
            if ex_try[p] == 1:
                worst = lb_try[p] - d
                if not (worst > 0.0 or (lb[p] <= 0.0 and worst > lb[p])):
                    ok = False
                    break
            elif not lb_try[p] > 0.0:
                ok = False
                break
        if ok:
            for j in range(n):
                q[j] = q_new[j]
            for i in range(tool_try.shape[0]):
                tool_clear[i] = tool_try[i]
            for p in range(n_pairs):
                lb[p] = lb_try[p]
                exact[p] = ex_try[p]
                tpar[p] = t_try[p]
                for r in range(3):
                    normal[p, r] = nrm_try[p, r]
            world_axes(work, axes, zaxes)
            return scale
        scale *= 0.5
    joint_frames(parents, placements, axes, q, work)
    capsule_ends(work, cap_joints, cap_local, seg)
    world_axes(work, axes, zaxes)
    return 0.0


def limit_rows(
    q: np.ndarray, lower: np.ndarray, upper: np.ndarray, dt: float, rows: np.ndarray, b: np.ndarray, m: int
) -> int:
    """Append qp rows (``rows[m:]``, ``b[m:]``) keeping the joints within 0.1 rad of a limit inside
    their ranges (rad, s); returns the new row count (at most MAX_ROWS rows)."""
    for j in np.flatnonzero((q - lower < 0.1) | (upper - q < 0.1)):
        for sign, bound in ((1.0, (lower[j] - q[j]) / dt), (-1.0, (q[j] - upper[j]) / dt)):
            if m < rows.shape[0]:
                rows[m] = 0.0
                rows[m, j] = sign
                b[m] = bound
                m += 1
    return m
