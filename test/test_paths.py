"""solve_path: a continuous motion whenever one exists, and a right answer when none does (issue 9).

Every motion is checked here by forward kinematics, the joint limits, the velocity windows and the
configuration, joint by joint. Every "no motion exists" is checked by an independent over-approximation
(independent_reach below: a dense arm-angle grid through joints_at, its own band from the elbow's
geometry, its own treatment of the +-pi cut), which must also find no motion.
"""
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from armangle_ik_ros.kinematics import (
    ALL_CONFIGS,
    ArmModel,
    _path_fast,
    config_of,
    forward_kinematics,
    joints_at,
    pose_error,
    solve,
    solve_path,
)
from armangle_ik_ros.kinematics import trajectory as trajectory_module
from armangle_ik_ros.kinematics.constants import SINGULAR_SIN
from armangle_ik_ros.kinematics.fk import joint_frames
from armangle_ik_ros.kinematics.solver import IKStatus
from armangle_ik_ros.paper_targets import eq54_circle, eq55_circle

BACKENDS = ["numpy"] + (["numba"] if _path_fast.AVAILABLE else [])
TANGENT = (0, 2, 4, 6)


@pytest.fixture(scope="module")
def iiwa():
    return ArmModel.preset("iiwa14")


@pytest.fixture(scope="module")
def humanoid():
    return ArmModel.preset("humanoid_sec7_3")


