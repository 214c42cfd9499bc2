"""The compiled kernel (numba) must give the numpy reference path's answers (both chosen explicitly with
backend=...; the kernel searches by branch and bound, the reference by graded sampling: two methods)."""
import math

import numpy as np
import pytest

from armangle_ik_ros.kinematics import (
    ALL_CONFIGS,
    ArmModel,
    _fast,
    forward_kinematics,
    pose_error,
    solve,
    solve_batch,
)

pytestmark = pytest.mark.skipif(not _fast.AVAILABLE, reason="numba not installed")


def objective(arm, Q, q_prev=None, beta=0.5, gamma=1.0):
    """Eq. 46-47's joint term (+ minimum change); the pose term is ~1e-16 for both paths."""
    f = beta * np.linalg.norm((Q - arm.mid_rad) / arm.half_range_rad, axis=-1)
    if q_prev is not None:
        f = f + gamma * np.linalg.norm((Q - q_prev) / arm.half_range_rad, axis=-1)
    return f


def assert_same_answers(arm, Qf, okf, Qr, okr, q_prev=None):
    np.testing.assert_array_equal(okf, okr)
    # Same optimum: objectives equal to rounding; joints equal up to the flatness of the objective there.
    np.testing.assert_allclose(objective(arm, Qf[okf], None if q_prev is None else q_prev[okf]),
                               objective(arm, Qr[okr], None if q_prev is None else q_prev[okr]), atol=1e-9)
    np.testing.assert_allclose(Qf[okf], Qr[okr], atol=1e-5)


@pytest.fixture
def numpy_path():
    def run(fn, *args, **kwargs):
        return fn(*args, backend="numpy", **kwargs)
    return run


def fast(fn, *args, **kwargs):
    return fn(*args, backend="numba", **kwargs)


@pytest.mark.parametrize("name", ["paper_sec7_1", "iiwa14", "humanoid_sec7_3"])
def test_single_pose_kernel_matches_numpy(name, numpy_path):
    arm = ArmModel.preset(name)
    rng = np.random.default_rng(51)
    q = np.concatenate([rng.uniform(arm.lower_rad, arm.upper_rad, (60, 7)), rng.uniform(-math.pi, math.pi, (60, 7))])
    Ts = forward_kinematics(arm, q)
    for qi, T in zip(q, Ts, strict=True):
        fast_res = fast(solve, arm, T)
        ref = numpy_path(solve, arm, T)
        assert fast_res.backend == "numba" and ref.backend == "numpy"
        assert fast_res.ok == ref.ok and fast_res.status == ref.status, (fast_res, ref)
        if fast_res.ok:
            # same global optimum: the objective to 1e-9 (the joints as far as the optimum is flat)
            assert abs(fast_res.objective - ref.objective) <= 1e-9, (fast_res, ref)
            pos, ang = pose_error(T, forward_kinematics(arm, fast_res.q))
            assert pos <= 1e-10 and ang <= 1e-10
            assert arm.within_limits(fast_res.q)
            assert fast_res.domain.contains(fast_res.psi, 1e-9)
        # with a previous solution and narrowed windows (the path solver's call)
        lo, hi = qi - 0.2, qi + 0.2
        fast_res = fast(solve, arm, T, q_prev=qi, lower_rad=lo, upper_rad=hi)
        ref = numpy_path(solve, arm, T, q_prev=qi, lower_rad=lo, upper_rad=hi)
        assert fast_res.ok == ref.ok
        if fast_res.ok:
            assert abs(fast_res.objective - ref.objective) <= 1e-9
            np.testing.assert_allclose(fast_res.q, ref.q, atol=1e-7)


