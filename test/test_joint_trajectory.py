"""Joint trajectories without a ROS graph: checks and their codes, tolerances, the points to time
(node/joint_trajectory.py); their timing by the motion layer (trajectory_executor.MotionExecutor.time); the worker's
joint-trajectory job (path_runner.MotionWorker.submit_joint_trajectory) against a recording bridge and against the
real bridge and simulator on a virtual bus (the wire within the limits, a controlled stop, a FAULT); the
simulator's slowed / stuck joint."""
from __future__ import annotations

import math
import threading
import time
from types import SimpleNamespace

import numpy as np
import pytest
from builtin_interfaces.msg import Time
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
    (lambda: _bad([(1.0, _q(0.1))], accelerations=[math.nan] * 7), "point 0: accelerations not finite"),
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


def _points(msg, q_measured, q_reference=None):
    return jt.points_to_time(_read(msg), q_measured, q_reference, OPTIONS.start_tolerance_rad, NAMES)


def test_points_start_where_the_arm_is():
    q_meas, q_goal = _q(0.0), _q(0.2)
    q_ref = q_meas + 1e-4                          # the stream's reference: the servo lags it a little
    pts = _points(_msg([(1.0, _q(0.1)), (2.0, q_goal)]), q_meas, q_ref)
    assert pts.prepended_start and pts.time_s.tolist() == [0.0, 1.0, 2.0] and pts.duration_s == 2.0
    np.testing.assert_array_equal(pts.q_rad[0], q_ref)                  # reached from where the stream is
    np.testing.assert_array_equal(pts.final_q_rad, q_goal)
    np.testing.assert_array_equal(_points(_msg([(1.0, q_goal)]), q_meas).q_rad[0], q_meas)   # no stream yet
    # A point at t = 0 must be where the arm is; within start_tolerance_rad it is taken as is.
    near = q_meas + 0.5 * OPTIONS.start_tolerance_rad
    pts = _points(_msg([(0.0, near), (1.0, q_goal)]), q_meas, q_ref)
    assert not pts.prepended_start and np.array_equal(pts.q_rad[0], near) and pts.time_s.tolist() == [0.0, 1.0]
    with pytest.raises(jt.TrajectoryRejected, match="starts at t = 0") as err:
        _points(_msg([(0.0, q_meas + 2 * OPTIONS.start_tolerance_rad), (1.0, q_goal)]), q_meas, q_ref)
    assert err.value.code == jt.INVALID_GOAL
    with pytest.raises(jt.TrajectoryRejected, match="not known yet"):
        _points(_msg([(1.0, q_goal)]), None)


# Timing (the motion layer) and the worker's job, against a recording bridge ----------------------------
class RecordingBridge:
    """Plays a followed path in wall time, one sample per period, as the stream would; a perfect arm (measured =
    reference). stop_motion() holds where the path was; a FAULT freezes the reference, as the real bridge's."""

    def __init__(self, q_here):
        from armangle_ik_ros.can_bridge import CanBridge

        real = CanBridge(None, ARM)                # limits and period only, no bus
        self.planning_limits, self.limits, self.period_s = real.planning_limits, real.limits, real.period_s
        self.state, self.last_fault = SimpleNamespace(name="ENABLED"), None
        self.paths, self.stops, self.targets = [], 0, []
        self._lock = threading.Lock()
        self._q = np.array(q_here, dtype=float)
        self._path = None                          # (id, SampledPath, start time)

    def _sample(self):
        """Caller holds _lock: the sample being played (updates the hold position at the end)."""
        if self._path is None:
            return None
        path_id, path, t0 = self._path
        k = int((time.monotonic() - t0) / self.period_s)
        if self.state.name != "ENABLED":
            k = self._frozen_k
        self._frozen_k = k
        if k >= len(path.q_rad) - 1:
            self._q, self._path = path.q_rad[-1].copy(), None
            return None
        return path_id, k, path

    def follow(self, path):
        with self._lock:
            self.paths.append(path)
            self._path = (len(self.paths), path, time.monotonic())
            return len(self.paths)

    def path_progress(self, path_id):
        with self._lock:
            now = self._sample()
            return None if now is None or now[0] != path_id else now[1]

    def stop_motion(self):
        with self._lock:
            now = self._sample()
            if now is not None:
                self._q = now[2].q_rad[now[1]].copy()
            self._path = None
            self.stops += 1
        return 0.0

    def command(self, q):
        with self._lock:
            self._path, self._q = None, np.array(q, dtype=float)
            self.targets.append(self._q.copy())

    def reference(self):
        from armangle_ik_ros.motion import Mode, Reference

        with self._lock:
            now = self._sample()
            zero = np.zeros(7)
            if now is None:
                ref = Reference(self._q.copy(), zero, zero, Mode.HOLD, 0)
            else:
                path_id, k, path = now
                ref = Reference(path.q_rad[k], path.v_rad_s[k], path.a_rad_s2[k], Mode.PATH, k, path_id, k)
        return SimpleNamespace(reference=ref, stamp_s=time.monotonic())

    @property
    def stats(self):
        return {"late_cycles": 0}

    def commanded(self):
        return self.reference().reference.position_rad

    def measured(self):
        return SimpleNamespace(position_rad=self.commanded(), velocity_rad_s=np.zeros(7), stamp_s=np.zeros(7))


