"""Solver core: every answer checked by forward kinematics and the joint limits, every domain by a dense
scan of psi. Every test that solves runs on both back ends (the `backend` fixture of conftest.py)."""
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, example, given, settings
from hypothesis import strategies as st

from armangle_ik_ros.kinematics import (
    ALL_CONFIGS,
    ArmModel,
    IKStatus,
    _fast,
    config_of,
    feasible_arm_angles,
    forward_kinematics,
    joints_at,
    pose_error,
    solve,
    solve_all,
    solve_batch,
)
from armangle_ik_ros.kinematics import intervals as iv
from armangle_ik_ros.kinematics import solver as solver_module
from armangle_ik_ros.kinematics.rotations import rpy_to_matrix
from armangle_ik_ros.paper_targets import eq54_circle, sec7_1_pose

PRESETS = ["paper_sec7_1", "iiwa14", "humanoid_sec7_3"]
POS_TOL_M = 1e-10
ROT_TOL_RAD = 1e-10
SCAN_STEP_RAD = 2 * math.pi / 3600


def arm_of(name):
    return ArmModel.preset(name)


def assert_solution(arm, T, q):
    pos, ang = pose_error(T, forward_kinematics(arm, q))
    assert np.all(pos <= POS_TOL_M), pos.max()
    assert np.all(ang <= ROT_TOL_RAD), ang.max()
    assert np.all(q >= arm.lower_rad) and np.all(q <= arm.upper_rad)


def random_q(arm, n, seed):
    return np.random.default_rng(seed).uniform(arm.lower_rad, arm.upper_rad, size=(n, 7))


# ---- reachable by construction -----------------------------------------------------------------------

@pytest.mark.parametrize("name", PRESETS)
def test_batch_solves_every_reachable_pose(name, backend):
    arm = arm_of(name)
    Ts = forward_kinematics(arm, random_q(arm, 2000, seed=11))
    Q, ok = solve_batch(arm, Ts, backend=backend)
    assert ok.all(), f"{(~ok).sum()} of 2000 reachable poses unsolved"
    assert_solution(arm, Ts, Q)


@pytest.mark.parametrize("name", PRESETS)
def test_single_pose_solve_matches_batch_and_fk(name, backend):
    arm = arm_of(name)
    Ts = forward_kinematics(arm, random_q(arm, 150, seed=12))
    Q, ok = solve_batch(arm, Ts, backend=backend)
    for T, qb in zip(Ts, Q, strict=True):
        res = solve(arm, T, backend=backend)
        assert res.ok and res.status == IKStatus.OK, res
        assert_solution(arm, T, res.q)
        assert config_of(res.q) == res.config
        assert res.domain.contains(res.psi, tol_rad=1e-9)
        np.testing.assert_allclose(res.q, qb, atol=1e-9)


def test_joints_at_reproduces_the_pose_for_every_arm_angle():
    arm = arm_of("iiwa14")
    psi = np.linspace(-math.pi, math.pi, 361)
    for q in random_q(arm, 50, seed=13):
        T = forward_kinematics(arm, q)
        for cfg in ALL_CONFIGS:
            Q = joints_at(arm, T, psi, cfg)
            pos, ang = pose_error(T[None], forward_kinematics(arm, Q))
            assert pos.max() <= POS_TOL_M and ang.max() <= ROT_TOL_RAD
            # eq. 3: the configuration is what the branches say (theta = 0 counts as +1)
            lam = np.where(Q[:, [1, 3, 5]] >= 0, 1, -1)
            assert np.all((lam == cfg) | (np.abs(Q[:, [1, 3, 5]]) < 1e-12))


def test_original_joints_lie_on_the_arm_angle_family(backend):
    arm = arm_of("paper_sec7_1")
    for q in random_q(arm, 100, seed=14):
        T = forward_kinematics(arm, q)
        res = solve(arm, T, q_prev=q, gamma=100.0, backend=backend)  # minimum change towards q: should find q itself
        assert res.ok
        assert res.config == config_of(q)
        np.testing.assert_allclose(res.q, q, atol=1e-6)


# ---- domains against a dense scan ---------------------------------------------------------------------

def scan_mask(arm, T, cfg, psi, lower=None, upper=None):
    lo = arm.lower_rad if lower is None else lower
    hi = arm.upper_rad if upper is None else upper
    Q = joints_at(arm, T, psi, cfg)
    return np.all((Q >= lo) & (Q <= hi), axis=1), Q


