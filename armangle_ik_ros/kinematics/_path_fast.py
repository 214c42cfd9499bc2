"""Compiled (numba) twins of path_graph.py's kernels: the same candidates, steps and passes as scalar loops.

path_graph.py is the reference; test_paths.py holds both to the same answers. numba is optional: without it
(or with ARMANGLE_IK_NO_NUMBA=1, or backend="numpy") solve_path runs the numpy reference.
The joints come from the solver kernel's joints_sc (the closed forms of arm_angle.joints_from_coefficients).
"""
from __future__ import annotations

import math

import numpy as np

from . import _fast
from .arm_angle import CS2, CS6, FD1, FD3, FD5, FD7, FN1, FN3, FN5, FN7, SD13, SD57, SN13, SN57
from .path_graph import ROOT_TOL, SEAM_TOL_RAD, TOL_RAD

AVAILABLE = _fast.AVAILABLE
PI = math.pi
TWO_PI = 2.0 * math.pi
N_ROOTS = 32                       # 16 limit equations of a joint box, 2 roots each (padded with pi)
N_ELEM = 2 * (N_ROOTS + 2) - 1     # bounds and the pieces between them
# (joint, numerator row, denominator row) of path_graph.TANGENT_EQS, flattened.
_TAN = np.array([[0, FN1, FD1], [2, FN3, FD3], [4, FN5, FD5], [6, FN7, FD7], [0, SN13, SD13], [6, SN57, SD57]],
                dtype=np.int64)

