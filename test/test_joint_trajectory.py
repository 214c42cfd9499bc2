"""Joint trajectories without a ROS graph: checks and their codes, tolerances, timing and samples
(node/joint_trajectory.py), the worker's joint stream (path_runner.MotionWorker.submit_joints) and the
simulator's slowed / stuck joint."""
from __future__ import annotations

import threading
import time
from types import SimpleNamespace

import numpy as np
import pytest
from builtin_interfaces.msg import Time
from hypothesis import given, settings
from hypothesis import strategies as st
from trajectory_msgs.msg import JointTrajectory

from armangle_ik_ros.kinematics import ArmModel
from armangle_ik_ros.node import joint_trajectory as jt
from armangle_ik_ros.node.conversions import fill_joint_trajectory, seconds_to_duration
from armangle_ik_ros.node.parameters import ParameterError, default_values, params_from_values

ARM = ArmModel.preset("iiwa14")
NAMES = list(ARM.joint_names)
VMAX = ARM.velocity_limit_rad_s
OPTIONS = params_from_values({}).trajectory


def _msg(points, names=NAMES, velocities=None):
    """A JointTrajectory of (time_from_start_s, positions) points, optionally with velocities."""
    msg = fill_joint_trajectory(JointTrajectory(), names, Time(), "", [q for _, q in points], [t for t, _ in points])
    for p, v in zip(msg.points, [] if velocities is None else velocities, strict=velocities is not None):
        p.velocities = [float(x) for x in v]
    return msg


def _read(msg):
    return jt.trajectory_from_msg(msg, NAMES, ARM.lower_rad, ARM.upper_rad, VMAX)


def _q(k):
    return ARM.mid_rad + k * ARM.half_range_rad * np.array([1, 0.5, -1, 1, 0.5, -0.5, 1.0])


def test_names_are_mapped_by_joint_names():
    order = [6, 2, 0, 5, 1, 4, 3]
    q = _q(0.2)
    msg = _msg([(1.0, q[order])], names=[NAMES[i] for i in order])
    traj = _read(msg)
    np.testing.assert_array_equal(traj.q_rad[0], q)
    assert traj.v_rad_s is None and traj.duration_s == 1.0 and traj.stamp_ns == 0


@pytest.mark.parametrize("names, words", [
    ([*NAMES[:6], "wrist"], ["unknown joint(s) ['wrist']", f"missing joint(s) ['{NAMES[6]}']"]),
    (NAMES[:6], [f"missing joint(s) ['{NAMES[6]}']"]),
    ([*NAMES, NAMES[0]], [f"named twice ['{NAMES[0]}']"]),
])
def test_wrong_names_are_invalid_joints(names, words):
    with pytest.raises(jt.TrajectoryRejected) as err:
        _read(_msg([(1.0, np.zeros(len(names)))], names=names))
    assert err.value.code == jt.INVALID_JOINTS
    for w in words:
        assert w in str(err.value)


def _bad(points, **fields):
    """Points with one field of point 0 replaced."""
    msg = _msg(points)
    for name, value in fields.items():
        setattr(msg.points[0], name, value)
    return msg


@pytest.mark.parametrize("make, words", [
    (lambda: _msg([]), "no points"),
    (lambda: _msg([(1.0, _q(0.1)), (1.0, _q(0.2))]), "times must increase: point 1"),
    (lambda: _msg([(1.0, _q(0.1)), (0.5, _q(0.2))]), "times must increase: point 1"),
    (lambda: _msg([(1.0, np.where(np.arange(7) == 3, ARM.upper_rad + 1e-6, _q(0.1)))]),
     f"joint {NAMES[3]} at"),
    (lambda: _msg([(1.0, np.full(7, np.nan))]), "positions not finite"),
    (lambda: _msg([(1.0, _q(0.1))], velocities=[VMAX * 1.01]), "velocity"),
    (lambda: _bad([(1.0, _q(0.1))], effort=[1.0] * 7), "effort is not supported"),
    (lambda: _bad([(1.0, _q(0.1))], positions=[0.0] * 6), "6 positions for 7 joints"),
    (lambda: _bad([(1.0, _q(0.1))], accelerations=[0.0] * 3), "3 accelerations"),
    (lambda: _bad([(1.0, _q(0.1)), (2.0, _q(0.2))], velocities=[0.0] * 7), "point 1 has no velocities while"),
])
def test_bad_trajectories_are_invalid_goals(make, words):
    with pytest.raises(jt.TrajectoryRejected) as err:
        _read(make())
    assert err.value.code == jt.INVALID_GOAL
    assert words in str(err.value)


