"""Message <-> numpy conversions of the node (no node, no DDS)."""
from __future__ import annotations

import math

import numpy as np
import pytest

pytest.importorskip("rclpy")
from builtin_interfaces.msg import Duration, Time
from geometry_msgs.msg import Pose, PoseStamped
from nav_msgs.msg import Path
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory

from armangle_ik_ros.kinematics.rotations import pose_matrix, rpy_to_matrix
from armangle_ik_ros.node import conversions as conv


def _random_pose(rng):
    return pose_matrix(rng.uniform(-1, 1, 3), rpy_to_matrix(*rng.uniform(-math.pi, math.pi, 3)))


def test_pose_round_trip_and_normalization():
    rng = np.random.default_rng(1)
    for _ in range(20):
        T = _random_pose(rng)
        msg = conv.matrix_to_pose(T, Pose())
        back = conv.pose_to_matrix(msg)
        np.testing.assert_allclose(back.T, T, atol=1e-12)
        assert abs(back.quat_norm - 1.0) < 1e-12
        # The same orientation with a quaternion of norm 3 gives the same matrix and reports the norm.
        o = msg.orientation
        o.x, o.y, o.z, o.w = 3 * o.x, 3 * o.y, 3 * o.z, 3 * o.w
        scaled = conv.pose_to_matrix(msg)
        np.testing.assert_allclose(scaled.T, T, atol=1e-12)
        assert abs(scaled.quat_norm - 3.0) < 1e-12
        # Near the top of the float range (its square overflows): still the same orientation, its norm said.
        for k in (1e300,):
            o.x, o.y, o.z, o.w = (k / 3 * v for v in (o.x, o.y, o.z, o.w))
            extreme = conv.pose_to_matrix(msg)
            np.testing.assert_allclose(extreme.T, T, atol=1e-12)
            assert abs(extreme.quat_norm / k - 1.0) < 1e-12
            o.x, o.y, o.z, o.w = (3 / k * v for v in (o.x, o.y, o.z, o.w))


@pytest.mark.parametrize("field,value,match", [
    ("position.x", math.nan, "position is not finite"),
    ("position.z", math.inf, "position is not finite"),
    ("orientation.w", math.nan, "quaternion is not finite"),
])
def test_non_finite_pose_is_rejected(field, value, match):
    msg = Pose()
    msg.orientation.w = 1.0
    part, attr = field.split(".")
    setattr(getattr(msg, part), attr, value)
    with pytest.raises(conv.InputError, match=match):
        conv.pose_to_matrix(msg)


def test_zero_quaternion_is_rejected():
    msg = Pose()
    msg.orientation.w = 0.0
    with pytest.raises(conv.InputError, match="zero"):
        conv.pose_to_matrix(msg)


def test_frame_check():
    conv.check_frame("base_link", "base_link")
    with pytest.raises(conv.InputError, match="'world'"):
        conv.check_frame("world", "base_link")


