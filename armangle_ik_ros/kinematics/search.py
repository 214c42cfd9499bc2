"""Redundancy resolution: the normalized objective (eq. 46-47, plus a minimum-joint-change term), the global
search of the numpy reference, and the derivative-free interval search of Algorithm 1 (search="interval"),
run on every feasible arc of every problem at once.

Inside the search the objective is f(psi) = beta ||x(psi)|| + gamma ||(q(psi) - q_prev) / half_range||.
The pose term alpha ||T_d - T(psi)|| of eq. 47 is added when the arcs' optima are compared (solver.py),
not at every sample: the closed forms make T(psi) = T_d to rounding (< 1e-14) for every psi, so that
term cannot move the optimum, while it would cost a forward kinematics per sample.
"""
from __future__ import annotations

import math

import numpy as np

from .arm_angle import joints_from_coefficients
from .constants import (
    BAND_ITERS,
    BAND_SAMPLES,
    BAND_TOUCH_TOL,
    COSINE_ROWS,
    CUT_TOL_RAD,
    FD1,
    FD5,
    FN1,
    FN5,
    FULL_CIRCLE_TOL,
    LIMIT_TOL_RAD,
    NEAR_SINGULAR_SIN,
    PINCH_ITERS,
    PINCH_SKIP_RAD,
    SEAM_FLIP_TOL_RAD,
    SINGULAR_SIN,
    TANGENT_JOINTS,
    TANGENT_ROWS,
)


def normalized_joints(q, mid, half) -> np.ndarray:
    """Eq. 46: x_i = (q_i - mid_i) / half_range_i, in [-1, 1] within the limits."""
    return (q - mid) / half


_TANGENT_JOINTS = TANGENT_JOINTS


def resolve_cut(q, lo, hi, q_prev=None) -> np.ndarray:
    """A tangent-type joint at the atan2 cut (|t| = pi) whose limits allow both +pi and -pi has two joint
    values for one physical angle; take the one within the limits, or where both are, the one nearer q_prev
    (else +pi), so that the answer does not hang on the sign of a rounding error; the other value may lie
    SEAM_FLIP_TOL_RAD beyond the limit and is clamped onto it. Arrays broadcast over the last axis (7)."""
    near = _TANGENT_JOINTS & (np.abs(np.abs(q) - np.pi) < CUT_TOL_RAD)
    if not np.any(near):
        return q
    alt = q - 2.0 * np.pi * np.sign(q)
    alt_ok = (alt >= lo - SEAM_FLIP_TOL_RAD) & (alt <= hi + SEAM_FLIP_TOL_RAD)
    pick = (alt > q) if q_prev is None else (np.abs(alt - q_prev) < np.abs(q - q_prev))
    pick |= (q < lo - LIMIT_TOL_RAD) | (q > hi + LIMIT_TOL_RAD)  # this sign is outside (a window [-pi, -pi + w])
    return np.where(near & alt_ok & pick, np.minimum(np.maximum(alt, lo), hi), q)


def _objective_of(q, mid, half, beta, gamma, qp):
    x = (q - mid) / half
    f = beta * np.sqrt(np.sum(x * x, axis=-1))
    if qp is not None and gamma != 0.0:
        dx = (q - qp) / half
        f = f + gamma * np.sqrt(np.sum(dx * dx, axis=-1))
    return f


def _within(q, lo, hi):
    return np.all((q >= lo - LIMIT_TOL_RAD) & (q <= hi + LIMIT_TOL_RAD), axis=-1)


# Joint pairs of the singular fallback: (first, second, flag bit): t1 + t3 (bit 1), t5 + t7 (bit 2).
_PAIRS = ((0, 2, 1), (4, 6, 2))


def resplit_singular(q, flags, lo, hi, mid, half, beta, gamma, qp=None) -> np.ndarray:
    """Where only t1 + t3 (t5 + t7) is defined (flags bit 1 / 2), choose the split: every split of the sum
    solves the pose, so take the one with the lowest objective within the limits (split_objective_min).
    Rows (Q, 7), limits (Q, 7); returns a new array."""
    q = np.array(q, dtype=float)
    rows = np.nonzero(flags)[0]
    if len(rows):
        q[rows] = split_objective_min_rows(q[rows], flags[rows], lo[rows], hi[rows], mid, half, beta, gamma,
                                           None if qp is None else qp[rows])
    return q


