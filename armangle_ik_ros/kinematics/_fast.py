"""Compiled (numba) kernels of the solver: the same closed forms, domain and Algorithm 1 as
arm_angle.py / feasibility.py / search.py / solver.py, as scalar loops per pose.

The numpy modules are the reference; test_fast_kernel.py checks that both give the same answers.
numba is optional: without it (or with ARMANGLE_IK_NO_NUMBA=1) the solver uses the numpy path.
"""
from __future__ import annotations

import math
import os

import numpy as np

from .arm_angle import (AXIS_TOL_M, CS2, CS6, FD1, FD3, FD5, FD7, FN1, FN3, FN5, FN7, SD13, SD57,
                        SINGULAR_SIN, SHOULDER_TOL_M, SN13, SN57)
from .feasibility import LIMIT_TOL_RAD, ZERO_WIDTH_RAD

AVAILABLE = False
if os.environ.get("ARMANGLE_IK_NO_NUMBA", "") not in ("1", "true", "yes"):
    try:
        from numba import njit, prange

        AVAILABLE = True
    except ImportError:  # pragma: no cover - numba is an optional accelerator
        pass

PI = math.pi
TWO_PI = 2.0 * math.pi
MAX_ROOTS = 32

if AVAILABLE:

    @njit(cache=True, inline="always")
    def _wrap(x):
        return x - TWO_PI * math.floor((x + PI) / TWO_PI)

    @njit(cache=True, inline="always")
    def _mm3(A, B, C):
        for i in range(3):
            for j in range(3):
                C[i, j] = A[i, 0] * B[0, j] + A[i, 1] * B[1, j] + A[i, 2] * B[2, j]

    @njit(cache=True)
    def coefficients_one(T, d_bs, d_se, d_ew, d_wt, lam4, K):
        """Fill K (14, 3) for one pose and elbow branch; return theta4 (see arm_angle.coefficients)."""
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
        t1 = math.atan2(py, px) if rho > AXIS_TOL_M else 0.0
        t2 = math.atan2(rho, pz) - math.atan2(vx, vz)
        c1, s1, c2, s2 = math.cos(t1), math.sin(t1), math.cos(t2), math.sin(t2)
        # R03_ref = Rz(t1) Ry(t2) Rx(-pi/2)
        RzRy = np.empty((3, 3))
        RzRy[0, 0] = c1 * c2
        RzRy[0, 1] = -s1
        RzRy[0, 2] = c1 * s2
        RzRy[1, 0] = s1 * c2
        RzRy[1, 1] = c1
        RzRy[1, 2] = s1 * s2
        RzRy[2, 0] = -s2
        RzRy[2, 1] = 0.0
        RzRy[2, 2] = c2
        R0 = np.empty((3, 3))
        for i in range(3):  # times Rx(-pi/2) = [[1,0,0],[0,0,1],[0,-1,0]]
            R0[i, 0] = RzRy[i, 0]
            R0[i, 1] = -RzRy[i, 2]
            R0[i, 2] = RzRy[i, 1]
        d = max(dist, SHOULDER_TOL_M)
        ux, uy, uz = px / d, py / d, pz / d
        U = np.zeros((3, 3))
        U[0, 1] = -uz
        U[0, 2] = uy
        U[1, 0] = uz
        U[1, 2] = -ux
        U[2, 0] = -uy
        U[2, 1] = ux
        UU = np.empty((3, 3))
        _mm3(U, U, UU)
        uu = np.empty((3, 3))
        uvec = (ux, uy, uz)
        for i in range(3):
            for j in range(3):
                uu[i, j] = uvec[i] * uvec[j]
                UU[i, j] = -UU[i, j]
        As = np.empty((3, 3))
        Bs = np.empty((3, 3))
        Cs = np.empty((3, 3))
        _mm3(U, R0, As)
        _mm3(UU, R0, Bs)
        _mm3(uu, R0, Cs)
        # R34^T = (Rz(t4) Rx(pi/2))^T; Rz(t4) Rx(pi/2) = [[c,0,s],[s,0,-c],[0,1,0]]
        c, s = math.cos(t4), math.sin(t4)
        R34t = np.empty((3, 3))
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
        tmp = np.empty((3, 3))
        tmp2 = np.empty((3, 3))
        W = np.empty((3, 3, 3))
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

    @njit(cache=True)
    def joints_one(K, t4, l2, l6, psi, precise, q):
        """Joints at one arm angle into q (7,) (see arm_angle.joints_from_coefficients)."""
        s = math.sin(psi)
        c = math.cos(psi)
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
        t1 = math.atan2(l2 * fn1, l2 * fd1)
        t3 = math.atan2(l2 * fn3, l2 * fd3)
        t5 = math.atan2(l6 * fn5, l6 * fd5)
        t7 = math.atan2(l6 * fn7, l6 * fd7)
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
        if s2sq < SINGULAR_SIN * SINGULAR_SIN and c2 > 0.0:
            t3 = 0.0
            t1 = math.atan2(_row(K, SN13, s, c), _row(K, SD13, s, c))
        if s6sq < SINGULAR_SIN * SINGULAR_SIN and c6 > 0.0:
            t5 = 0.0
            t7 = math.atan2(_row(K, SN57, s, c), _row(K, SD57, s, c))
        q[0] = t1
        q[1] = t2
        q[2] = t3
        q[3] = t4
        q[4] = t5
        q[5] = t6
        q[6] = t7

    @njit(cache=True, inline="always")
    def _objective(q, lo, hi, mid, half, beta, gamma, qprev, has_prev):
        acc = 0.0
        dacc = 0.0
        for j in range(7):
            if q[j] < lo[j] - LIMIT_TOL_RAD or q[j] > hi[j] + LIMIT_TOL_RAD:
                return np.inf
            x = (q[j] - mid[j]) / half[j]
            acc += x * x
            if has_prev:
                dx = (q[j] - qprev[j]) / half[j]
                dacc += dx * dx
        f = beta * math.sqrt(acc)
        if has_prev and gamma != 0.0:
            f += gamma * math.sqrt(dacc)
        return f

    @njit(cache=True, inline="always")
    def _add_roots(A, B, C, roots, m):
        R = math.hypot(A, B)
        if R > 1e-14:
            x = -C / R
            if abs(x) <= 1.0:
                sx = math.asin(x)
                phi = math.atan2(B, A)
                roots[m] = _wrap(sx - phi)
                roots[m + 1] = _wrap(PI - sx - phi)
                return m + 2
        return m

    @njit(cache=True)
    def domain_arcs(K, t4, l2, l6, lo, hi, arcs_lo, arcs_hi):
        """Feasible arcs of one configuration (see feasibility.elementary_arcs / arcs_from_mask).
        Returns the number of arcs written to arcs_lo/arcs_hi."""
        if t4 < lo[3] - LIMIT_TOL_RAD or t4 > hi[3] + LIMIT_TOL_RAD:
            return 0
        roots = np.empty(MAX_ROOTS)
        m = 0
        for jj in range(2):
            j = 1 if jj == 0 else 5
            row = CS2 if jj == 0 else CS6
            lam = l2 if jj == 0 else l6
            if lam > 0:
                mlo, mhi = max(lo[j], 0.0), min(hi[j], PI)
            else:
                mlo, mhi = max(-hi[j], 0.0), min(-lo[j], PI)
            if mlo > mhi:
                return 0
            for z in (math.cos(mhi), math.cos(mlo)):
                m = _add_roots(K[row, 0], K[row, 1], K[row, 2] - z, roots, m)
        for e in range(6):
            if e == 0:
                j, rn, rd = 0, FN1, FD1
            elif e == 1:
                j, rn, rd = 2, FN3, FD3
            elif e == 2:
                j, rn, rd = 4, FN5, FD5
            elif e == 3:
                j, rn, rd = 6, FN7, FD7
            elif e == 4:
                j, rn, rd = 0, SN13, SD13
            else:
                j, rn, rd = 6, SN57, SD57
            for lim in (lo[j], hi[j]):
                sl, cl = math.sin(lim), math.cos(lim)
                m = _add_roots(sl * K[rd, 0] - cl * K[rn, 0], sl * K[rd, 1] - cl * K[rn, 1],
                               sl * K[rd, 2] - cl * K[rn, 2], roots, m)
        bounds = np.empty(m + 2)
        bounds[0] = -PI
        bounds[1:m + 1] = np.sort(roots[:m])
        bounds[m + 1] = PI
        E = m + 1
        ok = np.empty(E, dtype=np.bool_)
        wide = np.empty(E, dtype=np.bool_)
        q = np.empty(7)
        jok = np.empty((E, 7), dtype=np.bool_)
        for k in range(E):
            joints_one(K, t4, l2, l6, 0.5 * (bounds[k] + bounds[k + 1]), False, q)
            for j in range(7):
                jok[k, j] = lo[j] - LIMIT_TOL_RAD <= q[j] <= hi[j] + LIMIT_TOL_RAD
            wide[k] = bounds[k + 1] - bounds[k] >= ZERO_WIDTH_RAD
        any_wide = False
        for k in range(E):
            any_wide |= wide[k]
        for k in range(E):
            if wide[k] or not any_wide:
                good = True
                for j in range(7):
                    good &= jok[k, j]
                ok[k] = good
            else:  # zero width: feasible only if its wide neighbours (cyclic) are, per joint
                p = (k - 1) % E
                while not wide[p]:
                    p = (p - 1) % E
                nx = (k + 1) % E
                while not wide[nx]:
                    nx = (nx + 1) % E
                good = True
                for j in range(7):
                    good &= jok[p, j] and jok[nx, j]
                ok[k] = good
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
    def _fk_error(d, alpha, q, Td):
        """Forward kinematics (eq. 1-2) of q and its errors against Td: (pos m, angle rad, Frobenius)."""
        T = np.eye(4)
        N = np.empty((4, 4))
        for j in range(7):
            ct, st = math.cos(q[j]), math.sin(q[j])
            ca, sa = math.cos(alpha[j]), math.sin(alpha[j])
            for i in range(4):
                a0, a1, a2, a3 = T[i, 0], T[i, 1], T[i, 2], T[i, 3]
                N[i, 0] = a0 * ct + a1 * st
                N[i, 1] = -a0 * st * ca + a1 * ct * ca + a2 * sa
                N[i, 2] = a0 * st * sa - a1 * ct * sa + a2 * ca
                N[i, 3] = a2 * d[j] + a3
            T[:, :] = N
        pos = math.sqrt((T[0, 3] - Td[0, 3]) ** 2 + (T[1, 3] - Td[1, 3]) ** 2 + (T[2, 3] - Td[2, 3]) ** 2)
        Re = np.empty((3, 3))
        for i in range(3):
            for j in range(3):
                Re[i, j] = Td[0, i] * T[0, j] + Td[1, i] * T[1, j] + Td[2, i] * T[2, j]
        sx = Re[2, 1] - Re[1, 2]
        sy = Re[0, 2] - Re[2, 0]
        sz = Re[1, 0] - Re[0, 1]
        ang = math.atan2(0.5 * math.sqrt(sx * sx + sy * sy + sz * sz), 0.5 * (Re[0, 0] + Re[1, 1] + Re[2, 2] - 1.0))
        fro = 0.0
        for i in range(4):
            for j in range(4):
                fro += (Td[i, j] - T[i, j]) ** 2
        return pos, ang, math.sqrt(fro)

    @njit(cache=True)
    def search_config(K, t4, l2, l6, lo, hi, mid, half, qprev, has_prev, Td, d, alpha, opts, q_out):
        """Algorithm 1 over every arc of one configuration; best verified candidate into q_out.
        opts = (alpha_w, beta, gamma, n, eps, pos_tol, rot_tol). Returns (total objective, psi)."""
        aw, beta, gamma = opts[0], opts[1], opts[2]
        n = int(opts[3])
        eps, pos_tol, rot_tol = opts[4], opts[5], opts[6]
        arcs_lo = np.empty(MAX_ROOTS + 2)
        arcs_hi = np.empty(MAX_ROOTS + 2)
        n_arcs = domain_arcs(K, t4, l2, l6, lo, hi, arcs_lo, arcs_hi)
        q = np.empty(7)
        qp = np.empty(7)
        best_total = np.inf
        best_psi = np.nan
        for ia in range(n_arcs):
            a0, b0 = arcs_lo[ia], arcs_hi[ia]
            a, b = a0, b0
            full = b0 - a0 >= TWO_PI - 1e-12
            psi_opt = 0.5 * (a + b)
            f_opt = np.inf
            for _ in range(200):
                h = (b - a) / (n - 1)
                for mm in range(n):
                    psi = a + h * mm
                    joints_one(K, t4, l2, l6, psi, False, q)
                    f = _objective(q, lo, hi, mid, half, beta, gamma, qprev, has_prev)
                    if f < f_opt:
                        f_opt = f
                        psi_opt = psi
                if h <= eps:
                    break
                if full:  # a full circle has no ends: the window may cross +-pi
                    a = psi_opt - h
                    b = psi_opt + h
                else:
                    a = max(psi_opt - h, a0)
                    b = min(psi_opt + h, b0)
            if not f_opt < np.inf:
                continue
            psi_w = _wrap(psi_opt)
            joints_one(K, t4, l2, l6, psi_w, True, q)
            inside = True
            for j in range(7):
                inside &= lo[j] - LIMIT_TOL_RAD <= q[j] <= hi[j] + LIMIT_TOL_RAD
            if not inside:
                joints_one(K, t4, l2, l6, psi_w, False, q)
                inside = True
                for j in range(7):
                    inside &= lo[j] - LIMIT_TOL_RAD <= q[j] <= hi[j] + LIMIT_TOL_RAD
                if not inside:
                    continue
            for j in range(7):
                q[j] = min(max(q[j], lo[j]), hi[j])
            pos, ang, fro = _fk_error(d, alpha, q, Td)
            if pos > pos_tol or ang > rot_tol:
                continue
            total = f_opt + aw * fro
            if total < best_total:
                best_total = total
                best_psi = psi_w
                qp[:] = q
        if best_total < np.inf:
            q_out[:] = qp
        return best_total, best_psi

    # nogil: the CAN bridge's streaming thread must keep its period while a pose is being solved.
    @njit(cache=True, nogil=True)
    def solve_configs(T, geom, lo, hi, mid, half, qprev, has_prev, configs, d, alpha, opts,
                      out_q, out_total, out_psi):
        """One pose, the given configurations (C, 3): per-configuration best into out_* arrays."""
        K = np.empty((2, 14, 3))
        t4 = np.empty(2)
        done = np.zeros(2, dtype=np.bool_)
        q = np.empty(7)
        for ic in range(configs.shape[0]):
            l2, l4, l6 = configs[ic, 0], configs[ic, 1], configs[ic, 2]
            b = 0 if l4 > 0 else 1
            if not done[b]:
                t4[b] = coefficients_one(T, geom[0], geom[1], geom[2], geom[3], float(l4), K[b])
                done[b] = True
            total, psi = search_config(K[b], t4[b], float(l2), float(l6), lo, hi, mid, half, qprev,
                                       has_prev, T, d, alpha, opts, q)
            out_total[ic] = total
            out_psi[ic] = psi
            if total < np.inf:
                out_q[ic, :] = q

    @njit(cache=True, parallel=True, nogil=True)
    def solve_batch_kernel(Ts, valid, geom, lo, hi, mid, half, qprev, has_prev, configs, d, alpha, opts,
                           own_first, Q, ok):
        """Poses Ts (N, 4, 4) in parallel: the best configuration of each (own_first: q_prev's first)."""
        N = Ts.shape[0]
        C = configs.shape[0]
        for i in prange(N):
            if not valid[i]:
                continue
            K = np.empty((2, 14, 3))
            t4 = np.empty(2)
            done = np.zeros(2, dtype=np.bool_)
            q = np.empty(7)
            best = np.inf
            qp = qprev[i]
            for stage in range(2 if own_first else 1):
                if stage == 1 and best < np.inf:
                    break
                for ic in range(C):
                    if own_first:
                        own = (((qp[1] >= 0) * 2 - 1) == configs[ic, 0] and ((qp[3] >= 0) * 2 - 1) == configs[ic, 1]
                               and ((qp[5] >= 0) * 2 - 1) == configs[ic, 2])
                        if (stage == 0) != own:
                            continue
                    l2, l4, l6 = configs[ic, 0], configs[ic, 1], configs[ic, 2]
                    b = 0 if l4 > 0 else 1
                    if not done[b]:
                        t4[b] = coefficients_one(Ts[i], geom[0], geom[1], geom[2], geom[3], float(l4), K[b])
                        done[b] = True
                    total, psi = search_config(K[b], t4[b], float(l2), float(l6), lo, hi, mid, half, qp,
                                               has_prev, Ts[i], d, alpha, opts, q)
                    if total < best:
                        best = total
                        Q[i, :] = q
            ok[i] = best < np.inf
