"""Compiled (numba) kernels of the solver: the same closed forms, domain and Algorithm 1 as
arm_angle.py / feasibility.py / search.py / solver.py, as scalar loops per pose.

The numpy modules are the reference; test_fast_kernel.py checks that both give the same answers.
numba is optional: without it (or with ARMANGLE_IK_NO_NUMBA=1) the solver uses the numpy path.
"""
from __future__ import annotations

import math
import os

import numpy as np

from .constants import (
    BAND_ITERS,
    BAND_SAMPLES,
    BAND_TOUCH_TOL,
    COSINE_ROWS,
    CROSSING_RAD,
    CS2,
    CS6,
    CUT_TOL_RAD,
    END_NEAR_RAD,
    FD1,
    FD3,
    FD5,
    FD7,
    FN1,
    FN3,
    FN5,
    FN7,
    FULL_CIRCLE_TOL,
    ISOLATED_GAP_RAD,
    LAST_ROW_TOL,
    LIMIT_TOL_RAD,
    NEAR_SINGULAR_SIN,
    ORTHONORMAL_TOL,
    PINCH_ITERS,
    PINCH_PIECE_RAD,
    PINCH_REACH_RAD,
    PINCH_SKIP_RAD,
    POLISH_STEP_MAX_RAD,
    POLISH_ULPS,
    REACH_TOL,
    ROOT_TOL,
    ROOT_WIDEN_RAD,
    SD13,
    SD57,
    SEAM_FLIP_TOL_RAD,
    SEAM_TOL_RAD,
    SHOULDER_TOL_M,
    SINGULAR_SIN,
    SN13,
    SN57,
    SUM_ROWS,
    TANGENCY_TOL,
    TANGENT_ROWS,
    TOUCH_TOL,
    ZERO_WIDTH_RAD,
)

AVAILABLE = False  # numba importable and not disabled: solve(backend="auto") then uses these kernels
UNAVAILABLE_WHY = ""
if os.environ.get("ARMANGLE_IK_NO_NUMBA", "") in ("1", "true", "yes"):
    UNAVAILABLE_WHY = "ARMANGLE_IK_NO_NUMBA is set"
else:
    try:
        from numba import njit, prange

        AVAILABLE = True
    except ImportError as _exc:  # pragma: no cover - numba is an optional accelerator
        UNAVAILABLE_WHY = f"numba is not importable: {_exc}"

PI = math.pi
TWO_PI = 2.0 * math.pi
HALF_PI = 0.5 * math.pi
COS_HALF_PI = math.cos(HALF_PI)  # 6.1e-17, what math.cos gives there
SEAM_SIGN_RAD = 1e-6           # a tangent joint this near +-pi sits at a seam: its sign is the one the arc continues
MAX_ROOTS = 32
N_CUTS = 12                    # seam cuts: 8 +-pi crossings of tangent joints, 4 touching points of t2 / t6
ARC_CAP = 2 * MAX_ROOTS + N_CUTS + 4   # partition pieces (<= 2 MAX_ROOTS + 1) plus the seam cuts
TAN_PI_8 = math.tan(math.pi / 8.0)
# atan(w) / w = 1 + t P(t), t = w^2 <= tan(pi/8)^2: least-squares fit of P (degree 10) on 600 Chebyshev nodes,
# in 50-digit arithmetic; max error of 1 + t P 6.0e-18 (< ulp / 18).
ATAN_POLY = np.array([-0.33333333333333187, 0.19999999999951815, -0.14285714280044026, 0.11111110776759447,
                      -0.09090897585414695, 0.07692057439988456, -0.06663075229586649, 0.05847696323165607,
                      -0.05038499894536994, 0.03804554892856584, -0.017887779925664465])

