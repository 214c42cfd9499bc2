"""Coaxial postures: with t4 = 0 and t2 = 0 (or t6 = 0) the axes of joints 1, 3, 5 (3, 5, 7) lie on one line, with
t2 = t4 = t6 = 0 those of 1, 3, 5, 7 (iiwa14's and the humanoid's zero posture: the arm stretched along the base z
axis). The pose then fixes only the group's sum and its split is free; the arm-angle closed form sees one curve of
that family (the stretched elbow's acos leaves t4 ~3e-8 and |sin t2| ~1e-8, above the fallback's threshold), and
had answered a 1e-3 rad move from the zero posture with t3 = t5 = pi on the humanoid (objective 2.12 where q = 0
scores 0.001), and the humanoid at t1, t3, t5, t7 = 0.3, 0.2, -0.1, -0.2 without q_prev with (0.1, 0, 0, 0, 0,
0, 0.1), 41 % above the family's best.

Every answer is checked by forward kinematics and the limits; its objective against an independent scan of the
family (random splits of the group's sum, each kept only where its own forward kinematics matches the pose to
1e-9, with the 2 pi branches of the sum), or against the objective of the pose's own joints; small moves also by
their distance from q_prev (issue 8: within 10 |delta|). Both back ends."""
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from armangle_ik_ros.kinematics import ALL_CONFIGS, ArmModel, forward_kinematics, pose_error, solve, solve_batch
from armangle_ik_ros.kinematics.solver import IKStatus

PRESETS = ["iiwa14", "humanoid_sec7_3", "paper_sec7_1"]
BACKENDS = ["numba", "numpy"]
BETA, GAMMA = 0.5, 1.0
DELTA_RAD = 1e-3
OBJ_TOL = 1e-9
N_SCAN = 20000


def objective(arm, Q, q_prev=None):
    Q = np.asarray(Q, dtype=float)
    f = BETA * np.linalg.norm((Q - arm.mid_rad) / arm.half_range_rad, axis=-1)
    if q_prev is not None:
        f = f + GAMMA * np.linalg.norm((Q - q_prev) / arm.half_range_rad, axis=-1)
    return f


def check_answer(arm, T, res, lo=None, hi=None):
    lo = arm.lower_rad if lo is None else np.maximum(lo, arm.lower_rad)
    hi = arm.upper_rad if hi is None else np.minimum(hi, arm.upper_rad)
    assert res.ok, res.message
    pos, ang = pose_error(T, forward_kinematics(arm, res.q))
    assert pos <= 1e-9 and ang <= 1e-9, (pos, ang)
    assert np.all(res.q >= lo) and np.all(res.q <= hi), res.q


def family_scan(arm, q, group, lo, hi, rng, q_prev=None):
    """Least objective over N_SCAN random splits of the group sum (each 2 pi branch) of q and of its images in the
    other shoulder / wrist configurations ((t1 + pi, -t2, t3 + pi), (t5 + pi, -t6, t7 + pi)), within [lo, hi], each
    kept only where its FK matches FK(q) to 1e-9 m / rad (which also settles the axes' signs: both are tried)."""
    starts = [q]
    for ia, im, ib in ((0, 1, 2), (4, 5, 6)):
        for c in list(starts):
            f = c.copy()
            f[ia], f[im], f[ib] = math.remainder(f[ia] + math.pi, 2 * math.pi), -f[im], math.remainder(f[ib] + math.pi,
                                                                                                       2 * math.pi)
            starts.append(f)
    return min(_one_family_scan(arm, s, group, lo, hi, rng, q_prev, forward_kinematics(arm, q)) for s in starts)


def _one_family_scan(arm, q, group, lo, hi, rng, q_prev, T):
    best = np.inf
    free, last = group[:-1], group[-1]
    for sign in (1.0, -1.0):
        for k in (-1, 0, 1):
            X = np.repeat(q[None], N_SCAN, axis=0)
            X[:, free] = rng.uniform(lo[free], hi[free], size=(N_SCAN, len(free)))
            # the sum with the last joint's axis sign: x_last = sign (S - sum of the others' change) + ...
            X[:, last] = q[last] + sign * (np.sum(q[free]) - np.sum(X[:, free], axis=1)) + 2 * math.pi * k
            ok = np.all((X >= lo) & (X <= hi), axis=1)
            if not ok.any():
                continue
            X = X[ok]
            pos, ang = pose_error(T, forward_kinematics(arm, X))
            X = X[(pos <= 1e-9) & (ang <= 1e-9)]
            if len(X):
                best = min(best, float(np.min(objective(arm, X, q_prev))))
    return best


