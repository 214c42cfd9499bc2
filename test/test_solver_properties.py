"""Issue 8 promises, on both back ends: the global optimum against a dense scan, continuity with q_prev
(hold position, small moves, theta2 = 0 / theta6 = 0, joints at +-pi), the +-pi seam as a limit, no false
JOINT_LIMITS in near-singular bands, true statuses and messages, and INVALID_INPUT for bad input.
The 10^4-pose version of the optimum and continuity checks is benchmarks/check_optimum.py."""
import math
import os
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import HealthCheck, Phase, assume, example, given, settings
from hypothesis import strategies as st

from armangle_ik_ros.kinematics import (
    ALL_CONFIGS,
    ArmModel,
    IKStatus,
    config_of,
    feasible_arm_angles,
    forward_kinematics,
    joints_at,
    pose_error,
    solve,
    solve_batch,
    solve_path,
)
from armangle_ik_ros.kinematics.refine import _jacobian_residual, _self_motion_direction, near_miss
from armangle_ik_ros.kinematics.solver import IKInputError

PRESETS = ["paper_sec7_1", "iiwa14", "humanoid_sec7_3"]
ARMS = {name: ArmModel.preset(name) for name in PRESETS}
BETA, GAMMA = 0.5, 1.0
GRID = 20001
# Derandomized, and no shrinking: one example costs a dense scan (8 x 20001 arm angles), and a failure is
# reported as drawn (its joints are printed by the assertion).
SETTINGS = settings(max_examples=20, deadline=None, derandomize=True, phases=[Phase.explicit, Phase.generate],
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])


def assert_solution(arm, T, q, tol=1e-9):
    pos, ang = pose_error(T, forward_kinematics(arm, q))
    assert pos <= tol and ang <= tol, (pos, ang)
    assert np.all(q >= arm.lower_rad) and np.all(q <= arm.upper_rad)


def objective(arm, Q, q_prev=None):
    f = BETA * np.linalg.norm((Q - arm.mid_rad) / arm.half_range_rad, axis=-1)
    if q_prev is not None:
        f = f + GAMMA * np.linalg.norm((Q - q_prev) / arm.half_range_rad, axis=-1)
    return f


def kernel_arcs(arm, T, cfg, lo=None, hi=None):
    """The compiled kernel's arcs (lo, hi) of pose T in configuration cfg (the arm's limits unless given)."""
    from armangle_ik_ros.kinematics import _fast

    K = np.empty((14, 3))
    lo_a, hi_a = np.empty(_fast.ARC_CAP), np.empty(_fast.ARC_CAP)
    lo = arm.lower_rad if lo is None else lo
    hi = arm.upper_rad if hi is None else hi
    t4 = _fast.coefficients_one(T, *arm.geometry_m, float(cfg[1]), K)
    n = _fast.domain_arcs(K, t4, float(cfg[0]), float(cfg[2]), np.array(lo, dtype=float), np.array(hi, dtype=float),
                          lo_a, hi_a)
    return list(zip(lo_a[:n].tolist(), hi_a[:n].tolist(), strict=True))

def scan(arm, T, configs, q_prev=None):
    """Dense independent scan (numpy closed form, joints_at): per configuration GRID arm angles and every arc
    end; returns (min objective, min over feasible samples of max|q - q_prev|)."""
    psi = np.linspace(-math.pi, math.pi, GRID)
    best = np.inf
    nearest = np.inf
    for cfg in configs:
        dom = feasible_arm_angles(arm, T, cfg)
        ends = np.array([e for arc in dom.arcs for e in arc])
        p = np.concatenate([psi, (ends + math.pi) % (2 * math.pi) - math.pi])
        Q = joints_at(arm, T, p, cfg)
        ok = np.all((Q >= arm.lower_rad - 1e-12) & (Q <= arm.upper_rad + 1e-12), axis=1)
        if not ok.any():
            continue
        best = min(best, float(np.min(objective(arm, Q[ok], q_prev))))
        if q_prev is not None:
            nearest = min(nearest, float(np.min(np.max(np.abs(Q[ok] - q_prev), axis=1))))
    return best, nearest


def searched(arm, T, q_prev):
    """The configurations solve() searches: all 8; with q_prev its own when that has a feasible arm angle."""
    if q_prev is None:
        return [tuple(int(c) for c in cfg) for cfg in ALL_CONFIGS]
    own = config_of(q_prev)
    if not feasible_arm_angles(arm, T, own).empty:
        return [own]
    return [tuple(int(c) for c in cfg) for cfg in ALL_CONFIGS if tuple(int(c) for c in cfg) != own]


@st.composite
def joints(draw, arm):
    """Joints within the limits, often exactly or nearly at theta2 = 0, theta6 = 0, and at +-pi."""
    q = np.array([draw(st.floats(float(lo), float(hi))) for lo, hi in zip(arm.lower_rad, arm.upper_rad,
                                                                        strict=True)])
    for j in (1, 5):
        kind = draw(st.sampled_from(["free", "free", "zero", "tiny"]))
        if kind == "zero":
            q[j] = 0.0
        elif kind == "tiny":
            q[j] = draw(st.sampled_from([1.0, -1.0])) * 10.0 ** draw(st.floats(-12, -3))
    for j in (0, 2, 4, 6):
        if arm.lower_rad[j] <= -math.pi + 1e-9 and arm.upper_rad[j] >= math.pi - 1e-9 and draw(st.booleans()):
            q[j] = draw(st.sampled_from([1.0, -1.0])) * (math.pi - 10.0 ** draw(st.floats(-10, -3)))
    return np.clip(q, arm.lower_rad, arm.upper_rad)


def arm_and_q():
    return st.sampled_from(PRESETS).flatmap(lambda name: st.tuples(st.just(name), joints(ARMS[name])))


# ---- continuity ----------------------------------------------------------------------------------------

@SETTINGS
@given(case=arm_and_q())
def test_hold_position_returns_q_prev(case, backend):
    """solve(FK(q), q_prev=q) is q to 1e-9 rad: also at theta2 = 0, theta6 = 0 and joints at +-pi."""
    name, q = case
    arm = ARMS[name]
    T = forward_kinematics(arm, q)
    res = solve(arm, T, q_prev=q, backend=backend)
    assert res.ok, res
    assert res.backend == backend
    assert np.max(np.abs(res.q - q)) <= 1e-9, (q.tolist(), res.q.tolist())
    assert_solution(arm, T, res.q)


@SETTINGS
@given(case=arm_and_q(), delta=st.lists(st.floats(-1e-3, 1e-3), min_size=7, max_size=7))
def test_small_moves_stay_near_q_prev_and_optimal(case, delta, backend):
    """A target FK(q + delta), |delta| <= 1e-3 rad, with q_prev = q: the global optimum of the objective in the
    searched configurations, and within 10 |delta| of q_prev wherever the scan finds such a solution."""
    name, q = case
    arm = ARMS[name]
    target = np.clip(q + np.array(delta), arm.lower_rad, arm.upper_rad)
    d = float(np.max(np.abs(target - q)))
    assume(d > 0.0)
    T = forward_kinematics(arm, target)
    res = solve(arm, T, q_prev=q, backend=backend)
    best, nearest = scan(arm, T, searched(arm, T, q), q_prev=q)
    assert res.ok == np.isfinite(best)
    if not res.ok:
        return
    assert_solution(arm, T, res.q)
    f = float(objective(arm, res.q, q))
    assert f <= best + 1e-9, (q.tolist(), target.tolist(), f, best)
    if nearest <= 10.0 * d:
        assert np.max(np.abs(res.q - q)) <= 10.0 * d, (q.tolist(), res.q.tolist(), d)


def test_issue_examples(backend):
    """The two poses of issue 8: a narrow dip near theta2 = 0 (iiwa14) and a far null-space swing
    (humanoid_sec7_3, q_prev = q)."""
    iiwa = ARMS["iiwa14"]
    q0 = np.array([-1.626711, -0.161041, -1.685977, -1.24189, -2.849288, -0.159102, 0.042697])
    T = forward_kinematics(iiwa, q0)
    res = solve(iiwa, T, backend=backend)
    dip = joints_at(iiwa, T, 3.14e-5, (1, 1, -1))
    assert iiwa.within_limits(dip)
    assert res.ok and res.objective <= float(objective(iiwa, dip)) + 1e-9
    best, _ = scan(iiwa, T, searched(iiwa, T, None))
    assert res.objective <= best + 1e-9
    hum = ARMS["humanoid_sec7_3"]
    q = np.array([-0.90704, -1.017742, 3.078335, 0.737722, 0.693786, -1.415295, 3.099133])
    res = solve(hum, forward_kinematics(hum, q), q_prev=q, backend=backend)
    assert res.ok and np.max(np.abs(res.q - q)) <= 1e-9


@pytest.mark.parametrize("q0", [
    # theta2 = 0 on a domain's touching point, which is then an arc end (check_optimum, paper_sec7_1, seed 0)
    [-0.22062129349283, -0.0, 1.995800707075483, 1.8276793034962817, -0.9007384576034221, -0.723079063797298,
     1.5210343544682483],
    # theta6 = 0 (check_optimum, iiwa14, 1000 poses, seed 0)
    [1.0762977229324804, -0.4099062165384606, -0.045920376007315244, 0.7191890327134831, -0.7654850869682148,
     -0.0, 2.835707001166889],
])
def test_singular_arc_end_is_solved_with_the_best_split(q0, backend):
    """The best answer sits at a singular arc end (t2 = 0 or t6 = 0, where the arc is cut): it must verify
    (the split of the sum from the well-conditioned t2, not acos's 1e-8) and beat the scan, on both back
    ends; before, the numpy back end returned a false JOINT_LIMITS here and the kernel an answer 2 % worse."""
    name = "paper_sec7_1" if q0[1] == 0.0 else "iiwa14"
    arm = ARMS[name]
    T = forward_kinematics(arm, np.array(q0))
    res = solve(arm, T, backend=backend)
    assert res.ok and res.status == IKStatus.SINGULAR, res
    assert_solution(arm, T, res.q)
    best, _ = scan(arm, T, searched(arm, T, None))
    assert float(objective(arm, res.q)) <= best + 1e-9


@pytest.mark.parametrize("q0", [
    # theta2 = 0 in the pose's own q: its arm angle is a touching point that cuts the arc (paper_sec7_1)
    [0.5308508730169099, 0.0, 1.9375313731359998, 1.2320666064043195, 0.036060936398838006, 0.52867408755105,
     -1.0386215520985516],
    # check_optimum's pose 403 (paper_sec7_1, seed 0): the optimum 0.055 rad from the touching point
    [-0.292804752901358, -0.0, -2.0262865878690266, 2.134229431075163, 0.2969500450867497, 0.8432330780728003,
     0.6676108797021953],
])
def test_optimum_beside_a_touching_point_is_found(q0, backend):
    """The optimum lies on a piece that ends at a touching point (t2 = 0 there): the search reads f' at that
    end, where the closed-form rates are 0 / 0 and the joints the fallback's. With those, the kernel judged
    the first pose's piece free of a minimum and answered 6.1e-6 worse than the scan (13 of 6,000 poses
    with t2 = 0 or t6 = 0, up to 1.2e-4 worse); the second was found only by the leaf size (D_LEAF)."""
    arm = ARMS["paper_sec7_1"]
    T = forward_kinematics(arm, np.array(q0))
    res = solve(arm, T, backend=backend)
    assert res.ok
    assert_solution(arm, T, res.q)
    best, _ = scan(arm, T, searched(arm, T, None))
    assert float(objective(arm, res.q)) <= best + 1e-9, (float(objective(arm, res.q)), best)