@pytest.mark.parametrize("name", ["paper_sec7_1", "iiwa14", "humanoid_sec7_3"])
def test_batch_kernel_matches_numpy(name, numpy_path):
    """The kernel skips arcs and pieces by a lower bound of the objective (branch and bound); on 2000 poses
    per arm it must still return the numpy reference's optimum, which samples every arc."""
    arm = ArmModel.preset(name)
    rng = np.random.default_rng(52)
    q = np.concatenate([rng.uniform(arm.lower_rad, arm.upper_rad, (1000, 7)),
                        rng.uniform(-math.pi, math.pi, (1000, 7))])
    Ts = forward_kinematics(arm, q)
    Ts[5, 0, 0] = np.nan
    Qf, okf = fast(solve_batch, arm, Ts)
    Qr, okr = numpy_path(solve_batch, arm, Ts)
    assert_same_answers(arm, Qf, okf, Qr, okr)
    assert not okf[5]
    for cfg in ALL_CONFIGS[:2]:
        Qf, okf = fast(solve_batch, arm, Ts, config=tuple(cfg))
        Qr, okr = numpy_path(solve_batch, arm, Ts, config=tuple(cfg))
        assert_same_answers(arm, Qf, okf, Qr, okr)
    Qf, okf = fast(solve_batch, arm, Ts, q_prev=q)
    Qr, okr = numpy_path(solve_batch, arm, Ts, q_prev=q)
    assert_same_answers(arm, Qf, okf, Qr, okr, q_prev=q)


def _canonical_arcs(arcs):
    """Arcs as sorted (lo, hi) with lo in [-pi, pi): the same arc on the circle may be written from either
    side of +-pi ([6.12, 2pi] is [-0.163, 0])."""
    out = []
    for lo, hi in arcs:
        start = (lo + math.pi) % (2.0 * math.pi) - math.pi
        if abs(start - math.pi) < 1e-12:
            start = -math.pi
        out.append((start, start + (hi - lo)))
    return sorted(out)


@pytest.mark.parametrize("name", ["paper_sec7_1", "iiwa14", "humanoid_sec7_3"])
def test_kernel_domain_arcs_match_the_numpy_domain(name):
    """The kernel's per-configuration arcs (shared partition, limit bitmasks, lambda = -1 by symmetry, cut
    at the +-pi seams) are the numpy closed-form domain, also at the shoulder/wrist singular fallbacks
    (theta2 = 0, theta6 = 0)."""
    from armangle_ik_ros.kinematics import feasible_arm_angles

    arm = ArmModel.preset(name)
    rng = np.random.default_rng(53)
    q = rng.uniform(arm.lower_rad, arm.upper_rad, (120, 7))
    q[40:60, 1] = 0.0
    q[60:80, 5] = 0.0
    q[80:100, [1, 5]] = 0.0
    Ts = forward_kinematics(arm, q)
    K = np.empty((14, 3))
    arcs_lo = np.empty(_fast.ARC_CAP)
    arcs_hi = np.empty(_fast.ARC_CAP)
    lo, hi = arm.lower_rad.copy(), arm.upper_rad.copy()
    n_compared = 0
    for T in Ts:
        for cfg in ALL_CONFIGS:
            t4 = _fast.coefficients_one(T, *arm.geometry_m, float(cfg[1]), K)
            n = _fast.domain_arcs(K, t4, float(cfg[0]), float(cfg[2]), lo, hi, arcs_lo, arcs_hi)
            ref = feasible_arm_angles(arm, T, tuple(cfg)).arcs
            got = _canonical_arcs(zip(arcs_lo[:n], arcs_hi[:n], strict=True))
            want = _canonical_arcs(ref)
            assert len(got) == len(want), (cfg, got, want)
            np.testing.assert_allclose(np.array(got).reshape(-1, 2), np.array(want).reshape(-1, 2), atol=1e-9)
            n_compared += n
    assert n_compared > 100  # the poses do have feasible arcs to compare