def _goal(path=(), goal=(), goal_time_s=0.0):
    from builtin_interfaces.msg import Duration as D

    tol = lambda name, p, v=0.0, a=0.0: SimpleNamespace(name=name, position=p, velocity=v, acceleration=a)  # noqa: E731
    return SimpleNamespace(path_tolerance=[tol(*t) for t in path], goal_tolerance=[tol(*t) for t in goal],
                           goal_time_tolerance=seconds_to_duration(goal_time_s, D()))


def test_tolerances_over_the_defaults():
    tol = jt.tolerances_from_goal(_goal(path=[(NAMES[1], 0.3, 0.5), (NAMES[2], -1.0)],
                                        goal=[(NAMES[6], 0.01, 0.0, 2.0)], goal_time_s=1.5), NAMES, OPTIONS)
    expect_path = np.full(7, OPTIONS.path_tolerance_rad)
    expect_path[1], expect_path[2] = 0.3, np.inf
    np.testing.assert_array_equal(tol.path_position_rad, expect_path)
    assert tol.path_velocity_rad_s[1] == 0.5 and np.isinf(np.delete(tol.path_velocity_rad_s, 1)).all()
    assert tol.goal_position_rad[6] == 0.01 and tol.goal_position_rad[0] == OPTIONS.goal_tolerance_rad
    assert np.all(tol.goal_velocity_rad_s == OPTIONS.stopped_velocity_tolerance_rad_s)
    assert tol.goal_time_s == 1.5 and tol.acceleration_ignored == (NAMES[6],)
    assert jt.tolerances_from_goal(_goal(), NAMES, OPTIONS).goal_time_s == OPTIONS.goal_time_tolerance_s
    with pytest.raises(jt.TrajectoryRejected) as err:
        jt.tolerances_from_goal(_goal(goal=[("elbow", 0.1)]), NAMES, OPTIONS)
    assert err.value.code == jt.INVALID_JOINTS and "'elbow'" in str(err.value)
    with pytest.raises(jt.TrajectoryRejected) as err:
        jt.tolerances_from_goal(_goal(path=[(NAMES[0], -0.5)]), NAMES, OPTIONS)
    assert err.value.code == jt.INVALID_GOAL and "-0.5" in str(err.value)


def test_violations_name_the_worst_joint():
    tol = jt.tolerances_from_goal(_goal(path=[(NAMES[4], 0.05)]), NAMES, OPTIONS)
    desired, zero = _q(0.1), np.zeros(7)
    actual = desired.copy()
    assert jt.path_violation(tol, NAMES, desired, zero, actual, zero, 0.5) is None
    actual[4] += 0.06          # 1.2x its tolerance
    actual[0] += 0.09          # 0.9x the default
    text = jt.path_violation(tol, NAMES, desired, zero, actual, zero, 0.5)
    assert text.startswith(f"joint {NAMES[4]} position error 0.06") and "0.05 rad" in text and "t = 0.500 s" in text
    assert jt.goal_violation(tol, NAMES, desired, desired, zero) is None
    moving = zero.copy()
    moving[2] = 2 * OPTIONS.stopped_velocity_tolerance_rad_s
    assert f"joint {NAMES[2]} velocity" in jt.goal_violation(tol, NAMES, desired, desired, moving)


@settings(max_examples=30, deadline=None)
@given(st.lists(st.floats(0.05, 1.0), min_size=2, max_size=6), st.integers(0, 2**31 - 1))
def test_hermite_segments_pass_through_points_with_their_velocities(steps, seed):
    rng = np.random.default_rng(seed)
    t = np.concatenate([[0.0], np.cumsum(steps)])
    q = rng.uniform(-1, 1, (len(t), 7))
    v = rng.uniform(-1, 1, (len(t), 7))
    timed = jt.TimedTrajectory(t, q, v)
    qq, vv, _ = timed.at(t)
    np.testing.assert_allclose(qq, q, atol=1e-12)
    np.testing.assert_allclose(vv, v, atol=1e-9)
    # Velocity and acceleration are the derivatives of position (central differences inside segments).
    tm = 0.5 * (t[:-1] + t[1:])
    h = 1e-6
    qa, va, aa = timed.at(tm)
    np.testing.assert_allclose((timed.at(tm + h)[0] - timed.at(tm - h)[0]) / (2 * h), va, atol=1e-5)
    np.testing.assert_allclose((timed.at(tm + h)[1] - timed.at(tm - h)[1]) / (2 * h), aa, atol=1e-3)
    # After the end: at rest at the last point.
    q_end, v_end, a_end = timed.at(t[-1] + 1.0)
    np.testing.assert_array_equal(q_end, q[-1])
    assert not v_end.any() and not a_end.any()