def test_shoulder_and_wrist_singular_at_once_is_solved(backend):
    """theta2 = theta6 = 0 in the pose's own q: at its arm angle both sums t1 + t3 and t5 + t7 are free, and
    in configuration (1, 1, 1) that arm angle is the only feasible one (an isolated point), reachable only
    with both sums split anew. The kernel scored each pair's splits with the other pair's fallback split
    (t5 = 0) outside the limits -- every split inf -- and said JOINT_LIMITS; over all 8 configurations it
    answered 0.016 worse. The answer must be the best split of both sums: checked against a dense scan of
    each split (the objective is separable in the two pairs without q_prev)."""
    arm = ARMS["paper_sec7_1"]
    q0 = np.array([-0.6300654521334439, 0.0, -1.4126407704185682, 1.1502997701249158, -0.3741324233780363, 0.0,
                   -1.9750899096262715])
    T = forward_kinematics(arm, q0)
    lo, hi, mid, half = arm.lower_rad, arm.upper_rad, arm.mid_rad, arm.half_range_rad
    # joints 2, 4, 6 are fixed at this arm angle (theta2 = theta6 = 0); each sum's best split on a dense grid
    x = (np.array([0.0, q0[3], 0.0]) - mid[[1, 3, 5]]) / half[[1, 3, 5]]
    sumsq = float(np.sum(x * x))
    for ia, ib in ((0, 2), (4, 6)):
        lowest = np.inf
        for k in (-1, 0, 1):
            total = q0[ia] + q0[ib] + 2 * math.pi * k
            s_lo, s_hi = max(lo[ia], total - hi[ib]), min(hi[ia], total - lo[ib])
            if s_lo <= s_hi:
                ta = np.linspace(s_lo, s_hi, 200001)
                xa, xb = (ta - mid[ia]) / half[ia], (total - ta - mid[ib]) / half[ib]
                lowest = min(lowest, float(np.min(xa * xa + xb * xb)))
        sumsq += lowest
    best = BETA * math.sqrt(sumsq)
    res = solve(arm, T, config=(1, 1, 1), backend=backend)
    assert res.ok and res.status == IKStatus.SINGULAR, res
    assert_solution(arm, T, res.q)
    assert abs(res.q[1]) < 1e-9 and abs(res.q[5]) < 1e-9
    assert float(objective(arm, res.q)) <= best + 1e-9, (float(objective(arm, res.q)), best)
    res = solve(arm, T, backend=backend)  # all 8: never worse than that point, nor than the scan elsewhere
    assert res.ok
    assert_solution(arm, T, res.q)
    scanned, _ = scan(arm, T, searched(arm, T, None))
    assert float(objective(arm, res.q)) <= min(best, scanned) + 1e-9, (float(objective(arm, res.q)), best, scanned)


@pytest.mark.parametrize("pair", [(1, 0, 2), (5, 4, 6)])
def test_singular_fallback_splits_the_sum_like_q_prev(pair, backend):
    """At theta2 = 0 (theta6 = 0) only theta1 + theta3 (theta5 + theta7) is defined: with q_prev the answer
    keeps q_prev's split, not theta3 = 0 (theta5 = 0); the notes say the fallback ran (from its flags)."""
    arm = ARMS["iiwa14"]
    j0, ja, jb = pair
    q = np.array([0.7, 0.5, -0.4, 1.1, 0.6, -0.8, 0.3])
    q[j0] = 0.0
    T = forward_kinematics(arm, q)
    res = solve(arm, T, q_prev=q, backend=backend)
    assert res.ok and np.max(np.abs(res.q - q)) <= 1e-9
    # a q_prev with the same sum split differently (the pose is the same): its split is kept
    q2 = q.copy()
    q2[ja] += 0.3
    q2[jb] -= 0.3
    assert np.allclose(forward_kinematics(arm, q2), T, atol=1e-12)
    res2 = solve(arm, T, q_prev=q2, backend=backend)
    assert res2.ok and np.max(np.abs(res2.q - q2)) <= 1e-9
    # without q_prev: a verified answer, and a SINGULAR status only with the fallback's note
    res3 = solve(arm, T, backend=backend)
    assert res3.ok
    assert_solution(arm, T, res3.q)
    assert (res3.status == IKStatus.SINGULAR) == bool(res3.message)


def test_no_fallback_note_at_theta2_pi(backend):
    """|sin theta2| = 0 with cos theta2 = -1 is not the fallback's case: no 'singular' note then."""
    base = ARMS["humanoid_sec7_3"]
    arm = base.with_limits(np.full(7, -math.pi), np.full(7, math.pi))
    q = np.array([0.3, math.pi, 0.2, 1.0, 0.4, 0.9, -0.5])
    res = solve(arm, forward_kinematics(arm, q), backend=backend)
    if res.ok:
        assert "shoulder singular" not in res.message or abs(math.cos(res.q[1]) - 1.0) < 1e-9
        assert_solution(arm, forward_kinematics(arm, q), res.q)


# ---- global optimum ------------------------------------------------------------------------------------

@SETTINGS
@given(case=arm_and_q())
def test_global_optimum_against_dense_scan(case, backend):
    """No q_prev: never worse than the scan's best over all 8 configurations by more than 1e-9."""
    name, q = case
    arm = ARMS[name]
    T = forward_kinematics(arm, q)
    res = solve(arm, T, backend=backend)
    best, _ = scan(arm, T, searched(arm, T, None))
    assert res.ok
    assert_solution(arm, T, res.q)
    f = float(objective(arm, res.q))
    assert f <= best + 1e-9, (name, q.tolist(), f, best)


# ---- the +-pi seam -------------------------------------------------------------------------------------

def test_arcs_never_pass_a_joint_through_pi(backend):
    """humanoid_sec7_3 has +-180 degree limits on joints 1, 3, 5, 7: along every arc of every domain no
    joint jumps by 2 pi (dense samples), and the answer lies on such an arc."""
    arm = ARMS["humanoid_sec7_3"]
    rng = np.random.default_rng(61)
    n_seams = 0
    for q in rng.uniform(arm.lower_rad, arm.upper_rad, (40, 7)):
        T = forward_kinematics(arm, q)
        for cfg in ALL_CONFIGS:
            dom = feasible_arm_angles(arm, T, cfg)
            n_seams += len(dom.seams)
            for a, b in dom.arcs:
                p = np.linspace(a, b, 2001)[1:-1]
                Q = joints_at(arm, T, (p + math.pi) % (2 * math.pi) - math.pi, cfg)
                assert np.max(np.abs(np.diff(Q[:, [0, 2, 4, 6]], axis=0))) < 1.0, (cfg, a, b)
        res = solve(arm, T, backend=backend)
        assert res.ok
        assert_solution(arm, T, res.q)
    assert n_seams > 0, "the draw should meet some seams"


@pytest.mark.parametrize("name", ["iiwa14", "humanoid_sec7_3"])
def test_arcs_are_cut_where_theta2_or_theta6_touches_zero(name):
    """Where t2 (t6) touches 0 joints 1 and 3 (5 and 7) jump by pi inside one configuration: no arc of
    either back end (numpy domain, kernel arcs) contains such a point. Poses with t2 = 0 / t6 = 0 exactly;
    dense samples along every arc show no jump of a tangent-type joint."""
    from armangle_ik_ros.kinematics import _fast

    arm = ARMS[name]
    rng = np.random.default_rng(63)
    q_all = rng.uniform(arm.lower_rad, arm.upper_rad, (24, 7))
    q_all[:8, 1] = 0.0
    q_all[8:16, 5] = 0.0
    q_all[16:, [1, 5]] = 0.0
    n_cut = 0
    for q in q_all:
        T = forward_kinematics(arm, q)
        for cfg in ALL_CONFIGS:
            dom = feasible_arm_angles(arm, T, cfg)
            n_cut += len(dom.seams)
            arcs = [("numpy", dom.arcs)]
            if _fast.AVAILABLE:
                arcs.append(("numba", kernel_arcs(arm, T, cfg)))
            for which, pieces in arcs:
                for a, b in pieces:
                    p = np.linspace(a, b, 2001)[1:-1]
                    Q = joints_at(arm, T, (p + math.pi) % (2 * math.pi) - math.pi, cfg)
                    jump = np.max(np.abs(np.diff(Q[:, [0, 2, 4, 6]], axis=0)))
                    assert jump < 1.0, (which, q.tolist(), cfg, a, b, jump)
    assert n_cut > 0, "the draw should meet touching points inside domains"


def test_kernel_arcs_are_cut_at_seams():
    from armangle_ik_ros.kinematics import _fast

    if not _fast.AVAILABLE:
        pytest.skip("numba back end unavailable")
    arm = ARMS["humanoid_sec7_3"]
    rng = np.random.default_rng(62)
    for q in rng.uniform(arm.lower_rad, arm.upper_rad, (40, 7)):
        T = forward_kinematics(arm, q)
        for cfg in ALL_CONFIGS:
            ref = sorted(feasible_arm_angles(arm, T, cfg).arcs)
            got = sorted(kernel_arcs(arm, T, cfg))
            assert len(got) == len(ref)
            # the same pieces of the circle (a full circle cut at a seam may start at another seam)
            assert abs(sum(b - a for a, b in got) - sum(b - a for a, b in ref)) < 1e-9


# ---- near-singular bands and input ---------------------------------------------------------------------

@pytest.mark.parametrize("offset_m", [6e-10, 9e-10, 5e-10, 1e-12])
def test_wrist_next_to_the_base_axis_is_solved(offset_m, backend):
    """iiwa14, R = I, wrist 5e-10 .. 1e-9 m off the base z axis (next to its home pose): solved, FK exact."""
    arm = ARMS["iiwa14"]
    T = np.eye(4)
    T[:3, 3] = [-offset_m, 0.0, 0.986]
    res = solve(arm, T, backend=backend)
    assert res.ok, res
    assert_solution(arm, T, res.q)
    assert "fixed to 0" not in res.message  # no reference fallback ran: the message must not say so


@pytest.mark.parametrize("kind", ["float32", "scale"])
def test_slightly_non_orthonormal_rotation_is_projected(kind, backend):
    arm = ARMS["iiwa14"]
    q = np.array([0.4, 0.7, -0.3, 1.2, 0.5, -0.6, 0.8])
    T = forward_kinematics(arm, q)
    Tb = T.astype(np.float32).astype(float) if kind == "float32" else T.copy()
    if kind == "scale":
        Tb[:3, :3] *= 1.0 + 1e-7
    res = solve(arm, Tb, backend=backend)
    assert res.ok and res.rotation_projected, res
    assert "projection" in res.message
    U, _, Vt = np.linalg.svd(Tb[:3, :3])
    Tp = Tb.copy()
    Tp[:3, :3] = U @ Vt
    assert_solution(arm, Tp, res.q)
    Q, ok = solve_batch(arm, Tb[None], backend=backend)
    assert ok[0]
    assert_solution(arm, Tp, Q[0])