@pytest.mark.parametrize("name", ["paper_sec7_1", "iiwa14", "humanoid_sec7_3"])
def test_partition_masks_equal_every_piece_evaluated(name):
    """partition re-evaluates only the joints whose roots bound a piece: its verdicts must be those of
    evaluating every joint at every piece's midpoint (also at t2 = 0 / t6 = 0 and with narrowed windows)."""
    from armangle_ik_ros.kinematics.arm_angle import joints_from_coefficients

    arm = ArmModel.preset(name)
    rng = np.random.default_rng(57)
    q = rng.uniform(arm.lower_rad, arm.upper_rad, (150, 7))
    q[40:60, 1] = 0.0
    q[60:80, 5] = 0.0
    q[80:100, [1, 5]] = 0.0
    Ts = forward_kinematics(arm, q)
    bounds = np.empty(_fast.ARC_CAP)
    masks = np.empty(_fast.ARC_CAP, dtype=np.int64)
    K = np.empty((14, 3))
    n_pieces = 0
    for i, T in enumerate(Ts):
        lo, hi = arm.lower_rad.copy(), arm.upper_rad.copy()
        if i >= 100:  # windows around the pose (as the node's velocity windows)
            lo = np.maximum(lo, q[i] - rng.uniform(0.01, 0.5, 7))
            hi = np.minimum(hi, q[i] + rng.uniform(0.01, 0.5, 7))
        for l4 in (1.0, -1.0):
            t4 = _fast.coefficients_one(T, *arm.geometry_m, l4, K)
            E = _fast.partition(K, t4, lo, hi, bounds, masks)
            mids = 0.5 * (bounds[:E] + bounds[1:E + 1])
            wide = np.diff(bounds[:E + 1]) >= 1e-13
            Q, flags = joints_from_coefficients(K[None], np.array([t4]), np.ones(1), np.ones(1), mids[None],
                                                precise=False, return_flags=True)
            Q, flags = Q[0], flags[0]
            tol = 1e-12
            for k in np.nonzero(wide)[0]:
                want = 0
                for j in range(7):
                    if lo[j] - tol <= Q[k, j] <= hi[j] + tol:
                        want |= 1 << j
                    if j == 3:
                        continue
                    if j in (1, 5):
                        alt = -Q[k, j]
                    elif flags[k] & (1 if j < 3 else 2):
                        alt = Q[k, j]
                    else:
                        alt = (Q[k, j] + 2 * math.pi) % (2 * math.pi) - math.pi
                    if lo[j] - tol <= alt <= hi[j] + tol:
                        want |= 1 << (7 + j)
                assert masks[k] == want, (i, l4, k, bin(masks[k]), bin(want))
            n_pieces += int(wide.sum())
    assert n_pieces > 1000


def test_kernels_run_without_reference_counting():
    """The pinned numba has the _nrt option, so the allocation-free kernels compile without reference counting
    (a numba that drops it falls back to plain njit: the same answers, ~1.4x slower; this notices it)."""
    assert _fast.NO_RC == {"_nrt": False}


def test_fast_atan2_is_libm_to_a_few_ulp():
    """The kernel's inlined atan2: within 4 ulp of math.atan2 over all octants and magnitudes, and the same
    signed zeros, +-pi and special values."""
    rng = np.random.default_rng(3)
    n = 200_000
    y = rng.normal(size=n) * np.exp(rng.uniform(-30, 30, n))
    x = rng.normal(size=n) * np.exp(rng.uniform(-30, 30, n))
    y[:1000] = x[:1000] * rng.choice([-1.0, 1.0], 1000)  # |y| = |x|: the octant edges
    y[1000:2000] = x[1000:2000] * math.tan(math.pi / 8) * (1 + rng.uniform(-1e-15, 1e-15, 1000))
    got = np.array([_fast.fast_atan2(a, b) for a, b in zip(y[:20000], x[:20000], strict=True)])
    want = np.arctan2(y[:20000], x[:20000])
    ulp = np.abs(got - want) / np.spacing(np.abs(want))
    assert ulp.max() <= 4.0, ulp.max()
    special = [0.0, -0.0, 1e-300, -1e-300, 1.0, -1.0, math.inf, -math.inf, math.nan]
    for a in special:
        for b in special:
            g, w = _fast.fast_atan2(a, b), math.atan2(a, b)
            assert (g == w and math.copysign(1, g) == math.copysign(1, w)) or (g != g and w != w), (a, b, g, w)


def _box_pieces(arm, rng, n):
    """n random monotone-piece boxes (qa, qb) within iiwa14's limits."""
    for _ in range(n):
        qa = rng.uniform(arm.lower_rad, arm.upper_rad)
        yield qa, np.clip(qa + rng.normal(scale=0.2, size=7), arm.lower_rad, arm.upper_rad)


