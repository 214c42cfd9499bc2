"""Narrowed joint windows (lower_rad / upper_rad, e.g. velocity windows) next to theta2 = 0 / theta6 = 0, on both
back ends: the feasible arc is then ~1e-6 .. 1e-11 rad of psi wide, its end is where the optimum sits, joints 1, 3
(5, 7) swing at ~1 / |sin t| per rad of psi there, and the plain closed form the search scores is off by ~1e-16 /
|sin t|. Every answer is checked by forward kinematics and the window; its objective against a dense scan of the
same objective in the back end's own arithmetic (scan_points: a full-circle grid, each arc's interior and the first
doubles at its ends)."""
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, Phase, given, settings
from hypothesis import strategies as st

from armangle_ik_ros.kinematics import (
    ALL_CONFIGS,
    ArmModel,
    _fast,
    feasible_arm_angles,
    forward_kinematics,
    joints_at,
    pose_error,
    solve,
    solve_batch,
)

PRESETS = ["iiwa14", "humanoid_sec7_3", "paper_sec7_1"]
ARMS = {name: ArmModel.preset(name) for name in PRESETS}
BETA = 0.5
OBJ_TOL = 1e-9
LIMIT_TOL_RAD = 1e-12


def objective(arm, Q):
    return BETA * np.linalg.norm((Q - arm.mid_rad) / arm.half_range_rad, axis=-1)


_KERNEL_JOINTS = []


def _kernel_joints():
    """A compiled loop of the kernel's own closed form (precise, as its answers are scored) over many psi."""
    if not _KERNEL_JOINTS:
        from numba import njit

        @njit(cache=False)
        def joints_many(K, t4, l2, l6, psi, out):
            q = np.empty(7)
            for i in range(psi.shape[0]):
                _fast.joints_one(K, t4, l2, l6, psi[i], True, q)
                for j in range(7):
                    out[i, j] = q[j]

        _KERNEL_JOINTS.append(joints_many)
    return _KERNEL_JOINTS[0]


def scan_points(arm, T, lo, hi, cfg, backend):
    """(psi, joints) of a dense scan of one configuration in the back end's own arithmetic: a full-circle grid,
    each feasible arc's interior and the first 40 doubles at its ends. The two back ends' coefficients differ
    in the last bits, and next to t2 = 0 / t6 = 0 one double of psi moves joints 1, 3 (5, 7) by ~1e-6 rad: each
    back end is held to the optimum of the objective it evaluates (its arcs and joints, not the other's)."""
    if backend == "numpy":
        arcs = feasible_arm_angles(arm, T, cfg, lower_rad=lo, upper_rad=hi).arcs
    else:
        K = np.empty((14, 3))
        t4 = _fast.coefficients_one(np.ascontiguousarray(T), *arm.geometry_m, float(cfg[1]), K)
        a_lo, a_hi = np.empty(_fast.ARC_CAP), np.empty(_fast.ARC_CAP)
        n = _fast.domain_arcs(K, t4, float(cfg[0]), float(cfg[2]), np.array(lo, dtype=float),
                              np.array(hi, dtype=float), a_lo, a_hi)
        arcs = list(zip(a_lo[:n].tolist(), a_hi[:n].tolist(), strict=True))
    psi = [np.linspace(-math.pi, math.pi, 20001)]
    for a, b in arcs:
        psi.append(np.linspace(a, b, 2001))
        for end, toward in ((a, b), (b, a)):  # the first 40 doubles from each end
            x, xs = end, []
            for _ in range(40):
                xs.append(x)
                x = np.nextafter(x, toward)
            psi.append(np.array(xs))
    psi = np.concatenate(psi)
    if backend == "numpy":
        return psi, joints_at(arm, T, psi, cfg)
    Q = np.empty((len(psi), 7))
    _kernel_joints()(K, t4, float(cfg[0]), float(cfg[2]), psi, Q)
    return psi, Q


def window_scan(arm, T, lo, hi, backend="numpy") -> float:
    """Minimum objective over a dense independent scan within the window [lo, hi], all 8 configurations, of
    the joints that forward kinematics verifies (scan_points)."""
    best = np.inf
    for cfg in (tuple(int(c) for c in row) for row in ALL_CONFIGS):
        _, Q = scan_points(arm, T, lo, hi, cfg, backend)
        ok = np.all((Q >= lo - LIMIT_TOL_RAD) & (Q <= hi + LIMIT_TOL_RAD), axis=1)
        if ok.any():
            good = np.nonzero(ok)[0]
            pos, ang = pose_error(T, forward_kinematics(arm, Q[good]))
            good = good[(pos <= 1e-9) & (ang <= 1e-9)]
            if len(good):
                best = min(best, float(objective(arm, Q[good]).min()))
    return best