def _worker(bridge, path_timing="retime"):
    from armangle_ik_ros.node.path_runner import MotionWorker
    from armangle_ik_ros.node.trajectory_executor import MotionExecutor

    p = params_from_values({})
    out = SimpleNamespace(reports=[], targets=[], trajectories=[])
    w = MotionWorker(ARM, p.solver, p.can.v_max_rad_s, bridge, on_report=out.reports.append,
                     on_command=out.targets.append, on_trajectory=lambda q, t: out.trajectories.append((q, t)),
                     solver_process=False, path_timing=path_timing)
    w.start()
    assert w.ready.wait(120.0)
    return w, MotionExecutor(w, bridge), out


def _wait(pred, timeout_s=10.0):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and not pred():
        time.sleep(0.005)
    return pred()


def test_stamps_are_kept_when_the_limits_allow_them():
    from armangle_ik_ros.motion import discrete_ratios

    bridge = RecordingBridge(_q(0.0))
    w, executor, _ = _worker(bridge)
    try:
        timed = executor.time(_read(_msg([(1.0, _q(0.05)), (2.0, _q(0.1))])), OPTIONS.start_tolerance_rad, NAMES)
        s = timed.sampled
        assert s.stamps_kept and timed.retime_factor == 1.0 and timed.timing == "stamps kept"
        np.testing.assert_allclose(s.point_time_s, [0.0, 1.0, 2.0], atol=1e-12)
        # The samples pass the points at their stamps, start at the reference and end at rest on the last point.
        np.testing.assert_allclose(s.q_rad[s.point_sample()], [_q(0.0), _q(0.05), _q(0.1)], atol=1e-12)
        assert not s.v_rad_s[-1].any() and s.duration_s == pytest.approx(2.0)
        rv, ra = discrete_ratios(s.q_rad, s.dt_s, bridge.planning_limits)
        assert rv <= 1.0 and ra <= 1.0
    finally:
        w.stop()


@pytest.mark.parametrize("policy", ["retime", "reject"])
def test_too_fast_is_retimed_or_rejected_as_path_timing_says(policy):
    from armangle_ik_ros.motion import discrete_ratios

    bridge = RecordingBridge(_q(0.0))
    w, executor, _ = _worker(bridge, path_timing=policy)
    try:
        far = _q(0.5)
        need_s = float(np.max(np.abs(far - _q(0.0)) / ARM.velocity_limit_rad_s))   # at v_max all the way
        msg = _msg([(0.5 * need_s, far)])
        if policy == "reject":
            with pytest.raises(jt.TrajectoryRejected, match="too fast") as err:
                executor.time(_read(msg), OPTIONS.start_tolerance_rad, NAMES)
            assert err.value.code == jt.INVALID_GOAL and "rejected" in str(err.value)
            return
        timed = executor.time(_read(msg), OPTIONS.start_tolerance_rad, NAMES)
        assert timed.retime_factor > 2.0 and "retimed" in timed.timing and timed.duration_s > need_s
        rv, ra = discrete_ratios(timed.sampled.q_rad, timed.sampled.dt_s, bridge.planning_limits)
        assert rv <= 1.0 and ra <= 1.0
        np.testing.assert_array_equal(timed.sampled.q_rad[-1], far)
    finally:
        w.stop()


