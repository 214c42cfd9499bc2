"""The node in-process on the simulated controller: poses, the eq. 54 path, bad input, services.

One node for the module (start-up costs a second); tests run in file order and leave it ENABLED,
except the last (services), which ends with set_zero.
"""
from __future__ import annotations

import math
import time

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")

from diagnostic_msgs.msg import DiagnosticStatus  # noqa: E402

from armangle_ik_ros.can_bridge.protocol import RAD_PER_MDEG  # noqa: E402
from armangle_ik_ros.kinematics import config_of, forward_kinematics  # noqa: E402
from armangle_ik_ros.node.client import NodeClient, measured_fk_error_and_bound, values, wait_for  # noqa: E402
from armangle_ik_ros.node.conversions import trajectory_to_arrays  # noqa: E402
from armangle_ik_ros.node.ik_node import RunningNode  # noqa: E402
from armangle_ik_ros.paper_targets import eq54_circle  # noqa: E402

PATH_POINTS = 120
PATH_RATE_HZ = 40.0


@pytest.fixture(scope="module")
def system():
    # Relaxed CAN timing: the suite shares a loaded 2-core machine, and one Python process here hosts the
    # node, the bridge, the simulator and the client. The bridge's own tests cover its 100 ms watchdog.
    running = RunningNode({"auto_enable": True, "can.channel": "test_node_ros", "path_rate_hz": 50.0,
                           "can.watchdog_ms": 500, "can.feedback_timeout_cycles": 40})
    client = NodeClient("armangle_ik_test_client")
    try:
        assert client.wait_connected(15.0), "client did not discover the node"
        yield running.node, client
    finally:
        client.close()
        running.stop()


def _goal(arm):
    q = arm.mid_rad + 0.3 * arm.half_range_rad * np.array([1, 0.5, -1, 1, 0.5, -0.5, 1.0])
    return q, forward_kinematics(arm, q)


def _wait_converged(client, arm, T_goal, timeout_s=15.0):
    """Wait until joint_states settle on the last joint_target (within half a 0.001 deg count, the wire's
    rounding), then report FK(joint_states) against the goal and the bound that rounding allows."""
    state = {}

    def done():
        q = client.latest_q()
        with client.lock:
            q_cmd = np.array(client.targets[-1].position) if client.targets else None
        if q is None or q.shape != (7,) or q_cmd is None:
            return False
        state["joint_err"] = float(np.max(np.abs(q - q_cmd)))
        state["err"], state["bound"] = measured_fk_error_and_bound(arm, q, T_goal)
        return state["joint_err"] <= 0.5 * RAD_PER_MDEG + 1e-12
    settled = wait_for(done, timeout_s)
    return settled and state["err"] <= state["bound"], state


def test_pose_converges_with_names_and_rate(system):
    node, client = system
    arm = node.params.arm
    assert node.bridge.state.name == "ENABLED", node.bridge.last_fault
    _, T_goal = _goal(arm)
    n_cmd = client.n_targets()
    client.send_pose(T_goal)
    ok, st = _wait_converged(client, arm, T_goal)
    assert ok, f"joint_states FK error {st.get('err')} m > bound {st.get('bound')} m; fault {node.bridge.last_fault}"
    # The commanded solution is exact (the solver verifies FK); the wire's 0.001 deg counts are the rest.
    assert client.n_targets() == n_cmd + 1
    q_cmd = np.array(client.targets[-1].position)
    assert np.linalg.norm(forward_kinematics(arm, q_cmd)[:3, 3] - T_goal[:3, 3]) <= 1e-9
    assert list(client.joint_states[-1][1].name) == list(arm.joint_names)
    assert list(client.targets[-1].name) == list(arm.joint_names)
    assert len(client.joint_states[-1][1].velocity) == 7
    # joint_states at >= 50 Hz: count the last 1.5 s of arrivals (10 % slack for scheduling).
    time.sleep(1.5)
    now = time.monotonic()
    with client.lock:
        recent = [t for t, _ in client.joint_states if now - t <= 1.5]
    assert len(recent) >= 0.9 * 50 * 1.5, f"only {len(recent)} joint_states in 1.5 s"
    # Stamps strictly increase and no feedback sample goes out twice (a probe under load: 25 of 628 stamp steps
    # <= 0 and 18 of 303 messages repeats; robot_state_publisher's TF warns TF_REPEATED_DATA on each).
    with client.lock:
        msgs = [m for _, m in client.joint_states]
    stamps = [m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec for m in msgs]
    steps = np.diff(stamps)
    assert len(steps) > 50 and np.all(steps > 0), f"{int(np.sum(steps <= 0))} stamp steps <= 0, min {steps.min()} ns"


