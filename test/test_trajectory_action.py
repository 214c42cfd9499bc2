"""FollowJointTrajectory and the joint_trajectory topic, cross-process: the node (with its simulated controller)
runs in a process of its own (trajectory_node_host.py, fault injection on its stdin), this process is the
client with a real rclpy ActionClient, as MoveIt's simple controller manager would be.

One node for the module; the tests run in file order and leave the bridge ENABLED (the host's `recover`).

The tolerance tests test the action's own supervision, not the drive's: the slowed or stuck joint stays within a
drive's following-error window (issue 11's supervision: 1 deg by default) while it leaves the goal's path or goal
tolerance, so that a bridge supervising its joints would not fault first.
"""
from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")

from builtin_interfaces.msg import Duration, Time  # noqa: E402
from diagnostic_msgs.msg import DiagnosticStatus  # noqa: E402
from rclpy.action import ActionClient  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from trajectory_msgs.msg import JointTrajectory  # noqa: E402

from armangle_ik_ros.can_bridge import CanBridge  # noqa: E402
from armangle_ik_ros.can_bridge.protocol import RAD_PER_MDEG  # noqa: E402
from armangle_ik_ros.kinematics import ArmModel, forward_kinematics  # noqa: E402
from armangle_ik_ros.kinematics.error_bounds import fk_position_bound_m  # noqa: E402
from armangle_ik_ros.motion import time_path  # noqa: E402
from armangle_ik_ros.node.client import NodeClient, wait_for  # noqa: E402
from armangle_ik_ros.node.conversions import fill_joint_trajectory, seconds_to_duration  # noqa: E402

REPO = Path(__file__).resolve().parent.parent
ARM = ArmModel.preset("iiwa14")
NAMES = list(ARM.joint_names)
ACTION = "/armangle_ik/follow_joint_trajectory"
# Relaxed CAN timing on a shared 2-core machine, as in test_node_ros.py; the bridge's tests cover its defaults.
NODE_PARAMS = {"auto_enable": True, "can.channel": "test_trajectory_action", "can.watchdog_ms": 500,
               "can.feedback_timeout_cycles": 40}


def _env(base: dict[str, str]) -> dict[str, str]:
    env = dict(base)
    env["PYTHONPATH"] = os.pathsep.join([str(REPO), *[p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p]])
    return env


class Host:
    """The node process: start, send fault-injection commands, read its log."""

    def __init__(self, env: dict[str, str], log_path: Path, params: dict) -> None:
        self.log_path = log_path
        self._log = log_path.open("w")
        host = str(REPO / "test" / "trajectory_node_host.py")
        self.proc = subprocess.Popen([sys.executable, host, json.dumps(params)], cwd=REPO, env=_env(env),
                                     stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=self._log, text=True,
                                     bufsize=1)
        line = self.proc.stdout.readline()
        assert line.strip() == "READY", f"node host did not start: {line!r}\n{self.log()}"

    def command(self, text: str) -> str:
        self.proc.stdin.write(text + "\n")
        self.proc.stdin.flush()
        answer = self.proc.stdout.readline().strip()
        assert answer.startswith("OK"), f"{text}: {answer}\n{self.log()}"
        return answer

    def log(self) -> str:
        self._log.flush()
        return self.log_path.read_text()[-4000:]

    def close(self) -> int:
        try:
            self.proc.stdin.write("quit\n")
            self.proc.stdin.flush()
            rc = self.proc.wait(timeout=30)
        except (subprocess.TimeoutExpired, BrokenPipeError, OSError):
            self.proc.kill()
            rc = self.proc.wait()
        self._log.close()
        return rc


