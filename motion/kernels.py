"""Compiled hot loop of the generator: the equations of ``motion.avoidance`` and the barrier-safe
semi-implicit Euler integrator, in numba so that one 1 kHz control step costs microseconds.

Data layout (K obstacles in R^n), packed so a call unboxes few arguments:

- ``state`` (4, n): position p, velocity v, current target pT, avoidance signal u at p (cached
  between calls; ``refresh`` recomputes it after any event).
- ``C`` (K, n) centres, ``A`` (K, n) semi-axes, ``R`` (K, n, n) rotations (obstacle to world).
- ``par`` (K, 8): columns ``PAR_*`` below (exponent, gain, eta, gT, rho, fade weight, clearance at
  deactivation (inactive; kept on re-activation, the rule then waits for the point to be back out
  at min(it, the re-activation clearance); 0 after an event),
  active flag).
- ``here`` (K, n + 2): columns ``HERE_*``: per obstacle at p, the level L = h^(1/2m),
  a_max gap |grad L|^2 (the braking limit, squared and scaled so that no root is needed) and
  grad L (n columns); cached like u, for the segment certificate and the speed envelope.
- ``cfg`` (CFG_SIZE,): entries ``CFG_*`` below, built by :func:`config`.
- ``counters`` (4,) int64: rejected sub-steps, refused steps, deactivations, re-activations.

Why no accepted segment enters an obstacle (whatever dt and speed). The level
L(p) = h^(1/2m) = |A^-1 R^T (p - c)|_2m is a norm of an affine function of p (2m >= 1), hence
convex along any segment p0 + t (p1 - p0), t in [0, 1]. A convex function lies above its tangent
lines, so with a = L(p0), b = L(p1) and the slopes ga, gb of L along the segment at its ends,

    min_t L >= max(a + ga t*, b + gb (t* - 1)),  t* = clip((b - gb - a) / (ga - gb), 0, 1)

(and min_t L = min(a, b) when ga >= 0 or gb <= 0). A sub-step is accepted only when this bound
exceeds 1 for every obstacle (active or not), both for the sub-step's segment and for the chord
from the cycle's start (the segment a caller sees between two cycles), and the end state is
admissible; otherwise it is halved. As the sub-step shrinks the bound tends to L(p0) > 1, so a small enough sub-step always
passes; a tangent chord at clearance g of a sphere of radius r passes for steps up to ~2 sqrt(g r).

Bounds that keep the motion trackable (``cfg``): the acceleration is scaled to at most a_max, the
speed to at most v_max, and the closing speed towards each obstacle (along its outward level
gradient) to at most sqrt(a_max gap): braking at a_max / 2 follows that envelope down to the
surface, so the motion never needs the unbounded deceleration of a stiff barrier at speed. These
shape the motion only; the guarantee above does not depend on them.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

PAR_M, PAR_GAIN, PAR_ETA, PAR_GT, PAR_RHO, PAR_W, PAR_GAP_OFF, PAR_ACTIVE = range(8)
PAR_SIZE = 8
(
    CFG_ALPHA,  # damping, 1/s
    CFG_BETA,  # stiffness, 1/s^2
    CFG_DT,  # control cycle, s
    CFG_MODE,  # deactivation: 0 off, 1 the paper's rule, 2 fade
    CFG_FADE_RATE,  # 1/s
    CFG_REACTIVATE_GAP,  # clearance under which an inactive obstacle comes back, space units
    CFG_MAX_HALVINGS,  # subdivisions of a cycle before the step is refused
    CFG_MAX_SPEED,  # space units / s
    CFG_MAX_ACCEL,  # space units / s^2
) = range(9)
CFG_SIZE = 9
HERE_LEVEL, HERE_LIM2, HERE_GRAD = range(3)  # HERE_GRAD: first of n columns
_TINY = 1e-12


def config(
    alpha: float,
    beta: float,
    dt: float,
    mode: int,
    fade_rate: float,
    reactivate_gap: float,
    max_halvings: int,
    max_speed: float,
    max_accel: float,
) -> np.ndarray:
    """The ``cfg`` array with every entry at its named index."""
    cfg = np.empty(CFG_SIZE)
    cfg[CFG_ALPHA], cfg[CFG_BETA], cfg[CFG_DT], cfg[CFG_MODE] = alpha, beta, dt, mode
    cfg[CFG_FADE_RATE], cfg[CFG_REACTIVATE_GAP], cfg[CFG_MAX_HALVINGS] = (
        fade_rate,
        reactivate_gap,
        max_halvings,
    )
    cfg[CFG_MAX_SPEED], cfg[CFG_MAX_ACCEL] = max_speed, max_accel
    return cfg


@njit(cache=True, inline="always")
def powers(s, m2):
    """(|s|^(2m), sign(s) |s|^(2m-1)) with fast paths for the common integer exponents."""
    a = abs(s)
    if m2 == 2.0:
        return a * a, s
    if m2 == 4.0:
        s2 = s * s
        return s2 * s2, s2 * s
    if m2 == 6.0:
        s2 = s * s
        return s2 * s2 * s2, s2 * s2 * s
    g = a ** (m2 - 1.0)
    return g * a, math.copysign(g, s)


@njit(cache=True)
def evaluate(p, C, A, R, par, geo, offset, normal):
    """Geometry of every obstacle at p into geo[:, 0..2] = (h, d, f), offset (K, n), normal (K, n).

    Returns True when p is admissible: outside every obstacle and inside the barrier set
    0 < gap < rho of every active one."""
    K, n = C.shape
    ok = True
    s = np.empty(n)
    for i in range(K):
        m2 = 2.0 * par[i, PAR_M]
        d2 = 0.0
        for j in range(n):
            offset[i, j] = p[j] - C[i, j]
            d2 += offset[i, j] * offset[i, j]
        h = 0.0
        for j in range(n):
            acc = 0.0
            for k in range(n):
                acc += R[i, k, j] * offset[i, k]
            sj = acc / A[i, j]
            hj, gj = powers(sj, m2)
            h += hj
            s[j] = gj / A[i, j]
        for k in range(n):
            acc = 0.0
            for j in range(n):
                acc += R[i, k, j] * s[j]
            normal[i, k] = acc
        d = math.sqrt(d2)
        if m2 == 2.0:
            f = 1.0 / math.sqrt(h) if h > 0.0 else math.inf
        else:
            f = h ** (-1.0 / m2) if h > 0.0 else math.inf
        geo[i, 0], geo[i, 1], geo[i, 2] = h, d, f
        if not (h > 1.0 + _TINY):
            ok = False
        elif par[i, PAR_ACTIVE] > 0.5:
            g = d - f * d
            if not (g > _TINY and par[i, PAR_RHO] - g > _TINY):
                ok = False
    return ok


@njit(cache=True)
def _signal(u, par, geo, offset, normal):
    """u = sum over active obstacles of -kh w xi dT/deps lambda (eq. 23, 28), from evaluate's output."""
    K, n = offset.shape
    for j in range(n):
        u[j] = 0.0
    for i in range(K):
        if par[i, PAR_ACTIVE] < 0.5:
            continue
        h, d, f = geo[i, 0], geo[i, 1], geo[i, 2]
        gt = par[i, PAR_GT]
        upper = par[i, PAR_RHO] - gt
        eps = d - f * d - gt
        xi = math.log((1.0 + eps / gt) / (1.0 - eps / upper))
        dxi = 1.0 / (gt + eps) + 1.0 / (upper - eps)
        coef = -par[i, PAR_GAIN] * par[i, PAR_W] * xi * dxi
        w1 = (1.0 - f) / d
        w2 = f * d / h
        for j in range(n):
            u[j] += coef * (w1 * offset[i, j] + w2 * normal[i, j])


