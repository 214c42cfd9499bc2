"""JointTrajectoryInterface without ROS traffic: goals and joint_trajectory messages take the arm in the order they
were accepted, however long each one's timing takes; a goal preempted before it started never starts.

The interface is built around fakes (no node, no action server): _plan is replaced by a fake whose timing of one
goal blocks until the test lets it go, so the race the node can lose on a multi-threaded executor is certain."""
from __future__ import annotations

import threading
import uuid
from types import SimpleNamespace

import numpy as np
import pytest

pytest.importorskip("rclpy")
pytest.importorskip("trajectory_msgs")

from armangle_ik_ros.node import joint_trajectory as jt
from armangle_ik_ros.node.trajectory_action import JointTrajectoryInterface

NAMES = tuple(f"joint_{i}" for i in range(1, 8))


class _Result:
    SUCCESSFUL, INVALID_GOAL, INVALID_JOINTS, OLD_HEADER_TIMESTAMP = 0, -1, -2, -5
    PATH_TOLERANCE_VIOLATED, GOAL_TOLERANCE_VIOLATED = -3, -4

    def __init__(self):
        self.error_code, self.error_string = 0, ""


ACTION = SimpleNamespace(Result=_Result, Feedback=lambda: SimpleNamespace(header=SimpleNamespace()))


class _Log:
    def __init__(self):
        self.lines = []

    def info(self, text):
        self.lines.append(text)

    warning = error = info


class _Handle:
    def __init__(self, name):
        self.name = name
        self.goal_id = SimpleNamespace(uuid=uuid.uuid4().bytes)
        self.request = SimpleNamespace(trajectory=name, multi_dof_trajectory=SimpleNamespace(joint_names=[], points=[]),
                                       component_path_tolerance=[], component_goal_tolerance=[],
                                       path_tolerance=[], goal_tolerance=[],
                                       goal_time_tolerance=SimpleNamespace(sec=0, nanosec=0))
        self.is_cancel_requested = False
        self.outcome = None

    def execute(self):
        pass

    def succeed(self):
        self.outcome = "succeed"

    def abort(self):
        self.outcome = "abort"

    def canceled(self):
        self.outcome = "canceled"

    def publish_feedback(self, fb):
        pass


class _Executor:
    """Records which trajectories were started, in order; each one is 'streamed to its end' at once."""

    period_s = 0.005

    def __init__(self):
        self.started = []

    def clock(self):
        return 0.0

    def measured(self):
        return np.zeros(7), np.zeros(7)

    def reference(self):
        return None

    def start(self, plan, start_at_s=None):
        self.started.append(plan.name)
        execution = SimpleNamespace(end_s=0.0, started=threading.Event(), done=threading.Event(),
                                    report=SimpleNamespace(ok=True, stream_stretch=""), stop=lambda: None)
        execution.started.set()
        execution.done.set()
        return execution


def _interface(plan):
    options = jt.TrajectoryOptions("~/follow_joint_trajectory", 0.1, 0.002, 0.01, 0.5, 0.01, 20.0)
    ti = object.__new__(JointTrajectoryInterface)
    log = _Log()
    ti.node = SimpleNamespace(get_logger=lambda: log)
    ti.options, ti.joint_names = options, NAMES
    ti.bridge = SimpleNamespace(state=SimpleNamespace(name="ENABLED"), last_fault=None)
    ti.executor = _Executor()
    ti.reports = []
    ti.on_report = ti.reports.append
    ti._lock = threading.Lock()
    ti._active, ti._goals, ti._closing = None, {}, False
    ti._seq = ti._newest = 0
    ti._newest_by = ""
    ti.action_type = ACTION
    ti._plan = plan
    ti._start_at_s = lambda p: None
    ti._publish_feedback = lambda *args: None
    return ti


def _plan_of(name):
    return SimpleNamespace(name=name, duration_s=1.0, timing="stamps kept", final_q_rad=np.zeros(7),
                           points=SimpleNamespace(stamp_ns=0))