def coaxial_q(arm, rng, group):
    q = rng.uniform(arm.lower_rad, arm.upper_rad) * 0.5
    q[[1, 3, 5]] = [0.0 if 0 in group else q[1], 0.0, 0.0 if 6 in group else q[5]]
    return q


GROUPS = {"1357": [0, 2, 4, 6], "135": [0, 2, 4], "357": [2, 4, 6]}


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("name", PRESETS)
def test_a_small_move_from_the_zero_posture_stays_next_to_q_prev(name, backend):
    arm = ArmModel.preset(name)
    q0 = np.zeros(7)
    T = forward_kinematics(arm, q0)
    assert np.hypot(T[0, 3], T[1, 3]) < 1e-12  # on the base z axis
    rng = np.random.default_rng(20261225)
    fixed = [np.full(7, DELTA_RAD), np.full(7, -DELTA_RAD), DELTA_RAD * np.array([1, -1, 1, -1, 1, -1, 1.0])]
    for d in fixed + [rng.uniform(-DELTA_RAD, DELTA_RAD, 7) for _ in range(5)]:
        q_prev = q0 + d
        res = solve(arm, T, q_prev=q_prev, backend=backend)
        check_answer(arm, T, res)
        assert np.max(np.abs(res.q - q_prev)) <= 10 * np.max(np.abs(d)), (d, res.q)
        assert objective(arm, res.q, q_prev) <= objective(arm, q0, q_prev) + OBJ_TOL, (d, res.q)


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("group", list(GROUPS))
@pytest.mark.parametrize("name", PRESETS)
def test_a_coaxial_posture_gets_the_best_split_of_its_group(name, group, backend):
    arm = ArmModel.preset(name)
    rng = np.random.default_rng(hash((name, group)) % 2**32)
    for _ in range(3):
        q = coaxial_q(arm, rng, GROUPS[group])
        T = forward_kinematics(arm, q)
        res = solve(arm, T, backend=backend)
        check_answer(arm, T, res)
        scan = family_scan(arm, q, GROUPS[group], arm.lower_rad, arm.upper_rad, rng)
        assert scan < np.inf
        assert objective(arm, res.q) <= scan + OBJ_TOL, (q, res.q, objective(arm, res.q), scan)
        assert objective(arm, res.q) <= objective(arm, q) + OBJ_TOL


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("name", PRESETS)
def test_small_moves_at_a_coaxial_posture_stay_next_to_q_prev(name, backend):
    arm = ArmModel.preset(name)
    rng = np.random.default_rng(7)
    for group in GROUPS.values():
        q = coaxial_q(arm, rng, group)
        T = forward_kinematics(arm, q)
        for _ in range(3):
            d = rng.uniform(-DELTA_RAD, DELTA_RAD, 7)
            q_prev = q + d
            res = solve(arm, T, q_prev=q_prev, backend=backend)
            check_answer(arm, T, res)
            assert np.max(np.abs(res.q - q_prev)) <= 10 * np.max(np.abs(d)), (q, d, res.q)
            assert objective(arm, res.q, q_prev) <= objective(arm, q, q_prev) + OBJ_TOL


@pytest.mark.parametrize("backend", BACKENDS)
def test_a_window_in_the_way_of_the_best_split(backend):
    """The family's unconstrained best puts t3 near 0.05 on the humanoid; a window [-0.2, 0.01] on t3 moves it (the
    pair sweeps of coaxial.best_split): the answer is still the best of the family within the window."""
    arm = ArmModel.preset("humanoid_sec7_3")
    q = np.array([0.3, 0.0, -0.1, 0.0, -0.1, 0.0, 0.2])
    T = forward_kinematics(arm, q)
    lo = arm.lower_rad.copy()
    hi = arm.upper_rad.copy()
    lo[2], hi[2] = -0.2, 0.01
    res = solve(arm, T, lower_rad=lo, upper_rad=hi, backend=backend)
    check_answer(arm, T, res, lo, hi)
    scan = family_scan(arm, q, GROUPS["1357"], lo, hi, np.random.default_rng(3))
    assert objective(arm, res.q) <= scan + OBJ_TOL, (res.q, objective(arm, res.q), scan)
    assert abs(res.q[2] - 0.01) <= 1e-9  # the window binds


@pytest.mark.parametrize("backend", BACKENDS)
def test_solve_batch_answers_coaxial_postures_as_solve_does(backend):
    arm = ArmModel.preset("humanoid_sec7_3")
    rng = np.random.default_rng(11)
    Q0 = np.array([coaxial_q(arm, rng, g) for g in GROUPS.values() for _ in range(2)] + [np.zeros(7)])
    Ts = forward_kinematics(arm, Q0)
    q_prev = Q0 + DELTA_RAD
    for qp in (None, q_prev):
        Q, ok = solve_batch(arm, Ts, q_prev=qp, backend=backend)
        assert ok.all()
        for i in range(len(Ts)):
            res = solve(arm, Ts[i], q_prev=None if qp is None else qp[i], backend=backend)
            np.testing.assert_allclose(Q[i], res.q, atol=1e-9)