def test_bad_input_is_invalid_input(backend):
    arm = ARMS["iiwa14"]
    T = forward_kinematics(arm, np.full(7, 0.3))
    for kwargs in ({"config": (1.9, 1, -1.5)}, {"config": (1, 0, 1)}, {"config": (1, 1)},
                   {"lower_rad": np.full(7, np.nan)}, {"upper_rad": [math.nan] + [1.0] * 6},
                   {"q_prev": np.full(7, np.nan)}, {"q_prev": np.array([0.0, 0.0, np.inf, 0.0, 0.0, 0.0, 0.0])},
                   {"q_prev": [0.0] * 6 + [math.nan]}, {"q_prev": np.zeros(6)}, {"q_prev": np.zeros(7) + 0j}):
        res = solve(arm, T, backend=backend, **kwargs)
        assert not res.ok and res.status == IKStatus.INVALID_INPUT and res.message, kwargs
    res = solve(arm, T.astype(complex), backend=backend)
    assert res.status == IKStatus.INVALID_INPUT and "complex" in res.message
    for kwargs in ({"config": (1.9, 1, -1.5)}, {"q_prev": np.zeros(7) + 0j}):
        with pytest.raises(IKInputError, match="INVALID_INPUT"):
            solve_batch(arm, T[None], backend=backend, **kwargs)
    with pytest.raises(IKInputError, match="complex"):
        solve_batch(arm, T[None].astype(complex), backend=backend)
    bad = np.stack([T, np.full((4, 4), np.nan), T])
    Q, ok, status = solve_batch(arm, bad, return_status=True, backend=backend)
    assert ok.tolist() == [True, False, True]
    assert status[1] == IKStatus.INVALID_INPUT and status[0] == IKStatus.OK


def test_ragged_bool_and_huge_vectors_are_invalid_input(backend):
    """A ragged q_prev or window (numpy's own ValueError before), a bool one (True taken as 1 rad), a q_prev
    beyond two half turns (1e300 squared to inf and read as 'numerical failure'): INVALID_INPUT, in solve(),
    solve_batch() (IKInputError, or the row's status) and feasible_arm_angles() (ValueError)."""
    arm = ARMS["iiwa14"]
    q = np.full(7, 0.3)
    T = forward_kinematics(arm, q)
    ragged = [1.0, 2.0, [3.0]] + [0.0] * 4
    for kwargs in ({"q_prev": ragged}, {"lower_rad": ragged}, {"upper_rad": ragged},
                   {"q_prev": np.zeros(7, dtype=bool)}, {"lower_rad": np.ones(7, dtype=bool)},
                   {"q_prev": np.full(7, 1e300)}, {"q_prev": q + 7.0}, {"q_prev": np.r_[q[:6], -1e160]}):
        res = solve(arm, T, backend=backend, **kwargs)
        assert not res.ok and res.status == IKStatus.INVALID_INPUT and res.message, (kwargs, res)
        assert "numerical failure" not in res.message
    for kwargs in ({"q_prev": ragged}, {"q_prev": np.zeros(7, dtype=bool)}):
        with pytest.raises(IKInputError, match="INVALID_INPUT"):
            solve_batch(arm, T[None], backend=backend, **kwargs)
    Q, ok, status = solve_batch(arm, np.stack([T, T]), q_prev=np.stack([q, np.full(7, 1e300)]),
                                return_status=True, backend=backend)
    assert ok.tolist() == [True, False] and status[1] == IKStatus.INVALID_INPUT
    assert_solution(arm, T, Q[0])
    with pytest.raises(ValueError, match="INVALID_INPUT"):
        feasible_arm_angles(arm, T, (1, 1, 1), lower_rad=ragged)
    with pytest.raises(ValueError, match="q_start_rad"):
        solve_path(arm, np.stack([T, T]), q_start_rad=np.full(7, 1e300))
    # just inside the bound is a q_prev like any other (a measured joint a hair beyond its limit is one)
    res = solve(arm, T, q_prev=q + 0.5, backend=backend)
    assert res.ok
    assert_solution(arm, T, res.q)
    res = solve(arm, T, lower_rad=q + 0.1, upper_rad=q - 0.1, backend=backend)
    assert res.status == IKStatus.JOINT_LIMITS and "np.int64" not in res.message and "[1, 2, 3" in res.message


@pytest.mark.parametrize("j", [1, 5])
def test_holding_a_singular_posture_says_singular(j, backend):
    """q_prev = q with t2 = 0 (t6 = 0) exactly: the answer is q itself, and its status is SINGULAR with the
    fallback's note, as without q_prev (q_prev's own candidate reported OK: an untrue status)."""
    arm = ARMS["humanoid_sec7_3"]
    q = np.array([-0.40211441231025136, 0.3, 1.548861207302103, -2.0873543278848854, -2.7178613400541076, 0.4,
                  -1.6016213127527836])
    q[j] = 0.0
    T = forward_kinematics(arm, q)
    res = solve(arm, T, q_prev=q, backend=backend)
    assert res.ok and np.max(np.abs(res.q - q)) <= 1e-9, res
    assert_solution(arm, T, res.q)
    assert res.status == IKStatus.SINGULAR and ("theta2 = 0" if j == 1 else "theta6 = 0") in res.message, res
    _, ok, status = solve_batch(arm, T[None], q_prev=q, return_status=True, backend=backend)
    assert ok[0] and status[0] == IKStatus.SINGULAR
    q[j] = 1e-6  # next to it, not at it: OK
    res = solve(arm, forward_kinematics(arm, q), q_prev=q, backend=backend)
    assert res.ok and res.status == IKStatus.OK, res


@pytest.mark.parametrize("scale", [1.0 - 4e-7, 1.0 + 4e-7, "float32"])
def test_projected_pose_decides_reach_as_solve_batch(scale, backend):
    """A rotation within the validity check but not orthonormal is solved as its projection: reach, shoulder and
    the straight elbow come from that pose's wrist, in solve() as in solve_batch() (solve() judged the raw
    rotation's wrist: UNREACHABLE where solve_batch solved, at a stretched elbow)."""
    arm = ARMS["iiwa14"]
    n_checked = 0
    for t4 in (0.0, 1e-4, 1e-3):
        q = np.array([0.3, 0.8, -0.2, t4, 0.4, 0.9, 0.1])
        T = forward_kinematics(arm, q)
        if scale == "float32":  # the rotation only: a float32 position would leave the reach at t4 = 0
            T[:3, :3] = T[:3, :3].astype(np.float32)
        else:
            T[:3, :3] *= scale
        res = solve(arm, T, backend=backend)
        Q, ok, status = solve_batch(arm, T[None], return_status=True, backend=backend)
        assert res.ok == bool(ok[0]) and res.status == status[0], (t4, res, status)
        if res.ok:
            n_checked += 1
            U, _, Vt = np.linalg.svd(T[:3, :3])
            Tp = T.copy()
            Tp[:3, :3] = U @ Vt
            assert_solution(arm, Tp, res.q)
            np.testing.assert_array_equal(res.q, Q[0])
    assert n_checked >= 2


def test_no_numba_is_honoured_and_backend_explicit():
    """ARMANGLE_IK_NO_NUMBA=1: backend='auto' runs numpy, backend='numba' says why it cannot."""
    code = ("import numpy as np\n"
            "from armangle_ik_ros.kinematics import ArmModel, forward_kinematics, solve\n"
            "arm = ArmModel.preset('iiwa14')\n"
            "T = forward_kinematics(arm, np.full(7, 0.3))\n"
            "r = solve(arm, T)\n"
            "assert r.ok and r.backend == 'numpy', r\n"
            "try:\n"
            "    solve(arm, T, backend='numba')\n"
            "except RuntimeError as e:\n"
            "    assert 'ARMANGLE_IK_NO_NUMBA' in str(e)\n"
            "else:\n"
            "    raise SystemExit('no error')\n")
    env = dict(os.environ, ARMANGLE_IK_NO_NUMBA="1")
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr


def test_small_move_at_the_wrist_seam_next_to_theta6_0(backend):
    """humanoid_sec7_3 with t6 = -4.6e-8 and t5, t7 at -pi (limits +-180 deg): the optimum of a small move lies
    at the end of an arc 1.7e-13 rad wide at the +-pi seam, where the plain closed form puts t5 ~1e-9 rad
    beyond its limit; the kernel once lost it there and returned an answer 1.3 objective units worse."""
    arm = ARMS["humanoid_sec7_3"]
    q = np.array([-1.401298464324817e-45, -0.4040553488054066, 0.0, -1.2689280275926285, -3.1415917641443087,
                  -4.5870381161432944e-08, -3.14159029])
    target = np.clip(q + np.array([0.0, 0.0, 0.0, 0.0, -0.0004772334319841408, 0.0, 0.0]), arm.lower_rad, arm.upper_rad)
    T = forward_kinematics(arm, target)
    res = solve(arm, T, q_prev=q, backend=backend)
    best, _ = scan(arm, T, searched(arm, T, q), q_prev=q)
    assert res.ok and np.isfinite(best)
    assert_solution(arm, T, res.q)
    assert float(objective(arm, res.q, q)) <= best + 1e-9
    assert np.max(np.abs(res.q - q)) <= 10.0 * 4.8e-4  # (the grid scan cannot resolve that arc: no 'nearest')


def test_small_move_next_to_theta2_0_with_theta1_at_the_seam(backend):
    """humanoid_sec7_3, t2 = 4.8e-4 and t1 = 3.04 (limits +-180 deg): next to t2 = 0, t1 turns at ~300 rad per
    rad of arm angle and reaches +pi 1.2e-4 rad away, where an arc ends. The small move's optimum lies 4e-4 rad
    inside that arc; the kernel once took the slope at the arc's end with t1 at -pi (rounding, and q_prev's
    side of the cut), saw f rising where it falls, and returned 0.7363 against 0.7304, 0.016 rad from q_prev."""
    arm = ARMS["humanoid_sec7_3"]
    q = np.array([3.0397417372090807, 0.0004822018677937855, 1.5420495476953402, 0.9729752348409284,
                  1.6158312839405546, -1.1586777665690482, 1.5577879448961358])
    delta = np.array([-0.0005214352627125329, -0.0002532953615171405, 0.00011526151230301096, 0.0005925569618991933,
                      -0.00020376908212238476, 0.000506602199050521, -0.00012513177833439748])
    T = forward_kinematics(arm, q + delta)
    res = solve(arm, T, q_prev=q, backend=backend)
    best, nearest = scan(arm, T, searched(arm, T, q), q_prev=q)
    assert res.ok and np.isfinite(best)
    assert_solution(arm, T, res.q)
    assert float(objective(arm, res.q, q)) <= best + 1e-9
    assert np.max(np.abs(res.q - q)) <= max(10.0 * np.max(np.abs(delta)), nearest)


