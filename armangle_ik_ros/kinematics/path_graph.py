"""The (point, arm angle) graph behind solve_path: numpy reference of its kernels.

One configuration (lambda2, lambda4, lambda6) is fixed along the path, so the joints of point k are a
function q_k(psi) of the arm angle alone (eq. 21-31). A motion is a sequence psi_0 .. psi_{N-1} with
every q_k(psi_k) within the joint limits and every step |q_k(psi_k) - q_{k-1}(psi_{k-1})| <= v_max dt_k,
joint by joint. The search walks the points in order and keeps, per point, a set of candidate arm angles:

- a uniform grid of M arm angles (the resolution, 2 pi / M rad);
- the exact ends of the feasible domain of the point (closed-form limit roots, Tables 2-4), so that a
  domain narrower than the grid still has candidates;
- the exact ends of the velocity windows of the reachable set's frontier: for a candidate at the edge of
  what point k-1 can reach, the arm angles of point k whose joints all lie within v_max dt of it form a
  feasible domain like any other (the window intersected with the limits is a joint interval, eq. 32-44),
  and its ends are where the reachable set of point k really ends. Where the grid loses the reachable set
  altogether (a corridor narrower than the grid), every reachable candidate's window is computed.

An edge joins two candidates of consecutive points when every joint steps by at most the window (checked
on the joints themselves, so every edge is a real, verified step). The forward pass is a Viterbi
recursion on these edges with the path objective, the backward pass reads the best path off.

The over-approximation (`cell_ranges`, `cells_reachable`) is what proves that no motion exists: it splits the
circle into the grid's cells, bounds every joint over each cell exactly (values at the cell ends, the
stationary points of eq. 35 and the sinusoid extremes inside, the +-pi cut), and joins two cells when
their joint ranges, widened by the window, overlap. Every real motion passes through joined cells, so an
empty layer there is a proof.

Every function here has a compiled twin in _path_fast.py (numba), held to the same answers by test_paths.py.
"""
from __future__ import annotations

import math

import numpy as np

from .arm_angle import (
    CS2,
    CS6,
    FD1,
    FD3,
    FD5,
    FD7,
    FN1,
    FN3,
    FN5,
    FN7,
    SD13,
    SD57,
    SN13,
    SN57,
    joints_from_coefficients,
)

PI = math.pi
TWO_PI = 2.0 * math.pi
# Rounding slack of every limit and window test (the solver's LIMIT_TOL_RAD): a joint this close to a
# bound counts as on it.
TOL_RAD = 1e-12
# The search's windows are v_max dt minus this, so that a step accepted with the rounding slack above
# still stays strictly within v_max dt.
WINDOW_MARGIN_RAD = 2e-12
# A tangent-type joint this close to +-pi sits on the atan2 cut: its value there has two names, +pi and
# -pi, and a candidate is kept under each name that the limits allow (so that a path can arrive at +pi
# from below without leaving it as -pi: that would be a turn through the seam).
SEAM_TOL_RAD = 1e-9
ROOT_TOL = 1e-14
TANGENT_JOINTS = (0, 2, 4, 6)
# (joint, numerator row, denominator row): eq. 33 for joints 1, 3, 5, 7, and t1 + t3, t5 + t7 (the
# singular fallback puts the sum on joints 1 and 7, so their limit crossings are roots of those too).
TANGENT_EQS = ((0, FN1, FD1), (2, FN3, FD3), (4, FN5, FD5), (6, FN7, FD7), (0, SN13, SD13), (6, SN57, SD57))
COSINE_EQS = ((1, CS2), (5, CS6))
# The 16 limit equations of a joint box, as index tables: cosine joints (lower/upper |t| of joint 2, then
# joint 6), then each tangent equation at its lower and upper bound.
_COS_ROW_OF_EQ = np.array([CS2, CS2, CS6, CS6])
_TAN_JOINT_OF_EQ = np.repeat([j for j, _, _ in TANGENT_EQS], 2)
_TAN_RN_OF_EQ = np.repeat([rn for _, rn, _ in TANGENT_EQS], 2)
_TAN_RD_OF_EQ = np.repeat([rd for _, _, rd in TANGENT_EQS], 2)
_TAN_UPPER = np.tile([False, True], len(TANGENT_EQS))
# Rows of the upper arm's direction e(psi) = (cos t1 sin t2, sin t1 sin t2, cos t2), the same for both lambda2.
ELBOW_ROWS = (FD1, FN1, CS2)


def wrap(x):
    return (x + PI) % TWO_PI - PI


