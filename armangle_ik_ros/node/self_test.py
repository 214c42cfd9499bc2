"""`ik_node --self-test`: the node on the simulated controller, one target_pose through DDS, FK of joint_states.

Never touches a real bus: it forces the simulator on the virtual interface, whatever the parameters say. Never
touches another node: ik_node's main() puts it in a DDS domain of its own (node.dds.isolate_dds), and it stops
before its enable if any other armangle_ik node is on that domain (its enable and target would reach it).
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


def self_test(args: list[str] | None = None, timeout_s: float = 20.0) -> int:
    """Start the node on the simulated controller, enable it, send one target_pose through DDS and check that
    FK of joint_states reaches it (within the wire's half-count bound, fk_position_bound_m, + 1e-9 m).
    Never touches a real bus (forces the simulator on the virtual interface)."""
    overrides = {"simulator.enabled": True, "can.interface": "virtual", "can.channel": "armangle_self_test",
                 "run_duration_s": 0.0}
    running = RunningNode(overrides, args)
    helper = rclpy.create_node("armangle_ik_self_test")
    try:
        node = running.node
        arm = node.params.arm
        q_goal = arm.mid_rad + 0.3 * arm.half_range_rad * np.array([1, 0.5, -1, 1, 0.5, -0.5, 1.0])
        T_goal = forward_kinematics(arm, q_goal)
        tol_m = fk_position_bound_m(arm, q_goal, 0.5 * RAD_PER_MDEG) + 1e-9
        latest = {}
        helper.create_subscription(JointState, "joint_states", lambda m: latest.update(q=np.array(m.position)), 10)
        helper.create_subscription(JointState, "joint_target", lambda m: latest.update(cmd=np.array(m.position)), 10)
        pub = helper.create_publisher(PoseStamped, "target_pose", 10)
        enable = helper.create_client(Trigger, "enable")
        if not enable.wait_for_service(timeout_sec=5.0):
            print("self-test FAILED: enable service not available", file=sys.stderr)
            return 1
        others = _other_nodes_on_the_domain(helper, node)
        if others:
            print(f"self-test FAILED: not started: other node(s) {others} on ROS_DOMAIN_ID "
                  f"{os.environ.get('ROS_DOMAIN_ID', '0')} would take its enable and target_pose", file=sys.stderr)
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
        others = _other_nodes_on_the_domain(helper, node, settle_s=0.5)   # again: discovery had minutes since
        if others:
            print(f"self-test FAILED: stopped before its target_pose: other node(s) {others} on ROS_DOMAIN_ID "
                  f"{os.environ.get('ROS_DOMAIN_ID', '0')} would take it", file=sys.stderr)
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


def _other_nodes_on_the_domain(helper, node, settle_s: float = 2.0) -> list[str]:
    """Any node besides the self-test's two that serves the enable service or takes the target_pose topic the
    self-test would call (the same resolved names), or bears the name of one of them (an ik_node left running
    on this domain is /armangle_ik too), after settle_s of discovery."""
    ours = [(node.get_name(), node.get_namespace()), (helper.get_name(), helper.get_namespace())]
    enable = helper.resolve_service_name("enable")
    target = helper.resolve_topic_name("target_pose")
    deadline = time.monotonic() + settle_s
    found: list[str] = []            # every node seen in any look (one that flickers out is not forgotten)
    while time.monotonic() < deadline:
        rclpy.spin_once(helper, timeout_sec=0.05)
        names = helper.get_node_names_and_namespaces()
        for name, ns in sorted(set(names)):
            fqn = f"{ns.rstrip('/')}/{name}"
            if names.count((name, ns)) > ours.count((name, ns)):
                if (name, ns) in ours:     # a namesake of ours: its services are indistinguishable from ours
                    if fqn not in found:
                        found.append(fqn)
                    continue
                try:
                    services = {s for s, _ in helper.get_service_names_and_types_by_node(name, ns)}
                    subs = {t for t, _ in helper.get_subscriber_names_and_types_by_node(name, ns)}
                except Exception:  # noqa: BLE001 - the node left the graph meanwhile (NodeNameNonExistentError)
                    continue
                if (enable in services or target in subs) and fqn not in found:
                    found.append(fqn)
    return found
