"""armangle-ik send-pose / send-path: argument parsing and the messages they build (no DDS here; the
cross-process test runs send-pose against a live node)."""
from __future__ import annotations

import argparse

import numpy as np
import pytest

pytest.importorskip("rclpy")
from builtin_interfaces.msg import Time

from armangle_ik_ros.cli import ros_tools
from armangle_ik_ros.cli.ros_tools import add_ros_subcommands, circle_poses, pose_from_args
from armangle_ik_ros.kinematics.rotations import quat_to_matrix, rpy_to_matrix
from armangle_ik_ros.node.conversions import path_message, path_to_arrays
from armangle_ik_ros.paper_targets import eq54_circle, eq55_circle


def _parser():
    p = argparse.ArgumentParser()
    add_ros_subcommands(p.add_subparsers(dest="command", required=True))
    return p


def test_send_pose_arguments():
    p = _parser()
    a = p.parse_args(["send-pose", "0.4", "0.1", "0.5", "--rpy", "90", "0", "45", "--wait-subscriber-s", "2"])
    assert callable(a.func) and a.wait_subscriber_s == 2.0 and a.topic == "target_pose"
    pos, quat = pose_from_args(a)
    np.testing.assert_array_equal(pos, [0.4, 0.1, 0.5])
    np.testing.assert_allclose(quat_to_matrix(quat), rpy_to_matrix(np.pi / 2, 0.0, np.pi / 4), atol=1e-12)
    a = p.parse_args(["send-pose", "1", "2", "3", "--quat", "0", "0", "0", "2"])
    np.testing.assert_array_equal(pose_from_args(a)[1], [0, 0, 0, 2])      # sent as given
    assert pose_from_args(p.parse_args(["send-pose", "1", "2", "3"]))[1].tolist() == [0, 0, 0, 1]
    with pytest.raises(SystemExit):
        p.parse_args(["send-pose", "1", "2", "3", "--rpy", "0", "0", "0", "--quat", "0", "0", "0", "1"])


def test_send_path_circles_and_stamps():
    p = _parser()
    a = p.parse_args(["send-path", "--circle", "eq54", "--points", "50", "--radius-m", "0.2",
                      "--centre-m", "0.1", "0.5", "0.4", "--rate-hz", "25"])
    Ts = circle_poses(a.circle, a.points, a.radius_m, a.centre_m)
    np.testing.assert_array_equal(Ts, eq54_circle(50, radius_m=0.2, centre_m=(0.1, 0.5, 0.4)))
    np.testing.assert_array_equal(circle_poses("eq55", 10), eq55_circle(10))
    msg = path_message(Ts, "base_link", Time(sec=1_700_000_000, nanosec=5), a.rate_hz)
    back = path_to_arrays(msg, "base_link", rate_hz=99.0)
    assert back.uses_stamps
    np.testing.assert_allclose(back.step_s[1:], 1 / 25, atol=1e-9)
    np.testing.assert_allclose(back.Ts, Ts, atol=1e-12)
    zero = path_to_arrays(path_message(Ts, "base_link", Time(sec=5), 0.0), "base_link", rate_hz=99.0)
    assert not zero.uses_stamps and zero.step_s[3] == pytest.approx(1 / 99)
    with pytest.raises(ValueError):
        circle_poses("eq54", 0)
    with pytest.raises(ValueError):
        circle_poses("eq54", 10, radius_m=-1.0)
    with pytest.raises(SystemExit):
        p.parse_args(["send-path", "--circle", "eq99"])


def test_publishing_waits_for_the_match_to_settle(monkeypatch):
    """wait_for_subscriber returns only MATCH_SETTLE_S after the publisher first sees a subscriber (the
    subscriber may not have matched the publisher yet, and a best-effort reader drops what comes before),
    and False without sleeping past the timeout when none comes."""
    clock = {"t": 0.0}
    monkeypatch.setattr(ros_tools.time, "monotonic", lambda: clock["t"])
    monkeypatch.setattr(ros_tools.time, "sleep", lambda dt: clock.update(t=clock["t"] + dt))

    class Pub:
        def __init__(self, match_at_s):
            self.match_at_s = match_at_s

        def get_subscription_count(self):
            return int(clock["t"] >= self.match_at_s)

    tool = ros_tools._Publisher.__new__(ros_tools._Publisher)
    tool.pub = Pub(match_at_s=1.0)
    assert tool.wait_for_subscriber(5.0)
    assert clock["t"] >= 1.0 + ros_tools.MATCH_SETTLE_S - 1e-9
    assert ros_tools.MATCH_SETTLE_S >= 0.5
    clock["t"] = 0.0
    tool.pub = Pub(match_at_s=10.0)
    assert not tool.wait_for_subscriber(2.0)
    assert 2.0 <= clock["t"] < 2.1