def trig_roots(A, B, C):
    """Roots in [-pi, pi) of A sin psi + B cos psi + C = 0, elementwise: (...,) -> (..., 2), NaN if none."""
    R = np.hypot(A, B)
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        x = -C / R
    valid = (R > ROOT_TOL) & (np.abs(x) <= 1.0)
    s = np.arcsin(np.clip(np.where(valid, x, 0.0), -1.0, 1.0))
    phi = np.arctan2(B, A)
    r = wrap(np.stack([s - phi, PI - s - phi], axis=-1))
    return np.where(valid[..., None], r, np.nan)


def cosine_range(lo, hi, lam):
    """Allowed |t| range [m_lo, m_hi] of t = lam acos(.) within [lo, hi] (empty if m_lo > m_hi)."""
    if lam > 0:
        return np.maximum(lo, 0.0), np.minimum(hi, PI)
    return np.maximum(-hi, 0.0), np.minimum(-lo, PI)


# Band: how far the arm angle can move in one step ----------------------------------------------------
def step_bands(K, w_rad):
    """Largest |psi_k - psi_{k-1}| of any valid step (N,), rigorously, from the elbow.

    The upper arm's direction e_k(psi) = A_k sin psi + B_k cos psi + C_k (rows FD1, FN1, CS2) depends on
    t1, t2 only, and |de| <= |dt1| + |dt2|; so a valid step moves it by at most w1 + w2. On one pose,
    |e_k(psi) - e_k(psi')| = 2 rho_k |sin((psi - psi') / 2)| (rho_k = |A_k| = |B_k|, the elbow circle),
    and between poses e moves by at most |dC| + sqrt(|dA|^2 + |dB|^2) at a fixed psi. Hence
    2 rho_k |sin(dpsi / 2)| <= w1 + w2 + that drift. K (N, 14, 3), w_rad (N, 7): the step windows.
    band[0] is 0 (no step into point 0). pi where the elbow circle degenerates (stretched arm).
    """
    E = K[:, list(ELBOW_ROWS), :]                    # (N, 3 components, 3 coefficients)
    A, B, C = E[:, :, 0], E[:, :, 1], E[:, :, 2]
    rho = np.minimum(np.linalg.norm(A, axis=1), np.linalg.norm(B, axis=1))
    drift = np.zeros(len(K))
    if len(K) > 1:
        dA, dB, dC = np.diff(A, axis=0), np.diff(B, axis=0), np.diff(C, axis=0)
        drift[1:] = np.linalg.norm(dC, axis=1) + np.sqrt(np.sum(dA * dA, axis=1) + np.sum(dB * dB, axis=1))
    reach = w_rad[:, 0] + w_rad[:, 1] + drift
    with np.errstate(divide="ignore", invalid="ignore"):
        x = reach / (2.0 * rho) * (1.0 + 1e-9) + 1e-12
    band = np.where(x < 1.0, 2.0 * np.arcsin(np.minimum(x, 1.0)), PI)
    band[0] = 0.0
    return band


# Joints at candidates ---------------------------------------------------------------------------------
def layer_joints(K, t4, l2, l6, psi):
    """Joints (n, 7) of one point at arm angles psi (n,) (eq. 21-31, the solver's closed forms)."""
    return joints_from_coefficients(K[None], np.array([t4]), np.array([l2], dtype=float),
                                    np.array([l6], dtype=float), np.asarray(psi, dtype=float)[None])[0]


def grid_joints(K, t4, l2, l6, psi, mask):
    """Joints (L, M, 7) of L points (K (L, 14, 3), t4 (L,)) on the same arm angles psi (M,); NaN where
    mask (L, M) is False (arm angles outside the point's feasible domain: not worth evaluating)."""
    L = len(K)
    q = joints_from_coefficients(K, t4, np.full(L, float(l2)), np.full(L, float(l6)),
                                 np.broadcast_to(psi, (L, len(psi))))
    q[~mask] = np.nan
    return q


def domain_mask(psi, rows, starts, ends, L):
    """(L, M): grid arm angles psi (M,) inside a feasible run [starts, ends] of their point (rows)."""
    M = len(psi)
    # Each run covers the grid indices [first, last): a +1/-1 difference array per point, summed along.
    first = np.searchsorted(psi, starts, side="left")
    last = np.searchsorted(psi, ends, side="right")
    diff = np.zeros(L * (M + 1), dtype=np.int64)
    np.add.at(diff, rows * (M + 1) + first, 1)
    np.add.at(diff, rows * (M + 1) + last, -1)
    return np.cumsum(diff.reshape(L, M + 1), axis=1)[:, :M] > 0


