"""Gauss-Newton on the full forward kinematics from q_prev, for small moves next to t2 = 0 / t6 = 0.

Between the singular fallback (|sin t| < SINGULAR_SIN) and |sin t| ~ NEAR_SINGULAR_SIN the arm-angle closed form
gives joints 1, 3 (5, 7) with ~1e-16 / |sin t| of rounding while their split barely moves the flange (a change
of t1 by +d and t3 by -d moves it by ~|d sin t2|): a joint that sits on a limit there is a hair past it at every
double of psi, the domain loses that configuration's arc, and a 1e-6 rad move was answered 3 rad away. The
solution next to q_prev exists (the target's own joints); this finds it from q_prev by damped-free, minimum-norm
Gauss-Newton steps on the pose error with the joints held inside their limits (a joint a step would push past
a limit is put on it and the others take the rest of the step). solver.solve takes it where it scores better than
the search's answer (README, "Continuity").

near_miss: the same Gauss-Newton from the joints at the arm angle of least excess over the limits, where the
search found nothing next to a straight elbow (constants.NEAR_MISS_ELBOW_RAD).
"""
from __future__ import annotations

import math

import numpy as np

from .arm import ArmModel
from .arm_angle import coefficients, joints_from_coefficients
from .constants import (
    NEAR_MISS_GRID,
    NEAR_MISS_RAD,
    NEAR_MISS_SPAN_RAD,
    NEAR_MISS_STARTS,
    NEAR_MISS_ZOOM,
    NEAR_MISS_ZOOMS,
    PINCH_SKIP_RAD,
)
from .feasibility import limit_excess_at
from .search import _golden_section

REFINE_ITERS = 30         # Gauss-Newton steps from q_prev (a small move converges in 3-5)
CORRECT_ITERS = 6         # Gauss-Newton steps back onto the solution set after a step along its null direction
REFINE_DONE = 1e-13       # position (m) and angle (rad) error below which an iteration stops
REFINE_OK = 1e-11         # ... and at or below which a stalled one has converged (a joint on a limit can leave
#                           ~4e-13 m that no step removes; the tolerances of a solve are 1e-9)
# relative singular value below which lstsq treats a direction as null: the split of t1 + t3 (t5 + t7) at |sin t|
# below ~1e-7, where a step along it would be rounding divided by |sin t| (and pushed both joints of a pair past
# their +-pi limits at once, stalling the iteration)
REFINE_RANK_TOL = 1e-7
# the 6x7 Jacobian's sixth singular value relative to its first below this: a second null direction (the stretched
# elbow's, ~|t4| relative; the arm-angle closed form's rounding is ~1e-16 / |t4| there, ~1e-10 at this)
STRAIGHT_NULL_REL = 1e-6
NULL_SEARCH_ITERS = 24    # golden-section steps along the self-motion: to ~1e-5 of its span (the objective is
#                           quadratic there, ~gamma / span in curvature: ~1e-10 span off its minimum)


