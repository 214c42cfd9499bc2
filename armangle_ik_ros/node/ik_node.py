"""Node `armangle_ik` (executable `ik_node`): target poses and paths in, joint commands to the CAN bridge out.

    ros2 run armangle_ik_ros ik_node --ros-args --params-file config/ik_node.yaml
    ik_node --self-test          # starts the simulator, moves to one pose, checks FK, exits 0/1

Glue only: parameters.py validates, conversions.py converts, path_runner.py solves (solver_jobs.py, in
solver_process.py) and streams on its own thread (latest target wins), report.py says what became of each
target, diagnostics.py formats /diagnostics, self_test.py is `--self-test`.
"""
from __future__ import annotations

import collections
import gc
import logging
import math
import os
import signal
import sys
import threading
import time
import traceback
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np
import rclpy
from builtin_interfaces.msg import Time as TimeMsg
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Path
from rcl_interfaces.msg import SetParametersResult
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.duration import Duration as RclpyDuration
from rclpy.executors import ExternalShutdownException, MultiThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory

from ..kinematics import forward_kinematics
from . import conversions as conv
from . import diagnostics as diag
from .frames import FrameResolver
from .parameters import NodeParams, ParameterError, coerce, declare, load_arm, params_from_values
from .path_runner import MotionWorker
from .report import Report, ReportStatus
from .trajectory_action import JointTrajectoryInterface
from .trajectory_executor import MotionExecutor

if TYPE_CHECKING:
    import can

    from ..can_bridge import CanBridge
    from ..mrj_sim import MrjSimulator

NODE_NAME = "armangle_ik"
# The CAN bridge's threads block on the bus many times per 5 ms cycle and must re-take the GIL each time;
# with Python's default 5 ms switch interval a busy thread (executor, client code) makes every re-take
# wait up to 5 ms, and the stream cycle stalls into watchdog faults (seen in tests). 0.5 ms bounds that.
GIL_SWITCH_INTERVAL_S = 0.0005


def open_hardware(params: NodeParams, log_owner: object | None = None) -> tuple[CanBridge, MrjSimulator | None,
                                                                               list[can.BusABC]]:
    """Bus, bridge and (optionally) the simulated controller. Returns (bridge, simulator | None, buses).
    log_owner: the token the bridge's log records carry (CanBridge's log_owner; RosLogHandler.claim)."""
    from ..can_bridge import BridgeConfig, CanBridge, open_bus

    c = params.can
    buses = []
    sim = None
    try:
        if params.start_simulator:
            from ..mrj_sim import MrjSimulator

            sim_bus = open_bus(interface=c.interface, channel=c.channel, bitrate=c.bitrate)
            buses.append(sim_bus)
            # The simulated joints are mounted like the real ones: same zero offsets and directions.
            sim = MrjSimulator(sim_bus, params.arm, initial_position_rad=params.simulator_initial_position_rad,
                               zero_offset_rad=c.zero_offset_rad, direction=c.direction, watchdog_ms=c.watchdog_ms)
            sim.start()
        bus = open_bus(interface=c.interface, channel=c.channel, bitrate=c.bitrate)
        buses.append(bus)
        cfg = BridgeConfig(rate_hz=c.rate_hz, zero_offset_rad=c.zero_offset_rad, direction=c.direction,
                           v_max_rad_s=tuple(float(v) for v in c.v_max_rad_s),
                           a_max_rad_s2=None if c.a_max_rad_s2 is None else tuple(float(v) for v in c.a_max_rad_s2),
                           j_max_rad_s3=None if c.j_max_rad_s3 is None else tuple(float(v) for v in c.j_max_rad_s3),
                           stop_timeout_s=c.stop_timeout_s, send_timeout_s=c.send_timeout_s,
                           feedback_timeout_cycles=c.feedback_timeout_cycles, heartbeat_hz=c.heartbeat_hz,
                           watchdog_ms=c.watchdog_ms, bitrate=c.bitrate)
        try:
            bridge = CanBridge(bus, params.arm, cfg, log_owner=log_owner)
        except ValueError as exc:     # e.g. v_max above the arm's limits, watchdog shorter than the cycle
            raise ParameterError(f"can.* parameters rejected by the bridge: {exc}") from exc
        bridge.start()
    except Exception:
        if sim is not None:
            sim.stop()
        for b in buses:
            b.shutdown()
        raise
    return bridge, sim, buses


