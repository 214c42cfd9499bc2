"""Joint trajectories into the node: the `joint_trajectory` topic and the FollowJointTrajectory action server
(`~/follow_joint_trajectory` by default, parameter trajectory.action_name), the action MoveIt's simple
controller manager and ros2_control's joint_trajectory_controller speak.

Checks are joint_trajectory.py's; timing and execution are the motion layer's, through trajectory_executor.py
(motion.time_path, then bridge.follow; the path_timing policy of target_path applies). control_msgs is imported
guarded: without it (it is not on PyPI) the topic works and the node says at start that the action is off.

Goals: every goal is accepted and checked (and timed) at once, so that a refused one gets its result code
(INVALID_JOINTS, INVALID_GOAL, OLD_HEADER_TIMESTAMP) and an error_string, and never disturbs the goal being
executed. A valid goal preempts the one being executed (aborted, "preempted"), as does a joint_trajectory
message, a target_pose or target_path, disable or estop. Goals and joint_trajectory messages take the arm in the
order they were accepted, not the order their timing finished: one whose timing ends after a later one's has
taken the arm is not started (a goal: aborted, "preempted by a newer goal, accepted after this one ..."); a goal
preempted before its execute callback runs never starts. While it runs, feedback goes out at
trajectory.feedback_rate_hz: desired = the motion layer's reference of the latest stream cycle (the set-point
it sent), actual = the measured joints, error = desired - actual; the path tolerances are checked against the
same at that rate. Once the stream has passed the last sample, the goal tolerances (final point, standstill)
must hold within goal_time_tolerance. Cancel stops the arm (a controlled stop within a_max and j_max) and
reports CANCELED once the reference is at rest. A bridge that leaves ENABLED (FAULT, ESTOP, disable) aborts
the goal, naming the state and the fault.

Result codes where Jazzy's FollowJointTrajectory has none of its own (preempted, bridge fault, superseded):
INVALID_GOAL, as joint_trajectory_controller does, with the reason in error_string.
"""
from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from rclpy.callback_groups import ReentrantCallbackGroup
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from . import joint_trajectory as jt
from .conversions import seconds_to_duration, stamp_to_ns
from .report import Report, ReportStatus, points_text
from .trajectory_executor import Execution, MotionExecutor, TimedTrajectory

#: A header stamp up to this far in the past counts as "now" (the sender's clock and the network).
PAST_STAMP_GRACE_S = 0.1


def load_follow_joint_trajectory() -> tuple[Any | None, str]:
    """(FollowJointTrajectory action type, "") or (None, why it cannot be imported)."""
    try:
        from control_msgs.action import FollowJointTrajectory
    except ImportError as exc:
        return None, f"{type(exc).__name__}: {exc}"
    return FollowJointTrajectory, ""


@dataclass
class _Goal:
    handle: Any
    plan: TimedTrajectory | None = None
    tolerances: jt.Tolerances | None = None
    rejected: jt.TrajectoryRejected | None = None
    preempted_by: str | None = None
    execution: Execution | None = None
    seq: int = 0                    # acceptance order (JointTrajectoryInterface._seq)