def _golden_section(f_at, a, b, iters):
    """Golden-section search of f_at on [a, b] (a unimodal function there): (a, b, best inner point) after
    iters steps (none where b <= a)."""
    g = (math.sqrt(5.0) - 1.0) / 2.0
    x1, x2 = b - g * (b - a), a + g * (b - a)
    f1, f2 = f_at(x1), f_at(x2)
    for _ in range(iters if b > a else 0):
        if f1 <= f2:
            b, x2, f2 = x2, x1, f1
            x1 = b - g * (b - a)
            f1 = f_at(x1)
        else:
            a, x1, f1 = x1, x2, f2
            x2 = a + g * (b - a)
            f2 = f_at(x2)
    return a, b, (x1 if f1 <= f2 else x2)


def _golden_section_rows(f_at, a, b, iters):
    """_golden_section on arrays of brackets [a, b] (M,) at once, step for step (so the same doubles); rows with
    b <= a take no step there. f_at maps (M,) points to (M,) values. Returns the best inner points (M,)."""
    g = (math.sqrt(5.0) - 1.0) / 2.0
    where = np.where
    x1, x2 = b - g * (b - a), a + g * (b - a)
    f1, f2 = f_at(x1), f_at(x2)
    frozen = ~(b > a)
    x_frozen = where(f1 <= f2, x1, x2)
    # every row steps (a mask fewer per step, in the inner loop of the numpy search next to t2 = 0 / t6 = 0); the
    # rows that must not are put back at the end
    for _ in range(iters if not np.all(frozen) else 0):
        left = f1 <= f2   # left: b, x2, f2 = x2, x1, f1; x1 = b - g (b - a); else a, x1, f1 = x1, x2, f2; x2 = ...
        a = where(left, a, x1)
        b = where(left, x2, b)
        step = g * (b - a)
        x_new = where(left, b - step, a + step)
        f_new = f_at(x_new)
        x1, x2 = where(left, x_new, x2), where(left, x1, x_new)
        f1, f2 = where(left, f_new, f2), where(left, f1, f_new)
    return where(frozen, x_frozen, where(f1 <= f2, x1, x2))


def split_objective_min(q, flags, lo, hi, mid, half, beta, gamma, qp=None, iters=60) -> np.ndarray:
    """In place on one joint vector q (7,): split_objective_min_rows of that one row."""
    q[:] = split_objective_min_rows(q[None], np.array([flags]), lo[None], hi[None], mid, half, beta, gamma,
                                    None if qp is None else qp[None], iters)[0]
    return q