def test_a_joint_that_ends_on_its_limit_is_not_swung_past_it():
    """Through (0, low), (1, high), (2, high) the C2 spline swings about 11 % of the step past `high` before it
    settles: with `high` 2 mrad below joint 4's upper limit and a 0.1 rad step, past the limit (such a
    trajectory was refused, INVALID_GOAL). Joint 4 now follows the shape-preserving cubic through its points:
    accepted, within the limits, through the points at their stamps."""
    from scipy.interpolate import CubicSpline

    from armangle_ik_ros.motion import discrete_ratios

    q_low = _q(0.0).copy()
    q_low[3] = ARM.upper_rad[3] - 0.1
    q_high = q_low.copy()
    q_high[3] = ARM.upper_rad[3] - 0.002
    c2 = CubicSpline([0.0, 1.0, 2.0], [q_low[3], q_high[3], q_high[3]], bc_type="clamped")
    assert c2(np.linspace(0.0, 2.0, 20001)).max() > ARM.upper_rad[3]       # what the old interpolation did
    bridge = RecordingBridge(q_low)
    w, executor, _ = _worker(bridge)
    try:
        timed = executor.time(_read(_msg([(1.0, q_high), (2.0, q_high)])), OPTIONS.start_tolerance_rad, NAMES)
        s = timed.sampled
        assert s.q_rad[:, 3].max() <= q_high[3] and np.all(s.q_rad <= ARM.upper_rad)
        np.testing.assert_allclose(s.q_rad[s.point_sample()], [q_low, q_high, q_high], atol=1e-12)
        rv, ra = discrete_ratios(s.q_rad, s.dt_s, bridge.planning_limits)
        assert rv <= 1.0 and ra <= 1.0
    finally:
        w.stop()


def test_one_point_here_is_held():
    bridge = RecordingBridge(_q(0.1))
    w, executor, _ = _worker(bridge)
    try:
        near = _q(0.1) + 0.5 * OPTIONS.start_tolerance_rad
        timed = executor.time(_read(_msg([(0.0, near)])), OPTIONS.start_tolerance_rad, NAMES)
        # Two samples at the point: the bridge's approach (a jerk-limited move) takes the arm the rest of the way.
        np.testing.assert_array_equal(timed.sampled.q_rad, [near, near])
        assert timed.retime_factor == 1.0 and not timed.sampled.v_rad_s.any()
    finally:
        w.stop()


def test_trajectory_parameters_are_checked():
    values = default_values(ARM)
    for name, bad in (("trajectory.feedback_rate_hz", 5.0), ("trajectory.path_tolerance_rad", 0.0),
                      ("trajectory.action_name", "has space")):
        with pytest.raises(ParameterError, match=name.replace(".", r"\.")):
            params_from_values({**{k: v for k, v in values.items() if k.startswith("trajectory.")}, name: bad})


def test_worker_follows_a_joint_trajectory_and_publishes_its_points():
    bridge = RecordingBridge(_q(0.0))
    w, executor, out = _worker(bridge)
    try:
        timed = executor.time(_read(_msg([(0.3, _q(0.05)), (0.6, _q(0.1))])), OPTIONS.start_tolerance_rad, NAMES)
        t0 = time.monotonic()
        execution = executor.start(timed)
        assert execution.done.wait(10.0) and execution.report.ok, execution.report
        assert execution.started.is_set() and execution.path_id == 1 and bridge.paths == [timed.sampled]
        assert execution.end_s - t0 >= timed.duration_s - 0.02          # when the stream passed the last sample
        # joint_target: the trajectory's points (not the arm's start); planned_trajectory: all, with their times.
        np.testing.assert_array_equal(np.array(out.targets), [_q(0.05), _q(0.1)])
        q, t = out.trajectories[-1]
        np.testing.assert_array_equal(q, timed.points.q_rad)
        np.testing.assert_allclose(t, [0.0, 0.3, 0.6], atol=1e-12)
        assert "joint trajectory of 2 points streamed (its stamps kept)" in execution.report.message
        assert w.stats["joint_trajectories"] == 1 and bridge.stops == 0
    finally:
        w.stop()


