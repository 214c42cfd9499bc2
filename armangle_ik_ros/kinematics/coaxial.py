"""Coaxial joints: where two of t2, t4, t6 are 0 the axes of three or four of joints 1, 3, 5, 7 lie on one line.

With t4 = 0 (elbow stretched) and t2 = 0 (or t6 = 0) joints 1, 3, 5 (3, 5, 7) turn about one line, with all
three at 0 joints 1 .. 7's four; iiwa14's and the humanoid's zero posture is such a pose. A change of the group's
joints that keeps their signed sum turns nothing but the links between them about that line: the flange does
not move. So the pose fixes only that sum (mod 2 pi) and the group's split is free, a two- or three-dimensional
family of solutions; the arm-angle closed form sees one curve through it (the stretched elbow's t4 comes out of
acos as ~3e-8, which leaves |sin t2| ~ 1e-8, above the fallback's SINGULAR_SIN, so t1 + t3 is not re-split
either), and its best answer there was up to 41 % worse than the family's (the humanoid at t1, t3, t5, t7 =
0.3, 0.2, -0.1, -0.2 without q_prev), and 0.2 rad from a q_prev 1e-3 rad from the target's joints.

best_split takes an answer at such a pose, sets the even joints of a group that are within COAXIAL_TOL_RAD of 0 to 0,
and
moves the other joints and the group's sum back onto the pose (Gauss-Newton on those alone), and
minimizes the objective over the group's split: the objective is convex in the joints, and with no limit in
the way its minimum over the plane {sum fixed} lies on the segment between the projections of the limits'
middle and of q_prev onto that plane (in the objective's metric each norm is its distance to its projection
and a constant, and any point off the segment has a point on it nearer to both), found by golden section;
where a limit is in the way, by exact minimization over pairs of the group's joints in turn (each pair's
line keeps the sum), from the answer itself. The caller verifies the result by forward kinematics and keeps
it only where it scores better.
"""
from __future__ import annotations

import math

import numpy as np

from .arm import ArmModel
from .fk import joint_frames
from .refine import _error, _jacobian_residual
from .search import _golden_section, _objective_of

COAXIAL_TOL_RAD = 1e-6   # an even joint this near 0 is taken as 0 (the stretched elbow's acos leaves ~3e-8)
GOLDEN_ITERS = 64        # golden-section steps on a segment or a pair's line (to ~4e-14 of its length)
PAIR_SWEEPS = 60         # sweeps over the group's pairs where a limit is in the way
SWEEP_DONE = 1e-15       # a sweep that lowers the objective by less than this ends them
CORRECT_ITERS = 6        # Gauss-Newton steps back onto the pose after the even joints are set to 0
CORRECT_TOL = 1e-13      # ... to this position (m) and angle (rad) error


def may_have_group(q) -> bool:
    """t4 and t2 or t6 within COAXIAL_TOL_RAD of 0: the answers coaxial_groups can find a group in (a cheap test on
    Python floats, for every solve)."""
    _, t2, _, t4, _, t6, _ = q.tolist()
    return abs(t4) <= COAXIAL_TOL_RAD and (abs(t2) <= COAXIAL_TOL_RAD or abs(t6) <= COAXIAL_TOL_RAD)


def coaxial_groups(arm: ArmModel, q) -> list:
    """[(q with the group's even joints set to 0, the group's joint indices, their axis signs against the first
    joint's)] for each run of three or four of joints 1, 3, 5, 7 that the even joints within COAXIAL_TOL_RAD of 0
    put on one axis line: with t2, t4, t6 all there 1-3-5-7, and 3-5-7 and 1-3-5 too (t2 = 2e-7 may be the pose's
    own, not rounding: then only the smaller group fits the pose)."""
    q = np.asarray(q, dtype=float)
    zero = (np.abs(q[[1, 3, 5]]) <= COAXIAL_TOL_RAD).tolist()
    if not zero[1]:
        return []  # (t4 = 0 alone: a pair, which the arm angle itself moves; t2 or t6 alone: the fallback's)
    runs = []
    if zero[0] and zero[2]:
        runs.append(((1, 3, 5), [0, 2, 4, 6]))
    if zero[2]:
        runs.append(((3, 5), [2, 4, 6]))
    if zero[0]:
        runs.append(((1, 3), [0, 2, 4]))
    out = []
    for snap, idx in runs:
        qs = q.copy()
        qs[list(snap)] = 0.0
        signs = _axis_signs(arm, qs, idx)
        if signs is not None:
            out.append((qs, np.array(idx), signs))
    return out