class Client:
    """ActionClient + joint_states/feedback recorder, spinning its own executor."""

    def __init__(self, action_type, log: Callable[[], str] = lambda: "") -> None:
        self.F = action_type
        self.log = log                                     # the node's log, for failure messages
        self.node = rclpy.create_node("armangle_ik_trajectory_test_client")
        self.lock = threading.Lock()
        self.joint_states: list[JointState] = []
        self.joint_command: JointState | None = None       # the wire set-point, latest
        self.node.create_subscription(JointState, "joint_states", self._on_js, 50)
        self.node.create_subscription(JointState, "joint_command", self._on_command, 50)
        self.action = ActionClient(self.node, action_type, ACTION)
        self.topic = self.node.create_publisher(JointTrajectory, "joint_trajectory", 10)
        self.executor = SingleThreadedExecutor()
        self.executor.add_node(self.node)
        self._thread = threading.Thread(target=self.executor.spin, daemon=True)
        self._thread.start()

    def _on_js(self, msg):
        with self.lock:
            self.joint_states.append(msg)

    def _on_command(self, msg):
        with self.lock:
            self.joint_command = msg

    def q_command(self) -> np.ndarray:
        with self.lock:
            return np.array(self.joint_command.position)

    def q(self) -> np.ndarray:
        """The latest joint_states received: on a loaded machine it may be well behind the arm (messages queue)."""
        with self.lock:
            return np.array(self.joint_states[-1].position)

    def q_now(self, timeout_s: float = 5.0) -> np.ndarray:
        """The joints as of now: the first joint_states stamped at or after this call (the node's clock and ours
        are the same system clock)."""
        now_ns = self.node.get_clock().now().nanoseconds

        def fresh():
            with self.lock:
                return next((m for m in reversed(self.joint_states)
                             if m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec >= now_ns), None)
        assert wait_for(lambda: fresh() is not None, timeout_s), f"no joint_states newer than now\n{self.log()}"
        return np.array(fresh().position)

    def close(self) -> None:
        self.executor.shutdown(timeout_sec=2.0)
        self.action.destroy()
        self.node.destroy_node()

    def _in_spin(self, request, *args, **kwargs):
        """Call an ActionClient request (send_goal_async, get_result_async, cancel_goal_async) on the executor's
        thread and return its future. rclpy's ActionClient registers the future after it sends the request, so
        from another thread the answer can arrive in between; the client then drops it ("Ignoring unexpected goal
        response") and the future never completes (seen under load)."""
        task = self.executor.create_task(request, *args, **kwargs)
        assert wait_for(task.done, 10.0), f"executor did not run the request\n{self.log()}"
        return task.result()

    def send(self, goal, timeout_s: float = 10.0):
        feedback: list[tuple[float, object]] = []
        future = self._in_spin(self.action.send_goal_async, goal,
                               feedback_callback=lambda m: feedback.append((time.monotonic(), m.feedback)))
        assert wait_for(future.done, timeout_s), f"goal not answered in {timeout_s} s\n{self.log()}"
        handle = future.result()
        assert handle.accepted, "the server accepts every goal and answers with a result code"
        return handle, feedback

    def result_async(self, handle):
        return self._in_spin(handle.get_result_async)

    def cancel_async(self, handle):
        return self._in_spin(handle.cancel_goal_async)

    def result(self, handle, timeout_s: float = 30.0):
        future = self.result_async(handle)
        assert wait_for(future.done, timeout_s), f"no result in {timeout_s} s\n{self.log()}"
        return future.result()

    def run(self, goal, timeout_s: float = 30.0):
        handle, feedback = self.send(goal)
        res = self.result(handle, timeout_s)
        return res.status, res.result, feedback


def trajectory(points: list[tuple[float, np.ndarray]], names=NAMES, velocities=None) -> JointTrajectory:
    """A JointTrajectory of (time_from_start_s, positions) points, optionally with velocities."""
    msg = fill_joint_trajectory(JointTrajectory(), names, Time(), "", [q for _, q in points], [t for t, _ in points])
    for p, v in zip(msg.points, [] if velocities is None else velocities, strict=velocities is not None):
        p.velocities = [float(x) for x in v]
    return msg


def _target(k: float) -> np.ndarray:
    return ARM.mid_rad + k * ARM.half_range_rad * np.array([1, 0.5, -1, 1, 0.5, -0.5, 1.0])