def test_non_unit_quaternion_is_normalized_and_used(system):
    node, client = system
    arm = node.params.arm
    q = arm.mid_rad + 0.2 * arm.half_range_rad * np.array([-1, 0.5, 1, 1, -0.5, 0.5, -1.0])
    T_goal = forward_kinematics(arm, q)
    msg = client.pose_msg(T_goal)
    o = msg.pose.orientation
    o.x, o.y, o.z, o.w = 2 * o.x, 2 * o.y, 2 * o.z, 2 * o.w
    n_cmd = client.n_targets()
    client.pose_pub.publish(msg)
    assert wait_for(lambda: client.n_targets() == n_cmd + 1, 10.0), (node.bridge.last_fault, node.bridge.stats)
    q_cmd = np.array(client.targets[-1].position)
    assert np.linalg.norm(forward_kinematics(arm, q_cmd)[:3, 3] - T_goal[:3, 3]) <= 1e-9
    R_err = forward_kinematics(arm, q_cmd)[:3, :3].T @ T_goal[:3, :3]
    assert np.max(np.abs(R_err - np.eye(3))) <= 1e-9
    assert _wait_converged(client, arm, T_goal)[0]


def test_eq54_path(system):
    node, client = system
    arm = node.params.arm
    assert arm.name == "iiwa14"
    Ts = eq54_circle(PATH_POINTS)
    n_traj, n_cmd, seq = len(client.trajectories), client.n_targets(), client.last_report_seq()
    client.send_path(Ts, rate_hz=PATH_RATE_HZ)
    assert wait_for(lambda: len(client.trajectories) > n_traj, 30.0), "no planned_trajectory"
    traj = client.trajectories[-1]
    q, t = trajectory_to_arrays(traj)
    assert list(traj.joint_names) == list(arm.joint_names) and traj.header.frame_id == "base_link"
    assert q.shape == (PATH_POINTS, 7)                            # every point solved
    err = np.linalg.norm(forward_kinematics(arm, q)[:, :3, 3] - Ts[:, :3, 3], axis=1)
    assert err.max() <= 1e-12, err.max()
    cfg = config_of(q)
    assert np.all(cfg == cfg[0]), "configuration changed along the path"
    dt = np.diff(t)
    # The stamps set the timing where the limits allow it: never faster, and only the start and the end (from
    # and to rest) slower; to whole stream cycles, the interior is as stamped within 0.2 %.
    assert np.all(dt >= (1.0 - 1e-9) / PATH_RATE_HZ)
    assert np.median(dt) == pytest.approx(1.0 / PATH_RATE_HZ, rel=2e-3)
    assert dt[0] > 1.0 / PATH_RATE_HZ and dt[-1] > 1.0 / PATH_RATE_HZ
    steps = np.abs(np.diff(q, axis=0))
    assert np.all(steps <= arm.velocity_limit_rad_s * dt[:, None] + 1e-12)
    solved = client.wait_report(seq, lambda s: values(s).get("target") == "path", 10.0)
    assert solved is not None and solved.level == DiagnosticStatus.OK, solved
    v = values(solved)
    assert v["path_config_changes"] == "0" and v["path_failed_index"] == ""
    assert float(v["path_max_joint_step_rad"]) == pytest.approx(steps.max(), rel=1e-12)
    assert float(v["path_max_step_over_vmax_dt"]) <= 1.0
    # Streaming: every point reaches the bridge, in order, then the arm settles on the last one.
    done = client.wait_report(seq, lambda s: "streamed" in s.message, t[-1] + 15.0)
    assert done is not None, f"path was not streamed to the end: {node.bridge.last_fault} {node.bridge.stats}"
    assert client.n_targets() == n_cmd + PATH_POINTS
    sent = np.array([list(m.position) for m in client.targets[n_cmd:]])
    np.testing.assert_array_equal(sent, q)
    assert _wait_converged(client, arm, Ts[-1])[0]


