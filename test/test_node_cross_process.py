"""Cross-process: `ik_node` runs as its own process, `armangle-ik send-pose` publishes from a third one,
and this process watches joint_states converge to the pose (simulated controller)."""
from __future__ import annotations

import ast
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")

from armangle_ik_ros.can_bridge.protocol import RAD_PER_MDEG  # noqa: E402
from armangle_ik_ros.kinematics import ArmModel, forward_kinematics  # noqa: E402
from armangle_ik_ros.kinematics.rotations import matrix_to_quat  # noqa: E402
from armangle_ik_ros.node.client import NodeClient, measured_fk_error_and_bound, wait_for  # noqa: E402

REPO = Path(__file__).resolve().parent.parent


def _env():
    env = dict(os.environ)   # conftest set ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST and ROS_DOMAIN_ID
    env["PYTHONPATH"] = str(REPO) + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    return env


def test_pose_from_another_process_reaches_joint_states(tmp_path):
    assert os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"
    arm = ArmModel.preset("iiwa14")
    q_goal = arm.mid_rad + 0.25 * arm.half_range_rad * np.array([-1, 1, 0.5, 1, -1, 0.5, 1.0])
    T_goal = forward_kinematics(arm, q_goal)
    log_path = tmp_path / "ik_node.log"
    log = log_path.open("w")
    node = subprocess.Popen([sys.executable, "-m", "armangle_ik_ros.node.ik_node", "--ros-args",
                             "--params-file", str(REPO / "config" / "ik_node.yaml"),
                             "-p", "auto_enable:=true", "-p", "run_duration_s:=60.0",
                             # relaxed CAN timing on a shared 2-core machine (see test_node_ros.py)
                             "-p", "can.watchdog_ms:=500", "-p", "can.feedback_timeout_cycles:=40"],
                            cwd=REPO, env=_env(), stdout=log, stderr=subprocess.STDOUT, text=True)
    context = rclpy.context.Context()
    rclpy.init(context=context)
    client = NodeClient("armangle_ik_cross_process_watcher", context=context)
    try:
        assert wait_for(lambda: client.latest_q() is not None, 30.0), "no joint_states from the node process"
        pos = [repr(float(v)) for v in T_goal[:3, 3]]
        quat = [repr(float(v)) for v in matrix_to_quat(T_goal[:3, :3])]
        sender = subprocess.run([sys.executable, "-m", "armangle_ik_ros.cli.ros_tools", "send-pose", *pos,
                                 "--quat", *quat, "--wait-subscriber-s", "20"],
                                cwd=REPO, env=_env(), capture_output=True, text=True, timeout=60)
        assert sender.returncode == 0, sender.stdout + sender.stderr
        assert wait_for(lambda: client.n_targets() > 0, 20.0), \
            "no joint_target; send-pose said: " + sender.stdout + "; node log:\n" + log_path.read_text()[-3000:]
        q_cmd = np.array(client.targets[-1].position)
        assert np.linalg.norm(forward_kinematics(arm, q_cmd)[:3, 3] - T_goal[:3, 3]) <= 1e-9

        def settled():
            q = client.latest_q()
            return q is not None and np.max(np.abs(q - q_cmd)) <= 0.5 * RAD_PER_MDEG + 1e-12
        assert wait_for(settled, 20.0), f"joint_states did not settle: {client.latest_q() - q_cmd}"
        err, bound = measured_fk_error_and_bound(arm, client.latest_q(), T_goal)
        assert err <= bound, (err, bound)
    finally:
        client.close()
        rclpy.shutdown(context=context)
        if node.poll() is None:
            node.send_signal(signal.SIGINT)
        try:
            node.wait(timeout=20)
        except subprocess.TimeoutExpired:
            node.kill()
            node.wait()
        log.close()
    assert node.returncode == 0, log_path.read_text()[-3000:]