def seam_names(psi, q, lo, hi):
    """Each candidate with a tangent joint on the +-pi cut under every name the limits allow.

    Returns (psi, q, origin) with the extra rows appended (origin: the input row of each output row): a
    candidate with m such joints becomes up to 2^m.
    """
    extra_psi, extra_q, extra_o = [], [], []
    near = np.abs(np.abs(q[:, TANGENT_JOINTS]) - PI) < SEAM_TOL_RAD
    rows = np.nonzero(np.any(near, axis=1))[0]
    for i in rows:
        names = [q[i].copy()]
        for jj, j in enumerate(TANGENT_JOINTS):
            if not near[i, jj]:
                continue
            alt = q[i, j] - TWO_PI if q[i, j] > 0.0 else q[i, j] + TWO_PI
            if lo[j] - TOL_RAD <= alt <= hi[j] + TOL_RAD:
                more = []
                for v in names:
                    u = v.copy()
                    u[j] = alt
                    more.append(u)
                names += more
        for v in names[1:]:
            extra_psi.append(psi[i])
            extra_q.append(v)
            extra_o.append(i)
    origin = np.arange(len(psi))
    if not extra_psi:
        return psi, q, origin
    return (np.concatenate([psi, np.array(extra_psi)]), np.concatenate([q, np.array(extra_q)]),
            np.concatenate([origin, np.array(extra_o, dtype=np.int64)]))


def node_costs(q, lo, hi, mid, half, beta):
    """beta ||(q - mid) / half|| (eq. 46-47's joint-limit term), +inf outside the limits."""
    inside = np.all((q >= lo - TOL_RAD) & (q <= hi + TOL_RAD), axis=1)
    f = beta * np.sqrt(np.sum(((q - mid) / half) ** 2, axis=1))
    return np.where(inside, f, np.inf)


# Exact windows ----------------------------------------------------------------------------------------
def window_candidates(K, t4, l2, l6, lo, hi, q_ref, center=None, band=PI):
    """Exact ends (and middles) of the feasible arm-angle sets of one point under P joint boxes.

    K (P, 14, 3), t4 (P,): the point of each box (one point may repeat); lo, hi (P, 7): joint boxes (a
    window v_max dt around a parent's joints, intersected with the limits, or the limits alone); q_ref
    (P, 7): the joints a name on the +-pi cut is chosen nearest to; center (P,), band: arm angles farther
    than band from center (circularly) are known to be outside (step_bands) and are not tested.
    Every arm angle where a joint meets its box is a root of a sin psi + b cos psi + c
    (eq. 34, 36-39); between roots all joints are continuous and inside or outside their boxes throughout,
    so each piece is decided at its middle, and each root itself is decided on its own (a feasible set can
    be a single arm angle, where two joints touch their bounds from opposite sides). Returns (rows, psi):
    for every run of feasible pieces and roots of box `row`, its two ends (the roots that close it) and its
    middle, grouped as all starts, all ends, all middles.
    """
    P = lo.shape[0]
    if P == 0:
        return np.zeros(0, dtype=np.int64), np.zeros(0)
    alive = (t4 >= lo[:, 3] - TOL_RAD) & (t4 <= hi[:, 3] + TOL_RAD)
    m_lo2, m_hi2 = cosine_range(lo[:, 1], hi[:, 1], l2)
    m_lo6, m_hi6 = cosine_range(lo[:, 5], hi[:, 5], l6)
    alive &= (m_lo2 <= m_hi2) & (m_lo6 <= m_hi6)
    z = np.cos(np.stack([m_hi2, m_lo2, m_hi6, m_lo6], axis=1))                      # (P, 4)
    Kc = K[:, _COS_ROW_OF_EQ]                                                          # (P, 4, 3)
    lim = np.where(_TAN_UPPER, hi[:, _TAN_JOINT_OF_EQ], lo[:, _TAN_JOINT_OF_EQ])        # (P, 12)
    s, c = np.sin(lim)[:, :, None], np.cos(lim)[:, :, None]
    Kt = s * K[:, _TAN_RD_OF_EQ] - c * K[:, _TAN_RN_OF_EQ]                            # (P, 12, 3)
    A = np.concatenate([Kc[:, :, 0], Kt[:, :, 0]], axis=1)
    B = np.concatenate([Kc[:, :, 1], Kt[:, :, 1]], axis=1)
    C = np.concatenate([Kc[:, :, 2] - z, Kt[:, :, 2]], axis=1)
    roots = trig_roots(A, B, C).reshape(P, -1)
    roots = np.sort(np.where(np.isnan(roots), PI, roots), axis=1)
    bounds = np.concatenate([np.full((P, 1), -PI), roots, np.full((P, 1), PI)], axis=1)   # (P, R + 2)
    mids = 0.5 * (bounds[:, :-1] + bounds[:, 1:])
    E = 2 * bounds.shape[1] - 1
    psi = np.empty((P, E))
    psi[:, 0::2] = bounds
    psi[:, 1::2] = mids
    # Deciding pieces needs no more than the plain closed forms (eq. 21-23 with acos, as the solver's
    # partition does); the candidates' joints are computed precisely later.
    q = joints_from_coefficients(K, t4, np.full(P, float(l2)), np.full(P, float(l6)), psi, precise=False)
    # The name on the cut nearest the reference.
    for j in TANGENT_JOINTS:
        v = q[:, :, j]
        alt = np.where(v > 0.0, v - TWO_PI, v + TWO_PI)
        nearer = np.abs(alt - q_ref[:, None, j]) < np.abs(v - q_ref[:, None, j])
        take = (np.abs(np.abs(v) - PI) < SEAM_TOL_RAD) & nearer
        q[:, :, j] = np.where(take, alt, v)
    feas = np.all((q >= lo[:, None, :] - TOL_RAD) & (q <= hi[:, None, :] + TOL_RAD), axis=2) & alive[:, None]
    if center is not None and band < PI:
        feas &= np.abs(wrap(psi - center[:, None])) <= band
    pad = np.zeros((P, 1), dtype=bool)
    starts = feas & ~np.concatenate([pad, feas[:, :-1]], axis=1)
    ends = feas & ~np.concatenate([feas[:, 1:], pad], axis=1)
    sr, sc = np.nonzero(starts)
    er, ec = np.nonzero(ends)
    # A run that starts (ends) inside a piece reaches to the root before (after) it: the root itself
    # tested outside (rounding, or a joint's name flipping on the cut there), the piece inside.
    a = psi[sr, sc - (sc % 2)]
    b = psi[er, ec + (ec % 2)]
    return np.concatenate([sr, sr, sr]), np.concatenate([a, b, 0.5 * (a + b)])