def assert_domain_matches_scan(dom_intervals, scan_ok, psi, seams=()):
    """The domain and the scan agree except within one scan step of an interval end, or of a seam: at a
    touching point (t2 or t6 = 0 at an isolated arm angle) the scan's joints_at takes the fallback split
    t3 = 0 (t5 = 0), one of the many splits that solve the pose, while the domain holds the point feasible
    when its neighbours are (their one-sided limits are feasible splits)."""
    in_dom = iv.contains_array(dom_intervals, psi)
    bad = np.nonzero(in_dom != scan_ok)[0]
    if len(bad) == 0:
        return
    edges = [e for lo, hi in dom_intervals for e in (lo, hi) if abs(abs(e) - math.pi) > 1e-12] + list(seams)
    # +-pi is an edge too where the set ends there (inside on one side of the circle's cut only), not just
    # where the intervals were split at the cut
    near_cut = iv.contains_array(dom_intervals, np.array([-math.pi + 1e-9, math.pi - 1e-9]))
    if near_cut[0] != near_cut[1]:
        edges.append(math.pi)
    edges = np.array(edges)
    assert len(edges) > 0, f"domain {dom_intervals} disagrees with the scan at {psi[bad][:5]}"
    gap = np.abs(psi[bad][:, None] - edges[None, :])
    dist = np.min(np.minimum(gap, 2.0 * math.pi - gap), axis=1)  # on the circle: a seam at -pi is at +pi
    assert np.all(dist <= SCAN_STEP_RAD), (dom_intervals, psi[bad][dist > SCAN_STEP_RAD][:5])


@pytest.mark.parametrize("name", PRESETS)
def test_domains_match_dense_scan_on_1000_poses_x_8_configs(name):
    arm = arm_of(name)
    rng = np.random.default_rng(21)
    # Half reachable-in-limits, half from the whole joint circle (varied, often empty, domains).
    q = np.concatenate([random_q(arm, 500, seed=22), rng.uniform(-math.pi, math.pi, size=(500, 7))])
    Ts = forward_kinematics(arm, q)
    psi = np.linspace(-math.pi, math.pi, 3601)
    n_multi = n_empty = 0
    for T in Ts:
        for cfg in ALL_CONFIGS:
            dom = feasible_arm_angles(arm, T, cfg)
            ok, Q = scan_mask(arm, T, cfg, psi)
            assert_domain_matches_scan(dom.intervals, ok, psi, dom.seams)
            for j in range(7):
                okj = (Q[:, j] >= arm.lower_rad[j]) & (Q[:, j] <= arm.upper_rad[j])
                assert_domain_matches_scan(dom.per_joint[j], okj, psi)
            n_multi += len(dom.arcs) >= 2
            n_empty += dom.empty
    assert n_empty > 0
    if name == "paper_sec7_1":
        assert n_multi > 0, "the narrow Table 5 limits should produce disconnected domains"


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(q=st.lists(st.floats(-math.pi, math.pi), min_size=7, max_size=7),
       cfg=st.sampled_from([tuple(int(c) for c in cfg) for cfg in ALL_CONFIGS]),
       name=st.sampled_from(PRESETS))
@example(q=[0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0], cfg=(1, 1, 1), name="iiwa14")  # t2 = t6 = 0 at psi = 0
# isolated feasible arm angles (t2 = t6 = 0, only a split of the sums within the limits): random draws found
@example(q=[1.15625, 0.0, -1.5, 1.15625, 1.5, 0.0, math.pi], cfg=(-1, 1, -1), name="paper_sec7_1")
@example(q=[math.pi, 0.0, -1.909131425699915, 1.15625, math.pi, 0.0, 1.5], cfg=(-1, 1, 1), name="paper_sec7_1")
@example(q=[1.1099074500503239, 0.0, 1.5, -1.5, 1.5, 0.0, math.pi], cfg=(-1, 1, 1), name="paper_sec7_1")
def test_domain_matches_scan_property(q, cfg, name):
    arm = arm_of(name)
    T = forward_kinematics(arm, np.array(q))
    psi = np.linspace(-math.pi, math.pi, 3601)
    ok, _ = scan_mask(arm, T, cfg, psi)
    dom = feasible_arm_angles(arm, T, cfg)
    assert_domain_matches_scan(dom.intervals, ok, psi, dom.seams)


# (q, configuration, whether the fallback's own split t3 = 0, t5 = 0 is within the limits there)
ISOLATED_CASES = {
    "fallback-split-inside": ([1.15625, 0.0, -1.5, 1.15625, 1.5, 0.0, math.pi], (-1, 1, -1), True),
    "only-other-splits": ([0.6017610895055834, 0.0, 1.0218332427833057, 1.532608562836729, 0.8880342965320205, 0.0,
                           -1.5285041854544437], (1, 1, -1), False),
}


def best_split_objective(arm, Qx):
    """Without q_prev the objective is beta ||x||: at a point where only t1 + t3 and t5 + t7 are defined,
    per pair the least x_a^2 + x_b^2 with t_a + t_b = the pair's sum, from a dense scan of t_a over its
    limits. Returns beta ||x|| at the best splits."""
    xsq = ((Qx - arm.mid_rad) / arm.half_range_rad) ** 2
    best_sq = xsq[1] + xsq[3] + xsq[5]
    for ia, ib in ((0, 2), (4, 6)):
        ta = np.linspace(arm.lower_rad[ia], arm.upper_rad[ia], 200001)
        total = Qx[ia] + Qx[ib]
        tb = np.concatenate([total + 2.0 * math.pi * k - ta for k in (-1, 0, 1)])
        ta3 = np.tile(ta, 3)
        good = (tb >= arm.lower_rad[ib]) & (tb <= arm.upper_rad[ib])
        assert good.any()
        pair_sq = (((ta3 - arm.mid_rad[ia]) / arm.half_range_rad[ia]) ** 2
                   + ((tb - arm.mid_rad[ib]) / arm.half_range_rad[ib]) ** 2)
        best_sq += float(np.min(pair_sq[good]))
    return 0.5 * math.sqrt(best_sq)