def test_a_joint_trajectory_timed_before_a_disable_and_enable_is_not_streamed():
    """The goal's bridge state is taken before its timing (which can wait minutes for the solver's warm-up): a
    disable (or fault) and an enable in between, the bridge ENABLED at both ends, and it is refused, not streamed."""
    bridge = RecordingBridge(_q(0.0))
    bridge.enable_count = 1
    w, executor, out = _worker(bridge)
    try:
        timed = executor.time(_read(_msg([(0.3, _q(0.05)), (0.6, _q(0.1))])), OPTIONS.start_tolerance_rad, NAMES)
        assert timed.bridge_epoch == ("ENABLED", 1)
        bridge.enable_count = 2                       # disable ... enable, meanwhile
        execution = executor.start(timed)
        assert execution.done.wait(10.0) and not execution.report.ok
        assert execution.report.status == "BRIDGE_REFUSED", execution.report.message
        assert "before the bridge was disabled (or faulted) and enabled again" in execution.report.message
        assert bridge.paths == [] and out.targets == []
    finally:
        w.stop()


def test_stop_and_newer_targets_end_a_joint_trajectory_with_a_controlled_stop():
    from armangle_ik_ros.kinematics import forward_kinematics

    bridge = RecordingBridge(_q(0.0))
    w, executor, out = _worker(bridge)
    try:
        slow = _read(_msg([(5.0, _q(0.2))]))
        execution = executor.start(executor.time(slow, OPTIONS.start_tolerance_rad, NAMES))
        assert execution.started.wait(10.0)
        time.sleep(0.2)
        execution.stop()
        assert execution.done.wait(5.0) and execution.report.status == "CANCELLED"
        assert bridge.stops == 1 and "controlled stop" in execution.report.message
        # A newer pose ends the next one the same way.
        execution = executor.start(executor.time(slow, OPTIONS.start_tolerance_rad, NAMES))
        assert execution.started.wait(10.0)
        w.submit_pose(forward_kinematics(ARM, _q(0.1)))
        assert execution.done.wait(10.0) and execution.report.status == "CANCELLED"
        assert "newer target" in execution.report.message and bridge.stops == 2
        assert _wait(lambda: len(bridge.targets) == 1)                 # and the pose moves on from there
        # One that never ran is told so: replaced before it started, or dropped by cancel (disable / estop).
        done = []
        w.submit_joint_trajectory(_q(0.1)[None].repeat(2, 0), bridge.paths[-1], on_done=done.append,
                                  start_at_s=time.monotonic() + 60.0)
        assert _wait(lambda: w.stats["joint_trajectories"] == 3)        # waiting for its start time
        w.cancel()
        token = w.submit_joint_trajectory(_q(0.1)[None].repeat(2, 0), bridge.paths[-1], on_done=done.append)
        w.stop_job(token)
        assert _wait(lambda: len(done) == 2) and all(r.status == "CANCELLED" for r in done)
    finally:
        w.stop()


@pytest.mark.parametrize("why", ["disable", "estop"])
def test_a_joint_trajectory_cancelled_by_a_disable_or_estop_says_which(why):
    """The report (and the goal's result, "execution ended early (CANCELLED): ...") names what cancelled it, not
    the list of everything that could have, and how many of its points the stream had passed."""
    bridge = RecordingBridge(_q(0.0))
    w, executor, out = _worker(bridge)
    try:
        execution = executor.start(executor.time(_read(_msg([(2.0, _q(0.1)), (4.0, _q(0.2))])),
                                                 OPTIONS.start_tolerance_rad, NAMES))
        assert execution.started.wait(10.0)
        assert _wait(lambda: out.targets)               # its first point passed
        w.cancel(why)
        assert execution.done.wait(5.0) and execution.report.status == "CANCELLED"
        assert f"cancelled by {why} after 1 of its 2 points" in execution.report.message, execution.report.message
    finally:
        w.stop()


def test_a_bridge_fault_ends_a_joint_trajectory_at_once():
    """The bridge's reference stays where it was when it faults (nothing steps it): the worker must not wait for
    the trajectory's end, nor report it streamed (paths: test_node_worker.py)."""
    bridge = RecordingBridge(_q(0.0))
    w, executor, out = _worker(bridge)
    try:
        execution = executor.start(executor.time(_read(_msg([(5.0, _q(0.2))])), OPTIONS.start_tolerance_rad, NAMES))
        assert _wait(lambda: bridge.paths and bridge.path_progress(len(bridge.paths)) not in (None, -1))
        t0 = time.monotonic()
        bridge.last_fault = "joint 3: reports fault (error OVERCURRENT)"
        bridge.state.name = "FAULT"
        assert execution.done.wait(2.0), "the worker still watches a trajectory that no longer streams"
        assert time.monotonic() - t0 < 1.0 and w.idle()
        assert execution.report.status == "BRIDGE_REFUSED" and "bridge FAULT (joint 3" in execution.report.message
    finally:
        w.stop()