def test_box_bound_without_q_prev_is_the_exact_minimum_over_the_box():
    """Without q_prev the objective is one norm, whose least value over a box is the distance to the box
    (per joint): _box_bound returns that (lowered by its rounding margin) for any ub, checked against 4,000
    points drawn in each box and the box's nearest point to the middle (where it is attained)."""
    arm = ArmModel.preset("iiwa14")
    rng = np.random.default_rng(12)
    lo, hi, mid, half = arm.lower_rad, arm.upper_rad, arm.mid_rad, arm.half_range_rad
    for qa, qb in _box_pieces(arm, rng, 200):
        got = {_fast._box_bound(qa, qb, lo, hi, mid, 1.0 / half, np.zeros(7), False, 0.5, 1.0, ub)
               for ub in (math.inf, -math.inf, 0.3, 1.0)}
        assert len(got) == 1
        bound = got.pop()
        X = rng.uniform(np.minimum(qa, qb), np.maximum(qa, qb), size=(4000, 7))
        nearest = np.clip(mid, np.minimum(qa, qb), np.maximum(qa, qb))
        f = 0.5 * np.linalg.norm((np.vstack([X, nearest]) - mid) / half, axis=1)
        assert bound <= f.min()
        assert f[-1] - bound <= 1e-9 * f[-1] + 2e-12


def test_box_bound_skips_the_tangent_bounds_only_where_the_box_prunes():
    """With q_prev, _box_bound(.., ub) may stop at the box bound only where that already prunes the piece
    (>= ub - PRUNE_TOL): the prune decision is that of the full bound for every ub, and a piece that is kept
    gets the full bound, bit for bit. ub is drawn around both bounds, where a wrong threshold would show."""
    arm = ArmModel.preset("iiwa14")
    rng = np.random.default_rng(11)
    lo, hi, mid = arm.lower_rad, arm.upper_rad, arm.mid_rad
    ihalf = 1.0 / arm.half_range_rad
    tol = _fast.PRUNE_TOL
    n_skipped = n_kept = 0
    for qa, qb in _box_pieces(arm, rng, 400):
        qprev = rng.uniform(lo, hi)
        full = _fast._box_bound(qa, qb, lo, hi, mid, ihalf, qprev, True, 0.5, 1.0, math.inf)
        box = _fast._box_bound(qa, qb, lo, hi, mid, ihalf, qprev, True, 0.5, 1.0, -math.inf)
        assert box <= full
        for ub in (box, box + 0.5 * tol, box + 2 * tol, full, full + 0.5 * tol, full + 2 * tol,
                   0.5 * (box + full), rng.uniform(0.0, 2.0)):
            got = _fast._box_bound(qa, qb, lo, hi, mid, ihalf, qprev, True, 0.5, 1.0, ub)
            assert (got >= ub - tol) == (full >= ub - tol), (qa, qb, ub, got, full)
            if got < ub - tol:
                assert got == full
                n_kept += 1
            else:
                n_skipped += got != full
    assert n_skipped > 0 and n_kept > 0  # both paths ran, and the tangent bounds raised some pieces