def _state_name(bridge: CanBridge) -> str:
    state = bridge.state
    return getattr(state, "name", str(state))


# QoS (the README's interface table): a pose source may be best-effort (motion capture, teleoperation); the
# description and the last plan are latched for late joiners (RViz, loggers), as robot_state_publisher does.
TARGET_POSE_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT, durability=DurabilityPolicy.VOLATILE)
LATCHED_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
# joint_states / end_pose stop while any joint's latest feedback is older than this (controller off, bus down).
FEEDBACK_MAX_AGE_S = 0.5


class RosLogHandler(logging.Handler):
    """Python logging of the package's pure rooms (the CAN bridge's faults, zeroing, refusals; path timing) into
    the node's ROS log, each record at its severity. Without it such a record went to Python's last-resort
    handler: a bare stderr line for a warning or worse (a FAULT without severity, time or node name), nothing
    for INFO (the new zero offsets of set_zero).

    Several nodes in one process (both arms of a humanoid, tests) each attach one. A record that carries a
    bridge's token (its log_owner, as LOG_OWNER_ATTR) goes only to the node that claimed the token (the node
    claims it before it builds its bridge), so that one arm's bridge FAULT is not logged by the other arm's
    node; the record of a node already detached goes to none of them (Python's last-resort stderr line for a
    warning or worse). A record of no bridge, or of a token nobody claimed, goes to every node: path timing's,
    when the solver runs in the node's process (solver.separate_process false)."""

    LOGGER = "armangle_ik_ros"
    # Every attached handler, and the tokens of detached ones (bounded: a late record of a closed bridge), to
    # tell a record another node claimed from one nobody did.
    _attached: list[RosLogHandler] = []
    _retired: collections.deque = collections.deque(maxlen=64)
    _registry_lock = threading.Lock()

    def __init__(self, ros_logger) -> None:
        from ..can_bridge.bridge import LOG_OWNER_ATTR  # (python-can is imported where the node needs it)

        super().__init__(logging.INFO)
        self._ros = ros_logger
        self._owner_attr = LOG_OWNER_ATTR
        self._owners: list[object] = []

    def claim(self, owner) -> None:
        """Route the records that carry owner (the log_owner token given to a CanBridge) here alone."""
        with self._registry_lock:
            self._owners.append(owner)

    def _owns(self, owner) -> bool:
        return any(owner is o for o in self._owners)

    def filter(self, record: logging.LogRecord) -> bool:
        owner = getattr(record, self._owner_attr, None)
        if owner is not None and not self._owns(owner):
            with self._registry_lock:
                if any(h._owns(owner) for h in self._attached):
                    return False           # another node's bridge
                retired = any(owner is o for o in self._retired)
                first = self._attached[0] is self if self._attached else True   # (or self, detaching)
            if retired:                    # a detached node's bridge: to stderr once, as with no handler at all
                if first and logging.lastResort is not None and record.levelno >= logging.lastResort.level:
                    logging.lastResort.handle(record)
                return False
        return super().filter(record)

    def emit(self, record: logging.LogRecord) -> None:
        try:
            msg = self.format(record)
            # One call site per severity: rclpy refuses a call site that logs at two.
            if record.levelno >= logging.ERROR:
                self._ros.error(msg)
            elif record.levelno >= logging.WARNING:
                self._ros.warning(msg)
            else:
                self._ros.info(msg)
        except Exception:  # noqa: BLE001 - logging must never raise into the bridge's threads
            self.handleError(record)

    def attach(self) -> RosLogHandler:
        pkg = logging.getLogger(self.LOGGER)
        if pkg.level == logging.NOTSET:
            pkg.setLevel(logging.INFO)
        with self._registry_lock:
            self._attached.append(self)
        pkg.addHandler(self)
        return self

    def detach(self) -> None:
        # Retired before removed: a record in between goes to stderr (filter), not to another node or nowhere.
        with self._registry_lock:
            if self in self._attached:
                self._attached.remove(self)
            self._retired.extend(self._owners)
            self._owners = []
        logging.getLogger(self.LOGGER).removeHandler(self)