def _far_joint_limit_pose(arm):
    """Elbow beyond its limit: joint 4 does not depend on psi, so no arm angle can satisfy it."""
    q = arm.mid_rad.copy()
    q[1], q[3] = 0.3, arm.upper_rad[3] + 0.3
    return forward_kinematics(arm, q)


def _bad_cases(client, arm):
    _, T_ok = _goal(arm)
    nan = client.pose_msg(T_ok)
    nan.pose.position.x = math.nan
    wrong_frame = client.pose_msg(T_ok, frame_id="world")
    zero_q = client.pose_msg(T_ok)
    o = zero_q.pose.orientation
    o.x = o.y = o.z = o.w = 0.0
    unreachable = T_ok.copy()
    unreachable[:3, 3] = [3.0, 0.0, 0.4]
    fast = eq54_circle(5)                        # 72 deg of circle per 1 ms step: beyond v_max * dt
    limits = np.stack([T_ok, _far_joint_limit_pose(arm)])
    return [
        ("nan", lambda: client.pose_pub.publish(nan), "not finite"),
        ("frame", lambda: client.pose_pub.publish(wrong_frame), "frame_id 'world' is unknown"),
        ("zero_quaternion", lambda: client.pose_pub.publish(zero_q), "quaternion is zero"),
        ("unreachable", lambda: client.send_pose(unreachable), "out of reach"),
        ("joint_limit_pose", lambda: client.send_pose(_far_joint_limit_pose(arm)), "no feasible arm angle"),
        ("velocity_path", lambda: client.send_path(fast, rate_hz=1000.0), "path stopped at point 1"),
        ("joint_limit_path", lambda: client.send_path(limits, rate_hz=10.0), "path stopped at point 1"),
        ("nan_path", lambda: client.send_path(np.stack([T_ok, np.full((4, 4), np.nan)])), "path point 1"),
    ]


def test_bad_input_leaves_node_alive_and_sends_nothing(system):
    node, client = system
    arm = node.params.arm
    assert wait_for(node.worker.idle, 20.0)
    for name, send, expect in _bad_cases(client, arm):
        before_wire = node.bridge.commanded().copy()
        before_cmds = node.bridge.stats.get("commands", 0)
        n_cmd, seq, n_js = client.n_targets(), client.last_report_seq(), len(client.joint_states)
        send()
        status = client.wait_report(seq, lambda s: s.level == DiagnosticStatus.ERROR, 10.0)
        assert status is not None, f"{name}: no error on /diagnostics"
        assert expect in status.message, f"{name}: {status.message}"
        time.sleep(0.2)
        assert node.bridge.stats.get("commands", 0) == before_cmds, name
        np.testing.assert_array_equal(node.bridge.commanded(), before_wire, err_msg=name)
        assert client.n_targets() == n_cmd, name
        assert node.bridge.state.name == "ENABLED", f"{name}: {node.bridge.last_fault} {node.bridge.stats}"
        assert wait_for(lambda n_js=n_js: len(client.joint_states) > n_js + 5, 2.0), f"{name}: joint_states stopped"
    # Still serving: a good pose goes through afterwards.
    q, T = _goal(arm)
    n_cmd = client.n_targets()
    client.send_pose(T)
    assert wait_for(lambda: client.n_targets() == n_cmd + 1, 10.0)