# On the wire: the real bridge and simulator ---------------------------------------------------------
@pytest.fixture
def wire():
    from test_can_bridge import Rig

    from armangle_ik_ros.can_bridge import BridgeConfig

    # Relaxed CAN timing, as the node tests have it: in-process solver and simulator share the GIL with the
    # bridge on a loaded 2-core machine (the bridge's own tests cover the defaults).
    rig = Rig(cfg=BridgeConfig(feedback_timeout_cycles=40, watchdog_ms=500), sim_kwargs={"watchdog_ms": 500})
    rig.bridge.enable(timeout_s=5.0)
    w, executor, out = _worker(rig.bridge)
    rig.drain()
    yield SimpleNamespace(rig=rig, bridge=rig.bridge, worker=w, executor=executor, out=out)
    w.stop()
    rig.close()


def test_joint_trajectory_on_the_wire(wire):
    """Stamps kept: the set-points pass the points at their stamps, every cycle within v_max and a_max, and the
    measured joints end on the last point."""
    from test_can_bridge import MDEG_RAD, assert_wire_within, wire_cycles

    b = wire.bridge
    q0 = b.measured().position_rad.copy()
    q1, q2 = q0 + np.array([0.1, -0.1, 0.2, 0.1, -0.2, 0.1, 0.3]), q0 + np.array([0.2, 0.0, 0.3, 0.2, 0.0, 0.2, 0.5])
    timed = wire.executor.time(_read(_msg([(1.0, q1), (1.5, q2)])), OPTIONS.start_tolerance_rad, NAMES)
    assert timed.sampled.stamps_kept
    cycles = b.stats["cycles"]                    # a few hold cycles recorded first (the first may be cut)
    assert _wait(lambda: b.stats["cycles"] >= cycles + 3)
    execution = wire.executor.start(timed)
    assert execution.done.wait(15.0) and execution.report.ok, execution.report
    assert b.wait_motion_done(timeout_s=2.0) and b.state.name == "ENABLED", b.last_fault
    assert _wait(lambda: np.max(np.abs(b.measured().position_rad - q2)) <= 2 * MDEG_RAD, 3.0)
    c = wire_cycles(wire.rig.drain())        # (the hold after the end is recorded too)
    assert_wire_within(c, b)
    # The stream is the sampled path cycle by cycle, from where the arm was held (no approach move) to where it
    # holds at the end. Where it begins is found by its shape: a cycle off gives errors of v dt, tens of counts.
    expect = np.round(timed.sampled.q_rad / MDEG_RAD)
    m = len(expect)
    assert len(c) > m, f"{len(c)} cycles recorded for a path of {m} samples"
    err = [np.max(np.abs(c[k:k + m] - expect)) for k in range(len(c) - m + 1)]
    k = int(np.argmin(err))
    assert err[k] <= 1, f"no cycle from which the stream is the sampled path (best: {err[k]} counts at cycle {k})"
    assert k >= 1 and np.max(np.abs(c[:k] - expect[0])) <= 1                  # held where it was, then the path
    assert np.max(np.abs(c[k + m:] - expect[-1]), initial=0) <= 1             # and held at its end


def test_stop_on_the_wire_is_a_controlled_stop(wire):
    from test_can_bridge import assert_wire_within, wire_cycles

    b = wire.bridge
    q0 = b.measured().position_rad.copy()
    q_end = q0 + np.array([0.6, -0.4, 0.8, 0.5, -0.6, 0.5, 0.9])
    execution = wire.executor.start(wire.executor.time(_read(_msg([(3.0, q_end)])), OPTIONS.start_tolerance_rad,
                                                       NAMES))
    assert _wait(lambda: b.reference() is not None and np.max(np.abs(b.reference().reference.velocity_rad_s)) > 0.2)
    execution.stop()
    assert execution.done.wait(5.0) and execution.report.status == "CANCELLED"
    assert b.wait_motion_done(timeout_s=2.0) and b.state.name == "ENABLED", b.last_fault
    c = wire_cycles(wire.rig.drain())
    assert_wire_within(c, b, jerk_stride=8)                        # the stop within a_max and j_max too
    assert np.all(c[-1] == c[-2])                                  # at rest, part-way
    q_stop = b.commanded()
    assert np.all(np.abs(q_stop - q0) > 0.01) and np.all(np.abs(q_end - q_stop) > 0.05)