@njit(cache=True)
def _fill_here(here, geo, normal, max_accel):
    """The per-obstacle cache at the point evaluate() just saw (see the module doc's layout)."""
    K, n = normal.shape
    for i in range(K):
        h, d, f = geo[i, 0], geo[i, 1], geo[i, 2]
        # grad L = grad h^(1/2m) = normal / (f h), normal = (1/2m) grad h
        scale = 1.0 / (f * h) if h > 0.0 else 0.0
        g2 = 0.0
        for j in range(n):
            g = normal[i, j] * scale
            here[i, HERE_GRAD + j] = g
            g2 += g * g
        here[i, HERE_LEVEL] = 1.0 / f if f > 0.0 else math.inf
        here[i, HERE_LIM2] = max_accel * max(d - f * d, 0.0) * g2


@njit(cache=True)
def refresh(state, C, A, R, par, here, max_accel):
    """Recompute the cached signal state[3] and ``here`` at the current position; returns
    admissibility."""
    K, n = C.shape
    geo = np.empty((K, 3))
    offset = np.empty((K, n))
    normal = np.empty((K, n))
    ok = evaluate(state[0], C, A, R, par, geo, offset, normal)
    _fill_here(here, geo, normal, max_accel)
    if ok:
        _signal(state[3], par, geo, offset, normal)
    return ok