@pytest.mark.parametrize("search", ["global", "interval"])
@pytest.mark.parametrize("case", sorted(ISOLATED_CASES))
def test_an_isolated_singular_arm_angle_is_feasible(case, search, backend):
    """paper_sec7_1, T = FK(q) with t2 = t6 = 0 and q beyond a limit: at the singular arm angle only t1 + t3
    and t5 + t7 are defined and some split of each is within the limits, while on both sides of it t1 or t7
    is out of its limits. The domain is that one arm angle, and solve() returns the best split there (it
    once said JOINT_LIMITS; the kernel's Algorithm 1 too, where the fallback's own split is outside)."""
    arm = arm_of("paper_sec7_1")
    q, cfg, fallback_inside = ISOLATED_CASES[case]
    T = forward_kinematics(arm, np.array(q))
    dom = feasible_arm_angles(arm, T, cfg)
    assert len(dom.intervals) == 1 and dom.intervals[0][0] == dom.intervals[0][1]
    x = dom.intervals[0][0]
    assert dom.arcs == [(x, x)] and dom.contains(x)
    # the scan: nothing feasible around x; at x itself joints_at takes the split t3 = t5 = 0
    psi = x + np.concatenate([-np.geomspace(1e-2, 1e-9, 400), np.geomspace(1e-9, 1e-2, 400)])
    ok, _ = scan_mask(arm, T, cfg, psi)
    assert not ok.any()
    ok_x, Qx = scan_mask(arm, T, cfg, np.array([x]))
    Qx = Qx[0]
    assert abs(Qx[1]) < 1e-12 and abs(Qx[5]) < 1e-12
    assert bool(ok_x[0]) == fallback_inside  # (the case tests what its name says)
    for kwargs in ({}, {"config": cfg}):
        res = solve(arm, T, backend=backend, search=search, **kwargs)
        assert res.ok and res.status == IKStatus.SINGULAR, res
        assert_solution(arm, T, res.q)
        f_res = 0.5 * float(np.linalg.norm((res.q - arm.mid_rad) / arm.half_range_rad))
        assert f_res <= best_split_objective(arm, Qx) + 1e-9


# q with two joints exactly on their limits that leave their own configuration one arm angle: on one side of it
# the first joint is beyond its limit, on the other side the second (random draws found them, ~1 in 60 iiwa14 q
# with one to three joints on a limit)
PINCHED_CASES = [
    ("iiwa14", [-1.2160053323679232, -2.0943951023931953, 0.5640068410698844, -0.17622129232130512,
                0.4347047863724067, -2.0943951023931953, -0.4779725566915687]),
    ("iiwa14", [2.016897546952708, 2.0943951023931953, 0.06461594117549074, 2.0943951023931953,
                -2.089272697752236, -2.0943951023931953, 1.119635994942569]),
    ("iiwa14", [-1.1025587920142874, -2.0943951023931953, -2.9670597283903604, 0.6785854738761516,
                -1.6512939475697823, -2.0943951023931953, -1.3998346147820773]),
]


@pytest.mark.parametrize("search", ["global", "interval"])
@pytest.mark.parametrize("name, q", PINCHED_CASES)
def test_a_single_arm_angle_between_two_limits_is_feasible(name, q, search, backend):
    """T = FK(q), q within the limits with two joints on a limit: q's configuration is feasible at q's arm
    angle alone (its two limit roots are ~1e-15 apart, a zero-width piece of the partition, which once took its
    infeasible neighbours' verdict: JOINT_LIMITS 'no feasible arm angle'). The domain holds that arm angle,
    a scan on both sides of it finds nothing, and solve() returns q with q_prev = q, and a valid answer
    without."""
    arm = arm_of(name)
    q = np.array(q)
    T = forward_kinematics(arm, q)
    cfg = config_of(q)
    dom = feasible_arm_angles(arm, T, cfg)
    assert len(dom.arcs) == 1, dom.arcs
    a, b = dom.arcs[0]
    assert 0.0 <= b - a < 1e-10  # (a few 1e-11 wide: the partition's roots are at the limits widened by ROOT_WIDEN_RAD)
    assert np.max(np.abs(joints_at(arm, T, np.array([a, b]), cfg) - q)) < 1e-9
    off = np.geomspace(1e-2, 1e-9, 300)
    ok, _ = scan_mask(arm, T, cfg, np.concatenate([a - off, b + off]))
    assert not ok.any()
    res = solve(arm, T, q_prev=q, backend=backend, search=search)
    assert res.ok, (res.status, res.message)
    assert_solution(arm, T, res.q)
    assert np.max(np.abs(res.q - q)) <= 1e-9
    res = solve(arm, T, config=cfg, backend=backend, search=search)
    assert res.ok, (res.status, res.message)
    assert_solution(arm, T, res.q)
    assert np.max(np.abs(res.q - q)) <= 1e-9  # the configuration's only feasible arm angle