class JointTrajectoryInterface:
    """The topic and the action server on `node`; executes through `executor`; logs through the node."""

    def __init__(self, node, options: jt.TrajectoryOptions, arm, v_max_rad_s: np.ndarray, bridge,
                 executor: MotionExecutor, on_report: Callable[[Report], None]) -> None:
        self.node = node
        self.options = options
        self.joint_names = tuple(arm.joint_names)
        self.lower_rad, self.upper_rad = np.asarray(arm.lower_rad), np.asarray(arm.upper_rad)
        self.v_max_rad_s = np.asarray(v_max_rad_s, dtype=float)
        self.bridge = bridge
        self.executor = executor
        self.on_report = on_report
        self._lock = threading.Lock()
        self._active: _Goal | None = None
        self._goals: dict[bytes, _Goal] = {}
        # Acceptance order of goals and joint_trajectory messages, counted when their callback begins (before the
        # timing, which takes longer for a longer trajectory): the latest accepted wins, whichever finished its
        # timing last. _newest: the number of the latest that took the arm.
        self._seq = 0
        self._newest = 0
        self._newest_by = ""          # what took the arm last ("a newer goal", "a target_pose", ...)
        self._closing = False
        self.group = ReentrantCallbackGroup()     # execute callbacks block for a trajectory's duration
        node.create_subscription(JointTrajectory, "joint_trajectory", self._on_topic, 10, callback_group=self.group)
        self.action_type, why = load_follow_joint_trajectory()
        self.server = None
        if self.action_type is None:
            self.status_line = (f"FollowJointTrajectory action OFF: control_msgs cannot be imported ({why}); "
                                "install ros-jazzy-control-msgs (apt). The joint_trajectory topic works.")
            return
        from rclpy.action import ActionServer, CancelResponse, GoalResponse

        self._cancel_accept = CancelResponse.ACCEPT
        self.server = ActionServer(node, self.action_type, options.action_name, execute_callback=self._execute,
                                   goal_callback=lambda request: GoalResponse.ACCEPT,
                                   handle_accepted_callback=self._accepted,
                                   cancel_callback=lambda handle: self._cancel_accept, callback_group=self.group)
        self.status_line = f"FollowJointTrajectory action on {self.action_name()}; joint_trajectory topic"

    def action_name(self) -> str:
        name = self.options.action_name
        if name.startswith("~"):
            ns = self.node.get_namespace().rstrip("/")
            return f"{ns}/{self.node.get_name()}{name[1:]}"
        return name if name.startswith("/") else f"{self.node.get_namespace().rstrip('/')}/{name}"

    def close(self, timeout_s: float = 2.0) -> None:
        """Stop executing goals (the node shuts down): each is aborted with that reason, then the server goes."""
        self._closing = True
        with self._lock:
            goals = list(self._goals.values())
        for goal in goals:
            if goal.execution is not None:
                goal.execution.stop()
        deadline = time.monotonic() + timeout_s
        while self._goals and time.monotonic() < deadline:     # their execute callbacks answer first
            time.sleep(0.01)
        if self.server is not None:
            self.server.destroy()

    # Checks (shared by the topic and the action) ------------------------------------------------------
    def _plan(self, trajectory) -> TimedTrajectory:
        state = self.bridge.state
        if getattr(state, "name", str(state)) != "ENABLED":
            fault = self.bridge.last_fault
            raise jt.TrajectoryRejected(jt.INVALID_GOAL, f"bridge is {getattr(state, 'name', state)}"
                                        + (f" (last fault: {fault})" if fault else "")
                                        + "; call the enable service first")
        traj = jt.trajectory_from_msg(trajectory, self.joint_names, self.lower_rad, self.upper_rad, self.v_max_rad_s)
        if traj.stamp_ns:
            late_s = (stamp_to_ns(self.node.get_clock().now().to_msg()) - traj.stamp_ns) * 1e-9
            if late_s > traj.duration_s:
                raise jt.TrajectoryRejected(jt.OLD_HEADER_TIMESTAMP, f"header stamp is {late_s:.3f} s old: the "
                                            f"trajectory ({traj.duration_s:.3f} s) ended before it arrived")
            if late_s > PAST_STAMP_GRACE_S:
                raise jt.TrajectoryRejected(jt.OLD_HEADER_TIMESTAMP, f"header stamp is {late_s:.3f} s in the past: "
                                            "it would start part-way through; stamp it 0 (start now) or later")
        if traj.v_rad_s is not None:
            self._warn_final_velocity(traj.v_rad_s[-1])
        try:
            return self.executor.time(traj, self.options.start_tolerance_rad, self.joint_names)
        except jt.TrajectoryRejected:
            raise
        except Exception as exc:  # e.g. the solver process lost: refuse, with the reason
            raise jt.TrajectoryRejected(jt.INVALID_GOAL, f"internal error while timing the trajectory: "
                                        f"{type(exc).__name__}: {exc}") from exc

    def _warn_final_velocity(self, v_last_rad_s: np.ndarray) -> None:
        """The timing is from rest to rest: a last point that asks to keep moving ends at rest there. Say so (the
        goal's velocity check expects rest anyway)."""
        j = int(np.argmax(np.abs(v_last_rad_s)))
        if abs(v_last_rad_s[j]) > self.options.stopped_velocity_tolerance_rad_s:
            self.node.get_logger().warning(
                f"joint trajectory: its last point asks joint {self.joint_names[j]} for {v_last_rad_s[j]:.6g} rad/s; "
                "the motion is timed from rest to rest and ends at rest on that point")

    def _start_at_s(self, plan: TimedTrajectory) -> float | None:
        if not plan.points.stamp_ns:
            return None
        ahead_s = (plan.points.stamp_ns - stamp_to_ns(self.node.get_clock().now().to_msg())) * 1e-9
        if ahead_s > 1.0:  # the trajectory waits for its header stamp: say so, a silent wait looks like a hang
            n = len(plan.points.q_rad) - int(plan.points.prepended_start)
            self.node.get_logger().info(f"joint trajectory of {points_text(n)} accepted: it starts at its header "
                                        f"stamp, {ahead_s:.3f} s from now")
        return self.executor.clock() + ahead_s if ahead_s > 0 else None

    def _next_seq(self) -> int:
        with self._lock:
            self._seq += 1
            return self._seq

    def _take_over(self, seq: int, by: str, goal: _Goal | None = None) -> bool:
        """Caller holds _lock. The goal or message accepted as number `seq` takes the arm: the active goal is
        preempted (`by`), `goal` becomes the active one. False (nothing changes) when one accepted after it has
        taken the arm already (its timing finished first)."""
        if seq < self._newest:
            return False
        self._newest, self._newest_by = seq, by
        old, self._active = self._active, goal
        if old is not None:
            old.preempted_by = by
        return True

    def claim(self, by: str, submit: Callable[[], None]) -> None:
        """A target_pose or target_path (`by`) takes the arm, in the same acceptance order as goals and messages:
        the active goal is preempted, one accepted before it and still being timed never starts; submit() (to the
        worker) runs under the same lock, so the worker gets it in that order."""
        with self._lock:
            self._seq += 1
            self._take_over(self._seq, by)
            submit()

    # Topic ----------------------------------------------------------------------------------------------
    def _on_topic(self, msg: JointTrajectory) -> None:
        seq = self._next_seq()
        try:
            plan = self._plan(msg)
        except jt.TrajectoryRejected as exc:
            self.on_report(Report("input", False, ReportStatus.INVALID_INPUT, f"joint_trajectory rejected: {exc}"))
            return
        with self._lock:   # the takeover and the start together: the worker gets them in acceptance order
            if self._take_over(seq, "a joint_trajectory message"):
                self.executor.start(plan, self._start_at_s(plan))
                return
        self.on_report(Report("joint_trajectory", False, ReportStatus.CANCELLED, "joint_trajectory not started: a "
                              "newer goal or joint_trajectory message was accepted while it was being timed"))

    # Action ---------------------------------------------------------------------------------------------
    def _accepted(self, handle) -> None:
        goal = _Goal(handle, seq=self._next_seq())
        request = handle.request
        try:
            if len(request.multi_dof_trajectory.joint_names) or len(request.multi_dof_trajectory.points):
                raise jt.TrajectoryRejected(jt.INVALID_JOINTS, "multi_dof_trajectory is not empty: this arm has no "
                                            f"multi-DOF joints (its joints are {list(self.joint_names)})")
            comp = [t.joint_name for t in (*request.component_path_tolerance, *request.component_goal_tolerance)]
            if comp:
                raise jt.TrajectoryRejected(jt.INVALID_JOINTS, f"component tolerances name multi-DOF joints {comp}; "
                                            "this arm has none")
            goal.tolerances = jt.tolerances_from_goal(request, self.joint_names, self.options)
            goal.plan = self._plan(request.trajectory)
        except jt.TrajectoryRejected as exc:
            goal.rejected = exc
        with self._lock:
            self._goals[bytes(handle.goal_id.uuid)] = goal
            if goal.rejected is None and not self._take_over(goal.seq, "a newer goal", goal):
                goal.preempted_by = f"{self._newest_by}, accepted after this one while this one was being timed"
        handle.execute()

    def _result(self, code: str, text: str):
        result = self.action_type.Result()
        result.error_code = int(getattr(self.action_type.Result, code))
        result.error_string = text
        return result

    def _execute(self, handle):
        key = bytes(handle.goal_id.uuid)
        with self._lock:
            goal = self._goals.get(key)
        try:
            if goal is None:
                code, text, outcome = jt.INVALID_GOAL, "unknown goal", "abort"
            elif goal.rejected is not None:
                code, text, outcome = goal.rejected.code, str(goal.rejected), "abort"
            else:
                code, text, outcome = self._run(goal)
        except Exception as exc:  # noqa: BLE001 - an internal error must still end the goal, with its reason
            code, text, outcome = jt.INVALID_GOAL, f"internal error: {type(exc).__name__}: {exc}", "abort"
            if goal is not None and goal.execution is not None:
                goal.execution.stop()
        finally:
            with self._lock:
                self._goals.pop(key, None)
                if self._active is goal:
                    self._active = None
        log = self.node.get_logger()
        if outcome == "succeed":
            handle.succeed()
            log.info(f"follow_joint_trajectory: SUCCEEDED: {text}")
        elif outcome == "canceled":
            handle.canceled()
            log.warning(f"follow_joint_trajectory: CANCELED: {text}")
        else:
            handle.abort()
            log.error(f"follow_joint_trajectory: ABORTED ({code}): {text}")
        return self._result(code, text)

    def _run(self, goal: _Goal) -> tuple[str, str, str]:
        """Execute and supervise one valid goal. Returns (result code name, error_string, outcome)."""
        plan, tol = goal.plan, goal.tolerances
        names = self.joint_names
        log = self.node.get_logger()
        if tol.acceleration_ignored:
            log.warning(f"follow_joint_trajectory: acceleration tolerances of {list(tol.acceleration_ignored)} are "
                        "not checked (the controller reports no acceleration)")
        with self._lock:  # against a takeover: a goal preempted before it started never starts
            if goal.preempted_by is not None:
                return jt.INVALID_GOAL, f"preempted by {goal.preempted_by} (not started)", "abort"
            if goal.handle.is_cancel_requested:             # during its timing: nothing moved for it
                return "SUCCESSFUL", "cancelled by the client before it started; nothing moved for it", "canceled"
            if self._closing:
                return jt.INVALID_GOAL, "the node is shutting down (not started)", "abort"
            execution = goal.execution = self.executor.start(plan, self._start_at_s(plan))
        period_s = 1.0 / self.options.feedback_rate_hz
        dt_s = self.executor.period_s
        final_q = plan.final_q_rad
        at_rest = (final_q, np.zeros_like(final_q), np.zeros_like(final_q))
        clock = self.executor.clock
        next_tick = clock()
        while True:
            stopped = self._stop_reason(goal, execution)
            if stopped is not None:
                return stopped
            measured = self.executor.measured()
            if execution.end_s is not None and measured is not None:
                # Streamed to its end: the reference holds the final point; the goal tolerances must hold.
                late_s = clock() - execution.end_s
                ran = getattr(execution, "timed", None) or plan    # timed again from where the arm held at start
                self._publish_feedback(goal.handle, ran.duration_s + late_s, at_rest, measured)
                bad = jt.goal_violation(tol, names, final_q, measured[0], measured[1])
                stretch = execution.report.stream_stretch          # set before end_s (Execution._on_done)
                if bad is None:
                    return "SUCCESSFUL", (f"trajectory of {ran.duration_s:.3f} s done ({ran.timing}), every "
                                          f"joint within its goal tolerance {late_s:.3f} s after its end"
                                          f"{stretch}"), "succeed"
                if late_s > tol.goal_time_s:
                    return jt.GOAL_TOLERANCE_VIOLATED, (f"{bad}, {late_s:.3f} s after the trajectory's end "
                                                        f"(goal_time_tolerance {tol.goal_time_s:g} s)"
                                                        f"{stretch}"), "abort"
            elif execution.started.is_set() and measured is not None:
                ref = self.executor.reference()
                if ref is not None and ref.path_id == execution.path_id:   # its approach or its samples
                    t = 0.0 if ref.path_sample is None else ref.path_sample * dt_s
                    desired = (ref.position_rad, ref.velocity_rad_s, ref.acceleration_rad_s2)
                    self._publish_feedback(goal.handle, t, desired, measured)
                    bad = jt.path_violation(tol, names, desired[0], desired[1], measured[0], measured[1], t)
                    if bad is not None:
                        self._stop(execution)
                        return jt.PATH_TOLERANCE_VIOLATED, f"{bad}; stopped (controlled stop)", "abort"
            next_tick += period_s
            time.sleep(max(0.0, next_tick - clock()))
            next_tick = max(next_tick, clock() - period_s)

    def _stop(self, execution: Execution, timeout_s: float = 2.0) -> None:
        """Controlled stop; returns once the reference is at rest (or after timeout_s)."""
        execution.stop()
        execution.done.wait(timeout_s)
        try:
            self.bridge.wait_motion_done(timeout_s=timeout_s)
        except Exception:  # noqa: BLE001 - not streaming any more: nothing moves
            pass

    def _stop_reason(self, goal: _Goal, execution: Execution) -> tuple[str, str, str] | None:
        """Why this goal must end now (cancel, preemption, bridge state, its stream ended early), or None."""
        if goal.handle.is_cancel_requested:
            self._stop(execution)
            ref = self.executor.reference()
            at = "" if ref is None else f" at {np.array2string(ref.position_rad, precision=4)} rad"
            return "SUCCESSFUL", f"cancelled by the client: controlled stop, the arm holds{at}", "canceled"
        if goal.preempted_by is not None:
            return jt.INVALID_GOAL, f"preempted by {goal.preempted_by}", "abort"
        if self._closing:
            self._stop(execution)
            return jt.INVALID_GOAL, "the node is shutting down", "abort"
        state = self.bridge.state
        state_name = getattr(state, "name", str(state))
        if state_name != "ENABLED":
            self._stop(execution)
            fault = self.bridge.last_fault
            return jt.INVALID_GOAL, (f"bridge {state_name}" + (f": {fault}" if fault else "")
                                     + "; trajectory aborted, the joints hold where they stopped"), "abort"
        if execution.done.is_set() and execution.report is not None and not execution.report.ok:
            return jt.INVALID_GOAL, (f"execution ended early ({execution.report.status}): "
                                     f"{execution.report.message}"), "abort"
        return None

    def _publish_feedback(self, handle, t_s: float, desired, measured) -> None:
        fb = self.action_type.Feedback()
        fb.header.stamp = self.node.get_clock().now().to_msg()
        fb.joint_names = list(self.joint_names)
        q_d, v_d, a_d = desired
        q_a, v_a = measured
        fb.desired = _point(q_d, v_d, a_d, t_s)
        fb.actual = _point(q_a, v_a, None, t_s)
        fb.error = _point(q_d - q_a, v_d - v_a, None, t_s)
        handle.publish_feedback(fb)


def _point(q, v, a, t_s: float) -> JointTrajectoryPoint:
    from builtin_interfaces.msg import Duration

    p = JointTrajectoryPoint()
    p.positions = [float(x) for x in q]
    p.velocities = [float(x) for x in v]
    if a is not None:
        p.accelerations = [float(x) for x in a]
    p.time_from_start = seconds_to_duration(max(0.0, t_s), Duration())
    return p