@njit(cache=True)
def _segment_clear(here, geo, normal, dp):
    """True when the segment from the cached point (``here``) to the point evaluate() just saw
    (``geo``, ``normal``), of displacement dp, stays outside every obstacle: the tangent-line
    lower bound on the convex level (module doc) exceeds 1."""
    K, n = normal.shape
    for i in range(K):
        ga = 0.0
        for j in range(n):
            ga += here[i, HERE_GRAD + j] * dp[j]
        if ga >= 0.0:
            continue  # the level grows from the start along the segment
        gb = 0.0
        for j in range(n):
            gb += normal[i, j] * dp[j]
        h, f = geo[i, 0], geo[i, 2]
        gb /= f * h
        if gb <= 0.0:
            continue  # the level falls all the way to the end point, which evaluate() admitted
        a, b = here[i, HERE_LEVEL], 1.0 / f
        t = min(max((b - gb - a) / (ga - gb), 0.0), 1.0)
        if not (max(a + ga * t, b + gb * (t - 1.0)) > 1.0 + _TINY):
            return False
    return True


@njit(cache=True)
def _bounded_velocity(vn, v, acc, here, sub, max_speed, max_accel):
    """vn = v + sub * acc with |acc| <= max_accel, |vn| <= max_speed and the closing speed towards
    each obstacle, -grad L . vn / |grad L|, at most its braking limit sqrt(max_accel gap)."""
    K = here.shape[0]
    n = v.shape[0]
    a2 = 0.0
    for j in range(n):
        a2 += acc[j] * acc[j]
    ka = max_accel / math.sqrt(a2) if a2 > max_accel * max_accel else 1.0
    v2 = 0.0
    for j in range(n):
        vn[j] = v[j] + sub * ka * acc[j]
        v2 += vn[j] * vn[j]
    if v2 > max_speed * max_speed:
        kv = max_speed / math.sqrt(v2)
        for j in range(n):
            vn[j] *= kv
    for i in range(K):
        dv = 0.0
        for j in range(n):
            dv += here[i, HERE_GRAD + j] * vn[j]
        # closing speed c = -dv / |g| over the limit sqrt(lim2) / |g|: remove the excess along g
        if dv < 0.0 and dv * dv > here[i, HERE_LIM2]:
            g2 = 0.0
            for j in range(n):
                g2 += here[i, HERE_GRAD + j] * here[i, HERE_GRAD + j]
            k = (-dv - math.sqrt(here[i, HERE_LIM2])) / g2
            for j in range(n):
                vn[j] += k * here[i, HERE_GRAD + j]


@njit(cache=True)
def _events(state, C, par, cfg, geo, offset, normal, min_level, counters):
    """After an accepted cycle: minimum levels, deactivation of obstacles left behind (the
    paper's rule, or a fade while it holds) and re-activation of inactive obstacles approached
    closer than the re-activation clearance and than half their clearance at deactivation
    (hysteresis, so an obstacle passed closely does not flicker on and off). A re-activated
    obstacle keeps that clearance in PAR_GAP_OFF and the rule may deactivate it again only once
    the point is back out at it (or at the re-activation clearance, if smaller): otherwise, with a bounded acceleration the barrier turns the
    velocity outward only just, the rule fires at once at about the same clearance, and each
    flicker halves it until the point rests on the surface of an inactive obstacle."""
    K, n = C.shape
    p, v, target = state[0], state[1], state[2]
    mode = cfg[CFG_MODE]
    dist_t = 0.0
    for j in range(n):
        dist_t += (p[j] - target[j]) ** 2
    dist_t = math.sqrt(dist_t)
    changed = False
    for i in range(K):
        _h, d, f = geo[i, 0], geo[i, 1], geo[i, 2]
        level = 1.0 / f
        if level < min_level[i]:
            min_level[i] = level
        ndotv = 0.0
        for j in range(n):
            ndotv += normal[i, j] * v[j]
        g = d - f * d
        if par[i, PAR_ACTIVE] > 0.5:
            if mode == 0.0:
                continue
            ds = 0.0  # |f (p - c) + c - pT|: target to the surface point on the ray
            for j in range(n):
                ds += (f * offset[i, j] + C[i, j] - target[j]) ** 2
            rule = (
                ndotv > 0.0
                and dist_t < math.sqrt(ds)
                and g >= min(par[i, PAR_GAP_OFF], cfg[CFG_REACTIVATE_GAP])
            )
            if mode == 1.0:
                if rule:
                    par[i, PAR_ACTIVE] = 0.0
                    par[i, PAR_GAP_OFF] = g
                    counters[2] += 1
                    changed = True
            elif rule:
                par[i, PAR_W] *= math.exp(-cfg[CFG_FADE_RATE] * cfg[CFG_DT])
                changed = True
                if par[i, PAR_W] < 1e-3:
                    par[i, PAR_ACTIVE] = 0.0
                    par[i, PAR_W] = 1.0
                    par[i, PAR_GAP_OFF] = g
                    counters[2] += 1
            elif par[i, PAR_W] != 1.0:
                par[i, PAR_W] = 1.0
                changed = True
        elif g < cfg[CFG_REACTIVATE_GAP] and g < 0.5 * par[i, PAR_GAP_OFF] and ndotv < 0.0:
            par[i, PAR_ACTIVE] = 1.0
            par[i, PAR_W] = 1.0
            par[i, PAR_RHO] = max(g, par[i, PAR_GT]) + par[i, PAR_ETA]
            counters[3] += 1
            changed = True
    return changed