def rx(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rz(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def helix(n=1000):
    """Issue 9's helix: two turns, r = 0.1 m, rise 0.25 m, centre (0.5, 0, 0.35), tool
    R = Rx(pi) Rz(345 deg min(k / 300, 1)) at point k."""
    Ts = np.tile(np.eye(4), (n, 1, 1))
    for k in range(n):
        t = k / (n - 1)
        ang = 4.0 * math.pi * t
        Ts[k, :3, 3] = (0.5 + 0.1 * math.cos(ang), 0.1 * math.sin(ang), 0.35 + 0.25 * t)
        Ts[k, :3, :3] = rx(math.pi) @ rz(math.radians(345.0) * min(k / 300.0, 1.0))
    return Ts


def tight(arm, deg):
    return arm.with_limits(arm.lower_rad + math.radians(deg), arm.upper_rad - math.radians(deg))


def assert_motion(arm, Ts, res, dt, v_max=None, q_start=None, window_first=False):
    """The result is a motion: FK, limits, windows, one configuration, psi consistent with the joints."""
    assert res.ok, res.message
    assert res.status == IKStatus.OK and res.failed_index is None
    q = res.q_rad
    n = len(Ts)
    assert q.shape == (n, 7) and res.psi_rad.shape == (n,)
    pos, ang = pose_error(Ts, forward_kinematics(arm, q))
    assert pos.max() <= 1e-9 and ang.max() <= 1e-9, (pos.max(), ang.max())
    assert np.all(q >= arm.lower_rad) and np.all(q <= arm.upper_rad)
    v = arm.velocity_limit_rad_s if v_max is None else np.broadcast_to(v_max, (7,))
    dt = np.broadcast_to(np.asarray(dt, float), (n,))
    steps = np.abs(np.diff(q, axis=0))
    assert np.all(steps <= v * dt[1:, None]), float(np.max(steps / (v * dt[1:, None])))
    assert res.max_step_ratio <= 1.0
    assert res.config_changes == 0
    cfg = np.where(q[:, [1, 3, 5]] >= 0.0, 1, -1)
    sign_ok = (cfg == np.array(res.config)) | (np.abs(q[:, [1, 3, 5]]) <= 1e-12)
    assert np.all(sign_ok), "configuration left along the path"
    if window_first:
        assert np.all(np.abs(q[0] - q_start) <= v * dt[0])
    # The joints are those of the returned arm angles (up to the name of a joint on the +-pi cut).
    for k in np.linspace(0, n - 1, min(n, 25)).astype(int):
        qk = joints_at(arm, Ts[k], res.psi_rad[k], res.config)
        d = np.abs(qk - q[k])
        d[list(TANGENT)] = np.minimum(d[list(TANGENT)], np.abs(2 * math.pi - d[list(TANGENT)]))
        for c, (ia, ib) in ((1, (0, 2)), (5, (4, 6))):
            if abs(math.sin(qk[c])) < SINGULAR_SIN and math.cos(qk[c]) > 0.0:  # the fallback: only the sum is defined
                d[[ia, ib]] = abs(math.remainder(float(qk[ia] + qk[ib] - q[k, ia] - q[k, ib]), 2 * math.pi))
        assert d.max() <= 1e-9, (k, d.max())


# The independent over-approximation ----------------------------------------------------------------------
def _elbow(arm, q):
    """Elbow position from t1, t2 alone: shoulder + d_se (cos t1 sin t2, sin t1 sin t2, cos t2)."""
    t1, t2 = q[..., 0], q[..., 1]
    e = np.stack([np.cos(t1) * np.sin(t2), np.sin(t1) * np.sin(t2), np.cos(t2)], axis=-1)
    return np.array([0.0, 0.0, arm.d_bs_m]) + arm.d_se_m * e


def test_elbow_formula_matches_forward_kinematics(iiwa):
    rng = np.random.default_rng(3)
    for q in rng.uniform(iiwa.lower_rad, iiwa.upper_rad, (20, 7)):
        np.testing.assert_allclose(_elbow(iiwa, q), joint_frames(iiwa, q)[3, :3, 3], atol=1e-12)


def independent_reach(arm, Ts, cfg, dt, v_max=None, n_psi=720, q_start=None, window_first=False):
    """First point that no motion in configuration cfg can reach, by an independent over-approximation
    (None if it reaches the end). Arm angles: a dense grid; each cell's joint range is its end values
    widened by twice the largest change over it and its neighbours (the joints are smooth, the grid
    dense); a cell in which a tangent joint turns through +-pi is split into its two one-sided halves (a
    value on the cut named from the cell's side). Two cells of consecutive points join when every joint's
    ranges, widened by v_max dt, overlap, within a band that the elbow's geometry justifies: a valid step
    moves the elbow by at most d_se (w1 + w2), and on one pose two arm angles a band apart put the elbow a
    chord 2 r sin(band / 2) apart (r: the elbow circle), so pairs farther apart than the band cannot step."""
    n = len(Ts)
    v = arm.velocity_limit_rad_s if v_max is None else np.broadcast_to(v_max, (7,))
    dt = np.broadcast_to(np.asarray(dt, float), (n,))
    w = v[None, :] * dt[:, None]
    psi = -math.pi + 2 * math.pi * np.arange(n_psi) / n_psi
    h = 2 * math.pi / n_psi
    Q = np.stack([joints_at(arm, T, psi, cfg) for T in Ts])           # (n, P, 7)
    E = _elbow(arm, Q)                                                  # (n, P, 3)
    centre = E.mean(axis=1)
    r = np.linalg.norm(E - centre[:, None], axis=2).min(axis=1)
    drift = np.r_[0.0, np.linalg.norm(np.diff(E, axis=0), axis=2).max(axis=1)]
    need = arm.d_se_m * (w[:, 0] + w[:, 1]) + drift
    band = np.full(n, n_psi // 2)
    for k in range(1, n):
        for b in range(1, n_psi // 2):
            if 2 * r[k] * math.sin(0.5 * (b - 1) * h) > need[k] * 1.01 + 1e-9:
                band[k] = b
                break
    # Cells: (a, b) ends, joint ranges; a cut inside a cell splits it.
    cells = []
    for k in range(n):
        qa, qb = Q[k], np.roll(Q[k], -1, axis=0)
        for j in TANGENT:
            on_a = np.abs(np.abs(qa[:, j]) - math.pi) < 1e-9
            on_b = np.abs(np.abs(qb[:, j]) - math.pi) < 1e-9
            qa[:, j] = np.where(on_a & ~on_b, np.copysign(math.pi, qb[:, j]), qa[:, j])
            qb[:, j] = np.where(on_b & ~on_a, np.copysign(math.pi, qa[:, j]), qb[:, j])
        d = np.abs(qb - qa)
        jump = np.zeros_like(d, dtype=bool)
        jump[:, list(TANGENT)] = d[:, list(TANGENT)] > math.pi
        dd = np.where(jump, 0.0, d)
        m = 2.0 * np.maximum(dd, np.maximum(np.roll(dd, 1, axis=0), np.roll(dd, -1, axis=0))) + 1e-9
        lo_c = np.minimum(qa, qb) - m
        hi_c = np.maximum(qa, qb) + m
        split = np.any(jump, axis=1)
        # Halves of the split cells: each jumping joint from its end value to the cut on that side.
        lo_l, hi_l, lo_r, hi_r = lo_c.copy(), hi_c.copy(), lo_c.copy(), hi_c.copy()
        for j in TANGENT:
            jj = jump[:, j]
            lo_l[jj, j] = np.minimum(qa[jj, j], np.copysign(math.pi, qa[jj, j])) - m[jj, j]
            hi_l[jj, j] = np.maximum(qa[jj, j], np.copysign(math.pi, qa[jj, j])) + m[jj, j]
            lo_r[jj, j] = np.minimum(qb[jj, j], np.copysign(math.pi, qb[jj, j])) - m[jj, j]
            hi_r[jj, j] = np.maximum(qb[jj, j], np.copysign(math.pi, qb[jj, j])) + m[jj, j]
        idx = np.r_[np.arange(n_psi), np.nonzero(split)[0]]
        lo_all = np.concatenate([np.where(split[:, None], lo_l, lo_c), lo_r[split]])
        hi_all = np.concatenate([np.where(split[:, None], hi_l, hi_c), hi_r[split]])
        cells.append((idx, lo_all, hi_all))
    reach = None
    for k in range(n):
        idx, lo_c, hi_c = cells[k]
        feas = np.all((hi_c >= arm.lower_rad) & (lo_c <= arm.upper_rad), axis=1)
        if k == 0:
            if window_first:
                feas &= np.all((hi_c >= q_start - w[0]) & (lo_c <= q_start + w[0]), axis=1)
            reach = feas
        else:
            p_idx, p_lo, p_hi = cells[k - 1]
            new = np.zeros(len(idx), dtype=bool)
            # The previous point's whole cells sit at rows 0..n_psi-1 (row = grid index); split halves after.
            for off in range(-int(band[k]), int(band[k]) + 1):
                p = (idx + off) % n_psi
                new |= reach[p] & np.all((hi_c >= p_lo[p] - w[k]) & (lo_c <= p_hi[p] + w[k]), axis=1)
            for e in np.nonzero(reach[n_psi:])[0] + n_psi:
                near = np.abs((p_idx[e] - idx + n_psi // 2) % n_psi - n_psi // 2) <= band[k]
                new |= near & np.all((hi_c >= p_lo[e] - w[k]) & (lo_c <= p_hi[e] + w[k]), axis=1)
            reach = new & feas
        if not reach.any():
            return k
    return None


# Motions that exist are found --------------------------------------------------------------------------------
def test_issue_helix_is_carried(iiwa):
    Ts = helix()
    res = solve_path(iiwa, Ts, dt_s=0.01)
    assert_motion(iiwa, Ts, res, 0.01)


def test_issue_helix_in_configuration_111_even_with_tighter_limits_and_slower_joints(iiwa):
    Ts = helix()
    res = solve_path(iiwa, Ts, dt_s=0.01, config=(1, 1, 1))
    assert_motion(iiwa, Ts, res, 0.01)
    assert res.config == (1, 1, 1)
    slower = 0.9 * iiwa.velocity_limit_rad_s
    arm = tight(iiwa, 1.0)
    res = solve_path(arm, Ts, dt_s=0.01, config=(1, 1, 1), v_max_rad_s=slower)
    assert_motion(arm, Ts, res, 0.01, v_max=slower)


@pytest.mark.parametrize("cfg", [(-1, 1, 1), (-1, -1, 1)])
def test_eq55_circle_is_carried_on_its_knife_edge(humanoid, cfg):
    """The paper's Sec. 7.3 circle with Table 7's +-180 deg limits: one configuration carries it, but only
    through a single arm angle at the last point, where joints 1 and 7 both sit on the +-180 deg cut."""
    Ts = eq55_circle()
    res = solve_path(humanoid, Ts, dt_s=0.01, config=cfg)
    assert_motion(humanoid, Ts, res, 0.01)
    q_last = res.q_rad[-1]
    assert abs(abs(q_last[0]) - math.pi) < 1e-9 and abs(abs(q_last[6]) - math.pi) < 1e-9
    assert np.sign(q_last[0]) == np.sign(res.q_rad[-2, 0]) and np.sign(q_last[6]) == np.sign(res.q_rad[-2, 6])
    # Joints 1 and 7 each sweep nearly their whole 360 deg (the window check above says: never through the cut).
    assert np.ptp(res.q_rad[:, 0]) > math.radians(355.0) and np.ptp(res.q_rad[:, 6]) > math.radians(355.0)


def test_eq55_circle_without_a_configuration_given(humanoid):
    Ts = eq55_circle()
    res = solve_path(humanoid, Ts, dt_s=0.01)
    assert_motion(humanoid, Ts, res, 0.01)
    assert res.config in ((-1, 1, 1), (-1, -1, 1))


def test_tool_rotation_at_a_fixed_position(iiwa):
    """Orientation varies, position does not: 300 deg about the tool axis in 400 points (joint 7 near 55 %
    of its speed), the wrist must turn while psi keeps every other joint within its limits."""
    q0 = np.array([0.2, 0.6, -0.3, -1.4, 0.4, 0.9, -2.6])
    T0 = forward_kinematics(iiwa, q0)
    n = 400
    Ts = np.repeat(T0[None], n, axis=0)
    for k in range(n):
        Ts[k, :3, :3] = T0[:3, :3] @ rz(math.radians(300.0) * k / (n - 1))
    res = solve_path(iiwa, Ts, dt_s=0.01)
    assert_motion(iiwa, Ts, res, 0.01)
    assert np.ptp(res.q_rad[:, 6]) > math.radians(290.0)


def _smooth_trajectory(arm, rng, n, dt, speed):
    """Joints q_k of a smooth motion within the limits and one configuration, moving at up to `speed` of
    v_max; returns (q (n, 7), poses)."""
    while True:
        q0 = rng.uniform(arm.lower_rad + 0.4, arm.upper_rad - 0.4)
        if min(abs(q0[1]), abs(q0[3]), abs(q0[5])) < 0.4:
            continue
        amp = speed * arm.velocity_limit_rad_s * rng.uniform(0.3, 1.0, 7)
        freq = rng.uniform(0.5, 2.0, 7)
        phase = rng.uniform(0, 2 * math.pi, 7)
        t = np.arange(n)[:, None] * dt
        q = q0 + amp / (2 * math.pi * freq) * (np.sin(2 * math.pi * freq * t + phase) - np.sin(phase))
        if arm.within_limits(q) and np.all(np.abs(q[:, [1, 3, 5]]) > 0.2) and \
                np.all(config_of(q) == config_of(q0)):
            return q, forward_kinematics(arm, q)


@pytest.mark.parametrize("backend", BACKENDS)
def test_knife_edge_windows_just_above_a_motion(iiwa, backend):
    """A motion exists with every joint, at its fastest step, at 99.95 % of v_max dt: solve_path must
    follow the narrow corridor (the grid alone does not resolve it; the exact windows do)."""
    rng = np.random.default_rng(11)
    q, Ts = _smooth_trajectory(iiwa, rng, 120 if backend == "numba" else 40, 0.01, 0.9)
    v_max = np.abs(np.diff(q, axis=0)).max(axis=0) / 0.01 / 0.9995
    res = solve_path(iiwa, Ts, dt_s=0.01, v_max_rad_s=v_max, config=config_of(q[0]), backend=backend)
    assert_motion(iiwa, Ts, res, 0.01, v_max=v_max)


def test_knife_edge_limits_at_a_motion_own_range(iiwa):
    """Limits shrunk to the motion's own range on joints 1, 3, 5, 7 (touching at its extremes) and v_max
    0.1 % above its fastest steps: still a motion."""
    rng = np.random.default_rng(5)
    q, Ts = _smooth_trajectory(iiwa, rng, 150, 0.01, 0.7)
    lo, hi = iiwa.lower_rad.copy(), iiwa.upper_rad.copy()
    for j in TANGENT:
        lo[j], hi[j] = q[:, j].min(), q[:, j].max()
    arm = iiwa.with_limits(lo, hi)
    v_max = np.abs(np.diff(q, axis=0)).max(axis=0) / 0.01 * 1.001
    res = solve_path(arm, Ts, dt_s=0.01, v_max_rad_s=v_max, config=config_of(q[0]))
    assert_motion(arm, Ts, res, 0.01, v_max=v_max)


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**31 - 1), backend=st.sampled_from(BACKENDS))
def test_any_smooth_motion_is_found(iiwa, seed, backend):
    """Property: poses taken from a motion (joints within the limits, one configuration, at most 80 % of
    v_max) always give a motion back, whichever configuration search finds it."""
    rng = np.random.default_rng(seed)
    q, Ts = _smooth_trajectory(iiwa, rng, 25, 0.01, 0.8)
    res = solve_path(iiwa, Ts, dt_s=0.01, backend=backend)
    assert_motion(iiwa, Ts, res, 0.01)


# Starting -----------------------------------------------------------------------------------------------------
def test_window_first_puts_point_0_within_v_max_dt_of_q_start(iiwa):
    rng = np.random.default_rng(8)
    q, Ts = _smooth_trajectory(iiwa, rng, 60, 0.01, 0.5)
    q_start = q[0] + 0.9 * iiwa.velocity_limit_rad_s * 0.01 * rng.choice([-1.0, 1.0], 7)
    res = solve_path(iiwa, Ts, q_start_rad=q_start, dt_s=0.01, window_first=True)
    assert_motion(iiwa, Ts, res, 0.01, q_start=q_start, window_first=True)


def test_without_window_first_point_0_is_free_but_near_q_start(iiwa):
    Ts = eq54_circle()[:100]
    far = np.zeros(7)
    res = solve_path(iiwa, Ts, q_start_rad=far, dt_s=0.01)
    assert_motion(iiwa, Ts, res, 0.01)
    free = solve_path(iiwa, Ts, dt_s=0.01)
    # Scored with the least change from q_start: point 0 is nearer it than without q_start.
    assert np.linalg.norm(res.q_rad[0] - far) <= np.linalg.norm(free.q_rad[0] - far) + 1e-12


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("window_first", [False, True])
def test_a_one_point_path_from_q_start_is_a_motion(iiwa, backend, window_first):
    """A Path of one pose from the arm's position (what the node sends for a one-pose nav_msgs/Path): point 0's
    candidates outside the limits, NaN where out of reach, once got a NaN start cost, which argmin picked:
    RuntimeError "fails verification". q_start solves the pose itself, so the answer, scored with the least
    change from it, stays within the search's grid of it."""
    T = np.eye(4)
    T[:3, :3] = np.diag([1.0, -1.0, -1.0])
    T[:3, 3] = [0.4, -0.2, 0.6]
    q_start = solve(iiwa, T).q
    res = solve_path(iiwa, T[None], q_start_rad=q_start, dt_s=0.01, window_first=window_first, backend=backend)
    assert_motion(iiwa, T[None], res, 0.01, q_start=q_start, window_first=window_first)
    assert res.message.startswith("1 point solved")
    # q_start itself solves the pose: the motion stays within a few grid steps of it
    assert np.max(np.abs(res.q_rad[0] - q_start)) <= 0.01


@pytest.mark.parametrize("backend", BACKENDS)
def test_a_zero_first_step_without_window_first_warns_nothing_and_changes_nothing(iiwa, backend):
    """dt_s[0] = 0 (a path stamped from now) is allowed without window_first: point 0 has no window, and the
    search gives the same motion as with any dt_s[0], without a divide-by-zero warning (its unused step scale)."""
    import warnings

    rng = np.random.default_rng(9)
    q, Ts = _smooth_trajectory(iiwa, rng, 40, 0.01, 0.5)
    dt = np.full(len(Ts), 0.01)
    dt[0] = 0.0
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        res = solve_path(iiwa, Ts, q_start_rad=q[0], dt_s=dt, backend=backend)
    assert_motion(iiwa, Ts, res, dt)
    ref = solve_path(iiwa, Ts, q_start_rad=q[0], dt_s=0.01, backend=backend)
    assert np.array_equal(res.q_rad, ref.q_rad) and np.array_equal(res.psi_rad, ref.psi_rad)


def test_window_first_far_from_the_path_is_proven_impossible_at_point_0(iiwa):
    Ts = eq54_circle()[:20]
    q_start = np.zeros(7)
    res = solve_path(iiwa, Ts, q_start_rad=q_start, dt_s=0.01, window_first=True)
    assert not res.ok and res.failed_index == 0 and res.proven_infeasible
    assert "q_start" in res.message and len(res.q_rad) == 0
    for cfg in ALL_CONFIGS:
        assert independent_reach(iiwa, Ts[:1], tuple(cfg), 0.01, q_start=q_start, window_first=True) == 0


# Motions that do not exist ---------------------------------------------------------------------------------
def _assert_prefix_is_a_motion(arm, Ts, res, dt):
    k = len(res.q_rad)
    assert k == res.failed_index
    if k:
        pos, ang = pose_error(Ts[:k], forward_kinematics(arm, res.q_rad))
        assert pos.max() <= 1e-9 and ang.max() <= 1e-9
        assert arm.within_limits(res.q_rad)
        assert np.all(np.abs(np.diff(res.q_rad, axis=0)) <= arm.velocity_limit_rad_s * dt)


@pytest.mark.parametrize("backend", BACKENDS)
def test_too_fast_path_is_proven_impossible(iiwa, backend):
    """72 deg of the eq. 54 circle per 1 ms step: no pair of arm angles is within v_max dt."""
    Ts = eq54_circle(5)
    res = solve_path(iiwa, Ts, dt_s=0.001, backend=backend)
    assert not res.ok and res.status == IKStatus.JOINT_LIMITS
    assert res.failed_index == 1 and res.proven_infeasible
    assert len(res.attempts) == 8 and all(a.proven for a in res.attempts)
    assert any("window" in b for b in res.binding), res.binding
    _assert_prefix_is_a_motion(iiwa, Ts, res, 0.001)
    for cfg in ALL_CONFIGS:
        assert independent_reach(iiwa, Ts[:2], tuple(cfg), 0.001) == 1


@pytest.mark.parametrize("backend", BACKENDS)
def test_a_too_fast_failure_names_the_windows_and_its_limit_claims_hold(iiwa, backend):
    """A joint-space arc from the stretched pose (q = 0), steps up to 15 v_max*dt: only the
    windows block it. The reported configuration is one where the failing point is within the limits, and every
    "outside its limits at every arm angle" in any configuration's binding holds on a dense scan (it was
    claimed for all seven joints where the point lay outside the configuration's domain, from NaN joints)."""
    direction = np.array([1, .5, -1, 1, .5, -.5, 1])
    q = iiwa.mid_rad + 0.3 * np.outer(np.linspace(0.0, 1.0, 5), iiwa.half_range_rad * direction)
    Ts = forward_kinematics(iiwa, q)
    dt = 0.01
    assert np.max(np.abs(np.diff(q, axis=0)) / (iiwa.velocity_limit_rad_s * dt)) > 10
    res = solve_path(iiwa, Ts, dt_s=dt, backend=backend)
    assert not res.ok and res.status == IKStatus.JOINT_LIMITS and res.failed_index == 1
    assert res.binding and all(b.startswith("joint ") and " window" in b for b in res.binding), res.binding
    psi = np.linspace(-math.pi, math.pi, 20001)
    k = res.failed_index
    q_best = joints_at(iiwa, Ts[k], psi, res.config)
    assert np.any(np.all((q_best >= iiwa.lower_rad) & (q_best <= iiwa.upper_rad), axis=1))   # within the limits
    for a in res.attempts:
        qs = joints_at(iiwa, Ts[a.failed_index], psi, a.config)
        for b in a.binding:
            if "outside its limits at every arm angle" in b:
                j = int(b.split()[1]) - 1
                inside = (qs[:, j] >= iiwa.lower_rad[j] - 1e-9) & (qs[:, j] <= iiwa.upper_rad[j] + 1e-9)
                assert not inside.any(), (a.config, b)
        if a.domain_empty:
            assert not np.any(np.all((qs >= iiwa.lower_rad) & (qs <= iiwa.upper_rad), axis=1)), a.config


@pytest.mark.parametrize("backend", BACKENDS)
def test_a_failure_at_point_0_names_the_limit_that_blocks(iiwa, backend):
    """The tool pointing down just above the base: no arm angle is within the limits (single solve:
    JOINT_LIMITS). The binding names the joint whose limit, left out alone, lets an arm angle through, checked
    on a dense scan (it said "several limits and windows together": the grid's joints were NaN there)."""
    T = np.eye(4)
    T[:3, :3] = np.diag([1.0, -1.0, -1.0])
    T[:3, 3] = [0.1, 0.0, 0.986]
    assert solve(iiwa, T).status == IKStatus.JOINT_LIMITS
    res = solve_path(iiwa, T[None], backend=backend)
    assert not res.ok and res.failed_index == 0 and res.binding, res.message
    psi = np.linspace(-math.pi, math.pi, 20001)
    named = [int(b.split()[1]) - 1 for b in res.binding if b.startswith("joint ") and " limit" in b]
    assert named, res.binding
    for j in named:
        keep = np.arange(7) != j
        unblocked = False
        for cfg in ALL_CONFIGS:
            qs = joints_at(iiwa, T, psi, tuple(cfg))
            inside = (qs >= iiwa.lower_rad - 1e-9) & (qs <= iiwa.upper_rad + 1e-9)
            assert not np.any(np.all(inside, axis=1))                  # truly blocked with every limit
            unblocked |= bool(np.any(np.all(inside[:, keep], axis=1)))
        assert unblocked, (j, res.binding)


@pytest.mark.parametrize("backend", BACKENDS)
def test_float32_rounded_poses_are_projected_and_solved(iiwa, backend):
    """Poses rounded to float32 (rotations orthonormal to ~1e-7, within the 1e-6 validity check): solve()
    projects them onto SO(3); solve_path raised RuntimeError (its 1e-9 FK verification of the motion against
    the unprojected poses). Now each such point is projected, listed, and said in the message."""
    from armangle_ik_ros.kinematics.solver import orthonormality_error, project_rotations

    q = np.array([0.1, 0.5, 0.2, 1.0, 0.3, 0.4, 0.5]) + np.outer(np.linspace(0.0, 0.2, 30), np.ones(7))
    Ts = forward_kinematics(iiwa, q).astype(np.float32).astype(float)
    rounded = np.flatnonzero(orthonormality_error(Ts) > 1e-12)
    assert rounded.size > 0
    res = solve_path(iiwa, Ts, dt_s=0.05, backend=backend)
    assert res.ok, res.message
    np.testing.assert_array_equal(res.rotations_projected, rounded)
    assert "nearest rotation" in res.message and f"{rounded.size} point" in res.message
    proj = Ts.copy()
    proj[rounded] = project_rotations(Ts[rounded])
    pos, ang = pose_error(proj, forward_kinematics(iiwa, res.q_rad))
    assert pos.max() <= 1e-9 and ang.max() <= 1e-9
    assert iiwa.within_limits(res.q_rad)
    pos, ang = pose_error(Ts, forward_kinematics(iiwa, res.q_rad))
    assert pos.max() <= 1e-6 and ang.max() <= 1e-6                   # the data's own rounding, no more
    with pytest.raises(ValueError, match="complex"):
        solve_path(iiwa, Ts.astype(complex), dt_s=0.05, backend=backend)


def test_elbow_beyond_its_limit_mid_path(iiwa):
    """Point 3 needs theta4 beyond its limit for every arm angle (theta4 does not depend on psi)."""
    q = np.tile(np.array([0.2, 0.5, 0.1, 1.2, 0.3, 0.6, 0.2]), (6, 1))
    q[:, 3] += np.array([0.0, 0.01, 0.02, 0.9, 0.03, 0.04])
    q[3, 3] = iiwa.upper_rad[3] + 0.1
    Ts = forward_kinematics(iiwa, q)
    res = solve_path(iiwa, Ts, dt_s=1.0)
    assert not res.ok and res.failed_index == 3 and res.proven_infeasible
    assert any("joint 4" in b for b in res.binding), res.binding
    _assert_prefix_is_a_motion(iiwa, Ts, res, 1.0)
    assert independent_reach(iiwa, Ts, (1, 1, 1), 1.0) == 3


@pytest.mark.parametrize("cfg", [(-1, 1, 1), (-1, -1, 1)])
def test_eq55_with_limits_005_deg_tighter_is_proven_impossible(humanoid, cfg):
    """The knife edge: 0.05 deg off Table 7's limits and no motion is left (joints 1 and 7 would have to
    turn through the +-180 deg cut at the end). 200 points, 0.05 s apart: the same circle, coarser."""
    arm = tight(humanoid, 0.05)
    Ts = eq55_circle(200)
    res = solve_path(arm, Ts, dt_s=0.05, config=cfg)
    assert not res.ok and res.proven_infeasible, res.message
    assert res.failed_index == 199
    assert any("joint 1" in b for b in res.binding) and any("joint 7" in b for b in res.binding), res.binding
    _assert_prefix_is_a_motion(arm, Ts, res, 0.05)
    assert independent_reach(arm, Ts, cfg, 0.05) is not None
    # ... and with Table 7's own limits the same circle is carried.
    assert_motion(humanoid, Ts, solve_path(humanoid, Ts, dt_s=0.05, config=cfg), 0.05)


def test_failure_reports_every_configuration(humanoid):
    arm = tight(humanoid, 0.05)
    Ts = eq55_circle(200)
    res = solve_path(arm, Ts, dt_s=0.05)
    assert not res.ok
    assert sorted(res.configs_tried) == sorted(tuple(int(c) for c in cfg) for cfg in ALL_CONFIGS)
    assert res.failed_index == max(a.failed_index for a in res.attempts)
    for a in res.attempts:
        assert str(a.config) in res.message and a.failed_index is not None
    _assert_prefix_is_a_motion(arm, Ts, res, 0.05)
    if res.proven_infeasible:
        assert all(a.proven for a in res.attempts)
        for a in res.attempts:
            if a.config not in ((-1, 1, 1), (-1, -1, 1)):     # those two: the test above
                assert independent_reach(arm, Ts, a.config, 0.05) is not None


def test_unreachable_point_stops_the_path_there(iiwa):
    Ts = eq54_circle()[:10].copy()
    Ts[6, :3, 3] = (3.0, 0.0, 0.4)
    res = solve_path(iiwa, Ts, dt_s=0.01)
    assert not res.ok and res.status == IKStatus.UNREACHABLE and res.failed_index == 6
    assert "out of reach" in res.message
    _assert_prefix_is_a_motion(iiwa, Ts, res, 0.01)


def test_a_grid_too_coarse_says_not_proven(iiwa, monkeypatch):
    """With only a 16-point grid and no refinement, a knife-edge motion may be missed: the failure must
    then say "not proven", never that no motion exists."""
    monkeypatch.setattr(trajectory_module, "GRID_LEVELS", (16,))
    rng = np.random.default_rng(11)
    q, Ts = _smooth_trajectory(iiwa, rng, 120, 0.01, 0.9)
    v_max = np.abs(np.diff(q, axis=0)).max(axis=0) / 0.01 / 0.9995
    res = solve_path(iiwa, Ts, dt_s=0.01, v_max_rad_s=v_max, config=config_of(q[0]))
    if res.ok:
        assert_motion(iiwa, Ts, res, 0.01, v_max=v_max)
    else:
        assert not res.proven_infeasible and "not proven" in res.message


# Back ends and the result's fields -----------------------------------------------------------------------------
@pytest.mark.skipif(not _path_fast.AVAILABLE, reason="numba not installed")
@pytest.mark.parametrize("case", ["eq54", "helix111", "eq55", "eq55_tight", "window_first"])
def test_backends_give_the_same_answers(iiwa, humanoid, case):
    if case == "eq54":
        args, kw = (iiwa, eq54_circle()[:80]), {"dt_s": 0.01}
    elif case == "helix111":
        args, kw = (iiwa, helix()[:60]), {"dt_s": 0.01, "config": (1, 1, 1)}
    elif case == "eq55":
        args, kw = (humanoid, eq55_circle(200)), {"dt_s": 0.05, "config": (-1, 1, 1)}
    elif case == "eq55_tight":
        args, kw = (tight(humanoid, 0.05), eq55_circle(200)), {"dt_s": 0.05, "config": (-1, -1, 1)}
    else:
        rng = np.random.default_rng(8)
        q, Ts = _smooth_trajectory(iiwa, rng, 40, 0.01, 0.5)
        args, kw = (iiwa, Ts), {"dt_s": 0.01, "q_start_rad": q[0] + 0.005, "window_first": True}
    a = solve_path(*args, backend="numba", **kw)
    b = solve_path(*args, backend="numpy", **kw)
    assert (a.backend, b.backend) == ("numba", "numpy")
    assert (a.ok, a.failed_index, a.config, a.proven_infeasible) == (b.ok, b.failed_index, b.config,
                                                                    b.proven_infeasible)
    assert a.psi_rad.shape == b.psi_rad.shape
    np.testing.assert_allclose(np.angle(np.exp(1j * (a.psi_rad - b.psi_rad))), 0.0, atol=1e-9)
    np.testing.assert_allclose(a.q_rad, b.q_rad, atol=1e-9)


def test_result_keeps_the_fields_the_node_reads(iiwa):
    Ts = eq54_circle()[:30]
    res = solve_path(iiwa, Ts, dt_s=0.01, keep_domains=True)
    assert res.ok and len(res.domains) == 30 and len(res.solve_time_s) == 30
    assert np.all(res.solve_time_s >= 0.0)
    for k in (0, 17, -1):
        assert res.domains[k].contains(res.psi_rad[k], 1e-9)      # windowed domain of each point
    assert res.max_joint_step_rad == pytest.approx(np.abs(np.diff(res.q_rad, axis=0)).max(), abs=1e-15)
    assert 0.0 < res.max_step_ratio <= 1.0 and res.config_changes == 0
    assert res.attempts[-1].config == res.config and res.attempts[-1].failed_index is None
    assert res.resolution_rad > 0.0 and res.backend in ("numba", "numpy")
    assert solve_path(iiwa, Ts, dt_s=0.01).domains == []
    fast = solve_path(iiwa, eq54_circle(1000)[:40:10], dt_s=0.01, keep_domains=True, config=(1, 1, 1))
    assert not fast.ok and len(fast.domains) == len(fast.q_rad) == fast.failed_index     # the solved prefix
    assert fast.domains[-1].contains(fast.psi_rad[-1], 1e-9)


def test_bad_input_is_refused(iiwa):
    Ts = eq54_circle()[:5]
    with pytest.raises(ValueError):
        solve_path(iiwa, Ts[0], dt_s=0.01)
    with pytest.raises(ValueError):
        solve_path(iiwa, Ts, dt_s=0.0)
    with pytest.raises(ValueError):
        solve_path(iiwa, Ts, dt_s=0.01, v_max_rad_s=np.zeros(7))
    # Wrong lengths and a negative first step said so (numpy's broadcast error; arcsin warnings before).
    with pytest.raises(ValueError, match="one duration or 5"):
        solve_path(iiwa, Ts, dt_s=np.full(3, 0.01))
    with pytest.raises(ValueError, match="one value or 7"):
        solve_path(iiwa, Ts, dt_s=0.01, v_max_rad_s=np.ones(6))
    with pytest.raises(ValueError, match=r"dt_s\[0\] >= 0"):
        solve_path(iiwa, Ts, dt_s=np.array([-0.01, 0.01, 0.01, 0.01, 0.01]))
    for bad in ((1, 0, 1), (1.9, 1, 1), (1, 1), (True, 1, 1)):        # True was taken as +1 (solve() refuses it)
        with pytest.raises(ValueError, match="config must be"):
            solve_path(iiwa, Ts, dt_s=0.01, config=bad)
    # Not real numbers: True was 1 s, a complex q_start lost its imaginary part with only a warning, a 6-value one
    # was numpy's reshape error.
    for kwargs, what in (({"dt_s": True}, "dt_s must be real"), ({"dt_s": 0.01 + 1j}, "dt_s must be real"),
                         ({"v_max_rad_s": 1.0 + 1j}, "v_max_rad_s must be real"),
                         ({"q_start_rad": iiwa.mid_rad + 0j}, "q_start_rad must be real"),
                         ({"q_start_rad": np.zeros(6)}, r"7 finite joint angles.*got shape \(6,\)")):
        with pytest.raises(ValueError, match=what):
            solve_path(iiwa, Ts, **{"dt_s": 0.01, **kwargs})
    with pytest.raises(ValueError):
        solve_path(iiwa, Ts, dt_s=0.01, backend="fortran")
    with pytest.raises(TypeError):
        solve_path(iiwa, Ts, dt_s=0.01, not_an_option=1)
    nan = Ts.copy()
    nan[2, 0, 3] = np.nan
    res = solve_path(iiwa, nan, dt_s=0.01)
    assert not res.ok and res.status == IKStatus.INVALID_INPUT and res.failed_index == 2


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("window_first", [False, True])
def test_a_motion_through_the_exact_shoulder_singularity_is_found(backend, window_first):
    """theta2 touches exactly 0 at one sample of a feasible motion (80 % of v_max dt): there only t1 + t3 is
    defined, and the path must take the split continuous with its neighbours (the fallback's t3 = 0 is
    ~0.4 rad away). It had come back JOINT_LIMITS at that sample, 'joint 1 window exceeded by every step'."""
    arm = ArmModel.preset("paper_sec7_1")
    qa = np.array([0.21, -0.11, -1.09, 0.05, -0.36, 0.18, 0.06])
    qb = np.array([0.69, 0.38, -0.57, 0.41, -0.39, 0.21, -0.06])
    t = np.linspace(-1.0, 1.0, 41)
    Q = qa + (t[:, None] + 1.0) / 2.0 * (qb - qa)
    Q[:, 1] = 0.15 * t**2
    Ts = forward_kinematics(arm, Q)
    dt = 0.0116382
    w = arm.velocity_limit_rad_s * dt
    assert np.all(np.abs(np.diff(Q, axis=0)) <= w) and Q[20, 1] == 0.0
    res = solve_path(arm, Ts, dt_s=dt, q_start_rad=Q[0] if window_first else None, window_first=window_first,
                     backend=backend)
    assert res.ok, res.message
    q = res.q_rad
    pos, ang = pose_error(Ts, forward_kinematics(arm, q))
    assert pos.max() <= 1e-9 and ang.max() <= 1e-9, (pos.max(), ang.max())
    assert np.all(q >= arm.lower_rad) and np.all(q <= arm.upper_rad)
    assert np.all(np.abs(np.diff(q, axis=0)) <= w)
    assert res.max_step_ratio <= 1.0 and res.config_changes == 0
    if window_first:
        assert np.all(np.abs(q[0] - Q[0]) <= w)


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("dt_s", [0.02, 0.2, 1.0])
def test_a_slowly_stamped_path_does_not_swing_the_elbow(iiwa, backend, dt_s):
    """The step cost was scaled by the whole window v_max dt: on a path stamped 1 s apart a joint step cost next
    to nothing, and the configuration objective alone chose each point (0.89 rad steps, 0.128 at 0.2 s, on a
    motion whose own joints step 0.016 rad). Scaled by v_max * min(dt, STEP_COST_DT_CAP_S) the path stays with
    the motion at any stamp spacing."""
    qa = np.array([1.05, 1.66, 2.08, 1.15, 1.32, -0.35, 0.69])
    qb = np.array([0.73, 1.92, 2.34, 1.37, 1.26, -0.47, 0.61])
    Q = qa + np.linspace(0.0, 1.0, 21)[:, None] * (qb - qa)
    Ts = forward_kinematics(iiwa, Q)
    res = solve_path(iiwa, Ts, dt_s=dt_s, backend=backend)
    assert res.ok, res.message
    assert np.max(np.linalg.norm(forward_kinematics(iiwa, res.q_rad)[:, :3, 3] - Ts[:, :3, 3], axis=1)) <= 1e-9
    assert np.all(res.q_rad >= iiwa.lower_rad - 1e-12) and np.all(res.q_rad <= iiwa.upper_rad + 1e-12)
    assert np.max(np.abs(np.diff(res.q_rad, axis=0))) <= 0.03


def _held_singular_motion(which, n):
    """A motion with t2 (which=1) or t6 (which=5) exactly 0 at every point while the joints around it move: every
    point is a singular touching point, where only t1 + t3 (t5 + t7) is defined."""
    t = np.linspace(0.0, 1.0, n)[:, None]
    if which == 1:
        qa = np.array([0.0, 0.0, 0.0, 1.2, 0.2, 0.5, 0.0])
        qb = np.array([0.5, 0.0, -0.3, 1.2, 0.2, 0.5, 0.0])
    else:
        qa = np.array([0.2, 0.5, 0.0, -1.0, 0.0, 0.0, 0.0])
        qb = np.array([0.2, 0.5, 0.1, -1.0, 0.6, 0.0, -0.6])
    return qa + t * (qb - qa)


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("which", [1, 5])
def test_a_motion_held_at_the_exact_singularity_is_found(iiwa, backend, which):
    """t2 (t6) held at exactly 0 along the whole path (a move about the home posture): every point's layer gains
    the singular candidates, one per reachable parent, and the path through them is a motion. (On the compiled
    back end the singular layers used numpy's relax: 7 s for 300 such points, 0.35 s with the kernel's.)"""
    Q = _held_singular_motion(which, 40)
    Ts = forward_kinematics(iiwa, Q)
    assert np.all(Q[:, which] == 0.0)
    res = solve_path(iiwa, Ts, dt_s=0.01, backend=backend)
    assert_motion(iiwa, Ts, res, 0.01)


@pytest.mark.skipif(not _path_fast.AVAILABLE, reason="numba not installed")
@pytest.mark.parametrize("which", [1, 5])
def test_backends_agree_on_a_motion_held_at_the_exact_singularity(iiwa, which):
    Ts = forward_kinematics(iiwa, _held_singular_motion(which, 40))
    a = solve_path(iiwa, Ts, dt_s=0.01, backend="numba")
    b = solve_path(iiwa, Ts, dt_s=0.01, backend="numpy")
    assert (a.ok, a.config) == (b.ok, b.config)
    np.testing.assert_allclose(np.angle(np.exp(1j * (a.psi_rad - b.psi_rad))), 0.0, atol=1e-9)
    np.testing.assert_allclose(a.q_rad, b.q_rad, atol=1e-9)