@pytest.mark.parametrize("held_s", [None, 0.3], ids=["at once", "held for its start"])
def test_a_trajectory_that_preempts_a_moving_arm_never_goes_back_first(wire, held_s):
    """A trajectory whose first point is later than t = 0, timed while the arm moves (its point at t = 0: where the
    reference was then) and started at once or held for a start time: it starts from where the arm holds when it
    starts (the preempted motion's controlled stop, ahead of where it was timed), not from where it was timed: no
    joint's set-point ever turns back (the probe's arm went back 0.03 rad first, then forward)."""
    from test_can_bridge import MDEG_RAD, assert_wire_within, wire_cycles

    b = wire.bridge
    q0 = b.measured().position_rad.copy()
    d = np.array([0.3, -0.2, 0.4, 0.3, -0.3, 0.25, 0.45])
    first = wire.executor.start(wire.executor.time(_read(_msg([(2.0, q0 + d)])), OPTIONS.start_tolerance_rad, NAMES))
    assert _wait(lambda: b.reference() is not None and np.max(np.abs(b.reference().reference.velocity_rad_s)) > 0.2)
    second = wire.executor.time(_read(_msg([(2.0, q0 + 1.5 * d)])), OPTIONS.start_tolerance_rad, NAMES)
    assert second.points.prepended_start
    execution = wire.executor.start(second, None if held_s is None else wire.executor.clock() + held_s)
    assert first.done.wait(5.0) and first.report.status == "CANCELLED", first.report
    assert execution.done.wait(15.0) and execution.report.ok, execution.report
    assert b.wait_motion_done(timeout_s=2.0) and b.state.name == "ENABLED", b.last_fault
    c = wire_cycles(wire.rig.drain())
    assert_wire_within(c, b)
    steps = np.diff(c, axis=0)                          # counts (0.001 deg) per cycle; +-1 is rounding
    for j in range(7):
        assert np.all(steps[:, j] >= -1) or np.all(steps[:, j] <= 1), (
            f"wire joint {j + 1} turns back: steps from {steps[:, j].min()} to {steps[:, j].max()} counts")
    # It ran from where the arm held: point 0 of what ran is there, ahead of where it was timed.
    ran = execution.timed
    assert ran is not second and np.all((ran.points.q_rad[0] - second.points.q_rad[0]) * np.sign(d) > 1e-3)
    np.testing.assert_allclose(b.commanded(), q0 + 1.5 * d, atol=MDEG_RAD)  # the wire's resolution


def test_a_trajectory_starting_at_t0_on_a_moving_arm_is_refused_not_driven_back(wire):
    """A first point given at t = 0, where the arm was measured when the trajectory arrived, started while the arm
    moves on (a preempted motion): the approach to that point from the moving state drove every joint back at
    speed (a review: 7-21 counts per cycle), and a held one came back 0.45 rad. Now the worker stops whatever
    moves first; the arm then holds beyond the start tolerance of that point, so the trajectory is refused, and
    no joint ever turned back."""
    from test_can_bridge import assert_wire_within, wire_cycles

    b = wire.bridge
    q0 = b.measured().position_rad.copy()
    d = np.array([0.3, -0.2, 0.4, 0.3, -0.3, 0.25, 0.45])
    first = wire.executor.start(wire.executor.time(_read(_msg([(2.0, q0 + d)])), OPTIONS.start_tolerance_rad, NAMES))
    assert _wait(lambda: b.reference() is not None and np.max(np.abs(b.reference().reference.velocity_rad_s)) > 0.2)
    here = b.measured().position_rad.copy()
    second = wire.executor.time(_read(_msg([(0.0, here), (2.0, q0 + 1.5 * d)])), OPTIONS.start_tolerance_rad, NAMES)
    assert not second.points.prepended_start
    execution = wire.executor.start(second)
    assert first.done.wait(5.0) and first.report.status == "CANCELLED", first.report
    assert execution.done.wait(15.0) and not execution.report.ok, execution.report
    assert execution.report.status == "INVALID_INPUT" and "beyond the start tolerance" in execution.report.message
    assert b.wait_motion_done(timeout_s=2.0) and b.state.name == "ENABLED", b.last_fault
    c = wire_cycles(wire.rig.drain())
    assert_wire_within(c, b)
    steps = np.diff(c, axis=0)
    for j in range(7):
        assert np.all(steps[:, j] >= -1) or np.all(steps[:, j] <= 1), (
            f"wire joint {j + 1} turns back: steps from {steps[:, j].min()} to {steps[:, j].max()} counts")