def _far_target(q_now: np.ndarray, k: float = 0.3) -> np.ndarray:
    """_target(k) or _target(-k), whichever is further from q_now: a move of at least k * half range on the joint
    that moves most, wherever an earlier test left the arm."""
    return max((_target(k), _target(-k)), key=lambda q: float(np.max(np.abs(q - q_now))))


@pytest.fixture(scope="module")
def system(control_msgs_env, tmp_path_factory):
    from control_msgs.action import FollowJointTrajectory

    assert os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"
    host = Host(control_msgs_env, tmp_path_factory.mktemp("trajectory") / "node.log", NODE_PARAMS)
    context_ok = not rclpy.ok()
    if context_ok:
        rclpy.init()
    client = Client(FollowJointTrajectory, host.log)
    try:
        assert client.action.wait_for_server(timeout_sec=30.0), "no action server\n" + host.log()
        assert wait_for(lambda: len(client.joint_states) > 0, 20.0), "no joint_states\n" + host.log()
        yield host, client
    finally:
        client.close()
        if context_ok:
            rclpy.shutdown()
        rc = host.close()
    assert rc == 0, host.log()


@pytest.fixture(autouse=True)
def healthy(system):
    """Each test starts ENABLED: a fault left by an earlier test (or by a stalled process on a loaded machine)
    is cleared first, so it does not show up as this test's failure."""
    host, client = system
    assert host.command("recover") == "OK ENABLED", host.log()
    # A joint freed by `recover` still travels to its set-point: start from rest.
    assert wait_for(lambda: np.max(np.abs(client.joint_states[-1].velocity)) < 1e-3, 15.0), host.log()


def _goal(F, points, unchecked_path=True, **kw):
    """A goal; unless asked, with the path tolerances off (-1): on a loaded shared machine the tracking error
    of a stalled process would otherwise fail tests about something else. The tests of the path tolerance
    set it themselves (entries given later win)."""
    goal = F.Goal()
    goal.trajectory = trajectory(points, **{k: v for k, v in kw.items() if k in ("names", "velocities")})
    if unchecked_path:
        goal.path_tolerance = [_tolerance(name, -1.0) for name in NAMES]
    return goal