class ArmAngleIkNode(Node):
    """Subscribes target_pose / target_path, publishes joint_states / end_pose / joint_command / joint_target /
    planned_trajectory / robot_description / /diagnostics, serves enable / disable / estop / clear_fault /
    set_zero (std_srvs/Trigger)."""

    def __init__(self, **node_kwargs: Any) -> None:
        super().__init__(NODE_NAME, **node_kwargs)
        try:
            self._param_values = declare(self)        # ParameterError on an unknown name or a wrong type
            self.params = params_from_values(self._param_values, arm=load_arm(self._param_values["arm"]))
            # Imports leave ~85,000 objects (rclpy, numpy, numba's dispatchers, cantools, ruckig) to the garbage
            # collector; a full collection of them holds the GIL for ~60 ms here. Frozen before the bridge's
            # stream starts: a send waiting that long for the GIL fails its timeout (pyserial, slcan).
            gc.collect()
            gc.freeze()
            self._log_handler = RosLogHandler(self.get_logger()).attach()
            # claimed before the bridge exists: its constructor's and its threads' first records are this node's
            self._log_handler.claim(bridge_log_owner := object())
            self.bridge, self.simulator, self._buses = open_hardware(self.params, log_owner=bridge_log_owner)
        except Exception:
            if getattr(self, "_log_handler", None) is not None:
                self._log_handler.detach()
            super().destroy_node()
            raise
        p = self.params
        self.finished = threading.Event()             # set when run_duration_s has elapsed
        self._last_report: Report | None = None
        self._rejected_inputs = 0
        self._report_lock = threading.Lock()
        self._report_seq = 0

        self._last_setpoints_sent = -1
        self._end_pose_cache: tuple | None = None     # (params, q, Pose) of the last end_pose computed
        self._js_newest_s = math.nan                    # reception time of the feedback last on joint_states ...
        self._js_stamp_ns = 0                           # ... and the stamp it went out with
        self.frames = FrameResolver(p.base_frame_id, p.frames, *self._tf_lookup())

        self.pub_joint_states = self.create_publisher(JointState, "joint_states", 10)
        self.pub_end_pose = self.create_publisher(PoseStamped, "end_pose", 10)
        self.pub_joint_command = self.create_publisher(JointState, "joint_command", 10)
        self.pub_joint_target = self.create_publisher(JointState, "joint_target", 100)
        self.pub_trajectory = self.create_publisher(JointTrajectory, "planned_trajectory", LATCHED_QOS)
        self.pub_description = self.create_publisher(String, "robot_description", LATCHED_QOS)
        self.pub_diagnostics = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self.pub_description.publish(String(data=p.robot_description()))

        self.worker = MotionWorker(p.arm, p.solver, p.can.v_max_rad_s, self.bridge,
                                   on_report=self._on_report, on_command=self._publish_target,
                                   on_trajectory=self._publish_trajectory, solver_process=p.solver_process,
                                   path_timing=p.path_timing, path_max_retime_factor=p.path_max_retime_factor)
        # Depth 1: under a fast stream DDS already keeps only the newest pose (latest wins, as the worker).
        # Targets in a group of their own: a callback waiting for TF (tf_timeout_s) leaves the default group
        # (timers, the TF listener's subscriptions) to the executor's other thread.
        targets = MutuallyExclusiveCallbackGroup()
        self.create_subscription(PoseStamped, "target_pose", self._on_pose, TARGET_POSE_QOS, callback_group=targets)
        self.create_subscription(Path, "target_path", self._on_path, 10, callback_group=targets)
        # joint_trajectory topic and FollowJointTrajectory action (trajectory_action.py): timed by the motion layer
        # in the solver process, followed by the bridge through the worker's slot (trajectory_executor.py).
        self.trajectories = JointTrajectoryInterface(self, p.trajectory, p.arm, p.can.v_max_rad_s, self.bridge,
                                                     MotionExecutor(self.worker, self.bridge), self._on_report)

        # Services in their own group: enable may wait for the controller without stalling joint_states.
        services = MutuallyExclusiveCallbackGroup()
        for name, action in (("enable", self._enable), ("disable", self._disable), ("estop", self._estop),
                             ("clear_fault", self.bridge.clear_fault), ("set_zero", self._set_zero)):
            self.create_service(Trigger, name, self._service(name, action), callback_group=services)

        self._rate_timers: dict[str, Any] = {}
        self._start_timers(p)
        self.add_on_set_parameters_callback(self._check_parameter_change)
        self.add_post_set_parameters_callback(self._apply_parameter_change)
        if p.run_duration_s > 0:
            self._stop_timer = self.create_timer(p.run_duration_s, self._on_run_duration)
        self.worker.start()
        threading.Thread(target=self._log_when_ready, name="armangle_ik_ready", daemon=True).start()
        # What start-up added since (publishers, the worker, the bridge's objects) leaves the collector's reach
        # too: otherwise a later full collection holds the GIL long enough for the bridge's stream loop (200 Hz,
        # in this process) to miss its loop supervision (100 ms) on a loaded host. Only the young generations are
        # collected first (a full collection held the GIL ~10 ms with the stream running).
        gc.collect(1)
        gc.freeze()
        if p.auto_enable:
            try:
                self._enable()
            except Exception as exc:  # noqa: BLE001 - stay up; the enable service can retry
                self.get_logger().error(f"auto_enable failed: {exc}; call the enable service to retry")
        self.get_logger().info(
            f"arm {p.arm.name}, base frame {p.base_frame_id!r}, tool frame {p.tool_frame_id!r}, static frames "
            f"{sorted(p.frames)}, TF {'on' if self.frames.lookup else 'off (no tf2_ros)'}, "
            f"CAN {p.can.interface}:{p.can.channel}"
            f"{' with the simulated controller' if self.simulator is not None else ''}; "
            f"bridge {_state_name(self.bridge)}; solver "
            f"{'ready' if self.worker.ready.is_set() else 'warming up (targets wait for it: solver ready)'}")
        if self.trajectories.server is not None:
            self.get_logger().info(self.trajectories.status_line)
        else:
            self.get_logger().warning(self.trajectories.status_line)

    # Inputs: convert, check, hand to the worker (O(1), never blocks) -----------------------------------
    # A target is the tool point in base_frame_id (after the frame's transform); the solver gets the flange in
    # the arm's own base frame (base mount and tool offset taken out).
    def _on_pose(self, msg: PoseStamped) -> None:
        received_s, epoch = self.worker.clock(), self.worker.bridge_epoch()   # before the TF lookup's wait
        p = self.params
        try:
            pin = conv.pose_to_matrix(msg.pose)
            T_tool = self.frames.to_base(msg.header.frame_id, pin.T, msg.header.stamp)
        except conv.InputError as exc:
            self._reject("pose", str(exc))
            return
        if abs(pin.quat_norm - 1.0) > p.quaternion_tolerance:
            self.get_logger().warn(f"target_pose quaternion has norm {pin.quat_norm:.9g}; normalized")
        T_flange = p.mounting.flange_target(T_tool)
        self.trajectories.claim("a target_pose",
                                lambda: self.worker.submit_pose(T_flange, received_s, bridge_epoch=epoch))

    def _on_path(self, msg: Path) -> None:
        received_s, epoch = self.worker.clock(), self.worker.bridge_epoch()
        p = self.params
        try:
            # One transform per frame, the latest (stamps along a path are its timing, often in the future).
            pin = conv.path_to_arrays(msg, p.base_frame_id, p.path_rate_hz, frame_pose=self.frames.pose_of)
        except conv.InputError as exc:
            self._reject("path", str(exc))
            return
        if pin.max_quat_norm_error > p.quaternion_tolerance:
            self.get_logger().warn(f"target_path has non-unit quaternions (|norm - 1| up to "
                                   f"{pin.max_quat_norm_error:.3g}); normalized")
        Ts = p.mounting.flange_target(pin.Ts)
        self.trajectories.claim("a target_path", lambda: self.worker.submit_path(
            Ts, pin.step_s, received_s, bridge_epoch=epoch, paced_hz=None if pin.uses_stamps else p.path_rate_hz))

    def _tf_lookup(self) -> tuple:
        """(lookup, name) for FrameResolver: TF where tf2_ros imports (a ROS machine), else (None, "TF")."""
        try:
            from tf2_ros import Buffer, TransformListener
        except ImportError:
            return None, "TF"
        from rclpy.duration import Duration
        from rclpy.time import Time

        self._tf_buffer = Buffer()
        self._tf_listener = TransformListener(self._tf_buffer, self)

        def lookup(frame_id: str, stamp: object) -> np.ndarray:
            when = Time() if stamp is None or conv.stamp_to_ns(stamp) == 0 else Time.from_msg(stamp)
            tf = self._tf_buffer.lookup_transform(self.params.base_frame_id, frame_id, when,
                                                  timeout=Duration(seconds=self.params.tf_timeout_s))
            return conv.transform_to_matrix(tf.transform)
        return lookup, "TF"

    def _reject(self, kind: str, text: str) -> None:
        self._rejected_inputs += 1
        self._on_report(Report("input", False, ReportStatus.INVALID_INPUT, f"target_{kind} rejected: {text}"))

    # Outputs (called from the worker thread too; rclpy publishers are thread-safe) ---------------------
    def _on_report(self, rep: Report) -> None:
        with self._report_lock:
            self._report_seq += 1
            rep.seq = self._report_seq
            self._last_report = rep
        if rep.ok:
            self.get_logger().debug(f"{rep.kind}: {rep.status} {rep.message}")
            timed = rep.kind in ("path", "joint_trajectory")
            if timed and rep.retime_factor is not None and rep.retime_factor > 1.0 + 1e-9:
                self.get_logger().warning(rep.message)      # retimed: slower than its stamps asked
            elif timed:
                self.get_logger().info(rep.message)
        elif rep.is_warning:              # the host's decision (a cancelled path), not a failure
            self.get_logger().warning(f"{rep.kind}: {rep.status}: {rep.message}")
        else:
            self.get_logger().error(f"{rep.kind}: {rep.status}: {rep.message}")
        # Errors and path events go out at once; successful poses (up to the input rate) ride on the timer.
        if not (rep.ok and rep.kind == "pose"):
            self._publish_diagnostics()

    def _publish_target(self, q_rad: np.ndarray) -> None:
        """joint_target: each IK answer as the worker hands it to the bridge (a pose, or one path point)."""
        msg = conv.fill_joint_state(JointState(), self.params.joint_names, self.get_clock().now().to_msg(), q_rad)
        self.pub_joint_target.publish(msg)

    def _publish_command(self) -> None:
        """joint_command: the latest set-point the bridge put on the wire (CanBridge.commanded(), in 0.001 deg
        counts converted back to rad), sampled at joint_command_rate_hz while set-points go out."""
        sent = self.bridge.stats.get("setpoints_sent", 0)
        if sent == self._last_setpoints_sent or _state_name(self.bridge) != "ENABLED":
            return
        q = self.bridge.commanded()
        if not np.all(np.isfinite(q)):
            return
        self._last_setpoints_sent = sent
        msg = conv.fill_joint_state(JointState(), self.params.joint_names, self.get_clock().now().to_msg(), q)
        self.pub_joint_command.publish(msg)

    def _publish_trajectory(self, q_rad: np.ndarray, time_from_start_s: np.ndarray) -> None:
        msg = conv.fill_joint_trajectory(JointTrajectory(), self.params.joint_names,
                                         self.get_clock().now().to_msg(), self.params.base_frame_id,
                                         q_rad, time_from_start_s)
        self.pub_trajectory.publish(msg)

    def _publish_joint_states(self) -> None:
        """joint_states and end_pose from controller feedback: nothing until every joint has reported, nothing
        once the feedback is older than FEEDBACK_MAX_AGE_S, each feedback sample once (a tick with no newer
        feedback publishes nothing: a repeated stamp makes robot_state_publisher's TF warn TF_REPEATED_DATA);
        stamped with the newest feedback's reception time, strictly increasing (mapping the monotonic reception
        time onto this node's clock on every tick jitters by microseconds: stamps went back up to 20 us)."""
        m = self.bridge.measured()
        if not (np.all(np.isfinite(m.position_rad)) and np.all(np.isfinite(m.stamp_s))):
            return
        now_mono, now = time.monotonic(), self.get_clock().now()
        if now_mono - float(np.min(m.stamp_s)) > FEEDBACK_MAX_AGE_S:
            return
        newest_s = float(np.max(m.stamp_s))       # time.monotonic() at reception -> this node's clock
        if newest_s == self._js_newest_s:
            return                                # published already
        stamp_ns = (now - RclpyDuration(nanoseconds=int(round((now_mono - newest_s) * 1e9)))).nanoseconds
        stamp_ns = max(stamp_ns, self._js_stamp_ns + 1)
        self._js_newest_s, self._js_stamp_ns = newest_s, stamp_ns
        stamp = TimeMsg(sec=stamp_ns // 1_000_000_000, nanosec=stamp_ns % 1_000_000_000)
        p = self.params
        velocity = m.velocity_rad_s if np.all(np.isfinite(m.velocity_rad_s)) else None
        self.pub_joint_states.publish(conv.fill_joint_state(JointState(), p.joint_names, stamp, m.position_rad,
                                                            velocity))
        if self.pub_end_pose.get_subscription_count() == 0:     # FK (~0.2 ms) only for someone who listens
            return
        q, cached = m.position_rad, self._end_pose_cache
        if cached is None or cached[0] is not p or not np.array_equal(cached[1], q):   # at rest the counts repeat
            pose = PoseStamped()
            conv.matrix_to_pose(p.mounting.tool_pose(forward_kinematics(p.arm, q)), pose.pose)
            self._end_pose_cache = cached = (p, q.copy(), pose.pose)
        pose = PoseStamped(pose=cached[2])
        pose.header.stamp, pose.header.frame_id = stamp, p.base_frame_id
        self.pub_end_pose.publish(pose)

    def diagnostic_statuses(self) -> list[DiagnosticStatus]:
        hw = f"{self.params.can.interface}:{self.params.can.channel}"
        stats = dict(self.worker.stats, rejected_inputs=self._rejected_inputs)
        return [diag.solver_status(self._last_report, hw, stats),
                diag.bridge_status(_state_name(self.bridge), self.bridge.last_fault, hw)]

    def _publish_diagnostics(self) -> None:
        self.pub_diagnostics.publish(diag.diagnostic_array(self.get_clock().now().to_msg(),
                                                           self.diagnostic_statuses()))

    # Services -----------------------------------------------------------------------------------------
    def _service(self, name: str, action: Callable[[], object]) -> Callable:
        def callback(request, response):
            try:
                result = action()
                response.success = result is not False
                response.message = f"{name}: bridge {_state_name(self.bridge)}"
                if isinstance(result, str):
                    response.message += f" ({result})"
                if not response.success:
                    response.message = f"{name} failed: bridge {_state_name(self.bridge)}"
            except Exception as exc:  # noqa: BLE001 - a refusal is an answer, not a crash
                response.success = False
                response.message = f"{name} refused: {exc}"
            if self.bridge.last_fault:
                response.message += f"; last fault: {self.bridge.last_fault}"
            # Separate call sites: rclpy refuses one call site logging at two severities. An E-STOP is a
            # warning in any log, even when it went as asked.
            if response.success and name != "estop":
                self.get_logger().info(response.message)
            elif response.success:
                self.get_logger().warning(response.message)
            else:
                self.get_logger().warn(response.message)
            self._publish_diagnostics()
            return response
        return callback

    def _enable(self):
        return self.bridge.enable(timeout_s=self.params.enable_timeout_s)

    def _disable(self):
        self.worker.cancel("disable")
        self.bridge.disable()
        state = _state_name(self.bridge)
        if state in ("FAULT", "ESTOP"):
            return f"DISABLE sent to every joint; the bridge stays {state} until clear_fault"
        return None

    def _estop(self):
        from ..can_bridge import EstopSendError

        self.worker.cancel("estop")
        try:
            return self.bridge.estop()
        except EstopSendError as exc:
            # E-STOP latched but the frame did not go out (the bridge retries every cycle): the joints may still
            # move. An ERROR and /diagnostics now, then the service answers with the failure.
            self.get_logger().error(f"E-STOP frame NOT sent: {exc}")
            self._publish_diagnostics()
            raise

    def _set_zero(self):
        state = _state_name(self.bridge)
        if state != "DISABLED":
            then = "clear_fault" if state in ("FAULT", "ESTOP") else "disable"
            raise RuntimeError(f"set_zero needs the bridge DISABLED, it is {state}; call {then} first")
        return self.bridge.set_zero()

    # Parameters at run time -------------------------------------------------------------------------------
    def _start_timers(self, p: NodeParams) -> None:
        for timer in self._rate_timers.values():
            self.destroy_timer(timer)
        self._rate_timers = {"diagnostics": self.create_timer(1.0 / p.diagnostics_rate_hz, self._publish_diagnostics)}
        if p.joint_command_rate_hz == p.joint_state_rate_hz:   # the default: one timer wakes for both
            self._rate_timers["joint_states"] = self.create_timer(1.0 / p.joint_state_rate_hz, self._publish_feedback)
        else:
            self._rate_timers["joint_states"] = self.create_timer(1.0 / p.joint_state_rate_hz,
                                                                  self._publish_joint_states)
            self._rate_timers["joint_command"] = self.create_timer(1.0 / p.joint_command_rate_hz,
                                                                   self._publish_command)

    def _publish_feedback(self) -> None:
        self._publish_joint_states()
        self._publish_command()

    def _check_parameter_change(self, changes: list[Parameter]) -> SetParametersResult:
        """Validate a `ros2 param set` as a whole (rclpy has already refused the read-only ones, by descriptor)."""
        try:
            self._params_with(changes)
        except ParameterError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    def _apply_parameter_change(self, changes: list[Parameter]) -> None:
        old, new = self.params, self._params_with(changes)
        self._param_values.update({c.name: c.value for c in changes})
        self.params = new
        self.worker.solver = new.solver               # the worker reads it once per target
        if (old.joint_state_rate_hz, old.joint_command_rate_hz, old.diagnostics_rate_hz) != (
                new.joint_state_rate_hz, new.joint_command_rate_hz, new.diagnostics_rate_hz):
            self._start_timers(new)
        self.get_logger().info("parameters changed: " + ", ".join(f"{c.name} = {c.value!r}" for c in changes))

    def _params_with(self, changes: list[Parameter]) -> NodeParams:
        return params_from_values(dict(self._param_values, **{c.name: c.value for c in changes}), arm=self.params.arm)

    def _log_when_ready(self) -> None:
        if self.worker.ready.wait(300.0) and self.worker.warm_up_s is not None:
            where = 'separate process' if self.params.solver_process else 'in-thread'
            self.get_logger().info(f"solver ready ({where}, "
                                   f"warm-up {self.worker.warm_up_s:.2f} s)")

    def _on_run_duration(self) -> None:
        self._stop_timer.cancel()
        self.get_logger().info(f"run_duration_s = {self.params.run_duration_s} elapsed; stopping")
        self.finished.set()

    def destroy_node(self) -> None:
        self.trajectories.close()
        self.worker.stop()
        try:
            state = self.bridge.state.name
            if state == "ENABLED":
                try:                     # a controlled stop, DISABLE at standstill (bounded by can.stop_timeout_s)
                    self.bridge.disable()
                except Exception as exc:  # noqa: BLE001 - close() below sends DISABLE regardless
                    self.get_logger().warning(f"controlled stop at shutdown failed: {exc}")
            self.bridge.close()          # sends DISABLE
            self.get_logger().info(f"shut down: bridge was {state}, DISABLE sent, CAN closed")
        finally:
            if self.simulator is not None:
                self.simulator.stop()
            for bus in self._buses:
                bus.shutdown()
            self._log_handler.detach()
        return super().destroy_node()


# Running it --------------------------------------------------------------------------------------------
def parameter_overrides(params: dict[str, Any] | None) -> list[Parameter]:
    """Parameter overrides for the node from a {name: value} dict, each coerced to its declared ROS type."""
    return [Parameter(k, value=coerce(k, v)) for k, v in (params or {}).items()]


class RunningNode:
    """The node spinning on a MultiThreadedExecutor in a background thread (for tests, the demo, tools).

        with RunningNode({"auto_enable": True}) as running:
            running.node.bridge.state ...
    """

    def __init__(self, params: dict[str, Any] | None = None, args: list[str] | None = None,
                 context: rclpy.context.Context | None = None) -> None:
        self._owns_init = False
        sys.setswitchinterval(min(sys.getswitchinterval(), GIL_SWITCH_INTERVAL_S))   # process-wide
        if context is None and not rclpy.ok():
            # No rclpy signal handlers: on SIGINT/SIGTERM they would invalidate the context under the worker
            # and the bridge; run_node turns the signals into an orderly stop instead (DISABLE, then shutdown).
            rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
            self._owns_init = True
        try:
            self.node = ArmAngleIkNode(parameter_overrides=parameter_overrides(params), cli_args=args,
                                       context=context)
        except Exception:
            self._shutdown_rclpy()
            raise
        # 4 threads: a FollowJointTrajectory goal holds one for its duration (two while one preempts another).
        self.executor = MultiThreadedExecutor(num_threads=4, context=context)
        self._spinning = True
        self.executor.add_node(self.node)
        self._thread = threading.Thread(target=self._spin, name="armangle_ik_executor", daemon=True)
        self._thread.start()

    def _spin(self):
        # A failing callback must not end the node: log it and keep spinning.
        while self._spinning:
            try:
                self.executor.spin()
                return
            except (ExternalShutdownException, KeyboardInterrupt):
                return
            except Exception:  # noqa: BLE001
                if not self._spinning:
                    return
                self.node.get_logger().error(f"callback failed, node keeps running:\n{traceback.format_exc()}")

    def stop(self) -> None:
        self._spinning = False
        self.node.worker.stop()          # no more publishing from the worker thread
        self.executor.shutdown(timeout_sec=2.0)
        self._thread.join(timeout=5.0)
        self.node.destroy_node()
        self._shutdown_rclpy()

    def _shutdown_rclpy(self) -> None:
        if self._owns_init and rclpy.ok():
            rclpy.shutdown()
        self._owns_init = False

    def __enter__(self) -> RunningNode:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()


def run_node(params: dict[str, Any] | None = None, duration_s: float | None = None,
             args: list[str] | None = None) -> int:
    """Run the node until duration_s (or run_duration_s) elapses, or Ctrl-C / shutdown. Returns 0.

    params: parameter overrides by name, e.g. {"arm": "iiwa14", "auto_enable": True}; args: ROS
    arguments such as ["--ros-args", "--params-file", "config/ik_node.yaml"]. Raises ParameterError.
    """
    running = RunningNode(params, args)
    previous = {}
    if threading.current_thread() is threading.main_thread():
        # Both set explicitly: a process started in the background by a shell inherits SIGINT ignored,
        # and launch tools stop nodes with SIGINT.
        for sig in (signal.SIGINT, signal.SIGTERM):
            previous[sig] = signal.signal(sig, lambda signum, frame: running.node.finished.set())
    try:
        deadline = None if not duration_s else time.monotonic() + duration_s
        while rclpy.ok() and not running.node.finished.is_set():
            left = None if deadline is None else deadline - time.monotonic()
            if left is not None and left <= 0:
                break
            running.node.finished.wait(0.2 if left is None else min(0.2, left))
    except KeyboardInterrupt:
        pass
    finally:
        running.stop()
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    return 0


def main(argv: list[str] | None = None) -> int:
    import argparse

    # NETWORK RULE default: DDS discovery stays on this machine unless the user asks for more.
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    argv = list(sys.argv if argv is None else argv)
    from rclpy.utilities import remove_ros_args

    parser = argparse.ArgumentParser(prog="ik_node", description=__doc__.split("\n")[0])
    parser.add_argument("--self-test", action="store_true", help="run a short end-to-end check on the simulator")
    parser.add_argument("--duration-s", type=float, default=None, help="stop after this many seconds")
    ours = parser.parse_args(remove_ros_args(argv)[1:])
    try:
        if ours.self_test:
            # A domain of its own: in the user's, another ik_node (a real arm) would take its enable and target.
            from .dds import isolate_dds

            isolate_dds()
        rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)  # signals: see run_node
        # --ros-args (params file, remaps) were applied globally by rclpy.init.
        if ours.self_test:
            from .self_test import self_test

            return self_test()
        return run_node(duration_s=ours.duration_s)
    except ParameterError as exc:
        print(f"ik_node: invalid parameter: {exc}", file=sys.stderr)
        return 2
    except Exception as exc:  # noqa: BLE001 - e.g. the CAN interface cannot be opened: say so, no traceback
        print(f"ik_node: cannot start: {type(exc).__name__}: {exc}", file=sys.stderr)
        return 1
    finally:
        if rclpy.ok():
            rclpy.shutdown()


if __name__ == "__main__":
    sys.exit(main())
