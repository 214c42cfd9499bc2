"""The node as a ROS graph sees it (issue 12): robot_description, end_pose, frames, base mount and tool in the
solve, joint_states from feedback, joint_command from the wire, QoS, parameters at run time.

One node for the module, mounted on a 'torso' with a tool and a static 'world' frame, on the simulator.
"""
from __future__ import annotations

import time
import xml.etree.ElementTree as ET

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")

from geometry_msgs.msg import PoseStamped  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy  # noqa: E402

from armangle_ik_ros.can_bridge.protocol import RAD_PER_MDEG  # noqa: E402
from armangle_ik_ros.description import invert, xyz_rpy_matrix  # noqa: E402
from armangle_ik_ros.kinematics import forward_kinematics, pose_error  # noqa: E402
from armangle_ik_ros.kinematics.error_bounds import fk_position_bound_m  # noqa: E402
from armangle_ik_ros.node.client import NodeClient, wait_for  # noqa: E402
from armangle_ik_ros.node.conversions import matrix_to_pose, pose_to_matrix, trajectory_to_arrays  # noqa: E402
from armangle_ik_ros.node.ik_node import FEEDBACK_MAX_AGE_S, RunningNode  # noqa: E402

WORLD = [0.3, 0.1, -0.4, 0.0, 0.0, 1.2]          # pose of 'world' in 'torso'
PARAMS = {"base_frame_id": "torso", "tool_frame_id": "tcp",
          "base_mount.xyz_m": [0.1, -0.2, 0.5], "base_mount.rpy_rad": [0.2, -0.1, 0.7],
          "tool.xyz_m": [0.0, 0.02, 0.12], "tool.rpy_rad": [0.0, 0.3, 0.0], "frames.world": WORLD,
          "auto_enable": True, "can.channel": "test_node_graph", "path_rate_hz": 50.0,
          "can.watchdog_ms": 500, "can.feedback_timeout_cycles": 40}


@pytest.fixture(scope="module")
def system():
    running = RunningNode(PARAMS)
    client = NodeClient("armangle_ik_graph_client", record_wire_and_end_pose=True)
    try:
        assert wait_for(lambda: client.path_pub.get_subscription_count() > 0
                        and all(c.service_is_ready() for c in client.clients.values()), 15.0)
        yield running.node, client
    finally:
        client.close()
        running.stop()


def _goal(arm, k=0):
    q = arm.mid_rad + (0.25 + 0.05 * k) * arm.half_range_rad * np.array([1, 0.5, -1, 1, 0.5, -0.5, 1.0])
    return q


def test_robot_description_is_latched_and_matches_the_parameters(system):
    node, client = system
    assert wait_for(lambda: client.robot_description is not None, 10.0), "no robot_description (transient local)"
    assert client.robot_description == node.params.robot_description()
    root = ET.fromstring(client.robot_description)
    mount = [j for j in root.findall("joint") if j.get("name") == "base_mount"][0]
    assert mount.find("parent").get("link") == "torso"
    assert {ln.get("name") for ln in root.findall("link")} >= {"torso", "tcp", "link_0", "flange"}
    # QoS as documented: latched description and plan, best-effort-compatible target_pose.
    for topic in ("robot_description", "planned_trajectory"):
        (info,) = node.get_publishers_info_by_topic(topic)
        assert info.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL, topic
    (sub,) = node.get_subscriptions_info_by_topic("target_pose")
    assert sub.qos_profile.reliability == ReliabilityPolicy.BEST_EFFORT