def test_the_node_collects_and_freezes_before_the_bridge_starts_and_freezes_again_before_enable():
    """A full garbage collection of the node process's start-up objects (~85,000: rclpy, numpy, numba's
    dispatchers, cantools, ruckig) holds the GIL for ~20-60 ms on an idle host and several times that on a
    loaded one, beyond the bridge's loop supervision (100 ms): with one core kept busy,
    test_signal_stops_the_node_in_order faulted that way in 6 of 6 runs, none with the freeze. And run while the
    bridge already streamed, it made a pyserial (slcan) heartbeat send time out. So the node collects and freezes
    before the bridge starts (no frames sent yet) and freezes what start-up added after it (young generations
    collected only) before it enables the bridge. Its own process: the test process freezes before every test."""
    code = "\n".join([
        "import gc",
        "from armangle_ik_ros.can_bridge import CanBridge",
        "from armangle_ik_ros.node.ik_node import RunningNode",
        "events = []",
        "real_freeze, real_enable, real_start = gc.freeze, CanBridge.enable, CanBridge.start",
        "gc.freeze = lambda: (events.append(('freeze', len(gc.get_objects()))), real_freeze())[1]",
        "CanBridge.start = lambda self: (events.append(('start', 0)), real_start(self))[1]",
        "CanBridge.enable = lambda self, *a, **k: (events.append(('enable', gc.get_freeze_count())),",
        "                                          real_enable(self, *a, **k))[1]",
        "with RunningNode({'auto_enable': True, 'can.channel': 'gc_freeze_test'}) as running:",
        "    pass",
        "print(events)",
    ])
    out = subprocess.run([sys.executable, "-c", code], cwd=REPO, env=_env(), capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == 0, out.stdout + out.stderr
    events = ast.literal_eval(out.stdout.strip().splitlines()[-1])
    names = [e[0] for e in events]
    assert names[:4] == ["freeze", "start", "freeze", "enable"], events
    assert events[0][1] > 10_000, events                  # the imports' objects, frozen before the stream starts
    assert events[3][1] >= events[0][1] + events[2][1] // 2, events   # and what start-up added, before enable


def _ignore_sigint():
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # as a shell's background job inherits it


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_signal_stops_the_node_in_order(tmp_path, sig):
    """SIGTERM (process managers) and SIGINT (launch tools, Ctrl-C) are an orderly stop: DISABLE to the
    joints, exit code 0, and no error from a worker publishing into a context that rclpy's own handler would
    have invalidated. The node starts with SIGINT ignored, as when a shell starts it in the background."""
    log_path = tmp_path / "ik_node.log"
    with log_path.open("w") as log:
        # Relaxed CAN timing, as in the other node tests: this test is about the order of the stop, and a 100 ms
        # stall of the node process on the shared 2-core machine (seen once while the sender started) would
        # fault the bridge's loop supervision at its default before the signal.
        node = subprocess.Popen([sys.executable, "-m", "armangle_ik_ros.node.ik_node", "--ros-args",
                                 "-p", "auto_enable:=true", "-p", f"can.channel:=signal_test_{int(sig)}",
                                 "-p", "can.watchdog_ms:=500", "-p", "can.feedback_timeout_cycles:=40"],
                                cwd=REPO, env=_env(), stdout=log, stderr=subprocess.STDOUT, text=True,
                                preexec_fn=_ignore_sigint)
        try:
            t_end = time.monotonic() + 30.0
            while "bridge ENABLED" not in log_path.read_text() and time.monotonic() < t_end:
                time.sleep(0.1)
            assert "bridge ENABLED" in log_path.read_text(), log_path.read_text()[-3000:]
            # Stop it mid-path, while its worker streams and publishes joint_command at 100 Hz.
            sender = subprocess.run([sys.executable, "-m", "armangle_ik_ros.cli.ros_tools", "send-path", "--circle",
                                     "eq54", "--wait-subscriber-s", "20"], cwd=REPO, env=_env(),
                                    capture_output=True, text=True, timeout=60)
            assert sender.returncode == 0, sender.stdout + sender.stderr
            while "streaming for" not in log_path.read_text() and time.monotonic() < t_end:
                time.sleep(0.05)
            assert "streaming for" in log_path.read_text(), log_path.read_text()[-3000:]
            time.sleep(0.5)
            node.send_signal(sig)
            node.wait(timeout=20)
        finally:
            if node.poll() is None:
                node.kill()
                node.wait()
    text = log_path.read_text()
    assert node.returncode == 0, text[-3000:]
    assert "shut down: bridge was ENABLED, DISABLE sent" in text, text[-3000:]
    assert "[ERROR]" not in text and "Traceback" not in text, text[-3000:]
    assert "[WARN]" in text and "path: CANCELLED" in text  # the stream was cut by the shutdown, and says so
