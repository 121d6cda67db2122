"""Compiled hot loop of the generator: the equations of ``motion.avoidance`` and the barrier-safe
semi-implicit Euler integrator, in numba so that one 1 kHz control step costs microseconds.

Data layout (K obstacles in R^n), packed so a call unboxes few arguments:

- ``state`` (4, n): position p, velocity v, current target pT, avoidance signal u at p (cached
  between calls; ``refresh`` recomputes it after any event).
- ``C`` (K, n) centres, ``A`` (K, n) semi-axes, ``R`` (K, n, n) rotations (obstacle to world).
- ``par`` (K, 8): columns ``PAR_*`` below (exponent, gain, eta, gT, rho, fade weight, clearance at
  deactivation, active flag).
- ``cfg`` (7,): alpha, beta, dt, deactivation mode (0 off, 1 rule, 2 fade), fade rate (1/s),
  re-activation clearance, maximum halvings of a cycle.
- ``counters`` (4,) int64: rejected sub-steps, refused steps, deactivations, re-activations.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

PAR_M, PAR_GAIN, PAR_ETA, PAR_GT, PAR_RHO, PAR_W, PAR_GAP_OFF, PAR_ACTIVE = range(8)
CFG_SIZE = 7
_TINY = 1e-12


@njit(cache=True, inline="always")
def _powers(s, m2):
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
            hj, gj = _powers(sj, m2)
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
def refresh(state, C, A, R, par):
    """Recompute the cached signal state[3] at the current position; returns admissibility."""
    K, n = C.shape
    geo = np.empty((K, 3))
    offset = np.empty((K, n))
    normal = np.empty((K, n))
    ok = evaluate(state[0], C, A, R, par, geo, offset, normal)
    if ok:
        _signal(state[3], par, geo, offset, normal)
    return ok


@njit(cache=True)
def _events(state, C, par, cfg, geo, offset, normal, min_level, counters):
    """After an accepted cycle: minimum levels, deactivation of obstacles left behind (the
    paper's rule, or a fade while it holds) and re-activation of inactive obstacles approached
    closer than the re-activation clearance and than half their clearance at deactivation
    (hysteresis, so an obstacle passed closely does not flicker on and off)."""
    K, n = C.shape
    p, v, target = state[0], state[1], state[2]
    mode = cfg[3]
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
            rule = ndotv > 0.0 and dist_t < math.sqrt(ds)
            if mode == 1.0:
                if rule:
                    par[i, PAR_ACTIVE] = 0.0
                    par[i, PAR_GAP_OFF] = g
                    counters[2] += 1
                    changed = True
            elif rule:
                par[i, PAR_W] *= math.exp(-cfg[4] * cfg[2])
                changed = True
                if par[i, PAR_W] < 1e-3:
                    par[i, PAR_ACTIVE] = 0.0
                    par[i, PAR_W] = 1.0
                    par[i, PAR_GAP_OFF] = g
                    counters[2] += 1
            elif par[i, PAR_W] != 1.0:
                par[i, PAR_W] = 1.0
                changed = True
        elif g < cfg[5] and g < 0.5 * par[i, PAR_GAP_OFF] and ndotv < 0.0:
            par[i, PAR_ACTIVE] = 1.0
            par[i, PAR_W] = 1.0
            par[i, PAR_RHO] = max(g, par[i, PAR_GT]) + par[i, PAR_ETA]
            counters[3] += 1
            changed = True
    return changed


@njit(cache=True)
def advance(state, C, A, R, par, cfg, n_steps, out_p, out_v, min_level, counters):
    """Advance (p, v) = state[0], state[1] by ``n_steps`` cycles of dt, in place.

    out_p/out_v (>= n_steps rows, n) receive the state after each cycle when they have n_steps
    rows, else only the last; min_level (K,) is lowered to the minimum h^(1/(2m)) seen.
    """
    K, n = C.shape
    alpha, beta, dt, max_halvings = cfg[0], cfg[1], cfg[2], cfg[6]
    geo = np.empty((K, 3))
    offset = np.empty((K, n))
    normal = np.empty((K, n))
    pn = np.empty(n)
    vn = np.empty(n)
    p, v, target, u = state[0], state[1], state[2], state[3]
    every = out_p.shape[0] >= n_steps
    for step in range(n_steps):
        remaining = dt
        sub = dt
        halvings = 0
        while remaining > 1e-15:
            if sub > remaining:
                sub = remaining
            for j in range(n):
                vn[j] = v[j] + sub * (-alpha * v[j] - beta * (p[j] - target[j]) + u[j])
                pn[j] = p[j] + sub * vn[j]
            # Safety: a position is accepted only if it is strictly admissible. The admissible
            # set is open and the field smooth around the current (admissible) position, so a
            # small enough sub-step is always accepted; the last resort keeps p and zeroes v.
            if evaluate(pn, C, A, R, par, geo, offset, normal):
                for j in range(n):
                    p[j] = pn[j]
                    v[j] = vn[j]
                remaining -= sub
                if halvings > 0:
                    halvings -= 1
                    sub *= 2.0
                # the signal at the new position, for the next sub-step or cycle
                _signal(u, par, geo, offset, normal)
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
