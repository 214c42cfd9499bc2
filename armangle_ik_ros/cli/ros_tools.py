"""`armangle-ik send-pose` and `armangle-ik send-path`: publish targets to the node without `ros2 topic pub`.

Registered on the main CLI by add_ros_subcommands(subparsers). rclpy is imported only when a command
runs, so the rest of the CLI works without ROS.
"""
from __future__ import annotations

import argparse
import math
import os
import sys
import time

import numpy as np

CIRCLES = {
    # name: (function name in paper_targets, the arm it was designed for)
    "eq54": ("eq54_circle", "iiwa14"),
    "eq55": ("eq55_circle", "humanoid_sec7_3"),
}


def add_ros_subcommands(subparsers) -> None:
    """Register send-pose and send-path; each sets func(args) -> int exit code."""
    p = subparsers.add_parser("send-pose", help="publish one geometry_msgs/PoseStamped on target_pose",
                              description="Publish one target pose (metres; orientation as roll-pitch-yaw in "
                                          "degrees or a quaternion x y z w; default identity).")
    p.add_argument("x_m", type=float, metavar="X", help="position x, m")
    p.add_argument("y_m", type=float, metavar="Y", help="position y, m")
    p.add_argument("z_m", type=float, metavar="Z", help="position z, m")
    orient = p.add_mutually_exclusive_group()
    orient.add_argument("--rpy", nargs=3, type=float, metavar=("ROLL_DEG", "PITCH_DEG", "YAW_DEG"),
                        help="fixed-axis roll, pitch, yaw in degrees (R = Rz Ry Rx)")
    orient.add_argument("--quat", nargs=4, type=float, metavar=("QX", "QY", "QZ", "QW"),
                        help="quaternion x y z w (sent as given; the node normalizes or rejects it)")
    _common(p, "target_pose")
    p.set_defaults(func=cmd_send_pose)

    q = subparsers.add_parser("send-path", help="publish a nav_msgs/Path (the paper's circles) on target_path",
                              description="Publish the Section 7.2 (eq54, for arm iiwa14) or 7.3 (eq55, for arm "
                                          "humanoid_sec7_3) circle with its orientation as one nav_msgs/Path.")
    q.add_argument("--circle", choices=sorted(CIRCLES), required=True, help="which circle of the paper")
    q.add_argument("--radius-m", type=float, default=None, help="radius, m (default: the paper's)")
    q.add_argument("--centre-m", nargs=3, type=float, default=None, metavar=("CX", "CY", "CZ"),
                   help="centre, m (default: the paper's)")
    q.add_argument("--points", type=int, default=1000, help="number of points (default 1000, as the paper)")
    q.add_argument("--rate-hz", type=float, default=100.0,
                   help="point rate written into the stamps, Hz; 0 = zero stamps (the node's path_rate_hz)")
    _common(q, "target_path")
    q.set_defaults(func=cmd_send_path)


def _common(p, topic: str) -> None:
    p.add_argument("--frame-id", default="base_link", help="header.frame_id (the node's base_frame_id)")
    p.add_argument("--topic", default=topic, help=f"topic name (default {topic})")
    p.add_argument("--wait-subscriber-s", type=float, default=5.0,
                   help="wait this long for a subscriber before publishing; fail if none (0 = do not wait)")


def circle_poses(name: str, n_points: int, radius_m: float | None = None, centre_m=None) -> np.ndarray:
    """The named circle of paper_targets as (N, 4, 4), with the paper's defaults where not given."""
    from .. import paper_targets

    if n_points < 1:
        raise ValueError(f"--points must be >= 1, got {n_points}")
    kwargs = {}
    if radius_m is not None:
        if not np.isfinite(radius_m) or radius_m <= 0:
            raise ValueError(f"--radius-m must be > 0, got {radius_m}")
        kwargs["radius_m"] = radius_m
    if centre_m is not None:
        if not np.all(np.isfinite(centre_m)):
            raise ValueError(f"--centre-m must be finite, got {centre_m}")
        kwargs["centre_m"] = tuple(float(c) for c in centre_m)
    return getattr(paper_targets, CIRCLES[name][0])(n_points, **kwargs)


def pose_from_args(args) -> tuple[np.ndarray, np.ndarray]:
    """(position_m (3,), quaternion xyzw (4,)) from send-pose arguments."""
    from ..kinematics.rotations import matrix_to_quat, rpy_to_matrix

    pos = np.array([args.x_m, args.y_m, args.z_m], dtype=float)
    if args.quat is not None:
        quat = np.array(args.quat, dtype=float)
    elif args.rpy is not None:
        quat = matrix_to_quat(rpy_to_matrix(*np.deg2rad(args.rpy)))
    else:
        quat = np.array([0.0, 0.0, 0.0, 1.0])
    if not (np.all(np.isfinite(pos)) and np.all(np.isfinite(quat))):
        raise ValueError(f"the pose is not finite: position {pos.tolist()} m, quaternion {quat.tolist()}")
    return pos, quat