def test_pose_in_a_static_frame_from_a_best_effort_publisher_goes_through_mount_and_tool(system):
    node, client = system
    p, arm = node.params, node.params.arm
    q_goal = _goal(arm)
    T_goal = p.mounting.tool_pose(forward_kinematics(arm, q_goal))        # tool point in 'torso'
    T_in_world = invert(xyz_rpy_matrix(WORLD[:3], WORLD[3:])) @ T_goal
    best_effort = client.node.create_publisher(PoseStamped, "target_pose", QoSProfile(
        depth=1, reliability=ReliabilityPolicy.BEST_EFFORT, durability=DurabilityPolicy.VOLATILE))
    msg = PoseStamped()
    msg.header.frame_id = "world"
    matrix_to_pose(T_in_world, msg.pose)
    n = client.n_targets()
    assert wait_for(lambda: best_effort.get_subscription_count() > 0, 10.0)
    best_effort.publish(msg)
    assert wait_for(lambda: client.n_targets() > n, 20.0), node.bridge.last_fault
    q_target = np.array(client.targets[-1].position)
    assert arm.within_limits(q_target)
    pos, ang = pose_error(T_goal, p.mounting.tool_pose(forward_kinematics(arm, q_target)))
    assert pos <= 1e-9 and ang <= 1e-9, (pos, ang)
    # The arm settles; end_pose is FK of the measured joints at the tool point, with the same stamp as them.
    def settled():
        q = client.latest_q()
        return q is not None and np.max(np.abs(q - q_target)) <= 0.5 * RAD_PER_MDEG + 1e-12
    assert wait_for(settled, 20.0), node.bridge.last_fault
    time.sleep(0.2)
    with client.lock:
        states = {(m.header.stamp.sec, m.header.stamp.nanosec): np.array(m.position) for _, m in client.joint_states}
        poses = list(client.end_poses[-20:])
    matched = [(states[(e.header.stamp.sec, e.header.stamp.nanosec)], e) for e in poses
               if (e.header.stamp.sec, e.header.stamp.nanosec) in states]
    assert len(matched) >= 5 and all(e.header.frame_id == "torso" for _, e in matched)
    for q_meas, e in matched:
        T_end = pose_to_matrix(e.pose).T
        np.testing.assert_allclose(T_end, p.mounting.tool_pose(forward_kinematics(arm, q_meas)), atol=1e-12)
    # Against the goal: the wire's half count per joint, at the flange plus the tool's lever arm.
    half_count = 0.5 * RAD_PER_MDEG
    bound = (fk_position_bound_m(arm, q_goal, half_count) + np.linalg.norm(PARAMS["tool.xyz_m"]) * 7 * half_count
             + 1e-9)
    assert pose_error(T_goal, pose_to_matrix(matched[-1][1].pose).T)[0] <= bound


def test_path_in_a_static_frame_is_planned_through_mount_and_tool(system):
    node, client = system
    p, arm = node.params, node.params.arm
    qs = np.array([_goal(arm, 0) + 0.002 * k for k in range(10)])
    T_tool = p.mounting.tool_pose(forward_kinematics(arm, qs))
    W = xyz_rpy_matrix(WORLD[:3], WORLD[3:])
    n_traj = len(client.trajectories)
    client.send_path(invert(W) @ T_tool, rate_hz=20.0, frame_id="world")
    assert wait_for(lambda: len(client.trajectories) > n_traj, 30.0)
    q, _ = trajectory_to_arrays(client.trajectories[-1])
    assert q.shape == (10, 7) and all(arm.within_limits(row) for row in q)
    pos, ang = pose_error(T_tool, p.mounting.tool_pose(forward_kinematics(arm, q)))
    assert pos.max() <= 1e-9 and ang.max() <= 1e-9