def check_window_answer(arm, T, lo, hi, backend):
    r = solve(arm, T, lower_rad=lo, upper_rad=hi, backend=backend)
    assert r.ok, (r.status, r.message)
    pos, ang = pose_error(T, forward_kinematics(arm, r.q))
    assert pos <= 1e-9 and ang <= 1e-9, (pos, ang)
    assert np.all(r.q >= lo) and np.all(r.q <= hi), (r.q - lo, hi - r.q)
    f = float(objective(arm, r.q))
    f_scan = window_scan(arm, T, lo, hi, backend)
    assert f <= f_scan + OBJ_TOL, (f, f_scan, f - f_scan)
    return r


@pytest.mark.parametrize("name, q0", [
    # t6 = -1e-7, window q +- 0.01: a single arc 6.3e-7 rad wide whose ends put joints 5 and 7 on the window; the
    # plain form (search) had the end inside, the precise one 2e-10 rad outside (false "numerical failure")
    ("iiwa14", [-0.18320433945392267, -1.1660977732683138, -1.653984255296534, -0.19328042933885348,
                1.6058549150587123, -1e-07, -0.7890262329084372]),
    ("iiwa14", [-1.7746410274063693, 1e-07, 1.8970916020956556, 1.813203149549833, -2.004457942961353,
                1.3488540889779155, 1.6850661874503192]),
])
def test_narrow_window_next_to_theta2_or_theta6_0_is_solved(name, q0, backend):
    arm = ARMS[name]
    q0 = np.array(q0)
    T = forward_kinematics(arm, q0)
    check_window_answer(arm, T, q0 - 0.01, q0 + 0.01, backend)


def test_narrow_window_optimum_at_an_arc_end_next_to_theta2_0(backend):
    # t2 = 1e-10, t6 = 1e-9, window q +- 0.01: the arc is 9.1e-12 rad wide and one double of psi moves joint 1 by
    # 9e-7 rad (the objective by 6.6e-8); the answer was 1 (numpy) or 6 (kernel) doubles inside the end, 6.6e-8 and
    # 3.1e-7 above the scan
    arm = ARMS["iiwa14"]
    q0 = np.array([0.7553257106094877, 1e-10, 1.8575424124775664, -1.8474639798221157, -2.101452288077473, 1e-09,
                   1.3877891411130987])
    T = forward_kinematics(arm, q0)
    r = check_window_answer(arm, T, q0 - 0.01, q0 + 0.01, backend)
    # joint 1 binds at its window: the answer reaches it (between two doubles of psi, by the split of t1 + t3)
    assert abs(r.q[0] - (q0[0] + 0.01)) <= 1e-9


# Pinches: windows q +- 0.01 (within the arm's limits) with an edge at some of q's own joints, so that two joints
# reach their window edges from opposite sides at q's arm angle, the only feasible one (q solves the pose).
# Next to t2 = 0 / t6 = 0 (or at a stretched elbow) the two roots come out ~1e-12 rad apart in either order and
# the narrow piece between them, judged at its midpoint, was outside: false JOINT_LIMITS, "no feasible arm angle"
# (both back ends), or an arc the plain closed form scores outside at both ends, "no candidate passed the
# forward-kinematics check" (kernel). ~2 % of such windows next to t = 0, ~0.2 % elsewhere.
PINCHED_WINDOWS = [
    ("iiwa14", [-0.36034553037836226, 0.005568732292927863, 2.7049546153046578, 0.9041966724093213,
                1.6880251403536386, 0.9948165688319275, -2.6693480865435473], {0: "hi", 1: "lo", 3: "hi"}),
    ("iiwa14", [-0.6818207957764031, 0.0001308882165592865, -1.7923629354875188, 0.1924049496628264,
                2.154246961957049, -0.8896466320318392, -0.823946426704877], {1: "lo", 4: "hi", 6: "hi"}),
    ("humanoid_sec7_3", [1.2969131607136353, 0.6025849746356502, -0.9962084829688087, 2.0114668214672644,
                         0.07913765824249097, 0.00019953291401301023, -1.1571170001216884], {1: "hi", 6: "hi"}),
    ("paper_sec7_1", [-0.40259647763488937, 0.3157745691922096, -0.9024999099713136, 2.1581950233286626,
                      1.8900173299894538, 0.00013733692416162917, -1.9401855649334996], {2: "hi", 6: "hi"}),
    ("paper_sec7_1", [-1.2108712710402814, -0.6795832923673139, 0.3560263773250014, 0.3463638157620067,
                      -0.22489049576373876, 0.0023334601143182748, 0.7476595274883957], {4: "hi", 5: "hi"}),
    # no joint next to 0 but a stretched elbow (t4 = -0.018 on its window's edge)
    ("iiwa14", [2.8974722200623164, -0.03961324823681833, 1.702462424426339, -0.01760876296418523,
                -0.19248700161413757, -1.721608474325344, -1.3790704626674302], {0: "lo", 2: "hi", 3: "hi"}),
]


def pinched_window(arm, q0, edges, w=0.01):
    lo, hi = np.maximum(q0 - w, arm.lower_rad), np.minimum(q0 + w, arm.upper_rad)
    for j, side in edges.items():
        (lo if side == "lo" else hi)[j] = q0[j]
    return lo, hi