def test_services(system, capfd):
    node, client = system
    assert wait_for(node.worker.idle, 20.0)
    refused = client.call("set_zero")
    assert not refused.success and "DISABLED" in refused.message
    assert node.bridge.state.name == "ENABLED"
    assert client.call("estop").success and node.bridge.state.name == "ESTOP"
    # in ESTOP, disable sends DISABLE but does not leave it; set_zero names the way out (clear_fault)
    stays = client.call("disable")
    assert "stays ESTOP until clear_fault" in stays.message and node.bridge.state.name == "ESTOP", stays.message
    zero_refused = client.call("set_zero")
    assert not zero_refused.success and "call clear_fault first" in zero_refused.message, zero_refused.message
    n_cmd, seq = client.n_targets(), client.last_report_seq()
    client.send_pose(_goal(node.params.arm)[1])
    status = client.wait_report(seq, lambda s: s.level == DiagnosticStatus.ERROR, 10.0)
    assert status is not None and "BRIDGE_REFUSED" in values(status)["status"]
    assert client.n_targets() == n_cmd
    assert client.call("clear_fault").success and node.bridge.state.name == "DISABLED"
    assert client.call("enable").success and node.bridge.state.name == "ENABLED"
    assert client.call("disable").success and node.bridge.state.name == "DISABLED"
    assert wait_for(lambda: np.max(np.abs(client.latest_q() - node.bridge.measured().position_rad)) <= RAD_PER_MDEG,
                    5.0)
    q_before = client.latest_q()
    capfd.readouterr()
    zeroed = client.call("set_zero")
    assert zeroed.success, zeroed.message
    # the new offsets, which the user must put into can.zero_offset_rad, are in the node's ROS log (the bridge's
    # Python log record, through RosLogHandler; before, an INFO record of the bridge went nowhere)
    time.sleep(0.2)
    err = capfd.readouterr().err
    assert "zero_offset_rad is now" in err and "[armangle_ik]" in err, err[-2000:]
    # set_zero zeroes in place (issue 11): the joints report offset 0 here and the bridge's zero_offset_rad becomes
    # this pose, so the model frame, and joint_states, stay where they were.
    assert np.max(np.abs(node.bridge.zero_offset_rad - q_before)) <= RAD_PER_MDEG
    assert wait_for(lambda: np.max(np.abs(client.latest_q() - q_before)) <= RAD_PER_MDEG, 5.0)
    bridge_diag = [s for d in client.diagnostics[-3:] for s in d.status if s.name == "armangle_ik: bridge"]
    assert bridge_diag and values(bridge_diag[-1])["bridge_state"] == "DISABLED"


class RecordingLogger:
    """A stand-in for a node's ROS logger: what RosLogHandler hands it, as (severity, message)."""

    def __init__(self):
        self.seen = []

    def error(self, msg):
        self.seen.append(("error", msg))

    def warning(self, msg):
        self.seen.append(("warning", msg))

    def info(self, msg):
        self.seen.append(("info", msg))


def test_ros_log_handler_forwards_the_package_log_at_its_severity():
    """The pure rooms log with Python's logging; the node forwards their records to its ROS logger (one call
    site per severity, as rclpy requires), and stops when the node is destroyed."""
    import logging

    from armangle_ik_ros.node.ik_node import RosLogHandler

    fake = RecordingLogger()
    handler = RosLogHandler(fake).attach()
    bridge_log = logging.getLogger("armangle_ik_ros.can_bridge.bridge")
    try:
        bridge_log.error("CAN bridge FAULT: %s", "test")
        bridge_log.warning("w")
        bridge_log.info("zeroed")
        bridge_log.debug("not shown")
    finally:
        handler.detach()
    bridge_log.error("after detach")
    assert fake.seen == [("error", "CAN bridge FAULT: test"), ("warning", "w"), ("info", "zeroed")]
    # the real rclpy logger takes the handler's calls at several severities
    real = RosLogHandler(rclpy.logging.get_logger("armangle_ik_log_handler_test"))
    failed = []
    real.handleError = failed.append       # emit() swallows an rclpy error (call site at two severities): see it
    real.attach()
    try:
        bridge_log.error("e")
        bridge_log.warning("w")
        bridge_log.info("i")
        bridge_log.error("e again")
    finally:
        real.detach()
    assert failed == []