@pytest.mark.parametrize("backend", BACKENDS)
def test_a_requested_configuration_is_kept_at_a_coaxial_posture(backend):
    """t4 = 0 belongs to both elbow branches (t6 = 0 to both wrist ones): every requested configuration with lambda2 =
    +1 is answered (with t4 = 0, t6 = 0), never with another lambda2 where t2 is not 0. (1, 1, 1) and (1, -1, -1)
    had come back JOINT_LIMITS: the closed form's slice of the stretched elbow has no arc there.)"""
    arm = ArmModel.preset("iiwa14")
    q = np.array([0.3, 0.4, -0.2, 0.0, -0.1, 0.0, 0.2])  # group 3, 5, 7 (t4 = t6 = 0), t2 = 0.4
    T = forward_kinematics(arm, q)
    for cfg in ((1, 1, 1), (1, 1, -1), (1, -1, 1), (1, -1, -1)):
        res = solve(arm, T, config=cfg, backend=backend)
        check_answer(arm, T, res)
        assert res.config == cfg
        assert res.q[1] > 0.0  # lambda2 = +1 kept
        assert res.q[3] * cfg[1] >= 0.0 and res.q[5] * cfg[2] >= 0.0


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(name=st.sampled_from(PRESETS), group=st.sampled_from(list(GROUPS)), backend=st.sampled_from(BACKENDS),
       u=st.lists(st.floats(-0.9, 0.9), min_size=7, max_size=7), with_prev=st.booleans(),
       d=st.lists(st.floats(-DELTA_RAD, DELTA_RAD), min_size=7, max_size=7))
# a random draw: Gauss-Newton from q_prev (t2 across 0 beside the 3-5-7 group, a joint on a limit) ended at t4 ~5e-6,
# off the group, 3e-5 worse than the pose's own joints, and ran before the split, which then saw no group
@example(name="paper_sec7_1", group="357", backend="numba", u=[0.0, 7.203366935720629e-4, 0.00390625, 0.0,
         1.911704531429284e-4, 0.0, 0.0], with_prev=True, d=[0.0, -9.96870888152619e-4, 0.0, 0.0, 0.0, 0.0,
                                                             -6.234574137916036e-4])
# an explore draw: q_prev 9.4e-10 off the four-joint group's plane; the split's line search expanded its norms as
# quadratics, which resolve a norm to ~1e-8 next to its zero: a split 1.5e-8 rad off, 6e-9 worse than q
@example(name="iiwa14", group="1357", backend="numba", u=[0.5, 0.0, 0.0, 0.0, 0.5, 0.0, 0.0], with_prev=True,
         d=[0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 9.381237085131975e-10])