def _frames(arm: ArmModel, q) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Joint axes z (7, 3), joint origins p (7, 3) in the base frame, and the flange pose (3, 4) (eq. 1-2, in
    scalars: this runs ~100 times per refinement)."""
    c0, c1, c2, c3 = [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [0.0, 0.0, 0.0]  # columns of the frame
    z = np.empty((7, 3))
    p = np.empty((7, 3))
    for j in range(7):
        z[j] = c2
        p[j] = c3
        ct, st = math.cos(q[j]), math.sin(q[j])
        ca, sa = math.cos(arm.alpha_rad[j]), math.sin(arm.alpha_rad[j])
        d = arm.d_m[j]
        c0, c1, c2, c3 = ([ct * a + st * b for a, b in zip(c0, c1, strict=True)],
                          [-st * ca * a + ct * ca * b + sa * c for a, b, c in zip(c0, c1, c2, strict=True)],
                          [st * sa * a - ct * sa * b + ca * c for a, b, c in zip(c0, c1, c2, strict=True)],
                          [d * c + e for c, e in zip(c2, c3, strict=True)])
    return z, p, np.array([c0, c1, c2, c3]).T


def _jacobian_residual(arm: ArmModel, Td, q) -> tuple[np.ndarray, np.ndarray]:
    """Geometric Jacobian (6, 7) (linear, angular, base frame) at q and the pose error of FK(q) against Td as one
    (6,) vector (position, small-angle rotation)."""
    z, p, T = _frames(arm, q)
    J = np.vstack([np.cross(z, T[:, 3] - p).T, z.T])
    Re = Td[:3, :3] @ T[:, :3].T
    rot = 0.5 * np.array([Re[2, 1] - Re[1, 2], Re[0, 2] - Re[2, 0], Re[1, 0] - Re[0, 1]])
    return J, np.concatenate([Td[:3, 3] - T[:, 3], rot])


def _error(e) -> float:
    return max(float(np.linalg.norm(e[:3])), float(np.linalg.norm(e[3:])))


def gauss_newton(arm: ArmModel, Td, q_start, lo, hi, iters: int) -> tuple[np.ndarray, bool]:
    """Minimum-norm Gauss-Newton steps from q_start towards pose Td within [lo, hi] (a joint a step would push past
    a limit goes onto it and the others take the rest of the step). Returns (q, converged)."""
    q = np.clip(np.asarray(q_start, dtype=float), lo, hi)
    last = np.inf
    for _ in range(iters):
        J, e = _jacobian_residual(arm, Td, q)
        err = _error(e)
        if err < REFINE_DONE or (err <= REFINE_OK and err > 0.5 * last):  # done, or stalled at rounding
            return q, True
        last = err
        free = np.ones(7, dtype=bool)
        dq = np.zeros(7)
        rest = e.copy()
        for _ in range(7):
            step = np.zeros(7)
            step[free] = np.linalg.lstsq(J[:, free], rest, rcond=REFINE_RANK_TOL)[0]
            trial = q + dq + step
            excess = np.where(free, np.maximum(lo - trial, trial - hi), 0.0)
            if not np.any(excess > 0.0):
                dq += step
                break
            k = int(np.argmax(excess))  # the joint furthest past its limit goes onto it; the others step again
            onto = min(max(trial[k], lo[k]), hi[k]) - (q[k] + dq[k])
            dq[k] += onto
            rest = rest - J[:, k] * onto
            free[k] = False
            if not free.any():
                break
        q = np.clip(q + dq, lo, hi)
    return q, _error(_jacobian_residual(arm, Td, q)[1]) <= REFINE_OK


def refine_from(arm: ArmModel, Td, q_start, lo, hi, objective, span_rad=None) -> np.ndarray | None:
    """The solution of pose Td within [lo, hi] next to q_start with the lowest objective(q) along the arm's
    self-motion there, or None where Gauss-Newton from q_start does not converge (a target out of reach of its
    neighbourhood). The self-motion is searched (golden section) up to span_rad on either side, by default twice
    the step from q_start: the objective's optimum next to q_prev is within that (its distance term grows as fast as
    the limit-avoidance term can fall, gamma >= beta); each point is put back onto the solution set by
    Gauss-Newton."""
    q0, ok = gauss_newton(arm, Td, q_start, lo, hi, REFINE_ITERS)
    if not ok:
        return None
    if span_rad is None and np.array_equal(q0, q_start):
        return q0  # q_start solves the pose: with gamma >= beta nothing scores better (triangle inequality)
    J, _ = _jacobian_residual(arm, Td, q0)
    n = _self_motion_direction(J, q0)
    span = span_rad if span_rad is not None else max(2.0 * float(np.linalg.norm(q0 - np.asarray(q_start,
                                                                                             dtype=float))), 1e-9)

    def correct(s):
        return gauss_newton(arm, Td, q0 + s * n, lo, hi, CORRECT_ITERS)

    def f_at(s):
        q, ok = correct(s)
        return float(objective(q)) if ok else np.inf

    _, _, s_best = _golden_section(f_at, -span, span, NULL_SEARCH_ITERS)
    q_best, ok = correct(s_best)
    return q_best if ok and float(objective(q_best)) < float(objective(q0)) else q0


def _self_motion_direction(J, q) -> np.ndarray:
    """The self-motion's direction at a solution q with Jacobian J (6, 7): J's null vector; at a straight elbow
    (|sin t4| and J's sixth singular value, relative, below STRAIGHT_NULL_REL), where J loses a second direction
    (the stretch: t4 moves the flange only at second order there), the one of the two with no t4 component (joints
    3 and 5 on one line, their split), where the null vector svd returns mixed both (a move answered 13.5 |delta|
    from q_prev at t4 = 0, paper_sec7_1)."""
    _, sv, vt = np.linalg.svd(J)
    if not (abs(math.sin(q[3])) < STRAIGHT_NULL_REL and sv[-1] <= STRAIGHT_NULL_REL * sv[0]):
        return vt[-1]
    n = vt[-1][3] * vt[-2] - vt[-2][3] * vt[-1]
    norm = float(np.linalg.norm(n))
    return n / norm if norm > 0.0 else vt[-1]


def near_miss(arm: ArmModel, Td, config, lo, hi) -> np.ndarray | None:
    """A solution of pose Td in configuration config (l2, l4, l6) within [lo, hi] where the closed form puts a joint
    past a limit at every arm angle, by at most NEAR_MISS_RAD at the least-excess one (a stretched elbow's rounding,
    constants.NEAR_MISS_ELBOW_RAD): Gauss-Newton from that arm angle's joints onto the pose, the joints held within
    the limits. The least-excess arm angle: the grid's lowest local minima, each zoomed in on (NEAR_MISS_ZOOM points
    across +-2 spacings, NEAR_MISS_ZOOMS times: to below an ulp of psi; vectorized, where golden section on
    limit_excess took ~60 ms a solve). None where no arm angle comes that close or Gauss-Newton does not converge."""
    l2, l4, l6 = (float(c) for c in config)
    K, t4 = coefficients(arm, np.asarray(Td, dtype=float)[None], np.array([l4]))
    psi = np.linspace(-math.pi, math.pi, NEAR_MISS_GRID, endpoint=False)
    args = (K[0], float(t4[0]), l2, l6, lo, hi)
    excess = limit_excess_at(*args, psi)
    dips = np.nonzero((excess <= np.roll(excess, 1)) & (excess <= np.roll(excess, -1)) & (excess <= PINCH_SKIP_RAD))[0]
    dips = dips[np.argsort(excess[dips])][:NEAR_MISS_STARTS]
    for k in dips.tolist():
        x, w = float(psi[k]), 2.0 * math.pi / NEAR_MISS_GRID
        for _ in range(NEAR_MISS_ZOOMS):
            xs = x + np.linspace(-2.0 * w, 2.0 * w, NEAR_MISS_ZOOM)
            e = limit_excess_at(*args, xs)
            x, w = float(xs[int(np.argmin(e))]), 4.0 * w / (NEAR_MISS_ZOOM - 1)
        if not float(np.min(e)) <= NEAR_MISS_RAD:
            continue
        q0 = joints_from_coefficients(K, t4, np.array([l2]), np.array([l6]), np.array([[x]]), precise=True)[0, 0]
        q_new, ok = gauss_newton(arm, Td, q0, lo, hi, REFINE_ITERS)
        if ok:
            return q_new
    return None


def near_miss_polished(arm: ArmModel, Td, q, lo, hi, objective) -> np.ndarray:
    """near_miss's answer q moved along the self-motion, within NEAR_MISS_SPAN_RAD, to the lowest objective(q) within
    the limits (it starts on the edge of a feasible set that the closed form's rounding hid: up to ~4e-7 above the
    pose's own joints there); q where that finds nothing better."""
    better = refine_from(arm, Td, q, lo, hi, objective, span_rad=NEAR_MISS_SPAN_RAD)
    return better if better is not None and float(objective(better)) < float(objective(q)) else q