def test_goal_succeeds_and_fk_of_measured_joints_matches(system):
    host, client = system
    F = client.F
    q_mid, q_end = _target(0.15), _target(0.3)
    # Positions and velocities, as MoveIt sends them (the motion layer's spline through the points sets its own).
    v_mid = (q_end - client.q()) / 2.0
    goal = _goal(F, [(1.0, q_mid), (2.0, q_end)], velocities=[v_mid, np.zeros(7)])
    # A tight goal tolerance, so that success means the measured joints are at the last point.
    tol = 2 * RAD_PER_MDEG
    for name in NAMES:
        goal.goal_tolerance.append(_tolerance(name, tol))
    goal.goal_time_tolerance = seconds_to_duration(5.0, Duration())   # a loaded machine stalls; tested elsewhere
    # Where the stream holds the arm (the trajectory starts there): the wire set-point, within its rounding.
    assert wait_for(lambda: client.joint_command is not None, 5.0), "no joint_command"
    q_hold = client.q_command()
    t0 = time.monotonic()
    status, result, feedback = client.run(goal)
    assert status == 4 and result.error_code == F.Result.SUCCESSFUL, (status, result.error_string, host.log())
    q_meas = client.q_now()
    assert np.max(np.abs(q_meas - q_end)) <= tol + RAD_PER_MDEG       # it holds there: still within, a message later
    # FK of the measured joints matches FK of the last point within what the joint error allows.
    err = np.linalg.norm(forward_kinematics(ARM, q_meas)[:3, 3] - forward_kinematics(ARM, q_end)[:3, 3])
    assert err <= fk_position_bound_m(ARM, q_end, tol + RAD_PER_MDEG) + 1e-9, err
    assert "stamps kept" in result.error_string, result.error_string
    # Feedback at >= 10 Hz while it ran (counted over the run: single gaps measure the shared machine's stalls
    # of two processes), each with desired, actual and error = desired - actual.
    times = np.array([t for t, _ in feedback])
    assert len(times) >= 10 * 2.0, len(times)
    for _, fb in feedback:
        assert list(fb.joint_names) == NAMES
        d, a, e = (np.array(p.positions) for p in (fb.desired, fb.actual, fb.error))
        np.testing.assert_allclose(e, d - a, atol=1e-12)
        # desired is the motion layer's reference: position, velocity and acceleration within the limits.
        assert np.all(np.abs(fb.desired.velocities) <= ARM.velocity_limit_rad_s)
        assert np.all(np.abs(fb.desired.accelerations) <= ARM.acceleration_limit_rad_s2)
    # The reference starts where the arm was and reaches the last point at its time, at rest.
    fb_t = np.array([fb.desired.time_from_start.sec + 1e-9 * fb.desired.time_from_start.nanosec for _, fb in feedback])
    assert np.all(np.diff(fb_t) >= 0) and fb_t[0] < 0.2
    moving = [fb for (_, fb), t in zip(feedback, fb_t, strict=True) if 0.5 <= t <= 1.5]
    assert moving and max(np.max(np.abs(fb.desired.velocities)) for fb in moving) > 0.05
    last = [fb for (_, fb), t in zip(feedback, fb_t, strict=True) if t >= 2.0]
    assert last and np.allclose(last[0].desired.positions, q_end, atol=1e-12) and not any(last[0].desired.velocities)
    assert time.monotonic() - t0 >= 2.0
    # desired is the motion layer's reference: at time_from_start t, sample t / dt of motion.time_path through where
    # the arm was held and the goal's points at their stamps (its spline, not the goal's velocities, not an
    # interpolation of the node's own, not the measured joints, which lag it).
    bridge = CanBridge(None, ARM)
    expect = time_path(np.vstack([q_hold, q_mid, q_end]), bridge.planning_limits, bridge.period_s,
                       time_s=[0.0, 1.0, 2.0], lower_rad=ARM.lower_rad, upper_rad=ARM.upper_rad)
    assert expect.stamps_kept
    worst_q = worst_v = lag = 0.0
    for (_, fb), t in zip(feedback, fb_t, strict=True):
        k = min(round(t / bridge.period_s), len(expect.q_rad) - 1)
        worst_q = max(worst_q, np.max(np.abs(np.array(fb.desired.positions) - expect.q_rad[k])))
        worst_v = max(worst_v, np.max(np.abs(np.array(fb.desired.velocities) - expect.v_rad_s[k])))
        lag = max(lag, np.max(np.abs(fb.error.positions)))
    # The hold set-point is rounded to 0.001 deg; the spline moves its samples by no more than that.
    assert worst_q <= 2 * RAD_PER_MDEG and worst_v <= 1e-3, (worst_q, worst_v)
    assert lag > 10 * worst_q, "the measured joints lag the reference: desired must not be the measured position"


def _tolerance(name: str, position: float, velocity: float = 0.0):
    from control_msgs.msg import JointTolerance

    return JointTolerance(name=name, position=float(position), velocity=float(velocity), acceleration=0.0)


def test_a_last_point_still_moving_ends_at_rest_and_the_node_says_so(system):
    """The timing is from rest to rest: a last point with velocities above stopped_velocity_tolerance_rad_s
    ends at rest on that point; the node warns, naming the joint (it used to say nothing)."""
    host, client = system
    F = client.F
    q_end = _target(0.1)
    v_end = np.zeros(7)
    v_end[2] = 0.2
    status, result, _ = client.run(_goal(F, [(1.5, q_end)], velocities=[v_end]))
    assert status == 4 and result.error_code == F.Result.SUCCESSFUL, (status, result.error_string, host.log())
    assert wait_for(lambda: f"asks joint {NAMES[2]} for 0.2 rad/s" in host.log(), 5.0), host.log()
    assert "ends at rest on that point" in host.log()