def test_joint_command_carries_the_set_points_on_the_wire(system):
    node, client = system
    assert wait_for(node.worker.idle, 30.0)
    arm = node.params.arm
    n_wire, n = len(client.wire_commands), client.n_targets()
    client.send_pose(node.params.mounting.tool_pose(forward_kinematics(arm, _goal(arm, 2))), frame_id="torso")
    assert wait_for(lambda: client.n_targets() > n, 20.0)
    q_target = np.array(client.targets[-1].position)
    q_wire_end = np.round(q_target / RAD_PER_MDEG) * RAD_PER_MDEG     # the target in whole counts
    # Wait for the move's end on the wire itself: a sample one count short is still the ramp.
    assert wait_for(lambda: len(client.wire_commands) > n_wire + 5
                    and np.max(np.abs(np.array(client.wire_commands[-1].position) - q_wire_end)) <= 1e-12,
                    20.0), (node.bridge.state, node.bridge.last_fault, len(client.wire_commands) - n_wire)
    with client.lock:
        wire = np.array([m.position for m in client.wire_commands[n_wire:]])
    counts = wire / RAD_PER_MDEG                 # zero offsets 0, directions +1: the wire's 0.001 deg counts
    np.testing.assert_allclose(counts, np.round(counts), atol=1e-6)
    assert len(np.unique(wire, axis=0)) > 3      # the ramp, not the target alone
    np.testing.assert_allclose(wire[-1], q_wire_end, atol=1e-12)   # and stays there


def test_parameters_at_run_time(system):
    node, _ = system
    ok = node.set_parameters([Parameter("solver.alpha", value=0.8), Parameter("joint_state_rate_hz", value=60.0)])
    assert all(r.successful for r in ok), ok
    assert node.params.solver.alpha == 0.8 and node.worker.solver.alpha == 0.8
    assert node._rate_timers["joint_states"].timer_period_ns == int(1e9 / 60.0)
    (bad,) = node.set_parameters([Parameter("solver.n", value=0)])
    assert not bad.successful and "solver.n" in bad.reason and node.params.solver.n == 8
    for name, value in (("arm", "paper_sec7_1"), ("can.rate_hz", 100.0), ("tool.xyz_m", [0.0, 0.0, 0.0])):
        (refused,) = node.set_parameters([Parameter(name, value=value)])
        assert not refused.successful and "read-only" in refused.reason, (name, refused.reason)
    assert node.params.arm.name == "iiwa14" and node.params.tool_xyz_m == (0.0, 0.02, 0.12)


def test_joint_states_stop_with_the_feedback_and_carry_its_stamps(system):
    """Last: stops the simulated controller. joint_states and end_pose fall silent (no message for a second,
    well within 10 s). Each feedback sample goes out once (it was republished every tick until FEEDBACK_MAX_AGE_S
    old, under one stamp), stamped with its reception time: the last message arrives a tick or so after its stamp,
    never before it, and not FEEDBACK_MAX_AGE_S later."""
    node, client = system
    node.simulator.stop()

    def silent_for_1_s():
        with client.lock:
            before = (len(client.joint_states), len(client.end_poses))
        time.sleep(1.0)
        with client.lock:
            return (len(client.joint_states), len(client.end_poses)) == before
    assert wait_for(silent_for_1_s, 10.0), "joint_states / end_pose did not stop with the feedback"
    with client.lock:
        arrived_mono_s, last = client.joint_states[-1]
        last_end = client.end_poses[-1]
    arrived_ns = node.get_clock().now().nanoseconds - (time.monotonic() - arrived_mono_s) * 1e9
    stamp_ns = last.header.stamp.sec * 10**9 + last.header.stamp.nanosec
    assert 0 <= arrived_ns - stamp_ns < 0.5 * FEEDBACK_MAX_AGE_S * 1e9, (arrived_ns - stamp_ns) * 1e-9
    with client.lock:
        stamps = [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for _, m in client.joint_states]
    assert stamps.count(stamp_ns) == 1
    assert last_end.header.stamp == last.header.stamp


def test_no_joint_states_before_every_joint_reported():
    running = RunningNode({"simulator.enabled": False, "can.channel": "test_node_graph_silent"})
    client = NodeClient("armangle_ik_graph_silent_client", record_wire_and_end_pose=True)
    try:
        assert wait_for(lambda: client.robot_description is not None, 10.0)
        time.sleep(1.0)
        assert client.joint_states == [] and client.end_poses == [] and client.wire_commands == []
    finally:
        client.close()
        running.stop()