def test_small_move_to_a_seam_end_on_the_limits(backend):
    """humanoid_sec7_3, q_prev with t1 = -pi, t3 = +pi (limits +-180 deg) and t2 on its lower limit; the target
    keeps t1 = -pi and t2 on the limit. Its arm angle is where t1 crosses the seam and t2's limit root falls, the
    end of an arc whose inside has t1 at +pi: the target itself (t1 = -pi there) is the answer. The kernel's root
    put the end 2.3e-12 rad early, t1 = pi - 1.4e-12 there, whose other sign was 1.4e-12 beyond -pi (the limit
    test's slack is 1e-12), and the arc's bound, taken with t1 at +pi, kept it out of the search: a 1e-3 rad
    move was answered 4.04 rad away (found by check_optimum's on-limit draws)."""
    arm = ARMS["humanoid_sec7_3"]
    q = np.array([-3.141592653589793, -2.2689280275926285, 3.141592653589793, -1.0490852598135667,
                  0.9016112441225497, -0.8687324793036788, 1.3597187023594026])
    target = np.array([-3.141592653589793, -2.2689280275926285, 3.1414300115672673, -1.0488679422415188,
                       0.9019055971506995, -0.8690950401982894, 1.3599111549689098])
    T = forward_kinematics(arm, target)
    res = solve(arm, T, q_prev=q, backend=backend)
    assert res.ok, (res.status, res.message)
    assert_solution(arm, T, res.q)
    assert float(objective(arm, res.q, q)) <= float(objective(arm, target, q)) + 1e-9
    assert np.max(np.abs(res.q - q)) <= 10.0 * np.max(np.abs(target - q))


@pytest.mark.parametrize("name, q, delta", [
    # t6 ~ 1e-7 (a touching point to TOUCH_TOL, but sin t6 never 0): the kernel took the one-sided limits of a
    # true zero at a piece end 1.4e-8 rad beside it, saw f' > 0 where f falls, and answered 6.27 rad away
    ("humanoid_sec7_3", [2.8310979466974757, -2.1974496169818232, 1.2264160544784826, 1.7122207736949822,
                         -0.17368405455601632, 9.6985997461077522e-08, 3.1272967542994090],
     [6.2990663005590477e-08, 9.5088226369840297e-08, -6.2236444819583175e-08, 5.8724288889247140e-09,
      2.5082968461716684e-08, 2.2301289375917469e-08, 8.5507646165771058e-09]),
    # t2 = 0 and t6 = 0 exactly, every joint moved by 1e-8 (0.034 and 3.1e-5 rad away: psi refined to 1e-12
    # only, while joints 1, 3 turn at ~1e8 rad per rad of psi)
    ("iiwa14", [0.3, 0.0, -0.2, -1.1, 0.4, 0.6, 0.2], [1e-8] * 7),
    ("iiwa14", [0.3, 0.7, -0.2, -1.1, 0.4, 0.0, 0.2], [1e-8] * 7),
    # t6 = 1e-6: the dip lies 9e-9 rad beside q_prev's arm angle on a piece with f' > 0 at both ends
    ("paper_sec7_1", [1.3073551608016998, -0.22844458440031956, -0.3489411922624206, 0.8702061555256894,
                      1.5411529726061644, 1e-06, 1.3595528395087046],
     [1.4880494952721834e-07, 1.0408146955624376e-07, 8.651318064081832e-09, -1.4311144778045713e-07,
      -1.1852473533527117e-07, 9.213440058695748e-08, -1.3621851450763865e-07]),
    # t2 = -1e-7: f' jumps by 4e5 across the optimum (joints 1, 3 cross q_prev's values at ~1e7 rad/rad), where
    # regula falsi crawled and stopped after 60 steps 5e-13 rad off
    ("humanoid_sec7_3", [-2.75232659320415, -1e-07, -1.4669517161875674, -1.0532166406511896, -1.6521931919892194,
                         -0.26596732190082895, -0.5051759003750198],
     [-3.3416105374351846e-09, -7.815402376607403e-09, -2.1184748239959375e-09, 1.1354690127444271e-08,
      -1.1445378748932098e-08, -1.3041413675927e-08, 1.1461707687810162e-08]),
])
def test_tiny_move_next_to_theta2_or_theta6_0_stays_near_q_prev(name, q, delta, backend):
    """A move of 1e-8..1e-7 rad with q_prev = q, t2 or t6 within 1e-6 of 0 (0 included), in q's own
    configuration: the answer is within 10 |delta| of q_prev, solves the pose and keeps the limits."""
    arm = ARMS[name]
    q = np.array(q)
    target = q + np.array(delta)
    assert arm.within_limits(target) and config_of(target) == config_of(q)
    T = forward_kinematics(arm, target)
    res = solve(arm, T, q_prev=q, backend=backend)
    assert res.ok, res
    assert_solution(arm, T, res.q)
    d = float(np.max(np.abs(target - q)))
    assert np.max(np.abs(res.q - q)) <= 10.0 * d, (res.q - q).tolist()


# Small moves next to t2 = 0 / t6 = 0 with a joint on a limit or a window edge (an adversarial probe, 2026-12-24):
# the closed form's split of t1 + t3 (t5 + t7) carries ~1e-16 / |sin t| of rounding there, the joint on the limit
# falls a hair past it at every double of psi, the domain lost q_prev's configuration, and the answer came back
# up to 3.1 rad from q_prev (both back ends). (name, target, q_prev, window {joint: (lo, hi)})
SINGULAR_MOVES_ON_LIMITS = [
    # window edge on t2 at the target's t2 = -3.2e-8, q_prev outside the window: t1 / t3 re-split by 0.045
    ("iiwa14", [0.604500791031366, -3.2066000809277655e-08, 2.0400017786626803, 0.20787572456611156,
                -0.7622975683743313, -1.0397346230131226, 0.1300845623959334],
     [0.6045007868733312, -1.890747818187644e-08, 2.0400017808261364, 0.2078757069506465, -0.7622975868122683,
      -1.0397346059845745, 0.130084548740522], {1: (-0.0005748112582493649, -3.2066000809277655e-08)}),
    # t3 at +pi, t2 0 -> -2.9e-9, window edge on t5: answered in another elbow branch 1.57 rad away
    ("humanoid_sec7_3", [-0.28995738603574744, -2.855323584216118e-09, 3.141592653589793, -0.2360084317917624,
                         2.2112251688459827, 0.0009907944764648536, 2.2431520498311435],
     [-0.28995738894677814, 0.0, 3.141592653589793, -0.2360084366212707, 2.211225165340453, -1.2288725590064772e-10,
      2.243152049922979], {4: (2.2112251688459827, 2.2255017644686785)}),
    # a zero-width window on t7, t2 = 0 -> -7.1e-4: the kernel's JOINT_LIMITS "no candidate passed"
    ("paper_sec7_1", [-1.2066810390025295, -0.0007067720803461361, -2.0943951023931953, 0.17313966932102084,
                      0.551443268650722, -0.001094245515817898, -1.00252501554537],
     [-1.2066854877051463, -0.0, -2.0943951023931953, 0.17313906949800353, 0.5514349424340734, -0.0010993879730084178,
      -1.002532770830096], {6: (-1.00252501554537, -1.00252501554537)}),
    # t5 next to the -pi seam with t6 = -0.0 -> -8.5e-9, lower window edges at q_prev's t5 and t7: 2.56 rad away
    ("humanoid_sec7_3", [1.3729350351452356, 0.0040279520886588845, -1.361777138155288, -1.2809076968297874,
                         -3.1415650141635556, -8.488584419495893e-09, 2.894783187031274],
     [1.3729350320323932, 0.0040279570280359394, -1.3617771433677797, -1.2809076912327748, -3.1415650205943115,
      -0.0, 2.894783180712856], {4: (-3.1415650205943115, -3.137911424833094), 6: (2.894783180712856, math.pi)}),
    # no window: t1, t5, t7 on their limits, t2 0 -> -8.9e-7, t6 ~ -1.1e-7: t5 / t7 re-split by 3.07 rad
    ("iiwa14", [-2.9670597283903604, -8.902352180166301e-07, -1.5606385617934366, 1.7190665633660138,
                -2.9670597169357813, -1.1595757947778591e-07, -3.0543261843552933],
     [-2.9670597283903604, 0.0, -1.560638572303134, 1.7190665702833186, -2.9670597283903604, -1.0563132545165736e-07,
      -3.0543261909900767], {}),
    # no window: t1, t4, t7 on limits, t2 2.3e-9 -> -2.8e-7: t1 / t3 flipped by pi (numpy)
    ("iiwa14", [-2.9670597283903604, -2.827011201295661e-07, -2.955258137677224, -2.0943951023931953,
                -0.21337725292614465, 0.1050664569020426, -3.0543261909900767],
     [-2.9670597283903604, 2.329578817468889e-09, -2.955258120852415, -2.0943951023931953, -0.21337724885028253,
      0.10506639898983305, -3.0543261909900767], {}),
]


def check_move_near_singularity(arm, target, q_prev, lo, hi, backend):
    """solve(FK(target), q_prev) within [lo, hi]: solved, FK-exact, inside, within 10 max|target - q_prev| of
    q_prev and no worse than the target itself (an independent solution) by more than 1e-9."""
    T = forward_kinematics(arm, target)
    res = solve(arm, T, q_prev=q_prev, lower_rad=lo, upper_rad=hi, backend=backend)
    assert res.ok, res
    pos, ang = pose_error(T, forward_kinematics(arm, res.q))
    assert pos <= 1e-9 and ang <= 1e-9, (pos, ang)
    assert np.all(res.q >= lo) and np.all(res.q <= hi)
    d = float(np.max(np.abs(target - q_prev)))
    assert np.max(np.abs(res.q - q_prev)) <= 10.0 * d, (res.q - q_prev).tolist()
    f, f_target = float(objective(arm, res.q, q_prev)), float(objective(arm, target, q_prev))
    assert f <= f_target + 1e-9, (f, f_target)
    return res


@pytest.mark.parametrize("name, target, q_prev, window", SINGULAR_MOVES_ON_LIMITS)
def test_small_move_next_to_theta2_or_theta6_0_on_a_limit(name, target, q_prev, window, backend):
    arm = ARMS[name]
    target, q_prev = np.array(target), np.array(q_prev)
    lo, hi = arm.lower_rad.copy(), arm.upper_rad.copy()
    for j, (a, b) in window.items():
        lo[j], hi[j] = a, b
    res = check_move_near_singularity(arm, target, q_prev, lo, hi, backend)
    if not window:  # solve_batch takes no windows
        Q, ok = solve_batch(arm, forward_kinematics(arm, target)[None], q_prev=q_prev[None], backend=backend)
        assert ok[0] and np.array_equal(Q[0], res.q)


