"""`ik_node --self-test`: the node on the simulated controller, one target_pose through DDS, FK of joint_states.

Never touches a real bus: it forces the simulator on the virtual interface, whatever the parameters say. Never
touches another node: ik_node's main() puts it in a DDS domain of its own (node.dds.isolate_dds), and the names
it talks through (enable, target_pose, joint_states, joint_target) are remapped for its node to names of its own
run, so that even on a shared domain its enable and target reach no other node and it reads no other arm's
joints (the node keeps its name, so the user's params file still applies).
"""
from __future__ import annotations

import os
import pathlib
import sys
import time

import numpy as np
import rclpy
from geometry_msgs.msg import PoseStamped
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger

from ..can_bridge.protocol import RAD_PER_MDEG
from ..config_paths import config_dir
from ..kinematics import forward_kinematics, pose_error
from ..kinematics.error_bounds import fk_position_bound_m
from . import conversions as conv
from .ik_node import RunningNode

# What the self-test talks to its node through, each remapped to a name of this run only.
SELF_TEST_NAMES = ("enable", "target_pose", "joint_states", "joint_target")


def self_test(args: list[str] | None = None, timeout_s: float = 20.0) -> int:
    """Start the node on the simulated controller, enable it, send one target_pose through DDS and check that
    FK of joint_states reaches it (within the wire's half-count bound, fk_position_bound_m, + 1e-9 m).
    Never touches a real bus (forces the simulator on the virtual interface)."""
    overrides = {"simulator.enabled": True, "can.interface": "virtual", "can.channel": "armangle_self_test",
                 "run_duration_s": 0.0}
    private = f"/armangle_self_test_{os.getpid()}"
    names = {name: f"{private}/{name}" for name in SELF_TEST_NAMES}
    remaps = [a for name, to in names.items() for a in ("-r", f"{name}:={to}")]
    running = RunningNode(overrides, ["--ros-args", *remaps, *(args or [])])
    helper = rclpy.create_node("armangle_ik_self_test")
    try:
        node = running.node
        arm = node.params.arm
        q_goal = arm.mid_rad + 0.3 * arm.half_range_rad * np.array([1, 0.5, -1, 1, 0.5, -0.5, 1.0])
        T_goal = forward_kinematics(arm, q_goal)
        tol_m = fk_position_bound_m(arm, q_goal, 0.5 * RAD_PER_MDEG) + 1e-9
        latest = {}
        helper.create_subscription(JointState, names["joint_states"], lambda m: latest.update(q=np.array(m.position)),
                                   10)
        helper.create_subscription(JointState, names["joint_target"], lambda m: latest.update(cmd=np.array(m.position)),
                                   10)
        pub = helper.create_publisher(PoseStamped, names["target_pose"], 10)
        enable = helper.create_client(Trigger, names["enable"])
        if not enable.wait_for_service(timeout_sec=5.0):
            print("self-test FAILED: enable service not available", file=sys.stderr)
            return 1
        future = enable.call_async(Trigger.Request())
        rclpy.spin_until_future_complete(helper, future, timeout_sec=5.0)
        if not future.done() or not future.result().success:
            print(f"self-test FAILED: enable: {future.result().message if future.done() else 'no answer'}",
                  file=sys.stderr)
            return 1
        # The solver may be compiling its kernels on a fresh install; the motion timeout starts after that.
        if not node.worker.ready.wait(240.0):
            print("self-test FAILED: solver not ready after 240 s", file=sys.stderr)
            return 1
        msg = PoseStamped()
        msg.header.frame_id = node.params.base_frame_id
        conv.matrix_to_pose(T_goal, msg.pose)
        deadline = time.monotonic() + timeout_s
        err = float("inf")
        next_pub = 0.0
        while time.monotonic() < deadline:
            if "cmd" not in latest and time.monotonic() >= next_pub:   # re-publish until it is heard
                msg.header.stamp = helper.get_clock().now().to_msg()
                pub.publish(msg)
                next_pub = time.monotonic() + 1.0
            rclpy.spin_once(helper, timeout_sec=0.05)
            if "q" in latest and "cmd" in latest and latest["q"].shape == (7,):
                err = float(pose_error(T_goal, forward_kinematics(arm, latest["q"]))[0])
                # Settled: every joint within the wire's half count of the command, then FK within the bound.
                settled = np.max(np.abs(latest["q"] - latest["cmd"])) <= 0.5 * RAD_PER_MDEG + 1e-12
                if settled and err <= tol_m:
                    print(f"self-test OK: arm {arm.name}, joint_states FK position error {err:.3g} m "
                          f"(tolerance {tol_m:.3g} m), bridge {node.bridge.state.name}")
                    package = pathlib.Path(__file__).resolve().parent.parent
                    print(f"self-test: package {package}; config {config_dir()}; "
                          f"ROS_DOMAIN_ID {os.environ.get('ROS_DOMAIN_ID', '0')}")
                    return 0
        print(f"self-test FAILED: FK position error {err:.3g} m after {timeout_s} s "
              f"(bridge {node.bridge.state.name}, last fault {node.bridge.last_fault})", file=sys.stderr)
        return 1
    finally:
        helper.destroy_node()
        running.stop()