@pytest.mark.parametrize("q, lo, hi", [
    # t3 = pi with the window [pi - 0.01, pi] (the +pi side of the cut only), t2 on its window edge
    ([-1.505675997216918, -1.0693923871234745, math.pi, -1.825508439136895, 1.513898648432419, -2.2689280275926285,
      0.6692100702129316],
     [-1.505675997216918, -1.0693923871234745, 3.1315926535897933, -1.8301408394997687, 1.513898648432419,
      -2.2689280275926285, 0.6689954314501596],
     [-1.4974137637492064, -1.0687739177697388, math.pi, -1.8158766219694977, 1.5214323026137027,
      -2.2589280275926287, 0.6705318586291235]),
    # t7 = pi with the window [pi - 0.1, pi], other joints on window edges
    ([-2.7442621046366265, -1.731047727119852, -2.1066127980265934, 0.5917211006341399, -1.5675590205686714,
      -0.7206201228554745, math.pi],
     [-2.7442621046366265, -1.8051133134961619, -2.202612771380008, 0.505046586640879, -1.6416004128135473,
      -0.7206201228554745, 3.041592653589793],
     [-2.679414706446059, -1.7259709225580964, -2.1066127980265934, 0.6430361281701641, -1.5675590205686714,
      -0.6432158139893713, math.pi]),
])
def test_a_single_arm_angle_with_a_joint_at_the_cut_of_a_window(q, lo, hi, backend):
    """humanoid_sec7_3 (limits +-180 deg), windows narrowed to q's joints: q's configuration is feasible at one
    arm angle, where a tangent joint sits at +pi and its window holds only the +pi side. The joint's value
    there may come out as -pi (the same angle): the zero-width piece's own verdict took -pi as outside the
    window (JOINT_LIMITS; found by an adversarial probe), while the final check resolves the cut."""
    arm = arm_of("humanoid_sec7_3")
    q, lo, hi = np.array(q), np.array(lo), np.array(hi)
    T = forward_kinematics(arm, q)
    res = solve(arm, T, lower_rad=lo, upper_rad=hi, backend=backend)
    assert res.ok, (res.status, res.message)
    pos, ang = pose_error(T, forward_kinematics(arm, res.q))
    assert pos <= POS_TOL_M and ang <= ROT_TOL_RAD
    assert np.all(res.q >= lo) and np.all(res.q <= hi)
    assert 0.5 * np.linalg.norm((res.q - arm.mid_rad) / arm.half_range_rad) <= \
        0.5 * np.linalg.norm((q - arm.mid_rad) / arm.half_range_rad) + 1e-9


