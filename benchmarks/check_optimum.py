"""Check solve() against a dense arm-angle grid: global optimum and continuity (issue 8).

    .venv/bin/python benchmarks/check_optimum.py [--n 10000] [--grid 20000] [--presets ...] [--backend auto]

For each preset and each mode, on random reachable poses (a share of them near theta2 = 0, theta6 = 0, with
joints on their limits and, for +-180 degree joints, near +-pi):
  no_prev  T = FK(q), no q_prev: the objective beta ||x|| over all 8 configurations;
  hold     T = FK(q), q_prev = q: the answer must be q to 1e-9 rad;
  move     T = FK(q + delta), |delta_j| <= 1e-3 rad, q_prev = q: the answer within 10 max|delta| of q_prev
           wherever the grid, or the target q + delta itself, has a point that close (in the configurations
           solve() searches).
In every mode solve()'s objective (beta ||x|| + gamma ||(q - q_prev)/half_range||) must not exceed the grid's
minimum of the same objective by more than 1e-9: the grid is GRID values of psi per configuration plus every
feasible arc's ends, over the configurations solve() searches (all 8 without q_prev; with q_prev its own,
or, when that has no feasible arm angle, the other 7), plus the drawn target joints themselves where their
configuration is searched (a solution known independently of the domain code). Prints counts and the worst
cases, and how many of the misses are worse than a strict grid too (its samples counted only within the limits
themselves, not within LIMIT_TOL_RAD of them); exits 1 on a miss.
"""
from __future__ import annotations

import os

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from armangle_ik_ros.kinematics import (
    ALL_CONFIGS,
    ArmModel,
    _fast,
    forward_kinematics,
    solve,
)
from armangle_ik_ros.kinematics.arm_angle import config_of
from armangle_ik_ros.kinematics.constants import LIMIT_TOL_RAD

OBJ_TOL = 1e-9
SINGULAR_SIN = 1e-10   # the fallback's threshold (constants.SINGULAR_SIN), restated for the band samples
BAND_N = 401           # arm angles over +-BAND_HALF_RAD around a maximum of cos t2 / cos t6 at 1 (the fallback's
BAND_HALF_RAD = 2e-9   # band is ~1e-10 rad wide there)
SPLIT_N = 64           # splits tried per sum with q_prev (besides the two projections)
HOLD_TOL_RAD = 1e-9
PRESETS = ("iiwa14", "paper_sec7_1", "humanoid_sec7_3")
MODES = ("no_prev", "hold", "move")