def test_each_invalid_goal_gets_its_code_and_moves_nothing(system):
    host, client = system
    F = client.F
    q_now = client.q_now()
    q1 = _target(0.2)
    over = q1.copy()
    over[3] = ARM.upper_rad[3] + 0.05
    old = _goal(F, [(0.5, q1)])
    old.trajectory.header.stamp = client.node.get_clock().now().to_msg()
    old.trajectory.header.stamp.sec -= 10
    def late():                                               # stamped 0.5 s before it is sent: it would start part-way
        goal = _goal(F, [(1.0, q1)])
        goal.trajectory.header.stamp = (client.node.get_clock().now()
                                        - rclpy.duration.Duration(seconds=0.5)).to_msg()
        return goal
    unknown_tol = _goal(F, [(1.0, q1)])
    unknown_tol.path_tolerance.append(_tolerance("elbow", 0.1))
    cases = [
        ("unknown joint", _goal(F, [(1.0, q1)], names=[*NAMES[:6], "wrist"]), F.Result.INVALID_JOINTS, "unknown joint"),
        ("missing joint", _goal_missing(F, q1), F.Result.INVALID_JOINTS, "missing joint"),
        ("unknown tolerance joint", unknown_tol, F.Result.INVALID_JOINTS, "elbow"),
        ("times not increasing", _goal(F, [(1.0, q1), (1.0, q1)]), F.Result.INVALID_GOAL, "times must increase"),
        ("outside the limits", _goal(F, [(1.0, over)]), F.Result.INVALID_GOAL, "outside its limits"),
        ("no points", _goal(F, []), F.Result.INVALID_GOAL, "no points"),
        ("start not here", _goal(F, [(0.0, q1), (1.0, q1)]), F.Result.INVALID_GOAL, "starts at t = 0"),
        ("old stamp", old, F.Result.OLD_HEADER_TIMESTAMP, "ended before it arrived"),
        ("late stamp", late, F.Result.OLD_HEADER_TIMESTAMP, "in the past"),
    ]
    for name, goal, code, words in cases:
        status, result, feedback = client.run(goal() if callable(goal) else goal)
        assert status == 6, f"{name}: status {status}"                      # ABORTED
        assert result.error_code == code, f"{name}: {result.error_code} {result.error_string}"
        assert words in result.error_string, f"{name}: {result.error_string}"
        assert not feedback, name
    time.sleep(0.3)
    assert np.max(np.abs(client.q_now() - q_now)) <= RAD_PER_MDEG, "a refused goal moved the arm"


def _goal_missing(F, q1):
    goal = _goal(F, [(1.0, q1[:6])], names=NAMES[:6])
    return goal


def test_cancel_stops_the_arm(system):
    host, client = system
    F = client.F
    q_start, q_end = client.q_now(), _target(-0.3)
    handle, feedback = client.send(_goal(F, [(4.0, q_end)]))
    def moving_and_away():
        return feedback and (np.max(np.abs(feedback[-1][1].actual.velocities)) > 0.05
                             and np.max(np.abs(np.array(feedback[-1][1].actual.positions) - q_start)) > 0.1)
    assert wait_for(moving_and_away, 10.0), "the arm should be moving, and away from its start, when cancelled"
    cancel = client.cancel_async(handle)
    assert wait_for(cancel.done, 5.0)
    res = client.result(handle)
    assert res.status == 5, (res.status, res.result.error_string)                       # CANCELED
    assert "cancelled" in res.result.error_string
    # Stopped part-way: neither at the start nor at the end, and it stays there.
    time.sleep(0.5)
    q_stop = client.q_now()
    time.sleep(0.5)
    assert np.max(np.abs(client.q_now() - q_stop)) <= RAD_PER_MDEG
    assert np.max(np.abs(q_stop - q_end)) > 0.1 and np.max(np.abs(q_stop - q_start)) > 0.05
    assert len(feedback) < 4.0 * 20 * 0.6