@pytest.mark.parametrize("name, q0, edges", PINCHED_WINDOWS)
def test_a_pinched_window_is_solved(name, q0, edges, backend):
    arm = ARMS[name]
    q0 = np.array(q0)
    T = forward_kinematics(arm, q0)
    lo, hi = pinched_window(arm, q0, edges)
    r = check_window_answer(arm, T, lo, hi, backend)
    # the pinch point is the only feasible arm angle of q's configuration: the domain has it (an isolated arc)
    dom = feasible_arm_angles(arm, T, r.config, lower_rad=lo, upper_rad=hi)
    assert dom.arcs, dom


@st.composite
def pinched_window_case(draw):
    name = draw(st.sampled_from(PRESETS))
    arm = ARMS[name]
    u = np.array([draw(st.floats(0.02, 0.98)) for _ in range(7)])
    q = arm.lower_rad + u * (arm.upper_rad - arm.lower_rad)
    j = draw(st.sampled_from([1, 5]))
    q[j] = draw(st.sampled_from([1e-4, 3e-4, 1e-3, 3e-3, 1e-2, 3e-2])) * draw(st.sampled_from([-1.0, 1.0]))
    other = 6 - j if j == 1 else 1
    q[other] = math.copysign(max(abs(q[other]), 0.05), q[other])
    q[3] = math.copysign(max(abs(q[3]), 0.2), q[3])
    # Not both joints of the pair next to the small t (1 and 3, or 5 and 7) on an edge: the closed form splits
    # their well-conditioned sum with ~1e-16 / (|sin t| |sin t4|) of rounding, and two edges can then be farther
    # apart than LIMIT_TOL_RAD in every double of psi (a limit of the arithmetic, docs/design.md)
    pair = (0, 2) if j == 1 else (4, 6)
    joints = draw(st.lists(st.sampled_from(range(7)), min_size=2, max_size=3, unique=True)
                  .filter(lambda js: not set(pair) <= set(js)))
    edges = {k: draw(st.sampled_from(["lo", "hi"])) for k in joints}
    return name, q, edges


@settings(max_examples=80, deadline=None, derandomize=True, phases=[Phase.explicit, Phase.generate],
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(case=pinched_window_case())
def test_pinched_windows_next_to_theta2_or_theta6_0_are_solved(case, backend):
    name, q0, edges = case
    arm = ARMS[name]
    T = forward_kinematics(arm, q0)
    lo, hi = pinched_window(arm, q0, edges)
    check_window_answer(arm, T, lo, hi, backend)


@st.composite
def near_singular_window(draw):
    name = draw(st.sampled_from(PRESETS))
    arm = ARMS[name]
    # (inside the limits: a joint exactly on two limits is reachable at one arm angle only, another matter)
    u = np.array([draw(st.floats(0.02, 0.98)) for _ in range(7)])
    q = arm.lower_rad + u * (arm.upper_rad - arm.lower_rad)
    j = draw(st.sampled_from([1, 5]))
    q[j] = draw(st.sampled_from([0.0, 1e-11, 1e-10, 1e-9, 1e-8, 1e-7])) * draw(st.sampled_from([-1.0, 1.0]))
    other = 6 - j if j == 1 else 1
    q[other] = math.copysign(max(abs(q[other]), 0.05), q[other])  # one joint near 0 at a time
    # not a stretched elbow (t4 = 0 exactly with t6 = 1e-7 came back JOINT_LIMITS: acos rounding, docs/design.md)
    q[3] = math.copysign(max(abs(q[3]), 1e-2), q[3])
    w = draw(st.sampled_from([0.01, 0.05]))
    return name, q, w


@settings(max_examples=40, deadline=None, derandomize=True, phases=[Phase.explicit, Phase.generate],
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(case=near_singular_window())
def test_narrow_windows_next_to_theta2_or_theta6_0_are_solved_optimally(case, backend):
    name, q0, w = case
    arm = ARMS[name]
    T = forward_kinematics(arm, q0)
    lo, hi = np.maximum(q0 - w, arm.lower_rad), np.minimum(q0 + w, arm.upper_rad)
    check_window_answer(arm, T, lo, hi, backend)


def test_solve_batch_equals_solve_next_to_theta2_0(backend):
    # (solve_batch has no windows: the arm's own limits, with joints near them and t2 / t6 near 0)
    arm = ARMS["iiwa14"]
    rng = np.random.default_rng(7)
    Q0 = rng.uniform(arm.lower_rad, arm.upper_rad, size=(24, 7))
    Q0[:12, 1] = 10.0 ** -rng.integers(7, 12, 12)
    Q0[12:, 5] = -(10.0 ** -rng.integers(7, 12, 12))
    Q0[::3, 0] = arm.upper_rad[0] - 1e-9
    Ts = forward_kinematics(arm, Q0)
    Q, ok = solve_batch(arm, Ts, backend=backend)
    for i in range(len(Ts)):
        r = solve(arm, Ts[i], backend=backend)
        assert ok[i] == r.ok
        if r.ok:
            np.testing.assert_allclose(Q[i], r.q, rtol=0.0, atol=1e-12)