def test_positions_only_are_joined_linearly():
    timed = jt.TimedTrajectory(np.array([0.0, 2.0]), np.vstack([np.zeros(7), np.ones(7)]), None)
    q, v, a = timed.at(0.5)
    np.testing.assert_allclose(q, 0.25)
    np.testing.assert_allclose(v, 0.5)
    assert not a.any()


def _plan(msg, q_start, dt_s=0.01):
    return jt.plan_stream(_read(msg), q_start, dt_s, ARM.lower_rad, ARM.upper_rad, VMAX, OPTIONS.start_tolerance_rad,
                          NAMES)


def test_stream_starts_where_the_arm_is_and_ends_on_the_last_point():
    q_here, q_goal = _q(0.0), _q(0.2)
    plan = _plan(_msg([(1.0, _q(0.1)), (2.0, q_goal)]), q_here)
    assert plan.prepended_start and plan.duration_s == 2.0
    np.testing.assert_array_equal(plan.sample_q_rad[0], q_here)
    np.testing.assert_array_equal(plan.sample_q_rad[-1], q_goal)
    assert plan.sample_t_s[-1] == 2.0 and np.allclose(np.diff(plan.sample_t_s), 0.01)
    np.testing.assert_allclose(plan.trajectory.at(1.0)[0], _q(0.1), atol=1e-12)
    # A point at t = 0 must be where the arm is; within start_tolerance_rad it is taken as is.
    near = q_here + 0.5 * OPTIONS.start_tolerance_rad
    plan = _plan(_msg([(0.0, near), (1.0, q_goal)]), q_here)
    assert not plan.prepended_start and np.array_equal(plan.sample_q_rad[0], near)
    with pytest.raises(jt.TrajectoryRejected, match="starts at t = 0") as err:
        _plan(_msg([(0.0, q_here + 2 * OPTIONS.start_tolerance_rad), (1.0, q_goal)]), q_here)
    assert err.value.code == jt.INVALID_GOAL


def test_stream_refuses_what_the_arm_cannot_follow():
    q_here = _q(0.0)
    # Faster than v_max on the way from the arm's position: the factor it would take is named.
    far = _q(0.5)
    need = np.max(np.abs(far - q_here) / VMAX)
    with pytest.raises(jt.TrajectoryRejected, match="too fast") as err:
        _plan(_msg([(0.5 * need, far)]), q_here)
    assert err.value.code == jt.INVALID_GOAL and "from the arm's position" in str(err.value)
    assert _plan(_msg([(1.1 * need, far)]), q_here).duration_s == pytest.approx(1.1 * need)
    # Cubic segments that swing past a limit between points: joint 4 passes 2 mrad below its limit still
    # going up at 0.05 rad/s, and overshoots by about 4 mrad before it turns back.
    q_low, q_high = q_here.copy(), q_here.copy()
    q_low[3], q_high[3] = ARM.upper_rad[3] - 0.01, ARM.upper_rad[3] - 0.002
    v_up = np.zeros(7)
    v_up[3] = 0.05
    swing = _msg([(0.0, q_low), (1.0, q_high), (2.0, q_low)], velocities=[np.zeros(7), v_up, np.zeros(7)])
    with pytest.raises(jt.TrajectoryRejected, match=f"leaves the limits of joint {NAMES[3]}"):
        _plan(swing, q_low)
    with pytest.raises(jt.TrajectoryRejected, match="not known yet"):
        _plan(_msg([(1.0, q_high)]), None)


def test_trajectory_parameters_are_checked():
    values = default_values(ARM)
    for name, bad in (("trajectory.feedback_rate_hz", 5.0), ("trajectory.path_tolerance_rad", 0.0),
                      ("trajectory.action_name", "has space"), ("trajectory.stream_rate_hz", -1.0)):
        with pytest.raises(ParameterError, match=name.replace(".", r"\.")):
            params_from_values({**{k: v for k, v in values.items() if k.startswith("trajectory.")}, name: bad})


# The worker's joint stream (no ROS) --------------------------------------------------------------------
class _Bridge:
    def __init__(self):
        self.sent, self.times = [], []

    def command(self, q):
        self.sent.append(np.array(q))
        self.times.append(time.monotonic())

    def commanded(self):
        return self.sent[-1] if self.sent else np.full(7, np.nan)

    def measured(self):
        return None


def _worker():
    from armangle_ik_ros.node.path_runner import MotionWorker

    p = params_from_values({})
    bridge = _Bridge()
    w = MotionWorker(ARM, p.solver, p.can.v_max_rad_s, bridge, on_report=lambda r: None, on_command=lambda q: None,
                     on_trajectory=lambda q, t: None, solver_process=False)
    w.start()
    return w, bridge