# Forward step -------------------------------------------------------------------------------------------
def relax(psi_p, q_p, C_p, psi_c, q_c, base_c, w_rad, band_rad, inv_scale, gamma):
    """One Viterbi step: best predecessor of each candidate of the current point.

    psi_p sorted (n_p,), q_p (n_p, 7), C_p (n_p,) costs so far (+inf: not reachable); psi_c, q_c, base_c:
    the current candidates and their node costs (+inf: infeasible). A step is valid when every joint
    moves by at most w_rad (7,) (plus the rounding slack); only predecessors within band_rad of arm angle
    (circularly) can be valid. Cost of a step: gamma ||dq * inv_scale||^2. Returns (C_c, back pointer or -1).
    """
    n_c = len(psi_c)
    C_c = np.full(n_c, np.inf)
    bp = np.full(n_c, -1, dtype=np.int64)
    r = np.nonzero(np.isfinite(C_p))[0]
    live = np.nonzero(np.isfinite(base_c))[0]
    if r.size == 0 or live.size == 0:
        return C_c, bp
    pc = psi_c[live]
    if band_rad >= PI:
        idx = np.broadcast_to(r, (len(live), len(r)))
        valid = np.ones(idx.shape, dtype=bool)
    else:
        pr = psi_p[r]
        ext_psi = np.concatenate([pr - TWO_PI, pr, pr + TWO_PI])
        ext_idx = np.concatenate([r, r, r])
        first = np.searchsorted(ext_psi, pc - band_rad, side="left")
        last = np.searchsorted(ext_psi, pc + band_rad, side="right")
        count = last - first
        width = int(count.max())
        if width == 0:
            return C_c, bp
        offs = np.arange(width)
        valid = offs[None, :] < count[:, None]
        idx = ext_idx[np.where(valid, first[:, None] + offs[None, :], 0)]
    dq = q_c[live][:, None, :] - q_p[idx]
    ok = valid & np.all(np.abs(dq) <= w_rad + TOL_RAD, axis=2)
    cost = C_p[idx] + gamma * np.sum((dq * inv_scale) ** 2, axis=2)
    cost = np.where(ok, cost, np.inf)
    j = np.argmin(cost, axis=1)
    best = cost[np.arange(len(live)), j]
    got = np.isfinite(best)
    C_c[live[got]] = base_c[live[got]] + best[got]
    bp[live[got]] = idx[np.arange(len(live)), j][got]
    return C_c, bp


def frontier(C):
    """Indices of the reachable candidates (sorted by arm angle) next to an unreachable one, circularly."""
    reach = np.isfinite(C)
    if reach.all():
        return np.zeros(0, dtype=np.int64)
    return np.nonzero(reach & ~(np.roll(reach, 1) & np.roll(reach, -1)))[0]