def _axis_signs(arm: ArmModel, qs, idx):
    """The signs of the group's axes against its first (None if they are not one line: an arm whose offsets break
    the SRS geometry)."""
    frames = joint_frames(arm, qs)
    axis0, point0 = frames[idx[0]][:3, 2], frames[idx[0]][:3, 3]
    ax, ay, az = axis0.tolist()
    signs = []
    for j in idx:
        axis, point = frames[j][:3, 2], frames[j][:3, 3]
        dot = float(axis @ axis0)
        ox, oy, oz = (point - point0).tolist()
        perp2 = (oy * az - oz * ay) ** 2 + (oz * ax - ox * az) ** 2 + (ox * ay - oy * ax) ** 2  # |off x axis0|^2
        if abs(dot) < 1.0 - 1e-12 or perp2 > 1e-18:
            return None
        signs.append(1.0 if dot > 0.0 else -1.0)
    return np.array(signs)


def _onto_pose(arm: ArmModel, T, qs, idx) -> np.ndarray | None:
    """qs (its even joints set to 0) moved back onto pose T by Gauss-Newton on the joints that neither were set to 0
    nor belong to the group, and the group's sum (its first joint): the stretched elbow's closed form carries its
    ~3e-8 rad of t4 in the shoulder's joints, which setting t4 to 0 leaves ~6e-9 m off (where t2 was not also
    set). None where that does not converge to CORRECT_TOL."""
    snapped = [j for j in (1, 3, 5) if qs[j] == 0.0]
    cols = [j for j in range(7) if j not in idx and j not in snapped] + [int(idx[0])]
    q = qs.copy()
    for it in range(CORRECT_ITERS + 1):
        J, e = _jacobian_residual(arm, T, q)
        if _error(e) <= CORRECT_TOL:
            return q
        if it < CORRECT_ITERS:
            q[cols] += np.linalg.lstsq(J[:, cols], e, rcond=None)[0]
    return None


def _line_min(x0, d, mid, half, beta, gamma, q_prev, t_lo, t_hi):
    """argmin over t in [t_lo, t_hi] of the objective at x0 + t d, by golden section on its two norms (scalar
    arithmetic: the objective is convex along any line). Each norm |r + t e| is taken as
    sqrt(|r_perp|^2 + |e|^2 (t - t_near)^2), its nearest point t_near and the perpendicular r_perp computed once:
    expanded as r.r + 2 t r.e + t^2 e.e it cancels to ~1e-16 next to its zero, a norm resolved to only ~1e-8 there
    (a split 1.5e-8 rad from q_prev's, 6e-9 worse, where q_prev was 1e-9 off the group's plane)."""
    e = d / half
    cm = float(e @ e)
    if not cm > 0.0:
        return t_lo

    def norm_along(x_ref):
        r = (x0 - x_ref) / half
        t_near = -float(r @ e) / cm
        perp = r + t_near * e
        return float(perp @ perp), t_near

    pm, tm = norm_along(mid)
    use_prev = q_prev is not None and gamma != 0.0
    pp, tp = norm_along(q_prev) if use_prev else (0.0, 0.0)

    def f(t):
        v = beta * math.sqrt(pm + cm * (t - tm) ** 2)
        if use_prev:
            v += gamma * math.sqrt(pp + cm * (t - tp) ** 2)
        return v
    return _golden(f, t_lo, t_hi)[0]


def _golden(f, a, b, iters=GOLDEN_ITERS):
    """argmin of a convex f on [a, b] and its value (search._golden_section, its ends included)."""
    _, _, x = _golden_section(f, a, b, iters)
    return min(((f(x), x), (f(a), a), (f(b), b)))[::-1]


def _project(c, idx, signs, half, total):
    """c with its group's joints moved onto the plane sum(signs * x) = total, nearest in the objective's metric."""
    w = half[idx] ** 2
    x = c.copy()
    x[idx] = c[idx] + signs * w * (total - float(signs @ c[idx])) / float(np.sum(w))
    return x


def best_split(arm: ArmModel, T, q, q_prev, lo, hi, beta: float, gamma: float) -> np.ndarray | None:
    """The split of a coaxial group (coaxial_groups) of answer q of pose T with the lowest objective within [lo, hi],
    every 2 pi branch of its sum tried (q itself, the group's even joints set to 0, among them): the largest group
    that fits the pose (a smaller one's family is a slice of it), or None where q has no such group or none lies
    within the limits."""
    for qs, idx, signs in coaxial_groups(arm, q):
        x = _group_split(arm, T, qs, idx, signs, q_prev, lo, hi, beta, gamma)
        if x is not None:
            return x
    return None