def draw_q(arm: ArmModel, n: int, rng) -> np.ndarray:
    """Uniform joints within the limits; a fifth near theta2 = 0 or theta6 = 0 (exactly 0 down to 1e-3),
    for joints whose limits are +-pi a tenth near +-pi, a tenth with joints on their limits, a tenth with
    both (t2 or t6 within 1e-6 of 0 and joints on limits; where it is exactly 0, half of them with the other of
    t2 / t6 at 1e-9.5 .. 1e-7.5), and a tenth next to a straight elbow (half of them with joints on limits)."""
    q = rng.uniform(arm.lower_rad, arm.upper_rad, size=(n, 7))
    k = n // 10
    for j, rows in ((1, slice(0, k)), (5, slice(k, 2 * k))):
        m = rows.stop - rows.start
        mag = np.where(rng.random(m) < 0.2, 0.0, 10.0 ** rng.uniform(-12, -3, m))
        q[rows, j] = np.clip(mag * rng.choice([-1.0, 1.0], m), arm.lower_rad[j], arm.upper_rad[j])
    full = np.nonzero((arm.lower_rad <= -math.pi + 1e-9) & (arm.upper_rad >= math.pi - 1e-9))[0]
    if len(full):
        rows = slice(2 * k, 3 * k)
        m = rows.stop - rows.start
        j = rng.choice(full, m)
        sign = rng.choice([-1.0, 1.0], m)
        q[np.arange(rows.start, rows.stop), j] = sign * (math.pi - 10.0 ** rng.uniform(-10, -3, m))
    # a tenth with one to three joints exactly on a limit: two of them can leave a single feasible arm angle.
    # Not t4 on a limit at 0 (paper_sec7_1): a stretched elbow, where acos rounding limits the answers
    # (docs/design.md; answers up to ~2e-9 worse than the grid there).
    for i in range(3 * k, 4 * k):
        for j in rng.choice(7, size=rng.integers(1, 4), replace=False):
            lim = arm.upper_rad[j] if rng.random() < 0.5 else arm.lower_rad[j]
            if j != 3 or abs(lim) >= 1e-2:
                q[i, j] = lim
    # a tenth with both: t2 or t6 at 0 or 1e-9 .. 1e-6 and one to three other joints on a limit (the closed form's
    # split of t1 + t3 / t5 + t7 carries ~1e-16 / |sin t| there and a joint on a limit fell past it: moves were
    # answered up to 3 rad away before solve() refined small moves from q_prev, 2026-12-24)
    for i in range(4 * k, 5 * k):
        j = int(rng.choice([1, 5]))
        q[i, j] = 0.0 if rng.random() < 0.4 else rng.choice([-1.0, 1.0]) * 10.0 ** rng.uniform(-9, -6)
        if q[i, j] == 0.0 and rng.random() < 0.5:
            # and the other pair next to its own singularity: its joints sweep across the fallback's band of
            # this one, where the best split is a dip of up to 1e-1 (solved since 2026-12-25, BAND_SAMPLES)
            q[i, 6 - j] = rng.choice([-1.0, 1.0]) * 10.0 ** rng.uniform(-9.5, -7.5)
        for jj in rng.choice([0, 2, 3, 4, 6], size=rng.integers(1, 4), replace=False):
            lim = arm.upper_rad[jj] if rng.random() < 0.5 else arm.lower_rad[jj]
            if jj != 3 or abs(lim) >= 1e-2:
                q[i, jj] = lim
    # a tenth next to a straight elbow (t4 = +-1e-6 .. 1e-2, positive where the limits are; since 2026-12-25), half
    # of them with one to three other joints on a limit and a tangent joint at 0 (the closed form's ~1e-16 / |t4| of
    # rounding put such a joint past its limit: JOINT_LIMITS, and moves answered up to 4.2 rad away; moves across
    # t4 = 0 were answered 0.5-1.3 rad away before lambda4's neighbour was searched with q_prev's configuration)
    for i in range(5 * k, 6 * k):
        mag = 10.0 ** rng.uniform(-6, -2)
        q[i, 3] = mag if arm.lower_rad[3] >= 0.0 else rng.choice([-1.0, 1.0]) * mag
        if rng.random() < 0.5:
            for jj in rng.choice([0, 1, 2, 4, 5, 6], size=rng.integers(1, 4), replace=False):
                q[i, jj] = arm.upper_rad[jj] if rng.random() < 0.5 else arm.lower_rad[jj]
            if rng.random() < 0.5:
                q[i, rng.choice([0, 2, 4, 6])] = 0.0
    return np.clip(q, arm.lower_rad, arm.upper_rad)