# Over-approximation on cells ----------------------------------------------------------------------------
def _cut_points(K, l2, l6):
    """Arm angles (sorted, finite) where a tangent-type joint of one point is on the +-pi cut (or at a 0/0
    point): f_n = 0 with lam f_d <= 0."""
    out = []
    for j, rn, rd in TANGENT_EQS[:4]:
        lam = l2 if j < 3 else l6
        z = trig_roots(np.array(K[rn, 0]), np.array(K[rn, 1]), np.array(K[rn, 2]))
        for x in z:
            if np.isfinite(x) and lam * (K[rd, 0] * math.sin(x) + K[rd, 1] * math.cos(x) + K[rd, 2]) <= 1e-9:
                out.append(float(x))
    return np.sort(np.array(out, dtype=float))


def layer_cells(K, t4, l2, l6, grid_psi, grid_q, lo, hi):
    """The cells of one point and exact bounds of every joint over each (for the over-approximation).

    Cells are the grid's (grid_psi sorted in [-pi, pi), grid_q (M, 7) its joints), split at every arm
    angle where a tangent-type joint passes the +-pi cut, so that no cell holds both names of a joint: a
    cell's range of each joint is one interval. The range comes from the cell's ends (a value on the cut
    named as the inside of the cell continues it, from the cell's middle), the stationary points of eq. 35
    and the sinusoid extremes (eq. 32) inside. A 0/0 point (t2 = 0 or t6 = 0, where the singular fallback
    reshapes t1, t3 or t5, t7) in a cell gives those joints their whole limit range; so does a cut left
    inside a cell (only within 1e-12 of an end). Returns (a, b, qmin, qmax): cell i is [a_i, b_i]
    (b_i may exceed pi for the cell that wraps), with 1e-9 rad of rounding margin on the bounds.
    """
    cuts = _cut_points(K, l2, l6)
    # A cut within 1e-12 of a grid point is at a cell end already.
    gap = np.abs(wrap(cuts[:, None] - grid_psi[None, :]))
    cuts = cuts[np.all(gap > 1e-12, axis=1)] if len(cuts) else cuts
    pts = np.concatenate([grid_psi, cuts])
    qpts = np.concatenate([grid_q, layer_joints(K, t4, l2, l6, cuts)]) if len(cuts) else grid_q
    order = np.argsort(pts, kind="stable")
    pts, qpts = pts[order], qpts[order]
    C = len(pts)
    a = pts
    b = np.r_[pts[1:], pts[0] + TWO_PI]
    q_a = qpts.copy()
    q_b = np.concatenate([qpts[1:], qpts[:1]])
    # Names on the cut, from the cell's middle.
    on_cut = np.abs(np.abs(q_a[:, TANGENT_JOINTS]) - PI) < SEAM_TOL_RAD
    on_cut |= np.abs(np.abs(q_b[:, TANGENT_JOINTS]) - PI) < SEAM_TOL_RAD
    need = np.nonzero(np.any(on_cut, axis=1))[0]
    q_m = np.zeros((C, 7))
    if len(need):
        q_m[need] = layer_joints(K, t4, l2, l6, wrap(0.5 * (a[need] + b[need])))
        for jj, j in enumerate(TANGENT_JOINTS):
            rows = need[on_cut[need, jj]]
            for q_end in (q_a, q_b):
                v = q_end[rows, j]
                q_end[rows, j] = np.where(np.abs(np.abs(v) - PI) < SEAM_TOL_RAD, np.copysign(PI, q_m[rows, j]), v)
    qmin = np.minimum(q_a, q_b)
    qmax = np.maximum(q_a, q_b)
    if len(need):
        qmin[need] = np.minimum(qmin[need], q_m[need])
        qmax[need] = np.maximum(qmax[need], q_m[need])
    width = b - a

    def inside(x, strict):
        """(R,) arm angles -> (R, C) whether each lies in each cell (NaN: never); strict: not within 1e-12
        of the cell's ends."""
        d = (x[:, None] - a[None, :]) % TWO_PI
        if strict:
            return (d > 1e-12) & (d < width[None, :] - 1e-12)
        return d <= width[None, :]

    full = np.zeros((C, 7), dtype=bool)
    for j, row in COSINE_EQS:
        lam = l2 if j == 1 else l6
        ka, kb, kc = K[row]
        peak = math.atan2(ka, kb)
        R = math.hypot(ka, kb)
        for x, f in ((peak, kc + R), (peak + PI, kc - R)):
            t = lam * math.acos(min(1.0, max(-1.0, f)))
            hit = inside(np.array([x]), False)[0]
            qmin[:, j] = np.where(hit, np.minimum(qmin[:, j], t), qmin[:, j])
            qmax[:, j] = np.where(hit, np.maximum(qmax[:, j], t), qmax[:, j])
        zero = (np.minimum(np.abs(qmin[:, j]), np.abs(qmax[:, j])) < 1e-6) | ((qmin[:, j] <= 0.0) & (qmax[:, j] >= 0.0))
        for jj in ((0, 2) if j == 1 else (4, 6)):
            full[:, jj] |= zero
    for j, rn, rd in TANGENT_EQS[:4]:
        lam = l2 if j < 3 else l6
        an, bn, cn = K[rn]
        ad, bd, cd = K[rd]
        z = trig_roots(np.array(an), np.array(bn), np.array(cn))
        fd = ad * np.sin(z) + bd * np.cos(z) + cd
        cut = np.where(np.isnan(z) | (lam * fd > 1e-9), np.nan, z)
        full[:, j] |= np.any(inside(cut, True), axis=0)
        st = trig_roots(np.array(bd * cn - bn * cd), np.array(an * cd - ad * cn), np.array(an * bd - ad * bn))
        for x in st:
            if not np.isfinite(x):
                continue
            sp, cp = math.sin(x), math.cos(x)
            t = math.atan2(lam * (an * sp + bn * cp + cn), lam * (ad * sp + bd * cp + cd))
            hit = inside(np.array([x]), False)[0]
            qmin[:, j] = np.where(hit, np.minimum(qmin[:, j], t), qmin[:, j])
            qmax[:, j] = np.where(hit, np.maximum(qmax[:, j], t), qmax[:, j])
    qmin = np.where(full, lo - 1.0, qmin) - 1e-9
    qmax = np.where(full, hi + 1.0, qmax) + 1e-9
    qmin[:, 3] = t4 - 1e-9
    qmax[:, 3] = t4 + 1e-9
    return a, b, qmin, qmax