def test_fault_on_the_wire_ends_the_trajectory(wire):
    b = wire.bridge
    q_end = b.measured().position_rad + 0.3
    execution = wire.executor.start(wire.executor.time(_read(_msg([(3.0, q_end)])), OPTIONS.start_tolerance_rad,
                                                       NAMES))
    assert _wait(lambda: b.reference() is not None and np.max(np.abs(b.reference().reference.velocity_rad_s)) > 0.05)
    wire.rig.sim.inject_error(3)
    assert execution.done.wait(2.0), "the worker still watches a path the bridge no longer streams"
    assert execution.report.status == "BRIDGE_REFUSED" and "bridge FAULT (joint 3" in execution.report.message
    assert execution.end_s is None


# The simulator's slowed and stuck joint ----------------------------------------------------------------
def test_simulator_slowed_and_stuck_joint():
    can = pytest.importorskip("can")
    from armangle_ik_ros.can_bridge import BridgeConfig, CanBridge
    from armangle_ik_ros.can_bridge.supervision import FOLLOWING_ERROR_WINDOW_MAX_RAD, SupervisionConfig
    from armangle_ik_ros.mrj_sim import MrjSimulator

    sim_bus = can.Bus(interface="virtual", channel="slow_joint_test")
    bus = can.Bus(interface="virtual", channel="slow_joint_test")
    sim = MrjSimulator(sim_bus, ARM).start()
    try:
        # The joint itself reports nothing; the bridge's following-error reflex would (it has its own tests in
        # test_can_supervision.py), so its window is opened as far as it goes (30 deg; the stuck joint lags 0.2
        # rad at most) to watch the simulated joints alone.
        quiet = SupervisionConfig(following_error_window_rad=FOLLOWING_ERROR_WINDOW_MAX_RAD)
        with CanBridge(bus, ARM, BridgeConfig(feedback_timeout_cycles=40, watchdog_ms=500,
                                              supervision=quiet)) as bridge:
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
            assert bridge.state.name == "ENABLED", bridge.last_fault          # and the joint reports no fault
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




def test_stream_pace_reports_a_stretched_stream_only():
    """StreamPace measures the seconds the stream took between the path samples it saw (by cycle stamps) against
    the samples' own time: approach cycles do not count, a stream on time (or within STREAM_STRETCH_REPORTED) adds
    nothing to the result, a slower one says by how much and how often the loop fell behind."""
    dt = 0.005
    on_time = jt.StreamPace(dt, late_cycles_at_start=3)
    assert on_time.stretch_text(3) == "" and on_time.timed_and_streamed_s() is None
    on_time.observe(None, 100.0)                       # approach: ignored
    on_time.observe(10, 101.0)
    assert on_time.timed_and_streamed_s() is None      # one sample seen: no span yet
    on_time.observe(210, 101.0 + 200 * dt * jt.STREAM_STRETCH_REPORTED + 0.99 * dt)
    timed, streamed = on_time.timed_and_streamed_s()
    assert timed == pytest.approx(200 * dt) and streamed == pytest.approx(200 * dt * 1.05 + 0.99 * dt)
    assert on_time.stretch_text(9) == ""
    # A short span whose last stamp is a period late (caught up, no time lost) is no stretch either.
    short = jt.StreamPace(dt, late_cycles_at_start=0)
    short.observe(4, 10.0)
    short.observe(14, 10.0 + 10 * dt + 0.99 * dt)
    assert short.stretch_text(0) == ""

    late = jt.StreamPace(dt, late_cycles_at_start=3)
    late.observe(0, 50.0)
    late.observe(100, 50.0 + 0.75)                     # 0.5 s of samples in 0.75 s
    late.observe(None, 51.0)                           # the hold after the end: ignored
    text = late.stretch_text(15)
    assert "took 1.50x its timed duration" in text and "0.750 s for 0.500 s of samples" in text
    assert "fell more than a cycle behind 12 times while it ran" in text