@pytest.mark.parametrize("name", ["paper_sec7_1", "iiwa14", "humanoid_sec7_3"])
def test_config_bound_is_below_the_objective_at_every_arm_angle(name):
    """The global search skips a configuration whose whole-circle bound cannot beat the best value found, so
    the bound must not exceed the objective anywhere on the circle (limits aside): a dense scan of every
    configuration, with and without q_prev, on random poses and on t2 = 0, t6 = 0 and joints near +-pi."""
    from armangle_ik_ros.kinematics.arm_angle import joints_from_coefficients

    arm = ArmModel.preset(name)
    rng = np.random.default_rng(91)
    q = rng.uniform(arm.lower_rad, arm.upper_rad, (120, 7))
    q[30:40, 1] = 0.0
    q[40:50, 5] = 0.0
    q[50:60, 1] = rng.uniform(-1e-3, 1e-3, 10)
    q[60:80, 0] = np.clip(np.pi - rng.uniform(0, 0.2, 20), arm.lower_rad[0], arm.upper_rad[0])
    q[60:80, 6] = np.clip(-np.pi + rng.uniform(0, 0.2, 20), arm.lower_rad[6], arm.upper_rad[6])
    Ts = forward_kinematics(arm, q)
    psi = np.linspace(-np.pi, np.pi, 20001)
    configs = np.ascontiguousarray(ALL_CONFIGS, dtype=np.int64)
    beta, gamma = 0.5, 1.0
    K = np.empty((2, 14, 3))
    t4 = np.empty(2)
    spec = np.empty((2, _fast.N_SPEC))
    n_pruning = 0
    for i, T in enumerate(Ts):
        for bb, l4 in enumerate((1.0, -1.0)):
            t4[bb] = _fast.coefficients_one(T, *arm.geometry_m, l4, K[bb])
            _fast.branch_spec(K[bb], spec[bb], np.empty(2))
        q_prev = q[(i + 1) % len(q)]
        for ic, cfg in enumerate(configs):
            bb = 0 if cfg[1] > 0 else 1
            Q = joints_from_coefficients(K[bb][None], t4[bb:bb + 1], cfg[:1].astype(float), cfg[2:].astype(float),
                                         psi[None], precise=False)[0]
            x = (Q - arm.mid_rad) / arm.half_range_rad
            f = beta * np.linalg.norm(x, axis=-1)
            fp = f + gamma * np.linalg.norm((Q - q_prev) / arm.half_range_rad, axis=-1)
            ihalf = 1.0 / arm.half_range_rad
            lb = _fast._config_bound(ic, configs, t4, arm.mid_rad, ihalf, q_prev, False, beta, gamma, spec)
            lbp = _fast._config_bound(ic, configs, t4, arm.mid_rad, ihalf, q_prev, True, beta, gamma, spec)
            assert lb <= f.min() + 1e-12, (i, cfg, lb, f.min())
            assert lbp <= fp.min() + 1e-12, (i, cfg, lbp, fp.min())
            n_pruning += lb > 0.5 * f.min()
    assert n_pruning > 200  # the bound is not trivially 0


@pytest.mark.parametrize("l2", [1, -1])
def test_config_bound_where_a_joint_only_touches_the_atan2_cut(l2):
    """A tangent joint whose (f_d, f_n) ellipse touches the negative f_d axis (the cut) without crossing it:
    f_n has a double root there, both stationary values lie on one side of +-pi, and the range is the hull
    of them, not the wrapped complement (review of the lazy configurations, 2026-12-15). Synthetic
    coefficients: only joint 1 varies with psi; mid of joint 1 inside its range."""
    from armangle_ik_ros.kinematics.arm_angle import joints_from_coefficients
    from armangle_ik_ros.kinematics.constants import CS2, CS6, FD1, FD3, FD5, FD7, FN1, SD13, SD57

    K = np.zeros((14, 3))
    K[:, 2] = 0.3
    K[[FD3, FD5, FD7, SD13, SD57], 2] = 1.0
    K[[CS2, CS6], 2] = 0.5
    sgn = float(l2)  # lambda2 = -1 flips (f_n, f_d): the mirror ellipse touches the positive f_d axis
    K[FN1] = sgn * np.array([1.0, 0.0, 1.0])
    K[FD1] = sgn * np.array([0.0, 0.5, -2.0])
    Ks = np.stack([K, K])
    t4 = np.array([0.4, -0.4])
    spec = np.empty((2, _fast.N_SPEC))
    for bb in range(2):
        _fast.branch_spec(Ks[bb], spec[bb], np.empty(2))
    configs = np.ascontiguousarray(ALL_CONFIGS, dtype=np.int64)
    psi = np.linspace(-np.pi, np.pi, 40001)
    half = np.full(7, 2.5)
    for mid0 in (2.5, 3.0, -3.0, 0.0):
        mid = np.zeros(7)
        mid[0] = mid0
        for ic, cfg in enumerate(configs):
            if cfg[0] != l2:
                continue
            bb = 0 if cfg[1] > 0 else 1
            Q = joints_from_coefficients(Ks[bb][None], t4[bb:bb + 1], cfg[:1].astype(float), cfg[2:].astype(float),
                                         psi[None], precise=False)[0]
            f = 0.5 * np.linalg.norm((Q - mid) / half, axis=-1)
            lb = _fast._config_bound(ic, configs, t4, mid, 1.0 / half, mid, False, 0.5, 1.0, spec)
            assert lb <= f.min() + 1e-12, (mid0, cfg, lb, f.min())