def _gated_plan(slow_name):
    """A _plan whose timing of `slow_name` waits until `release` is set (a long trajectory's timing)."""
    inside, release = threading.Event(), threading.Event()

    def plan(trajectory):
        if trajectory == slow_name:
            inside.set()
            assert release.wait(10.0)
        return _plan_of(trajectory)
    return plan, inside, release


def test_the_goal_accepted_last_wins_even_when_the_earlier_one_finishes_its_timing_later():
    plan, inside, release = _gated_plan("X")
    ti = _interface(plan)
    hx, hy = _Handle("X"), _Handle("Y")
    t = threading.Thread(target=ti._accepted, args=(hx,))
    t.start()
    assert inside.wait(10.0)          # X accepted first, still being timed (1500 points)
    ti._accepted(hy)                  # Y accepted after it, timed at once
    release.set()
    t.join(10.0)
    ti._execute(hy)
    ti._execute(hx)
    assert ti.executor.started == ["Y"]
    assert hy.outcome == "succeed"
    assert hx.outcome == "abort"


def test_a_goal_preempted_before_its_execute_callback_ran_never_starts():
    ti = _interface(lambda trajectory: _plan_of(trajectory))
    hx, hy = _Handle("X"), _Handle("Y")
    ti._accepted(hx)
    ti._accepted(hy)                  # preempts X before X's execute callback ran
    ti._execute(hy)
    ti._execute(hx)                   # the executor thread reaches X's callback only now
    assert ti.executor.started == ["Y"]
    assert (hx.outcome, hy.outcome) == ("abort", "succeed")


def test_a_goal_preempted_between_acceptance_and_start_by_a_message_never_starts():
    ti = _interface(lambda trajectory: _plan_of(trajectory))
    hx = _Handle("X")
    ti._accepted(hx)
    ti._on_topic("M")                 # a joint_trajectory message accepted after the goal
    ti._execute(hx)
    assert ti.executor.started == ["M"]
    assert hx.outcome == "abort"


def test_a_message_accepted_before_a_goal_that_finished_timing_first_is_not_started():
    plan, inside, release = _gated_plan("M")
    ti = _interface(plan)
    hy = _Handle("Y")
    t = threading.Thread(target=ti._on_topic, args=("M",))
    t.start()
    assert inside.wait(10.0)
    ti._accepted(hy)
    release.set()
    t.join(10.0)
    ti._execute(hy)
    assert ti.executor.started == ["Y"]
    assert hy.outcome == "succeed"
    assert [r.status for r in ti.reports] == ["CANCELLED"]



def test_a_target_pose_accepted_during_a_goals_timing_wins():
    """A target_pose (or target_path) claims the arm in the same order: a goal accepted before it and still being
    timed is not started (it overrode the pose when its timing ended), and its result names what took the arm."""
    plan, inside, release = _gated_plan("X")
    ti = _interface(plan)
    hx = _Handle("X")
    submitted = []
    t = threading.Thread(target=ti._accepted, args=(hx,))
    t.start()
    assert inside.wait(10.0)
    ti.claim("a target_pose", lambda: submitted.append("pose"))
    release.set()
    t.join(10.0)
    result = ti._execute(hx)
    assert submitted == ["pose"] and ti.executor.started == []
    assert hx.outcome == "abort"
    assert "preempted by a target_pose, accepted after this one" in result.error_string, result.error_string


def test_a_target_pose_preempts_the_active_goal_naming_itself():
    ti = _interface(lambda trajectory: _plan_of(trajectory))
    hx = _Handle("X")
    ti._accepted(hx)
    ti.claim("a target_pose", lambda: None)
    result = ti._execute(hx)
    assert ti.executor.started == [] and hx.outcome == "abort"
    assert result.error_string == "preempted by a target_pose (not started)", result.error_string


def test_a_goal_cancelled_or_the_node_closing_during_its_timing_never_starts():
    ti = _interface(lambda trajectory: _plan_of(trajectory))
    hx, hy = _Handle("X"), _Handle("Y")
    ti._accepted(hx)
    hx.is_cancel_requested = True     # the client cancelled while it was being timed
    ti._execute(hx)
    ti._accepted(hy)
    ti._closing = True
    ti._execute(hy)
    assert ti.executor.started == []
    assert (hx.outcome, hy.outcome) == ("canceled", "abort")
