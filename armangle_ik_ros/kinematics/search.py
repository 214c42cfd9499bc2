"""Redundancy resolution: the normalized objective (eq. 46-47, plus a minimum-joint-change term) and the
derivative-free interval search of Algorithm 1, run on every feasible arc of every problem at once.

Inside the search the objective is f(psi) = beta ||x(psi)|| + gamma ||(q(psi) - q_prev) / half_range||.
The pose term alpha ||T_d - T(psi)|| of eq. 47 is added when the arcs' optima are compared (solver.py),
not at every sample: the closed forms make T(psi) = T_d to rounding (< 1e-14) for every psi, so that
term cannot move the optimum, while it would cost a forward kinematics per sample.
"""
from __future__ import annotations

import numpy as np

from .arm_angle import joints_from_coefficients
from .feasibility import LIMIT_TOL_RAD


def normalized_joints(q, mid, half):
    """Eq. 46: x_i = (q_i - mid_i) / half_range_i, in [-1, 1] within the limits."""
    return (q - mid) / half


CUT_TOL_RAD = 1e-9
_TANGENT_JOINTS = np.array([True, False, True, False, True, False, True])


def resolve_cut(q, lo, hi, q_prev=None):
    """A tangent-type joint at the atan2 cut (|t| = pi) whose limits allow both +pi and -pi has two joint
    values for one physical angle; take the one nearer q_prev (else +pi), so that the answer does not hang
    on the sign of a rounding error. Arrays broadcast over the last axis (7)."""
    near = _TANGENT_JOINTS & (np.abs(np.abs(q) - np.pi) < CUT_TOL_RAD)
    if not np.any(near):
        return q
    alt = q - 2.0 * np.pi * np.sign(q)
    alt_ok = (alt >= lo - LIMIT_TOL_RAD) & (alt <= hi + LIMIT_TOL_RAD)
    pick = (alt > q) if q_prev is None else (np.abs(alt - q_prev) < np.abs(q - q_prev))
    return np.where(near & alt_ok & pick, alt, q)


def search_objective(q, lo, hi, mid, half, beta, gamma, q_prev=None):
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
                    beta=0.5, gamma=1.0, q_prev=None, n=8, eps=1e-9, max_iter=200):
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
    full = (arc_hi - arc_lo) >= 2.0 * np.pi - 1e-12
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