@pytest.mark.parametrize("name", ["iiwa14", "humanoid_sec7_3"])
def test_reused_work_buffers_carry_nothing_between_solves(name):
    """solve() keeps one set of kernel work buffers per thread and solve_batch one per chunk of poses: no solve may
    depend on what the buffers held before it. One set shared by solves of every kind (all 8 configurations, q_prev's
    own, the other 7, one configuration, both searches, a tolerance that makes the FK check refuse candidates and
    so runs the per-configuration fallback, windows with no solution) gives bit for bit what a set zeroed before
    each call gives, and what a set filled with NaN and junk before each call gives."""
    from armangle_ik_ros.kinematics import solver

    arm = ArmModel.preset(name)
    rng = np.random.default_rng(7)
    shared = _fast.new_work()
    zeroed = _fast.new_work()
    junk = _fast.new_work()

    def refill(bufs, fill):
        wf, wi, wb = bufs
        if fill == "zero":
            wf[:] = 0.0
            wi[:] = 0
            wb[:] = False
        else:
            wf[:] = np.nan
            wi[:] = rng.integers(-10**6, 10**6, size=wi.shape)
            wb[:] = rng.random(wb.shape) < 0.5
    refill(shared, "junk")
    all8 = np.ascontiguousarray(ALL_CONFIGS, dtype=np.int64)
    option_sets = [{}, {"search": "interval"}, {"pos_tol_m": 2e-16}]
    n_ok = n_fail = n_refused = 0
    for k in range(40):
        q = rng.uniform(arm.lower_rad, arm.upper_rad)
        T = forward_kinematics(arm, q)
        ic = solver._config_index(q)
        lo, hi = arm.lower_rad.copy(), arm.upper_rad.copy()
        if k % 5 == 4:  # a window around q for joint 2 that another joint's window makes infeasible
            lo[1], hi[1] = q[1] - 1e-3, q[1] + 1e-3
            lo[0], hi[0] = q[0] + 0.5, min(q[0] + 0.6, arm.upper_rad[0])
        for options in option_sets:
            packed = solver._options(options).packed
            for configs, qprev, has_prev in ((all8, np.zeros(7), False), (all8[ic:ic + 1], q + 1e-3, True),
                                             (np.delete(all8, ic, axis=0), q + 1e-3, True),
                                             (all8[3:4], np.zeros(7), False)):
                use = np.ones(len(configs), dtype=bool)
                args = (T, arm.geometry_m, lo, hi, arm.mid_rad, arm.half_range_rad, qprev, has_prev, configs,
                        arm.d_m, arm.alpha_rad, packed, use)
                answers = []
                for bufs, fill in ((zeroed, "zero"), (junk, "junk"), (shared, None)):
                    if fill:
                        refill(bufs, fill)
                    q_out, info = np.zeros(7), np.zeros(solver.N_INFO)
                    _fast.solve_configs_ws(*args, q_out, info, *bufs)
                    answers.append((q_out, info))
                for q_out, info in answers[1:]:
                    np.testing.assert_array_equal(info, answers[0][1])
                    np.testing.assert_array_equal(q_out, answers[0][0])
                q_out, info = answers[0]
                n_refused += info[7] > 0
                if info[0] >= 0:
                    n_ok += 1
                    assert pose_error(T, forward_kinematics(arm, q_out))[0] <= max(1e-9, options.get("pos_tol_m", 0))
                    assert np.all(q_out >= lo - 1e-9) and np.all(q_out <= hi + 1e-9)
                else:
                    n_fail += 1
    assert n_ok > 100 and n_fail > 10 and n_refused > 10  # all three kinds ran