def _path(n, stamps_s=None, frame="base_link"):
    rng = np.random.default_rng(2)
    msg = Path()
    msg.header.frame_id = frame
    for i in range(n):
        ps = PoseStamped()
        conv.matrix_to_pose(_random_pose(rng), ps.pose)
        if stamps_s is not None:
            ns = int(round(stamps_s[i] * 1e9))
            ps.header.stamp = Time(sec=ns // 10**9, nanosec=ns % 10**9)
        msg.poses.append(ps)
    return msg


def test_path_timing_from_rate_and_from_stamps():
    zero = conv.path_to_arrays(_path(5), "base_link", rate_hz=50.0)
    assert not zero.uses_stamps
    np.testing.assert_allclose(zero.step_s, np.full(5, 0.02))
    stamps = 1000.0 + np.array([0.0, 0.01, 0.03, 0.06, 0.1])
    timed = conv.path_to_arrays(_path(5, stamps), "base_link", rate_hz=50.0)
    assert timed.uses_stamps
    np.testing.assert_allclose(timed.step_s[1:], np.diff(stamps), atol=2e-9)
    assert timed.step_s[0] == pytest.approx(0.02)


@pytest.mark.parametrize("stamps,match", [
    ([0.0, 1.0, 2.0], "mixes zero"),
    ([1.0, 2.0, 2.0], "point 2 is not after point 1"),
    ([3.0, 2.0, 4.0], "point 1 is not after point 0"),
])
def test_bad_path_stamps_are_rejected(stamps, match):
    with pytest.raises(conv.InputError, match=match):
        conv.path_to_arrays(_path(3, stamps), "base_link", rate_hz=50.0)


def test_bad_paths_are_rejected():
    with pytest.raises(conv.InputError, match="no poses"):
        conv.path_to_arrays(Path(), "base_link", 10.0)
    with pytest.raises(conv.InputError, match="differs from the base frame"):
        conv.path_to_arrays(_path(2, frame="map"), "base_link", 10.0)
    msg = _path(4)
    msg.poses[2].pose.orientation.x = msg.poses[2].pose.orientation.y = 0.0
    msg.poses[2].pose.orientation.z = msg.poses[2].pose.orientation.w = 0.0
    with pytest.raises(conv.InputError, match="path point 2: .*zero"):
        conv.path_to_arrays(msg, "base_link", 10.0)
    msg = _path(3)
    msg.poses[1].header.frame_id = "tool"
    with pytest.raises(conv.InputError, match="path point 1"):
        conv.path_to_arrays(msg, "base_link", 10.0)


def test_path_is_the_single_poses_bit_for_bit_and_its_first_bad_point_is_named():
    """path_to_arrays is vectorized: each pose (non-unit quaternions, several frames) equals pose_to_matrix of
    it alone, times its frame's pose, exactly; the error is the first bad point's, frame or pose."""
    rng = np.random.default_rng(5)
    msg = _path(60)
    frames = {"base_link": None, "torso": _random_pose(rng), "tool_rack": _random_pose(rng)}
    names = list(frames)
    for i, ps in enumerate(msg.poses):
        scale = float(rng.uniform(0.5, 2.0))
        o = ps.pose.orientation
        o.x, o.y, o.z, o.w = o.x * scale, o.y * scale, o.z * scale, o.w * scale
        ps.header.frame_id = names[i % 3] if i % 4 else ""        # "" takes the path's frame

    def frame_pose(frame_id):
        if frame_id not in frames:
            raise conv.InputError(f"unknown frame {frame_id!r}")
        return frames[frame_id]

    got = conv.path_to_arrays(msg, "base_link", 10.0, frame_pose=frame_pose)
    for i, ps in enumerate(msg.poses):
        one = conv.pose_to_matrix(ps.pose)
        F = frames[ps.header.frame_id or msg.header.frame_id]
        np.testing.assert_array_equal(got.Ts[i], one.T if F is None else F @ one.T)
    norms = [conv.pose_to_matrix(ps.pose).quat_norm for ps in msg.poses]
    assert got.max_quat_norm_error == max(abs(n - 1.0) for n in norms)
    msg.poses[40].pose.position.y = math.nan
    msg.poses[50].header.frame_id = "nowhere"
    with pytest.raises(conv.InputError, match="path point 40: position is not finite"):
        conv.path_to_arrays(msg, "base_link", 10.0, frame_pose=frame_pose)
    msg.poses[30].header.frame_id = "nowhere"
    with pytest.raises(conv.InputError, match="path point 30: unknown frame 'nowhere'"):
        conv.path_to_arrays(msg, "base_link", 10.0, frame_pose=frame_pose)


def test_trajectory_round_trip_is_exact():
    rng = np.random.default_rng(3)
    q = rng.uniform(-3, 3, (11, 7))
    t = np.cumsum(rng.uniform(0.001, 0.5, 11))
    msg = conv.fill_joint_trajectory(JointTrajectory(), [f"j{i}" for i in range(7)], Time(), "base_link", q, t)
    q_back, t_back = conv.trajectory_to_arrays(msg)
    np.testing.assert_array_equal(q_back, q)   # float64 all the way
    np.testing.assert_allclose(t_back, t, atol=1e-9)
    assert msg.header.frame_id == "base_link" and msg.joint_names[6] == "j6"


def test_duration_and_joint_state():
    d = conv.seconds_to_duration(2.9999999999, Duration())
    assert d.nanosec <= 999_999_999 and d.sec + 1e-9 * d.nanosec == pytest.approx(3.0, abs=1e-9)
    js = conv.fill_joint_state(JointState(), "abcdefg", Time(sec=5), np.arange(7.0), -np.arange(7.0))
    assert list(js.name) == list("abcdefg") and list(js.position) == list(range(7))
    assert list(js.velocity) == [-float(i) for i in range(7)] and js.header.stamp.sec == 5


def test_diagnostics_level_of_reports():
    from diagnostic_msgs.msg import DiagnosticStatus

    from armangle_ik_ros.node.diagnostics import solver_status
    from armangle_ik_ros.node.report import Report

    def level(ok, status):
        return solver_status(Report("path", ok, status, "m"), "hw", {}).level
    assert level(True, "OK") == DiagnosticStatus.OK
    assert level(False, "CANCELLED") == DiagnosticStatus.WARN
    assert level(False, "JOINT_LIMITS") == DiagnosticStatus.ERROR