def test_ros_log_handler_routes_each_bridges_records_to_its_own_node(capsys):
    """Several nodes in one process (both arms of a humanoid): a record that carries a bridge's token reaches only
    the node that claimed it; one of no bridge, or of a token nobody claimed, reaches every node; one of a node
    already detached reaches no node, only Python's last-resort stderr line."""
    import logging

    from armangle_ik_ros.can_bridge.bridge import LOG_OWNER_ATTR
    from armangle_ik_ros.node.ik_node import RosLogHandler

    base = logging.getLogger("armangle_ik_ros.can_bridge.bridge")
    left_bridge, right_bridge, nobodys = object(), object(), object()

    def of(owner):
        return logging.LoggerAdapter(base, {LOG_OWNER_ATTR: owner})

    left, right = RecordingLogger(), RecordingLogger()
    h_left = RosLogHandler(left).attach()
    h_right = RosLogHandler(right).attach()
    try:
        h_left.claim(left_bridge)
        h_right.claim(right_bridge)
        of(left_bridge).error("left FAULT")
        of(right_bridge).warning("right refused")
        base.warning("no bridge")
        of(nobodys).info("nobody's")
        h_left.detach()
        capsys.readouterr()
        of(left_bridge).error("left after its node is gone")
        assert "left after its node is gone" in capsys.readouterr().err
        of(right_bridge).info("right still")
    finally:
        h_left.detach()
        h_right.detach()
    assert left.seen == [("error", "left FAULT"), ("warning", "no bridge"), ("info", "nobody's")]
    assert right.seen == [("warning", "right refused"), ("warning", "no bridge"), ("info", "nobody's"),
                          ("info", "right still")]


def test_two_nodes_in_one_process_log_only_their_own_bridge(system, capfd):
    """A second node (namespace /right, its own bus) beside the module's: its bridge's records are in its own ROS
    log and not in the first node's (before, every node logged every bridge) -- from the first one, the bus-load
    warning of the bridge's constructor (a 125 kbit/s bus here), to set_zero's INFO record."""
    from armangle_ik_ros.can_bridge import BridgeError

    node_a, _ = system
    capfd.readouterr()
    right = RunningNode({"can.channel": "test_node_ros_right", "can.watchdog_ms": 500, "can.bitrate": 125_000,
                         "can.feedback_timeout_cycles": 40}, args=["--ros-args", "-r", "__ns:=/right"])
    rec_a, rec_b = RecordingLogger(), RecordingLogger()
    node_b = right.node
    saved = node_a._log_handler._ros, node_b._log_handler._ros
    node_a._log_handler._ros, node_b._log_handler._ros = rec_a, rec_b
    try:
        started = capfd.readouterr().err
        deadline = time.monotonic() + 10.0
        while True:           # set_zero needs a confirmed standstill of the just-started simulator's joints
            try:
                node_b.bridge.set_zero()
                break
            except BridgeError:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.1)
    finally:
        node_a._log_handler._ros, node_b._log_handler._ros = saved
        right.stop()
    load = [line for line in started.splitlines() if "of a 125000 bit/s bus" in line]
    assert len(load) == 1 and "[right.armangle_ik]" in load[0], started[-3000:]
    assert any("zeroed" in m for _, m in rec_b.seen), rec_b.seen
    assert not any("zeroed" in m for _, m in rec_a.seen), rec_a.seen


def test_self_test_does_not_touch_another_node_on_its_domain(system):
    """`ik_node --self-test` draws a domain of its own; where it shares one with a running node anyway (here:
    ARMANGLE_TEST_DOMAIN_ID, the session's, which it honours), its enable, target_pose and the joints it reads are
    names of its own run: it passes, and the other node gets no target. Before, it enabled and moved any
    armangle_ik node on the user's domain (and read whichever joint_states came)."""
    import os
    import subprocess
    import sys

    node, client = system
    n_targets = client.n_targets()
    env = dict(os.environ)
    env["ARMANGLE_IK_NO_NUMBA"] = "1"
    proc = subprocess.run([sys.executable, "-m", "armangle_ik_ros.node.ik_node", "--self-test"], env=env,
                          capture_output=True, text=True, timeout=180)
    out = proc.stdout + proc.stderr
    assert proc.returncode == 0 and "self-test OK" in out, out[-3000:]
    assert f"ROS_DOMAIN_ID {os.environ['ROS_DOMAIN_ID']}" in out, out[-3000:]     # the shared domain, indeed
    time.sleep(0.5)
    assert client.n_targets() == n_targets