@st.composite
def singular_move_on_limits(draw):
    name = draw(st.sampled_from(PRESETS))
    arm = ARMS[name]
    u = np.array([draw(st.floats(0.0, 1.0)) for _ in range(7)])
    q = arm.lower_rad + u * (arm.upper_rad - arm.lower_rad)
    j = draw(st.sampled_from([1, 5]))
    q[j] = draw(st.sampled_from([0.0, 1e-9, -1e-9, 1e-7, -1e-7, 1e-6, -1e-6]))
    for k in draw(st.lists(st.sampled_from([0, 2, 3, 4, 6]), min_size=1, max_size=3, unique=True)):
        lim = arm.upper_rad[k] if draw(st.booleans()) else arm.lower_rad[k]
        if k != 3 or abs(lim) >= 1e-2:
            q[k] = lim
    q[3] = math.copysign(max(abs(q[3]), 1e-2), q[3])  # (not a stretched elbow: docs/design.md)
    scale = draw(st.sampled_from([1e-8, 1e-6, 1e-4, 1e-3]))
    delta = np.array([draw(st.floats(-1.0, 1.0)) for _ in range(7)]) * scale
    target = np.clip(q + delta, arm.lower_rad, arm.upper_rad)
    target[3] = math.copysign(max(abs(target[3]), 1e-2), target[3])
    return name, q, target


@SETTINGS
@given(case=singular_move_on_limits())
def test_small_moves_next_to_theta2_or_theta6_0_with_joints_on_limits(case, backend):
    name, q_prev, target = case
    arm = ARMS[name]
    assume(np.max(np.abs(target - q_prev)) > 0.0)
    check_move_near_singularity(arm, target, q_prev, arm.lower_rad, arm.upper_rad, backend)


def psi_resolution_rad(arm, T, res):
    """How far the joints move for 4 ulp of the answer's arm angle: next to t2 = 0 / t6 = 0 two joints turn at
    ~1 / |sin t| rad per rad of psi, so no arm angle in floating point lands closer to a target than this (at
    t6 = 5e-9: ~3e-7 rad, more than 10 |delta| for |delta| ~ 1e-8)."""
    h = 1e-9
    q_lo, q_hi = (joints_at(arm, T, res.psi + s * h, res.config) for s in (-1.0, 1.0))
    rate = float(np.max(np.abs(np.angle(np.exp(1j * (q_hi - q_lo)))))) / (2 * h)
    return 4.0 * float(np.spacing(abs(res.psi))) * rate


def solved_near_q_prev(name, q, target, backend):
    """solve(FK(target), q_prev=q): ok, FK-exact within the limits, and within 10 |target - q| of q (plus the arm
    angle's resolution there). Returns (T, result)."""
    arm = ARMS[name]
    d = float(np.max(np.abs(target - q)))
    T = forward_kinematics(arm, target)
    res = solve(arm, T, q_prev=q, backend=backend)
    assert res.ok, res
    assert_solution(arm, T, res.q)
    bound = 10.0 * d + psi_resolution_rad(arm, T, res)
    assert np.max(np.abs(res.q - q)) <= bound, (name, q.tolist(), target.tolist(), (res.q - q).tolist())
    return T, res


def check_small_move_near_q_prev(name, q, target, backend):
    """solve(FK(target), q_prev=q) within 10 |target - q| of q (the target's own joints are such a solution), to the
    arm angle's and the coefficients' resolution (psi_resolution_rad, coefficient_floor_rad); FK-exact within the
    limits; solve_batch agrees."""
    arm = ARMS[name]
    d = float(np.max(np.abs(target - q)))
    T = forward_kinematics(arm, target)
    res = solve(arm, T, q_prev=q, backend=backend)
    assert res.ok, (name, q.tolist(), target.tolist(), res)
    assert_solution(arm, T, res.q)
    bound = 10.0 * d + psi_resolution_rad(arm, T, res) + coefficient_floor_rad(target)
    assert np.max(np.abs(res.q - q)) <= bound, (name, q.tolist(), target.tolist(), (res.q - q).tolist(), bound)
    Q, ok = solve_batch(arm, T[None], q_prev=q[None], backend=backend)
    assert ok[0] and np.allclose(Q[0], res.q, atol=1e-12, rtol=0.0), (Q[0] - res.q).tolist()


@st.composite
def near_singular_move(draw):
    """(name, q, target): t2 or t6 within 1e-6 of 0 or exactly 0 (one of them; both at once is left out), a
    move of 1e-8..1e-5 rad that keeps q's configuration (across t2 = 0 the continuous answer is in the
    neighbouring one)."""
    name = draw(st.sampled_from(PRESETS))
    arm = ARMS[name]
    q = np.array([draw(st.floats(float(lo) + 1e-3, float(hi) - 1e-3)) for lo, hi in zip(arm.lower_rad, arm.upper_rad,
                                                                                      strict=True)])
    j = draw(st.sampled_from([1, 5]))
    # the other one, and the elbow, well away from their singularities: at a stretched elbow t4 from acos carries
    # ~1e-16 / |t4| of rounding, and the joints move by that over |t4| (3.5e-3 rad at t4 = 4e-7 with t6 = 5e-9:
    # a dense scan of that arm-angle family has nothing nearer q_prev; docs/design.md)
    for k in (6 - j, 3):
        if abs(q[k]) < 1e-2:
            q[k] = 0.5 if arm.lower_rad[k] < 0.5 < arm.upper_rad[k] else 0.5 * (arm.lower_rad[k] + arm.upper_rad[k])
    q[j] = draw(st.sampled_from([0.0, 1.0, -1.0])) * 10.0 ** draw(st.floats(-12, -6))
    mag = 10.0 ** draw(st.floats(-8, -5))
    delta = np.array([draw(st.floats(-1.0, 1.0)) for _ in range(7)]) * mag
    return name, q, q + delta