def cells_feasible(qmin, qmax, lo, hi, box_lo=None, box_hi=None):
    """Cells of one point whose joint ranges meet the limits (and a box, e.g. the first window)."""
    ok = np.all((qmax >= lo - TOL_RAD) & (qmin <= hi + TOL_RAD), axis=1)
    if box_lo is not None:
        ok &= np.all((qmax >= box_lo - TOL_RAD) & (qmin <= box_hi + TOL_RAD), axis=1)
    return ok


def cells_step(a_p, b_p, reach_p, qmin_p, qmax_p, a_c, b_c, feas_c, qmin_c, qmax_c, w_rad, band_rad, ignore=-1):
    """Cells of the current point joined to a reachable cell of the previous one (over-approximation).

    Two cells are joined when they lie within band_rad of each other (circularly: the distance of their
    middles less their half widths) and, joint by joint, their ranges widened by the window overlap.
    ignore: a joint left out (-1: none). Cells are sorted by their start a.
    """
    out = np.zeros(len(a_c), dtype=bool)
    src = np.nonzero(reach_p)[0]
    cand = np.nonzero(feas_c)[0]
    if src.size == 0 or cand.size == 0:
        return out
    keep = np.ones(len(w_rad), dtype=bool)
    if ignore >= 0:
        keep[ignore] = False
    mid_p = 0.5 * (a_p[src] + b_p[src])
    half_p = 0.5 * (b_p[src] - a_p[src])
    mid_c = 0.5 * (a_c[cand] + b_c[cand])
    half_c = 0.5 * (b_c[cand] - a_c[cand])
    reach_rad = band_rad + half_c + float(half_p.max())
    if band_rad >= PI:
        first = np.zeros(len(cand), dtype=np.int64)
        count = np.full(len(cand), len(src))
        ext_idx = np.arange(len(src))
    else:
        ext_mid = np.concatenate([mid_p - TWO_PI, mid_p, mid_p + TWO_PI])
        ext_idx = np.tile(np.arange(len(src)), 3)
        first = np.searchsorted(ext_mid, mid_c - reach_rad, side="left")
        count = np.searchsorted(ext_mid, mid_c + reach_rad, side="right") - first
    width = int(count.max())
    if width == 0:
        return out
    for c0 in range(0, len(cand), 512):
        sl = slice(c0, c0 + 512)
        offs = np.arange(width)
        valid = offs[None, :] < count[sl, None]
        pi_ = ext_idx[np.where(valid, first[sl, None] + offs[None, :], 0)]
        d = np.abs(wrap(mid_c[sl, None] - mid_p[pi_])) - half_c[sl, None] - half_p[pi_]
        valid &= d <= band_rad
        p_idx = src[pi_]
        c_idx = cand[sl]
        ok = ((qmax_c[c_idx][:, None, :] >= qmin_p[p_idx] - w_rad - TOL_RAD)
              & (qmin_c[c_idx][:, None, :] <= qmax_p[p_idx] + w_rad + TOL_RAD))
        good = np.any(valid & np.all(ok[:, :, keep], axis=2), axis=1)
        out[c_idx[good]] = True
    return out