@pytest.mark.parametrize("name", ["paper_sec7_1", "iiwa14", "humanoid_sec7_3"])
def test_fprime_at_a_touching_point_is_the_one_sided_slope(name):
    """At an arm angle where t2 (t6) touches 0 or +-pi -- a point that cuts the arc, so a piece end where the
    leaf search reads f' -- the closed-form rates are 0 / 0 and the fallback's t3 = 0 is no joint value
    the piece passes through: _fprime at such an end must give the slope of the objective on that side
    (its one-sided limit), checked against slopes 2.5e-5 to 2e-4 rad inside, extrapolated to the end. Before,
    it took the fallback's joints and rounding's rates: on the pose below f'(0+) came out +0.0037 against a
    slope of -0.047, and the leaf search dropped the piece holding the optimum at D_LEAF = 0.2."""
    arm = ArmModel.preset(name)
    rng = np.random.default_rng(5)
    geom, lo, hi, mid, half = arm.geometry_m, arm.lower_rad, arm.upper_rad, arm.mid_rad, arm.half_range_rad
    Q0 = rng.uniform(lo, hi, size=(24, 7))
    Q0[:12, 1] = 0.0
    Q0[12:, 5] = 0.0
    if name == "paper_sec7_1":  # check_optimum's pose 403 (seed 0), the case above
        Q0[0] = [-0.292804752901358, -0.0, -2.0262865878690266, 2.134229431075163, 0.2969500450867497,
                 0.8432330780728003, 0.6676108797021953]
    K = np.empty((14, 3))
    touch = np.empty(8)
    q, dq, q_end, qh = (np.empty(7) for _ in range(4))
    n_checked = 0

    def f(l2, l6, psi):
        _fast.joints_one(K, t4, l2, l6, psi, False, qh)
        return 0.5 * math.sqrt(float(np.sum(((qh - mid) / half) ** 2)))

    for q0 in Q0:
        T = forward_kinematics(arm, q0)
        for l4 in (1.0, -1.0):
            t4 = _fast.coefficients_one(T, *geom, l4, K)
            if not np.isfinite(t4):
                continue
            for psi0 in touch[:_fast._touch_points(K, touch, 0)]:
                for l2 in (1.0, -1.0):
                    for l6 in (1.0, -1.0):
                        for side in (1.0, -1.0):
                            _fast.joints_one(K, t4, l2, l6, psi0 + side * _fast.SIDE_RAD, False, q_end)
                            got = _fast._fprime(K, t4, l2, l6, psi0, lo, hi, mid, 1.0 / half, 0.5, 1.0, np.zeros(7),
                                                False, side, q, dq, q_end, True)
                            # slopes over [h, 2h] and [h/4, h/2] inside, extrapolated to 0 (their error is
                            # linear in the distance: f'' reaches ~600 beside a fast t1 / t3)
                            s1, s2 = (side * (f(l2, l6, psi0 + 2 * side * h) - f(l2, l6, psi0 + side * h)) / h
                                      for h in (1e-4, 2.5e-5))
                            slope = s2 - (s1 - s2) / 3.0
                            assert abs(got - slope) <= 1e-2 * max(1.0, abs(slope)), (q0.tolist(), psi0, l2, l6,
                                                                                     side, got, slope)
                            n_checked += 1
    assert n_checked >= 100


_GUARD_KERNEL = '''
from numba import njit
from armangle_ik_ros.kinematics import _fast
from consts import LEVEL


@njit(cache=True)
def level():
    return LEVEL


GUARD = {guard}
if GUARD:
    _fast.guard_cache(globals(), "kern")
print(level())
'''


@pytest.mark.parametrize("guard", [True, False])
def test_a_changed_constant_is_not_served_from_the_kernel_cache(tmp_path, guard):
    """numba keys a cached kernel on its own file only: a constant imported from another module and changed there
    was served from the cache with its old value (constants.py's ROOT_WIDEN_RAD, 2026-12-25). With guard_cache the
    kernel answers the new value; without it the old one (the defect itself, shown so the test can fail)."""
    import subprocess
    import sys

    (tmp_path / "kern.py").write_text(_GUARD_KERNEL.format(guard=guard))

    def run(level):
        (tmp_path / "consts.py").write_text(f"LEVEL = {level}\n")
        out = subprocess.run([sys.executable, "-c", "import kern"], cwd=tmp_path, capture_output=True, text=True,
                             env={**__import__("os").environ, "PYTHONPATH": str(tmp_path),
                                  "PYTHONDONTWRITEBYTECODE": "1"}, timeout=300)  # (no stale consts.pyc)
        assert out.returncode == 0, out.stderr
        return float(out.stdout.split()[-1])

    assert run(1.0) == 1.0
    assert run(2.0) == (2.0 if guard else 1.0)