if AVAILABLE:
    # Kernels that allocate nothing are compiled without NRT reference counting (numba's _nrt=False): they
    # only borrow their caller's arrays, and the atomic incref/decref of every array argument and view was
    # a quarter of the solve time (perf, 2026-12-15). Where this numba lacks the flag, plain njit.
    try:
        from numba.core.cpu import CPUTargetOptions

        NO_RC = {"_nrt": False} if hasattr(CPUTargetOptions, "_nrt") else {}
    except ImportError:  # pragma: no cover - depends on the numba version
        NO_RC = {}

    @njit(cache=True, inline="always")
    def _wrap(x):
        return x - TWO_PI * math.floor((x + PI) / TWO_PI)

    @njit(cache=True, inline="always")
    def fast_atan2(y, x):
        """atan2(y, x) within 3 ulp of math.atan2, inlined: libm's atan2 was a fifth of the kernel's time
        (perf of an AOT build for this CPU, 2026-12-15), much of it call overhead and mispredicted branches.
        Octant reduction to z = min / max in [0, 1], then z > tan(pi/8) -> pi/4 + atan((z - 1) / (z + 1)), so
        |w| <= tan(pi/8), and atan(w) = w (1 + t P(t)), t = w^2 (ATAN_POLY). Zeros, infinities and NaN go to
        math.atan2, so its signed zeros and special cases hold."""
        ax = abs(x)
        ay = abs(y)
        if not (0.0 < ax + ay < math.inf):  # zeros, infinities, NaN (the sum carries a NaN)
            return math.atan2(y, x)
        mx = max(ax, ay)
        z = min(ax, ay) / mx
        base = 0.0
        if z > TAN_PI_8:
            z = (z - 1.0) / (z + 1.0)
            base = 0.25 * PI
        t = z * z
        p = ATAN_POLY[10]
        for i in range(9, -1, -1):
            p = p * t + ATAN_POLY[i]
        r = base + (z + z * t * p)
        if ay > ax:
            r = 0.5 * PI - r
        if x < 0.0:
            r = PI - r
        return math.copysign(r, y)

    @njit(cache=True, inline="always")
    def _mm3(A, B, C):
        for i in range(3):
            for j in range(3):
                C[i, j] = A[i, 0] * B[0, j] + A[i, 1] * B[1, j] + A[i, 2] * B[2, j]

    @njit(cache=True)
    def coefficients_one(T, d_bs, d_se, d_ew, d_wt, lam4, K):
        """Fill K (14, 3) for one pose and elbow branch; return theta4 (see arm_angle.coefficients)."""
        return _coefficients(T, d_bs, d_se, d_ew, d_wt, lam4, K, np.empty((14, 3, 3)))

    @njit(cache=True, **NO_RC)
    def _coefficients(T, d_bs, d_se, d_ew, d_wt, lam4, K, buf):
        """coefficients_one with buf (14, 3, 3) for the 3x3 work matrices."""
        ax, ay, az = T[0, 2], T[1, 2], T[2, 2]
        px = T[0, 3] - d_wt * ax
        py = T[1, 3] - d_wt * ay
        pz = T[2, 3] - d_wt * az - d_bs
        dist = math.sqrt(px * px + py * py + pz * pz)
        c4 = (dist * dist - d_se * d_se - d_ew * d_ew) / (2.0 * d_se * d_ew)
        c4 = min(1.0, max(-1.0, c4))
        t4 = lam4 * math.acos(c4)
        vx = d_ew * math.sin(t4)
        vz = d_se + d_ew * math.cos(t4)
        rho = math.hypot(px, py)
        t1 = math.atan2(py, px) if rho > 0.0 else 0.0  # exact for any rho > 0 (see arm_angle.coefficients)
        t2 = math.atan2(rho, pz) - math.atan2(vx, vz)
        c1, s1, c2, s2 = math.cos(t1), math.sin(t1), math.cos(t2), math.sin(t2)
        # R03_ref = Rz(t1) Ry(t2) Rx(-pi/2)
        RzRy = buf[0]
        RzRy[0, 0] = c1 * c2
        RzRy[0, 1] = -s1
        RzRy[0, 2] = c1 * s2
        RzRy[1, 0] = s1 * c2
        RzRy[1, 1] = c1
        RzRy[1, 2] = s1 * s2
        RzRy[2, 0] = -s2
        RzRy[2, 1] = 0.0
        RzRy[2, 2] = c2
        R0 = buf[1]
        for i in range(3):  # times Rx(-pi/2) = [[1,0,0],[0,0,1],[0,-1,0]]
            R0[i, 0] = RzRy[i, 0]
            R0[i, 1] = -RzRy[i, 2]
            R0[i, 2] = RzRy[i, 1]
        d = max(dist, SHOULDER_TOL_M)
        ux, uy, uz = px / d, py / d, pz / d
        U = buf[2]
        U[:, :] = 0.0
        U[0, 1] = -uz
        U[0, 2] = uy
        U[1, 0] = uz
        U[1, 2] = -ux
        U[2, 0] = -uy
        U[2, 1] = ux
        UU = buf[3]
        _mm3(U, U, UU)
        uu = buf[4]
        uvec = (ux, uy, uz)
        for i in range(3):
            for j in range(3):
                uu[i, j] = uvec[i] * uvec[j]
                UU[i, j] = -UU[i, j]
        As = buf[5]
        Bs = buf[6]
        Cs = buf[7]
        _mm3(U, R0, As)
        _mm3(UU, R0, Bs)
        _mm3(uu, R0, Cs)
        # R34^T = (Rz(t4) Rx(pi/2))^T; Rz(t4) Rx(pi/2) = [[c,0,s],[s,0,-c],[0,1,0]]
        c, s = math.cos(t4), math.sin(t4)
        R34t = buf[8]
        R34t[0, 0] = c
        R34t[0, 1] = s
        R34t[0, 2] = 0.0
        R34t[1, 0] = 0.0
        R34t[1, 1] = 0.0
        R34t[1, 2] = 1.0
        R34t[2, 0] = s
        R34t[2, 1] = -c
        R34t[2, 2] = 0.0
        R07 = T[:3, :3]
        tmp = buf[9]
        tmp2 = buf[10]
        W = buf[11:14]
        for m in range(3):
            S = As if m == 0 else (Bs if m == 1 else Cs)
            for i in range(3):
                for j in range(3):
                    tmp[i, j] = S[j, i]
            _mm3(R34t, tmp, tmp2)
            for i in range(3):
                for j in range(3):
                    W[m, i, j] = tmp2[i, 0] * R07[0, j] + tmp2[i, 1] * R07[1, j] + tmp2[i, 2] * R07[2, j]
            K[FN1, m] = -S[1, 1]
            K[FD1, m] = -S[0, 1]
            K[CS2, m] = -S[2, 1]
            K[FN3, m] = S[2, 2]
            K[FD3, m] = -S[2, 0]
            K[SN13, m] = S[1, 0] - S[0, 2]
            K[SD13, m] = S[0, 0] + S[1, 2]
            K[FN5, m] = W[m, 1, 2]
            K[FD5, m] = W[m, 0, 2]
            K[CS6, m] = W[m, 2, 2]
            K[FN7, m] = W[m, 2, 1]
            K[FD7, m] = -W[m, 2, 0]
            K[SN57, m] = W[m, 1, 0] - W[m, 0, 1]
            K[SD57, m] = W[m, 0, 0] + W[m, 1, 1]
        return t4

    @njit(cache=True, inline="always")
    def _row(K, r, s, c):
        return K[r, 0] * s + K[r, 1] * c + K[r, 2]

    @njit(cache=True, **NO_RC)
    def joints_one(K, t4, l2, l6, psi, precise, q):
        """Joints at one arm angle into q (7,) (see arm_angle.joints_from_coefficients).
        Returns the singular-fallback flags: 1 shoulder (theta3 = 0), 2 wrist (theta5 = 0)."""
        return joints_sc(K, t4, l2, l6, math.sin(psi), math.cos(psi), precise, q)

    @njit(cache=True, inline="always")
    def joints_sc(K, t4, l2, l6, s, c, precise, q):
        """joints_one given s = sin(psi), c = cos(psi)."""
        fn1 = _row(K, FN1, s, c)
        fd1 = _row(K, FD1, s, c)
        c2 = min(1.0, max(-1.0, _row(K, CS2, s, c)))
        fn3 = _row(K, FN3, s, c)
        fd3 = _row(K, FD3, s, c)
        fn5 = _row(K, FN5, s, c)
        fd5 = _row(K, FD5, s, c)
        c6 = min(1.0, max(-1.0, _row(K, CS6, s, c)))
        fn7 = _row(K, FN7, s, c)
        fd7 = _row(K, FD7, s, c)
        t1 = fast_atan2(l2 * fn1, l2 * fd1)
        t3 = fast_atan2(l2 * fn3, l2 * fd3)
        t5 = fast_atan2(l6 * fn5, l6 * fd5)
        t7 = fast_atan2(l6 * fn7, l6 * fd7)
        s2sq = fn1 * fn1 + fd1 * fd1  # sin^2 t2
        s6sq = fn5 * fn5 + fd5 * fd5
        if precise:
            s2 = math.sqrt(s2sq)
            s6 = math.sqrt(s6sq)
            if c2 > 0.0:
                t1 = _wrap(math.atan2(_row(K, SN13, s, c), _row(K, SD13, s, c)) - t3)
            if c6 > 0.0:
                t7 = _wrap(math.atan2(_row(K, SN57, s, c), _row(K, SD57, s, c)) - t5)
            t2 = l2 * math.atan2(s2, _row(K, CS2, s, c))
            t6 = l6 * math.atan2(s6, _row(K, CS6, s, c))
        else:
            t2 = l2 * math.acos(c2)
            t6 = l6 * math.acos(c6)
        flags = 0
        if s2sq < SINGULAR_SIN * SINGULAR_SIN and c2 > 0.0:
            t3 = 0.0
            t1 = math.atan2(_row(K, SN13, s, c), _row(K, SD13, s, c))
            flags |= 1
        if s6sq < SINGULAR_SIN * SINGULAR_SIN and c6 > 0.0:
            t5 = 0.0
            t7 = math.atan2(_row(K, SN57, s, c), _row(K, SD57, s, c))
            flags |= 2
        q[0] = t1
        q[1] = t2
        q[2] = t3
        q[3] = t4
        q[4] = t5
        q[5] = t6
        q[6] = t7
        return flags

    @njit(cache=True, **NO_RC)
    def _resolve_cut(q, lo, hi, qprev, has_prev):
        """See search.resolve_cut: a tangent joint at +-pi takes the value within the limits, or where both are,
        the one nearer q_prev (else +pi); clamped onto the limits (SEAM_FLIP_TOL_RAD)."""
        for j in (0, 2, 4, 6):
            if abs(abs(q[j]) - PI) < CUT_TOL_RAD:
                alt = q[j] - TWO_PI if q[j] > 0 else q[j] + TWO_PI
                if lo[j] - SEAM_FLIP_TOL_RAD <= alt <= hi[j] + SEAM_FLIP_TOL_RAD:
                    # the other sign if this one is outside the limits (a window [-pi, -pi + w]), else by preference
                    if not _in_limits(q[j], lo[j], hi[j]) or \
                            ((abs(alt - qprev[j]) < abs(q[j] - qprev[j])) if has_prev else alt > q[j]):
                        q[j] = min(max(alt, lo[j]), hi[j])

    @njit(cache=True, inline="always")
    def _objective(q, lo, hi, mid, ihalf, beta, gamma, qprev, has_prev):
        _resolve_cut(q, lo, hi, qprev, has_prev)
        acc = 0.0
        dacc = 0.0
        for j in range(7):
            if q[j] < lo[j] - LIMIT_TOL_RAD or q[j] > hi[j] + LIMIT_TOL_RAD:
                return np.inf
            x = (q[j] - mid[j]) * ihalf[j]
            acc += x * x
            if has_prev:
                dx = (q[j] - qprev[j]) * ihalf[j]
                dacc += dx * dx
        f = beta * math.sqrt(acc)
        if has_prev and gamma != 0.0:
            f += gamma * math.sqrt(dacc)
        return f

    @njit(cache=True, inline="always")
    def _amplitude(a, b):
        """hypot(a, b) of a sinusoid's coefficients as sqrt(a a + b b): libm's hypot (2.4 % of the kernel's
        samples) guards an over/underflow that these O(1) coefficients never reach."""
        return math.sqrt(a * a + b * b)

    @njit(cache=True, inline="always")
    def _add_roots(A, B, C, roots, m, tangency_tol=0.0):
        R = _amplitude(A, B)
        if R > ROOT_TOL:
            x = -C / R
            if abs(x) <= 1.0 + tangency_tol:  # a near miss of 0 by the extreme: a double root (TANGENCY_TOL)
                sx = math.asin(min(1.0, max(-1.0, x)))
                phi = math.atan2(B, A)
                roots[m] = _wrap(sx - phi)
                roots[m + 1] = _wrap(PI - sx - phi)
                return m + 2
        return m

    @njit(cache=True, **NO_RC)
    def _touch_points(K, out, m):
        """Append to out[m:] the arm angles where t2 or t6 touches 0 or +-pi (see feasibility.touch_roots);
        returns the new count."""
        for jj in range(2):
            row = COSINE_ROWS[jj, 1]
            ka, kb, kc = K[row, 0], K[row, 1], K[row, 2]
            R = _amplitude(ka, kb)
            if R > ROOT_TOL:
                peak = math.atan2(ka, kb)
                if abs(abs(kc + R) - 1.0) <= TOUCH_TOL:
                    out[m] = _wrap(peak)
                    m += 1
                if abs(abs(kc - R) - 1.0) <= TOUCH_TOL:
                    out[m] = _wrap(peak + PI)
                    m += 1
        return m

    @njit(cache=True, inline="always")
    def _cos_window(lo_j, hi_j, lam):
        """|t| range allowed for t = lam acos(.) within [lo_j, hi_j] (empty if first > second)."""
        if lam > 0:
            return max(lo_j, 0.0), min(hi_j, PI)
        return max(-hi_j, 0.0), min(-lo_j, PI)

    @njit(cache=True, inline="always")
    def _root_limits(lo_j, hi_j):
        """The limits whose crossings are the partition's roots: widened by ROOT_WIDEN_RAD short of +-pi
        (feasibility.root_limits)."""
        lw = max(lo_j - ROOT_WIDEN_RAD, -PI) if lo_j > -PI else lo_j
        hw = min(hi_j + ROOT_WIDEN_RAD, PI) if hi_j < PI else hi_j
        return lw, hw

    @njit(cache=True, inline="always")
    def _in_limits(x, lo_j, hi_j):
        return lo_j - LIMIT_TOL_RAD <= x <= hi_j + LIMIT_TOL_RAD

    @njit(cache=True, inline="always")
    def _in_limits_cut(x, lo_j, hi_j):
        """_in_limits, or x at the atan2 cut (+-pi) with its other sign within the limits as _resolve_cut takes it
        (a window [pi - w, pi] holds +pi, and x may be -pi)."""
        if _in_limits(x, lo_j, hi_j):
            return True
        if abs(abs(x) - PI) >= CUT_TOL_RAD:
            return False
        alt = x - TWO_PI if x > 0 else x + TWO_PI
        return lo_j - SEAM_FLIP_TOL_RAD <= alt <= hi_j + SEAM_FLIP_TOL_RAD

    @njit(cache=True, inline="always")
    def _joint_bits(q, flags, j, lo, hi, cut=False):
        """partition's mask bits of joint j from its lambda = +1 value q[j]: bit j, and bit 7 + j for the
        lambda = -1 value (atan2(-y, -x) = atan2(y, x) + pi, -acos(.); unchanged where the singular fallback
        fixed t3 = 0 (t5 = 0)). cut: a tangent joint at +-pi counts with either sign (_in_limits_cut)."""
        mk = 0
        tangent = j == 0 or j == 2 or j == 4 or j == 6
        if _in_limits_cut(q[j], lo[j], hi[j]) if cut and tangent else _in_limits(q[j], lo[j], hi[j]):
            mk |= 1 << j
        if j != 3:
            if j == 1 or j == 5:
                alt = -q[j]
            elif (flags & (1 if j < 3 else 2)) != 0:
                alt = q[j]
            else:
                alt = _wrap(q[j] + PI)
            if _in_limits_cut(alt, lo[j], hi[j]) if cut and tangent else _in_limits(alt, lo[j], hi[j]):
                mk |= 1 << (7 + j)
        return mk

    @njit(cache=True, inline="always")
    def _marginal(q, flags, j, lo, hi):
        """1 << j if a value of joint j (lambda = +-1, as _joint_bits) is within LIMIT_TOL_RAD of a limit: its
        verdict there is rounding's, and it can change where no root of the joint is (at the edge of the
        tolerance band, or on the far side of a tangency's double root), so partition evaluates the joint
        again on the next piece."""
        v = q[j]
        if j == 3:
            alt = v
        elif j == 1 or j == 5:
            alt = -v
        elif (flags & (1 if j < 3 else 2)) != 0:
            alt = v
        else:
            alt = _wrap(v + PI)
        for x in (v, alt):
            if abs(x - lo[j]) <= LIMIT_TOL_RAD or abs(x - hi[j]) <= LIMIT_TOL_RAD:
                return 1 << j
        return 0

    TANGENCY_TAG = 8  # partition's tag of a double root: joint index + this
    # A piece of the partition narrower than this is evaluated for every joint: its bounds' order, and so which
    # joint's root bounds it on which side, is within the roots' rounding (~1e-12 rad, more near a tangency).
    NARROW_PIECE_RAD = 1e-8

    @njit(cache=True)
    def partition(K, t4, lo, hi, bounds, masks):
        """See _partition (which takes its work arrays from the caller)."""
        return _partition(K, t4, lo, hi, bounds, masks, np.empty(2 * MAX_ROOTS),
                          np.empty(2 * MAX_ROOTS, dtype=np.int64), np.empty(7))

    @njit(cache=True, **NO_RC)
    def _partition(K, t4, lo, hi, bounds, masks, roots, tags, q):
        """Elementary arcs shared by the four (lambda2, lambda6) configurations of one elbow branch: every
        root at which any joint of any of them meets a limit (see feasibility.limit_roots), sorted into
        bounds. masks[k] says which joints are within their limits at piece k's midpoint: bit j for the
        lambda = +1 value of joint j, bit 7 + j for the lambda = -1 value (see _config_need, _joint_bits).
        Returns the number of pieces E.

        A joint's verdict can change only at one of its own roots, or where t2 (t6) touches 0 or +-pi (joints
        1, 3 (5, 7) jump by pi there, and the singular fallback reshapes them): so each piece re-evaluates,
        at its midpoint, only the joints whose roots bound it since the last evaluated piece, and all joints
        after a touching point or where the fallback applies (one joint instead of seven per piece), and again
        every joint whose last value was within LIMIT_TOL_RAD of a limit (_marginal: a verdict of rounding,
        which can change with no root; a tangency just beyond a limit has a double root, TANGENCY_TOL), and
        all of them on a piece narrower than NARROW_PIECE_RAD (the roots' order there is rounding's)."""
        # roots (2 MAX_ROOTS): 16 cosine + 24 tangent roots + 4 touching points; tags: the joint whose limit the
        # root is, -1 a touching point; q (7,): scratch
        m = 0
        for jj in range(2):
            j = COSINE_ROWS[jj, 0]
            row = COSINE_ROWS[jj, 1]
            # one sinusoid cos t = ka sin + kb cos + kc, up to four levels z (the windows of lambda = +-1;
            # limits symmetric about 0 give the same two twice: solved once)
            R = _amplitude(K[row, 0], K[row, 1])
            if R <= ROOT_TOL:
                continue
            phi = math.atan2(K[row, 1], K[row, 0])
            lw, hw = _root_limits(lo[j], hi[j])
            p_lo, p_hi = _cos_window(lw, hw, 1.0)
            n_lo, n_hi = _cos_window(lw, hw, -1.0)
            for w in range(4):
                if w < 2:
                    if p_lo > p_hi:
                        continue
                    z = math.cos(p_hi if w == 0 else p_lo)
                else:
                    if n_lo > n_hi or (p_lo <= p_hi and n_lo == p_lo and n_hi == p_hi):
                        continue
                    z = math.cos(n_hi if w == 2 else n_lo)
                x = (z - K[row, 2]) / R
                if abs(x) <= 1.0 + TANGENCY_TOL:  # an extreme just beyond the level: a double root there
                    sx = math.asin(min(1.0, max(-1.0, x)))
                    roots[m] = _wrap(sx - phi)
                    roots[m + 1] = _wrap(PI - sx - phi)
                    tags[m] = j
                    tags[m + 1] = j
                    if abs(x) >= 1.0:  # a double root: the piece before it is re-evaluated too
                        tags[m] = tags[m + 1] = j + TANGENCY_TAG
                    m += 2
        for e in range(6):
            tab = TANGENT_ROWS if e < 4 else SUM_ROWS
            ee = e if e < 4 else e - 4
            j, rn, rd = tab[ee, 0], tab[ee, 1], tab[ee, 2]
            if lo[j] <= -PI + LIMIT_TOL_RAD and hi[j] >= PI - LIMIT_TOL_RAD:
                continue  # limits -pi .. pi hold every value of an atan2: no root changes a verdict
            lw, hw = _root_limits(lo[j], hi[j])
            for lim in (lw, hw):
                sl, cl = math.sin(lim), math.cos(lim)
                m2 = _add_roots(sl * K[rd, 0] - cl * K[rn, 0], sl * K[rd, 1] - cl * K[rn, 1],
                                sl * K[rd, 2] - cl * K[rn, 2], roots, m, TANGENCY_TOL)
                tags[m:m2] = j
                if m2 == m + 2 and abs(roots[m] - roots[m + 1]) < ZERO_WIDTH_RAD:  # a double root (rounding
                    # may leave the two a few ulp apart)
                    tags[m] = tags[m + 1] = j + TANGENCY_TAG
                m = m2
        m2 = _touch_points(K, roots, m)  # joints 1, 3 (5, 7) jump there: a bound of the partition
        tags[m:m2] = -1
        m = m2
        # insertion sort of (root, tag) pairs (m <= 44)
        for i in range(1, m):
            r, tg = roots[i], tags[i]
            k = i - 1
            while k >= 0 and roots[k] > r:
                roots[k + 1] = roots[k]
                tags[k + 1] = tags[k]
                k -= 1
            roots[k + 1] = r
            tags[k + 1] = tg
        bounds[0] = -PI
        for i in range(m):
            bounds[1 + i] = roots[i]
        bounds[m + 1] = PI
        E = m + 1
        ALL = (1 << 7) - 1
        dirty = ALL
        mk = 0
        marg = 0  # joints whose last value was within the tolerance of a limit (_marginal)
        for k in range(E):
            if k > 0:
                dirty |= ALL if tags[k - 1] < 0 else 1 << (tags[k - 1] % TANGENCY_TAG)
            if k < E - 1 and tags[k] >= TANGENCY_TAG:
                # a double root ends this piece: the joint may sit within the tolerance of its limit here with
                # no root of its own since its last evaluation (a tangency from outside)
                dirty |= 1 << (tags[k] - TANGENCY_TAG)
            if bounds[k + 1] - bounds[k] < ZERO_WIDTH_RAD:
                # A zero-width piece takes its neighbours' verdict, or its own (precise form) where they
                # disagree (arcs_of_config): two joints reaching a limit at one arm angle from opposite sides
                # leave one feasible arm angle there. Not at the singular fallback: its isolated points are
                # add_isolated's (any split of the sums). q's other joints are not read again (_joint_bits).
                psi = 0.5 * (bounds[k] + bounds[k + 1])
                flags = joints_sc(K, t4, 1.0, 1.0, math.sin(psi), math.cos(psi), True, q)
                own = 0
                if flags == 0:
                    for j in range(7):
                        own |= _joint_bits(q, 0, j, lo, hi, True)
                masks[k] = own
                continue
            dirty |= marg
            if bounds[k + 1] - bounds[k] < NARROW_PIECE_RAD:
                dirty = ALL  # roots this close may be in the wrong order (rounding): every joint decides here
            psi = 0.5 * (bounds[k] + bounds[k + 1])
            s, c = math.sin(psi), math.cos(psi)
            if dirty != ALL:
                # the dirty joints alone, unless the piece is at the singular fallback (then all)
                for side in range(2):
                    if (dirty & (0b111 << (4 * side))) == 0:
                        continue
                    rn, rd, rc = (FN1, FD1, CS2) if side == 0 else (FN5, FD5, CS6)
                    fn = _row(K, rn, s, c)
                    fd = _row(K, rd, s, c)
                    if fn * fn + fd * fd < SINGULAR_SIN * SINGULAR_SIN and _row(K, rc, s, c) > 0.0:
                        dirty = ALL
                if dirty != ALL:
                    for j in (0, 1, 2, 4, 5, 6):
                        if (dirty & (1 << j)) == 0:
                            continue
                        if j == 1 or j == 5:
                            q[j] = math.acos(min(1.0, max(-1.0, _row(K, CS2 if j == 1 else CS6, s, c))))
                        else:
                            e = j // 2
                            q[j] = fast_atan2(_row(K, TANGENT_ROWS[e, 1], s, c), _row(K, TANGENT_ROWS[e, 2], s, c))
                        keep = 0
                        for b in (j, 7 + j):
                            keep |= 1 << b
                        mk = (mk & ~keep) | _joint_bits(q, 0, j, lo, hi)
                        marg = (marg & ~(1 << j)) | _marginal(q, 0, j, lo, hi)
            if dirty == ALL:
                flags = joints_sc(K, t4, 1.0, 1.0, s, c, False, q)
                mk = 0
                marg = 0
                for j in range(7):
                    mk |= _joint_bits(q, flags, j, lo, hi)
                    if j != 3:
                        marg |= _marginal(q, flags, j, lo, hi)
                if flags != 0:
                    masks[k] = mk
                    dirty = ALL  # the fallback's values hold at this midpoint only
                    continue
            masks[k] = mk
            dirty = 0
        return E

    @njit(cache=True, inline="always")
    def _config_need(l2, l6):
        """The bits of partition's masks that configuration (l2, ., l6) needs set."""
        need = 1 << 3
        for j in (0, 1, 2):
            need |= 1 << (j if l2 > 0 else 7 + j)
        for j in (4, 5, 6):
            need |= 1 << (j if l6 > 0 else 7 + j)
        return need

    @njit(cache=True, inline="always")
    def _wide(bounds, k):
        """Piece k has positive width (zero-width pieces take their neighbours' verdict)."""
        return bounds[k + 1] - bounds[k] >= ZERO_WIDTH_RAD

    @njit(cache=True, **NO_RC)
    def arcs_of_config(bounds, E, masks, l2, l6, lo, hi, arcs_lo, arcs_hi, ok):
        """Feasible arcs of one configuration on a shared partition (see feasibility.elementary_arcs and
        arcs_from_mask). Returns the count. ok (>= E,) bool: scratch."""
        for jj in range(2):
            j = COSINE_ROWS[jj, 0]
            mlo, mhi = _cos_window(lo[j], hi[j], l2 if jj == 0 else l6)
            if mlo > mhi:
                for k in range(E):
                    ok[k] = True  # no arm angle at all: nothing for add_pinched to search either
                return 0
        need = _config_need(l2, l6)
        any_wide = False
        for k in range(E):
            any_wide |= _wide(bounds, k)
        for k in range(E):
            if not any_wide or _wide(bounds, k):
                ok[k] = (masks[k] & need) == need
            else:  # zero width: feasible per joint if its wide neighbours (cyclic) are, or it is itself
                p = (k - 1) % E
                while not _wide(bounds, p):
                    p = (p - 1) % E
                nx = (k + 1) % E
                while not _wide(bounds, nx):
                    nx = (nx + 1) % E
                ok[k] = (((masks[p] & masks[nx]) | masks[k]) & need) == need
        n_arcs = 0
        k = 0
        while k < E:
            if ok[k]:
                start = k
                while k + 1 < E and ok[k + 1]:
                    k += 1
                arcs_lo[n_arcs] = bounds[start]
                arcs_hi[n_arcs] = bounds[k + 1]
                n_arcs += 1
            k += 1
        if n_arcs >= 2 and ok[0] and ok[E - 1]:
            arcs_hi[n_arcs - 1] = arcs_hi[0] + TWO_PI
            for i in range(n_arcs - 1):
                arcs_lo[i] = arcs_lo[i + 1]
                arcs_hi[i] = arcs_hi[i + 1]
            n_arcs -= 1
        return n_arcs

    @njit(cache=True)
    def domain_arcs(K, t4, l2, l6, lo, hi, arcs_lo, arcs_hi):
        """Feasible arcs of one configuration; returns their number (written to arcs_lo/arcs_hi)."""
        if t4 < lo[3] - LIMIT_TOL_RAD or t4 > hi[3] + LIMIT_TOL_RAD:
            return 0
        bounds = np.empty(ARC_CAP)
        masks = np.empty(ARC_CAP, dtype=np.int64)
        E = partition(K, t4, lo, hi, bounds, masks)
        ok = np.empty(ARC_CAP, dtype=np.bool_)
        n = arcs_of_config(bounds, E, masks, l2, l6, lo, hi, arcs_lo, arcs_hi, ok)
        cut_x = np.empty(N_CUTS)
        cut_fd = np.empty(N_CUTS)
        cut_j = np.empty(N_CUTS, dtype=np.int64)
        n_cut = branch_cuts(K, lo, hi, cut_x, cut_fd, cut_j, np.empty(2))
        n = cut_at_seams(l2, l6, arcs_lo, arcs_hi, n, cut_x, cut_fd, cut_j, n_cut, np.empty(N_CUTS))
        q = np.empty(7)
        n = add_isolated(K, t4, l2, l6, lo, hi, arcs_lo, arcs_hi, n, cut_x, cut_j, n_cut, q)
        return add_pinched(K, t4, l2, l6, lo, hi, bounds, E, ok, arcs_lo, arcs_hi, n, q)

    @njit(cache=True, **NO_RC)
    def _fk_error(d, alpha, q, Td):
        """Forward kinematics (eq. 1-2) of q and its errors against Td: (pos m, angle rad, Frobenius).
        The transform's rows 0-2 are kept in scalars (row 3 stays 0 0 0 1)."""
        t00, t01, t02, t03 = 1.0, 0.0, 0.0, 0.0
        t10, t11, t12, t13 = 0.0, 1.0, 0.0, 0.0
        t20, t21, t22, t23 = 0.0, 0.0, 1.0, 0.0
        for j in range(7):
            ct, st = math.cos(q[j]), math.sin(q[j])
            a = alpha[j]
            # an SRS arm's alphas are +-pi/2 and 0: libm's cos / sin of them as constants (same bits)
            if a == HALF_PI or a == -HALF_PI:
                ca, sa = COS_HALF_PI, math.copysign(1.0, a)
            elif a == 0.0:
                ca, sa = 1.0, 0.0
            else:
                ca, sa = math.cos(a), math.sin(a)
            dj = d[j]
            t00, t01, t02, t03 = (t00 * ct + t01 * st, -t00 * st * ca + t01 * ct * ca + t02 * sa,
                                  t00 * st * sa - t01 * ct * sa + t02 * ca, t02 * dj + t03)
            t10, t11, t12, t13 = (t10 * ct + t11 * st, -t10 * st * ca + t11 * ct * ca + t12 * sa,
                                  t10 * st * sa - t11 * ct * sa + t12 * ca, t12 * dj + t13)
            t20, t21, t22, t23 = (t20 * ct + t21 * st, -t20 * st * ca + t21 * ct * ca + t22 * sa,
                                  t20 * st * sa - t21 * ct * sa + t22 * ca, t22 * dj + t23)
        pos = math.sqrt((t03 - Td[0, 3]) ** 2 + (t13 - Td[1, 3]) ** 2 + (t23 - Td[2, 3]) ** 2)
        # Re = Td_R^T T_R, the entries the angle needs
        r00 = Td[0, 0] * t00 + Td[1, 0] * t10 + Td[2, 0] * t20
        r11 = Td[0, 1] * t01 + Td[1, 1] * t11 + Td[2, 1] * t21
        r22 = Td[0, 2] * t02 + Td[1, 2] * t12 + Td[2, 2] * t22
        r21 = Td[0, 2] * t01 + Td[1, 2] * t11 + Td[2, 2] * t21
        r12 = Td[0, 1] * t02 + Td[1, 1] * t12 + Td[2, 1] * t22
        r02 = Td[0, 0] * t02 + Td[1, 0] * t12 + Td[2, 0] * t22
        r20 = Td[0, 2] * t00 + Td[1, 2] * t10 + Td[2, 2] * t20
        r10 = Td[0, 1] * t00 + Td[1, 1] * t10 + Td[2, 1] * t20
        r01 = Td[0, 0] * t01 + Td[1, 0] * t11 + Td[2, 0] * t21
        sx = r21 - r12
        sy = r02 - r20
        sz = r10 - r01
        ang = math.atan2(0.5 * math.sqrt(sx * sx + sy * sy + sz * sz), 0.5 * (r00 + r11 + r22 - 1.0))
        fro = ((Td[0, 0] - t00) ** 2 + (Td[0, 1] - t01) ** 2 + (Td[0, 2] - t02) ** 2 + (Td[0, 3] - t03) ** 2
               + (Td[1, 0] - t10) ** 2 + (Td[1, 1] - t11) ** 2 + (Td[1, 2] - t12) ** 2 + (Td[1, 3] - t13) ** 2
               + (Td[2, 0] - t20) ** 2 + (Td[2, 1] - t21) ** 2 + (Td[2, 2] - t22) ** 2 + (Td[2, 3] - t23) ** 2
               + Td[3, 0] ** 2 + Td[3, 1] ** 2 + Td[3, 2] ** 2 + (Td[3, 3] - 1.0) ** 2)
        return pos, ang, math.sqrt(fro)

    @njit(cache=True)
    def precheck_one(T, geom):
        """Well-formedness and wrist reach of one pose (see solver.validate_poses / wrist_geometry).
        Returns (code, |p_SW|, cos t4, rho, max |R^T R - I|): code 0 ok, 1 invalid input, 2 wrist at the
        shoulder, 3 out of reach."""
        for i in range(4):
            for j in range(4):
                if not math.isfinite(T[i, j]):
                    return 1, 0.0, 0.0, 0.0, 0.0
        orth = 0.0
        for i in range(3):
            for j in range(3):
                dot = T[0, i] * T[0, j] + T[1, i] * T[1, j] + T[2, i] * T[2, j]
                orth = max(orth, abs(dot - (1.0 if i == j else 0.0)))
        if orth > ORTHONORMAL_TOL:
            return 1, 0.0, 0.0, 0.0, orth
        det = (T[0, 0] * (T[1, 1] * T[2, 2] - T[1, 2] * T[2, 1]) - T[0, 1] * (T[1, 0] * T[2, 2] - T[1, 2] * T[2, 0])
               + T[0, 2] * (T[1, 0] * T[2, 1] - T[1, 1] * T[2, 0]))
        if det <= 0.0 or abs(T[3, 0]) > LAST_ROW_TOL or abs(T[3, 1]) > LAST_ROW_TOL or abs(T[3, 2]) > LAST_ROW_TOL \
                or abs(T[3, 3] - 1.0) > LAST_ROW_TOL:
            return 1, 0.0, 0.0, 0.0, orth
        d_bs, d_se, d_ew, d_wt = geom[0], geom[1], geom[2], geom[3]
        px = T[0, 3] - d_wt * T[0, 2]
        py = T[1, 3] - d_wt * T[1, 2]
        pz = T[2, 3] - d_wt * T[2, 2] - d_bs
        dist = math.sqrt(px * px + py * py + pz * pz)
        c4 = (dist * dist - d_se * d_se - d_ew * d_ew) / (2.0 * d_se * d_ew)
        rho = math.hypot(px, py)
        if dist < SHOULDER_TOL_M:
            return 2, dist, c4, rho, orth
        if abs(c4) > 1.0 + REACH_TOL:
            return 3, dist, c4, rho, orth
        return 0, dist, c4, rho, orth

    @njit(cache=True, inline="always")
    def _in_arc(r, a, b):
        return (r - a) - TWO_PI * math.floor((r - a) / TWO_PI) <= b - a

    # Per elbow branch, the arc-independent parts of the joint-range analysis, so that a bound costs
    # only membership tests: per tangent joint (1, 3, 5, 7) the zeros of f_n (with f_d there) and the
    # stationary points of eq. 35 (with t there, for lambda = +1); per cosine joint (2, 6) the arm angles
    # and values of the sinusoid's maximum and minimum, and (48 + 2 e, 49 + 2 e) the |t| there, acos of the
    # clipped values, once per branch rather than once per arc; (52 + e) a tangent joint's t between its two
    # stationary points (which side of them its whole-circle range lies, see _config_bound).
    N_SPEC = 56

    @njit(cache=True, **NO_RC)
    def branch_spec(K, spec, roots):
        """Fill spec (N_SPEC,) for one branch (see above); roots (2,): scratch."""
        for e in range(4):
            rn = TANGENT_ROWS[e, 1]
            rd = TANGENT_ROWS[e, 2]
            an, bn, cn = K[rn, 0], K[rn, 1], K[rn, 2]
            ad, bd, cd = K[rd, 0], K[rd, 1], K[rd, 2]
            o = 10 * e
            m = _add_roots(an, bn, cn, roots, 0)
            spec[o] = m
            for i in range(m):
                spec[o + 1 + 2 * i] = roots[i]
                spec[o + 2 + 2 * i] = ad * math.sin(roots[i]) + bd * math.cos(roots[i]) + cd
            m = _add_roots(bd * cn - bn * cd, an * cd - ad * cn, an * bd - ad * bn, roots, 0)
            spec[o + 5] = m
            for i in range(m):
                sp, cp = math.sin(roots[i]), math.cos(roots[i])
                spec[o + 6 + 2 * i] = roots[i]
                spec[o + 7 + 2 * i] = math.atan2(an * sp + bn * cp + cn, ad * sp + bd * cp + cd)
            if m == 2:
                pm = 0.5 * (roots[0] + roots[1])
                sp, cp = math.sin(pm), math.cos(pm)
                spec[52 + e] = math.atan2(an * sp + bn * cp + cn, ad * sp + bd * cp + cd)
        for e in range(2):
            row = COSINE_ROWS[e, 1]
            ka, kb, kc = K[row, 0], K[row, 1], K[row, 2]
            R = _amplitude(ka, kb)
            peak = math.atan2(ka, kb)
            o = 40 + 4 * e
            spec[o] = peak
            spec[o + 1] = kc + R
            spec[o + 2] = peak + PI
            spec[o + 3] = kc - R
            spec[48 + 2 * e] = math.acos(min(1.0, kc + R))
            spec[49 + 2 * e] = math.acos(max(-1.0, kc - R))

    @njit(cache=True, inline="always")
    def _norm_bound(acc, dacc, has_prev, beta, gamma):
        """beta |x| (+ gamma |x - x_prev| with q_prev) from the bounds' sums of squared gaps acc, dacc."""
        lb = beta * math.sqrt(acc)
        if has_prev:
            lb += gamma * math.sqrt(dacc)
        return lb

    @njit(cache=True, inline="always")
    def _safe_bound(lb):
        """A bound lowered past its rounding (1e-9 relative, 1e-12 absolute), never below 0: what every bound
        returns, so that a piece whose true minimum equals the best value is never pruned by round-off."""
        return max(0.0, lb * (1.0 - 1e-9) - 1e-12)

    @njit(cache=True, inline="always")
    def _gap2(tmin, tmax, c, ih):
        """((distance from c to [tmin, tmax]) * ih)^2, ih = 1 / half range: the least normalized squared gap of a
        joint whose range is [tmin, tmax] from its reference c (the limits' middle or q_prev), the bounds' term
        per joint (bounds multiply by the inverse: their 1e-9 margin covers its rounding, the divisions cost)."""
        if tmin > c:
            x = (tmin - c) * ih
            return x * x
        if tmax < c:
            x = (c - tmax) * ih
            return x * x
        return 0.0

    @njit(cache=True, **NO_RC)
    def bound_from_ends(spec, qa, qb, a, b, l2, l6, lo, hi, mid, ihalf, qprev, has_prev, beta, gamma):
        """Lower bound of the search objective on [a, b] given the joints qa, qb at its ends (same
        configuration): each joint's exact range there, from the ends and the interior critical points.
        Returns 0 (no pruning) where the range analysis does not hold: at the singular fallback."""
        acc = 0.0
        dacc = 0.0
        for j in range(7):
            lam = l2 if j < 3 else l6
            tmin = min(qa[j], qb[j])
            tmax = max(qa[j], qb[j])
            if j == 1 or j == 5:
                o = 40 if j == 1 else 44
                oa = 48 if j == 1 else 50
                if _in_arc(spec[o], a, b):
                    t = lam * spec[oa]
                    tmin = min(tmin, t)
                    tmax = max(tmax, t)
                if _in_arc(spec[o + 2], a, b):
                    t = lam * spec[oa + 1]
                    tmin = min(tmin, t)
                    tmax = max(tmax, t)
                if min(abs(tmin), abs(tmax)) < 1e-6 or (tmin < 0.0 < tmax):
                    return 0.0  # t2 (t6) near 0: the fallback may reshape t1, t3 (t5, t7)
            elif j != 3:
                e = j // 2  # joints 1, 3, 5, 7 -> spec blocks 0..3
                o = 10 * e
                for i in range(int(spec[o])):
                    if _in_arc(spec[o + 1 + 2 * i], a, b) and lam * spec[o + 2 + 2 * i] <= 1e-9:
                        tmin = lo[j]  # passes the atan2 cut or a 0/0 point: whole limit range
                        tmax = hi[j]
                for i in range(int(spec[o + 5])):
                    if _in_arc(spec[o + 6 + 2 * i], a, b):
                        t = spec[o + 7 + 2 * i]
                        if lam < 0:
                            t = _wrap(t + PI)
                        tmin = min(tmin, t)
                        tmax = max(tmax, t)
            ih = ihalf[j]
            acc += _gap2(tmin, tmax, mid[j], ih)
            if has_prev:
                dacc += _gap2(tmin, tmax, qprev[j], ih)
        return _safe_bound(_norm_bound(acc, dacc, has_prev, beta, gamma))

    @njit(cache=True, **NO_RC)
    def _side_fix(K, t4, l2, l6, psi, direction, q, qi):
        """At an arc end where a tangent joint is at +-pi (a seam, or the atan2 cut), take the sign of
        +-pi that the arc's interior continues (direction +1: the arc lies above psi), not a rounding
        error's: the joint ranges of the bounds must follow the joint's continuous motion."""
        near = False
        for e in range(4):
            if abs(q[TANGENT_ROWS[e, 0]]) > PI - SEAM_SIGN_RAD:
                near = True
        if not near:
            return
        joints_one(K, t4, l2, l6, psi + direction * SEAM_SIGN_RAD, False, qi)
        for e in range(4):
            j = TANGENT_ROWS[e, 0]
            if abs(q[j]) > PI - SEAM_SIGN_RAD and q[j] * qi[j] < 0.0:
                q[j] = q[j] - TWO_PI if q[j] > 0.0 else q[j] + TWO_PI

    SING_RAW_SIN = 1e-12  # |sin t2| (|sin t6|) at a singular end above this: its own atan2 values are resolved

    @njit(cache=True, **NO_RC)
    def _one_sided(K, t4, l2, l6, x, side, flags, q_at, q):
        """The joints a piece continues at a singular end x (fallback flags there) into q, for its box: SIDE_RAD
        inside (side +1: the piece lies above x), except t1, t3 (t5, t7) wherever their own closed form at x is
        resolved -- the pair not singular there (q_at: the joints at x), and a singular pair whose |sin t| at x
        is a near miss above SING_RAW_SIN: such pairs still turn in that last SIDE_RAD (by ~1e-2 rad at |sin t|
        ~ 5e-12 and 1e-8), and a box of the joints 1e-9 rad inside pruned a dip 4e-10 rad from x (answered
        3.8e-3 rad from q_prev). At an exact zero the one-sided values move only ~SIDE_RAD there."""
        joints_one(K, t4, l2, l6, x + side * SIDE_RAD, False, q)
        sx, cx = math.sin(x), math.cos(x)
        for e in range(2):
            ia = 4 * e
            ib = ia + 2
            if (flags >> e) & 1 == 0:
                q[ia] = q_at[ia]
                q[ib] = q_at[ib]
                continue
            lam = l2 if e == 0 else l6
            fn = _row(K, TANGENT_ROWS[2 * e, 1], sx, cx)
            fd = _row(K, TANGENT_ROWS[2 * e, 2], sx, cx)
            if fn * fn + fd * fd >= SING_RAW_SIN * SING_RAW_SIN:
                q[ia] = fast_atan2(lam * fn, lam * fd)
                q[ib] = fast_atan2(lam * _row(K, TANGENT_ROWS[2 * e + 1, 1], sx, cx),
                                   lam * _row(K, TANGENT_ROWS[2 * e + 1, 2], sx, cx))

    @njit(cache=True, **NO_RC)
    def _ends_bound(K, t4, l2, l6, spec, a, b, fa, fb, lo, hi, mid, ihalf, qprev, has_prev, beta, gamma, qa, qb,
                    qi):
        """_arc_bound from the ends' joints qa, qb already evaluated (fallback flags fa, fb): a singular end's
        one-sided joints, the +-pi sign the arc's inside continues, then bound_from_ends."""
        if fa != 0:
            _put(qi, qa)
            _one_sided(K, t4, l2, l6, a, 1.0, fa, qi, qa)
        if fb != 0:
            _put(qi, qb)
            _one_sided(K, t4, l2, l6, b, -1.0, fb, qi, qb)
        _side_fix(K, t4, l2, l6, a, 1.0, qa, qi)
        _side_fix(K, t4, l2, l6, b, -1.0, qb, qi)
        return (bound_from_ends(spec, qa, qb, a, b, l2, l6, lo, hi, mid, ihalf, qprev, has_prev, beta, gamma),
                fa | (fb << 2))

    @njit(cache=True, **NO_RC)
    def _arc_bound(K, t4, l2, l6, spec, a, b, lo, hi, mid, ihalf, qprev, has_prev, beta, gamma, qa, qb, qi):
        """window_bound on a whole arc; also returns the singular-fallback flags at its ends (a's in bits 0-1,
        b's in bits 2-3), where qa / qb hold the one-sided joints, not the end's own; qi (7,): scratch."""
        fa = joints_one(K, t4, l2, l6, a, False, qa)
        fb = joints_one(K, t4, l2, l6, b, False, qb)
        return _ends_bound(K, t4, l2, l6, spec, a, b, fa, fb, lo, hi, mid, ihalf, qprev, has_prev, beta, gamma, qa,
                           qb, qi)

    @njit(cache=True, **NO_RC)
    def window_bound(K, t4, l2, l6, spec, a, b, lo, hi, mid, ihalf, qprev, has_prev, beta, gamma, qa, qb, qi):
        """Lower bound of the objective on [a, b]; qa, qb receive the joints the arc continues at its ends
        (one-sided, SIDE_RAD inside, where an end is a singular point: t2 or t6 = 0); qi (7,): scratch."""
        return _arc_bound(K, t4, l2, l6, spec, a, b, lo, hi, mid, ihalf, qprev, has_prev, beta, gamma, qa, qb,
                          qi)[0]

    @njit(cache=True)
    def search_arc(K, t4, l2, l6, a0, b0, lo, hi, mid, ihalf, qprev, has_prev, Td, d, alpha, opts, q,
                   bound_total, spec):
        """Algorithm 1 on one arc (see search.interval_search) and the FK/limit check of its optimum.
        Writes the joints into q; returns (total objective, psi, fallback flags), total = inf if nothing
        verified (psi = nan if the search itself was cut short).

        bound_total: the best total of the arcs searched before. Once this arc's best is no better and the
        lower bound on its remaining window exceeds it, the rest of the search cannot change the answer
        and is skipped (returns inf)."""
        if b0 <= a0:  # an isolated feasible arm angle: nothing to sample, only its best split to check
            return _finalize(K, t4, l2, l6, a0, lo, hi, mid, ihalf, qprev, has_prev, Td, d, alpha, opts, q)
        beta, gamma = opts[1], opts[2]
        n = int(opts[3])
        eps = opts[4]
        a, b = a0, b0
        full = b0 - a0 >= TWO_PI - FULL_CIRCLE_TOL
        psi_opt = 0.5 * (a + b)
        f_opt = np.inf
        skip_left = False
        skip_right = False
        for it in range(200):
            h = (b - a) / (n - 1)
            # A window end that is a sample taken before (the best sample's neighbour in the last pass, or
            # an arc end, sampled in the first pass) cannot beat f_opt: skipping it changes nothing.
            m_best = -1
            m0 = 1 if skip_left else 0
            # Equally spaced samples: sin/cos by rotating through h (angle addition) instead of per sample.
            sa, ca = math.sin(a + h * m0), math.cos(a + h * m0)
            sh, ch = math.sin(h), math.cos(h)
            for mm in range(m0, n - 1 if skip_right else n):
                psi = a + h * mm
                joints_sc(K, t4, l2, l6, sa, ca, False, q)
                sa, ca = sa * ch + ca * sh, ca * ch - sa * sh
                f = _objective(q, lo, hi, mid, ihalf, beta, gamma, qprev, has_prev)
                if f < f_opt:
                    f_opt = f
                    psi_opt = psi
                    m_best = mm
            if h <= eps:
                break
            if it == 1 and f_opt >= bound_total:
                w_lo = max(psi_opt - h, a0) if not full else psi_opt - h
                w_hi = min(psi_opt + h, b0) if not full else psi_opt + h
                qa = np.empty(7)
                qb = np.empty(7)
                qi = np.empty(7)
                if window_bound(K, t4, l2, l6, spec, w_lo, w_hi, lo, hi, mid, ihalf, qprev, has_prev, beta,
                                gamma, qa, qb, qi) > bound_total:
                    return np.inf, np.nan, 0
            if full:  # a full circle has no ends: the window may cross +-pi
                a = psi_opt - h
                b = psi_opt + h
                skip_left = m_best >= 1
                skip_right = 0 <= m_best <= n - 2
            else:
                a = psi_opt - h
                b = psi_opt + h
                skip_left = m_best >= 1 or a <= a0
                skip_right = (0 <= m_best <= n - 2) or b >= b0
                a = max(a, a0)
                b = min(b, b0)
        if not f_opt < np.inf:
            return np.inf, np.nan, 0
        return _finalize(K, t4, l2, l6, psi_opt, lo, hi, mid, ihalf, qprev, has_prev, Td, d, alpha, opts, q)

    @njit(cache=True, **NO_RC)
    def _pair_objective(q, lo, hi, mid, ihalf, beta, gamma, qprev, has_prev):
        for j in range(7):
            if q[j] < lo[j] - LIMIT_TOL_RAD or q[j] > hi[j] + LIMIT_TOL_RAD:
                return np.inf
        return _norm_objective(q, mid, ihalf, beta, gamma, qprev, has_prev)

    @njit(cache=True, inline="always")
    def _norm_objective(q, mid, ihalf, beta, gamma, qprev, has_prev):
        """The objective without the limits (resplit_singular's splits keep their own pair within them)."""
        acc = 0.0
        dacc = 0.0
        for j in range(7):
            x = (q[j] - mid[j]) * ihalf[j]
            acc += x * x
            if has_prev:
                dx = (q[j] - qprev[j]) * ihalf[j]
                dacc += dx * dx
        f = beta * math.sqrt(acc)
        if has_prev and gamma != 0.0:
            f += gamma * math.sqrt(dacc)
        return f

    @njit(cache=True, **NO_RC)
    def resplit_singular(q, flags, lo, hi, mid, ihalf, beta, gamma, qprev, has_prev):
        """See search.split_objective_min: where only t1 + t3 (t5 + t7) is defined, the split of the sum with
        the lowest objective within the limits (golden section between the limits' middle's and q_prev's
        projections on each line t_a + t_b = S + 2 pi k); the fallback's split if nothing beats it.
        Candidates are tried in q itself (only t_a, t_b change), the best split is left there; they are scored
        without the limits, as the numpy reference scores them: with both pairs singular, the other pair's
        fallback split may be outside them until its own turn (which made every split score inf)."""
        c = q
        g = (math.sqrt(5.0) - 1.0) / 2.0
        for pair in range(2):
            if (flags & (1 << pair)) == 0:
                continue
            ia = 0 if pair == 0 else 4
            ib = 2 if pair == 0 else 6
            best_a, best_b = q[ia], q[ib]
            f_best = _pair_objective(q, lo, hi, mid, ihalf, beta, gamma, qprev, has_prev)
            total_w = _wrap(q[ia] + q[ib])
            wa = ihalf[ib] * ihalf[ib] / (ihalf[ia] * ihalf[ia] + ihalf[ib] * ihalf[ib])
            for k in range(-1, 2):
                total = total_w + TWO_PI * k
                s_lo = max(lo[ia], total - hi[ib])
                s_hi = min(hi[ia], total - lo[ib])
                if s_lo > s_hi:
                    continue
                s_mid = min(max(mid[ia] + wa * (total - mid[ia] - mid[ib]), s_lo), s_hi)
                s_prev = s_mid
                if has_prev:
                    s_prev = min(max(qprev[ia] + wa * (total - qprev[ia] - qprev[ib]), s_lo), s_hi)
                a = min(s_mid, s_prev)
                b = max(s_mid, s_prev)
                x1 = b - g * (b - a)
                x2 = a + g * (b - a)
                c[ia], c[ib] = x1, total - x1
                f1 = _norm_objective(c, mid, ihalf, beta, gamma, qprev, has_prev)
                c[ia], c[ib] = x2, total - x2
                f2 = _norm_objective(c, mid, ihalf, beta, gamma, qprev, has_prev)
                for _ in range(60 if b > a else 0):
                    if f1 <= f2:
                        b, x2, f2 = x2, x1, f1
                        x1 = b - g * (b - a)
                        c[ia], c[ib] = x1, total - x1
                        f1 = _norm_objective(c, mid, ihalf, beta, gamma, qprev, has_prev)
                    else:
                        a, x1, f1 = x1, x2, f2
                        x2 = a + g * (b - a)
                        c[ia], c[ib] = x2, total - x2
                        f2 = _norm_objective(c, mid, ihalf, beta, gamma, qprev, has_prev)
                for r in range(3):
                    s_a = s_mid if r == 0 else (s_prev if r == 1 else (x1 if f1 <= f2 else x2))
                    c[ia], c[ib] = s_a, total - s_a
                    f = _norm_objective(c, mid, ihalf, beta, gamma, qprev, has_prev)
                    if f < f_best:
                        f_best = f
                        best_a, best_b = c[ia], c[ib]
            q[ia] = best_a
            q[ib] = best_b

    @njit(cache=True, **NO_RC)
    def _finalize(K, t4, l2, l6, psi, lo, hi, mid, ihalf, qprev, has_prev, Td, d, alpha, opts, q):
        """The joints at psi in their well-conditioned form (the plain one if rounding put that a hair
        outside a limit), the singular split, then the FK and limit check. Writes q; returns (total objective,
        psi wrapped, fallback flags), total = inf if the candidate does not verify."""
        aw, beta, gamma, pos_tol, rot_tol = opts[0], opts[1], opts[2], opts[5], opts[6]
        psi_w = _wrap(psi)
        # the joints at the very psi the search scored (wrapping first moves its last bits, and next to
        # t2 = 0 that can leave the fallback's band)
        flags = joints_one(K, t4, l2, l6, psi, True, q)
        _resolve_cut(q, lo, hi, qprev, has_prev)
        inside = True
        for j in range(7):
            inside &= lo[j] - LIMIT_TOL_RAD <= q[j] <= hi[j] + LIMIT_TOL_RAD
        if not inside and flags == 0:
            # (not at a singular point: there the plain form's acos puts t2 ~ 1e-8 off 0, and the split
            # below, moved along that error, would fail the FK check; the split finds the limits itself)
            flags = joints_one(K, t4, l2, l6, psi, False, q)
            _resolve_cut(q, lo, hi, qprev, has_prev)
        if flags != 0:
            resplit_singular(q, flags, lo, hi, mid, ihalf, beta, gamma, qprev, has_prev)
        for j in range(7):
            if not (lo[j] - LIMIT_TOL_RAD <= q[j] <= hi[j] + LIMIT_TOL_RAD):
                return np.inf, psi_w, flags
        for j in range(7):
            q[j] = min(max(q[j], lo[j]), hi[j])
        pos, ang, fro = _fk_error(d, alpha, q, Td)
        if pos > pos_tol or ang > rot_tol:
            return np.inf, psi_w, flags
        f = _pair_objective(q, lo, hi, mid, ihalf, beta, gamma, qprev, has_prev)
        return f + aw * fro, psi_w, flags

    @njit(cache=True, **NO_RC)
    def branch_cuts(K, lo, hi, cut_x, cut_fd, cut_j, roots):
        """Where a configuration of this elbow branch has a discontinuous joint (see cut_at_seams), once for
        its four configurations: the +-pi crossings of each tangent-type joint whose limits allow both +pi
        and -pi (f_n = 0; the joint of configuration lambda is at +-pi there where lambda f_d < 0: cut_fd
        holds f_d, cut_j the joint), then the touching points of t2 / t6 (cut_j = -1: every configuration).
        Returns the count (<= N_CUTS). roots (2,): scratch."""
        ns = 0
        for e in range(4):
            j, rn, rd = TANGENT_ROWS[e, 0], TANGENT_ROWS[e, 1], TANGENT_ROWS[e, 2]
            if lo[j] > -PI + SEAM_TOL_RAD or hi[j] < PI - SEAM_TOL_RAD:
                continue
            m = _add_roots(K[rn, 0], K[rn, 1], K[rn, 2], roots, 0)
            for i in range(m):
                cut_x[ns] = roots[i]
                cut_fd[ns] = _row(K, rd, math.sin(roots[i]), math.cos(roots[i]))
                cut_j[ns] = j
                ns += 1
        m = _touch_points(K, cut_x, ns)
        for i in range(ns, m):
            cut_fd[i] = 0.0
            cut_j[i] = -1
        return m

    @njit(cache=True, **NO_RC)
    def cut_at_seams(l2, l6, arcs_lo, arcs_hi, n, cut_x, cut_fd, cut_j, n_cut, seams):
        """Cut arcs where a joint is discontinuous (see feasibility.seam_roots): where a tangent-type joint whose
        limits allow both +pi and -pi reaches +-pi (passing there is a 360 degree turn of the real joint), and
        where t2 or t6 touches 0 or +-pi (joints 1, 3 / 5, 7 jump by pi); the candidates from branch_cuts.
        Returns the count. seams (N_CUTS,): scratch."""
        ns = 0
        for i in range(n_cut):
            j = cut_j[i]
            if j < 0 or (l2 if j < 3 else l6) * cut_fd[i] < 0.0:
                seams[ns] = cut_x[i]
                ns += 1
        if ns == 0:
            return n
        for i in range(n):
            a, b = arcs_lo[i], arcs_hi[i]
            if b - a >= TWO_PI - FULL_CIRCLE_TOL:
                # a full circle cut at its first seam: one arc from there round to there + 2 pi
                arcs_lo[i] = seams[0]
                arcs_hi[i] = seams[0] + TWO_PI
        k = 0
        while k < n:
            a, b = arcs_lo[k], arcs_hi[k]
            cut = np.inf
            for i in range(ns):
                x = a + (seams[i] - a) - TWO_PI * math.floor((seams[i] - a) / TWO_PI)
                if a + ZERO_WIDTH_RAD < x < b - ZERO_WIDTH_RAD and x < cut:
                    cut = x
            if cut < np.inf and n < arcs_lo.shape[0]:
                arcs_hi[k] = cut
                arcs_lo[n] = cut
                arcs_hi[n] = b
                n += 1
            else:
                k += 1
        return n

    @njit(cache=True, inline="always")
    def _splittable(total, lo_a, hi_a, lo_b, hi_b):
        """See feasibility.splittable."""
        for k in range(-1, 2):
            t = total + TWO_PI * k
            if max(lo_a, t - hi_b) <= min(hi_a, t - lo_b) + LIMIT_TOL_RAD:
                return True
        return False

    @njit(cache=True, **NO_RC)
    def add_isolated(K, t4, l2, l6, lo, hi, arcs_lo, arcs_hi, n, cut_x, cut_j, n_cut, q):
        """Append a zero-width arc [x, x] for each isolated feasible arm angle x that no arc holds (see
        feasibility.isolated_points: an exactly singular touching point where some split of t1 + t3 / t5 + t7
        is within the limits); the touching points are branch_cuts' cut_j = -1 entries. Returns the count.
        q (7,): scratch."""
        for i in range(n_cut):
            if cut_j[i] >= 0:
                continue
            x = cut_x[i]
            flags = joints_one(K, t4, l2, l6, x, True, q)
            if flags == 0:
                continue
            ok = True
            for j in (1, 3, 5):
                ok &= _in_limits(q[j], lo[j], hi[j])
            for pair in range(2):
                ia = 0 if pair == 0 else 4
                ib = ia + 2
                if (flags & (1 << pair)) != 0:
                    ok &= _splittable(q[ia] + q[ib], lo[ia], hi[ia], lo[ib], hi[ib])
                else:
                    ok &= _in_limits(q[ia], lo[ia], hi[ia]) and _in_limits(q[ib], lo[ib], hi[ib])
            if ok and not _held(x, arcs_lo, arcs_hi, n) and n < arcs_lo.shape[0]:
                arcs_lo[n] = x
                arcs_hi[n] = x
                n += 1
        return n

    @njit(cache=True, inline="always")
    def _held(x, arcs_lo, arcs_hi, n):
        """One of the first n arcs holds arm angle x, to ISOLATED_GAP_RAD (or x repeats an earlier point)."""
        for k in range(n):
            off = (x - arcs_lo[k]) - TWO_PI * math.floor((x - arcs_lo[k]) / TWO_PI)
            if off <= arcs_hi[k] - arcs_lo[k] + ISOLATED_GAP_RAD or off >= TWO_PI - ISOLATED_GAP_RAD:
                return True
        return False

    @njit(cache=True, **NO_RC)
    def _excess(K, t4, l2, l6, psi, lo, hi, q):
        """feasibility.limit_excess: the largest excess of a joint over its limits at psi (precise form), a
        tangent joint at the cut with its other sign where nearer; t4 left out; inf at the fallback."""
        if joints_one(K, t4, l2, l6, psi, True, q) != 0:
            return np.inf
        worst = -np.inf
        for j in (0, 1, 2, 4, 5, 6):
            x = q[j]
            e = max(lo[j] - x, x - hi[j])
            if (j == 0 or j == 2 or j == 4 or j == 6) and abs(abs(x) - PI) < CUT_TOL_RAD:
                alt = x - TWO_PI if x > 0 else x + TWO_PI
                e = min(e, max(lo[j] - alt, alt - hi[j]) - (SEAM_FLIP_TOL_RAD - LIMIT_TOL_RAD))
            worst = max(worst, e)
        return worst

    @njit(cache=True, **NO_RC)
    def add_pinched(K, t4, l2, l6, lo, hi, bounds, E, ok, arcs_lo, arcs_hi, n, q):
        """Append a zero-width arc at each pinch point that no arc holds (feasibility.pinched_points, the numpy
        reference, step for step): a piece of the partition narrower than PINCH_PIECE_RAD, infeasible (ok, from
        arcs_of_config) as are its nearest wide neighbours, searched by golden section of _excess over itself and
        PINCH_REACH_RAD on each side. Returns the count. q (7,): scratch."""
        g = (math.sqrt(5.0) - 1.0) / 2.0
        for k in range(E):
            if ok[k] or bounds[k + 1] - bounds[k] >= PINCH_PIECE_RAD or bounds[k] >= PI:
                continue
            before = (k - 1) % E
            while before != k and bounds[before + 1] - bounds[before] < PINCH_PIECE_RAD:
                before = (before - 1) % E
            after = (k + 1) % E
            while after != k and bounds[after + 1] - bounds[after] < PINCH_PIECE_RAD:
                after = (after + 1) % E
            if ok[before] or ok[after]:
                continue  # next to an arc: its end is there
            a, b = bounds[k], bounds[k + 1]
            if _excess(K, t4, l2, l6, 0.5 * (a + b), lo, hi, q) > PINCH_SKIP_RAD:
                continue
            a -= PINCH_REACH_RAD
            b += PINCH_REACH_RAD
            # search._golden_section
            x1, x2 = b - g * (b - a), a + g * (b - a)
            f1, f2 = _excess(K, t4, l2, l6, x1, lo, hi, q), _excess(K, t4, l2, l6, x2, lo, hi, q)
            for _ in range(PINCH_ITERS):
                if f1 <= f2:
                    b, x2, f2 = x2, x1, f1
                    x1 = b - g * (b - a)
                    f1 = _excess(K, t4, l2, l6, x1, lo, hi, q)
                else:
                    a, x1, f1 = x1, x2, f2
                    x2 = a + g * (b - a)
                    f2 = _excess(K, t4, l2, l6, x2, lo, hi, q)
            x, f = (x1, f1) if f1 <= f2 else (x2, f2)
            if f <= LIMIT_TOL_RAD:
                x = _wrap(x)
                if not _held(x, arcs_lo, arcs_hi, n) and n < arcs_lo.shape[0]:
                    arcs_lo[n] = x
                    arcs_hi[n] = x
                    n += 1
        return n

    # ---- the global search: branch and bound over monotone pieces, then local refinement -------------
    # Pieces: an unexpanded feasible arc (kind 0) or a piece of one between critical points (kind 1), on which
    # every joint is monotone, so that its exact range is that of its two end values (a box bound).
    D_LEAF = 0.1         # box diagonal (objective units) below which a piece is searched locally
    W_MIN_RAD = 1e-11    # narrowest piece that is still split
    PRUNE_TOL = 1e-13    # a piece whose bound is within this of the best cannot improve it (beyond rounding)
    POOL = 256
    SIDE_RAD = 1e-9      # one-sided limits at a singular critical point are taken this far from it
    N_CAND = 24

    # An arc end that rounding puts a hair past its limit is replaced by the nearest inside arm angle that
    # works: steps from 4 ulp, times 4, up to STEP_IN_MAX_RAD (the objective moves by its slope times the step).
    STEP_IN_MAX_RAD = 1e-9
    # A candidate whose search value is within this of the best verified total is verified too (_global_core):
    # the plain form the search scores is off by up to ~1e-7 next to t2 = 0 / t6 = 0 (END_NEAR_RAD)
    VERIFY_MARGIN = 1e-6

    @njit(cache=True, inline="always")
    def _first_inside_step(psi):
        return 4.0 * 2.220446049250313e-16 * max(1.0, abs(psi))

    @njit(cache=True, inline="always")
    def _put(dst, src):
        """dst[:] = src element by element (numba's array setitem may copy through a temporary, which needs
        the reference-counted allocator the NO_RC kernels do not have)."""
        for i in range(src.shape[0]):
            dst[i] = src[i]

    @njit(cache=True, inline="always")
    def _same7(x, y):
        for j in range(7):
            if x[j] != y[j]:
                return False
        return True

    @njit(cache=True, inline="always")
    def _push(cand_f, cand_psi, cand_ic, n_cand, f, psi, ic):
        """Record an improvement of the best value (the list is kept best last; when full, the oldest,
        worst entry goes). Returns the new count."""
        if n_cand == cand_f.shape[0]:
            for i in range(n_cand - 1):
                cand_f[i] = cand_f[i + 1]
                cand_psi[i] = cand_psi[i + 1]
                cand_ic[i] = cand_ic[i + 1]
            n_cand -= 1
        cand_f[n_cand] = f
        cand_psi[n_cand] = psi
        cand_ic[n_cand] = ic
        return n_cand + 1

    @njit(cache=True, inline="always")
    def _eval_f(K, t4, l2, l6, psi, lo, hi, mid, ihalf, beta, gamma, qprev, has_prev, q, qc):
        """The objective at psi; q receives the joints as the closed form gives them (the objective itself
        sees them with the +-pi cut resolved towards q_prev, see _resolve_cut)."""
        joints_sc(K, t4, l2, l6, math.sin(psi), math.cos(psi), False, q)
        _put(qc, q)
        return _objective(qc, lo, hi, mid, ihalf, beta, gamma, qprev, has_prev)

    @njit(cache=True, **NO_RC)
    def fallback_band(K, e, x):
        """The fallback's band (see BAND_SAMPLES) of t2 (e = 0) / t6 (e = 1) around x (a cos t2 / cos t6 maximum,
        lifted where the caller wants it): (lo, hi) where fn^2 + fd^2 < SINGULAR_SIN^2, lo > hi where there is
        none. fn, fd are linear in (sin, cos) of psi, so over the ~1e-10 rad of the band their squared norm is a
        quadratic in the offset: its minimum is found by three recentring steps, its level crossings in closed
        form (the second-order terms are ~1e-20 against SINGULAR_SIN)."""
        rn = FN1 if e == 0 else FN5
        rd = FD1 if e == 0 else FD5
        ua = vb = 0.0
        A = 0.0
        for _ in range(3):
            s, c = math.sin(x), math.cos(x)
            ua = _row(K, rn, s, c)
            vb = _row(K, rd, s, c)
            da = K[rn, 0] * c - K[rn, 1] * s
            db = K[rd, 0] * c - K[rd, 1] * s
            A = da * da + db * db
            if not A > 0.0:
                return 1.0, 0.0
            x -= (ua * da + vb * db) / A
        s, c = math.sin(x), math.cos(x)
        ua = _row(K, rn, s, c)
        vb = _row(K, rd, s, c)
        room = SINGULAR_SIN * SINGULAR_SIN - (ua * ua + vb * vb)
        if not room > 0.0:
            return 1.0, 0.0
        h = math.sqrt(room / A)
        return x - h, x + h

    @njit(cache=True, **NO_RC)
    def _band_value(excess, K, t4, l2, l6, psi, lo, hi, mid, ihalf, beta, gamma, qprev, has_prev, q):
        """The joints at psi in the precise form, the +-pi cut resolved, the best split where the fallback applies,
        into q; returns their objective (inf outside the limits; _finalize also retries the plain form and clamps
        onto the limits), or with excess their largest excess over the limits (rad, 0 within them)."""
        flags = joints_one(K, t4, l2, l6, psi, True, q)
        _resolve_cut(q, lo, hi, qprev, has_prev)
        if flags != 0:
            resplit_singular(q, flags, lo, hi, mid, ihalf, beta, gamma, qprev, has_prev)
        if not excess:
            return _pair_objective(q, lo, hi, mid, ihalf, beta, gamma, qprev, has_prev)
        ex = 0.0
        for j in range(7):
            ex = max(ex, lo[j] - q[j], q[j] - hi[j])
        return ex

    @njit(cache=True, inline="always")
    def _band_f(K, t4, l2, l6, psi, lo, hi, mid, ihalf, beta, gamma, qprev, has_prev, q):
        return _band_value(False, K, t4, l2, l6, psi, lo, hi, mid, ihalf, beta, gamma, qprev, has_prev, q)

    @njit(cache=True, inline="always")
    def _band_excess(K, t4, l2, l6, psi, lo, hi, mid, ihalf, beta, gamma, qprev, has_prev, q):
        return _band_value(True, K, t4, l2, l6, psi, lo, hi, mid, ihalf, beta, gamma, qprev, has_prev, q)

    @njit(cache=True, **NO_RC)
    def _band_golden(K, t4, l2, l6, a, b, iters, excess, lo, hi, mid, ihalf, beta, gamma, qprev, has_prev, q):
        """Golden section on [a, b] of _band_value(excess): the last two inner points and their values (x1, v1, x2,
        v2); search._golden_section's steps (numba cannot take the Python helper)."""
        g = (math.sqrt(5.0) - 1.0) / 2.0
        x1 = b - g * (b - a)
        x2 = a + g * (b - a)
        v1 = _band_value(excess, K, t4, l2, l6, x1, lo, hi, mid, ihalf, beta, gamma, qprev, has_prev, q)
        v2 = _band_value(excess, K, t4, l2, l6, x2, lo, hi, mid, ihalf, beta, gamma, qprev, has_prev, q)
        for _ in range(iters if b > a else 0):
            if v1 <= v2:
                b, x2, v2 = x2, x1, v1
                x1 = b - g * (b - a)
                v1 = _band_value(excess, K, t4, l2, l6, x1, lo, hi, mid, ihalf, beta, gamma, qprev, has_prev, q)
            else:
                a, x1, v1 = x1, x2, v2
                x2 = a + g * (b - a)
                v2 = _band_value(excess, K, t4, l2, l6, x2, lo, hi, mid, ihalf, beta, gamma, qprev, has_prev, q)
        return x1, v1, x2, v2

    @njit(cache=True, **NO_RC)
    def band_search(K, t4, l2, l6, spec, lo, hi, mid, ihalf, beta, gamma, qprev, has_prev, q):
        """The best arm angle of one configuration inside the fallback's bands of t2 and t6 (BAND_SAMPLES),
        whether or not the domain's arcs reach into them (the arcs are cut with the fallback's own split, which a
        band's best split need not share): (its objective (inf: no band, or none of it feasible), its psi,
        evaluations). The golden-section steps only where the other pair is next to its own singularity at the
        band's centre (|sin t| < NEAR_SINGULAR_SIN) or a neighbour of the best sample is infeasible: elsewhere
        every joint moves by at most ~|band| / 1e-5 (~2e-5 rad for a 2e-10 rad band) across it, smoothly, and the
        objective's least sample (an end of the band) is its minimum. Where no sample is feasible, the arm angle of
        the band with the smallest largest excess over the limits (golden section, PINCH_ITERS steps, as
        add_pinched) is the candidate if that excess is within LIMIT_TOL_RAD: window edges at a solution's own
        joints leave a sliver ~1e-12 rad wide there (not searched where every sample is beyond a limit by more than
        PINCH_SKIP_RAD)."""
        best_f = np.inf
        best_x = np.nan
        n_eval = 0
        for e in range(2):
            o = 40 + 4 * e
            if not abs(spec[o + 1] - 1.0) <= BAND_TOUCH_TOL:
                continue
            u, v = fallback_band(K, e, _wrap(spec[o]))
            if u > v:
                continue
            step = (v - u) / BAND_SAMPLES
            k_best = -1
            f_best = np.inf
            f_last = np.inf
            edge = False  # a neighbour of the best sample is infeasible
            for k in range(BAND_SAMPLES + 1):
                x = u + k * step if k < BAND_SAMPLES else v
                f = _band_f(K, t4, l2, l6, x, lo, hi, mid, ihalf, beta, gamma, qprev, has_prev, q)
                n_eval += 1
                if k == k_best + 1 and k_best >= 0 and f == np.inf:
                    edge = True
                if f < f_best:
                    f_best = f
                    k_best = k
                    edge = k > 0 and f_last == np.inf
                f_last = f
            if k_best < 0:
                ex_min = np.inf
                for k in range(BAND_SAMPLES + 1):
                    x = u + k * step if k < BAND_SAMPLES else v
                    ex_min = min(ex_min, _band_excess(K, t4, l2, l6, x, lo, hi, mid, ihalf, beta, gamma, qprev,
                                                      has_prev, q))
                n_eval += BAND_SAMPLES + 1
                if ex_min > PINCH_SKIP_RAD:
                    continue
                x1, e1, x2, e2 = _band_golden(K, t4, l2, l6, u, v, PINCH_ITERS, True, lo, hi, mid, ihalf, beta,
                                              gamma, qprev, has_prev, q)
                n_eval += PINCH_ITERS + 2
                x = x1 if e1 <= e2 else x2
                if min(e1, e2) <= LIMIT_TOL_RAD:
                    f = _band_f(K, t4, l2, l6, x, lo, hi, mid, ihalf, beta, gamma, qprev, has_prev, q)
                    n_eval += 1
                    if f < best_f:
                        best_f = f
                        best_x = x
                continue
            x_best = u + k_best * step if k_best < BAND_SAMPLES else v
            sc, cc = math.sin(0.5 * (u + v)), math.cos(0.5 * (u + v))
            rn, rd = (FN5, FD5) if e == 0 else (FN1, FD1)
            fo, do = _row(K, rn, sc, cc), _row(K, rd, sc, cc)
            if edge or fo * fo + do * do < NEAR_SINGULAR_SIN * NEAR_SINGULAR_SIN:
                x1, f1, x2, f2 = _band_golden(K, t4, l2, l6, max(u, x_best - step), min(v, x_best + step),
                                              BAND_ITERS, False, lo, hi, mid, ihalf, beta, gamma, qprev, has_prev, q)
                n_eval += BAND_ITERS + 2
                if f1 < f_best:
                    f_best, x_best = f1, x1
                if f2 < f_best:
                    f_best, x_best = f2, x2
            if f_best < best_f:
                best_f = f_best
                best_x = x_best
        return best_f, best_x, n_eval

    # f' at a piece end takes the one-sided limits (_singular_rates) where |sin t2| (|sin t6|) is below
    # SING_END_SIN and the end within ~SING_END_RAD of the point where it is 0 (|sin t| over its rate): the
    # closed-form rates lose ~1e-16 / sin^2 t there, the limits are first order in the distance. Only where
    # sin t really reaches 0 there (_passes_zero): where it stays a little above 0 (t6 ~ 1e-7 at the cos t6
    # extreme, still a touching point to TOUCH_TOL) the joints sweep by ~pi across a dip ~|sin t| wide, at
    # rates ~1 / |sin t| that the closed form gives to ~1e-16 / |sin t| and the limits miss entirely (they
    # once turned f' < 0 into f' > 0 beside such a dip and pruned the optimum 2e-9 rad from q_prev's psi).
    SING_END_SIN = 1e-6
    SING_END_RAD = 1e-6
    SING_ROUND = 1e-13   # |sin t| at the extreme at or below this: a true zero wherever psi is
    SING_MISS = 1e-11    # |sin t| at the extreme at or below this: a true zero (the coefficients' rounding gave up to
    #                      3e-14 at an exact t2 = 0 beside a stretched elbow)

    @njit(cache=True, **NO_RC)
    def _passes_zero(K, e, psi):
        """Whether |sin t2| (e = 0) or |sin t6| (e = 1) reaches 0 at the cos extreme nearest psi, to the
        precision the one-sided limits need at psi: the least |sin t| (hypot of eq. 18's / 26's terms at the
        extreme, exact to rounding) at most SING_MISS, or small against the curvature term of the rates at
        this distance (then the sweep past the origin is < 1e-3 of the rate)."""
        row = COSINE_ROWS[e, 1]
        rn, rd = TANGENT_ROWS[2 * e, 1], TANGENT_ROWS[2 * e, 2]
        pe = math.atan2(K[row, 0], K[row, 1])
        dlt = _wrap(psi - pe)
        if abs(dlt) > HALF_PI:
            pe += PI
            dlt = _wrap(psi - pe)
        s, c = math.sin(pe), math.cos(pe)
        fn = _row(K, rn, s, c)
        fd = _row(K, rd, s, c)
        h0 = math.sqrt(fn * fn + fd * fd)
        dn = K[rn, 0] * c - K[rn, 1] * s
        dd = K[rd, 0] * c - K[rd, 1] * s
        # a near miss above rounding (1e-13) still turns t1, t3 by ~h0 / (|dlt| rate) rad away from the extreme: a
        # true zero there only where that is below 1e-3 (h0 = 5e-12 at 4e-10 rad: 1.3e-2 rad, rates off by ~1e7,
        # f' > 0 beside a dip); at the extreme itself the one-sided limits, as ever
        if h0 <= SING_MISS and (h0 <= SING_ROUND or abs(dlt) <= 1e-12
                                or h0 <= 1e-3 * abs(dlt) * math.sqrt(dn * dn + dd * dd)):
            return True
        curv = abs(dn * (K[rd, 2] - fd) - dd * (K[rn, 2] - fn))
        return h0 * math.sqrt(dn * dn + dd * dd) <= 1e-3 * 0.5 * dlt * dlt * curv

    @njit(cache=True, **NO_RC)
    def _singular_rates(K, e, lam, s, c, side, g, q, dq):
        """One-sided rates (side +1: psi increasing) of the shoulder's (e = 0) or the wrist's (e = 1) joints at
        an arm angle psi0 where sin t2 (sin t6) = 0, and the tangent joints' one-sided values into q (the
        direction lam (f_n', f_d') side in which (f_n, f_d) leaves the origin: the fallback's t3 = 0, and even
        the joints SIDE_RAD away where t2 moves slowly, are not values the piece passes through). There
        f_n = f_d = 0 for both tangent joints, and f_n'' = c_n, f_d'' = c_d (a sinusoid a sin + b cos + c has
        f'' = c - f), so eq. 35's ratio, 0 / 0 to rounding, tends to (f_d' c_n - f_n' c_d) / (2 (f_n'^2 +
        f_d'^2)) from either side; |sin t| = hypot(f_n1, f_d1) grows as |psi - psi0| hypot(f_n1', f_d1'), so
        the cosine joint lam acos(g) moves at side lam times that away from t = 0, against it away from +-pi."""
        for k in range(2):
            j, rn, rd = TANGENT_ROWS[2 * e + k, 0], TANGENT_ROWS[2 * e + k, 1], TANGENT_ROWS[2 * e + k, 2]
            dn = K[rn, 0] * c - K[rn, 1] * s
            dd = K[rd, 0] * c - K[rd, 1] * s
            w = dn * dn + dd * dd
            dq[j] = (dd * K[rn, 2] - dn * K[rd, 2]) / (2.0 * w) if w > 0.0 else 0.0
            if w > 0.0:  # the direction (f_n, f_d) leaves the origin in: the joint's one-sided value
                q[j] = fast_atan2(side * lam * dn, side * lam * dd)
            if k == 0:
                rate = side * lam * math.sqrt(w)
                dq[COSINE_ROWS[e, 0]] = rate if g > 0.0 else -rate

    @njit(cache=True, **NO_RC)
    def _fprime(K, t4, l2, l6, psi, lo, hi, mid, ihalf, beta, gamma, qprev, has_prev, side, q, dq, q_end,
                at_end):
        """d f / d psi at psi (one-sided, side +1 / -1, where ||q - q_prev|| = 0), from the closed-form joint
        rates: eq. 35's numerator over f_n^2 + f_d^2 for the tangent joints, -lambda g' / |sin t| for the
        cosine joints (|sin t2| = hypot(f_n1, f_d1), |sin t6| = hypot(f_n5, f_d5)). at_end: psi is a piece's
        end and q_end the joints the piece continues there; a tangent joint at +-pi (a seam: the end of
        an arc) takes q_end's sign, not the one rounding or q_prev's side would give it -- with the other
        sign (q - q_prev) flips and f' has the wrong sign (a joint moving at ~300 rad/rad next to t2 = 0).
        An end at a point where t2 (t6) is 0 or +-pi -- a touching point, which cuts the arc -- takes the
        one-sided limits of that side's joints and rates (_singular_rates): eq. 35 and g' / |sin t| are 0 / 0
        there, and the joints there are the fallback's."""
        s, c = math.sin(psi), math.cos(psi)
        joints_sc(K, t4, l2, l6, s, c, False, q)
        _resolve_cut(q, lo, hi, qprev, has_prev)
        den0 = 0.0
        den2 = 0.0
        for e in range(4):
            j, rn, rd = TANGENT_ROWS[e, 0], TANGENT_ROWS[e, 1], TANGENT_ROWS[e, 2]
            an, bn, cn = K[rn, 0], K[rn, 1], K[rn, 2]
            ad, bd, cd = K[rd, 0], K[rd, 1], K[rd, 2]
            fn = an * s + bn * c + cn
            fd = ad * s + bd * c + cd
            den = fn * fn + fd * fd
            num = (bd * cn - bn * cd) * s + (an * cd - ad * cn) * c + (an * bd - ad * bn)
            dq[j] = num / den if den > 0.0 else 0.0
            if e == 0:
                den0 = den
            elif e == 2:
                den2 = den
        for e in range(2):
            j, row = COSINE_ROWS[e, 0], COSINE_ROWS[e, 1]
            gp = K[row, 0] * c - K[row, 1] * s
            den = den0 if e == 0 else den2
            lam = l2 if e == 0 else l6
            dq[j] = -lam * gp / math.sqrt(den) if den > 0.0 else 0.0
            if at_end and den < SING_END_SIN * SING_END_SIN:
                rn, rd = TANGENT_ROWS[2 * e, 1], TANGENT_ROWS[2 * e, 2]
                dn = K[rn, 0] * c - K[rn, 1] * s
                dd = K[rd, 0] * c - K[rd, 1] * s
                if den <= SING_END_RAD * SING_END_RAD * (dn * dn + dd * dd) and _passes_zero(K, e, psi):
                    _singular_rates(K, e, lam, s, c, side, _row(K, row, s, c), q, dq)
        if at_end:
            for e in range(4):
                j = TANGENT_ROWS[e, 0]
                if abs(q[j]) > PI - SEAM_SIGN_RAD and abs(q_end[j]) > PI - SEAM_SIGN_RAD and q[j] * q_end[j] < 0.0:
                    q[j] = q[j] - TWO_PI if q[j] > 0.0 else q[j] + TWO_PI
        dq[3] = 0.0
        acc = 0.0
        gx = 0.0
        dacc = 0.0
        gdx = 0.0
        vv = 0.0
        for j in range(7):
            v = dq[j] * ihalf[j]
            x = (q[j] - mid[j]) * ihalf[j]
            acc += x * x
            gx += x * v
            vv += v * v
            if has_prev:
                dx = (q[j] - qprev[j]) * ihalf[j]
                dacc += dx * dx
                gdx += dx * v
        nx = math.sqrt(acc)
        fp = beta * (gx / nx if nx > 0.0 else side * math.sqrt(vv))
        if has_prev and gamma != 0.0:
            ndx = math.sqrt(dacc)
            fp += gamma * (gdx / ndx if ndx > 1e-300 else side * math.sqrt(vv))
        return fp

    SING_LEAF_SIN = 1e-3  # a piece with |sin t2| or |sin t6| below this at an end: f may not be unimodal on it

    @njit(cache=True, inline="always")
    def _near_singular(qa, qb):
        """Whether t2 or t6 comes within SING_LEAF_SIN of 0 or +-pi on a piece (each is monotone on it: its
        least |sin| is at an end)."""
        return min(min(abs(math.sin(qa[1])), abs(math.sin(qb[1]))),
                   min(abs(math.sin(qa[5])), abs(math.sin(qb[5])))) < SING_LEAF_SIN

    @njit(cache=True, **NO_RC)
    def _bisect_piece(k, kind, da_left, db_right, K, t4, l2, l6, ic, lo, hi, mid, ihalf, beta, gamma, qprev, has_prev,
                      q, qc, ub, n_cand, cand_f, cand_psi, cand_ic, n_pool, P_a, P_b, P_lb, P_ic, P_kind, P_qa, P_qb,
                      P_da, P_db):
        """Split pool piece k at its middle (its f there a candidate): the right half into a new slot, the left in
        place, both of `kind`, keeping f' da_left at the left end and db_right at the right one. Returns
        (ub, n_cand, n_pool)."""
        a, b = P_a[k], P_b[k]
        m = 0.5 * (a + b)
        f = _eval_f(K, t4, l2, l6, m, lo, hi, mid, ihalf, beta, gamma, qprev, has_prev, q, qc)
        if f < ub:
            ub = f
            n_cand = _push(cand_f, cand_psi, cand_ic, n_cand, f, m, ic)
        r = n_pool
        n_pool += 1
        P_a[r] = m
        P_b[r] = b
        P_ic[r] = ic
        P_kind[r] = kind
        _put(P_qa[r], q)
        _put(P_qb[r], P_qb[k])
        P_da[r] = np.nan
        P_db[r] = db_right
        P_lb[r] = _box_bound(q, P_qb[r], lo, hi, mid, ihalf, qprev, has_prev, beta, gamma, ub)
        P_kind[k] = kind
        P_b[k] = m
        _put(P_qb[k], q)
        P_da[k] = da_left
        P_db[k] = np.nan
        P_lb[k] = _box_bound(P_qa[k], q, lo, hi, mid, ihalf, qprev, has_prev, beta, gamma, ub)
        return ub, n_cand, n_pool

    @njit(cache=True, inline="always")
    def _box_diag(qa, qb, ihalf, beta, gamma):
        """The diagonal of a piece's joint box in objective units (what decides bisect or search locally)."""
        diag = 0.0
        for j in range(7):
            w = (qb[j] - qa[j]) * ihalf[j]
            diag += w * w
        return (beta + gamma) * math.sqrt(diag)

    @njit(cache=True, **NO_RC)
    def _box_bound(qa, qb, lo, hi, mid, ihalf, qprev, has_prev, beta, gamma, ub):
        """Lower bound of the objective on a piece where every joint is monotone: each joint within the range
        of its two end values (at a singular end, the one-sided limits: see _global_configs). ihalf: 1 / the
        half ranges (from _carve: one division per joint and solve).
        With q_prev (gamma > 0) the two norms' box minima are taken apart, and the tangent bounds at the
        ends can raise that; they are skipped where the box alone already prunes the piece (ub: the best
        value found, which only falls). Without, the box bound is already the exact minimum of the one norm
        over the box (the distance to it is separable per joint), which no tangent bound can exceed."""
        use_prev = has_prev and gamma != 0.0
        acc = 0.0
        dacc = 0.0
        # per end: |x|^2 and |x - x_prev|^2 (x normalized joints), for the tangent bounds below
        na2 = 0.0
        nb2 = 0.0
        nda2 = 0.0
        ndb2 = 0.0
        for j in range(7):
            tmin = min(qa[j], qb[j])
            tmax = max(qa[j], qb[j])
            ih = ihalf[j]
            acc += _gap2(tmin, tmax, mid[j], ih)
            if has_prev:
                dacc += _gap2(tmin, tmax, qprev[j], ih)
            if use_prev:
                xa = (qa[j] - mid[j]) * ih
                xb = (qb[j] - mid[j]) * ih
                na2 += xa * xa
                nb2 += xb * xb
                da = (qa[j] - qprev[j]) * ih
                db = (qb[j] - qprev[j]) * ih
                nda2 += da * da
                ndb2 += db * db
        lb = _norm_bound(acc, dacc, has_prev, beta, gamma)
        if not use_prev or _safe_bound(lb) >= ub - PRUNE_TOL:
            return _safe_bound(lb)
        # Tangent bounds at both ends: f is convex in x (a sum of norms), and x(psi) - x(end) lies in the
        # box of the end-to-end changes (each joint monotone), so f >= f(end) + min over the box of the
        # gradient's inner product with it.
        for end in range(2):
            qe = qa if end == 0 else qb
            sgn = 1.0 if end == 0 else -1.0
            nx = math.sqrt(na2 if end == 0 else nb2)
            ndx = math.sqrt(nda2 if end == 0 else ndb2)
            if nx == 0.0 or ndx == 0.0:
                continue
            kx = beta / nx
            kd = gamma / ndx
            tb = 0.0
            for j in range(7):
                c = kx * (qe[j] - mid[j]) + kd * (qe[j] - qprev[j])
                ih = ihalf[j]
                tb += min(0.0, sgn * c * (qb[j] - qa[j]) * (ih * ih))
            lb = max(lb, beta * nx + gamma * ndx + tb)
        return _safe_bound(lb)

    @njit(cache=True, **NO_RC)
    def _refine(K, t4, l2, l6, a, b, da, db, lo, hi, mid, ihalf, beta, gamma, qprev, has_prev, q, dq):
        """The zero of f' on [a, b] where f'(a) < 0 < f'(b): Illinois regula falsi (bisection-safeguarded),
        to 1e-12 rad of the fastest joint (next to t2 = 0 / t6 = 0 joints turn at up to ~1 / |sin t| rad per
        rad of arm angle: 1e-12 rad of psi was 1e-4 rad of joint 1 at t2 = 1e-8) or to a few ulp of psi.
        Returns (arm angle, derivative evaluations)."""
        side = 0
        x = 0.5 * (a + b)
        n_it = 0
        w_ref = b - a
        stall = 0
        for _ in range(100):
            n_it += 1
            x = (a * db - b * da) / (db - da)
            if not (a < x < b) or stall >= 3:
                # (a bracket not halved in 3 steps: f' is step-like there -- a joint at ~1e7 rad/rad crossing
                # q_prev's value next to t2 = 0 -- and regula falsi crawls; bisect)
                x = 0.5 * (a + b)
            fx = _fprime(K, t4, l2, l6, x, lo, hi, mid, ihalf, beta, gamma, qprev, has_prev, 1.0, q, dq, q,
                         False)
            if fx == 0.0:
                break
            if fx < 0.0:
                a = x
                da = fx
                if side == -1:
                    db *= 0.5
                side = -1
            else:
                b = x
                db = fx
                if side == 1:
                    da *= 0.5
                side = 1
            if b - a <= 0.5 * w_ref:
                w_ref = b - a
                stall = 0
            else:
                stall += 1
            rate = 1.0
            for j in range(7):
                rate = max(rate, abs(dq[j]))
            if (b - a) * rate <= 1e-12 * (1.0 + abs(x)) or b - a <= 8.9e-16 * max(1.0, abs(x)):
                break
        return x, n_it

    @njit(cache=True, **NO_RC)
    def _compact(P_a, P_b, P_lb, P_ic, P_kind, P_qa, P_qb, P_da, P_db, n_pool, ub):
        """Drop the finished pieces, and those whose bound cannot beat the best value ub (it only falls),
        from the pool; returns the new count."""
        m = 0
        for i in range(n_pool):
            if P_kind[i] >= 0 and P_lb[i] < ub - PRUNE_TOL:
                if m != i:
                    P_a[m] = P_a[i]
                    P_b[m] = P_b[i]
                    P_lb[m] = P_lb[i]
                    P_ic[m] = P_ic[i]
                    P_kind[m] = P_kind[i]
                    _put(P_qa[m], P_qa[i])
                    _put(P_qb[m], P_qb[i])
                    P_da[m] = P_da[i]
                    P_db[m] = P_db[i]
                m += 1
        return m

    @njit(cache=True, inline="always")
    def _insertion_sort(x, m):
        """Sort x[:m] in place (m is small: critical points, cuts)."""
        for i in range(1, m):
            v = x[i]
            k = i - 1
            while k >= 0 and x[k] > v:
                x[k + 1] = x[k]
                k -= 1
            x[k + 1] = v

    @njit(cache=True, **NO_RC)
    def _critical_points(spec, psi_prev, has_psi_prev, out):
        """The branch's critical points (see search.critical_points) and psi_prev, sorted into out."""
        m = 0
        for e in range(4):
            o = 10 * e
            for i in range(int(spec[o + 5])):
                out[m] = spec[o + 6 + 2 * i]
                m += 1
        for e in range(2):
            o = 40 + 4 * e
            out[m] = _wrap(spec[o])
            out[m + 1] = _wrap(spec[o + 2])
            m += 2
        if has_psi_prev:
            out[m] = _wrap(psi_prev)
            m += 1
        _insertion_sort(out, m)
        return m

    @njit(cache=True, **NO_RC)
    def _arm_angle_of(K, q):
        """See arm_angle.arm_angle_of: the arm angle whose elbow is nearest that of q."""
        s2 = math.sin(q[1])
        ex, ey, ez = math.cos(q[0]) * s2, math.sin(q[0]) * s2, math.cos(q[1])
        a = K[FD1, 0] * ex + K[FN1, 0] * ey + K[CS2, 0] * ez
        b = K[FD1, 1] * ex + K[FN1, 1] * ey + K[CS2, 1] * ez
        return math.atan2(a, b)

    @njit(cache=True, inline="always")
    def _flip(t):
        """atan2(-y, -x) from t = atan2(y, x): the lambda = -1 value of a tangent-type joint."""
        return t - PI if t > 0.0 else t + PI

    @njit(cache=True, **NO_RC)
    def _end_joints(K, t4, l2, l6, x, cx, cq, cf, n_c, q):
        """The joints of configuration (l2, ., l6) at an arc end x into q, from the lambda = +1 joints at x
        (the four configurations of an elbow branch share their partition, so their arcs share ends: each
        end is evaluated once per branch, in cx / cq / cf, and mapped as _joint_bits maps it: tangent joints
        +pi, cosine joints negated, the fallback's t3 = 0 / t5 = 0 and sums unchanged). Returns (flags,
        new cache count)."""
        k = -1
        for i in range(n_c):
            if cx[i] == x:
                k = i
                break
        if k < 0:
            if n_c < cx.shape[0]:
                k = n_c
                n_c += 1
                cx[k] = x
                cf[k] = joints_one(K, t4, 1.0, 1.0, x, False, cq[k])
            else:
                return joints_one(K, t4, l2, l6, x, False, q), n_c
        flags = cf[k]
        for j in range(7):
            q[j] = cq[k, j]
        if l2 < 0.0:
            q[1] = -q[1]
            if (flags & 1) == 0:
                q[0] = _flip(q[0])
                q[2] = _flip(q[2])
        if l6 < 0.0:
            q[5] = -q[5]
            if (flags & 2) == 0:
                q[4] = _flip(q[4])
                q[6] = _flip(q[6])
        return flags, n_c

    @njit(cache=True, **NO_RC)
    def _branch_stage(T, geom, lo, hi, configs, use_stage, K, t4, done, bounds, masks, n_pieces, spec, qi, buf,
                      roots, tags, cut_x, cut_fd, cut_j, n_cut):
        """solve_configs' first stage: coefficients, partition, seam cuts and branch spec of each elbow branch
        that a configuration flagged in use_stage needs (n_pieces[bb] = 0: the branch has no feasible arm
        angle, t4 outside its limits or no piece within all of them)."""
        for ic in range(configs.shape[0]):
            if not use_stage[ic]:
                continue
            l4 = configs[ic, 1]
            bb = 0 if l4 > 0 else 1
            if not done[bb]:
                t4[bb] = _coefficients(T, geom[0], geom[1], geom[2], geom[3], float(l4), K[bb], buf)
                done[bb] = True
                if lo[3] - LIMIT_TOL_RAD <= t4[bb] <= hi[3] + LIMIT_TOL_RAD:  # eq. 8: all or nothing
                    n_pieces[bb] = _partition(K[bb], t4[bb], lo, hi, bounds[bb], masks[bb], roots, tags, qi)
                    n_cut[bb] = branch_cuts(K[bb], lo, hi, cut_x[bb], cut_fd[bb], cut_j[bb], roots)
                    branch_spec(K[bb], spec[bb], roots)

    @njit(cache=True, **NO_RC)
    def _config_arcs(ic, n_all, configs, K, t4, lo, hi, mid, ihalf, qprev, has_prev, beta, gamma, arc_lo, arc_hi,
                     arc_cfg, arc_lb, arc_qa, arc_qb, arc_fl, tmp_lo, tmp_hi, bounds, masks, n_pieces, spec, qi, ok,
                     seams, cut_x, cut_fd, cut_j, n_cut, end_x, end_q, end_f, n_end):
        """The feasible arcs of configuration ic, each with its lower bound and its ends' joints, appended to the
        arc arrays at n_all (its branch from _branch_stage). Returns the new arc count."""
        bb = 0 if configs[ic, 1] > 0 else 1
        if n_pieces[bb] == 0:
            return n_all
        l2, l6 = float(configs[ic, 0]), float(configs[ic, 2])
        na = arcs_of_config(bounds[bb], n_pieces[bb], masks[bb], l2, l6, lo, hi, tmp_lo, tmp_hi, ok)
        na = cut_at_seams(l2, l6, tmp_lo, tmp_hi, na, cut_x[bb], cut_fd[bb], cut_j[bb], n_cut[bb], seams)
        na = add_isolated(K[bb], t4[bb], l2, l6, lo, hi, tmp_lo, tmp_hi, na, cut_x[bb], cut_j[bb], n_cut[bb], qi)
        na = add_pinched(K[bb], t4[bb], l2, l6, lo, hi, bounds[bb], n_pieces[bb], ok, tmp_lo, tmp_hi, na, qi)
        for ia in range(na):
            a, b = tmp_lo[ia], tmp_hi[ia]
            qa, qb = arc_qa[n_all], arc_qb[n_all]
            arc_lo[n_all] = a
            arc_hi[n_all] = b
            arc_cfg[n_all] = ic
            # as _arc_bound, with the ends' joints shared by the branch's configurations
            fa, n_end[bb] = _end_joints(K[bb], t4[bb], l2, l6, a, end_x[bb], end_q[bb], end_f[bb], n_end[bb], qa)
            fb, n_end[bb] = _end_joints(K[bb], t4[bb], l2, l6, b, end_x[bb], end_q[bb], end_f[bb], n_end[bb], qb)
            lb, fl = _ends_bound(K[bb], t4[bb], l2, l6, spec[bb], a, b, fa, fb, lo, hi, mid, ihalf, qprev, has_prev,
                                 beta, gamma, qa, qb, qi)
            # An end where a joint with limits +-pi sits at +-pi is also the joint vector of the other sign, which
            # _admit_arc scores (_objective resolves the cut towards q_prev): it is not on the arc's continuous
            # family the bound holds for, so the bound must not exceed it (q_prev at -pi, the arc arriving at +pi:
            # the arc was never admitted and a 1e-3 rad move was answered 4 rad away)
            for e in range(2):
                if ((fl >> (2 * e)) & 3) == 0:
                    _put(qi, qa if e == 0 else qb)
                    _resolve_cut(qi, lo, hi, qprev, has_prev)
                    if not _same7(qi, qa if e == 0 else qb):
                        lb = min(lb, _objective(qi, lo, hi, mid, ihalf, beta, gamma, qprev, has_prev))
            arc_lb[n_all] = lb
            arc_fl[n_all] = fl
            n_all += 1
        return n_all

    @njit(cache=True, inline="always")
    def _wrapped_gap2(u, v, c, ih):
        """_gap2 for a joint whose values, as angles, fill {t >= v} and {t <= u} (u <= v): a range through the
        atan2 cut at +-pi."""
        if u < c < v:
            x = min(v - c, c - u) * ih
            return x * x
        return 0.0

    @njit(cache=True, **NO_RC)
    def _config_bound(ic, configs, t4, mid, ihalf, qprev, has_prev, beta, gamma, spec):
        """Lower bound of the objective over every arm angle of configuration ic, feasible or not, from each
        joint's range over the whole circle (branch_spec): a cosine joint between its sinusoid's extremes; a
        tangent joint between its two stationary values (eq. 35), or outside them through +-pi where its value
        between the two stationary points says the range is that side (it crosses the atan2 cut there and
        back; the value, not the count of crossings, decides: a curve tangent to the cut has a double root);
        the whole circle where it winds (one crossing), meets a 0/0 point or the side is unclear. 0 (no
        pruning) where t2 or t6 comes within 1e-6 of 0 (the fallback reshapes the
        tangent joints there). Every arc bound and candidate of the configuration is at least this, so a
        configuration whose bound cannot beat the best value found needs no arcs."""
        bb = 0 if configs[ic, 1] > 0 else 1
        l2, l6 = float(configs[ic, 0]), float(configs[ic, 2])
        sp = spec[bb]
        acc = 0.0
        dacc = 0.0
        for j in range(7):
            lam = l2 if j < 3 else l6
            ih = ihalf[j]
            if j == 3:
                tmin = t4[bb]
                tmax = t4[bb]
            elif j == 1 or j == 5:
                oa = 48 if j == 1 else 50
                if sp[oa] < 1e-6:
                    return 0.0
                tmin = sp[oa] if lam > 0 else -sp[oa + 1]
                tmax = sp[oa + 1] if lam > 0 else -sp[oa]
            else:
                o = 10 * (j // 2)
                crossings = 0
                whole = False
                for i in range(int(sp[o])):
                    fd = lam * sp[o + 2 + 2 * i]
                    if abs(fd) <= 1e-9:
                        whole = True  # a 0/0 point
                    elif fd < 0.0:
                        crossings += 1
                if whole or crossings == 1 or int(sp[o + 5]) < 2:
                    continue  # the whole circle (or a constant joint, not worth a special case): no term
                u = sp[o + 7]
                v = sp[o + 9]
                tm = sp[52 + j // 2]
                if lam < 0:
                    u = _wrap(u + PI)
                    v = _wrap(v + PI)
                    tm = _wrap(tm + PI)
                if u > v:
                    u, v = v, u
                if not (u + 1e-9 < tm < v - 1e-9):
                    if tm > v + 1e-9 or tm < u - 1e-9:
                        acc += _wrapped_gap2(u, v, mid[j], ih)
                        if has_prev:
                            dacc += _wrapped_gap2(u, v, qprev[j], ih)
                    continue
                tmin = u
                tmax = v
            acc += _gap2(tmin, tmax, mid[j], ih)
            if has_prev:
                dacc += _gap2(tmin, tmax, qprev[j], ih)
        return _safe_bound(_norm_bound(acc, dacc, has_prev, beta, gamma))

    @njit(cache=True, **NO_RC)
    def _arcs_stage(T, geom, lo, hi, mid, ihalf, qprev, has_prev, configs, use_stage, beta, gamma, K, t4, done,
                    arc_lo, arc_hi, arc_cfg, arc_lb, arc_qa, arc_qb, arc_fl, tmp_lo, tmp_hi, bounds, masks, n_pieces,
                    spec, qi, buf, roots, tags, ok, seams, cut_x, cut_fd, cut_j, n_cut, end_x, end_q, end_f,
                    n_end):
        """_branch_stage, then every feasible arc of every configuration flagged in use_stage with its lower
        bound (the interval search's domain; the global search builds a configuration's arcs only when its
        _config_bound can beat the best value). Returns the arc count."""
        _branch_stage(T, geom, lo, hi, configs, use_stage, K, t4, done, bounds, masks, n_pieces, spec, qi, buf, roots,
                      tags, cut_x, cut_fd, cut_j, n_cut)
        n_all = 0
        for ic in range(configs.shape[0]):
            if use_stage[ic]:
                n_all = _config_arcs(ic, n_all, configs, K, t4, lo, hi, mid, ihalf, qprev, has_prev, beta, gamma,
                                     arc_lo, arc_hi, arc_cfg, arc_lb, arc_qa, arc_qb, arc_fl, tmp_lo, tmp_hi, bounds,
                                     masks, n_pieces, spec, qi, ok, seams, cut_x, cut_fd, cut_j, n_cut, end_x, end_q,
                                     end_f, n_end)
        return n_all

    # The work arrays of one solve, carved from three flat buffers (float64, int64, bool) that a caller can
    # keep between solves: ~55 small allocations and frees were ~3 us of a ~40 us solve (an empty solve_configs
    # took 3.2 us here). Sizes for up to 8 configurations; _global_configs' part follows solve_configs' own,
    # then the per-configuration rerun's q (7) and out_info (N_OUT), and 1 / the half ranges (7); in the bool
    # buffer the rerun's configuration flags (8) come last.
    _POOL_F = 3 * 7 + 2 * N_CAND + 32 + 2 + 5 * POOL + 14 * POOL + 20 + 3 * 7
    _POOL_I = N_CAND + 2 + 2 * POOL
    _POOL_B = 2
    N_OUT = 10  # out_info's length (solver.N_INFO): the per-configuration rerun's own copy
    WORK_F = 84 + 2 + 8 * ARC_CAP * 17 + 2 * ARC_CAP + 2 * ARC_CAP + 2 * N_SPEC + 7 + 126 + 2 * MAX_ROOTS \
        + N_CUTS + 4 * N_CUTS + 2 * ARC_CAP + 14 * ARC_CAP + _POOL_F + 7 + N_OUT + 7
    WORK_I = 8 * ARC_CAP * 2 + 2 * ARC_CAP + 2 + 2 * MAX_ROOTS + 2 * N_CUTS + 2 + 2 * ARC_CAP + 2 + _POOL_I
    WORK_B = 2 + ARC_CAP + _POOL_B + 8

    @njit(cache=True)
    def new_work():
        """The three work buffers of solve_configs_ws (one set per thread: a solve writes all of them)."""
        return np.empty(WORK_F), np.empty(WORK_I, dtype=np.int64), np.empty(WORK_B, dtype=np.bool_)

    # nogil: the CAN bridge's streaming thread must keep its period while a pose is being solved.
    @njit(cache=True, nogil=True)
    def solve_configs(T, geom, lo, hi, mid, half, qprev, has_prev, configs, d, alpha, opts, use_stage,
                      q_out, out_info):
        """solve_configs_ws with work buffers of its own."""
        wf, wi, wb = new_work()
        solve_configs_ws(T, geom, lo, hi, mid, half, qprev, has_prev, configs, d, alpha, opts, use_stage, q_out,
                         out_info, wf, wi, wb)

    @njit(cache=True, inline="always")
    def _carve(wf, wi, wb, C, half):
        """solve_configs_ws' work arrays as views of the buffers, its branch flags and counts reset, and ihalf
        = 1 / half (the objective, its derivative and the bounds multiply by it: a division per joint and
        evaluation was ~3 % of a solve) (inlined: the views take the caller's reference-counting mode)."""
        cap = C * ARC_CAP
        of = 0
        K = wf[of:of + 84].reshape((2, 14, 3))
        of += 84
        t4 = wf[of:of + 2]
        of += 2
        arc_lo = wf[of:of + cap]
        of += cap
        arc_hi = wf[of:of + cap]
        of += cap
        arc_lb = wf[of:of + cap]
        of += cap
        arc_qa = wf[of:of + 7 * cap].reshape((cap, 7))
        of += 7 * cap
        arc_qb = wf[of:of + 7 * cap].reshape((cap, 7))
        of += 7 * cap
        tmp_lo = wf[of:of + ARC_CAP]
        of += ARC_CAP
        tmp_hi = wf[of:of + ARC_CAP]
        of += ARC_CAP
        bounds = wf[of:of + 2 * ARC_CAP].reshape((2, ARC_CAP))
        of += 2 * ARC_CAP
        spec = wf[of:of + 2 * N_SPEC].reshape((2, N_SPEC))
        of += 2 * N_SPEC
        qi = wf[of:of + 7]
        of += 7
        buf = wf[of:of + 126].reshape((14, 3, 3))
        of += 126
        roots = wf[of:of + 2 * MAX_ROOTS]
        of += 2 * MAX_ROOTS
        seams = wf[of:of + N_CUTS]
        of += N_CUTS
        cut_x = wf[of:of + 2 * N_CUTS].reshape((2, N_CUTS))
        of += 2 * N_CUTS
        cut_fd = wf[of:of + 2 * N_CUTS].reshape((2, N_CUTS))
        of += 2 * N_CUTS
        end_x = wf[of:of + 2 * ARC_CAP].reshape((2, ARC_CAP))
        of += 2 * ARC_CAP
        end_q = wf[of:of + 14 * ARC_CAP].reshape((2, ARC_CAP, 7))
        of += 14 * ARC_CAP
        oi = 0
        arc_cfg = wi[oi:oi + cap]
        oi += cap
        arc_fl = wi[oi:oi + cap]
        oi += cap
        masks = wi[oi:oi + 2 * ARC_CAP].reshape((2, ARC_CAP))
        oi += 2 * ARC_CAP
        n_pieces = wi[oi:oi + 2]
        oi += 2
        tags = wi[oi:oi + 2 * MAX_ROOTS]
        oi += 2 * MAX_ROOTS
        cut_j = wi[oi:oi + 2 * N_CUTS].reshape((2, N_CUTS))
        oi += 2 * N_CUTS
        n_cut = wi[oi:oi + 2]
        oi += 2
        end_f = wi[oi:oi + 2 * ARC_CAP].reshape((2, ARC_CAP))
        oi += 2 * ARC_CAP
        n_end = wi[oi:oi + 2]
        oi += 2
        done = wb[0:2]
        ok = wb[2:2 + ARC_CAP]
        ob = 2 + ARC_CAP
        pool_f = wf[of:of + _POOL_F]
        pool_i = wi[oi:oi + _POOL_I]
        pool_b = wb[ob:ob + _POOL_B]
        of += _POOL_F
        q1 = wf[of:of + 7]
        info1 = wf[of + 7:of + 7 + N_OUT]
        ihalf = wf[of + 7 + N_OUT:of + 14 + N_OUT]
        for j in range(7):
            ihalf[j] = 1.0 / half[j]
        one = wb[ob + _POOL_B:ob + _POOL_B + 8]
        done[:] = False  # the counters and flags a solve reads before it writes them
        n_pieces[:] = 0
        n_cut[:] = 0
        n_end[:] = 0
        return (K, t4, arc_lo, arc_hi, arc_lb, arc_qa, arc_qb, tmp_lo, tmp_hi, bounds, spec, qi, buf, roots, seams,
                cut_x, cut_fd, end_x, end_q, arc_cfg, arc_fl, masks, n_pieces, tags, cut_j, n_cut, end_f, n_end, done,
                ok, pool_f, pool_i, pool_b, q1, info1, one, ihalf)

    @njit(cache=True, nogil=True)
    def solve_configs_ws(T, geom, lo, hi, mid, half, qprev, has_prev, configs, d, alpha, opts, use_stage,
                         q_out, out_info, wf, wi, wb):
        """One pose over the configurations (C, 3) (C <= 8) flagged in use_stage (C,): the best verified
        solution.

        opts[7] selects the search: 0 global (branch and bound over monotone pieces, every local minimum),
        1 interval (Algorithm 1 per arc, arcs pruned by a closed-form lower bound). Ties go to the lower
        configuration index. Writes q_out (7,) and out_info = (config index or -1, total, psi, position
        error m, angle error rad, singular-fallback flags, feasible arcs, candidates that failed the check).
        wf, wi, wb: work buffers (new_work()); what they hold before the call does not change the answer (the
        counters and flags that were zero-initialised are reset in _carve and _global_configs; the one stale
        read, q_prev's arm angle on an elbow branch this pose never computed, is never used)."""
        C = configs.shape[0]
        if C > 8 or wf.shape[0] < WORK_F or wi.shape[0] < WORK_I or wb.shape[0] < WORK_B:
            raise ValueError("solve_configs_ws: at most 8 configurations, and work buffers from new_work()")
        if opts[7] == 1:
            _interval_ws(T, geom, lo, hi, mid, half, qprev, has_prev, configs, d, alpha, opts, use_stage, q_out,
                         out_info, wf, wi, wb)
        else:
            _global_ws(T, geom, lo, hi, mid, half, qprev, has_prev, configs, d, alpha, opts, use_stage, q_out,
                       out_info, wf, wi, wb)
        if out_info[0] >= 0:
            pos, ang, fro = _fk_error(d, alpha, q_out, T)
            out_info[3] = pos
            out_info[4] = ang

    @njit(cache=True)
    def _interval_ws(T, geom, lo, hi, mid, half, qprev, has_prev, configs, d, alpha, opts, use_stage, q_out,
                     out_info, wf, wi, wb):
        """solve_configs_ws with search="interval" (Algorithm 1 allocates: compiled with reference counting)."""
        C = configs.shape[0]
        (K, t4, arc_lo, arc_hi, arc_lb, arc_qa, arc_qb, tmp_lo, tmp_hi, bounds, spec, qi, buf, roots, seams, cut_x,
         cut_fd, end_x, end_q, arc_cfg, arc_fl, masks, n_pieces, tags, cut_j, n_cut, end_f, n_end, done, ok, pool_f,
         pool_i, pool_b, q1, info1, one, ihalf) = _carve(wf, wi, wb, C, half)
        out_info[7] = 0
        beta, gamma = opts[1], opts[2]
        n_all = _arcs_stage(T, geom, lo, hi, mid, ihalf, qprev, has_prev, configs, use_stage, beta, gamma, K, t4,
                            done, arc_lo, arc_hi, arc_cfg, arc_lb, arc_qa, arc_qb, arc_fl, tmp_lo, tmp_hi, bounds,
                            masks, n_pieces, spec, qi, buf, roots, tags, ok, seams, cut_x, cut_fd, cut_j, n_cut,
                            end_x, end_q, end_f, n_end)
        out_info[6] = n_all
        _interval_configs(T, K, t4, spec, configs, lo, hi, mid, ihalf, qprev, has_prev, d, alpha, opts,
                          arc_lo, arc_hi, arc_cfg, arc_lb, n_all, q_out, out_info)

    @njit(cache=True, **NO_RC)
    def _global_ws(T, geom, lo, hi, mid, half, qprev, has_prev, configs, d, alpha, opts, use_stage, q_out,
                   out_info, wf, wi, wb):
        """solve_configs_ws with the global search: nothing here allocates, so it is compiled without reference
        counting (the ~55 views of the buffers and the arrays handed on cost no atomic increments: an empty
        call took 3.8 us, ~1.3 us of it numba's dispatch)."""
        C = configs.shape[0]
        (K, t4, arc_lo, arc_hi, arc_lb, arc_qa, arc_qb, tmp_lo, tmp_hi, bounds, spec, qi, buf, roots, seams, cut_x,
         cut_fd, end_x, end_q, arc_cfg, arc_fl, masks, n_pieces, tags, cut_j, n_cut, end_f, n_end, done, ok, pool_f,
         pool_i, pool_b, q1, info1, one, ihalf) = _carve(wf, wi, wb, C, half)
        out_info[7] = 0
        _branch_stage(T, geom, lo, hi, configs, use_stage, K, t4, done, bounds, masks, n_pieces, spec, qi, buf,
                      roots, tags, cut_x, cut_fd, cut_j, n_cut)
        dom = (tmp_lo, tmp_hi, bounds, masks, n_pieces, qi, ok, seams, cut_x, cut_fd, cut_j, n_cut, end_x, end_q,
               end_f, n_end)
        _global_configs(T, K, t4, spec, configs, use_stage, lo, hi, mid, ihalf, qprev, has_prev, d, alpha, opts,
                        arc_lo, arc_hi, arc_cfg, arc_lb, arc_qa, arc_qb, arc_fl, dom, q_out, out_info, pool_f,
                        pool_i, pool_b)
        n_used = 0
        for ic in range(C):
            n_used += use_stage[ic]
        if out_info[7] > 0 and n_used > 1:
            # A candidate failed the FK check, and its value had pruned pieces of other configurations (or
            # left their arcs unbuilt): each configuration again on its own, the best verified answer wins
            # (ties: the lower index). Never on random poses at the default tolerances (0 of 9,000, near
            # t2 = 0 / t6 = 0 included); at pos_tol_m = 2e-16 it changed 61 of 300 answers.
            use_one = one[:C]
            for ic in range(C):
                if not use_stage[ic]:
                    continue
                use_one[:] = False
                use_one[ic] = True
                info1[:] = 0.0
                _global_configs(T, K, t4, spec, configs, use_one, lo, hi, mid, ihalf, qprev, has_prev, d, alpha,
                                opts, arc_lo, arc_hi, arc_cfg, arc_lb, arc_qa, arc_qb, arc_fl, dom, q1, info1,
                                pool_f, pool_i, pool_b)
                out_info[7] += info1[7]
                if info1[0] >= 0 and (out_info[0] < 0 or info1[1] < out_info[1]
                                      or (info1[1] == out_info[1] and info1[0] < out_info[0])):
                    _put(q_out, q1)
                    out_info[0] = info1[0]
                    out_info[1] = info1[1]
                    out_info[2] = info1[2]
                    out_info[5] = info1[5]

    @njit(cache=True)
    def _interval_configs(T, K, t4, spec, configs, lo, hi, mid, ihalf, qprev, has_prev, d, alpha, opts,
                          arc_lo, arc_hi, arc_cfg, arc_lb, n_all, q_out, out_info):
        """Algorithm 1 on every arc, best bound first; an arc whose bound exceeds the best total found is
        skipped, since Algorithm 1 cannot return a lower value there."""
        beta, gamma = opts[1], opts[2]
        order = np.argsort(arc_lb[:n_all], kind="mergesort")
        best_total = np.inf
        best_ic = -1
        best_psi = np.nan
        best_flags = 0
        q = np.empty(7)
        qa = np.empty(7)
        qm = np.empty(7)
        for k in range(n_all):
            i = order[k]
            if arc_lb[i] > best_total:
                break
            ic = arc_cfg[i]
            bb = 0 if configs[ic, 1] > 0 else 1
            l2, l6 = float(configs[ic, 0]), float(configs[ic, 2])
            if best_total < np.inf:
                # Before paying for a search, tighten this arc's bound on four sub-arcs.
                lb = np.inf
                w = (arc_hi[i] - arc_lo[i]) / 4.0
                joints_one(K[bb], t4[bb], l2, l6, arc_lo[i], False, qa)
                for sub in range(4):
                    s_hi = arc_lo[i] + (sub + 1) * w
                    joints_one(K[bb], t4[bb], l2, l6, s_hi, False, qm)
                    lb = min(lb, bound_from_ends(spec[bb], qa, qm, s_hi - w, s_hi, l2, l6, lo, hi, mid, ihalf,
                                                 qprev, has_prev, beta, gamma))
                    _put(qa, qm)
                if lb > best_total:
                    continue
            total, psi, flags = search_arc(K[bb], t4[bb], l2, l6, arc_lo[i], arc_hi[i], lo, hi, mid, ihalf, qprev,
                                           has_prev, T, d, alpha, opts, q, best_total, spec[bb])
            if total == np.inf and psi == psi:
                out_info[7] += 1
            if total < best_total or (total == best_total and total < np.inf and ic < best_ic):
                best_total = total
                best_ic = ic
                best_psi = psi
                best_flags = flags
                _put(q_out, q)
        out_info[0] = best_ic
        out_info[1] = best_total
        out_info[2] = best_psi
        out_info[5] = best_flags

    @njit(cache=True, **NO_RC)
    def _admit_arc(i, K, t4, spec, configs, lo, hi, mid, ihalf, qprev, has_prev, beta, gamma, arc_lo, arc_hi, arc_cfg,
                   arc_lb, arc_qa, arc_qb, arc_fl, q, qc, cand_f, cand_psi, cand_ic, n_cand, ub, crit, n_crit,
                   psi_prev, seen, P_a, P_b, P_lb, P_ic, P_kind, P_qa, P_qb, n_pool, n_eval):
        """Arc i enters the branch and bound: its ends (and q_prev's arm angle on it) are candidates, and it
        joins the pool unexpanded (kind 0). Returns (ub, n_cand, n_pool, n_eval)."""
        ic = arc_cfg[i]
        bb = 0 if configs[ic, 1] > 0 else 1
        if not seen[bb]:
            n_crit[bb] = _critical_points(spec[bb], psi_prev[bb], has_prev, crit[bb])
            seen[bb] = True
        l2, l6 = float(configs[ic, 0]), float(configs[ic, 2])
        # the arc's ends are candidates, scored as _finalize will see them: at a singular end (t2 or
        # t6 = 0, often a touching point that cuts the arc) with the best split of the sum
        for end in range(2):
            x = arc_lo[i] if end == 0 else arc_hi[i]
            flags = (arc_fl[i] >> (2 * end)) & 3
            if flags == 0:
                _put(q, arc_qa[i] if end == 0 else arc_qb[i])
            else:
                joints_sc(K[bb], t4[bb], l2, l6, math.sin(x), math.cos(x), False, q)
            if flags != 0:
                _resolve_cut(q, lo, hi, qprev, has_prev)
                resplit_singular(q, flags, lo, hi, mid, ihalf, beta, gamma, qprev, has_prev)
                f = _pair_objective(q, lo, hi, mid, ihalf, beta, gamma, qprev, has_prev)
            else:
                f = _objective(q, lo, hi, mid, ihalf, beta, gamma, qprev, has_prev)
            if f == np.inf and flags == 0:
                # An end whose binding joint the plain closed form puts beyond its limit (ill-conditioned
                # next to t2 = 0 / t6 = 0, ~1e-9 rad at a +-pi seam) while the arc's inside is feasible:
                # the candidate is the nearest inside arm angle that scores (4 ulp, times 4, up to 1e-9 rad;
                # _end_polish rescores it at the check), else the infimum at such an end is lost.
                dirn = 1.0 if end == 0 else -1.0
                width = arc_hi[i] - arc_lo[i]
                step = _first_inside_step(x)
                while step <= STEP_IN_MAX_RAD and step < 0.5 * width:
                    n_eval += 1
                    f = _eval_f(K[bb], t4[bb], l2, l6, x + dirn * step, lo, hi, mid, ihalf, beta, gamma, qprev,
                                has_prev, q, qc)
                    if f < np.inf:
                        x = x + dirn * step
                        break
                    step *= 4.0
                if f == np.inf:
                    # no inside to step to (a pinch point's zero-width arc, add_pinched): the end in the precise
                    # form, as _finalize will check it (the plain one's acos puts t2 ~1e-12 off at t2 ~ 1e-4)
                    n_eval += 1
                    joints_one(K[bb], t4[bb], l2, l6, x, True, q)
                    _put(qc, q)
                    f = _objective(qc, lo, hi, mid, ihalf, beta, gamma, qprev, has_prev)
            if f < ub:
                ub = f
                n_cand = _push(cand_f, cand_psi, cand_ic, n_cand, f, x, ic)
        if has_prev:  # q_prev's own arm angle, in closed form
            x = arc_lo[i] + _wrap(psi_prev[bb] - arc_lo[i] - PI) + PI
            if x <= arc_hi[i]:
                n_eval += 1
                f = _eval_f(K[bb], t4[bb], l2, l6, x, lo, hi, mid, ihalf, beta, gamma, qprev, has_prev, q, qc)
                if f < ub:
                    ub = f
                    n_cand = _push(cand_f, cand_psi, cand_ic, n_cand, f, x, ic)
        if n_pool < POOL:
            P_a[n_pool] = arc_lo[i]
            P_b[n_pool] = arc_hi[i]
            P_lb[n_pool] = arc_lb[i]
            P_ic[n_pool] = ic
            P_kind[n_pool] = 0
            _put(P_qa[n_pool], arc_qa[i])
            _put(P_qb[n_pool], arc_qb[i])
            n_pool += 1
        return ub, n_cand, n_pool, n_eval

    @njit(cache=True, **NO_RC)
    def _global_configs(T, K, t4, spec, configs, use_stage, lo, hi, mid, ihalf, qprev, has_prev, d, alpha, opts,
                        arc_lo, arc_hi, arc_cfg, arc_lb, arc_qa, arc_qb, arc_fl, dom, q_out, out_info, wf, wi, wb):
        """Branch and bound over all configurations (see _global_core); its work arrays are carved from wf, wi,
        wb (_POOL_F, _POOL_I, _POOL_B long)."""
        q = wf[0:7]
        qm = wf[7:14]
        qc = wf[14:21]
        of = 21
        cand_f = wf[of:of + N_CAND]
        of += N_CAND
        cand_psi = wf[of:of + N_CAND]
        of += N_CAND
        crit = wf[of:of + 32].reshape((2, 16))
        of += 32
        psi_prev = wf[of:of + 2]
        of += 2
        P_a = wf[of:of + POOL]
        of += POOL
        P_b = wf[of:of + POOL]
        of += POOL
        P_lb = wf[of:of + POOL]
        of += POOL
        P_da = wf[of:of + POOL]
        of += POOL
        P_db = wf[of:of + POOL]
        of += POOL
        P_qa = wf[of:of + 7 * POOL].reshape((POOL, 7))
        of += 7 * POOL
        P_qb = wf[of:of + 7 * POOL].reshape((POOL, 7))
        of += 7 * POOL
        cuts = wf[of:of + 20]
        of += 20
        qs = wf[of:of + 7]
        dq = wf[of + 7:of + 14]
        q_end = wf[of + 14:of + 21]
        cand_ic = wi[0:N_CAND]
        n_crit = wi[N_CAND:N_CAND + 2]
        P_ic = wi[N_CAND + 2:N_CAND + 2 + POOL]
        P_kind = wi[N_CAND + 2 + POOL:N_CAND + 2 + 2 * POOL]
        seen = wb[0:2]
        n_crit[:] = 0
        psi_prev[:] = 0.0
        seen[:] = False
        P_kind[:] = -1
        _global_core(T, K, t4, spec, configs, use_stage, lo, hi, mid, ihalf, qprev, has_prev, d, alpha, opts,
                     arc_lo, arc_hi, arc_cfg, arc_lb, arc_qa, arc_qb, arc_fl, dom, q_out, out_info,
                     q, qm, qc, cand_f, cand_psi, cand_ic, crit, n_crit, psi_prev, seen, P_a, P_b, P_lb, P_ic, P_kind,
                     P_qa, P_qb, P_da, P_db, cuts, qs, dq, q_end)

    @njit(cache=True, **NO_RC)
    def _global_core(T, K, t4, spec, configs, use_stage, lo, hi, mid, ihalf, qprev, has_prev, d, alpha, opts,
                     arc_lo, arc_hi, arc_cfg, arc_lb, arc_qa, arc_qb, arc_fl, dom, q_out, out_info,
                     q, qm, qc, cand_f, cand_psi, cand_ic, crit, n_crit, psi_prev, seen, P_a, P_b, P_lb, P_ic, P_kind,
                     P_qa, P_qb, P_da, P_db, cuts, qs, dq, q_end):
        """Branch and bound over the arcs of all configurations at once, with every joint's exact range as
        the bound: an arc is split at the critical points of its joints (eq. 35 stationary points, cos t2 /
        cos t6 extremes, q_prev's arm angle) into monotone pieces; a piece whose bound cannot beat the best
        value found is dropped, a wide one is bisected, a narrow one is searched for the zero of f' (a local
        minimum) where f' changes sign across it. Candidates: q_prev itself (where it solves the pose), every
        arc end, critical point, bisection point and local minimum. A configuration's arcs are built only when
        its whole-circle bound (_config_bound) comes up in the pool below the best value: one whose every arm
        angle scores worse than a solution already found needs no domain (about 3 of 8 on random iiwa14
        poses against the optimum). dom: _branch_stage's arrays and the arc builder's scratch."""
        beta, gamma = opts[1], opts[2]
        C = configs.shape[0]
        # candidates, recorded whenever the best value improves: (f, psi, config) -- psi = nan: q_prev itself
        n_cand = 0
        n_eval = 0
        n_deriv = 0
        ub = np.inf
        tmp_lo, tmp_hi, bounds, masks, n_pieces, qi, ok, seams, cut_x, cut_fd, cut_j, n_cut, end_x, end_q, end_f, \
            n_end = dom
        # q_prev itself: with gamma >= beta the global optimum whenever it solves the pose (triangle inequality).
        prev_ic = -1
        prev_optimal = False  # q_prev solves the pose with gamma >= beta: nothing scores lower (no band search)
        if has_prev:
            for ic in range(C):
                if use_stage[ic] and ((qprev[1] >= 0.0) == (configs[ic, 0] > 0)) and \
                        ((qprev[3] >= 0.0) == (configs[ic, 1] > 0)) and ((qprev[5] >= 0.0) == (configs[ic, 2] > 0)):
                    prev_ic = ic
            if prev_ic >= 0:
                inside = True
                for j in range(7):
                    inside &= lo[j] - LIMIT_TOL_RAD <= qprev[j] <= hi[j] + LIMIT_TOL_RAD
                if inside:
                    pos, ang, fro = _fk_error(d, alpha, qprev, T)
                    if pos <= 0.1 * opts[5] and ang <= 0.1 * opts[6]:
                        ub = _pair_objective(qprev, lo, hi, mid, ihalf, beta, gamma, qprev, True)
                        cand_f[0] = ub
                        cand_psi[0] = np.nan
                        cand_ic[0] = prev_ic
                        n_cand = 1
                        prev_optimal = gamma >= beta
        # critical points per branch
        for bb in range(2):
            if has_prev:
                psi_prev[bb] = _arm_angle_of(K[bb], qprev)
        # the pool: kind 0 unexpanded arc, 1 monotone piece, 2 arc left whole, 3 configuration whose arcs are
        # not built yet (its bound: _config_bound), -1 free
        n_pool = 0
        n_all = 0
        built = 0  # bit ic: configuration ic's arcs are built
        for ic in range(C):
            bb = 0 if configs[ic, 1] > 0 else 1
            if use_stage[ic] and n_pieces[bb] > 0:
                P_a[n_pool] = np.nan  # matches no piece's ends (the searches for a popped piece after _compact)
                P_b[n_pool] = np.nan
                P_lb[n_pool] = _config_bound(ic, configs, t4, mid, ihalf, qprev, has_prev, beta, gamma, spec)
                P_ic[n_pool] = ic
                P_kind[n_pool] = 3
                n_pool += 1
        for _ in range(8 * POOL + C):
            # the piece with the lowest bound
            k = -1
            lbk = np.inf
            for i in range(n_pool):  # a finished entry's bound is inf (set where it finishes): one array to scan
                if P_lb[i] < lbk:
                    lbk = P_lb[i]
                    k = i
            if k < 0 or lbk >= ub - PRUNE_TOL:
                break
            ic = P_ic[k]
            bb = 0 if configs[ic, 1] > 0 else 1
            l2, l6 = float(configs[ic, 0]), float(configs[ic, 2])
            a, b = P_a[k], P_b[k]
            if P_kind[k] == 3:
                # a configuration that can still beat the best: its arcs now
                P_kind[k] = -1
                P_lb[k] = np.inf
                built |= 1 << ic
                i0 = n_all
                n_all = _config_arcs(ic, n_all, configs, K, t4, lo, hi, mid, ihalf, qprev, has_prev, beta, gamma,
                                     arc_lo, arc_hi, arc_cfg, arc_lb, arc_qa, arc_qb, arc_fl, tmp_lo, tmp_hi, bounds,
                                     masks, n_pieces, spec, qi, ok, seams, cut_x, cut_fd, cut_j, n_cut, end_x, end_q,
                                     end_f, n_end)
                if n_pool + (n_all - i0) > POOL:
                    n_pool = _compact(P_a, P_b, P_lb, P_ic, P_kind, P_qa, P_qb, P_da, P_db, n_pool, ub)
                for i in range(i0, n_all):
                    n_eval += 2
                    ub, n_cand, n_pool, n_eval = _admit_arc(i, K, t4, spec, configs, lo, hi, mid, ihalf, qprev,
                                                            has_prev, beta, gamma, arc_lo, arc_hi, arc_cfg, arc_lb,
                                                            arc_qa, arc_qb, arc_fl, q, qc, cand_f, cand_psi, cand_ic,
                                                            n_cand, ub, crit, n_crit, psi_prev, seen, P_a, P_b, P_lb,
                                                            P_ic, P_kind, P_qa, P_qb, n_pool, n_eval)
                if not prev_optimal:
                    # the fallback's bands (BAND_SAMPLES): the best split there is a dip no piece's bound sees,
                    # and the arcs need not reach into it
                    f, x, n_b = band_search(K[bb], t4[bb], l2, l6, spec[bb], lo, hi, mid, ihalf, beta, gamma, qprev,
                                            has_prev, q)
                    n_eval += n_b
                    if f < ub + VERIFY_MARGIN:  # (f is the precise form's, ub may be the plain form's: verified
                        ub = min(ub, f)         # with the candidates within VERIFY_MARGIN of it)
                        n_cand = _push(cand_f, cand_psi, cand_ic, n_cand, f, x, ic)
                continue
            if P_kind[k] == 0:
                # split the arc at its interior critical points into monotone pieces
                nc = 0
                for r in range(n_crit[bb]):
                    x = a + _wrap(crit[bb, r] - a - PI) + PI
                    if a + 1e-12 < x < b - 1e-12:
                        cuts[nc] = x
                        nc += 1
                _insertion_sort(cuts, nc)
                no_room = False
                if n_pool + nc + 1 > POOL:
                    n_pool = _compact(P_a, P_b, P_lb, P_ic, P_kind, P_qa, P_qb, P_da, P_db, n_pool, ub)
                    k = -1
                    for i in range(n_pool):  # the popped arc moved too
                        if P_kind[i] == 0 and P_a[i] == a and P_b[i] == b and P_ic[i] == ic:
                            k = i
                    if n_pool + nc + 1 > POOL:
                        nc = 0  # no room: the arc stays whole (still a valid, coarser piece)
                        no_room = True
                P_kind[k] = -1
                prev_x = a
                _put(qm, P_qa[k])
                _put(q_end, P_qb[k])
                for r in range(nc + 1):
                    if r < nc:
                        n_eval += 1
                        x = cuts[r]
                        s_, c_ = math.sin(x), math.cos(x)
                        flags = joints_sc(K[bb], t4[bb], l2, l6, s_, c_, False, q)
                        if flags != 0:
                            # the singular point itself, split the best way (the bottom of a dip narrower
                            # than the fallback band), and one-sided limits for the pieces' bounds
                            _put(qs, q)
                            _put(qc, q)
                            resplit_singular(qs, flags, lo, hi, mid, ihalf, beta, gamma, qprev, has_prev)
                            f = _pair_objective(qs, lo, hi, mid, ihalf, beta, gamma, qprev, has_prev)
                            if f < ub:
                                ub = f
                                n_cand = _push(cand_f, cand_psi, cand_ic, n_cand, f, x, ic)
                            _one_sided(K[bb], t4[bb], l2, l6, x, -1.0, flags, qc, qs)
                            _one_sided(K[bb], t4[bb], l2, l6, x, 1.0, flags, qc, q)
                        else:
                            _put(qs, q)
                            f = _objective(qs, lo, hi, mid, ihalf, beta, gamma, qprev, has_prev)
                            if f < ub:
                                ub = f
                                n_cand = _push(cand_f, cand_psi, cand_ic, n_cand, f, x, ic)
                            _put(qs, q)
                    else:
                        x = b
                        _put(q, q_end)
                        _put(qs, q_end)
                    slot = k if r == 0 else n_pool
                    if slot == n_pool:
                        n_pool += 1
                    P_a[slot] = prev_x
                    P_b[slot] = x
                    P_ic[slot] = ic
                    P_kind[slot] = 2 if no_room else 1
                    _put(P_qa[slot], qm)
                    _put(P_qb[slot], qs)
                    P_da[slot] = np.nan
                    P_db[slot] = np.nan
                    P_lb[slot] = _box_bound(qm, qs, lo, hi, mid, ihalf, qprev, has_prev, beta, gamma, ub)
                    if P_kind[slot] == 2:
                        P_lb[slot] = lbk
                    _put(qm, q)
                    prev_x = x
                continue
            diag = _box_diag(P_qa[k], P_qb[k], ihalf, beta, gamma)
            if P_kind[k] == 2:
                diag = np.inf  # an arc left whole for want of room: not monotone, bisect it
            if n_pool >= POOL:
                n_pool = _compact(P_a, P_b, P_lb, P_ic, P_kind, P_qa, P_qb, P_da, P_db, n_pool, ub)
                k = -1
                for i in range(n_pool):
                    if P_kind[i] >= 0 and P_a[i] == a and P_b[i] == b and P_ic[i] == ic:
                        k = i
            if diag > D_LEAF and b - a > W_MIN_RAD and n_pool < POOL:
                n_eval += 1
                ub, n_cand, n_pool = _bisect_piece(k, P_kind[k], P_da[k], P_db[k], K[bb], t4[bb], l2, l6, ic, lo, hi,
                                                   mid, ihalf, beta, gamma, qprev, has_prev, q, qc, ub, n_cand,
                                                   cand_f, cand_psi, cand_ic, n_pool, P_a, P_b, P_lb, P_ic, P_kind,
                                                   P_qa, P_qb, P_da, P_db)
                if P_kind[k] == 2:  # not monotone: the children keep the parent's (valid) bound
                    P_lb[k] = lbk
                    P_lb[n_pool - 1] = lbk
                continue
            # a leaf: a local minimum inside where f' goes from - to +
            P_kind[k] = -1
            P_lb[k] = np.inf
            # f' at an end only while the other end still allows f'(a) < 0 < f'(b) (a known f'(b) <= 0 needs no
            # f'(a), an f'(a) >= 0 no f'(b)); an end left unevaluated is evaluated by its neighbour if needed
            da = P_da[k]
            db = P_db[k]
            if da != da and not db <= 0.0:
                n_deriv += 1
                da = _fprime(K[bb], t4[bb], l2, l6, a, lo, hi, mid, ihalf, beta, gamma, qprev, has_prev, 1.0, qm, dq,
                             P_qa[k], True)
            if db != db and da < 0.0:
                n_deriv += 1
                db = _fprime(K[bb], t4[bb], l2, l6, b, lo, hi, mid, ihalf, beta, gamma, qprev, has_prev, -1.0, qm,
                             dq, P_qb[k], True)
            # neighbours share ends: hand the derivatives on where they also share the end's joints (not at a
            # singular cut or a seam, where each side continues other joints and has its own one-sided f')
            for i in range(n_pool):
                if P_kind[i] == 1 and P_ic[i] == ic:
                    if P_a[i] == b and db == db and _same7(P_qa[i], P_qb[k]):
                        P_da[i] = db
                    elif P_b[i] == a and da == da and _same7(P_qb[i], P_qa[k]):
                        P_db[i] = da
            if not (da < 0.0 and db > 0.0) and b - a > W_MIN_RAD and n_pool < POOL and \
                    _near_singular(P_qa[k], P_qb[k]):
                # Next to t2 = 0 / t6 = 0 two joints sweep (by up to pi, over ~|sin t| of arm angle) and f need
                # not be unimodal on a piece where every joint is monotone: a dip can hide between two ends
                # with f' > 0 (a piece beside q_prev's arm angle at t6 = 1e-6 did). No sign change proves
                # nothing there: bisect on until the bound prunes the halves.
                n_eval += 1
                ub, n_cand, n_pool = _bisect_piece(k, 1, da, db, K[bb], t4[bb], l2, l6, ic, lo, hi, mid, ihalf, beta,
                                                   gamma, qprev, has_prev, q, qc, ub, n_cand, cand_f, cand_psi,
                                                   cand_ic, n_pool, P_a, P_b, P_lb, P_ic, P_kind, P_qa, P_qb, P_da,
                                                   P_db)
                continue
            if da < 0.0 and db > 0.0:
                x, n_it = _refine(K[bb], t4[bb], l2, l6, a, b, da, db, lo, hi, mid, ihalf, beta, gamma, qprev,
                                  has_prev, qm, dq)
                n_deriv += n_it
                n_eval += 1
                f = _eval_f(K[bb], t4[bb], l2, l6, x, lo, hi, mid, ihalf, beta, gamma, qprev, has_prev, q, qc)
                if f < ub:
                    ub = f
                    n_cand = _push(cand_f, cand_psi, cand_ic, n_cand, f, x, ic)
        out_info[6] = n_all
        out_info[8] = n_eval
        out_info[9] = n_deriv
        # verify, best first
        out_info[0] = -1
        out_info[1] = np.inf
        out_info[2] = np.nan
        out_info[5] = 0
        for r in range(n_cand - 1, -1, -1):
            ic = cand_ic[r]
            if cand_psi[r] != cand_psi[r]:  # q_prev itself: unless a verified answer has a lower total (numpy's rule)
                pos, ang, fro = _fk_error(d, alpha, qprev, T)
                if out_info[0] >= 0 and not cand_f[r] + opts[0] * fro < out_info[1]:
                    return
                _put(q_out, qprev)
                bb = 0 if configs[ic, 1] > 0 else 1
                out_info[0] = ic
                out_info[1] = cand_f[r] + opts[0] * fro
                out_info[2] = _arm_angle_of(K[bb], qprev)
                # q_prev at t2 = 0 / t6 = 0 is that singular posture (its split kept): say so, as any answer there
                flags = 0
                for bit, j in ((1, 1), (2, 5)):
                    if abs(math.sin(qprev[j])) < SINGULAR_SIN and math.cos(qprev[j]) > 0.0:
                        flags |= bit
                out_info[5] = flags
                return
            bb = 0 if configs[ic, 1] > 0 else 1
            l2, l6 = float(configs[ic, 0]), float(configs[ic, 2])
            total, psi_w, flags = _finalize(K[bb], t4[bb], l2, l6, cand_psi[r], lo, hi, mid, ihalf, qprev, has_prev,
                                            T, d, alpha, opts, q)
            total, psi_w, flags = _end_polish(K[bb], t4[bb], l2, l6, cand_psi[r], ic, arc_lo, arc_hi, arc_cfg, n_all,
                                              lo, hi, mid, ihalf, qprev, has_prev, T, d, alpha, opts, q, qc, total,
                                              psi_w, flags)
            if not total < np.inf and out_info[0] < 0:
                out_info[7] += 1  # (failures before any success: a pruning value that did not verify)
            if total < np.inf and (out_info[0] < 0 or total < out_info[1]):
                _put(q_out, q)
                out_info[0] = ic
                out_info[1] = total
                out_info[2] = psi_w
                out_info[5] = flags
            # the next candidates too while their search value is within VERIFY_MARGIN of the best verified total:
            # the check rescores them in the precise form and polishes arc ends, which can reorder near neighbours
            # (a band point and an arc end beside it: 1.9e-8)
            if out_info[0] >= 0 and not (r > 0 and cand_f[r - 1] <= out_info[1] + VERIFY_MARGIN):
                return
        if out_info[0] >= 0:
            return
        # nothing verified: the failure message counts the arcs of the configurations never built, too
        for ic in range(C):
            if use_stage[ic] and (built >> ic) & 1 == 0:
                n_all = _config_arcs(ic, n_all, configs, K, t4, lo, hi, mid, ihalf, qprev, has_prev, beta, gamma,
                                     arc_lo, arc_hi, arc_cfg, arc_lb, arc_qa, arc_qb, arc_fl, tmp_lo, tmp_hi, bounds,
                                     masks, n_pieces, spec, qi, ok, seams, cut_x, cut_fd, cut_j, n_cut, end_x, end_q,
                                     end_f, n_end)
        out_info[6] = n_all

    @njit(cache=True, inline="always")
    def _near_singular_at(K, psi):
        """|sin t2| or |sin t6| below NEAR_SINGULAR_SIN at psi (the plain form is ill-conditioned there)."""
        s, c = math.sin(psi), math.cos(psi)
        fn1, fd1 = _row(K, FN1, s, c), _row(K, FD1, s, c)
        fn5, fd5 = _row(K, FN5, s, c), _row(K, FD5, s, c)
        tol2 = NEAR_SINGULAR_SIN * NEAR_SINGULAR_SIN
        return fn1 * fn1 + fd1 * fd1 < tol2 or fn5 * fn5 + fd5 * fd5 < tol2

    @njit(cache=True, inline="always")
    def _ulp_unit(x):
        """The spacing of doubles at x (at least that at 1): the polish's step unit (solver._ulp_unit)."""
        return math.ldexp(1.0, max(math.frexp(x)[1], 1) - 53)

    @njit(cache=True, **NO_RC)
    def _polish_try(K, t4, l2, l6, x, lo, hi, mid, ihalf, qprev, has_prev, Td, d, alpha, opts, q, qt, total, psi_w,
                    flags):
        """_finalize at x into qt; kept in q if it verifies with a lower total. Returns (total, psi_w, flags, x
        verified)."""
        t, pw, fl = _finalize(K, t4, l2, l6, x, lo, hi, mid, ihalf, qprev, has_prev, Td, d, alpha, opts, qt)
        if t < total:
            _put(q, qt)
            return t, pw, fl, True
        return total, psi_w, flags, t < np.inf

    @njit(cache=True, **NO_RC)
    def _resplit_within(q, flags, lo, hi, mid, ihalf, beta, gamma, qprev, has_prev, u):
        """In place: next to t2 = 0 (t6 = 0), not at the fallback, the split of t1 + t3 (t5 + t7) with the lowest
        objective within the limits and within u / |sin t2| (|sin t6|) of q's own: the joint change of one step u
        of psi there, so that the pose moves by ~u (rounding) while the limit a pair joint binds at is reached
        between two adjacent doubles of psi (search.resplit_within is the numpy reference)."""
        g = (math.sqrt(5.0) - 1.0) / 2.0
        for pair in range(2):
            ia = 0 if pair == 0 else 4
            ib = ia + 2
            sn = abs(math.sin(q[ia + 1]))
            if (flags & (1 << pair)) != 0 or not sn < NEAR_SINGULAR_SIN or sn == 0.0:
                continue
            dmax = u / sn
            a = max(-dmax, lo[ia] - q[ia], q[ib] - hi[ib])
            b = min(dmax, hi[ia] - q[ia], q[ib] - lo[ib])
            if not a < b:
                continue
            qa0, qb0 = q[ia], q[ib]
            f_best = _pair_objective(q, lo, hi, mid, ihalf, beta, gamma, qprev, has_prev)
            best = 0.0
            x1 = b - g * (b - a)
            x2 = a + g * (b - a)
            q[ia], q[ib] = qa0 + x1, qb0 - x1
            f1 = _norm_objective(q, mid, ihalf, beta, gamma, qprev, has_prev)
            q[ia], q[ib] = qa0 + x2, qb0 - x2
            f2 = _norm_objective(q, mid, ihalf, beta, gamma, qprev, has_prev)
            for _ in range(60):
                if f1 <= f2:
                    b, x2, f2 = x2, x1, f1
                    x1 = b - g * (b - a)
                    q[ia], q[ib] = qa0 + x1, qb0 - x1
                    f1 = _norm_objective(q, mid, ihalf, beta, gamma, qprev, has_prev)
                else:
                    a, x1, f1 = x1, x2, f2
                    x2 = a + g * (b - a)
                    q[ia], q[ib] = qa0 + x2, qb0 - x2
                    f2 = _norm_objective(q, mid, ihalf, beta, gamma, qprev, has_prev)
            for r in range(3):
                x = a if r == 0 else (b if r == 1 else (x1 if f1 <= f2 else x2))
                q[ia], q[ib] = qa0 + x, qb0 - x
                f = _pair_objective(q, lo, hi, mid, ihalf, beta, gamma, qprev, has_prev)
                if f < f_best:
                    f_best, best = f, x
            q[ia], q[ib] = qa0 + best, qb0 - best

    @njit(cache=True, **NO_RC)
    def _end_polish(K, t4, l2, l6, psi, ic, arc_lo, arc_hi, arc_cfg, n_all, lo, hi, mid, ihalf, qprev, has_prev, Td,
                    d, alpha, opts, q, qt, total, psi_w, flags):
        """A candidate within END_NEAR_RAD of an end of its arc, rescored there in the well-conditioned form (see
        END_NEAR_RAD): at the end and POLISH_ULPS ulps inside where t2 or t6 is near 0 (one ulp of psi moves the
        objective by up to ~1e-7 there, and the plain form the search scored is off by as much), and, if nothing
        verified (rounding put the binding joint a hair past its limit), at the smallest step inside that
        verifies; then the best split between two doubles of psi (_resplit_within). (total, psi_w, flags) and q:
        _finalize's verdict on psi; returns the best, q holds its joints
        (solver._polish_ends is the numpy reference)."""
        if total < np.inf and not _near_singular_at(K, psi):
            return total, psi_w, flags
        e = np.nan
        dirn = 0.0
        width = 0.0
        for i in range(n_all):
            if arc_cfg[i] == ic and arc_lo[i] <= psi <= arc_hi[i] and arc_hi[i] > arc_lo[i]:
                width = arc_hi[i] - arc_lo[i]
                if psi - arc_lo[i] <= arc_hi[i] - psi:
                    e, dirn = arc_lo[i], 1.0
                else:
                    e, dirn = arc_hi[i], -1.0
                break
        if dirn == 0.0 or abs(psi - e) > END_NEAR_RAD:
            return total, psi_w, flags
        u = _ulp_unit(e)
        if _near_singular_at(K, e):
            for k in range(POLISH_ULPS):
                if k * u >= 0.5 * width:
                    break
                total, psi_w, flags, _ = _polish_try(K, t4, l2, l6, e + dirn * (k * u), lo, hi, mid, ihalf, qprev,
                                                     has_prev, Td, d, alpha, opts, q, qt, total, psi_w, flags)
        if total == np.inf:
            # nothing verified: the smallest step inside that does (doubling from an ulp, then bisection to an ulp)
            s_fail = 0.0
            s = u
            found = False
            while s <= POLISH_STEP_MAX_RAD and s < 0.5 * width:
                total, psi_w, flags, found = _polish_try(K, t4, l2, l6, e + dirn * s, lo, hi, mid, ihalf, qprev,
                                                         has_prev, Td, d, alpha, opts, q, qt, total, psi_w, flags)
                if found:
                    break
                s_fail = s
                s *= 2.0
            while found and s - s_fail > u:
                m = 0.5 * (s_fail + s)
                total, psi_w, flags, ok = _polish_try(K, t4, l2, l6, e + dirn * m, lo, hi, mid, ihalf, qprev, has_prev,
                                                      Td, d, alpha, opts, q, qt, total, psi_w, flags)
                if ok:
                    s = m
                else:
                    s_fail = m
        if total < np.inf:
            # the best split between this double of psi and the next (the answer's psi is kept)
            _put(qt, q)
            _resplit_within(qt, flags, lo, hi, mid, ihalf, opts[1], opts[2], qprev, has_prev, u)
            pos, ang, fro = _fk_error(d, alpha, qt, Td)
            if pos <= opts[5] and ang <= opts[6]:
                t = _pair_objective(qt, lo, hi, mid, ihalf, opts[1], opts[2], qprev, has_prev) + opts[0] * fro
                if t < total:
                    _put(q, qt)
                    total = t
        return total, psi_w, flags

    @njit(cache=True, parallel=True, nogil=True)
    def solve_batch_kernel(Ts, valid, geom, lo, hi, mid, half, qprev, has_prev, configs, d, alpha, opts,
                           own_first, Q, ok, flags_out, n_chunks):
        """Poses Ts (N, 4, 4) in parallel: the best configuration of each (own_first: q_prev's first), in
        n_chunks contiguous chunks (one per thread: prange schedules statically), each with one set of work
        buffers."""
        N = Ts.shape[0]
        C = configs.shape[0]
        n_chunks = max(1, min(N, n_chunks))  # work buffers per chunk of poses, not per pose
        for ch in prange(n_chunks):
            wf, wi, wb = new_work()
            q = np.empty(7)
            info = np.zeros(10)
            use = np.ones(C, dtype=np.bool_)
            for i in range(ch * N // n_chunks, (ch + 1) * N // n_chunks):
                if not valid[i]:
                    continue
                info[:] = 0.0
                use[:] = True
                qp = qprev[i]
                if own_first:
                    # q_prev's configuration, and its neighbours across t2 = 0 / t4 = 0 / t6 = 0 where q_prev is
                    # next to them (see CROSSING_RAD; as solver._first_stages)
                    near2 = abs(qp[1]) < CROSSING_RAD
                    near4 = abs(qp[3]) < CROSSING_RAD
                    near6 = abs(qp[5]) < CROSSING_RAD
                    for ic in range(C):
                        use[ic] = ((near2 or ((qp[1] >= 0) * 2 - 1) == configs[ic, 0])
                                   and (near4 or ((qp[3] >= 0) * 2 - 1) == configs[ic, 1])
                                   and (near6 or ((qp[5] >= 0) * 2 - 1) == configs[ic, 2]))
                solve_configs_ws(Ts[i], geom, lo, hi, mid, half, qp, has_prev, configs, d, alpha, opts, use, q, info,
                                 wf, wi, wb)
                n_arcs = info[6]
                if own_first and info[0] < 0:
                    for ic in range(C):
                        use[ic] = not use[ic]
                    solve_configs_ws(Ts[i], geom, lo, hi, mid, half, qp, has_prev, configs, d, alpha, opts, use, q,
                                     info, wf, wi, wb)
                    n_arcs += info[6]
                if info[0] >= 0:
                    Q[i, :] = q
                    ok[i] = True
                    flags_out[i] = int(info[5])
                elif n_arcs > 0:
                    flags_out[i] = -1  # feasible arcs, no verified candidate: solver.solve_batch sends it to solve()


def guard_cache(namespace: dict, tag: str, also: tuple = ()) -> bool:
    """Flush the numba caches of the kernels in namespace where the compile-time constants they read have changed.

    numba keys a cached kernel on its own file's contents, while the kernels read module globals (constants.py's
    tolerances among them) as constants frozen into the machine code: a changed constant alone left the cached
    kernel answering with the old value (ROOT_WIDEN_RAD, 2026-12-25; a package upgrade that changes constants.py only
    would do the same). A digest of every number and array among the namespace's globals is kept beside the cache;
    where it differs, every kernel's index is flushed (they compile again on first use), then the digest written.
    also: namespaces whose globals the kernels read too, through the functions they inline from there (_path_fast's
    from _fast). Returns True if flushed."""
    import hashlib

    kernels = [v for v in namespace.values() if getattr(getattr(v, "_cache", None), "cache_path", None)]
    if not kernels:
        return False
    digest = hashlib.sha256()
    for space in (namespace, *also):
        for name in sorted(space):
            value = space[name]
            if isinstance(value, (bool, int, float)) or (isinstance(value, np.ndarray) and value.dtype != object):
                digest.update(f"{name}={np.asarray(value).dtype}{np.asarray(value).tobytes().hex()};".encode())
    stamp = os.path.join(kernels[0]._cache.cache_path, f"{tag}.constants.sha256")
    try:
        with open(stamp) as fh:
            if fh.read() == digest.hexdigest():
                return False
    except OSError:
        pass
    try:
        os.makedirs(os.path.dirname(stamp), exist_ok=True)
        # (flushed first, the digest written after, atomically: a process that reads the new digest finds no
        # stale kernel, and one stopped in between flushes again)
        for kernel in kernels:
            kernel._cache.flush()
        part = f"{stamp}.{os.getpid()}"
        with open(part, "w") as fh:
            fh.write(digest.hexdigest())
        os.replace(part, stamp)
    except OSError:  # (no place to keep the digest: numba can keep no cache there either)
        return False
    return True


if AVAILABLE:
    guard_cache(globals(), "_fast")