def split_objective_min_rows(q, flags, lo, hi, mid, half, beta, gamma, qp=None, iters=60) -> np.ndarray:
    """Joint vectors q (N, 7) with flags (N,), limits (N, 7), q_prev (N, 7) or None: for each flagged pair
    (t_a, t_b) with t_a + t_b = S (mod 2 pi) the split minimizing beta ||x|| + gamma ||(q - q_prev)/half||. On a
    line t_a + t_b = S + 2 pi k the objective is convex in t_a; the x term is least at the limits' middle's
    projection, the q_prev term at q_prev's, so the minimum lies between the two (clipped to the limits): golden
    section there. The fallback's own split (t3 = 0 / t5 = 0) is kept if nothing beats it. All rows and the three
    lines k = -1, 0, 1 at once (one row at a time in Python took ~10 s a solve where t2 and t6 are both next to 0:
    thousands of flagged samples); the arithmetic is the scalar loop's, so the answers are the same doubles.
    Returns a new array."""
    q = np.array(q, dtype=float)
    flags = np.asarray(flags)
    two_pi = 2.0 * math.pi
    for ia, ib, bit in _PAIRS:
        r = np.nonzero(flags & bit)[0]
        if not len(r):
            continue
        qr, lor, hir = q[r], lo[r], hi[r]
        qpr = None if qp is None else qp[r]
        f_best = np.where(_within(qr, lor, hir), _objective_of(qr, mid, half, beta, gamma, qpr), np.inf)
        total_w = (qr[:, ia] + qr[:, ib] + math.pi) % two_pi - math.pi
        wa = half[ia] ** 2 / (half[ia] ** 2 + half[ib] ** 2)
        # lines k = -1, 0, 1 as blocks of rows: (3 n,)
        total = np.concatenate([total_w + two_pi * k for k in (-1, 0, 1)])
        lo3, hi3 = np.tile(lor, (3, 1)), np.tile(hir, (3, 1))
        s_lo = np.maximum(lo3[:, ia], total - hi3[:, ib])
        s_hi = np.minimum(hi3[:, ia], total - lo3[:, ib])
        line_ok = ~(s_lo > s_hi)
        s_mid = np.minimum(np.maximum(mid[ia] + wa * (total - mid[ia] - mid[ib]), s_lo), s_hi)
        qp3 = None if qpr is None else np.tile(qpr, (3, 1))
        s_prev = s_mid if qp3 is None else np.minimum(np.maximum(qp3[:, ia] + wa * (total - qp3[:, ia] - qp3[:, ib]),
                                                                  s_lo), s_hi)
        base = np.tile(qr, (3, 1))
        # Squared normalized terms of the objective, joint-major (7, T, 3 n), T terms (x; and q - q_prev where it
        # counts), of the joints the split leaves alone computed once; each evaluation overwrites the pair's two
        # rows. The values are _objective_of's, and so is the sum: a row of 7 is summed left to right either way
        # (numpy sums fewer than 8 in order), so the doubles are the same, with far fewer numpy calls (this runs
        # ~60 times per pair per call).
        offs = [mid] if qp3 is None or gamma == 0.0 else [mid, qp3]
        offs_t = np.stack([np.broadcast_to(o, base.shape).T for o in offs], axis=1)       # (7, T, 3 n)
        weights = np.array([beta, gamma][:len(offs)])[:, None]
        d = (base.T[:, None, :] - offs_t) / half[:, None, None]
        sq = d * d
        pair = slice(ia, ib + 1, ib - ia)
        offs_p, half_p = offs_t[pair], half[pair][:, None, None]
        sp = np.empty((2, 1, len(total)))

        def f_at(s_a, total=total, sq=sq, sp=sp, offs_p=offs_p, half_p=half_p, pair=pair, weights=weights):
            sp[0, 0] = s_a
            np.subtract(total, s_a, out=sp[1, 0])
            dp = (sp - offs_p) / half_p
            np.multiply(dp, dp, out=sq[pair])
            f = np.sqrt(np.add.reduce(sq, axis=0)) * weights
            return f[0] if len(f) == 1 else f[0] + f[1]

        x_best = _golden_section_rows(f_at, np.minimum(s_mid, s_prev), np.maximum(s_mid, s_prev), iters)
        # candidates in the scalar loop's order (k = -1, 0, 1; s_mid, s_prev, x_best each): the first lowest that
        # beats f_best wins (NaN never does)
        n = len(r)
        cand_s = np.stack([s.reshape(3, n) for s in (s_mid, s_prev, x_best)], axis=1).reshape(9, n)
        cand_f = np.stack([np.where(line_ok, f_at(s), np.inf).reshape(3, n) for s in (s_mid, s_prev, x_best)],
                          axis=1).reshape(9, n)
        cand_f = np.where(np.isnan(cand_f), np.inf, cand_f)
        j = np.argmin(cand_f, axis=0)
        cols = np.arange(n)
        take = cand_f[j, cols] < f_best
        s_take = cand_s[j, cols]
        t_take = total.reshape(3, n)[j // 3, cols]
        rows_t = r[take]
        q[rows_t, ia] = s_take[take]
        q[rows_t, ib] = (t_take - s_take)[take]
    return q


def resplit_within(q, flags, lo, hi, mid, half, beta, gamma, qp, u) -> np.ndarray:
    """Next to t2 = 0 (t6 = 0), not at the fallback (flags), the split of t1 + t3 (t5 + t7) of one joint vector q
    (7,) with the lowest objective within the limits and within u / |sin t2| (|sin t6|) of q's own: the joint
    change of one step u of psi there, so that the pose moves by ~u (rounding) while the limit a pair joint binds
    at is reached between two adjacent doubles of psi. Golden section on the shift, as the kernel's
    _resplit_within. Returns a new array."""
    from .constants import NEAR_SINGULAR_SIN

    q = np.array(q, dtype=float)
    for ia, ib, bit in _PAIRS:
        sn = abs(math.sin(q[ia + 1]))
        if flags & bit or not sn < NEAR_SINGULAR_SIN or sn == 0.0:
            continue
        dmax = u / sn
        a = max(-dmax, lo[ia] - q[ia], q[ib] - hi[ib])
        b = min(dmax, hi[ia] - q[ia], q[ib] - lo[ib])
        if not a < b:
            continue
        qa0, qb0 = q[ia], q[ib]
        c = q.copy()

        def f_at(x, c=c, qa0=qa0, qb0=qb0, ia=ia, ib=ib):
            c[ia], c[ib] = qa0 + x, qb0 - x
            return float(_objective_of(c, mid, half, beta, gamma, qp))

        f_best = f_at(0.0) if _within(q, lo, hi) else math.inf
        best = 0.0
        a, b, x_best = _golden_section(f_at, a, b, 60)
        for x in (a, b, x_best):
            f = f_at(x)
            c_ok = _within(c, lo, hi)
            if c_ok and f < f_best:
                f_best, best = f, x
        q[ia], q[ib] = qa0 + best, qb0 - best
    return q


def search_objective(q, lo, hi, mid, half, beta, gamma, q_prev=None) -> np.ndarray:
    """Objective at joint vectors q (Q, M, 7); +inf where a joint leaves [lo, hi] of its problem."""
    q = resolve_cut(q, lo[:, None, :], hi[:, None, :], None if q_prev is None else q_prev[:, None, :])
    x = normalized_joints(q, mid, half)
    f = beta * np.sqrt(np.sum(x * x, axis=-1))
    if q_prev is not None and gamma != 0.0:
        dx = (q - q_prev[:, None, :]) / half
        f = f + gamma * np.sqrt(np.sum(dx * dx, axis=-1))
    inside = np.all((q >= lo[:, None, :] - LIMIT_TOL_RAD) & (q <= hi[:, None, :] + LIMIT_TOL_RAD), axis=-1)
    return np.where(inside, f, np.inf)


def interval_search(K, theta4, lambda2, lambda6, arc_lo, arc_hi, lo, hi, mid, half,
                    beta=0.5, gamma=1.0, q_prev=None, n=8, eps=1e-9, max_iter=200) -> tuple[np.ndarray, np.ndarray]:
    """Algorithm 1 on Q arcs at once. Arrays are per arc: K (Q,14,3), theta4/lambda (Q,), arc bounds (Q,),
    limits lo/hi (Q,7); mid/half (7,) of the arm; q_prev (Q,7) or None.

    Each pass samples n equally spaced arm angles on [a, b] (eq. 48), keeps the best (eq. 49) and shrinks
    to [psi_opt - h, psi_opt + h] with h = (b - a)/(n - 1) (eq. 50-51), projected onto the arc (line 16),
    until h <= eps. Returns psi_opt (Q,) and f_opt (Q,) (+inf where no sample was feasible).
    """
    if n < 3:
        raise ValueError("n must be >= 3 (Algorithm 1 partitions into n - 1 pieces)")
    a = arc_lo.copy()
    b = arc_hi.copy()
    steps = np.arange(n, dtype=float)
    psi_opt = 0.5 * (a + b)
    f_opt = np.full(a.shape, np.inf)
    active = np.ones(a.shape, dtype=bool)
    full = (arc_hi - arc_lo) >= 2.0 * np.pi - FULL_CIRCLE_TOL
    for _ in range(max_iter):
        h = (b - a) / (n - 1)
        psi = a[:, None] + h[:, None] * steps
        q = joints_from_coefficients(K, theta4, lambda2, lambda6, psi, precise=False)
        f = search_objective(q, lo, hi, mid, half, beta, gamma, q_prev)
        m = np.argmin(f, axis=1)
        idx = np.arange(len(m))
        better = active & (f[idx, m] < f_opt)
        psi_opt = np.where(better, psi[idx, m], psi_opt)
        f_opt = np.where(better, f[idx, m], f_opt)
        active &= h > eps
        if not np.any(active):
            break
        # Projection onto the arc (line 16); a full circle has no ends, so its window may cross +-pi.
        a = np.where(active, np.where(full, psi_opt - h, np.maximum(psi_opt - h, arc_lo)), a)
        b = np.where(active, np.where(full, psi_opt + h, np.minimum(psi_opt + h, arc_hi)), b)
    return psi_opt, f_opt


# ---- global search (numpy reference) ------------------------------------------------------------------
# Offsets of the graded samples around the points where narrow dips hide: 4^-1 .. 4^-20 rad (down to 1e-12).
_GRADED = 4.0 ** -np.arange(1, 21)
_N_UNIFORM = 96
_N_REFINE = 4          # discrete local minima refined per arc
_GOLDEN_ITERS = 72     # 0.618^72 ~ 1e-15 of the bracket


def critical_points(K) -> np.ndarray:
    """Per problem (P, 12) the arm angles where a joint is stationary: eq. 35's two roots for each
    tangent-type joint (1, 3, 5, 7) and the extremes of the cos t2 / cos t6 sinusoids, where t2 (t6) is
    stationary and joints 1, 3 (5, 7) swing fastest (NaN where none)."""
    from .feasibility import trig_roots

    out = []
    for _, rn, rd in TANGENT_ROWS:
        an, bn, cn = K[:, rn, 0], K[:, rn, 1], K[:, rn, 2]
        ad, bd, cd = K[:, rd, 0], K[:, rd, 1], K[:, rd, 2]
        out.append(trig_roots(bd * cn - bn * cd, an * cd - ad * cn, an * bd - ad * bn))
    for _, row in COSINE_ROWS:
        peak = np.arctan2(K[:, row, 0], K[:, row, 1])
        out.append(np.stack([peak, peak + math.pi], axis=1))
    return (np.concatenate(out, axis=1) + math.pi) % (2.0 * math.pi) - math.pi


def _lift(c, a, b):
    """Representative of angles c (Q, M) nearest the arcs [a, b] (Q,), as c + 2 pi k."""
    two_pi = 2.0 * math.pi
    x = a[:, None] + np.mod(c - a[:, None], two_pi)           # in [a, a + 2 pi)
    above = x - b[:, None]
    below = a[:, None] + two_pi - x
    return np.where((x > b[:, None]) & (below < above), x - two_pi, x)


def global_search(K, theta4, lambda2, lambda6, arc_lo, arc_hi, lo, hi, mid, half, beta=0.5, gamma=1.0,
                  q_prev=None, psi_prev=None, chunk=256) -> tuple[np.ndarray, np.ndarray]:
    """The global optimum of the search objective on each of Q arcs (numpy reference).

    Samples every arc uniformly, at the critical points of every joint (critical_points) and densely graded
    (4^-k rad, k = 1..20) around the cos t2 / cos t6 extremes and q_prev's own arm angle psi_prev (Q,),
    where narrow dips hide; then refines the best discrete local minima by golden section to rounding.
    The compiled kernel finds the same optimum by branch and bound instead (test_solver_backends.py holds
    the two to the same answers). Returns psi_opt (Q,), f_opt (Q,) (+inf where nothing is feasible).
    """
    Q = len(arc_lo)
    psi_out = np.full(Q, np.nan)
    f_out = np.full(Q, np.inf)
    for s0 in range(0, Q, chunk):
        sl = slice(s0, min(Q, s0 + chunk))
        psi_out[sl], f_out[sl] = _global_chunk(
            K[sl], theta4[sl], lambda2[sl], lambda6[sl], arc_lo[sl], arc_hi[sl], lo[sl], hi[sl], mid, half,
            beta, gamma, None if q_prev is None else q_prev[sl], None if psi_prev is None else psi_prev[sl])
    return psi_out, f_out


def _global_chunk(K, theta4, l2, l6, a, b, lo, hi, mid, half, beta, gamma, q_prev, psi_prev):
    Q = len(a)
    centers = critical_points(K)
    dips = centers[:, 8:12]
    if psi_prev is not None:
        dips = np.concatenate([dips, psi_prev[:, None]], axis=1)
    dips = _lift(np.where(np.isfinite(dips), dips, a[:, None]), a, b)
    graded = (dips[:, :, None] + np.concatenate([_GRADED, -_GRADED, [0.0]])[None, None, :]).reshape(Q, -1)
    crit = _lift(np.where(np.isfinite(centers[:, :8]), centers[:, :8], a[:, None]), a, b)
    uniform = a[:, None] + (b - a)[:, None] * np.linspace(0.0, 1.0, _N_UNIFORM)[None, :]
    psi = np.concatenate([uniform, crit, graded], axis=1)
    psi = np.sort(np.clip(psi, a[:, None], b[:, None]), axis=1)
    f = _objective_at(K, theta4, l2, l6, psi, lo, hi, mid, half, beta, gamma, q_prev)
    M = psi.shape[1]
    # Discrete local minima (plateaus of equal samples count once per run), best first.
    left = np.concatenate([np.full((Q, 1), np.inf), f[:, :-1]], axis=1)
    right = np.concatenate([f[:, 1:], np.full((Q, 1), np.inf)], axis=1)
    is_min = np.isfinite(f) & (f <= left) & (f < right)
    score = np.where(is_min, f, np.inf)
    k = min(_N_REFINE, M)
    idx = np.argpartition(score, k - 1, axis=1)[:, :k]
    rows = np.arange(Q)[:, None]
    ok = np.isfinite(score[rows, idx])
    # Brackets reach to the nearest *distinct* neighbours (samples clipped to an arc end repeat it).
    cols = np.arange(M)[None, :]
    new_val = np.concatenate([np.ones((Q, 1), dtype=bool), psi[:, 1:] != psi[:, :-1]], axis=1)
    first = np.maximum.accumulate(np.where(new_val, cols, 0), axis=1)
    last_val = np.concatenate([psi[:, 1:] != psi[:, :-1], np.ones((Q, 1), dtype=bool)], axis=1)
    last = np.minimum.accumulate(np.where(last_val, cols, M - 1)[:, ::-1], axis=1)[:, ::-1]
    i_lo = np.maximum(first[rows, idx] - 1, 0)
    i_hi = np.minimum(last[rows, idx] + 1, M - 1)
    x0 = psi[rows, i_lo]
    x1 = psi[rows, i_hi]
    best_i = np.argmin(f, axis=1)
    psi_best = psi[np.arange(Q), best_i]
    f_best = f[np.arange(Q), best_i]
    if np.any(ok):
        px, fx = _golden(K, theta4, l2, l6, x0, x1, lo, hi, mid, half, beta, gamma, q_prev)
        fx = np.where(ok, fx, np.inf)
        j = np.argmin(fx, axis=1)
        fj = fx[np.arange(Q), j]
        better = fj < f_best
        psi_best = np.where(better, px[np.arange(Q), j], psi_best)
        f_best = np.where(better, fj, f_best)
    return psi_best, f_best


def _objective_at(K, theta4, l2, l6, psi, lo, hi, mid, half, beta, gamma, q_prev):
    q, flags = joints_from_coefficients(K, theta4, l2, l6, psi, precise=False, return_flags=True)
    if np.any(flags):  # at a singular point every split of the sum solves the pose: score the best one
        i, m = np.nonzero(flags)
        q[i, m] = split_objective_min_rows(q[i, m], flags[i, m], lo[i], hi[i], mid, half, beta, gamma,
                                           None if q_prev is None else q_prev[i])
    return search_objective(q, lo, hi, mid, half, beta, gamma, q_prev)


def _golden(K, theta4, l2, l6, x0, x1, lo, hi, mid, half, beta, gamma, q_prev):
    """Golden-section minimization on brackets [x0, x1] (Q, R), vectorized; returns (psi, f) (Q, R)."""
    Q, R = x0.shape
    rep = np.repeat
    Kr, t4r, l2r, l6r = rep(K, R, 0), rep(theta4, R), rep(l2, R), rep(l6, R)
    lor, hir = rep(lo, R, 0), rep(hi, R, 0)
    qpr = None if q_prev is None else rep(q_prev, R, 0)
    a = x0.reshape(-1).copy()
    b = x1.reshape(-1).copy()
    g = (math.sqrt(5.0) - 1.0) / 2.0

    def f_at(x):
        return _objective_at(Kr, t4r, l2r, l6r, x[:, None], lor, hir, mid, half, beta, gamma, qpr)[:, 0]

    c = b - g * (b - a)
    d = a + g * (b - a)
    fc, fd = f_at(c), f_at(d)
    for _ in range(_GOLDEN_ITERS):
        left = fc <= fd
        b = np.where(left, d, b)
        a = np.where(left, a, c)
        new = np.where(left, b - g * (b - a), a + g * (b - a))
        fn = f_at(new)
        d, fd, c, fc = (np.where(left, c, new), np.where(left, fc, fn), np.where(left, new, d),
                        np.where(left, fn, fd))
    x = np.where(fc <= fd, c, d)
    fx = np.minimum(fc, fd)
    return x.reshape(Q, R), fx.reshape(Q, R)


# ---- the fallback's bands (both back ends: the kernel's band_search, step for step) ----------------------------
def _wrap_angle(x):
    """The kernel's _wrap (x - 2 pi floor((x + pi) / 2 pi)), the same doubles."""
    return x - 2.0 * math.pi * np.floor((x + math.pi) / (2.0 * math.pi))


def fallback_band(K, e, x) -> tuple[np.ndarray, np.ndarray]:
    """Per problem the fallback's band (BAND_SAMPLES) of t2 (e = 0) / t6 (e = 1) around x (P,), a cos t2 / cos t6
    maximum: (lo, hi) (P,) where fn^2 + fd^2 < SINGULAR_SIN^2, lo > hi where there is none (the kernel's
    fallback_band: three recentring steps on the quadratic that fn^2 + fd^2 is over the band, then its level
    crossings)."""
    rn, rd = (FN1, FD1) if e == 0 else (FN5, FD5)
    x = np.array(x, dtype=float)
    none = np.zeros(x.shape, dtype=bool)
    A = np.ones(x.shape)
    for _ in range(3):
        s, c = np.sin(x), np.cos(x)
        ua = K[:, rn, 0] * s + K[:, rn, 1] * c + K[:, rn, 2]
        vb = K[:, rd, 0] * s + K[:, rd, 1] * c + K[:, rd, 2]
        da = K[:, rn, 0] * c - K[:, rn, 1] * s
        db = K[:, rd, 0] * c - K[:, rd, 1] * s
        A = da * da + db * db
        none |= ~(A > 0.0)
        x = x - np.where(none, 0.0, (ua * da + vb * db) / np.where(none, 1.0, A))
    s, c = np.sin(x), np.cos(x)
    ua = K[:, rn, 0] * s + K[:, rn, 1] * c + K[:, rn, 2]
    vb = K[:, rd, 0] * s + K[:, rd, 1] * c + K[:, rd, 2]
    room = SINGULAR_SIN * SINGULAR_SIN - (ua * ua + vb * vb)
    none |= ~(room > 0.0)
    h = np.sqrt(np.where(none, 0.0, room) / np.where(none, 1.0, A))
    return np.where(none, 1.0, x - h), np.where(none, 0.0, x + h)


def _band_joints(K, theta4, l2, l6, psi, lo, hi, mid, half, beta, gamma, q_prev):
    """The joints (P, 7) at psi (P,) in the precise form, the +-pi cut resolved, the best split where the fallback
    applies (the kernel's _band_value)."""
    q, flags = joints_from_coefficients(K, theta4, l2, l6, psi[:, None], precise=True, return_flags=True)
    q, flags = resolve_cut(q[:, 0], lo, hi, q_prev), flags[:, 0]
    if np.any(flags):
        q = resplit_singular(q, flags, lo, hi, mid, half, beta, gamma, q_prev)
    return q


def _band_objective(K, theta4, l2, l6, psi, lo, hi, mid, half, beta, gamma, q_prev):
    """The objective of _band_joints at psi (P,), as the candidate check scores it; inf outside the limits."""
    q = _band_joints(K, theta4, l2, l6, psi, lo, hi, mid, half, beta, gamma, q_prev)
    f = _objective_of(q, mid, half, beta, gamma, q_prev)
    return np.where(_within(q, lo, hi) & ~np.isnan(f), f, np.inf)


def _band_excess(K, theta4, l2, l6, psi, lo, hi, mid, half, beta, gamma, q_prev):
    """The largest excess over the limits (rad, 0 within them) of _band_joints at psi (P,)."""
    q = _band_joints(K, theta4, l2, l6, psi, lo, hi, mid, half, beta, gamma, q_prev)
    return np.maximum(np.max(np.maximum(lo - q, q - hi), axis=1), 0.0)


def band_search(K, theta4, l2, l6, lo, hi, mid, half, beta=0.5, gamma=1.0,
                q_prev=None) -> tuple[np.ndarray, np.ndarray]:
    """Per problem (P arrays, K (P, 14, 3), limits (P, 7), q_prev (P, 7) or None) the best arm angle inside the
    fallback's bands of t2 and t6, whether or not the domain's arcs reach into them (the kernel's band_search,
    step for step): BAND_SAMPLES + 1 equally spaced samples, then BAND_ITERS golden-section steps between the
    best one's neighbours where the other pair is next to its own singularity at the band's centre (|sin t| <
    NEAR_SINGULAR_SIN) or a neighbour of the best sample is infeasible; where no sample is feasible, the arm angle of
    the band with the smallest largest excess over the limits (golden section, PINCH_ITERS steps) if that is within
    LIMIT_TOL_RAD (a sliver left by window edges at a solution's joints), unless every sample is beyond a limit by
    more than PINCH_SKIP_RAD. Returns (psi (P,), f (P,)), f = inf where
    there is no band or nothing in it is feasible. Where every split of t1 + t3 (t5 + t7) solves the pose the
    objective dips by up to ~1e-1 over ~1e-10 rad, which the arcs' samples and bounds do not see."""
    P = len(K)
    best_f = np.full(P, np.inf)
    best_x = np.full(P, np.nan)
    for e, (_, row) in enumerate(COSINE_ROWS):
        ka, kb, kc = K[:, row, 0], K[:, row, 1], K[:, row, 2]
        touch = np.abs(kc + np.sqrt(ka * ka + kb * kb) - 1.0) <= BAND_TOUCH_TOL
        if not np.any(touch):
            continue
        r = np.nonzero(touch)[0]
        u, v = fallback_band(K[r], e, _wrap_angle(np.arctan2(ka[r], kb[r])))
        keep = ~(u > v)
        if not np.any(keep):
            continue
        r, u, v = r[keep], u[keep], v[keep]
        def rows_of(g, r=r):
            """The problem arguments and limits of _band_objective / _band_excess for rows g of r."""
            return ((K[r[g]], theta4[r[g]], l2[r[g]], l6[r[g]]),
                    (lo[r[g]], hi[r[g]], mid, half, beta, gamma, None if q_prev is None else q_prev[r[g]]))

        args, lims = rows_of(slice(None))
        step = (v - u) / BAND_SAMPLES
        n = BAND_SAMPLES + 1
        xs = np.stack([u + k * step if k < BAND_SAMPLES else v for k in range(n)], axis=1)
        fs = np.stack([_band_objective(*args, xs[:, k], *lims) for k in range(n)], axis=1)
        k_best = np.argmin(fs, axis=1)  # (the first of equal values, as the kernel's strict <)
        rows = np.arange(len(r))
        f_e, x_e = fs[rows, k_best], xs[rows, k_best]
        found = np.isfinite(f_e)
        pad = np.concatenate([np.zeros((len(r), 1)), fs, np.zeros((len(r), 1))], axis=1)  # (finite outside)
        edge = (pad[rows, k_best] == np.inf) | (pad[rows, k_best + 2] == np.inf)
        c = 0.5 * (u + v)
        rn, rd = (FN5, FD5) if e == 0 else (FN1, FD1)
        fo = K[r, rn, 0] * np.sin(c) + K[r, rn, 1] * np.cos(c) + K[r, rn, 2]
        do = K[r, rd, 0] * np.sin(c) + K[r, rd, 1] * np.cos(c) + K[r, rd, 2]
        refine = found & (edge | (fo * fo + do * do < NEAR_SINGULAR_SIN * NEAR_SINGULAR_SIN))
        if np.any(refine):
            g = np.nonzero(refine)[0]
            args_g, lims_g = rows_of(g)
            lo_x = np.maximum(u[g], x_e[g] - step[g])
            hi_x = np.minimum(v[g], x_e[g] + step[g])
            x_g = _golden_section_rows(lambda x, a=args_g, m=lims_g: _band_objective(*a, x, *m), lo_x, hi_x,
                                       BAND_ITERS)
            f_g = _band_objective(*args_g, x_g, *lims_g)
            better = f_g < f_e[g]
            f_e[g[better]], x_e[g[better]] = f_g[better], x_g[better]
        sliver = ~found
        if np.any(sliver):
            ex = np.min(np.stack([_band_excess(*args, xs[:, k], *lims) for k in range(n)], axis=1), axis=1)
            sliver &= ex <= PINCH_SKIP_RAD
        if np.any(sliver):
            g = np.nonzero(sliver)[0]
            args_g, lims_g = rows_of(g)
            x_s = _golden_section_rows(lambda x, a=args_g, m=lims_g: _band_excess(*a, x, *m), u[g], v[g],
                                       PINCH_ITERS)
            ok_s = _band_excess(*args_g, x_s, *lims_g) <= LIMIT_TOL_RAD
            f_s = np.where(ok_s, _band_objective(*args_g, x_s, *lims_g), np.inf)
            f_e[g], x_e[g] = f_s, np.where(ok_s, x_s, x_e[g])
            found[g] = np.isfinite(f_s)
        take = found & (f_e < best_f[r])
        best_f[r[take]] = f_e[take]
        best_x[r[take]] = x_e[take]
    return best_x, best_f