@njit(cache=True)
def advance(
    state, C, A, R, par, here, cfg, n_steps, out_p, out_v, min_level, counters
):  # long: one compiled loop
    """Advance (p, v) = state[0], state[1] by ``n_steps`` cycles of dt, in place.

    out_p/out_v (>= n_steps rows, n) receive the state after each cycle when they have n_steps
    rows, else only the last; min_level (K,) is lowered to the minimum h^(1/(2m)) seen.
    """
    K, n = C.shape
    alpha, beta, dt = cfg[CFG_ALPHA], cfg[CFG_BETA], cfg[CFG_DT]
    max_halvings, max_speed, max_accel = cfg[CFG_MAX_HALVINGS], cfg[CFG_MAX_SPEED], cfg[CFG_MAX_ACCEL]
    geo = np.empty((K, 3))
    offset = np.empty((K, n))
    normal = np.empty((K, n))
    work = np.empty((6, n))  # one allocation for the vectors below (a call costs microseconds)
    pn, vn, acc, dp, chord, p0 = work[0], work[1], work[2], work[3], work[4], work[5]
    here0 = here  # ``here`` at the cycle's start, copied only when a cycle takes several sub-steps
    p, v, target, u = state[0], state[1], state[2], state[3]
    every = out_p.shape[0] >= n_steps
    for step in range(n_steps):
        remaining = dt
        sub = dt
        halvings = 0
        moved = False  # p has left the cycle's start p0 (then the chord p0 -> pn is checked too)
        saved = False
        for j in range(n):
            p0[j] = p[j]
        for j in range(n):
            acc[j] = -alpha * v[j] - beta * (p[j] - target[j]) + u[j]
        while remaining > 1e-15:
            if sub > remaining:
                sub = remaining
            _bounded_velocity(vn, v, acc, here, sub, max_speed, max_accel)
            for j in range(n):
                dp[j] = sub * vn[j]
                pn[j] = p[j] + dp[j]
                chord[j] = pn[j] - p0[j]
            # Safety: a sub-step is accepted only if its end state is strictly admissible and its
            # segment and the cycle's chord are certified outside every obstacle (module doc); a
            # small enough sub-step always is, the last resort keeps p and zeroes v.
            if (
                evaluate(pn, C, A, R, par, geo, offset, normal)
                and _segment_clear(here, geo, normal, dp)
                and (not moved or _segment_clear(here0, geo, normal, chord))
            ):
                moved = True
                for j in range(n):
                    p[j] = pn[j]
                    v[j] = vn[j]
                remaining -= sub
                if remaining > 1e-15 and not saved:
                    here0 = here.copy()
                    saved = True
                if halvings > 0:
                    halvings -= 1
                    sub *= 2.0
                # the signal and cache at the new position, for the next sub-step or cycle
                _signal(u, par, geo, offset, normal)
                _fill_here(here, geo, normal, max_accel)
                for j in range(n):
                    acc[j] = -alpha * v[j] - beta * (p[j] - target[j]) + u[j]
            elif halvings < max_halvings:
                counters[0] += 1
                halvings += 1
                sub *= 0.5
            else:
                counters[1] += 1
                for j in range(n):
                    v[j] = 0.0
                remaining = 0.0
                evaluate(p, C, A, R, par, geo, offset, normal)
        if _events(state, C, par, cfg, geo, offset, normal, min_level, counters):
            _signal(u, par, geo, offset, normal)
        row = step if every else 0
        for j in range(n):
            out_p[row, j] = p[j]
            out_v[row, j] = v[j]
    return n_steps


@njit(cache=True)
def signal_at(p, C, A, R, par, u):
    """u = avoidance signal of the active obstacles at p (any p; NaN terms outside barriers)."""
    K, n = C.shape
    geo = np.empty((K, 3))
    offset = np.empty((K, n))
    normal = np.empty((K, n))
    ok = evaluate(p, C, A, R, par, geo, offset, normal)
    _signal(u, par, geo, offset, normal)
    return ok