# Whole passes (the compiled twins run these as one call) ---------------------------------------------------
# Where a candidate came from (the layers carry it): the grid, a domain end, a frontier window, the rescue.
GRID, DOMAIN, WINDOW, RESCUE = 0, 1, 2, 3
# A split of the free sum at an exactly singular arm angle, nearest a parent's (trajectory._singular_layer).
SINGULAR = 4


def sorted_layer(K, t4, l2, l6, psi, q, kind, lo, hi, mid, half, beta):
    """Candidates of one point with their seam names, sorted by arm angle: (psi, q, kind, node cost)."""
    psi, q, origin = seam_names(psi, q, lo, hi)
    kind = kind[origin]
    order = np.argsort(psi, kind="stable")
    psi, q, kind = psi[order], q[order], kind[order]
    return psi, q, kind, node_costs(q, lo, hi, mid, half, beta)


def _merge(a, b):
    """Two layers (psi, q, kind, C, bp) as one, sorted by arm angle (a's rows first among equals)."""
    merged = [np.concatenate([x, y]) for x, y in zip(a, b, strict=True)]
    order = np.argsort(merged[0], kind="stable")
    return tuple(x[order] for x in merged)


def needs_window(fr, prev_psi, prev_kind, psi, kind, C):
    """Frontier candidates (indices fr into the previous point) whose exact window is needed: all but the
    domain ends whose continuation, the nearest domain end of this point, is reachable already (there the
    reachable set ends at the limits on both points, and the domain ends say exactly where)."""
    dom = np.nonzero(kind == DOMAIN)[0]
    out = []
    for p in fr:
        if prev_kind[p] == DOMAIN and len(dom):
            d = dom[int(np.argmin(np.abs(wrap(psi[dom] - prev_psi[p]))))]
            if np.isfinite(C[d]):
                continue
        out.append(p)
    return np.array(out, dtype=np.int64)


def _subsample(idx, cap):
    return idx if len(idx) <= cap else idx[np.linspace(0, len(idx) - 1, cap).astype(np.int64)]


def coarse_step(K, t4, l2, l6, grid_psi, grid_q, dom_psi, prev_psi, prev_q, prev_C, prev_kind, lo, hi, mid, half,
                beta, gamma, w, band, inv_scale, max_frontier, max_rescue):
    """One point of the grid pass: candidates (grid, domain ends), the Viterbi step, the exact windows of
    the frontier where needed (needs_window), and the rescue where the grid loses the reachable set.
    Returns the layer (psi, q, kind, C, back pointers)."""
    psi = np.concatenate([grid_psi, dom_psi])
    kind = np.concatenate([np.full(len(grid_psi), GRID), np.full(len(dom_psi), DOMAIN)])
    q = np.concatenate([grid_q, layer_joints(K, t4, l2, l6, dom_psi)])
    psi, q, kind, base = sorted_layer(K, t4, l2, l6, psi, q, kind, lo, hi, mid, half, beta)
    C, bp = relax(prev_psi, prev_q, prev_C, psi, q, base, w, band, inv_scale, gamma)
    layer = (psi, q, kind, C, bp)
    fr = _subsample(needs_window(frontier(prev_C), prev_psi, prev_kind, psi, kind, C), max_frontier)
    layer = _with_windows(layer, WINDOW, fr, K, t4, l2, l6, prev_psi, prev_q, prev_C, lo, hi, mid, half, beta,
                          gamma, w, band, inv_scale)
    if np.isfinite(layer[3]).any():
        return layer
    reach = _subsample(np.nonzero(np.isfinite(prev_C))[0], max_rescue)
    return _with_windows(layer, RESCUE, reach, K, t4, l2, l6, prev_psi, prev_q, prev_C, lo, hi, mid, half, beta,
                         gamma, w, band, inv_scale)


def coarse_block(K, t4, l2, l6, grid_psi, grid_q, dom_psi, dom_cuts, prev_psi, prev_q, prev_C, prev_kind, lo, hi,
                 mid, half, beta, gamma, w, band, inv_scale, max_frontier, max_rescue):
    """coarse_step over a block of L points (K (L, 14, 3), grid_q (L, M, 7), point i's domain candidates
    dom_psi[dom_cuts[i]:dom_cuts[i + 1]], w / inv_scale (L, 7), band (L,)), from the layer before it.
    Returns the layers flat: (psi, q, kind, C, bp, starts (L + 1,), dead) with layer i at
    [starts[i], starts[i + 1]) and dead the first layer of the block that reaches nothing (-1: none;
    the layers stop there)."""
    out = []
    for i in range(len(K)):
        layer = coarse_step(K[i], t4[i], l2, l6, grid_psi, grid_q[i], dom_psi[dom_cuts[i]:dom_cuts[i + 1]], prev_psi,
                            prev_q, prev_C, prev_kind, lo, hi, mid, half, beta, gamma, w[i], band[i], inv_scale[i],
                            max_frontier, max_rescue)
        out.append(layer)
        prev_psi, prev_q, prev_kind, prev_C, _ = layer
        if not np.isfinite(prev_C).any():
            break
    dead = len(out) - 1 if not np.isfinite(out[-1][3]).any() else -1
    starts = np.concatenate([[0], np.cumsum([len(layer[0]) for layer in out])])
    return tuple(np.concatenate([layer[j] for layer in out]) for j in range(5)) + (starts, dead)