if AVAILABLE:
    from numba import njit

    from ._fast import joints_sc

    # Array-to-array assignment (a[i] = b[j], a[:n] = b) costs seconds of compile time per use in numba;
    # these loops cost nothing.
    @njit(cache=True)
    def _row(dst, i, src, j):
        for c in range(dst.shape[1]):
            dst[i, c] = src[j, c]

    @njit(cache=True)
    def _vec(dst, i, src):
        for c in range(dst.shape[1]):
            dst[i, c] = src[c]

    @njit(cache=True)
    def _span(dst, d0, src, s0, n):
        for i in range(n):
            dst[d0 + i] = src[s0 + i]

    @njit(cache=True)
    def _rows(dst, d0, src, s0, n):
        for i in range(n):
            for c in range(dst.shape[1]):
                dst[d0 + i, c] = src[s0 + i, c]

    @njit(cache=True)
    def _argsort(x):
        """Stable argsort by insertion (numpy's kind="stable" order): the candidate lists are a sorted grid
        with a few arm angles appended, nearly sorted already (and numba's own sorts cost seconds of JIT)."""
        n = x.shape[0]
        idx = np.arange(n)
        for i in range(1, n):
            v = idx[i]
            key = x[v]
            j = i - 1
            while j >= 0 and x[idx[j]] > key:
                idx[j + 1] = idx[j]
                j -= 1
            idx[j + 1] = v
        return idx

    @njit(cache=True)
    def _sorted(x):
        idx = _argsort(x)
        out = np.empty(x.shape[0])
        for i in range(x.shape[0]):
            out[i] = x[idx[i]]
        return out

    @njit(cache=True)
    def _bisect(x, v, right):
        """np.searchsorted(x, v, side="right" if right else "left")."""
        lo, hi = 0, x.shape[0]
        while lo < hi:
            m = (lo + hi) // 2
            if x[m] < v or (right and x[m] == v):
                lo = m + 1
            else:
                hi = m
        return lo

    @njit(cache=True)
    def _band_slice(sorted_x, x, reach, shift, everything):
        """Indices [a, b) of sorted_x (arm angles in [-pi, pi]) within reach of x + (shift - 1) 2 pi: shifts
        0, 1, 2 cover the circle (path_graph's three shifted copies). everything: all of it, once."""
        if everything:
            return (0, sorted_x.shape[0]) if shift == 1 else (0, 0)
        off = (shift - 1) * TWO_PI
        return _bisect(sorted_x, x - reach - off, False), _bisect(sorted_x, x + reach - off, True)

    @njit(cache=True, inline="always")
    def _wrap(x):
        return (x + PI) % TWO_PI - PI

    # joints_sc is inlined where it is called: once here (precise) and once in _joints_plain, and every
    # other kernel calls these two (a compile-time budget: each inlined copy costs seconds of JIT).
    @njit(cache=True)
    def _joints_sc(K, t4, l2, l6, s, c, q):
        joints_sc(K, t4, l2, l6, s, c, True, q)

    @njit(cache=True)
    def _joints(K, t4, l2, l6, psi, q):
        _joints_sc(K, t4, l2, l6, math.sin(psi), math.cos(psi), q)

    @njit(cache=True)
    def _joints_plain(K, t4, l2, l6, psi, q):
        joints_sc(K, t4, l2, l6, math.sin(psi), math.cos(psi), False, q)

    @njit(cache=True)
    def grid_joints(K, t4, l2, l6, psi, mask):
        L, M = K.shape[0], psi.shape[0]
        out = np.empty((L, M, 7))
        s = np.sin(psi)
        c = np.cos(psi)
        for k in range(L):
            for i in range(M):
                if mask[k, i]:
                    _joints_sc(K[k], t4[k], l2, l6, s[i], c[i], out[k, i])
                else:
                    out[k, i, :] = np.nan
        return out

    @njit(cache=True)
    def layer_joints(K, t4, l2, l6, psi):
        out = np.empty((psi.shape[0], 7))
        for i in range(psi.shape[0]):
            _joints(K, t4, l2, l6, psi[i], out[i])
        return out

    @njit(cache=True)
    def _root_pair(A, B, C, roots, m, pad):
        """path_graph.trig_roots for one equation into roots[m], roots[m + 1] (pad where there are none)."""
        R = math.hypot(A, B)
        x = -C / R if R > 0.0 else 2.0
        if R > ROOT_TOL and abs(x) <= 1.0:
            s = math.asin(x)
            phi = math.atan2(B, A)
            roots[m] = _wrap(s - phi)
            roots[m + 1] = _wrap(PI - s - phi)
        else:
            roots[m] = pad
            roots[m + 1] = pad
        return m + 2

    @njit(cache=True)
    def _two_roots(A, B, C, roots, m):
        """Roots padded with pi (a zero-width piece at the end of the partition, as the reference pads)."""
        return _root_pair(A, B, C, roots, m, PI)

    @njit(cache=True)
    def _cos_range(lo_j, hi_j, lam):
        if lam > 0:
            return max(lo_j, 0.0), min(hi_j, PI)
        return max(-hi_j, 0.0), min(-lo_j, PI)

    @njit(cache=True)
    def _box_candidates(K, t4, l2, l6, lo, hi, q_ref, center, band, out, m):
        """path_graph.window_candidates for one box: appends (start, end, middle) of each run to out[m:]
        in three groups (starts, ends, middles), as the reference does per call. Returns the new count and
        the number of runs."""
        if t4 < lo[3] - TOL_RAD or t4 > hi[3] + TOL_RAD:
            return m, 0
        mlo2, mhi2 = _cos_range(lo[1], hi[1], l2)
        mlo6, mhi6 = _cos_range(lo[5], hi[5], l6)
        if mlo2 > mhi2 or mlo6 > mhi6:
            return m, 0
        roots = np.empty(N_ROOTS)
        r = 0
        for e in range(4):
            row = CS2 if e < 2 else CS6
            z = math.cos(mhi2) if e == 0 else (math.cos(mlo2) if e == 1 else (math.cos(mhi6) if e == 2 else
                                                                               math.cos(mlo6)))
            r = _two_roots(K[row, 0], K[row, 1], K[row, 2] - z, roots, r)
        for e in range(6):
            j, rn, rd = _TAN[e, 0], _TAN[e, 1], _TAN[e, 2]
            for side in range(2):
                lim = lo[j] if side == 0 else hi[j]
                s, c = math.sin(lim), math.cos(lim)
                r = _two_roots(s * K[rd, 0] - c * K[rn, 0], s * K[rd, 1] - c * K[rn, 1], s * K[rd, 2] - c * K[rn, 2],
                               roots, r)
        roots = _sorted(roots)
        psi = np.empty(N_ELEM)
        psi[0] = -PI
        for i in range(N_ROOTS):
            psi[2 * (i + 1)] = roots[i]
        psi[N_ELEM - 1] = PI
        for i in range(N_ROOTS + 1):
            psi[2 * i + 1] = 0.5 * (psi[2 * i] + psi[2 * i + 2])
        feas = np.empty(N_ELEM, dtype=np.bool_)
        q = np.empty(7)
        limited = band < PI
        for e in range(N_ELEM):
            if limited and abs(_wrap(psi[e] - center)) > band:
                feas[e] = False
                continue
            _joints_plain(K, t4, l2, l6, psi[e], q)
            for j in (0, 2, 4, 6):
                v = q[j]
                if abs(abs(v) - PI) < SEAM_TOL_RAD:
                    alt = v - TWO_PI if v > 0.0 else v + TWO_PI
                    if abs(alt - q_ref[j]) < abs(v - q_ref[j]):
                        q[j] = alt
            ok = True
            for j in range(7):
                if q[j] < lo[j] - TOL_RAD or q[j] > hi[j] + TOL_RAD:
                    ok = False
                    break
            feas[e] = ok
        starts = np.empty(N_ELEM)
        ends = np.empty(N_ELEM)
        runs = 0
        for e in range(N_ELEM):
            if feas[e] and (e == 0 or not feas[e - 1]):
                starts[runs] = psi[e - (e % 2)]
            if feas[e] and (e == N_ELEM - 1 or not feas[e + 1]):
                ends[runs] = psi[e + (e % 2)]
                runs += 1
        for i in range(runs):
            out[m + i] = starts[i]
            out[m + runs + i] = ends[i]
            out[m + 2 * runs + i] = 0.5 * (starts[i] + ends[i])
        return m + 3 * runs, runs

    @njit(cache=True)
    def window_candidates(K, t4, l2, l6, lo, hi, q_ref, center=None, band=PI):
        return _window_candidates(K, t4, l2, l6, lo, hi, q_ref, np.zeros(lo.shape[0]) if center is None else center,
                                  band)

    @njit(cache=True)
    def _window_candidates(K, t4, l2, l6, lo, hi, q_ref, center, band):
        P = lo.shape[0]
        buf = np.empty(3 * N_ELEM)
        starts = np.empty(P * N_ELEM)
        ends = np.empty(P * N_ELEM)
        owner = np.empty(P * N_ELEM, dtype=np.int64)
        n = 0
        for p in range(P):
            m, runs = _box_candidates(K[p], t4[p], l2, l6, lo[p], hi[p], q_ref[p], center[p], band, buf, 0)
            for i in range(runs):
                owner[n] = p
                starts[n] = buf[i]
                ends[n] = buf[runs + i]
                n += 1
        rows = np.empty(3 * n, dtype=np.int64)
        psi = np.empty(3 * n)
        for i in range(n):
            rows[i] = owner[i]
            rows[n + i] = owner[i]
            rows[2 * n + i] = owner[i]
            psi[i] = starts[i]
            psi[n + i] = ends[i]
            psi[2 * n + i] = 0.5 * (starts[i] + ends[i])
        return rows, psi

    @njit(cache=True)
    def _parent_windows(K, t4, l2, l6, psi_parents, q_parents, lo, hi, w, band):
        P = q_parents.shape[0]
        if P == 0:
            return np.zeros(0)
        blo = np.empty((P, 7))
        bhi = np.empty((P, 7))
        for p in range(P):
            for j in range(7):
                blo[p, j] = max(lo[j], q_parents[p, j] - w[j])
                bhi[p, j] = min(hi[j], q_parents[p, j] + w[j])
        Kp = np.empty((P, K.shape[0], K.shape[1]))
        t4p = np.empty(P)
        for p in range(P):
            for r in range(K.shape[0]):
                for c in range(K.shape[1]):
                    Kp[p, r, c] = K[r, c]
            t4p[p] = t4
        return _window_candidates(Kp, t4p, l2, l6, blo, bhi, q_parents, psi_parents, band)[1]

    @njit(cache=True)
    def frontier(C):
        n = C.shape[0]
        out = np.empty(n, dtype=np.int64)
        m = 0
        all_reachable = True
        for i in range(n):
            if not np.isfinite(C[i]):
                all_reachable = False
        if all_reachable:
            return out[:0]
        for i in range(n):
            if np.isfinite(C[i]) and not (np.isfinite(C[(i - 1) % n]) and np.isfinite(C[(i + 1) % n])):
                out[m] = i
                m += 1
        return out[:m]

    @njit(cache=True)
    def _n_names(q, lo, hi):
        """Names of a candidate's joints on the +-pi cut that the limits allow: 2^(those joints)."""
        cnt = 1
        for j in (0, 2, 4, 6):
            if abs(abs(q[j]) - PI) < SEAM_TOL_RAD:
                alt = q[j] - TWO_PI if q[j] > 0.0 else q[j] + TWO_PI
                if lo[j] - TOL_RAD <= alt <= hi[j] + TOL_RAD:
                    cnt *= 2
        return cnt

    @njit(cache=True)
    def seam_names(psi, q, lo, hi):
        n = psi.shape[0]
        extra = 0
        for i in range(n):
            extra += _n_names(q[i], lo, hi) - 1
        origin = np.arange(n + extra)
        if extra == 0:
            return psi, q, origin
        psi2 = np.empty(n + extra)
        q2 = np.empty((n + extra, 7))
        _span(psi2, 0, psi, 0, n)
        _rows(q2, 0, q, 0, n)
        names = np.empty((16, 7))
        m = n
        for i in range(n):
            if _n_names(q[i], lo, hi) == 1:
                continue
            _row(names, 0, q, i)
            cnt = 1
            for j in (0, 2, 4, 6):
                if abs(abs(q[i, j]) - PI) >= SEAM_TOL_RAD:
                    continue
                alt = q[i, j] - TWO_PI if q[i, j] > 0.0 else q[i, j] + TWO_PI
                if lo[j] - TOL_RAD <= alt <= hi[j] + TOL_RAD:
                    for v in range(cnt):
                        _row(names, cnt + v, names, v)
                        names[cnt + v, j] = alt
                    cnt *= 2
            for v in range(1, cnt):
                psi2[m] = psi[i]
                _row(q2, m, names, v)
                origin[m] = i
                m += 1
        return psi2, q2, origin

    @njit(cache=True)
    def node_costs(q, lo, hi, mid, half, beta):
        n = q.shape[0]
        out = np.empty(n)
        for i in range(n):
            acc = 0.0
            inside = True
            for j in range(7):
                if not (q[i, j] >= lo[j] - TOL_RAD and q[i, j] <= hi[j] + TOL_RAD):
                    inside = False
                x = (q[i, j] - mid[j]) / half[j]
                acc += x * x
            out[i] = beta * math.sqrt(acc) if inside else np.inf
        return out

    @njit(cache=True)
    def sorted_layer(K, t4, l2, l6, psi, q, kind, lo, hi, mid, half, beta):
        psi, q, origin = seam_names(psi, q, lo, hi)
        order = _argsort(psi)
        n = order.shape[0]
        psi2 = np.empty(n)
        q2 = np.empty((n, 7))
        kind2 = np.empty(n, dtype=np.int64)
        for i in range(n):
            psi2[i] = psi[order[i]]
            _row(q2, i, q, order[i])
            kind2[i] = kind[origin[order[i]]]
        return psi2, q2, kind2, node_costs(q2, lo, hi, mid, half, beta)

    @njit(cache=True)
    def relax(psi_p, q_p, C_p, psi_c, q_c, base_c, w_rad, band_rad, inv_scale, gamma):
        n_c = psi_c.shape[0]
        C_c = np.full(n_c, np.inf)
        bp = np.full(n_c, -1, dtype=np.int64)
        nr = 0
        for i in range(psi_p.shape[0]):
            if np.isfinite(C_p[i]):
                nr += 1
        if nr == 0:
            return C_c, bp
        r = np.empty(nr, dtype=np.int64)
        nr = 0
        for i in range(psi_p.shape[0]):
            if np.isfinite(C_p[i]):
                r[nr] = i
                nr += 1
        pr = np.empty(nr)
        for i in range(nr):
            pr[i] = psi_p[r[i]]
        full = band_rad >= PI
        for i in range(n_c):
            if not np.isfinite(base_c[i]):
                continue
            best = np.inf
            best_j = -1
            for shift in range(3):
                a, b = _band_slice(pr, psi_c[i], band_rad, shift, full)
                for t in range(a, b):
                    jp = r[t]
                    ok = True
                    cost = 0.0
                    for j in range(7):
                        d = q_c[i, j] - q_p[jp, j]
                        if abs(d) > w_rad[j] + TOL_RAD:
                            ok = False
                            break
                        x = d * inv_scale[j]
                        cost += x * x
                    if ok:
                        total = C_p[jp] + gamma * cost
                        if total < best:
                            best = total
                            best_j = jp
            if best_j >= 0:
                C_c[i] = base_c[i] + best
                bp[i] = best_j
        return C_c, bp

    @njit(cache=True)
    def _subsample(idx, cap):
        if idx.shape[0] <= cap:
            return idx
        # np.linspace(0, n - 1, cap).astype(int), as the reference picks them
        step = (idx.shape[0] - 1) / (cap - 1)
        out = np.empty(cap, dtype=np.int64)
        for i in range(cap - 1):
            out[i] = idx[int(i * step)]
        out[cap - 1] = idx[idx.shape[0] - 1]
        return out

    @njit(cache=True)
    def _merge(a_psi, a_q, a_kind, a_C, a_bp, b_psi, b_q, b_kind, b_C, b_bp):
        n1, n2 = a_psi.shape[0], b_psi.shape[0]
        pa = np.empty(n1 + n2)
        _span(pa, 0, a_psi, 0, n1)
        _span(pa, n1, b_psi, 0, n2)
        order = _argsort(pa)
        ps = np.empty(n1 + n2)
        qa = np.empty((n1 + n2, 7))
        ka = np.empty(n1 + n2, dtype=np.int64)
        Ca = np.empty(n1 + n2)
        ba = np.empty(n1 + n2, dtype=np.int64)
        for i in range(n1 + n2):
            o = order[i]
            ps[i] = pa[o]
            if o < n1:
                _row(qa, i, a_q, o)
                ka[i] = a_kind[o]
                Ca[i] = a_C[o]
                ba[i] = a_bp[o]
            else:
                _row(qa, i, b_q, o - n1)
                ka[i] = b_kind[o - n1]
                Ca[i] = b_C[o - n1]
                ba[i] = b_bp[o - n1]
        return ps, qa, ka, Ca, ba

    @njit(cache=True)
    def needs_window(fr, prev_psi, prev_kind, psi, kind, C):
        out = np.empty(fr.shape[0], dtype=np.int64)
        m = 0
        for t in range(fr.shape[0]):
            p = fr[t]
            if prev_kind[p] == 1:
                best = np.inf
                d = -1
                for i in range(psi.shape[0]):
                    if kind[i] == 1:
                        gap = abs(_wrap(psi[i] - prev_psi[p]))
                        if gap < best:
                            best = gap
                            d = i
                if d >= 0 and np.isfinite(C[d]):
                    continue
            out[m] = p
            m += 1
        return out[:m]

    @njit(cache=True)
    def _with_windows(l_psi, l_q, l_kind, l_C, l_bp, kind_id, parents, K, t4, l2, l6, prev_psi, prev_q, prev_C, lo,
                      hi, mid, half, beta, gamma, w, band, inv_scale):
        P = parents.shape[0]
        qp = np.empty((P, 7))
        pp = np.empty(P)
        for i in range(P):
            _row(qp, i, prev_q, parents[i])
            pp[i] = prev_psi[parents[i]]
        more = _parent_windows(K, t4, l2, l6, pp, qp, lo, hi, w, band)
        if more.shape[0] == 0:
            return l_psi, l_q, l_kind, l_C, l_bp
        psi2, q2, kind2, base2 = sorted_layer(K, t4, l2, l6, more, layer_joints(K, t4, l2, l6, more),
                                              np.full(more.shape[0], kind_id, dtype=np.int64), lo, hi, mid, half,
                                              beta)
        C2, bp2 = relax(prev_psi, prev_q, prev_C, psi2, q2, base2, w, band, inv_scale, gamma)
        return _merge(l_psi, l_q, l_kind, l_C, l_bp, psi2, q2, kind2, C2, bp2)

    @njit(cache=True)
    def coarse_step(K, t4, l2, l6, grid_psi, grid_q, dom_psi, prev_psi, prev_q, prev_C, prev_kind, lo, hi, mid, half,
                    beta, gamma, w, band, inv_scale, max_frontier, max_rescue):
        M, nd = grid_psi.shape[0], dom_psi.shape[0]
        psi = np.empty(M + nd)
        q = np.empty((M + nd, 7))
        kind = np.zeros(M + nd, dtype=np.int64)
        _span(psi, 0, grid_psi, 0, M)
        _span(psi, M, dom_psi, 0, nd)
        _rows(q, 0, grid_q, 0, M)
        _rows(q, M, layer_joints(K, t4, l2, l6, dom_psi), 0, nd)
        for i in range(M, M + nd):
            kind[i] = 1
        psi, q, kind, base = sorted_layer(K, t4, l2, l6, psi, q, kind, lo, hi, mid, half, beta)
        C, bp = relax(prev_psi, prev_q, prev_C, psi, q, base, w, band, inv_scale, gamma)
        fr = _subsample(needs_window(frontier(prev_C), prev_psi, prev_kind, psi, kind, C), max_frontier)
        psi, q, kind, C, bp = _with_windows(psi, q, kind, C, bp, 2, fr, K, t4, l2, l6, prev_psi, prev_q, prev_C, lo,
                                            hi, mid, half, beta, gamma, w, band, inv_scale)
        for i in range(C.shape[0]):
            if np.isfinite(C[i]):
                return psi, q, kind, C, bp
        reach = np.empty(prev_C.shape[0], dtype=np.int64)
        nr = 0
        for i in range(prev_C.shape[0]):
            if np.isfinite(prev_C[i]):
                reach[nr] = i
                nr += 1
        reach = _subsample(reach[:nr], max_rescue)
        return _with_windows(psi, q, kind, C, bp, 3, reach, K, t4, l2, l6, prev_psi, prev_q, prev_C, lo, hi, mid,
                             half, beta, gamma, w, band, inv_scale)

    @njit(cache=True)
    def coarse_block(K, t4, l2, l6, grid_psi, grid_q, dom_psi, dom_cuts, prev_psi, prev_q, prev_C, prev_kind, lo, hi,
                     mid, half, beta, gamma, w, band, inv_scale, max_frontier, max_rescue):
        L = K.shape[0]
        cap = L * (grid_psi.shape[0] + 16) + 64
        all_psi = np.empty(cap)
        all_q = np.empty((cap, 7))
        all_kind = np.empty(cap, dtype=np.int64)
        all_C = np.empty(cap)
        all_bp = np.empty(cap, dtype=np.int64)
        starts = np.zeros(L + 1, dtype=np.int64)
        dead = -1
        n_done = 0
        for i in range(L):
            d0, d1 = dom_cuts[i], dom_cuts[i + 1]
            dom = np.empty(d1 - d0)
            _span(dom, 0, dom_psi, d0, d1 - d0)
            psi, q, kind, C, bp = coarse_step(K[i], t4[i], l2, l6, grid_psi, grid_q[i], dom, prev_psi, prev_q,
                                              prev_C, prev_kind, lo, hi, mid, half, beta, gamma, w[i], band[i],
                                              inv_scale[i], max_frontier, max_rescue)
            m = psi.shape[0]
            s0 = starts[i]
            if s0 + m > cap:
                cap = 2 * (s0 + m)
                g_psi = np.empty(cap)
                g_q = np.empty((cap, 7))
                g_kind = np.empty(cap, dtype=np.int64)
                g_C = np.empty(cap)
                g_bp = np.empty(cap, dtype=np.int64)
                _span(g_psi, 0, all_psi, 0, s0)
                _rows(g_q, 0, all_q, 0, s0)
                _span(g_kind, 0, all_kind, 0, s0)
                _span(g_C, 0, all_C, 0, s0)
                _span(g_bp, 0, all_bp, 0, s0)
                all_psi, all_q, all_kind, all_C, all_bp = g_psi, g_q, g_kind, g_C, g_bp
            _span(all_psi, s0, psi, 0, m)
            _rows(all_q, s0, q, 0, m)
            _span(all_kind, s0, kind, 0, m)
            _span(all_C, s0, C, 0, m)
            _span(all_bp, s0, bp, 0, m)
            starts[i + 1] = s0 + m
            n_done = i + 1
            prev_psi, prev_q, prev_kind, prev_C = psi, q, kind, C
            reached = False
            for t in range(m):
                if np.isfinite(C[t]):
                    reached = True
                    break
            if not reached:
                dead = i
                break
        n = starts[n_done]
        return (all_psi[:n], all_q[:n], all_kind[:n], all_C[:n], all_bp[:n], starts[:n_done + 1], dead)

    @njit(cache=True)
    def start_costs(q, base, q_start, start_mode, gamma, half, w0):
        n = q.shape[0]
        C = base.copy()
        for i in range(n):
            if not C[i] < np.inf:  # outside the limits (joints maybe NaN): stays inf, as path_graph's
                continue
            if start_mode >= 1:
                acc = 0.0
                for j in range(7):
                    x = (q[i, j] - q_start[j]) / half[j]
                    acc += x * x
                C[i] += gamma * math.sqrt(acc)
            if start_mode == 2:
                for j in range(7):
                    if abs(q[i, j] - q_start[j]) > w0[j] + TOL_RAD:
                        C[i] = np.inf
                        break
        return C

    @njit(cache=True)
    def tube_pass(K, t4, l2, l6, psi_path, q_path, offsets, lo, hi, mid, half, beta, gamma, w, band, inv_scale,
                  q_start, start_mode):
        n = psi_path.shape[0]
        T = offsets.shape[0]
        cap = n * (T + 1) + 64
        all_psi = np.empty(cap)
        all_q = np.empty((cap, 7))
        all_bp = np.empty(cap, dtype=np.int64)
        start = np.zeros(n + 1, dtype=np.int64)
        prev_psi = np.zeros(0)
        prev_q = np.zeros((0, 7))
        prev_C = np.zeros(0)
        kinds = np.zeros(T + 1, dtype=np.int64)
        for k in range(n):
            psi = np.empty(T + 1)
            q = np.empty((T + 1, 7))
            psi[0] = psi_path[k]
            _row(q, 0, q_path, k)
            for i in range(T):
                psi[i + 1] = _wrap(psi_path[k] + offsets[i])
                _joints(K[k], t4[k], l2, l6, psi[i + 1], q[i + 1])
            psi, q, _, base = sorted_layer(K[k], t4[k], l2, l6, psi, q, kinds, lo, hi, mid, half, beta)
            if k == 0:
                C = start_costs(q, base, q_start, start_mode, gamma, half, w[0])
                bp = np.full(psi.shape[0], -1, dtype=np.int64)
            else:
                C, bp = relax(prev_psi, prev_q, prev_C, psi, q, base, w[k], band[k], inv_scale[k], gamma)
            m = psi.shape[0]
            s0 = start[k]
            if s0 + m > cap:                      # seam names made a layer larger: grow the storage
                cap = 2 * (s0 + m)
                grown_psi = np.empty(cap)
                grown_q = np.empty((cap, 7))
                grown_bp = np.empty(cap, dtype=np.int64)
                _span(grown_psi, 0, all_psi, 0, s0)
                _rows(grown_q, 0, all_q, 0, s0)
                _span(grown_bp, 0, all_bp, 0, s0)
                all_psi, all_q, all_bp = grown_psi, grown_q, grown_bp
            _span(all_psi, s0, psi, 0, m)
            _rows(all_q, s0, q, 0, m)
            _span(all_bp, s0, bp, 0, m)
            start[k + 1] = s0 + m
            prev_psi, prev_q, prev_C = psi, q, C
        out_psi = np.empty(n)
        out_q = np.empty((n, 7))
        i = int(np.argmin(prev_C))
        for k in range(n - 1, -1, -1):
            out_psi[k] = all_psi[start[k] + i]
            _row(out_q, k, all_q, start[k] + i)
            i = int(all_bp[start[k] + i])
        return out_psi, out_q

    @njit(cache=True)
    def _in_cell(x, a, width, strict):
        d = (x - a) % TWO_PI
        if strict:
            return d > 1e-12 and d < width - 1e-12
        return d <= width

    @njit(cache=True)
    def _two_roots_nan(A, B, C, roots):
        _root_pair(A, B, C, roots, 0, np.nan)

    @njit(cache=True)
    def _cut_points(K, l2, l6):
        out = np.empty(8)
        n = 0
        roots = np.empty(2)
        for e in range(4):
            j, rn, rd = _TAN[e, 0], _TAN[e, 1], _TAN[e, 2]
            lam = l2 if j < 3 else l6
            _two_roots_nan(K[rn, 0], K[rn, 1], K[rn, 2], roots)
            for u in range(2):
                x = roots[u]
                if np.isfinite(x) and lam * (K[rd, 0] * math.sin(x) + K[rd, 1] * math.cos(x) + K[rd, 2]) <= 1e-9:
                    out[n] = x
                    n += 1
        return _sorted(out[:n])

    @njit(cache=True)
    def layer_cells(K, t4, l2, l6, grid_psi, grid_q, lo, hi):
        M = grid_psi.shape[0]
        cuts_all = _cut_points(K, l2, l6)
        keep = np.zeros(cuts_all.shape[0], dtype=np.bool_)
        for u in range(cuts_all.shape[0]):
            ok = True
            for i in range(M):
                if abs(_wrap(cuts_all[u] - grid_psi[i])) <= 1e-12:
                    ok = False
                    break
            keep[u] = ok
        nc = 0
        for u in range(cuts_all.shape[0]):
            if keep[u]:
                nc += 1
        cuts = np.empty(nc)
        nc = 0
        for u in range(cuts_all.shape[0]):
            if keep[u]:
                cuts[nc] = cuts_all[u]
                nc += 1
        pts = np.empty(M + nc)
        _span(pts, 0, grid_psi, 0, M)
        _span(pts, M, cuts, 0, nc)
        qcut = layer_joints(K, t4, l2, l6, cuts)
        order = _argsort(pts)
        C = M + nc
        a = np.empty(C)
        qp = np.empty((C, 7))
        for i in range(C):
            o = order[i]
            a[i] = pts[o]
            if o < M:
                _row(qp, i, grid_q, o)
            else:
                _row(qp, i, qcut, o - M)
        b = np.empty(C)
        for i in range(C - 1):
            b[i] = a[i + 1]
        b[C - 1] = a[0] + TWO_PI
        qmin = np.empty((C, 7))
        qmax = np.empty((C, 7))
        full = np.zeros((C, 7), dtype=np.bool_)
        qa = np.empty(7)
        qb = np.empty(7)
        qm = np.empty(7)
        for i in range(C):
            ib = (i + 1) % C
            for j in range(7):
                qa[j] = qp[i, j]
                qb[j] = qp[ib, j]
            need = False
            for j in (0, 2, 4, 6):
                if abs(abs(qa[j]) - PI) < SEAM_TOL_RAD or abs(abs(qb[j]) - PI) < SEAM_TOL_RAD:
                    need = True
            if need:
                _joints(K, t4, l2, l6, _wrap(0.5 * (a[i] + b[i])), qm)
                for j in (0, 2, 4, 6):
                    on = abs(abs(qa[j]) - PI) < SEAM_TOL_RAD or abs(abs(qb[j]) - PI) < SEAM_TOL_RAD
                    if on:
                        if abs(abs(qa[j]) - PI) < SEAM_TOL_RAD:
                            qa[j] = math.copysign(PI, qm[j])
                        if abs(abs(qb[j]) - PI) < SEAM_TOL_RAD:
                            qb[j] = math.copysign(PI, qm[j])
            for j in range(7):
                qmin[i, j] = min(qa[j], qb[j])
                qmax[i, j] = max(qa[j], qb[j])
                if need:
                    qmin[i, j] = min(qmin[i, j], qm[j])
                    qmax[i, j] = max(qmax[i, j], qm[j])
        roots = np.empty(2)
        for jj in range(2):
            j = 1 if jj == 0 else 5
            row = CS2 if jj == 0 else CS6
            lam = l2 if jj == 0 else l6
            ka, kb, kc = K[row, 0], K[row, 1], K[row, 2]
            peak = math.atan2(ka, kb)
            R = math.hypot(ka, kb)
            for e in range(2):
                x = peak if e == 0 else peak + PI
                f = kc + R if e == 0 else kc - R
                t = lam * math.acos(min(1.0, max(-1.0, f)))
                for i in range(C):
                    if _in_cell(x, a[i], b[i] - a[i], False):
                        qmin[i, j] = min(qmin[i, j], t)
                        qmax[i, j] = max(qmax[i, j], t)
            for i in range(C):
                if min(abs(qmin[i, j]), abs(qmax[i, j])) < 1e-6 or (qmin[i, j] <= 0.0 and qmax[i, j] >= 0.0):
                    if jj == 0:
                        full[i, 0] = True
                        full[i, 2] = True
                    else:
                        full[i, 4] = True
                        full[i, 6] = True
        for e in range(4):
            j, rn, rd = _TAN[e, 0], _TAN[e, 1], _TAN[e, 2]
            lam = l2 if j < 3 else l6
            an, bn, cn = K[rn, 0], K[rn, 1], K[rn, 2]
            ad, bd, cd = K[rd, 0], K[rd, 1], K[rd, 2]
            _two_roots_nan(an, bn, cn, roots)
            for u in range(2):
                z = roots[u]
                if not np.isfinite(z) or lam * (ad * math.sin(z) + bd * math.cos(z) + cd) > 1e-9:
                    continue
                for i in range(C):
                    if _in_cell(z, a[i], b[i] - a[i], True):
                        full[i, j] = True
            _two_roots_nan(bd * cn - bn * cd, an * cd - ad * cn, an * bd - ad * bn, roots)
            for u in range(2):
                z = roots[u]
                if not np.isfinite(z):
                    continue
                sp, cp = math.sin(z), math.cos(z)
                t = math.atan2(lam * (an * sp + bn * cp + cn), lam * (ad * sp + bd * cp + cd))
                for i in range(C):
                    if _in_cell(z, a[i], b[i] - a[i], False):
                        qmin[i, j] = min(qmin[i, j], t)
                        qmax[i, j] = max(qmax[i, j], t)
        for i in range(C):
            for j in range(7):
                if j == 3:
                    qmin[i, j] = t4 - 1e-9
                    qmax[i, j] = t4 + 1e-9
                elif full[i, j]:
                    qmin[i, j] = lo[j] - 1.0 - 1e-9
                    qmax[i, j] = hi[j] + 1.0 + 1e-9
                else:
                    qmin[i, j] -= 1e-9
                    qmax[i, j] += 1e-9
        return a, b, qmin, qmax

    @njit(cache=True)
    def cells_step(a_p, b_p, reach_p, qmin_p, qmax_p, a_c, b_c, feas_c, qmin_c, qmax_c, w_rad, band_rad, ignore=-1):
        n_c = a_c.shape[0]
        out = np.zeros(n_c, dtype=np.bool_)
        ns = 0
        for i in range(reach_p.shape[0]):
            if reach_p[i]:
                ns += 1
        if ns == 0:
            return out
        src = np.empty(ns, dtype=np.int64)
        ns = 0
        for i in range(reach_p.shape[0]):
            if reach_p[i]:
                src[ns] = i
                ns += 1
        mid_p = np.empty(ns)
        half_p = np.empty(ns)
        hmax = 0.0
        for t in range(ns):
            mid_p[t] = 0.5 * (a_p[src[t]] + b_p[src[t]])
            half_p[t] = 0.5 * (b_p[src[t]] - a_p[src[t]])
            hmax = max(hmax, half_p[t])
        everything = band_rad >= PI
        for c in range(n_c):
            if not feas_c[c]:
                continue
            mc = 0.5 * (a_c[c] + b_c[c])
            hc = 0.5 * (b_c[c] - a_c[c])
            reach_rad = band_rad + hc + hmax
            found = False
            for shift in range(3):
                lo_i, hi_i = _band_slice(mid_p, mc, reach_rad, shift, everything)
                for t in range(lo_i, hi_i):
                    if abs(_wrap(mc - mid_p[t])) - hc - half_p[t] > band_rad:
                        continue
                    p = src[t]
                    ok = True
                    for j in range(7):
                        if j == ignore:
                            continue
                        if not (qmax_c[c, j] >= qmin_p[p, j] - w_rad[j] - TOL_RAD
                                and qmin_c[c, j] <= qmax_p[p, j] + w_rad[j] + TOL_RAD):
                            ok = False
                            break
                    if ok:
                        found = True
                        break
                if found:
                    break
            out[c] = found
        return out


if AVAILABLE:
    _fast.guard_cache(globals(), "_path_fast", (vars(_fast),))  # (it inlines _fast.joints_sc)