def test_worker_streams_joint_setpoints_on_time_and_stops_on_request():
    w, bridge = _worker()
    try:
        assert w.ready.wait(60.0)
        q = np.linspace(_q(0.0), _q(0.1), 21)
        due = np.arange(21) * 0.02
        started, done = [], threading.Event()
        reports = []
        w.submit_joints(q, due, on_done=lambda r: (reports.append(r), done.set()), on_start=started.append)
        assert done.wait(10.0) and reports[0].ok, reports
        np.testing.assert_array_equal(np.array(bridge.sent), q)
        # Set-point i goes out when set-point i-1 is due (never late by more than scheduling noise).
        sent_at = np.array(bridge.times) - started[0]
        assert np.all(sent_at[1:] >= due[:-1] - 1e-3)
        # stop_job: no further set-points; a token of another job is ignored.
        n0 = len(bridge.sent)
        done.clear()
        token = w.submit_joints(q[::-1], np.arange(21) * 0.05, on_done=lambda r: (reports.append(r), done.set()))
        deadline = time.monotonic() + 10.0
        while len(bridge.sent) < n0 + 2 and time.monotonic() < deadline:
            time.sleep(0.005)
        w.stop_job(object())
        w.stop_job(token)
        assert done.wait(5.0) and reports[-1].status == "CANCELLED"
        assert 1 <= len(bridge.sent) - n0 < 21
    finally:
        w.stop()


def test_a_newer_target_ends_a_joint_stream():
    w, bridge = _worker()
    try:
        assert w.ready.wait(60.0)
        done = threading.Event()
        reports = []
        w.submit_joints(np.linspace(_q(0.0), _q(0.1), 50), np.arange(50) * 0.05,
                        on_done=lambda r: (reports.append(r), done.set()))
        time.sleep(0.2)
        from armangle_ik_ros.kinematics import forward_kinematics

        w.submit_pose(forward_kinematics(ARM, _q(0.2)))
        assert done.wait(10.0) and reports[0].status == "CANCELLED" and "newer target" in reports[0].message
    finally:
        w.stop()


# The simulator's slowed and stuck joint ----------------------------------------------------------------
def test_simulator_slowed_and_stuck_joint():
    can = pytest.importorskip("can")
    from armangle_ik_ros.can_bridge import BridgeConfig, CanBridge
    from armangle_ik_ros.mrj_sim import MrjSimulator

    sim_bus = can.Bus(interface="virtual", channel="slow_joint_test")
    bus = can.Bus(interface="virtual", channel="slow_joint_test")
    sim = MrjSimulator(sim_bus, ARM).start()
    try:
        with CanBridge(bus, ARM, BridgeConfig(feedback_timeout_cycles=40, watchdog_ms=500)) as bridge:
            bridge.enable(timeout_s=5.0)
            q0 = bridge.measured().position_rad.copy()
            sim.slow_joint(2, 0.1)
            sim.slow_joint(5, 0.0)
            target = q0 + 0.2
            t0 = time.monotonic()
            bridge.command(target)
            deadline = t0 + 10.0
            while abs(sim.position_rad()[0] - target[0]) > 1e-4 and time.monotonic() < deadline:
                time.sleep(0.01)
            q, elapsed = sim.position_rad(), time.monotonic() - t0
            assert abs(q[0] - target[0]) <= 1e-4                             # a healthy joint got there
            assert 0.0 < q[1] - q0[1] <= 0.1 * VMAX[1] * elapsed + 1e-3     # a tenth of its speed at most
            assert abs(q[4] - q0[4]) < 1e-9                                   # stuck
            assert bridge.state.name == "ENABLED", bridge.last_fault          # and nothing tells the bridge
            sim.clear_injections()
            while np.max(np.abs(sim.position_rad() - target)) > 1e-4 and time.monotonic() < deadline:
                time.sleep(0.01)
            assert np.max(np.abs(sim.position_rad() - target)) <= 1e-4
            with pytest.raises(ValueError):
                sim.slow_joint(1, 1.5)
    finally:
        sim.stop()
        sim_bus.shutdown()
        bus.shutdown()


def test_a_single_point_here_is_one_sample():
    q_here = _q(0.1)
    plan = _plan(_msg([(0.0, q_here)]), q_here)
    assert plan.duration_s == 0.0 and plan.sample_t_s.tolist() == [0.0]
    np.testing.assert_array_equal(plan.sample_q_rad, [q_here])