def _with_windows(layer, kind_id, parents, K, t4, l2, l6, prev_psi, prev_q, prev_C, lo, hi, mid, half, beta, gamma,
                  w, band, inv_scale):
    """The layer with the exact window candidates of the given parents added (and relaxed)."""
    more = _parent_windows(K, t4, l2, l6, prev_psi[parents], prev_q[parents], lo, hi, w, band)
    if len(more) == 0:
        return layer
    psi2, q2, kind2, base2 = sorted_layer(K, t4, l2, l6, more, layer_joints(K, t4, l2, l6, more),
                                          np.full(len(more), kind_id), lo, hi, mid, half, beta)
    C2, bp2 = relax(prev_psi, prev_q, prev_C, psi2, q2, base2, w, band, inv_scale, gamma)
    return _merge(layer, (psi2, q2, kind2, C2, bp2))


def _parent_windows(K, t4, l2, l6, psi_parents, q_parents, lo, hi, w, band):
    """Window candidates of one point for parents (arm angles (P,), joints (P, 7)): boxes q_parent +- w
    within the limits, searched within band of the parent's arm angle."""
    P = len(q_parents)
    if P == 0:
        return np.zeros(0)
    _, psi = window_candidates(np.broadcast_to(K, (P,) + K.shape), np.full(P, t4), l2, l6,
                               np.maximum(lo, q_parents - w), np.minimum(hi, q_parents + w), q_parents,
                               psi_parents, band)
    return psi


def start_costs(q, base, q_start, start_mode, gamma, half, w0):
    """Point 0: node cost; start_mode 1 adds gamma ||(q - q_start) / half|| (least change from q_start),
    2 also keeps only candidates within the window w0 of q_start. A candidate outside the limits (its joints may
    be NaN, out of reach) keeps its inf: a NaN cost is what argmin picks, the motion of a one-point path."""
    C = base.copy()
    ok = np.isfinite(C)
    if start_mode >= 1:
        C[ok] += gamma * np.sqrt(np.sum(((q[ok] - q_start) / half) ** 2, axis=1))
    if start_mode == 2:
        C[ok] = np.where(np.all(np.abs(q[ok] - q_start) <= w0 + TOL_RAD, axis=1), C[ok], np.inf)
    return C


def tube_pass(K, t4, l2, l6, psi_path, q_path, offsets, lo, hi, mid, half, beta, gamma, w, band, inv_scale,
              q_start, start_mode):
    """Viterbi on a tube around a motion: each point's candidates are the motion's own (kept exactly, so
    the result is never worse) and psi_k + offsets. Returns the best motion (psi (n,), q (n, 7))."""
    n = len(psi_path)
    cand = wrap(psi_path[:, None] + offsets[None, :])                       # (n, T)
    Qc = joints_from_coefficients(K, t4, np.full(n, float(l2)), np.full(n, float(l6)), cand)
    layers = []
    prev = None
    kind = np.zeros(len(offsets) + 1, dtype=np.int64)
    for k in range(n):
        psi = np.concatenate([psi_path[k:k + 1], cand[k]])
        q = np.concatenate([q_path[k:k + 1], Qc[k]])
        psi, q, _, base = sorted_layer(K[k], t4[k], l2, l6, psi, q, kind, lo, hi, mid, half, beta)
        if k == 0:
            C, bp = start_costs(q, base, q_start, start_mode, gamma, half, w[0]), np.full(len(psi), -1)
        else:
            C, bp = relax(prev[0], prev[1], prev[2], psi, q, base, w[k], band[k], inv_scale[k], gamma)
        prev = (psi, q, C)
        layers.append((psi, q, bp))
    out_psi = np.empty(n)
    out_q = np.empty((n, 7))
    i = int(np.argmin(prev[2]))
    for k in range(n - 1, -1, -1):
        psi, q, bp = layers[k]
        out_psi[k], out_q[k] = psi[i], q[i]
        i = int(bp[i])
    return out_psi, out_q