def test_new_goal_preempts_the_old_one(system):
    host, client = system
    F = client.F
    first, _ = client.send(_goal(F, [(4.0, _target(0.3))]))
    time.sleep(0.8)
    q_end = _target(0.1)
    second, _ = client.send(_goal(F, [(2.5, q_end)]))
    res1 = client.result(first)
    assert res1.status == 6 and "preempted by a newer goal" in res1.result.error_string, res1.result.error_string
    res2 = client.result(second)
    assert res2.status == 4 and res2.result.error_code == F.Result.SUCCESSFUL, res2.result.error_string
    assert np.max(np.abs(client.q_now() - q_end)) <= 0.002 + RAD_PER_MDEG


# issue 11's default following-error window of the drive supervision (can_bridge/supervision.py on its branch)
DRIVE_FOLLOWING_WINDOW_RAD = math.radians(1.0)


def _run_injected(host, client, goal, injection: str):
    """Run `goal` with a host fault injection (`slow ...`, `stall ...`) in force, and `recover` after it whatever
    happens. Returns (status, result, feedback, elapsed_s)."""
    host.command(injection)
    try:
        t0 = time.monotonic()
        status, result, feedback = client.run(goal)
        return status, result, feedback, time.monotonic() - t0
    finally:
        host.command("recover")


def _one_joint_move(client, joint: int, distance_rad: float):
    q_start = client.q_now()
    q_end = q_start.copy()
    q_end[joint] += distance_rad
    return q_start, q_end


def test_slowed_joint_violates_the_path_tolerance(system):
    """Joint 4 moves 0.015 rad in 2 s (the motion layer's rest-to-rest cubic: peak 1.5 * 0.015 / 2 = 0.01125 rad/s)
    and is slowed to 30 % of that peak: it falls behind the reference by up to 0.0088 rad, beyond the goal's path
    tolerance of 0.002 rad. The bridge sends one sample per cycle, so a stream loop that runs late slows the
    reference too (on an idle 2-core VM the stream took 1.3-1.46x its time, and a joint slowed to 70 % of the
    peak stayed within 0.005 rad in 2 of 3 runs, as in a CI run): at 30 % the lag still passes 0.002 rad while the
    stream runs up to ~2.4x slower. The move is shorter than the drive's 1 deg following window, so the drive
    cannot fault first."""
    host, client = system
    F = client.F
    joint, distance, duration = 3, 0.015, 2.0
    _, q_end = _one_joint_move(client, joint, distance)
    cap = 0.3 * 1.5 * distance / duration
    tolerance = 0.002
    assert distance < DRIVE_FOLLOWING_WINDOW_RAD
    goal = _goal(F, [(duration, q_end)])
    goal.path_tolerance.append(_tolerance(NAMES[joint], tolerance))
    status, result, feedback, _ = _run_injected(host, client, goal,     # silent: no fault reported
                                                f"slow {joint + 1} {cap / ARM.velocity_limit_rad_s[joint]:.6f}")
    assert status == 6 and result.error_code == F.Result.PATH_TOLERANCE_VIOLATED, result.error_string
    assert f"joint {NAMES[joint]} position error" in result.error_string and f"{tolerance:g} rad" in result.error_string
    assert "controlled stop" in result.error_string
    # Caught at the first feedback beyond the tolerance (the last one sent; it may arrive after the result), before
    # the end, and the joint stayed within the drive's window.
    assert wait_for(lambda: any(abs(fb.error.positions[joint]) > tolerance for _, fb in feedback), 2.0)
    errors = np.array([abs(fb.error.positions[joint]) for _, fb in feedback])
    assert errors[-1] > tolerance and np.all(errors[:-1] <= tolerance), errors
    assert errors.max() < DRIVE_FOLLOWING_WINDOW_RAD
    caught_at_s = float(result.error_string.split(" at t = ")[1].split(" s")[0])   # trajectory time, not wall time
    assert 0.0 < caught_at_s < duration, result.error_string