@settings(max_examples=30, deadline=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(u=st.lists(st.floats(0.0, 1.0), min_size=7, max_size=7),
       on=st.lists(st.sampled_from([-1, 0, 0, 1]), min_size=7, max_size=7),
       name=st.sampled_from(PRESETS))
@example(u=[0.2950824311468091, 0.0, 0.5950447400288534, 0.45793026537353365, 0.5732551458625734, 0.0,
            0.42175482793855895], on=[0, -1, 0, 0, 0, -1, 0], name="iiwa14")  # PINCHED_CASES[0]
# t2 and t6 reach their limits tangentially from outside at psi = 0, and joints 1, 3, 5, 7 sit on -pi: the kernel
# found no root for the tangency (rounding put it 1e-16 beyond) and kept t2's verdict from the piece before
@example(u=[0.0, 0.0, 0.0, 0.90625, 0.0, 0.0, 0.0], on=[-1, -1, -1, 0, -1, -1, -1], name="humanoid_sec7_3")
# two limit roots 1.1e-12 apart in the wrong order by rounding: the kernel judged the piece between them by a
# stale verdict of t2 (now: every joint on a piece narrower than 1e-8 rad)
@example(u=[0.6790539150558492, 0.0, 0.5156522632737262, 0.18973963090216373, 0.4994584454884057, 0.0,
            0.09789061471527107], on=[0, -1, 0, 0, 0, 1, 0], name="paper_sec7_1")
# a tangency's single feasible arm angle at a +-pi seam: numpy's seam cut dropped the zero-width arc
@example(u=[0.1446723341574534, 0.0, 0.0, 0.6501181325842729, 0.4725685904972519, 0.3405347363053063, 0.0],
         on=[0, -1, -1, 0, 0, 0, -1], name="humanoid_sec7_3")
def test_poses_with_joints_on_their_limits_are_solved(u, on, name, backend):
    """FK of any q within the limits, some joints exactly on a limit, is solved: without q_prev a valid answer
    no worse than q itself, with q_prev = q the answer q. Not at a stretched elbow (|t4| < 1e-2; paper_sec7_1's
    limit t4 >= 0): t4 = acos(cos t4) is ~2e-8 there, which moves joints on a limit ~1e-8 beyond it (a
    documented limit, docs/design.md)."""
    arm = arm_of(name)
    q = arm.lower_rad + np.array(u) * (arm.upper_rad - arm.lower_rad)
    on = np.array(on)
    q = np.where(on > 0, arm.upper_rad, np.where(on < 0, arm.lower_rad, q))
    assume(abs(q[3]) >= 1e-2)
    T = forward_kinematics(arm, q)
    res = solve(arm, T, backend=backend)
    assert res.ok, (res.status, res.message)
    assert_solution(arm, T, res.q)
    f = 0.5 * float(np.linalg.norm((res.q - arm.mid_rad) / arm.half_range_rad))
    assert f <= 0.5 * float(np.linalg.norm((q - arm.mid_rad) / arm.half_range_rad)) + 1e-9
    res = solve(arm, T, q_prev=q, backend=backend)
    assert res.ok, (res.status, res.message)
    assert np.max(np.abs(res.q - q)) <= 1e-9


def test_velocity_windows_are_domains_too():
    arm = arm_of("iiwa14")
    rng = np.random.default_rng(23)
    psi = np.linspace(-math.pi, math.pi, 3601)
    for q in random_q(arm, 40, seed=24):
        T = forward_kinematics(arm, q)
        lo = np.maximum(arm.lower_rad, q - rng.uniform(0.01, 0.5, 7))
        hi = np.minimum(arm.upper_rad, q + rng.uniform(0.01, 0.5, 7))
        cfg = config_of(q)
        dom = feasible_arm_angles(arm, T, cfg, lower_rad=lo, upper_rad=hi)
        ok, _ = scan_mask(arm, T, cfg, psi, lo, hi)
        assert ok.any() and not dom.empty
        assert_domain_matches_scan(dom.intervals, ok, psi)


# ---- hand-made cases ----------------------------------------------------------------------------------

def test_sec7_1_pose_has_two_disjoint_intervals(backend):
    arm = arm_of("paper_sec7_1")
    T = sec7_1_pose()
    res = solve(arm, T, backend=backend)
    assert res.ok
    assert_solution(arm, T, res.q)
    psi = np.linspace(-math.pi, math.pi, 7201)
    multi = []
    for cfg, dom in res.domains.items():
        ok, _ = scan_mask(arm, T, cfg, psi)
        assert_domain_matches_scan(dom.intervals, ok, psi)
        if len(dom.arcs) >= 2:
            multi.append(cfg)
    assert multi, "Sec. 7.1: the feasible domain should consist of two disjoint intervals"
    assert res.domain.contains(res.psi, tol_rad=1e-9)


def _find(arm, predicate, seed, tries=4000, full_circle=True):
    rng = np.random.default_rng(seed)
    for _ in range(tries):
        q = rng.uniform(-math.pi, math.pi, 7) if full_circle else rng.uniform(arm.lower_rad, arm.upper_rad)
        T = forward_kinematics(arm, q)
        for cfg in ALL_CONFIGS:
            dom = feasible_arm_angles(arm, T, cfg)
            if predicate(dom):
                return T, tuple(int(c) for c in cfg), dom
    raise AssertionError("no such pose found")


def test_domain_wrapping_at_pi_is_one_arc(backend):
    arm = arm_of("iiwa14")

    def wraps(dom):
        return (len(dom.intervals) >= 2 and dom.intervals[0][0] == -math.pi and dom.intervals[-1][1] == math.pi)

    T, cfg, dom = _find(arm, wraps, seed=31, full_circle=False)
    assert any(hi > math.pi for _, hi in dom.arcs)
    assert len(dom.arcs) == len(dom.intervals) - 1
    psi = np.linspace(-math.pi, math.pi, 7201)
    ok, _ = scan_mask(arm, T, cfg, psi)
    assert ok[0] and ok[-1]
    assert_domain_matches_scan(dom.intervals, ok, psi)
    res = solve(arm, T, config=cfg, backend=backend)
    assert res.ok and dom.contains(res.psi, 1e-9)
    assert_solution(arm, T, res.q)


def test_full_circle_domain():
    arm = arm_of("humanoid_sec7_3")
    T, cfg, dom = _find(arm, lambda d: d.intervals == [(-math.pi, math.pi)], seed=32, full_circle=False)
    ok, _ = scan_mask(arm, T, cfg, np.linspace(-math.pi, math.pi, 3601))
    assert ok.all()
    # One arc round the whole circle, cut only where a +-180 degree joint would pass +-pi (the seams).
    assert abs(sum(b - a for a, b in dom.arcs) - 2 * math.pi) < 1e-12
    assert len(dom.arcs) == max(1, len(dom.seams))
    if not dom.seams:
        assert dom.arcs == [(-math.pi, math.pi)]


def test_empty_domain_reports_joint_limits(backend):
    arm = arm_of("iiwa14")
    # Eq. 54 read as roll = -pi/2: point 500 needs |theta4| > 120 deg (Table 6) for every psi.
    T = eq54_circle(rotation=rpy_to_matrix(-math.pi / 2, 0.0, 0.0))[499]
    res = solve(arm, T, backend=backend)
    assert not res.ok and res.status == IKStatus.JOINT_LIMITS
    psi = np.linspace(-math.pi, math.pi, 3601)
    for cfg in ALL_CONFIGS:
        ok, Q = scan_mask(arm, T, cfg, psi)
        assert not ok.any()
        assert np.all(np.abs(Q[:, 3]) > arm.upper_rad[3])
        assert feasible_arm_angles(arm, T, cfg).empty


def test_unreachable_wrist(backend):
    arm = arm_of("iiwa14")
    T = np.eye(4)
    T[:3, 3] = [2.0, 0.0, 0.5]
    res = solve(arm, T, backend=backend)
    assert not res.ok and res.status == IKStatus.UNREACHABLE
    assert "reach" in res.message
    Q, ok = solve_batch(arm, T[None], backend=backend)
    assert not ok[0] and np.all(np.isnan(Q[0]))
    with pytest.raises(ValueError):
        feasible_arm_angles(arm, T, (1, 1, 1))


def test_wrist_on_base_axis_is_singular_with_fallback(backend):
    arm = arm_of("iiwa14")
    T = np.eye(4)
    T[:3, 3] = [0.0, 0.0, arm.d_bs_m + 0.5 + arm.d_wt_m]  # wrist straight above the shoulder
    res = solve(arm, T, backend=backend)
    assert res.ok and res.status == IKStatus.SINGULAR and "axis" in res.message
    assert_solution(arm, T, res.q)


def test_stretched_elbow_is_singular_with_fallback(backend):
    arm = arm_of("iiwa14")
    reach = arm.d_se_m + arm.d_ew_m
    d = np.array([0.6, 0.3, 0.2])
    d /= np.linalg.norm(d)
    T = np.eye(4)
    T[:3, :3] = rpy_to_matrix(0.0, math.pi / 2, 0.0)
    T[:3, 3] = np.array([0.0, 0.0, arm.d_bs_m]) + reach * d + arm.d_wt_m * T[:3, 2]
    res = solve(arm, T, backend=backend)
    assert res.ok and res.status == IKStatus.SINGULAR and "stretched" in res.message
    assert abs(res.q[3]) < 1e-6
    assert_solution(arm, T, res.q)


def test_wrist_at_shoulder_has_no_fallback(backend):
    base = arm_of("iiwa14")
    arm = ArmModel(0.36, 0.4, 0.4, 0.126, base.lower_rad, np.full(7, math.pi))  # d_se == d_ew: folds onto S
    T = np.eye(4)
    T[:3, 3] = [0.0, 0.0, arm.d_bs_m + arm.d_wt_m]
    res = solve(arm, T, backend=backend)
    assert not res.ok and res.status == IKStatus.SINGULAR


def test_near_shoulder_singularity_stays_accurate(backend):
    arm = arm_of("iiwa14")
    for t2 in (1e-5, 1e-8, 0.0):
        q = np.array([0.4, t2, -0.7, 1.1, 0.3, -0.8, 0.2])
        T = forward_kinematics(arm, q)
        res = solve(arm, T, q_prev=q, gamma=100.0, backend=backend)
        assert res.ok
        assert_solution(arm, T, res.q)


@pytest.mark.parametrize("bad", [
    np.full((4, 4), np.nan),
    np.diag([2.0, 1.0, 1.0, 1.0]),
    np.diag([1.0, 1.0, -1.0, 1.0]),
    np.ones((3, 3)),
])
def test_invalid_input(bad, backend):
    arm = arm_of("iiwa14")
    res = solve(arm, bad, backend=backend)
    assert not res.ok and res.status == IKStatus.INVALID_INPUT
    if bad.shape == (4, 4):
        Q, ok = solve_batch(arm, bad[None], backend=backend)
        assert not ok[0]


def test_bad_config_and_options_raise(backend):
    arm = arm_of("iiwa14")
    T = forward_kinematics(arm, np.full(7, 0.3))
    with pytest.raises(ValueError):
        joints_at(arm, T, 0.0, (1, 0, 1))
    with pytest.raises(TypeError):
        solve(arm, T, wrong_option=1, backend=backend)
    with pytest.raises(ValueError):
        solve(arm, T, n=2, backend=backend)
    # out of range: each refused with its name, not taken into the search
    for bad in ({"n": 1e300}, {"n": solver_module.N_SAMPLES_MAX + 1}, {"n": float("inf")}, {"n": 8.5},
                {"pos_tol_m": 0.0}, {"rot_tol_rad": 0.0}, {"eps": 0.0}, {"gamma": -1.0}, {"beta": float("nan")}):
        (key,) = bad
        with pytest.raises(ValueError, match=f"option {key}"):
            solve(arm, T, backend=backend, search="interval", **bad)


def test_options_are_checked_on_every_call_and_kept_by_value(backend):
    """solve() keeps validated options between calls (by value and type): every call still gets the options
    it passed, and a refused value is refused every time, after a valid one that compares equal."""
    arm = arm_of("iiwa14")
    q = np.array([0.2, 0.6, -0.3, 1.2, 0.4, 0.9, -0.5])
    T = forward_kinematics(arm, q)
    base = solve(arm, T, beta=0.25, backend=backend)
    assert base.ok
    assert_solution(arm, T, base.q)
    again = solve(arm, T, beta=0.25, backend=backend)
    assert again.objective == base.objective and np.array_equal(again.q, base.q)
    # the weight is used, not a cached neighbour's: beta scales the objective (the pose term is ~1e-16)
    x = (base.q - arm.mid_rad) / arm.half_range_rad
    assert base.objective == pytest.approx(0.25 * np.linalg.norm(x), abs=1e-12)
    tripled = solve(arm, T, beta=0.75, backend=backend)
    assert tripled.objective == pytest.approx(3.0 * base.objective, rel=1e-9)
    assert solve(arm, T, beta=np.float64(0.25), backend=backend).objective == base.objective
    solve(arm, T, gamma=1, backend=backend)
    for _ in range(2):
        with pytest.raises(ValueError):
            solve(arm, T, gamma=True, backend=backend)  # True == 1, but a bool is not a weight
        with pytest.raises(ValueError):
            solve(arm, T, beta=[0.5], backend=backend)  # unhashable: checked, refused
        with pytest.raises(ValueError):
            solve(arm, T, n=2, backend=backend)
    for k in range(3 * solver_module._OPTIONS_CACHE_MAX):
        solve(arm, T, beta=0.5 + 1e-3 * k, backend=backend, search="interval")
    assert len(solver_module._OPTIONS_CACHE) <= solver_module._OPTIONS_CACHE_MAX


def test_q_prev_in_any_layout_gives_the_same_answer(backend):
    """q_prev as a contiguous float64 array, a strided or read-only one (all three on solve()'s float64 path),
    a list or a (1, 7) array: one answer, the caller's array not changed, and no new compiled signature of the
    kernel (the float64 path hands it a contiguous, writable copy)."""
    arm = arm_of("iiwa14")
    q = np.array([0.2, 0.6, -0.3, 1.2, 0.4, 0.9, -0.5])
    T = forward_kinematics(arm, q + 1e-3)
    wide = np.zeros(14)
    wide[::2] = q
    ref = solve(arm, T, q_prev=q.copy(), backend=backend)
    assert ref.ok and np.max(np.abs(ref.q - q)) < 1e-2
    assert_solution(arm, T, ref.q)
    frozen = q.copy()
    frozen.setflags(write=False)
    n_sigs = len(_fast.solve_configs_ws.signatures) if backend == "numba" else 0
    for qp in (wide[::2], frozen, q.tolist(), q.reshape(1, 7)):
        res = solve(arm, T, q_prev=qp, backend=backend)
        assert res.ok and np.array_equal(res.q, ref.q) and res.objective == ref.objective
    if backend == "numba":
        assert len(_fast.solve_configs_ws.signatures) == n_sigs
    held = q.copy()
    solve(arm, forward_kinematics(arm, q), q_prev=held, backend=backend)
    assert np.array_equal(held, q)


def test_solve_all_gives_each_configuration(backend):
    arm = arm_of("iiwa14")
    T = forward_kinematics(arm, np.array([0.2, 0.6, -0.3, 1.2, 0.4, 0.9, -0.5]))
    results = solve_all(arm, T, backend=backend)
    assert len(results) == 8
    for cfg, res in results.items():
        if res.ok:
            assert res.config == cfg
            assert_solution(arm, T, res.q)
        else:
            assert res.domain is None or res.domain.empty or res.status != IKStatus.OK
    assert sum(r.ok for r in results.values()) >= 1


# ---- the search ---------------------------------------------------------------------------------------

def objective_scan(arm, T, cfg, psi, beta=0.5):
    ok, Q = scan_mask(arm, T, cfg, psi)
    x = (Q - arm.mid_rad) / arm.half_range_rad
    f = beta * np.linalg.norm(x, axis=1)
    return np.where(ok, f, np.inf)


def test_global_search_reaches_the_dense_scan_optimum(backend):
    """search="global" (the default): never worse than the best of a 20001-point psi grid (plus the arc ends)
    over all 8 configurations, by more than 1e-9; and a local minimum in psi. Algorithm 1
    (search="interval") is kept for comparison and is never better than the global search."""
    arm = arm_of("paper_sec7_1")
    psi = np.linspace(-math.pi, math.pi, 20001)
    for q in random_q(arm, 40, seed=41):
        T = forward_kinematics(arm, q)
        res = solve(arm, T, backend=backend)
        assert res.ok
        assert_solution(arm, T, res.q)
        x = (res.q - arm.mid_rad) / arm.half_range_rad
        f_ours = 0.5 * np.linalg.norm(x)
        best = np.inf
        for cfg in ALL_CONFIGS:
            dom = feasible_arm_angles(arm, T, cfg)
            ends = np.array([e for arc in dom.arcs for e in arc])
            ends = (ends + math.pi) % (2 * math.pi) - math.pi
            best = min(best, np.min(objective_scan(arm, T, cfg, np.concatenate([psi, ends]))))
        assert f_ours <= best + 1e-9, (q.tolist(), f_ours, best)
        for d in (1e-4, -1e-4):
            if res.domain.contains(res.psi + d):
                qd = joints_at(arm, T, res.psi + d, res.config)
                assert 0.5 * np.linalg.norm((qd - arm.mid_rad) / arm.half_range_rad) >= f_ours - 1e-12
        interval = solve(arm, T, search="interval", backend=backend)
        assert interval.ok and interval.search == "interval" and res.search == "global"
        assert res.objective <= interval.objective + 1e-9


def test_home_pose_all_axes_aligned_uses_documented_fallback(backend):
    """q = 0 on iiwa14: arm straight up, joints 1, 3, 5, 7 on one axis (only their sum is defined)."""
    arm = arm_of("iiwa14")
    for q in (np.zeros(7), np.array([0.3, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0])):
        T = forward_kinematics(arm, q)
        res = solve(arm, T, backend=backend)
        assert res.ok and res.status == IKStatus.SINGULAR, res
        assert "shoulder singular" in res.message
        assert_solution(arm, T, res.q)
        psi = np.linspace(-math.pi, math.pi, 3601)
        ok, _ = scan_mask(arm, T, res.config, psi)
        assert_domain_matches_scan(res.domain.intervals, ok, psi)


def test_config_index_names_the_row_of_config_of():
    """solve() picks q_prev's configuration by index into ALL_CONFIGS; it must be config_of's (eq. 3)."""
    from armangle_ik_ros.kinematics import ALL_CONFIGS
    from armangle_ik_ros.kinematics.arm_angle import config_of
    from armangle_ik_ros.kinematics.solver import _config_index

    for q in [np.array([0.1, s2 * 0.5, 0.2, s4 * 0.7, 0.3, s6 * 0.4, 0.1]) for s2 in (1, -1, 0) for s4 in (1, -1, 0)
              for s6 in (1, -1, 0)]:
        assert tuple(ALL_CONFIGS[_config_index(q)]) == config_of(q)


def test_a_candidate_that_fails_the_fk_check_does_not_prune_other_configurations(backend):
    """The global search prunes by the best value found before the FK check; where that candidate then fails
    the check, a configuration it pruned may hold the best verified answer. At pos_tol_m = rot_tol_rad =
    2e-16 (rounding level) candidates fail often: solve() must still give the best of the 8 configurations
    each solved alone (before the fix: no answer on 9 and a worse one on 52 of 300 such iiwa14 poses)."""
    arm = arm_of("iiwa14")
    tol = dict(pos_tol_m=2e-16, rot_tol_rad=2e-16, backend=backend)
    n_checked = 0
    for q in random_q(arm, 40, seed=7):
        T = forward_kinematics(arm, q)
        res = solve(arm, T, **tol)
        alone = [solve(arm, T, config=tuple(c), **tol) for c in ALL_CONFIGS]
        best = min((r.objective for r in alone if r.ok), default=None)
        if best is None:
            assert not res.ok
            continue
        assert res.ok, (q.tolist(), res.message)
        assert_solution(arm, T, res.q)
        assert res.position_error_m <= 2e-16 and res.orientation_error_rad <= 2e-16
        assert res.objective <= best + 1e-12, (q.tolist(), res.objective, best)
        n_checked += 1
    assert n_checked >= 30


@pytest.mark.parametrize("change, what", [
    ({"d_se_m": True}, "d_se_m must be a length"),                          # True was 1 m
    ({"d_bs_m": 0.36 + 0j}, "d_bs_m must be a length"),
    ({"lower_rad": np.full(7, -1.0 + 0.5j)}, "lower_rad must be real numbers"),   # imaginary part dropped
    ({"upper_rad": np.ones(7, dtype=bool)}, "upper_rad must be real numbers"),
    ({"joint_names": "abcdefg"}, "joint_names must be 7 names, got the string"),  # seven one-letter names
])
def test_arm_model_refuses_what_is_not_a_real_value(change, what):
    """A bool length, complex or bool limits and a string of joint names were converted silently."""
    import dataclasses

    base = arm_of("iiwa14")
    fields = {f.name: getattr(base, f.name) for f in dataclasses.fields(base)}
    with pytest.raises(ValueError, match=what):
        ArmModel(**{**fields, **change})
    with pytest.raises(ValueError, match="real numbers"):
        base.with_limits(np.full(7, -1.0 + 0.1j), base.upper_rad)


def test_joints_at_refuses_a_non_finite_arm_angle_or_pose():
    """joints_at returned NaN joints for a NaN arm angle or pose, silently."""
    arm = arm_of("iiwa14")
    T = forward_kinematics(arm, arm.mid_rad)
    with pytest.raises(ValueError, match="psi must be finite"):
        joints_at(arm, T, np.array([0.0, np.nan]), (1, 1, 1))
    bad = T.copy()
    bad[0, 3] = np.nan
    with pytest.raises(ValueError, match="pose T must be finite"):
        joints_at(arm, bad, 0.0, (1, 1, 1))
    q = joints_at(arm, T, 0.3, (1, 1, 1))
    assert np.all(np.isfinite(q)) and np.allclose(forward_kinematics(arm, q), T, atol=1e-12)