if _fast.AVAILABLE:
    from numba import njit, prange

    @njit(cache=True)
    def _best_split(q, ia, ib, lo, hi, mid, ihalf, qprev, has_prev, beta, gamma):
        """In place: the split of q[ia] + q[ib] (mod 2 pi) within the limits with the lowest objective, written
        without the solver's code: without q_prev the closed-form minimizer of the split's quadratic (clipped),
        with it that and q_prev's projection and SPLIT_N equally spaced splits. False where none is within the
        limits."""
        best_f = np.inf
        best_a = q[ia]
        best_b = q[ib]
        qa0, qb0 = q[ia], q[ib]
        wa, wb = ihalf[ia] ** 2, ihalf[ib] ** 2
        for kk in (-1, 0, 1):
            total = qa0 + qb0 + 2.0 * math.pi * kk
            s_lo, s_hi = max(lo[ia], total - hi[ib]), min(hi[ia], total - lo[ib])
            if s_lo > s_hi:
                continue
            n_try = 2 + (SPLIT_N if has_prev else 0)
            for t in range(n_try):
                if t == 0:
                    s = (mid[ia] * wa + (total - mid[ib]) * wb) / (wa + wb)
                elif t == 1:
                    s = (qprev[ia] * wa + (total - qprev[ib]) * wb) / (wa + wb) if has_prev else s_lo
                else:
                    s = s_lo + (s_hi - s_lo) * (t - 2) / (SPLIT_N - 1)
                s = min(max(s, s_lo), s_hi)
                q[ia], q[ib] = s, total - s
                f = _fast._norm_objective(q, mid, ihalf, beta, gamma, qprev, has_prev)
                if f < best_f:
                    best_f, best_a, best_b = f, q[ia], q[ib]
        q[ia], q[ib] = best_a, best_b
        return best_f < np.inf

    @njit(cache=True, parallel=True)
    def _grid(Ts, geom, d, alpha, lo, hi, mid, ihalf, qprev, has_prev, cfg_use, beta, gamma, n_grid, f_min, d_min):
        """Per pose: the objective's minimum over psi = -pi + 2 pi k / n_grid, every arc end and, where t2 or t6
        touches 0, the fallback's band with the best splits (FK-checked), in the configurations flagged in
        cfg_use (N, 8); and the smallest max|q(psi) - q_prev| on the grid. ihalf: 1 / the half ranges, as the
        kernel's objective takes them."""
        N = Ts.shape[0]
        configs = np.array([[1, 1, 1], [1, 1, -1], [1, -1, 1], [1, -1, -1], [-1, 1, 1], [-1, 1, -1],
                            [-1, -1, 1], [-1, -1, -1]])
        for i in prange(N):
            K = np.empty((14, 3))
            q = np.empty(7)
            arcs_lo = np.empty(_fast.ARC_CAP)
            arcs_hi = np.empty(_fast.ARC_CAP)
            best = np.inf
            dbest = np.inf
            for c in range(8):
                if not cfg_use[i, c]:
                    continue
                l2, l4, l6 = float(configs[c, 0]), float(configs[c, 1]), float(configs[c, 2])
                t4 = _fast.coefficients_one(Ts[i], geom[0], geom[1], geom[2], geom[3], l4, K)
                n_arcs = _fast.domain_arcs(K, t4, l2, l6, lo, hi, arcs_lo, arcs_hi)
                if n_arcs == 0:
                    continue
                # where cos t2 / cos t6 reaches 1 (t2 / t6 touches 0): BAND_N more arm angles over +-BAND_HALF_RAD
                # around that maximum, each with the best split of the sum where the fallback applies (_best_split)
                peaks = np.full(2, np.nan)
                for e, row in enumerate((2, 9)):  # CS2, CS6
                    amp = math.sqrt(K[row, 0] ** 2 + K[row, 1] ** 2)
                    if abs(K[row, 2] + amp - 1.0) <= 1e-9:
                        peaks[e] = math.atan2(K[row, 0], K[row, 1])
                n_band = 2 * BAND_N
                for k in range(n_grid + 2 * n_arcs + n_band):
                    split = False
                    if k < n_grid:
                        psi = -math.pi + 2.0 * math.pi * k / n_grid
                    elif k < n_grid + 2 * n_arcs:
                        a = (k - n_grid) // 2
                        psi = arcs_lo[a] if (k - n_grid) % 2 == 0 else arcs_hi[a]
                        psi = psi - 2.0 * math.pi * math.floor((psi + math.pi) / (2.0 * math.pi))
                    else:
                        kb = k - n_grid - 2 * n_arcs
                        if peaks[kb // BAND_N] != peaks[kb // BAND_N]:
                            continue
                        psi = peaks[kb // BAND_N] + BAND_HALF_RAD * (2.0 * (kb % BAND_N) / (BAND_N - 1) - 1.0)
                        split = True
                    _fast.joints_one(K, t4, l2, l6, psi, True, q)
                    if split:
                        ok = True
                        for jj in (1, 5):
                            if abs(math.sin(q[jj])) < SINGULAR_SIN and math.cos(q[jj]) > 0.0:
                                ok &= _best_split(q, jj - 1, jj + 1, lo, hi, mid, ihalf, qprev[i], has_prev, beta,
                                                  gamma)
                        # strictly within the limits, as the answers are: LIMIT_TOL_RAD's 1e-12 of slack is ~1e-12
                        # rad of psi beside an arc end, where t5 / t7 of a pair at |sin t| ~ 1e-9 sweep at ~1e9 rad
                        # per rad (a sample 1.5e-13 rad outside scored 6e-6 below the arc's end)
                        for jj in range(7):
                            ok &= lo[jj] <= q[jj] <= hi[jj]
                        if not ok:
                            continue
                    f = _fast._objective(q, lo, hi, mid, ihalf, beta, gamma, qprev[i], has_prev)
                    if split and f < best:
                        pos, ang, fro = _fast._fk_error(d, alpha, q, Ts[i])
                        if not (pos <= 1e-9 and ang <= 1e-9):
                            f = np.inf
                    if f < best:
                        best = f
                    if has_prev and f < np.inf:
                        dm = 0.0
                        for j in range(7):
                            dm = max(dm, abs(q[j] - qprev[i, j]))
                        dbest = min(dbest, dm)
            f_min[i] = best
            d_min[i] = dbest


def grid_minimum(arm, Ts, q_prev, cfg_use, beta, gamma, n_grid):
    N = len(Ts)
    f_min = np.full(N, np.inf)
    d_min = np.full(N, np.inf)
    qp = np.zeros((N, 7)) if q_prev is None else np.ascontiguousarray(q_prev)
    _grid(np.ascontiguousarray(Ts), arm.geometry_m, arm.d_m, arm.alpha_rad, arm.lower_rad.copy(),
          arm.upper_rad.copy(), arm.mid_rad, 1.0 / arm.half_range_rad, qp, q_prev is not None, cfg_use, beta, gamma,
          n_grid, f_min, d_min)
    return f_min, d_min


def searched_configs(arm, Ts, q_prev) -> np.ndarray:
    """(N, 8) the configurations solve() searches: all 8, or q_prev's own if it has a feasible arm angle."""
    N = len(Ts)
    use = np.ones((N, 8), dtype=bool)
    if q_prev is None:
        return use
    K = np.empty((14, 3))
    arcs_lo = np.empty(_fast.ARC_CAP)
    arcs_hi = np.empty(_fast.ARC_CAP)
    for i in range(N):
        own = int(np.nonzero(np.all(ALL_CONFIGS == np.array(config_of(q_prev[i])), axis=1))[0][0])
        l2, l4, l6 = (float(v) for v in ALL_CONFIGS[own])
        t4 = _fast.coefficients_one(Ts[i], *arm.geometry_m, l4, K)
        if _fast.domain_arcs(K, t4, l2, l6, arm.lower_rad.copy(), arm.upper_rad.copy(), arcs_lo, arcs_hi) > 0:
            use[i] = False
            use[i, own] = True
        else:
            use[i, own] = False
    return use


def check(arm: ArmModel, mode: str, n: int, n_grid: int, seed: int, backend: str = "auto",
          search: str = "global") -> dict:
    rng = np.random.default_rng(seed)
    q = draw_q(arm, n, rng)
    q_prev = None
    delta = np.zeros((n, 7))
    target = q
    if mode in ("hold", "move"):
        q_prev = q
    if mode == "move":
        delta = rng.uniform(-1e-3, 1e-3, size=(n, 7))
        target = np.clip(q + delta, arm.lower_rad, arm.upper_rad)
        delta = target - q
    Ts = forward_kinematics(arm, target)
    beta, gamma = 0.5, 1.0
    t0 = time.perf_counter()
    res = [solve(arm, Ts[i], q_prev=None if q_prev is None else q_prev[i], backend=backend, search=search)
           for i in range(n)]
    solve_s = time.perf_counter() - t0
    cfg_use = searched_configs(arm, Ts, q_prev)
    f_grid, d_grid = grid_minimum(arm, Ts, q_prev, cfg_use, beta, gamma, n_grid)
    f_ours = np.array([r.objective if r.ok else np.inf for r in res])
    Q = np.array([r.q if r.ok else np.full(7, np.nan) for r in res])
    # the objective without the pose term (alpha ||T_d - T|| ~ 1e-16), recomputed from the returned q
    x = (Q - arm.mid_rad) / arm.half_range_rad
    f_ours = beta * np.linalg.norm(x, axis=1)
    if q_prev is not None:
        f_ours = f_ours + gamma * np.linalg.norm((Q - q_prev) / arm.half_range_rad, axis=1)
    f_ours = np.where(np.isfinite(f_ours), f_ours, np.inf)
    # The drawn joints are a solution known without the solver's domain code (the grid's arc ends come from
    # it): a reference too wherever their configuration is one solve() searches. It alone catches an arm angle
    # feasible at a single point (two joints on a limit) that the domain code misses.
    f_known = beta * np.linalg.norm((target - arm.mid_rad) / arm.half_range_rad, axis=1)
    if q_prev is not None:
        f_known = f_known + gamma * np.linalg.norm((target - q_prev) / arm.half_range_rad, axis=1)
    own = [int(np.nonzero(np.all(ALL_CONFIGS == np.array(config_of(t)), axis=1))[0][0]) for t in target]
    known = cfg_use[np.arange(n), own]
    f_grid = np.minimum(f_grid, np.where(known, f_known, np.inf))
    if q_prev is not None:  # the target itself is max|delta| from q_prev: a solution that close exists
        d_grid = np.minimum(d_grid, np.where(known, np.max(np.abs(target - q_prev), axis=1), np.inf))
    excess = f_ours - f_grid
    worse = np.nonzero((excess > OBJ_TOL) | (~np.isfinite(f_ours) & np.isfinite(f_grid)))[0]
    # the misses again against a strict grid: the limits narrowed by LIMIT_TOL_RAD (short of +-pi), so that its plain
    # samples count only within the limits themselves (the kernel's objective takes LIMIT_TOL_RAD of slack, which
    # the answers do not get: at a joint's extreme on a limit 1e-12 rad of slack opens ~1e-6 rad of psi), with the
    # target joints as before
    strict = worse[:0]
    if len(worse):
        tol = LIMIT_TOL_RAD
        narrow = arm.with_limits(np.where(arm.lower_rad > -math.pi, arm.lower_rad + tol, arm.lower_rad),
                                 np.where(arm.upper_rad < math.pi, arm.upper_rad - tol, arm.upper_rad))
        f_strict, _ = grid_minimum(narrow, Ts[worse], None if q_prev is None else q_prev[worse], cfg_use[worse],
                                   beta, gamma, n_grid)
        f_strict = np.minimum(f_strict, np.where(known[worse], f_known[worse], np.inf))
        ex_s = f_ours[worse] - f_strict
        strict = worse[(ex_s > OBJ_TOL) | (~np.isfinite(f_ours[worse]) & np.isfinite(f_strict))]
    out = {"preset": arm.name, "mode": mode, "n": n, "grid": n_grid, "backend": backend, "search": search,
           "solved": int(np.isfinite(f_ours).sum()), "grid_feasible": int(np.isfinite(f_grid).sum()),
           "worse": len(worse), "worst_excess": float(np.nanmax(np.where(np.isfinite(excess), excess, -np.inf)))
           if np.any(np.isfinite(excess)) else 0.0, "better_than_grid": int(np.sum(excess < -1e-6)),
           "worse_idx": worse[:10].tolist(), "worse_strict": len(strict), "worse_strict_idx": strict[:10].tolist(),
           "solve_ms": 1e3 * solve_s / n}
    if mode == "hold":
        dev = np.max(np.abs(Q - q), axis=1)
        bad = np.nonzero(~(dev <= HOLD_TOL_RAD))[0]
        out.update(hold_fail=len(bad), hold_worst=float(np.nanmax(dev)), hold_idx=bad[:10].tolist())
    if mode == "move":
        dmax = np.max(np.abs(delta), axis=1)
        dev = np.max(np.abs(Q - q_prev), axis=1)
        exists = d_grid <= 10.0 * dmax
        bad = np.nonzero(exists & ~(dev <= 10.0 * dmax))[0]
        out.update(move_fail=len(bad), move_worst_ratio=float(np.nanmax(dev / np.maximum(dmax, 1e-300))),
                   move_exists=int(exists.sum()), move_idx=bad[:10].tolist())
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n", type=int, default=10000, help="poses per preset and mode (default 10000)")
    ap.add_argument("--grid", type=int, default=20000, help="psi values per configuration (default 20000)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--presets", nargs="+", default=list(PRESETS))
    ap.add_argument("--modes", nargs="+", choices=MODES, default=list(MODES))
    ap.add_argument("--backend", choices=("auto", "numba", "numpy"), default="auto")
    ap.add_argument("--search", choices=("global", "interval"), default="global")
    args = ap.parse_args(argv)
    if not _fast.AVAILABLE:
        print("the dense grid runs compiled: needs numba", file=sys.stderr)
        return 2
    failed = False
    print(f"{'preset':<17}{'mode':<9}{'n':>7}{'solved':>8}{'worse':>7}{'worst excess':>14}{'<grid-1e-6':>11}"
          f"{'hold/move fail':>16}{'ms/solve':>10}")
    for name in args.presets:
        arm = ArmModel.preset(name)
        for mode in args.modes:
            r = check(arm, mode, args.n, args.grid, args.seed, args.backend, args.search)
            extra = r.get("hold_fail", r.get("move_fail", "-"))
            print(f"{name:<17}{mode:<9}{r['n']:>7}{r['solved']:>8}{r['worse']:>7}{r['worst_excess']:>14.2e}"
                  f"{r['better_than_grid']:>11}{extra!s:>16}{r['solve_ms']:>10.3f}", flush=True)
            if r["worse"] or r.get("hold_fail") or r.get("move_fail"):
                failed = True
                print(f"   misses: {r['worse_idx']} hold {r.get('hold_idx')} move {r.get('move_idx')} "
                      f"(hold worst {r.get('hold_worst')}, move worst ratio {r.get('move_worst_ratio')}); "
                      f"worse than a strict grid too: {r['worse_strict']} {r['worse_strict_idx']}")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