def test_a_late_stream_loop_stretches_the_trajectory_and_the_result_says_so(system):
    """The node process is busy (a thread holds the GIL 12 ms in every 40 ms, longer than the 5 ms stream period):
    the bridge's stream loop falls more than a cycle behind and resynchronizes, and as it sends one sample per
    cycle (each step within v_max * dt and a_max * dt^2) the trajectory takes longer than timed. It still succeeds,
    and its result says by how much and how often the loop fell behind."""
    host, client = system
    F = client.F
    joint, distance, duration = 1, 0.02, 1.0
    _, q_end = _one_joint_move(client, joint, distance)
    goal = _goal(F, [(duration, q_end)])
    status, result, _, elapsed = _run_injected(host, client, goal, "stall 12 40")
    assert status == 4 and result.error_code == F.Result.SUCCESSFUL, result.error_string
    assert "its timed duration to stream" in result.error_string, result.error_string
    ratio = float(result.error_string.split("it took ")[1].split("x its timed duration")[0])
    behind = int(result.error_string.split("fell more than a cycle behind ")[1].split(" times")[0])
    assert ratio > 1.05 and behind > 0 and elapsed > ratio * duration * 0.95, (ratio, behind, elapsed)
    assert np.max(np.abs(client.q_now() - q_end)) <= 0.002 + RAD_PER_MDEG


def test_stuck_joint_violates_the_goal_tolerance_after_goal_time(system):
    """Joint 6 is stuck for a 0.012 rad move: 0.012 rad behind at the end (within the drive's 1 deg window), six
    times the default goal tolerance; no path tolerance on it, so the goal check must catch it, after
    goal_time_tolerance."""
    host, client = system
    F = client.F
    joint, distance = 5, 0.012
    _, q_end = _one_joint_move(client, joint, distance)
    goal = _goal(F, [(1.0, q_end)])
    goal.path_tolerance.append(_tolerance(NAMES[joint], -1.0))     # no path check on this joint: the goal catches it
    goal.goal_time_tolerance = seconds_to_duration(0.7, Duration())
    status, result, feedback, elapsed = _run_injected(host, client, goal, f"slow {joint + 1} 0.0")
    assert status == 6 and result.error_code == F.Result.GOAL_TOLERANCE_VIOLATED, result.error_string
    assert f"joint {NAMES[joint]} position error 0.01" in result.error_string
    assert "goal_time_tolerance 0.7 s" in result.error_string
    assert 1.0 + 0.7 <= elapsed <= 1.0 + 0.7 + 2.0
    errors = np.array([abs(fb.error.positions[joint]) for _, fb in feedback])
    assert errors.max() <= distance + 1e-6 < DRIVE_FOLLOWING_WINDOW_RAD


def test_too_fast_goal_is_retimed_within_the_limits(system):
    """path_timing 'retime' (the default, as for target_path): a goal faster than the joints can go runs slower,
    within v_max and a_max, and says by how much; with 'reject' it is refused (test_joint_trajectory.py)."""
    host, client = system
    F = client.F
    q_start = client.q_now()
    q_end = _far_target(q_start)
    stamped_s = 0.05
    goal = _goal(F, [(stamped_s, q_end)])
    t0 = time.monotonic()
    status, result, feedback = client.run(goal)
    elapsed = time.monotonic() - t0
    assert status == 4 and result.error_code == F.Result.SUCCESSFUL, result.error_string
    assert "retimed" in result.error_string and f"the stamped {stamped_s:.3f} s" in result.error_string
    need_s = float(np.max(np.abs(q_end - q_start) / ARM.velocity_limit_rad_s))   # at v_max throughout
    assert elapsed > 10 * stamped_s and elapsed > 0.5 * need_s
    for _, fb in feedback:
        assert np.all(np.abs(fb.desired.velocities) <= ARM.velocity_limit_rad_s)
    assert np.max(np.abs(client.q_now() - q_end)) <= 0.002 + RAD_PER_MDEG


