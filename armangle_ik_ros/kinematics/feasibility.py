"""The exact feasible arm-angle domain under joint limits (Section 5, Tables 2-4), batched.

For every joint the limit values map to arm angles in closed form:
- cosine type (joints 2, 6; eq. 32, Table 2): cos t = a sin psi + b cos psi + c, so t = lambda acos(.) hits a
  limit where a sin psi + b cos psi + (c - Z) = 0 with Z = cos(limit) (eq. 34);
- tangent type (joints 1, 3, 5, 7; eq. 33, Tables 3-4): tan t = f_n / f_d, so t hits a limit L where
  sin(L) f_d - cos(L) f_n = 0, again A sin psi + B cos psi + C = 0 (the quadratic of eq. 36-39 in tan(psi/2)).
These roots are every arm angle at which any joint can enter or leave its range. Between two consecutive
roots every joint is continuous and never equals a limit, so one interior point decides each elementary arc
exactly; this is what the case analysis of Tables 2-4 (monotonic/periodic, wrap at the atan2 bound of eq. 43)
does by hand, without the extraction typos, and it covers disconnected, wrapping, empty and full domains
alike. The joint 4 (elbow) does not depend on psi: all or nothing.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from . import intervals as iv
from .arm_angle import joints_from_coefficients
from .constants import (
    COSINE_ROWS,
    CUT_TOL_RAD,
    FULL_CIRCLE_TOL,
    ISOLATED_GAP_RAD,
    LIMIT_TOL_RAD,
    PINCH_ITERS,
    PINCH_PIECE_RAD,
    PINCH_REACH_RAD,
    PINCH_SKIP_RAD,
    ROOT_TOL,
    ROOT_WIDEN_RAD,
    SEAM_FLIP_TOL_RAD,
    SEAM_TOL_RAD,
    SUM_ROWS,
    TANGENCY_TOL,
    TANGENT_JOINTS,
    TANGENT_ROWS,
    TOUCH_TOL,
    ZERO_WIDTH_RAD,
)
from .search import _golden_section

_TANGENT = tuple(tuple(int(v) for v in row) for row in TANGENT_ROWS)
_COSINE = tuple(tuple(int(v) for v in row) for row in COSINE_ROWS)
_SUM = tuple(tuple(int(v) for v in row) for row in SUM_ROWS)


def trig_roots(A, B, C, tangency_tol: float = 0.0) -> np.ndarray:
    """Roots in [-pi, pi) of A sin psi + B cos psi + C = 0, elementwise: (...,) -> (..., 2), NaN if none.
    tangency_tol: an extreme that misses 0 by this much (relative to the amplitude) is a double root."""
    R = np.hypot(A, B)
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        x = -C / R
    valid = (R > ROOT_TOL) & (np.abs(x) <= 1.0 + tangency_tol)
    s = np.arcsin(np.clip(np.where(valid, x, 0.0), -1.0, 1.0))
    phi = np.arctan2(B, A)  # A sin + B cos = R sin(psi + phi)
    r = np.stack([s - phi, math.pi - s - phi], axis=-1)
    r = (r + math.pi) % (2.0 * math.pi) - math.pi
    return np.where(valid[..., None], r, np.nan)


def cosine_bounds(lo, hi, lam) -> tuple[np.ndarray, np.ndarray]:
    """Allowed range [z_lo, z_hi] of cos t for t = lam * acos(.) within [lo, hi]; z_lo > z_hi if none."""
    m_lo = np.where(lam > 0, np.maximum(lo, 0.0), np.maximum(-hi, 0.0))
    m_hi = np.where(lam > 0, np.minimum(hi, math.pi), np.minimum(-lo, math.pi))
    empty = m_lo > m_hi
    z_lo = np.where(empty, 2.0, np.cos(m_hi))
    z_hi = np.where(empty, -2.0, np.cos(m_lo))
    return z_lo, z_hi


def within_limits_at_cut(q, lo, hi) -> np.ndarray:
    """q (..., 7) within [lo, hi] to LIMIT_TOL_RAD, a tangent joint at the atan2 cut (+-pi) with either sign as
    search.resolve_cut takes it (a window [pi - w, pi] holds +pi, and the joint's value may be -pi)."""
    ok = (q >= lo - LIMIT_TOL_RAD) & (q <= hi + LIMIT_TOL_RAD)
    alt = q - 2.0 * math.pi * np.sign(q)
    at_cut = TANGENT_JOINTS & (np.abs(np.abs(q) - math.pi) < CUT_TOL_RAD)
    return ok | (at_cut & (alt >= lo - SEAM_FLIP_TOL_RAD) & (alt <= hi + SEAM_FLIP_TOL_RAD))


def touch_roots(K) -> np.ndarray:
    """Arm angles (P, 4) where t2 or t6 touches 0 or +-pi (cos t2 / cos t6 at an extreme within TOUCH_TOL of
    +-1), NaN where not: there joints 1 and 3 (5 and 7) jump by pi, so a domain's pieces that meet there are
    two arcs, not one (see seam_roots). The same for every lambda2, lambda6."""
    out = []
    for _, row in _COSINE:
        ka, kb, kc = K[:, row, 0], K[:, row, 1], K[:, row, 2]
        R = np.hypot(ka, kb)
        peak = np.arctan2(ka, kb)  # ka sin + kb cos = R cos(psi - peak)
        for x, v in ((peak, kc + R), (peak + math.pi, kc - R)):
            touch = (np.abs(np.abs(v) - 1.0) <= TOUCH_TOL) & (R > ROOT_TOL)
            out.append(np.where(touch, (x + math.pi) % (2.0 * math.pi) - math.pi, np.nan))
    return np.stack(out, axis=1)


def splittable(total_rad, lo_a, hi_a, lo_b, hi_b) -> np.ndarray:
    """Some t_a in [lo_a, hi_a], t_b in [lo_b, hi_b] with t_a + t_b = total (mod 2 pi), elementwise."""
    ok = np.zeros(np.shape(total_rad), dtype=bool)
    for k in (-1.0, 0.0, 1.0):
        t = total_rad + 2.0 * math.pi * k
        ok |= np.maximum(lo_a, t - hi_b) <= np.minimum(hi_a, t - lo_b) + LIMIT_TOL_RAD
    return ok


def isolated_points(K, theta4, lambda2, lambda6, lo, hi) -> np.ndarray:
    """Touching points (P, 4) (NaN where not) at which the configuration is exactly singular (t2 = 0 or
    t6 = 0: the fallback's flags) and some split of t1 + t3 (t5 + t7) puts every joint within the limits.
    Such an arm angle can be feasible while both its neighbours are not (their one-sided limits are two
    particular splits of the sum): then it is an isolated feasible arm angle, a zero-width arc."""
    x = touch_roots(K)
    q, flags = joints_from_coefficients(K, theta4, lambda2, lambda6, np.where(np.isnan(x), 0.0, x), precise=True,
                                        return_flags=True)
    within = (q >= lo[:, None, :] - LIMIT_TOL_RAD) & (q <= hi[:, None, :] + LIMIT_TOL_RAD)
    for ia, ib, bit in ((0, 2, 1), (4, 6, 2)):  # the pair (1, 3) or (5, 7) at its fallback: only its sum counts
        free = (flags & bit) != 0
        split = splittable(q[..., ia] + q[..., ib], lo[:, None, ia], hi[:, None, ia], lo[:, None, ib], hi[:, None, ib])
        within[..., ia] = np.where(free, split, within[..., ia])
        within[..., ib] = np.where(free, split, within[..., ib])
    ok = np.isfinite(x) & (flags != 0) & np.all(within, axis=-1)
    return np.where(ok, x, np.nan)


def _unheld(xs, spans) -> list[float]:
    """The points of xs (in their order) that no span (lo, hi) of the circle holds and no earlier point
    repeats, both within ISOLATED_GAP_RAD: the isolated points that are new to a domain."""
    out: list[float] = []
    for x in xs:
        held = False
        for a, b in spans:
            off = (x - a) % (2.0 * math.pi)  # x's place on the span, counted from its lo
            held |= off <= b - a + ISOLATED_GAP_RAD or off >= 2.0 * math.pi - ISOLATED_GAP_RAD
        if not held and not any(abs(x - y) <= ISOLATED_GAP_RAD for y in out):
            out.append(x)
    return out


def add_isolated(sp, lo, hi, points) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Arcs (problem sp, lo, hi) plus a zero-width arc [x, x] for each isolated point x of points (P, 4)
    (isolated_points) that no arc of its problem holds already."""
    extra_p, extra_x = [], []
    for p in np.nonzero(np.any(np.isfinite(points), axis=1))[0].tolist():
        mine = sp == p
        spans = list(zip(lo[mine].tolist(), hi[mine].tolist(), strict=True))
        new = _unheld([float(x) for x in points[p] if math.isfinite(x)], spans)
        extra_p += [p] * len(new)
        extra_x += new
    if not extra_p:
        return sp, lo, hi
    xs = np.array(extra_x)
    return np.concatenate([sp, np.array(extra_p, dtype=sp.dtype)]), np.concatenate([lo, xs]), np.concatenate([hi, xs])


def limit_excess_at(K_row, theta4, lambda2, lambda6, lo_row, hi_row, psi) -> np.ndarray:
    """The largest excess of a joint of one problem over its limits at arm angles psi (M,) (precise form; < 0:
    every joint inside by that margin), a tangent joint at the +-pi cut with its other sign where that is nearer
    (within_limits_at_cut: excess <= LIMIT_TOL_RAD is that test); t4, constant, left out; inf at the singular
    fallback (its isolated points are isolated_points')."""
    q, flags = joints_from_coefficients(K_row[None], np.array([theta4]), np.array([lambda2]), np.array([lambda6]),
                                        np.asarray(psi, dtype=float)[None], precise=True, return_flags=True)
    q = q[0]
    e = np.maximum(lo_row - q, q - hi_row)
    alt = q - 2.0 * math.pi * np.sign(q)
    at_cut = TANGENT_JOINTS & (np.abs(np.abs(q) - math.pi) < CUT_TOL_RAD)
    e_alt = np.maximum(lo_row - alt, alt - hi_row) - (SEAM_FLIP_TOL_RAD - LIMIT_TOL_RAD)
    e = np.where(at_cut, np.minimum(e, e_alt), e)
    e[:, 3] = -math.inf
    out = np.max(e, axis=1)
    out[flags[0] != 0] = math.inf
    return out


def limit_excess(K_row, theta4, lambda2, lambda6, lo_row, hi_row, psi: float) -> float:
    """limit_excess_at at one arm angle psi."""
    return float(limit_excess_at(K_row, theta4, lambda2, lambda6, lo_row, hi_row, np.array([psi]))[0])


def pinched_points(K, theta4, lambda2, lambda6, lo, hi, bounds, feasible) -> np.ndarray:
    """Pinch points (P, M) (NaN padded): for each piece narrower than PINCH_PIECE_RAD that is infeasible, as are
    the nearest wide pieces on either side (cyclic), the arm angle within PINCH_REACH_RAD of it with the smallest
    limit_excess, where that is within LIMIT_TOL_RAD (see PINCH_PIECE_RAD). Padding (pieces from +pi) is skipped.
    The kernel's add_pinched is the same search."""
    P, E = feasible.shape
    narrow = (bounds[:, 1:] - bounds[:, :-1]) < PINCH_PIECE_RAD
    cand = narrow & ~feasible & (bounds[:, :-1] < math.pi)
    pts: list[list[float]] = [[] for _ in range(P)]
    for p in np.nonzero(np.any(cand, axis=1))[0].tolist():
        args = (K[p], float(theta4[p]), float(lambda2[p]), float(lambda6[p]), lo[p], hi[p])
        for k in np.nonzero(cand[p])[0].tolist():
            before = (k - 1) % E
            while before != k and narrow[p, before]:
                before = (before - 1) % E
            after = (k + 1) % E
            while after != k and narrow[p, after]:
                after = (after + 1) % E
            if feasible[p, before] or feasible[p, after]:
                continue  # next to an arc: its end is there
            a, b = float(bounds[p, k]), float(bounds[p, k + 1])
            if limit_excess(*args, 0.5 * (a + b)) > PINCH_SKIP_RAD:
                continue
            _, _, x = _golden_section(lambda psi, args=args: limit_excess(*args, psi), a - PINCH_REACH_RAD,
                                      b + PINCH_REACH_RAD, PINCH_ITERS)
            if limit_excess(*args, x) <= LIMIT_TOL_RAD:
                pts[p].append((x + math.pi) % (2.0 * math.pi) - math.pi)
    M = max(len(r) for r in pts) if P else 0
    out = np.full((P, M), np.nan)
    for p, r in enumerate(pts):
        out[p, :len(r)] = r
    return out


def root_limits(lo, hi) -> tuple[np.ndarray, np.ndarray]:
    """The limits whose crossings are the partition's roots: [lo, hi] widened by ROOT_WIDEN_RAD short of +-pi."""
    return (np.where(lo > -math.pi, np.maximum(lo - ROOT_WIDEN_RAD, -math.pi), lo),
            np.where(hi < math.pi, np.minimum(hi + ROOT_WIDEN_RAD, math.pi), hi))


def limit_roots(K, lambda2, lambda6, lo, hi) -> np.ndarray:
    """All arm angles (P, 36) where some joint reaches a limit (widened by ROOT_WIDEN_RAD, root_limits), or jumps
    at a touching point (touch_roots) (NaN for roots that do not exist)."""
    lo, hi = root_limits(lo, hi)
    eqs = []
    for j, row in _COSINE:
        lam = lambda2 if j == 1 else lambda6
        z_lo, z_hi = cosine_bounds(lo[:, j], hi[:, j], lam)
        for z in (z_lo, z_hi):
            eqs.append((K[:, row, 0], K[:, row, 1], K[:, row, 2] - z))
    # With the singular fallback (t2 = 0 or t6 = 0 all along psi) joints 1 and 7 follow t1 + t3 and
    # t5 + t7, so their limit crossings are roots of those forms too; extra roots never hurt.
    for j, rn, rd in _TANGENT + _SUM:
        for lim in (lo[:, j], hi[:, j]):
            s, c = np.sin(lim), np.cos(lim)
            eqs.append(tuple(s * K[:, rd, i] - c * K[:, rn, i] for i in range(3)))
    A = np.stack([e[0] for e in eqs], axis=1)
    B = np.stack([e[1] for e in eqs], axis=1)
    C = np.stack([e[2] for e in eqs], axis=1)
    return np.concatenate([trig_roots(A, B, C, TANGENCY_TOL).reshape(K.shape[0], -1), touch_roots(K)], axis=1)


def seam_roots(K, lambda2, lambda6, lo, hi) -> np.ndarray:
    """Arm angles (P, 12) where a joint of the configuration is discontinuous (NaN padded); arcs are cut
    there. One rule for both back ends: pieces of a domain that meet at an arm angle are one arc only if
    every joint is continuous there. Between limit roots the closed forms are continuous except
    - where a tangent-type joint whose limits allow both +pi and -pi reaches +-pi: it would jump by 2 pi,
      i.e. turn 360 degrees (a limit, not a path); t = atan2(lam f_n, lam f_d) is at +-pi where f_n = 0
      and lam f_d < 0;
    - where t2 or t6 touches 0 or +-pi (touch_roots): joints 1, 3 (5, 7) jump by pi.
    """
    out = []
    for j, rn, rd in _TANGENT:
        both = (lo[:, j] <= -math.pi + SEAM_TOL_RAD) & (hi[:, j] >= math.pi - SEAM_TOL_RAD)
        lam = lambda2 if j < 3 else lambda6
        r = trig_roots(K[:, rn, 0], K[:, rn, 1], K[:, rn, 2])
        fd = K[:, rd, 0, None] * np.sin(r) + K[:, rd, 1, None] * np.cos(r) + K[:, rd, 2, None]
        out.append(np.where(both[:, None] & (lam[:, None] * fd < 0.0), r, np.nan))
    out.append(touch_roots(K))
    return np.concatenate(out, axis=1)


def elementary_arcs(K, theta4, lambda2, lambda6, lo, hi) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Partition [-pi, pi] at every limit root and classify each piece.

    Returns bounds (P, E+1), joint_ok (P, E, 7) and feasible (P, E) for problems P, with E = 37 arcs
    (zero-width padding where roots are missing).
    """
    P = K.shape[0]
    roots = limit_roots(K, lambda2, lambda6, lo, hi)
    roots = np.where(np.isnan(roots), math.pi, roots)
    bounds = np.concatenate([np.full((P, 1), -math.pi), np.sort(roots, axis=1), np.full((P, 1), math.pi)], axis=1)
    mids = 0.5 * (bounds[:, :-1] + bounds[:, 1:])
    q = joints_from_coefficients(K, theta4, lambda2, lambda6, mids, precise=False)
    joint_ok = (q >= lo[:, None, :] - LIMIT_TOL_RAD) & (q <= hi[:, None, :] + LIMIT_TOL_RAD)
    # A zero-width piece (double root, or padding) belongs to its neighbours only if both are feasible.
    # The neighbours are cyclic: -pi and pi are the same arm angle.
    zero = (bounds[:, 1:] - bounds[:, :-1]) < ZERO_WIDTH_RAD
    if np.any(zero):
        wide = ~zero
        # Nearest non-zero-width piece before and after each piece, around the circle.
        idx = np.arange(zero.shape[1])
        prev_idx = np.where(wide, idx, -1)
        prev_idx = np.maximum.accumulate(prev_idx, axis=1)
        last_wide = prev_idx[:, -1:]
        prev_idx = np.roll(prev_idx, 1, axis=1)
        prev_idx[:, :1] = last_wide
        prev_idx = np.where(prev_idx < 0, last_wide, prev_idx)
        big = zero.shape[1]
        next_idx = np.where(wide, idx, big)[:, ::-1]
        next_idx = np.minimum.accumulate(next_idx, axis=1)[:, ::-1]
        first_wide = next_idx[:, :1]
        next_idx = np.roll(next_idx, -1, axis=1)
        next_idx[:, -1:] = first_wide
        next_idx = np.where(next_idx >= big, first_wide, next_idx)
        prev_idx = np.clip(prev_idx, 0, big - 1)
        next_idx = np.clip(next_idx, 0, big - 1)
        rows = np.arange(P)[:, None]
        inherit = joint_ok[rows, prev_idx] & joint_ok[rows, next_idx]
        # Where the neighbours disagree the piece's own joints decide too (precise form): two joints that
        # reach a limit at one arm angle from opposite sides (q2 and q6 both on their upper limits) leave a
        # single feasible arm angle between two infeasible pieces, the piece between their roots. Not at the
        # singular fallback: its isolated points are isolated_points' (any split of the sums).
        rz, kz = np.nonzero(zero & ~np.all(inherit, axis=2))
        if rz.size:
            qz, fz = joints_from_coefficients(K[rz], theta4[rz], lambda2[rz], lambda6[rz], mids[rz, kz][:, None],
                                              precise=True, return_flags=True)
            own = within_limits_at_cut(qz[:, 0], lo[rz], hi[rz])
            inherit[rz, kz] |= own & (fz[:, :1] == 0)
        joint_ok = np.where(zero[:, :, None], inherit, joint_ok)
    feasible = np.all(joint_ok, axis=2)
    return bounds, joint_ok, feasible


def arcs_from_mask(bounds, feasible, seams=None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Connected feasible arcs of every problem, vectorized.

    Returns (problem index (Q,), lo (Q,), hi (Q,)); an arc through +-pi is one arc with hi > pi.
    seams (P, S) (NaN padded, see seam_roots): arcs are cut at these arm angles.
    """
    P, E = feasible.shape
    pad = np.zeros((P, 1), dtype=bool)
    prev = np.concatenate([pad, feasible[:, :-1]], axis=1)
    nxt = np.concatenate([feasible[:, 1:], pad], axis=1)
    sp, sk = np.nonzero(feasible & ~prev)
    ep, ek = np.nonzero(feasible & ~nxt)
    lo = bounds[sp, sk]
    hi = bounds[ep, ek + 1]
    # Merge the run that ends at +pi with the run that starts at -pi of the same problem.
    starts_at_minus_pi = lo <= -math.pi + 1e-15
    ends_at_pi = hi >= math.pi - 1e-15
    first_of_row = np.r_[True, sp[1:] != sp[:-1]]
    last_of_row = np.r_[sp[1:] != sp[:-1], True]
    wrap_first = first_of_row & starts_at_minus_pi & ~last_of_row
    if np.any(wrap_first):
        rows_first = {int(p): i for i, p in zip(np.nonzero(wrap_first)[0], sp[wrap_first], strict=True)}
        drop = np.zeros(lo.shape, dtype=bool)
        for i in np.nonzero(last_of_row & ends_at_pi)[0]:
            j = rows_first.get(int(sp[i]))
            if j is not None:
                hi[i] = hi[j] + 2.0 * math.pi
                drop[j] = True
        keep = ~drop
        sp, lo, hi = sp[keep], lo[keep], hi[keep]
    if seams is not None and np.any(np.isfinite(seams)):
        sp, lo, hi = split_arcs(sp, lo, hi, seams)
    return sp, lo, hi


def split_arcs(sp, lo, hi, seams) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Cut arcs (problem sp, lo, hi) at the seam angles of their problem (seams (P, S), NaN padded)."""
    out_p, out_lo, out_hi = [], [], []
    for p, a, b in zip(sp.tolist(), lo.tolist(), hi.tolist(), strict=True):
        finite = [float(r) for r in seams[p] if math.isfinite(r)]
        if b - a >= 2.0 * math.pi - FULL_CIRCLE_TOL and finite:
            # A full circle has no ends: cut at its first seam, one arc from there round to there + 2 pi,
            # then at the others (a seam at psi = +-pi included).
            ring = sorted({(r + math.pi) % (2.0 * math.pi) - math.pi for r in finite})
            a, b = ring[0], ring[0] + 2.0 * math.pi
            cuts = [c for c in ring[1:] if c > a + ZERO_WIDTH_RAD]
        else:
            cuts = [rr for r in finite for rr in (r, r + 2.0 * math.pi, r - 2.0 * math.pi)
                    if a + ZERO_WIDTH_RAD < rr < b - ZERO_WIDTH_RAD]
        # as the kernel: each cut more than ZERO_WIDTH_RAD beyond the last edge and short of the end
        edges = [a]
        for c in sorted(cuts):
            if edges[-1] + ZERO_WIDTH_RAD < c < b - ZERO_WIDTH_RAD:
                edges.append(c)
        edges.append(b)
        for x0, x1 in zip(edges[:-1], edges[1:], strict=True):
            if x1 - x0 > 0.0 or len(edges) == 2:  # an uncut arc is kept, a zero-width one too (as the kernel)
                out_p.append(p)
                out_lo.append(x0)
                out_hi.append(x1)
    return np.array(out_p, dtype=sp.dtype), np.array(out_lo), np.array(out_hi)


def tangent_kind(K, j_rows) -> str:
    """'periodic' or 'monotonic' for a tangent-type joint (eq. 35: sign of a_t^2 + b_t^2 - c_t^2)."""
    rn, rd = j_rows
    an, bn, cn = K[rn]
    ad, bd, cd = K[rd]
    a_t, b_t, c_t = bd * cn - bn * cd, an * cd - ad * cn, an * bd - ad * bn
    return "periodic" if a_t ** 2 + b_t ** 2 - c_t ** 2 > 0 else "monotonic"


@dataclass
class FeasibleDomain:
    """The feasible arm angles of one pose and one configuration.

    intervals: the combined domain, sorted disjoint (lo, hi) in rad within [-pi, pi];
    per_joint[j]: the same for joint j alone (j = 0..6 for joints 1..7), with the fallback's split t3 = 0
    (t5 = 0) at singular arm angles: an isolated feasible arm angle (below) is feasible by another split,
    so it is in intervals but may be missing from per_joint of joints 1, 3, 5, 7;
    arcs: the connected pieces of the combined domain (a piece through +-pi is one arc, hi > pi), cut where
    a joint is discontinuous (seams): one arc is one continuous joint motion; an isolated feasible arm angle
    (an exactly singular touching point whose neighbours are infeasible, see isolated_points) is a
    zero-width interval and arc (x, x);
    kinds[j]: 'cosine', 'tangent-monotonic', 'tangent-periodic' or 'constant' (joint 4);
    seams: the arm angles (rad) inside the domain where a joint is discontinuous: a joint with +-180 degree
    limits reaches +-pi, or t2 / t6 touches 0 or +-pi (joints 1, 3 / 5, 7 jump by pi) (see seam_roots).
    """

    config: tuple
    intervals: list
    per_joint: list
    arcs: list = field(default_factory=list)
    kinds: list = field(default_factory=list)
    seams: list = field(default_factory=list)

    @property
    def empty(self) -> bool:
        return not self.intervals

    @property
    def measure_rad(self) -> float:
        return iv.measure(self.intervals)

    def contains(self, psi_rad: float, tol_rad: float = 0.0) -> bool:
        return iv.contains(self.intervals, psi_rad, tol_rad)

    def to_dict(self) -> dict:
        return {"config": list(self.config), "intervals_rad": [list(x) for x in self.intervals],
                "per_joint_rad": [[list(x) for x in pj] for pj in self.per_joint], "kinds": list(self.kinds)}


def domain_from_arcs(config, bounds_row, joint_ok_row, feasible_row, K_row, seams_row=None,
                     isolated_row=None) -> FeasibleDomain:
    per_joint = [iv.runs_from_mask(bounds_row, joint_ok_row[:, j]) for j in range(7)]
    intervals = iv.runs_from_mask(bounds_row, feasible_row)
    # isolated feasible arm angles (see isolated_points): zero-width intervals and arcs
    points = [] if isolated_row is None else _unheld(sorted(float(r) for r in isolated_row if math.isfinite(r)),
                                                     intervals)
    tangent = {int(j): (int(rn), int(rd)) for j, rn, rd in TANGENT_ROWS}
    kinds = []
    for j in range(7):
        if j in (1, 5):
            kinds.append("cosine")
        elif j == 3:
            kinds.append("constant")
        else:
            kinds.append("tangent-" + tangent_kind(K_row, tangent[j]))
    arcs = iv.to_arcs(intervals)
    seams = []
    if seams_row is not None and np.any(np.isfinite(seams_row)) and arcs:
        inside = [float(r) for r in seams_row if math.isfinite(r) and iv.contains(intervals, float(r))]
        seams = sorted(set(inside))
        if seams:
            sp, lo, hi = split_arcs(np.zeros(len(arcs), dtype=int), np.array([a for a, _ in arcs]),
                                    np.array([b for _, b in arcs]), np.array([seams]))
            arcs = [(float(a), float(b)) for a, b in zip(lo, hi, strict=True)]
    if points:
        intervals = sorted(intervals + [(x, x) for x in points])
        arcs = sorted(arcs + [(x, x) for x in points])
    return FeasibleDomain(tuple(int(c) for c in config), intervals, per_joint, arcs, kinds, seams)