LINGER_S = 0.3
# A match the publisher sees is not yet one the subscriber sees: each side learns of the other from its own
# discovery messages, and a sample that reaches a reader before it has matched this writer is dropped -- for
# good where the reader is best-effort (the node's target_pose). Under load (CI, 2026-12-23) that lag lost a
# pose; so the tools publish only once a subscriber has been matched for this long.
MATCH_SETTLE_S = 0.5


class _Publisher:
    """One short-lived rclpy node in its own context, publishing on one topic."""

    def __init__(self, msg_type, topic: str, name: str):
        # NETWORK RULE default: discovery stays on this machine unless the user asks for more.
        os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
        import rclpy
        from rclpy.context import Context

        self._rclpy = rclpy
        self.context = Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node(name, context=self.context)
        self.pub = self.node.create_publisher(msg_type, topic, 10)

    def now(self):
        return self.node.get_clock().now().to_msg()

    def wait_for_subscriber(self, timeout_s: float) -> bool:
        """True once a subscriber has been matched for MATCH_SETTLE_S (within timeout_s of the start; the
        settling may end after it); False if none came. timeout_s <= 0: do not wait at all."""
        if timeout_s <= 0:
            return True
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if self.pub.get_subscription_count() > 0:
                time.sleep(MATCH_SETTLE_S)
                return True
            time.sleep(0.05)
        return False

    def publish(self, msg, ack_timeout_s: float = 5.0) -> bool:
        from rclpy.duration import Duration

        self.pub.publish(msg)
        # Reliable QoS: wait until subscribers have the sample before the process exits. The readers
        # acknowledge in reply to the writer's heartbeat, every 3 s by Fast DDS default (measured: 3.0 s),
        # so a 3 s wait just missed it.
        acked = self.pub.wait_for_all_acked(Duration(seconds=ack_timeout_s))
        # A best-effort reader (the node's target_pose) acknowledges nothing: give the sample a moment to
        # leave this process before its participant goes away.
        time.sleep(LINGER_S)
        return acked

    def close(self) -> None:
        self.node.destroy_node()
        self._rclpy.shutdown(context=self.context)


def _send(msg_type, args, node_name: str, build) -> int:
    pub = _Publisher(msg_type, args.topic, node_name)
    try:
        if not pub.wait_for_subscriber(args.wait_subscriber_s):
            print(f"no subscriber on {pub.pub.topic_name} after {args.wait_subscriber_s} s "
                  "(is ik_node running, with the same ROS_DOMAIN_ID?)", file=sys.stderr)
            return 1
        msg, summary = build(pub.now())
        acked = pub.publish(msg)
        print(f"published {summary} on {pub.pub.topic_name}" + ("" if acked else " (not acknowledged)"))
        return 0
    finally:
        pub.close()


def cmd_send_pose(args) -> int:
    from geometry_msgs.msg import PoseStamped

    try:
        pos, quat = pose_from_args(args)
    except ValueError as exc:
        print(f"send-pose: {exc}", file=sys.stderr)
        return 2

    def build(stamp):
        msg = PoseStamped()
        msg.header.stamp = stamp
        msg.header.frame_id = args.frame_id
        msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = (float(v) for v in pos)
        o = msg.pose.orientation
        o.x, o.y, o.z, o.w = (float(v) for v in quat)
        return msg, f"pose p = {pos.tolist()} m, q = {np.round(quat, 9).tolist()} (xyzw) in {args.frame_id!r}"

    return _send(PoseStamped, args, "armangle_ik_send_pose", build)


def cmd_send_path(args) -> int:
    from nav_msgs.msg import Path

    from ..node.conversions import path_message

    try:
        Ts = circle_poses(args.circle, args.points, args.radius_m, args.centre_m)
        if not (math.isfinite(args.rate_hz) and args.rate_hz >= 0):      # (NaN fails both)
            raise ValueError(f"--rate-hz must be finite and >= 0, got {args.rate_hz}")
    except ValueError as exc:
        print(f"send-path: {exc}", file=sys.stderr)
        return 2

    def build(stamp):
        rate = f"{args.rate_hz:g} Hz" if args.rate_hz > 0 else "zero stamps"
        return (path_message(Ts, args.frame_id, stamp, args.rate_hz),
                f"{args.circle} circle, {len(Ts)} points, {rate} (designed for arm {CIRCLES[args.circle][1]})")

    return _send(Path, args, "armangle_ik_send_path", build)


def main(argv=None) -> int:
    """Stand-alone entry (the package CLI registers the same subcommands)."""
    parser = argparse.ArgumentParser(prog="armangle-ik")
    add_ros_subcommands(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