@settings(max_examples=12, deadline=None, derandomize=True, phases=[Phase.explicit, Phase.generate],
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(case=near_singular_move())
def test_small_moves_next_to_theta2_or_theta6_0_stay_near_q_prev(case, backend):
    """Property: next to t2 = 0 / t6 = 0 a move of 1e-8..1e-5 rad in q's configuration is answered within
    10 |delta| of q_prev (the target's own joints are such a solution), verified by FK and the limits."""
    name, q, target = case
    arm = ARMS[name]
    assume(arm.within_limits(target) and config_of(target) == config_of(q))
    assume(float(np.max(np.abs(target - q))) > 0.0)
    T, res = solved_near_q_prev(name, q, target, backend)


@st.composite
def crossing_move(draw):
    """(name, q, target): t2 or t6 within 1e-4 of 0 (one of them), a move of up to 1e-3 rad that takes it across
    0 (so the continuous answer is in the neighbouring lambda2 / lambda6 configuration)."""
    name = draw(st.sampled_from(PRESETS))
    arm = ARMS[name]
    q = np.array([draw(st.floats(float(lo) + 2e-3, float(hi) - 2e-3)) for lo, hi in zip(arm.lower_rad, arm.upper_rad,
                                                                                      strict=True)])
    j = draw(st.sampled_from([1, 5]))
    for k in (6 - j, 3):      # the other one, and the elbow (straight at t4 = 0), well away from their singularities
        if abs(q[k]) < 1e-2:
            q[k] = 0.5 if arm.lower_rad[k] < 0.5 < arm.upper_rad[k] else 0.5 * (arm.lower_rad[k] + arm.upper_rad[k])
    q[j] = draw(st.sampled_from([1.0, -1.0])) * 10.0 ** draw(st.floats(-10, -4))
    mag = 10.0 ** draw(st.floats(-7, -3.2))
    delta = np.array([draw(st.floats(-1.0, 1.0)) for _ in range(7)]) * mag
    delta[j] = -np.sign(q[j]) * (abs(q[j]) + mag * draw(st.floats(0.01, 1.0)))
    return name, q, q + delta


@settings(max_examples=15, deadline=None, derandomize=True, phases=[Phase.explicit, Phase.generate],
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(case=crossing_move())
@example(case=("iiwa14", np.array([-2.8489, 1e-08, -2.3771, -0.2070, -0.0683, -0.001, 0.0245]),
               np.array([-2.8489 + 3e-7, -9e-7, -2.3771 - 2e-7, -0.2070, -0.0683 + 5e-7, -0.001, 0.0245])))
def test_small_moves_across_theta2_or_theta6_0_stay_near_q_prev(case, backend):
    """Property: a move of up to 1e-3 rad that takes t2 (t6) across 0 is answered within 10 |delta| of q_prev: the
    neighbouring configuration, where the motion continues, is searched with q_prev's own (a probe: answers ~pi
    away, 2.24 rad in the example, as only q_prev's configuration was searched first). solve_batch agrees."""
    name, q, target = case
    arm = ARMS[name]
    assume(arm.within_limits(target) and config_of(target) != config_of(q))
    T, res = solved_near_q_prev(name, q, target, backend)
    Q, ok = solve_batch(arm, T[None], q_prev=q[None], backend=backend)
    assert ok[0] and np.allclose(Q[0], res.q, atol=1e-12, rtol=0.0)


@st.composite
def elbow_crossing_move(draw):
    """(name, q, target): the elbow next to straight (t4 within 1e-4 of 0, exactly 0 included), t2 and t6 anywhere
    or next to 0 (the zero posture, where the arm starts), a move of up to 1e-3 rad that takes t4 across 0 to
    |t4| >= 1e-4 (the target's t4 from acos resolves its joints to ~1e-16 / t4^2 rad: 1e-8 there)."""
    name = draw(st.sampled_from(PRESETS))
    arm = ARMS[name]
    q = np.array([draw(st.floats(float(lo) + 2e-3, float(hi) - 2e-3)) for lo, hi in zip(arm.lower_rad, arm.upper_rad,
                                                                                      strict=True)])
    for j in (1, 5):
        if draw(st.booleans()):
            q[j] = draw(st.sampled_from([0.0, 1.0, -1.0])) * 10.0 ** draw(st.floats(-10, -3))
    q[3] = draw(st.sampled_from([0.0, 1.0, -1.0])) * 10.0 ** draw(st.floats(-10, -4))
    mag = 10.0 ** draw(st.floats(-4, -3))
    delta = np.array([draw(st.floats(-1.0, 1.0)) for _ in range(7)]) * mag
    side = math.copysign(1.0, q[3]) if q[3] != 0.0 else draw(st.sampled_from([1.0, -1.0]))
    delta[3] = -side * (abs(q[3]) + draw(st.floats(1e-4, 1e-3 - abs(q[3]))))
    return name, q, q + delta


@SETTINGS
@given(case=elbow_crossing_move())
def test_small_moves_across_a_straight_elbow_stay_near_q_prev(case, backend):
    """Property: a move of up to 1e-3 rad that takes t4 across 0 (the elbow through straight) is answered within
    10 |delta| of q_prev: q_prev's neighbour across t4 = 0 is searched with its own configuration (a probe: from
    iiwa14's / the humanoid's zero posture 10-30 % of such moves answered 0.5-1.3 rad away, as only lambda4 =
    q_prev's was searched first). FK-exact, within the limits; solve_batch agrees."""
    name, q, target = case
    arm = ARMS[name]
    assume(arm.within_limits(target) and arm.within_limits(q))
    check_small_move_near_q_prev(name, q, target, backend)


# Poses FK(q) of q within the limits with joints on limits next to a straight elbow that came back JOINT_LIMITS (a
# probe of 300 such poses a preset, without q_prev: 4 of 900; and one more from a probe of small moves): the closed
# form's ~1e-16 / |t4| of rounding put a joint past a limit at every arm angle (by 1e-12 .. 1e-9, LIMIT_TOL_RAD is
# 1e-12). solve() widens the limits by that rounding here (|sin t4| < ROUNDING_SLACK_SIN); the Gauss-Newton rescue
# (refine.near_miss) that solved them before is its fallback and is checked on them on its own.
NEAR_MISS_POSES = [
    ("humanoid_sec7_3", [2.6624706034453016, -2.2689280275926285, 0.5652390739606994, -2.3279336649493566e-05, 0.0,
                         -2.2689280275926285, -3.141592653589793]),
    ("humanoid_sec7_3", [-2.6281217467878686, 2.2689280275926285, -2.8516443453105205, -3.471266586571283e-06,
                         -0.9541153142256804, 2.2689280275926285, -0.6171197494866818]),
    ("humanoid_sec7_3", [-3.141592653589793, 1.4163879949428662, -1.634887817849657, -5.732886365055049e-06,
                         -3.141592653589793, 2.2689280275926285, 2.728121718723357]),
    ("paper_sec7_1", [-1.3245152020691324, -0.7853981633974483, 2.0943951023931953, 3.1355285616599073e-06,
                      0.024992512999296057, 1.5707963267948966, 0.25627723397594204]),
    ("paper_sec7_1", [-0.0002932834396515451, 0.7853981633974483, -6.509318813558744e-05, 0.00025060902333569687,
                      -0.11397095448749342, -1.1302515588727988, 1.5992819038550437]),
]


@pytest.mark.parametrize("name, q", NEAR_MISS_POSES)
def test_joints_on_limits_next_to_a_straight_elbow_are_solved(name, q, backend):
    """FK(q) for such a q is solved (Gauss-Newton from the arm angle of least excess over the limits, then along the
    self-motion), no worse than q itself, FK-exact within the limits; solve_batch too. The dense scan of the closed
    form finds no feasible arm angle here, so q is the reference."""
    arm = ARMS[name]
    q = np.array(q)
    assert arm.within_limits(q)
    T = forward_kinematics(arm, q)
    res = solve(arm, T, backend=backend)
    assert res.ok, res
    assert_solution(arm, T, res.q)
    assert objective(arm, res.q) <= objective(arm, q) + 1e-9
    assert "the search ran with the limits" in res.message  # (a true account of how it was solved)
    Q, ok = solve_batch(arm, T[None], backend=backend)
    assert ok[0] and np.allclose(Q[0], res.q, atol=1e-12, rtol=0.0)


@pytest.mark.parametrize("name, q", NEAR_MISS_POSES)
def test_near_miss_rescue_solves_joints_on_limits_next_to_a_straight_elbow(name, q):
    """refine.near_miss, solve()'s fallback there, on its own: in q's configuration it finds a solution within the
    limits, FK-exact, which the closed form at the exact limits does not see at any arm angle."""
    arm = ARMS[name]
    q = np.array(q)
    T = forward_kinematics(arm, q)
    assert feasible_arm_angles(arm, T, config_of(q)).empty
    got = near_miss(arm, T, config_of(q), arm.lower_rad, arm.upper_rad)
    assert got is not None
    assert_solution(arm, T, got)


# Poses FK(q) with joints on limits next to a straight elbow that were solved, but worse than q itself (by 4.3e-5 ..
# 2.9e-2; check_optimum.py's draw on paper_sec7_1, 2026-12-25): the closed form's rounding hid q's arm angle from
# the exact domain, and the search answered elsewhere (before solve() widened the limits by it, ROUNDING_SLACK_EPS).
HIDDEN_OPTIMUM_POSES = [
    [-0.7120891136739911, -0.7853981633974483, -2.0943951023931953, 0.00010087386188140971, 0.07532211220854457,
     0.29957799087423553, -1.5274825598546058],
    [-1.5707963267948966, 0.6054505090051105, -0.7999518036129574, 2.040258858599464e-05, 0.0, -1.5707963267948966,
     0.5307321495666706],
    [-0.6329526816894641, -0.7853981633974483, 0.0, 1.0820871150464794e-05, 0.6601625842651324, -1.5707963267948966,
     0.30903627468476724],
    [1.5707963267948966, -0.7853981633974483, -0.47824179578758974, 4.010846637692113e-06, 0.0, -1.5707963267948966,
     -1.1012919658401943],
    [-0.02179937344128513, -0.2876431286776665, 0.6159210917256583, 7.947818973464983e-06, -0.6669362096100788,
     -1.5707963267948966, -2.0943951023931953],
]


@pytest.mark.parametrize("q", HIDDEN_OPTIMUM_POSES)
def test_optimum_hidden_by_rounding_next_to_a_straight_elbow_is_found(q, backend):
    """FK(q): the answer is no worse than q (a solution known without the domain code), FK-exact within the limits,
    and solve_batch gives the same joints; with q_prev = q the answer is q."""
    arm = ARMS["paper_sec7_1"]
    q = np.array(q)
    T = forward_kinematics(arm, q)
    res = solve(arm, T, backend=backend)
    assert res.ok, res
    assert_solution(arm, T, res.q)
    assert objective(arm, res.q) <= objective(arm, q) + 1e-9, objective(arm, res.q) - objective(arm, q)
    Q, ok = solve_batch(arm, T[None], backend=backend)
    assert ok[0] and np.allclose(Q[0], res.q, atol=1e-12, rtol=0.0)
    held = solve(arm, T, q_prev=q, backend=backend)
    assert held.ok and np.max(np.abs(held.q - q)) <= 1e-9, held


def test_widened_search_keeps_an_arc_end_of_the_exact_limits(backend):
    """The humanoid, t4 = 1.3e-4, t2 and t6 on limits: within limits 3.5e-12 .. 7e-12 wider the compiled search
    lost the arc end where t2 meets its limit and answered 7e-4 worse (check_optimum's draw, 2026-12-25). solve()
    keeps the better of both searches: no worse than a dense strict scan of every configuration."""
    arm = ARMS["humanoid_sec7_3"]
    q = np.array([-0.42892483690772343, 2.2689280275926285, 2.8554402322367674, 0.00012748498414375358,
                  -0.27100944042567, 2.2689280275926285, 1.8857181120390614])
    T = forward_kinematics(arm, q)
    res = solve(arm, T, backend=backend)
    assert res.ok, res
    assert_solution(arm, T, res.q)
    psi = np.linspace(-np.pi, np.pi, 200_001)
    best = np.inf
    for cfg in ALL_CONFIGS:
        Q = joints_at(arm, T, psi, tuple(int(c) for c in cfg))
        inside = np.all((Q >= arm.lower_rad) & (Q <= arm.upper_rad), axis=1)
        if inside.any():
            best = min(best, float(np.min(objective(arm, Q[inside]))))
    assert np.isfinite(best)
    assert objective(arm, res.q) <= best + 1e-9, objective(arm, res.q) - best


def assert_move_no_worse_than_its_target(arm, q_prev, target, backend):
    """solve(FK(target), q_prev): ok, FK-exact within the limits, no worse than target (a solution known without the
    domain code) by 1e-9, within 10 |target - q_prev| of q_prev, solve_batch's joints the same; returns the result."""
    T = forward_kinematics(arm, target)
    res = solve(arm, T, q_prev=q_prev, backend=backend)
    assert res.ok, res
    assert_solution(arm, T, res.q)
    excess = objective(arm, res.q, q_prev) - objective(arm, target, q_prev)
    assert excess <= 1e-9, excess
    assert np.max(np.abs(res.q - q_prev)) <= 10.0 * np.max(np.abs(target - q_prev))
    Q, ok = solve_batch(arm, T[None], q_prev=q_prev, backend=backend)
    assert ok[0] and np.allclose(Q[0], res.q, atol=1e-12, rtol=0.0)
    return res


def test_arc_end_of_a_joint_nearly_flat_in_psi(backend):
    """paper_sec7_1, a 1e-3 move onto t6's limit (check_optimum's draw, 2026-12-25): t6 changes by ~3e-7 rad per rad
    of psi at the arc end there, so the closed form's ~5e-14 of rounding in cos t6 moved the exact root of its limit
    by 1.6e-7 rad of psi to the wrong side, and the answer at that arc end scored 9e-9 worse than the target's own
    joints. The partition's roots are those of the limits widened by ROOT_WIDEN_RAD: no worse than the target, FK-exact
    within the limits, and solve_batch gives the same joints."""
    arm = ARMS["paper_sec7_1"]
    q_prev = np.array([0.19026109653436096, -0.20593840492162596, 2.0788398887428907, 0.008264089421828241, 0.0,
                       1.5707963267948966, -2.0943951023931953])
    target = np.array([0.18944037071298223, -0.2065159618394569, 2.0785858094271252, 0.007316768779403562,
                       8.63504078023802e-05, 1.5707963267948966, -2.094337062715447])
    assert_move_no_worse_than_its_target(arm, q_prev, target, backend)


def test_move_onto_an_exactly_straight_elbow_is_solved_at_t4_0(backend):
    """paper_sec7_1, a 1e-3 move onto t4 = 0, t4's limit (check_optimum's draw, 2026-12-25): 1 - cos t4 is the
    rounding of |p_SW|^2 there and acos gave t4 = 3.9e-8, an answer 1.8e-8 worse than the target's own joints.
    solve() also solves with the wrist on the exactly straight distance (STRAIGHT_SNAP_ULPS): t4 = 0 exactly, no
    worse than the target, FK-exact within the limits, within 10 |delta| of q_prev; solve_batch gives the same."""
    arm = ARMS["paper_sec7_1"]
    q_prev = np.array([-0.09434633983958207, -0.5976942112864145, 0.11147755649736935, 1.2637660036699354e-06,
                       1.582827422862124, 1.4968849275748455, 0.0706728410990678])
    target = np.array([-0.09423679357535318, -0.5985938145959693, 0.11202078434656301, 0.0, 1.5830247127530295,
                       1.4966969534440344, 0.07039600369389998])
    res = assert_move_no_worse_than_its_target(arm, q_prev, target, backend)
    assert res.q[3] == 0.0


@st.composite
def on_limits_next_to_straight(draw):
    """(name, q): the elbow within 1e-6 .. 1e-2 of straight, one to three other joints on a limit, and half the time
    a tangent joint at 0 (the arm plane through a cosine joint's extreme, where one on its limit pins one arm angle)."""
    name = draw(st.sampled_from(PRESETS))
    arm = ARMS[name]
    q = np.array([draw(st.floats(float(lo), float(hi))) for lo, hi in zip(arm.lower_rad, arm.upper_rad, strict=True)])
    q[3] = draw(st.sampled_from([1.0, -1.0])) * 10.0 ** draw(st.floats(-6, -2))
    for j in draw(st.lists(st.sampled_from([0, 1, 2, 4, 5, 6]), min_size=1, max_size=3, unique=True)):
        q[j] = arm.upper_rad[j] if draw(st.booleans()) else arm.lower_rad[j]
    if draw(st.booleans()):
        q[draw(st.sampled_from([0, 2, 4, 6]))] = 0.0
    return name, np.clip(q, arm.lower_rad, arm.upper_rad)


@SETTINGS
@given(case=on_limits_next_to_straight())
def test_property_joints_on_limits_next_to_a_straight_elbow_are_solved(case, backend):
    """Property: FK(q) of q within the limits, joints on limits, the elbow next to straight: ok (q is a solution),
    FK-exact within the limits, no worse than q, and solve_batch agrees."""
    name, q = case
    arm = ARMS[name]
    assume(arm.within_limits(q))
    T = forward_kinematics(arm, q)
    res = solve(arm, T, backend=backend)
    assert res.ok, (name, q.tolist(), res)
    assert_solution(arm, T, res.q)
    assert objective(arm, res.q) <= objective(arm, q) + 1e-9, (name, q.tolist(), res)
    Q, ok = solve_batch(arm, T[None], backend=backend)
    assert ok[0] and np.allclose(Q[0], res.q, atol=1e-12, rtol=0.0)


@st.composite
def move_on_limits_next_to_straight(draw):
    """(name, q, target): the elbow within 1e-6 .. 2e-3 of straight, one to three other joints on a limit, half the
    time a tangent joint at 0, and a move of 1e-6 .. 1e-3 rad (clipped to the limits)."""
    name = draw(st.sampled_from(PRESETS))
    arm = ARMS[name]
    q = np.array([draw(st.floats(float(lo), float(hi))) for lo, hi in zip(arm.lower_rad, arm.upper_rad, strict=True)])
    q[3] = draw(st.sampled_from([1.0, -1.0])) * 10.0 ** draw(st.floats(-6, math.log10(2e-3)))
    for j in draw(st.lists(st.sampled_from([0, 1, 2, 4, 5, 6]), min_size=1, max_size=3, unique=True)):
        q[j] = arm.upper_rad[j] if draw(st.booleans()) else arm.lower_rad[j]
    if draw(st.booleans()):
        q[draw(st.sampled_from([0, 2, 4, 6]))] = 0.0
    q = np.clip(q, arm.lower_rad, arm.upper_rad)
    delta = np.array([draw(st.floats(-1.0, 1.0)) for _ in range(7)]) * 10.0 ** draw(st.floats(-6, -3))
    return name, q, np.clip(q + delta, arm.lower_rad, arm.upper_rad)


@SETTINGS
@given(case=move_on_limits_next_to_straight())
def test_property_small_moves_on_limits_next_to_a_straight_elbow_stay_near_q_prev(case, backend):
    """Property: next to a straight elbow, with joints on limits, a small move is answered within 10 |delta| of
    q_prev (see check_small_move_near_q_prev)."""
    name, q, target = case
    arm = ARMS[name]
    assume(arm.within_limits(q) and arm.within_limits(target) and abs(target[3]) >= 1e-6)
    assume(float(np.max(np.abs(target - q))) > 0.0)
    check_small_move_near_q_prev(name, q, target, backend)


# A probe of such moves (600, the property's draw, q_prev's elbow within 1e-6 .. 1e-2 of straight): these 12 were
# answered 2e-5 .. 4.2 rad from q_prev (ratio to the move up to 2.6e6), q_prev's configuration JOINT_LIMITS by the
# closed form's rounding or its answer on the edge of a sliver; Gauss-Newton from q_prev now runs next to a straight
# elbow too (REFINE_NEAR_SIN on |sin t4|).
MOVES_ON_LIMITS_NEXT_TO_STRAIGHT = [
    ("humanoid_sec7_3",
     [-2.6911251954109483, -0.6932674688947673, 0.3967112252846796, -1.4780736938731866e-06, 1.7822358599861285,
      -0.08664130331063502, -3.141592653589793],
     [-2.6911249169704288, -0.6932682053474778, 0.3967099157281906, -5.543524490505374e-06, 1.7822401342002083,
      -0.0866450627754956, -3.141592653589793]),
    ("iiwa14",
     [-0.8469487964551261, 2.0943951023931953, 0.0, -1.676249245877675e-05, 1.9633014143422578, 0.9143228018043432,
      -3.0543261909900767],
     [-0.8469623412586658, 2.0943951023931953, -5.9314076411403316e-05, -1.980466788009988e-05, 1.9633522847034897,
      0.914328695979194, -3.0543261909900767]),
    ("iiwa14",
     [0.0, -1.2118018404224953, -2.061849183124351, -1.150183711080921e-05, -2.9670597283903604, -2.0943951023931953,
      2.3215505419940268],
     [-1.528198213908025e-06, -1.2118015313467019, -2.0618511639655273, -1.1386087569277437e-05, -2.9670597283903604,
      -2.0943951023931953, 2.3215487815538776]),
    ("iiwa14",
     [-2.9670597283903604, 1.5523328085304007, 2.9670597283903604, -1.0463875114063456e-05, -0.09662465612975835,
      -0.2384168235448596, 3.0543261909900767],
     [-2.9670597283903604, 1.552363874962622, 2.9670597283903604, 4.412016922548283e-05, -0.09669861956673616,
      -0.23835178445867938, 3.054321311990134]),
    ("iiwa14",
     [2.9670597283903604, 2.0943951023931953, -2.5183388517673846, 1.1212317875064609e-05, -1.5094276399300166,
      -0.1761197250445936, 3.0543261909900767],
     [2.9670597283903604, 2.0943951023931953, -2.5183376674364064, 1.0389663359559627e-05, -1.5094280016510133,
      -0.17611876164046955, 3.0543261909900767]),
    ("iiwa14",
     [-2.9670597283903604, 2.0943951023931953, 1.9092880935162446, 0.0002594033003766837, 0.0, 2.0943951023931953,
      -1.6028904994435058],
     [-2.9670597283903604, 2.0943951023931953, 1.909289841118255, 0.00026073065418450814, -2.4718813042836883e-07,
      2.0943951023931953, -1.6028914628736541]),
    ("paper_sec7_1",
     [1.5707963267948966, 0.4417508950468756, 2.0943951023931953, 0.0, 0.8588947693691944, -1.5707963267948966,
      0.14487001982319514],
     [1.5707963267948966, 0.44174719625654596, 2.094389928964611, 1.327708765237405e-06, 0.8588986845479076,
      -1.5707963267948966, 0.14487481896481597]),
    ("paper_sec7_1",
     [1.5707963267948966, -0.4504124832900115, 0.8767758652274487, 0.0, 2.356194490192345, -1.5707963267948966,
      1.0149267283121985],
     [1.5707963267948966, -0.4504103010565906, 0.8767760110589653, 1.0102685165050241e-06, 2.356194490192345,
      -1.5707956392199616, 1.0149272120694166]),
    ("paper_sec7_1",
     [-0.1296887672161473, -0.7853981633974483, 0.0, 7.136406772509005e-06, -0.5764114139133032, 0.745229083509396,
      1.0738920497716586],
     [-0.12970513430874506, -0.7853981633974483, 1.225239327086254e-05, 7.227897341097348e-06, -0.5764235341155358,
      0.7452149934010397, 1.0738717697329458]),
    ("paper_sec7_1",
     [-1.5707963267948966, 0.06465190376831831, 2.0943951023931953, 3.393418631394076e-05, 1.400856890315949,
      1.5707963267948966, 1.2844453917026812],
     [-1.5707954727718003, 0.06465038648234742, 2.0943951023931953, 3.4182687201889597e-05, 1.4008573787503962,
      1.5707963267948966, 1.2844439688479845]),
    ("paper_sec7_1",
     [-0.8907070618753681, -0.5292098507066962, 2.0943951023931953, 7.522727610942749e-06, -2.036471582682759,
      -1.5707963267948966, -1.8719717926913726],
     [-0.8907085502536406, -0.5292124395464445, 2.0943951023931953, 7.131955274105694e-06, -2.036469590397205,
      -1.5707963267948966, -1.8719719046108403]),
    ("paper_sec7_1",
     [1.5707963267948966, 0.2860780735776951, -0.2233044309564005, 0.0, 0.030520004874205142, -1.5707963267948966,
      2.0943951023931953],
     [1.5707963267948966, 0.28609720193757676, -0.22331566234306097, 2.4483277159701646e-06, 0.030524715683569195,
      -1.5707963267948966, 2.0943778862607374]),
]


@pytest.mark.parametrize("name, q, target", MOVES_ON_LIMITS_NEXT_TO_STRAIGHT + [
    # (check_optimum's draw, 2026-12-25) the target at t4 = 0 exactly, on its limit, t6 on its limit: the refinement
    # from q_prev searched the self-motion along svd's null vector, which at a straight elbow mixes the split of
    # joints 3 and 5 with the stretch, and answered 13.5 |delta| away (refine._self_motion_direction)
    ("paper_sec7_1",
     [0.3632390684050062, 0.37653848574646953, 0.4156577582255183, 1.9848986803521364e-05, 1.8232596678301007,
      1.5707963267948966, 0.0],
     [0.36240050129023493, 0.37676205908218996, 0.4161997240370571, 0.0, 1.823891982063957, 1.5707963267948966,
      0.0005056050493853004]),
])
def test_small_moves_on_limits_next_to_a_straight_elbow_stay_near_q_prev(name, q, target, backend):
    check_small_move_near_q_prev(name, np.array(q), np.array(target), backend)


@pytest.mark.parametrize("name", PRESETS)
def test_self_motion_direction_at_a_straight_elbow_is_the_split_of_joints_3_and_5(name):
    """At t4 = 0 the Jacobian loses a second direction; the refinement's search direction is the one of the two
    without t4: a move along it keeps the flange (joints 3 and 5 on one line), one along svd's other does not."""
    arm = ARMS[name]
    rng = np.random.default_rng(7)
    for _ in range(20):
        q = rng.uniform(arm.lower_rad, arm.upper_rad)
        q[3] = 0.0
        J, _ = _jacobian_residual(arm, forward_kinematics(arm, q), q)
        n = _self_motion_direction(J, q)
        assert abs(n[3]) <= 1e-12 and abs(np.linalg.norm(n) - 1.0) <= 1e-12
        T = forward_kinematics(arm, q)
        pos, ang = pose_error(T, forward_kinematics(arm, q + 1e-3 * n))
        assert pos <= 1e-12 and ang <= 1e-12, (pos, ang)
        # (the stretch direction, for contrast: it moves the flange at second order, ~1e-7 for this step)
        vt = np.linalg.svd(J)[2]
        other = vt[-2] if abs(vt[-2] @ n) < abs(vt[-1] @ n) else vt[-1]
        pos2, ang2 = pose_error(T, forward_kinematics(arm, q + 1e-3 * other))
        assert max(pos2, ang2) > 1e-9


@pytest.mark.parametrize("q, target", [
    ([-2.3629251546428027, 2.2689280275926285, -3.141592653589793, -0.002599639801447902, 3.141592653589793,
      -1.141152319092848, 0.16924594086537192],
     [-2.362925674522611, 2.2689280275926285, -3.1415916688607766, -0.002601134110928875, 3.141592020307051,
      -1.141150326512736, 0.16924803253740286]),
    ([-3.141592653589793, -2.2689280275926285, -3.141592653589793, -2.2689280275926285, -3.141592653589793,
      0.2414411962690215, 3.141592653589793],
     [-3.141592653589793, -2.2689280275926285, -3.1415847113333424, -2.2689109650649173, -3.141592653589793,
      0.2414551625966815, 3.1415878493828497]),
])
def test_small_move_is_not_answered_a_seam_turn_away(q, target, backend):
    """Probes' moves on the humanoid next to the +-pi seam with joints on limits. A 2e-6 rad move with t2 on its
    limit at its extreme, t3 on -pi and t5 on +pi: the domain has t5's seam cut at an arc end and loses the sliver
    beyond it, and the compiled search answered with t5 on the -pi side, 2 pi from q_prev (a full turn of the real
    joint). A 1e-5 rad move with t1, t3, t5, t7 on +-pi and t2, t4 on limits: answered 5 rad away. The refinement
    from q_prev now runs wherever an answer is more than pi from q_prev (solver._seam_away)."""
    check_small_move_near_q_prev("humanoid_sec7_3", np.array(q), np.array(target), backend)


def test_domain_keeps_both_sides_of_the_seam_cuts_next_to_a_limit_extreme(backend):
    """The first move of test_small_move_is_not_answered_a_seam_turn_away, its target pose: t2 on its limit at its
    extreme over psi (rounded 4.8e-14 past it), t3 and t5 cross +-pi at psi = pi and pi + 3.5e-7. At 2991739 the
    domain (both back ends) kept only the piece between the two seam cuts and lost the arm angles on either side;
    with the partition's roots at the limits widened by ROOT_WIDEN_RAD it holds them. A dense scan around pi: every
    arm angle whose joints are within the limits widened by half ROOT_WIDEN_RAD is in the domain, none with a joint
    past LIMIT_TOL_RAD is, and the seams are arc ends, not inside an arc."""
    from armangle_ik_ros.kinematics.constants import LIMIT_TOL_RAD, ROOT_WIDEN_RAD
    from armangle_ik_ros.kinematics.intervals import contains_array

    arm = ARMS["humanoid_sec7_3"]
    target = np.array([-2.362925674522611, 2.2689280275926285, -3.1415916688607766, -0.002601134110928875,
                       3.141592020307051, -1.141150326512736, 0.16924803253740286])
    T = forward_kinematics(arm, target)
    cfg = config_of(target)
    lo, hi = arm.lower_rad, arm.upper_rad
    arcs = kernel_arcs(arm, T, cfg) if backend == "numba" else feasible_arm_angles(arm, T, cfg).arcs
    # arcs written from either side of +-pi: compare on the circle, as offsets from pi
    pieces = sorted((a % (2 * math.pi) - math.pi, a % (2 * math.pi) - math.pi + (b - a)) for a, b in arcs)
    off = np.linspace(-6e-5, 6e-5, 24001)
    Q = joints_at(arm, T, (off + 2 * math.pi) % (2 * math.pi) - math.pi, cfg)
    inside = np.all((Q >= lo - 0.5 * ROOT_WIDEN_RAD) & (Q <= hi + 0.5 * ROOT_WIDEN_RAD), axis=1)
    past = np.any((Q < lo - LIMIT_TOL_RAD) | (Q > hi + LIMIT_TOL_RAD), axis=1)
    in_dom = contains_array([(a - 1e-12, b + 1e-12) for a, b in pieces], off)
    assert inside.sum() > 1000 and past.sum() > 1000, (inside.sum(), past.sum())
    assert np.all(in_dom[inside]), (backend, pieces, off[inside & ~in_dom][[0, -1]])
    assert not np.any(in_dom[past]), (backend, pieces, off[past & in_dom][[0, -1]])
    # t3 and t5 jump by 2 pi at their seams (0 and ~3.5e-7 here): one arc is one continuous motion
    for a, b in pieces:
        p = np.linspace(a, b, 801)[1:-1]
        Qa = joints_at(arm, T, (p + 2 * math.pi) % (2 * math.pi) - math.pi, cfg)
        assert np.max(np.abs(np.diff(Qa, axis=0))) < 1.0, (backend, a, b)
    ends = sorted(e for piece in pieces for e in piece)
    assert min(abs(e) for e in ends) < 1e-12 and min(abs(e - 3.52e-7) for e in ends) < 1e-8, pieces


def test_joints_pinned_by_the_limits_are_solved_on_both_back_ends(backend):
    """iiwa14 with joints 5 and 7 pinned (lower = upper = q's, a user's lower_rad / upper_rad): the feasible arc is
    ~3e-12 rad wide, and the compiled search's candidates on it all failed the FK check (JOINT_LIMITS "numerical
    failure") where the numpy search answered q (an adversarial probe of user limits, 2026-12-25). The compiled
    path now falls back to the numpy search where arcs exist but no candidate verified; solve_batch sends such rows
    to solve()."""
    arm = ARMS["iiwa14"]
    q = np.array([1.488388791450551, 0.10458466862289617, -1.5222587983160683, -0.3340598914265054,
                  -0.6413944903325377, 2.005828824135373, -2.9713950268688483])
    lo, hi = arm.lower_rad.copy(), arm.upper_rad.copy()
    lo[[4, 6]] = hi[[4, 6]] = q[[4, 6]]
    T = forward_kinematics(arm, q)
    pinned = arm.with_limits(lo, hi)
    for res in (solve(arm, T, lower_rad=lo, upper_rad=hi, backend=backend), solve(pinned, T, backend=backend)):
        assert res.ok, res
        assert_solution(pinned, T, res.q)
        assert objective(arm, res.q) <= objective(arm, q) + 1e-9
    Q, ok = solve_batch(pinned, T[None], backend=backend)
    assert ok[0] and np.allclose(Q[0], res.q, atol=1e-12, rtol=0.0), (Q[0] - res.q).tolist()
    held = solve(arm, T, q_prev=q, lower_rad=lo, upper_rad=hi, backend=backend)
    assert held.ok and np.max(np.abs(held.q - q)) <= 1e-9, held


def coefficient_floor_rad(q):
    """How well floating point fixes t1, t3 (t5, t7) next to t2 = 0 (t6 = 0): they are atan2s of sinusoids whose
    O(1) terms round to ~16 ulp, around a circle of radius |sin t2| (|sin t6|), so no solver resolves them closer
    than ~16 eps / |sin t| (3e-6 rad at t2 = 1e-9; psi_resolution_rad is the arm angle's own share)."""
    return 16.0 * float(np.finfo(float).eps) / max(min(abs(math.sin(q[1])), abs(math.sin(q[5]))), 1e-300)


@st.composite
def both_near_zero_move(draw):
    """(name, q, target): t2 and t6 both within 1e-3 of 0 (exactly 0 included), a move of 1e-8..1e-3 rad (it may
    take t2 and / or t6 across 0: q_prev's neighbours across both are searched)."""
    name = draw(st.sampled_from(PRESETS))
    arm = ARMS[name]
    q = np.array([draw(st.floats(float(lo) + 2e-3, float(hi) - 2e-3)) for lo, hi in zip(arm.lower_rad, arm.upper_rad,
                                                                                      strict=True)])
    if abs(q[3]) < 1e-2:  # the elbow well away from straight
        q[3] = 0.5 if arm.lower_rad[3] < 0.5 < arm.upper_rad[3] else 0.5 * (arm.lower_rad[3] + arm.upper_rad[3])
    for j in (1, 5):
        q[j] = draw(st.sampled_from([0.0, 1.0, -1.0])) * 10.0 ** draw(st.floats(-12, -3))
    mag = 10.0 ** draw(st.floats(-8, -3))
    delta = np.array([draw(st.floats(-1.0, 1.0)) for _ in range(7)]) * mag
    return name, q, np.clip(q + delta, arm.lower_rad, arm.upper_rad)


# (as many examples as the other properties: the numpy reference's singular split, one row at a time in Python,
# took ~10 s a solve here and held this to 5; vectorized it takes ~0.1-0.4 s)
@SETTINGS
@given(case=both_near_zero_move())
# the kernel pruned the dip 4e-10 rad from the touching point at psi = pi (t2 = 0 there) by the box of the
# joints 1e-9 rad inside, and answered 3.8e-3 rad away (f 0.57904 against 0.57714)
@example(case=("humanoid_sec7_3",
               np.array([0.1172609018843298, -0.0, 1.5827365965019133, -2.0889997966207106, -1.4822617705484937,
                         1.7169746834294626e-09, -0.2598624280089723]),
               np.array([0.11726091080264663, 3.127855991269396e-10, 1.5827366007973915, -2.088999798306975,
                         -1.4822617772831927, -7.61288389323229e-09, -0.2598624211677662])))
def test_small_moves_with_theta2_and_theta6_next_to_0_stay_near_q_prev(case, backend):
    """Property: with t2 and t6 both next to 0, FK(q) with q_prev = q is q to 1e-9 rad, and a move of up to 1e-3 rad
    is answered within 10 |delta| of q_prev (the target's own joints are such a solution, in a searched
    configuration), to floating point's resolution there; FK-exact, within the limits; solve_batch agrees."""
    name, q, target = case
    arm = ARMS[name]
    T0 = forward_kinematics(arm, q)
    hold = solve(arm, T0, q_prev=q, backend=backend)
    assert hold.ok, hold
    assert_solution(arm, T0, hold.q)
    assert np.max(np.abs(hold.q - q)) <= 1e-9, (name, q.tolist(), (hold.q - q).tolist())
    assume(float(np.max(np.abs(target - q))) > 0.0)
    check_small_move_near_q_prev(name, q, target, backend)


@pytest.mark.parametrize("shape", [(7, 1), (1, 7)])
def test_limits_shaped_7_by_1_are_used_as_checked(shape, backend):
    """lower_rad / upper_rad of shape (7, 1) or (1, 7) pass the check as q_prev does (7 values): they are
    then used as the checked (7,) windows (they passed the check and crashed in the kernel / a broadcast)."""
    arm = ARMS["iiwa14"]
    q = np.array([0.3, 0.5, -0.2, -1.1, 0.4, 0.6, 0.2])
    T = forward_kinematics(arm, q)
    lo, hi = q - 0.2, q + 0.2
    want = solve(arm, T, lower_rad=lo, upper_rad=hi, backend=backend)
    res = solve(arm, T, lower_rad=lo.reshape(shape), upper_rad=hi.reshape(shape), backend=backend)
    assert want.ok and res.ok, res
    assert_solution(arm, T, res.q)
    assert np.all(res.q >= lo) and np.all(res.q <= hi)
    assert np.array_equal(res.q, want.q)
    dom = feasible_arm_angles(arm, T, res.config, lower_rad=lo.reshape(shape), upper_rad=hi.reshape(shape))
    assert not dom.empty