def test_property_coaxial_answers_are_solutions_no_worse_than_the_pose_own_joints(name, group, backend, u, with_prev,
                                                                                   d):
    arm = ArmModel.preset(name)
    q = arm.mid_rad + np.array(u) * arm.half_range_rad
    q[[1, 3, 5]] = [0.0 if 0 in GROUPS[group] else q[1], 0.0, 0.0 if 6 in GROUPS[group] else q[5]]
    q = np.clip(q, arm.lower_rad, arm.upper_rad)
    T = forward_kinematics(arm, q)
    q_prev = np.clip(q + np.array(d), arm.lower_rad, arm.upper_rad) if with_prev else None
    res = solve(arm, T, q_prev=q_prev, backend=backend)
    check_answer(arm, T, res)
    assert objective(arm, res.q, q_prev) <= objective(arm, q, q_prev) + OBJ_TOL
    if with_prev:
        assert np.max(np.abs(res.q - q_prev)) <= 10 * max(float(np.max(np.abs(q_prev - q))), 1e-9) + 1e-9


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("name", PRESETS)
def test_every_requested_configuration_is_answered_at_the_four_joint_group(name, backend):
    """With t2 = t4 = t6 = 0 every configuration holds the pose's solutions (paper_sec7_1 had answered all eight
    JOINT_LIMITS, and unrequested reported one that came back JOINT_LIMITS when requested)."""
    arm = ArmModel.preset(name)
    q = np.array([0.3, 0.0, -0.2, 0.0, -0.1, 0.0, 0.2])
    T = forward_kinematics(arm, q)
    free = solve(arm, T, backend=backend)
    check_answer(arm, T, free)
    again = solve(arm, T, config=free.config, backend=backend)
    check_answer(arm, T, again)
    assert free.domain is not None and len(free.domain.intervals) > 0
    for cfg in ALL_CONFIGS:
        cfg = tuple(int(c) for c in cfg)
        res = solve(arm, T, config=cfg, backend=backend)
        check_answer(arm, T, res)
        assert res.config == cfg
        assert objective(arm, res.q) <= objective(arm, q) + OBJ_TOL


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("name, q, j", [
    ("iiwa14", [0.28155, 0.0, -2.68724, 0.0, -1.95648, -1.27913, 2.82313], 2),
    ("humanoid_sec7_3", [0.3, 0.0, 0.2, 0.0, -0.1, 0.0, -0.2], 2),
    ("humanoid_sec7_3", [0.3, 0.0, 0.2, 0.0, -0.1, 0.0, -0.2], 4),
])
def test_a_narrow_window_around_a_coaxial_solution_is_solved(name, q, j, backend):
    """A +-0.01 rad window on one of the group's joints around a solution q: solved (it had come back JOINT_LIMITS:
    the closed form's slice has no arc inside), within the windows, and no worse than q."""
    arm = ArmModel.preset(name)
    q = np.array(q)
    T = forward_kinematics(arm, q)
    lo, hi = arm.lower_rad.copy(), arm.upper_rad.copy()
    lo[j], hi[j] = q[j] - 0.01, q[j] + 0.01
    res = solve(arm, T, lower_rad=lo, upper_rad=hi, backend=backend)
    check_answer(arm, T, res, lo, hi)
    assert objective(arm, res.q) <= objective(arm, q) + OBJ_TOL


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("name, q, q_prev, ref", [
    # the best split lies on another 2 pi branch of the sum than the search's answer, with limits binding there
    ("humanoid_sec7_3", [0.1, 0, -0.8, 0, -0.7, 0, 0.4], [-3.1, 0, 3.1, 0, -3.1, 0, -3.1],
     [-math.pi, 0, math.pi - 1.0, 0, -math.pi, 0, -math.pi]),
])
def test_the_best_branch_of_the_sum_is_found_where_limits_bind(name, q, q_prev, ref, backend):
    arm = ArmModel.preset(name)
    q, q_prev, ref = np.array(q), np.array(q_prev), np.array(ref)
    T = forward_kinematics(arm, q)
    pos, ang = pose_error(T, forward_kinematics(arm, ref))
    assert pos <= 1e-9 and ang <= 1e-9  # ref is a solution (the same signed sum, mod 2 pi)
    res = solve(arm, T, q_prev=q_prev, backend=backend)
    check_answer(arm, T, res)
    assert objective(arm, res.q, q_prev) <= objective(arm, ref, q_prev) + OBJ_TOL


def test_solve_batch_keeps_q_prev_stage_at_a_coaxial_posture():
    """solve_batch took the stage from the unsnapped answer's ~1e-8 t4 and flipped the wrist away from q_prev's
    (t6 -0.869 -> +0.869) where solve() kept it."""
    arm = ArmModel.preset("iiwa14")
    q = np.array([0.5864914987720536, 0, -0.9192262906916555, 0, 0.08806703891376681, 0.8689595323666671,
                  1.1754372245363884])
    q_prev = np.array([-2.4702515998537247, -0.3629874255989143, -0.04870254132685492, 0.048122894639312186,
                       -2.198382475668778, -0.6127333513354245, 1.7452173413698011])
    T = forward_kinematics(arm, q)
    res = solve(arm, T, q_prev=q_prev)
    Q, ok = solve_batch(arm, T[None], q_prev=q_prev[None])
    assert ok[0] and res.ok
    np.testing.assert_allclose(Q[0], res.q, atol=1e-9)
    assert res.q[5] < 0.0


@pytest.mark.parametrize("backend", BACKENDS)
def test_solve_batch_answers_a_requested_configuration_at_a_coaxial_posture_as_solve_does(backend):
    arm = ArmModel.preset("iiwa14")
    q = np.array([0.3, 0.4, -0.2, 0.0, -0.1, 0.0, 0.2])
    T = forward_kinematics(arm, q)
    for cfg in ((1, 1, 1), (1, -1, -1)):
        Q, ok, status = solve_batch(arm, T[None], config=cfg, return_status=True, backend=backend)
        res = solve(arm, T, config=cfg, backend=backend)
        assert ok[0] and res.ok and status[0] == IKStatus.SINGULAR
        np.testing.assert_allclose(Q[0], res.q, atol=1e-9)