def _group_split(arm, T, qs, idx, signs, q_prev, lo, hi, beta, gamma):
    """best_split for one group."""
    rest = [j for j in range(7) if j not in idx]
    if np.any(qs[rest] < lo[rest] - 1e-9) or np.any(qs[rest] > hi[rest] + 1e-9):
        return None  # (the group's split cannot bring the others within their limits)
    qs = _onto_pose(arm, T, qs, idx)
    if qs is None:
        return None
    mid, half = arm.mid_rad, arm.half_range_rad
    qp = None if q_prev is None else np.asarray(q_prev, dtype=float)

    def f(x):
        return float(_objective_of(x, mid, half, beta, gamma, qp))

    def inside(x):
        return bool(np.all(x >= lo) and np.all(x <= hi))

    best_q, best_f = (qs, f(qs)) if inside(qs) else (None, math.inf)  # (qs itself: its even joints exactly 0)
    total0 = float(signs @ qs[idx])
    in_group = np.zeros(7, dtype=bool)
    in_group[idx] = True
    lo_sum = float(np.sum(np.where(signs > 0, lo[idx], -hi[idx])))
    hi_sum = float(np.sum(np.where(signs > 0, hi[idx], -lo[idx])))
    # every 2 pi branch of the sum within the limits' range of it (four joints of +-pi: up to five)
    for k in range(math.ceil((lo_sum - total0) / (2.0 * math.pi)), math.floor((hi_sum - total0) / (2.0 * math.pi)) + 1):
        total = total0 + 2.0 * math.pi * k
        # the limits' middle's and q_prev's group values, projected onto the plane (the other joints are q's)
        x_mid = _project(np.where(in_group, mid, qs), idx, signs, half, total)
        x_prev = x_mid if qp is None else _project(np.where(in_group, qp, qs), idx, signs, half, total)
        u = _line_min(x_mid, x_prev - x_mid, mid, half, beta, gamma, qp, 0.0, 1.0)
        x = x_mid + u * (x_prev - x_mid)
        if not inside(x):
            start = qs if k == 0 and inside(qs) else _onto_branch(x, idx, signs, lo, hi, total)
            x = _pair_sweeps(start, idx, signs, lo, hi, (mid, half, beta, gamma, qp))
        fx = f(x)
        if fx < best_f:
            best_q, best_f = x, fx
    return best_q


def _onto_branch(x, idx, signs, lo, hi, total):
    """A point of {sum(signs * x[idx]) = total} within [lo, hi] from x: the group clipped onto the limits, then
    the rest of the sum taken up joint by joint as far as each one's limits allow (total is within the limits'
    range of the sum)."""
    y = x.copy()
    y[idx] = np.clip(x[idx], lo[idx], hi[idx])
    r = total - float(signs @ y[idx])
    for j, sj in zip(idx.tolist(), signs.tolist(), strict=True):
        new = min(max(y[j] + sj * r, lo[j]), hi[j])
        r -= sj * (new - y[j])
        y[j] = new
    return y


def _pair_sweeps(x, idx, signs, lo, hi, args):
    """Exact minimization of the objective (args: mid, half, beta, gamma, q_prev) over each pair (a, b) of the group
    in turn along x_a + s_a t, x_b - s_b t (the sum kept), within the limits, from x (within them)."""
    x = x.copy()

    def f(y):
        return float(_objective_of(y, *args))
    last = f(x)
    for _ in range(PAIR_SWEEPS):
        for ia in range(len(idx)):
            for ib in range(ia + 1, len(idx)):
                a, b = idx[ia], idx[ib]
                sa, sb = signs[ia], signs[ib]
                # x_a + sa t in [lo_a, hi_a] and x_b - sb t in [lo_b, hi_b]
                t_lo = max(min((lo[a] - x[a]) * sa, (hi[a] - x[a]) * sa), min((x[b] - lo[b]) * sb, (x[b] - hi[b]) * sb))
                t_hi = min(max((lo[a] - x[a]) * sa, (hi[a] - x[a]) * sa), max((x[b] - lo[b]) * sb, (x[b] - hi[b]) * sb))
                if not t_lo < t_hi:
                    continue
                d = np.zeros(7)
                d[a], d[b] = sa, -sb
                t = _line_min(x, d, *args, t_lo, t_hi)
                x[a] = min(max(x[a] + sa * t, lo[a]), hi[a])
                x[b] = min(max(x[b] - sb * t, lo[b]), hi[b])
        now = f(x)
        if last - now < SWEEP_DONE:
            break
        last = now
    return x