def test_too_fast_goal_is_refused_with_path_timing_reject(system):
    """path_timing 'reject' (a node started with it): the same too-fast goal is refused as INVALID_GOAL with the
    factor it would need, and nothing moves."""
    host, client = system
    F = client.F
    q_start = client.q_now()
    q_end = _far_target(q_start)
    host.command("timing reject")
    try:
        status, result, feedback = client.run(_goal(F, [(0.05, q_end)]))
    finally:
        host.command("timing retime")
    assert status == 6 and result.error_code == F.Result.INVALID_GOAL, result.error_string
    assert "too fast" in result.error_string and "rejected (path timing policy 'reject')" in result.error_string
    assert "x the stamped 0.050 s" in result.error_string and not feedback
    time.sleep(0.3)
    assert np.max(np.abs(client.q_now() - q_start)) <= RAD_PER_MDEG, "a refused goal moved the arm"


def test_bridge_fault_aborts_with_the_fault(system):
    host, client = system
    F = client.F
    handle, feedback = client.send(_goal(F, [(3.0, _target(0.25))]))
    result = client.result_async(handle)
    assert wait_for(lambda: len(feedback) >= 5 or result.done(), 10.0)
    assert not result.done(), f"ended before the fault: {result.result().result.error_string}\n{host.log()}"
    host.command("fault 3")
    try:
        res = client.result(handle)
    finally:
        host.command("recover")
    assert res.status == 6, res.result.error_string
    assert "bridge FAULT" in res.result.error_string and "joint 3" in res.result.error_string, res.result.error_string


def test_joint_trajectory_topic(system, tmp_path):
    host, client = system
    q_end = _target(0.05)
    diag = NodeClient("armangle_ik_trajectory_topic_watch")
    try:
        assert wait_for(lambda: client.topic.get_subscription_count() > 0, 10.0)
        # The node re-publishes its last report every second: take the sequence number it has reached first.
        assert wait_for(lambda: diag.last_report_seq() > 0, 10.0)
        seq = diag.last_report_seq()
        bad = trajectory([(1.0, q_end)], names=[*NAMES[:6], "wrist"])
        client.topic.publish(bad)
        status = diag.wait_report(seq, lambda s: "joint_trajectory rejected" in s.message, 10.0)
        assert status is not None and status.level == DiagnosticStatus.ERROR and "wrist" in status.message
        client.topic.publish(trajectory([(1.5, q_end)]))
        assert wait_for(lambda: np.max(np.abs(client.q() - q_end)) <= RAD_PER_MDEG, 15.0), client.q() - q_end
        done = diag.wait_report(seq, lambda s: "joint trajectory of" in s.message and "streamed" in s.message, 10.0)
        assert done is not None and done.level == DiagnosticStatus.OK
    finally:
        diag.close()


def test_without_control_msgs_the_node_says_the_action_is_off(control_msgs_env, tmp_path):
    # control_msgs is importable here (apt or the stand-in): the node process is started with it blocked.
    code = ("import importlib.abc, sys\n"
            "class NoControlMsgs(importlib.abc.MetaPathFinder):\n"
            "    def find_spec(self, name, path, target=None):\n"
            "        if name.split('.')[0] == 'control_msgs':\n"
            "            raise ImportError('control_msgs blocked by the test')\n"
            "sys.meta_path.insert(0, NoControlMsgs())\n"
            "from armangle_ik_ros.node.ik_node import main\n"
            "sys.exit(main(['ik_node', '--duration-s', '1.0', '--ros-args', '-p', 'can.channel:=no_control_msgs']))\n")
    log = tmp_path / "node.log"
    with log.open("w") as out:
        proc = subprocess.run([sys.executable, "-c", code], cwd=REPO, env=_env(control_msgs_env), stdout=out,
                              stderr=subprocess.STDOUT, timeout=120)
    text = log.read_text()
    assert proc.returncode == 0, text[-3000:]
    assert "FollowJointTrajectory action OFF: control_msgs cannot be imported" in text, text[-3000:]
    assert "[WARN]" in text
