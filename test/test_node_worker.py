"""MotionWorker (no ROS): latest target wins, paths yield to newer targets, refusals reach nothing."""
from __future__ import annotations

import threading
import time
from types import SimpleNamespace

import numpy as np
import pytest

from armangle_ik_ros.can_bridge import CanBridge
from armangle_ik_ros.kinematics import ArmModel, forward_kinematics
from armangle_ik_ros.node.parameters import params_from_values
from armangle_ik_ros.node.path_runner import MotionWorker


class FakeBridge:
    """Records targets; optionally blocks inside command() until `gate` is set; can refuse. follow() plays a
    timed path in wall time (one sample per period, or per `slowdown` periods: a stream loop that runs late),
    as the bridge's stream would, and reference() stamps each sample's cycle."""

    class State:
        name = "ENABLED"

    def __init__(self, gate: threading.Event | None = None, refuse: bool = False):
        self.targets = []
        self.times = []
        self.gate, self.refuse = gate, refuse
        self.inside = threading.Event()
        real = CanBridge(None, ArmModel.preset("iiwa14"))        # limits and period only, no bus
        self.planning_limits, self.period_s = real.planning_limits, real.period_s
        self.state, self.last_fault = self.State(), None
        self.paths, self.stops = [], 0
        self._path = None
        self.finished_id = None                 # the last path played to its end (path_finished)
        self.enable_count = 1
        self.slowdown, self.late_cycles = 1.0, 0

    @property
    def stats(self):
        return {"late_cycles": self.late_cycles}

    def _k(self):
        return int((time.monotonic() - self._path[2]) / (self.period_s * self.slowdown))

    def reference(self):
        """The latest cycle of the path being played: its sample and the time that cycle started."""
        path = self._path
        if path is None:
            return None
        k = int((time.monotonic() - path[2]) / (self.period_s * self.slowdown))
        ref = SimpleNamespace(path_id=path[0], path_sample=k)
        return SimpleNamespace(reference=ref, stamp_s=path[2] + k * self.period_s * self.slowdown)

    def follow(self, path):
        if self.refuse:
            raise RuntimeError("cannot follow a path in state FAULT")
        self.paths.append(path)
        self._path = (len(self.paths), path, time.monotonic())
        return len(self.paths)

    def path_progress(self, path_id):
        if self._path is None or self._path[0] != path_id:
            return None
        k = self._k()
        if k >= len(self._path[1].q_rad) - 1:
            self.finished_id = path_id
            self._path = None
            return None
        return k

    def path_finished(self, path_id):
        path = self._path
        if path is not None and path[0] == path_id and self._k() >= len(path[1].q_rad) - 1:
            return True                              # played to its end (path_progress has not looked yet)
        return self.finished_id == path_id

    def stop_motion(self):
        self.stops += 1
        self._path = None

    def command(self, q):
        if self.refuse:
            raise RuntimeError("cannot command in state FAULT")
        self._path = None
        self.inside.set()
        if self.gate is not None:
            self.gate.wait(10.0)
        self.targets.append(np.array(q))
        self.times.append(time.monotonic())

    def commanded(self):
        return self.targets[-1] if self.targets else np.full(7, np.nan)

    def measured(self):
        return None


@pytest.fixture
def arm():
    return ArmModel.preset("iiwa14")


def _worker(arm, bridge, path_timing="retime", trajectories=None):
    p = params_from_values({"arm": "iiwa14"})
    reports, commands = [], []
    w = MotionWorker(arm, p.solver, p.can.v_max_rad_s, bridge, on_report=reports.append,
                     on_command=commands.append,
                     on_trajectory=(lambda q, t: None) if trajectories is None else
                     (lambda q, t: trajectories.append((q, t))), solver_process=False, path_timing=path_timing)
    w.start()
    return w, reports, commands


def _pose(arm, k):
    direction = np.array([1, .5, -1, 1, .5, -.5, 1])
    return forward_kinematics(arm, arm.mid_rad + 0.1 * (k + 1) * arm.half_range_rad * direction)


def _wait(pred, timeout_s=20.0):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and not pred():
        time.sleep(0.005)
    return pred()


def test_latest_pose_wins(arm):
    gate = threading.Event()
    bridge = FakeBridge(gate)
    w, reports, commands = _worker(arm, bridge)
    try:
        w.submit_pose(_pose(arm, 0))
        assert bridge.inside.wait(20.0)          # the first target is being commanded (blocked)
        for k in (1, 2, 3):
            w.submit_pose(_pose(arm, k))
        gate.set()
        assert _wait(lambda: w.idle() and len(reports) == 2)
        assert w.stats["conflated"] == 2 and len(bridge.targets) == 2
        for T, q in ((_pose(arm, 0), bridge.targets[0]), (_pose(arm, 3), bridge.targets[1])):
            assert np.linalg.norm(forward_kinematics(arm, q)[:3, 3] - T[:3, 3]) <= 1e-9
        assert len(commands) == 2 and all(r.ok for r in reports)
    finally:
        w.stop()


def _path_poses(arm, n, span=0.3):
    """n poses along a joint-space arc from the mid pose (solvable, continuous)."""
    direction = np.array([1, .5, -1, 1, .5, -.5, 1])
    s = np.linspace(0.0, 1.0, n)
    return forward_kinematics(arm, arm.mid_rad + span * np.outer(s, arm.half_range_rad * direction))


def test_path_yields_to_a_newer_pose(arm):
    bridge = FakeBridge()
    w, reports, commands = _worker(arm, bridge)
    try:
        w.submit_path(_path_poses(arm, 5), np.full(5, 0.5))        # 0.5 s per point: a 2 s path
        assert _wait(lambda: len(commands) == 1)                   # point 0 passed (the path's start)
        w.submit_pose(_pose(arm, 2))
        assert _wait(lambda: len(bridge.targets) == 1 and w.idle())
        assert bridge.stops == 1                                   # a controlled stop, then the new move
        assert any(r.status == "CANCELLED" and "of its 5 points" in r.message for r in reports)
        assert np.linalg.norm(forward_kinematics(arm, bridge.targets[-1])[:3, 3] - _pose(arm, 2)[:3, 3]) <= 1e-9
    finally:
        w.stop()


def test_path_points_are_published_as_the_stream_passes_them(arm):
    bridge = FakeBridge()
    trajectories = []
    w, reports, commands = _worker(arm, bridge, trajectories=trajectories)
    try:
        steps = np.array([0.0, 0.3, 0.3, 0.6, 0.3])
        Ts = _path_poses(arm, 5)
        t0 = time.monotonic()
        w.submit_path(Ts, steps)
        assert _wait(lambda: len(commands) == 5 and w.idle())
        path = bridge.paths[0]
        assert path.stamps_kept or path.retime_factor >= 1.0
        q, t = trajectories[0]
        assert np.allclose(t, path.point_time_s) and np.all(np.diff(t) >= np.diff(np.cumsum(steps)) * (1 - 1e-9))
        for T, qq in zip(Ts, commands, strict=True):                 # the published points are the path's
            assert np.linalg.norm(forward_kinematics(arm, qq)[:3, 3] - T[:3, 3]) <= 1e-9
        assert time.monotonic() - t0 >= path.duration_s - 0.05      # published as streamed, not at once
        assert reports[-1].ok and "streamed" in reports[-1].message
    finally:
        w.stop()


@pytest.mark.parametrize("slowdown", [1.0, 1.5])
def test_a_path_that_streamed_slower_than_timed_says_so(arm, slowdown):
    """The bridge sends one sample per cycle, so a stream loop that falls behind stretches a path: the worker's
    'streamed' report says by how much (from the cycles' stamps) and how often the loop fell behind; a path
    streamed on time says nothing of the kind."""
    bridge = FakeBridge()
    bridge.slowdown = slowdown
    w, reports, commands = _worker(arm, bridge)
    try:
        w.submit_path(_path_poses(arm, 5), np.array([0.0, 0.1, 0.1, 0.1, 0.1]))
        assert _wait(lambda: bridge.paths, 30.0)
        time.sleep(0.2)
        bridge.late_cycles = 7                       # while it streams (seconds): counted from its start
        assert _wait(lambda: w.idle() and reports and "streamed" in reports[-1].message, 30.0)
        message = reports[-1].message
        assert reports[-1].ok, message
        if slowdown == 1.0:
            assert "timed duration" not in message, message
        else:
            ratio = float(message.split("it took ")[1].split("x its timed duration")[0])
            assert ratio == pytest.approx(slowdown, abs=0.011), message
            assert "fell more than a cycle behind 7 times while it ran" in message, message
    finally:
        w.stop()


PACED = "its poses have no stamps: spaced at path_rate_hz, 200 Hz"


@pytest.mark.parametrize("paced_hz", [None, 200.0])
@pytest.mark.parametrize("policy", ["retime", "reject"])
def test_too_fast_path_is_retimed_or_rejected(arm, policy, paced_hz):
    """Retimed or rejected by the policy; a path whose poses had no stamps (paced_hz: the node spaced them at
    path_rate_hz) says so, rather than speaking of stamps it never had."""
    bridge = FakeBridge()
    w, reports, commands = _worker(arm, bridge, path_timing=policy)
    try:
        w.submit_path(_path_poses(arm, 20), np.full(20, 0.005), paced_hz=paced_hz)   # 0.1 s: far too fast
        assert _wait(lambda: w.idle() and reports and reports[-1].kind == "path"
                     and ("streamed" in reports[-1].message or not reports[-1].ok), 30.0)
        last = reports[-1]
        if policy == "reject":
            assert not last.ok and last.status == "PATH_TOO_FAST" and "rejected" in last.message
            assert last.retime_factor > 1.5 and bridge.paths == [] and commands == []
        else:
            assert last.ok and last.retime_factor > 1.5 and f"retimed {last.retime_factor:.3f}x" in last.message
            assert bridge.paths[0].retime_factor == last.retime_factor and len(commands) == 20
        assert (PACED in last.message) == (paced_hz is not None), last.message
    finally:
        w.stop()


def test_a_path_is_solved_within_its_own_stamps_windows_first(arm):
    """The path solver's velocity windows were always path_max_retime_factor (10) times the stamps' own: wide
    windows let the path objective swing the null space (a probe: 0.89 rad steps on a path whose own steps are
    0.016 rad). Now the stamps' own windows come first (the wider ones only where those alone block the path)."""
    qa = np.array([1.05, 1.66, 2.08, 1.15, 1.32, -0.35, 0.69])
    qb = np.array([0.73, 1.92, 2.34, 1.37, 1.26, -0.47, 0.61])
    Q = qa + np.linspace(0.0, 1.0, 21)[:, None] * (qb - qa)          # steps of 0.016 rad, 0.02 s apart
    bridge = FakeBridge()
    w, reports, commands = _worker(arm, bridge)
    try:
        w.submit_path(forward_kinematics(arm, Q), np.full(21, 0.02))
        assert _wait(lambda: w.idle() and reports and reports[-1].kind == "path"
                     and ("streamed" in reports[-1].message or not reports[-1].ok), 60.0)
        last = reports[-1]
        assert last.ok, last.message
        assert last.max_joint_step_rad <= 0.03, last.max_joint_step_rad       # 0.128 with the 10x windows
    finally:
        w.stop()


@pytest.mark.parametrize("paced_hz", [None, 200.0])
def test_a_path_far_too_fast_for_the_windows_is_path_too_fast(arm, paced_hz):
    """Stamps more than path_max_retime_factor too fast: the solver's velocity windows alone block the path
    (no joint limit does). It is PATH_TOO_FAST, saying so and what to change (it was JOINT_LIMITS): for a path
    without stamps, path_rate_hz."""
    bridge = FakeBridge()
    w, reports, commands = _worker(arm, bridge)
    try:
        w.submit_path(_path_poses(arm, 5), np.full(5, 1e-4), paced_hz=paced_hz)    # the whole arc in 0.5 ms
        assert _wait(lambda: w.idle() and reports and reports[-1].kind == "path", 60.0)
        last = reports[-1]
        assert not last.ok and last.status == "PATH_TOO_FAST", (last.status, last.message)
        assert "only the velocity windows block it" in last.message and "path_max_retime_factor (10)" in last.message
        assert last.message.startswith("path stopped at point 1 of 5: too fast for the joints"), last.message
        assert "window" in last.message.split("binding: ")[1] and bridge.paths == [] and commands == []
        fix = "stamp the path slower" if paced_hz is None else "lower path_rate_hz or stamp the path"
        assert fix in last.message and (PACED in last.message) == (paced_hz is not None), last.message
    finally:
        w.stop()


def _path_refused_by_timing(arm, timed: dict):
    """A solvable 20-pose path whose timing job answers `timed` (a refusal): the path's last report, after
    checking that nothing reached the bridge."""
    bridge = FakeBridge()
    w, reports, commands = _worker(arm, bridge, path_timing="retime")
    w.time_path = lambda q, t: timed
    try:
        w.submit_path(_path_poses(arm, 20), np.full(20, 0.05))
        assert _wait(lambda: w.idle() and reports and reports[-1].kind == "path" and not reports[-1].ok, 30.0)
        assert bridge.paths == [] and commands == []
        return reports[-1]
    finally:
        w.stop()


def test_a_path_too_long_to_sample_is_invalid_input_not_too_fast(arm):
    """time_path's sample cap (too_long) is no question of speed: INVALID_INPUT, with its message."""
    from armangle_ik_ros.node.solver_jobs import time_path_job

    q = arm.mid_rad + np.outer(np.linspace(0.0, 0.1, 3), np.ones(7))
    limits = (arm.velocity_limit_rad_s, arm.acceleration_limit_rad_s2, arm.jerk_limit_rad_s3)
    job = time_path_job(q, limits, 1e-9, np.array([0.0, 1.0, 2.0]), "retime", arm.lower_rad, arm.upper_rad)
    assert not job["ok"] and job["too_long"] and not job["leaves_limits"], job    # what the worker reads
    last = _path_refused_by_timing(arm, {"ok": False, "message": "the path would take 2e+06 samples of 0.005 s "
                                         "(1e+04 s): more than 1,500,000; stream it in parts or at a longer period",
                                         "factor": None, "path": None, "leaves_limits": False, "too_long": True})
    assert last.status == "INVALID_INPUT" and "more than 1,500,000" in last.message, last.message


def test_windows_only_reads_the_binding_joints():
    from armangle_ik_ros.node.path_runner import _windows_only

    assert _windows_only(["joint 4 window, exceeded by every step (by >= 4.37 deg over v_max*dt = 0.75 deg)"])
    assert _windows_only(["joint 1 window (v_max*dt = 8.5 deg)", "joint 2 window (v_max*dt = 8.5 deg)"])
    assert not _windows_only(["joint 1 window (v_max*dt = 8.5 deg)", "joint 2 upper limit (120 deg)"])
    assert not _windows_only(["no single joint: several limits and windows together"])
    assert not _windows_only([]) and not _windows_only(None)


def test_a_path_whose_interpolation_leaves_the_limits_is_joint_limits_not_too_fast(arm):
    """The timing's refusal names its cause: the spline between the points leaving a limit is JOINT_LIMITS
    (a path that is not too fast was reported PATH_TOO_FAST)."""
    last = _path_refused_by_timing(arm, {"ok": False, "message": "the interpolated path leaves the limits of joint 7 "
                                         "at -3.054341 rad (1.000 s into the path)", "factor": 1.0, "path": None,
                                         "leaves_limits": True})
    assert last.status == "JOINT_LIMITS" and "leaves the limits of joint 7" in last.message, last.message


def test_a_bridge_fault_ends_a_streaming_path_at_once(arm):
    """A faulted bridge stops stepping its reference (path_progress keeps the last sample): the worker must report the
    fault and be free for the next target, not wait for the path's end."""
    bridge = FakeBridge()
    w, reports, commands = _worker(arm, bridge)
    try:
        w.submit_path(_path_poses(arm, 5), np.full(5, 0.5))        # 0.5 s per point: a 2 s path
        assert _wait(lambda: len(commands) == 1)
        t0 = time.monotonic()
        bridge.state = type("State", (), {"name": "FAULT"})()
        bridge.last_fault = "joint 3: reports fault (error OVERCURRENT)"
        assert _wait(lambda: w.idle(), 1.0), "the worker still watches a path that no longer streams"
        assert time.monotonic() - t0 < 1.0
        last = reports[-1]
        assert last.status == "BRIDGE_REFUSED" and "bridge FAULT (joint 3" in last.message and not last.ok
    finally:
        w.stop()


def test_refused_command_is_reported_and_not_published(arm):
    bridge = FakeBridge(refuse=True)
    w, reports, commands = _worker(arm, bridge)
    try:
        w.submit_pose(_pose(arm, 0))
        assert _wait(lambda: len(reports) == 1)
        assert reports[0].status == "BRIDGE_REFUSED" and not reports[0].ok and commands == []
    finally:
        w.stop()


@pytest.mark.parametrize("kind", ["pose", "path"])
def test_a_target_that_arrived_while_disabled_is_not_sent_after_an_enable(arm, kind):
    """A target that waits in the slot (behind the solver's warm-up, or another target) while the bridge is
    DISABLED, and an enable comes meanwhile, is refused, not moved to minutes later: with a warm solver it would
    have been refused at once."""
    gate = threading.Event()
    bridge = FakeBridge(gate)
    bridge.state = SimpleNamespace(name="ENABLED")
    w, reports, commands = _worker(arm, bridge)
    try:
        w.submit_pose(_pose(arm, 0))
        assert bridge.inside.wait(20.0)              # the worker is busy with the first target (blocked)
        bridge.state.name = "DISABLED"
        if kind == "pose":
            w.submit_pose(_pose(arm, 2))
        else:
            w.submit_path(_path_poses(arm, 5), np.full(5, 0.2))
        bridge.state.name = "ENABLED"                # enabled before the worker reaches the waiting target
        gate.set()
        assert _wait(lambda: w.idle() and len(reports) == 2)
        assert reports[0].ok and len(bridge.targets) == 1 and not bridge.paths
        assert not reports[1].ok and reports[1].status == "BRIDGE_REFUSED", reports[1].message
        assert "arrived while the bridge was DISABLED" in reports[1].message
    finally:
        w.stop()


def test_a_path_stopped_by_a_disable_is_cancelled_not_streamed(arm):
    """disable() cancels the worker and then stops the motion while the bridge still reads ENABLED (it waits
    for standstill): a stopped path (path_progress None) after the cancel is CANCELLED. The race, made certain
    here: the cancel lands between the worker's wait and its progress check. Before, 2 of 7 disables in a probe
    reported such a path 'streamed' and published every remaining point."""
    bridge = FakeBridge()
    w, reports, commands = _worker(arm, bridge)
    real_progress = bridge.path_progress
    calls = {"n": 0}

    def progress(path_id):
        calls["n"] += 1
        if calls["n"] == 3:                          # a disable arrives: cancel, then the bridge stops the path
            w.cancel()
            bridge.stop_motion()
        return real_progress(path_id)

    bridge.path_progress = progress
    try:
        w.submit_path(_path_poses(arm, 5), np.full(5, 0.5))
        assert _wait(lambda: w.idle() and any(not r.ok for r in reports))
        final = reports[-1]
        assert final.status == "CANCELLED", [r.message for r in reports]
        assert len(commands) < 5 and not any("streamed" in r.message for r in reports)
    finally:
        w.stop()


def test_a_target_from_before_a_disable_and_enable_is_not_sent(arm):
    """A target that arrived while ENABLED but waited (here: behind another) through a disable (or a fault) and an
    enable is refused too: the bridge reads ENABLED at both ends, its enable_count tells them apart."""
    gate = threading.Event()
    bridge = FakeBridge(gate)
    w, reports, commands = _worker(arm, bridge)
    try:
        w.submit_pose(_pose(arm, 0))
        assert bridge.inside.wait(20.0)
        w.submit_pose(_pose(arm, 2))                 # arrives ENABLED
        bridge.enable_count += 1                     # disable ... enable, while it waits
        gate.set()
        assert _wait(lambda: w.idle() and len(reports) == 2)
        assert len(bridge.targets) == 1 and not reports[1].ok and reports[1].status == "BRIDGE_REFUSED"
        assert "before the bridge was disabled (or faulted) and enabled again" in reports[1].message
    finally:
        w.stop()


def test_a_path_that_ended_just_before_a_newer_target_is_streamed_not_cancelled(arm):
    """The newer target lands between the path's last sample and the worker's look at it: the path was streamed to
    its end (path_finished), so it is reported streamed with every point published, then the pose runs."""
    bridge = FakeBridge()
    w, reports, commands = _worker(arm, bridge)
    real_progress = bridge.path_progress

    def progress(path_id):
        k = real_progress(path_id)
        if k is None and bridge.finished_id == path_id and not bridge.targets:
            w.submit_pose(_pose(arm, 2))             # the newer target, right at the end
        return k

    bridge.path_progress = progress
    try:
        w.submit_path(_path_poses(arm, 5), np.full(5, 0.1))
        assert _wait(lambda: w.idle() and len(bridge.targets) == 1)
        path_reports = [r for r in reports if r.kind == "path"]
        assert path_reports[-1].ok and "streamed" in path_reports[-1].message, [r.message for r in reports]
        assert not any(r.status == "CANCELLED" for r in reports) and len(commands) == 5 + 1
    finally:
        w.stop()


def test_a_path_that_ended_while_the_worker_slept_and_then_a_newer_target_came_is_streamed(arm):
    """The common case of the race above: the worker sleeps in its cancel wait when the path ends and a newer target
    wakes it. The bridge says the path finished: streamed, every point published."""
    bridge = FakeBridge()
    w, reports, commands = _worker(arm, bridge)
    worker = w

    class Hook(threading.Event):
        armed = True

        def wait(self, timeout=None):
            path = bridge._path
            if Hook.armed and path is not None and timeout is not None:
                end_s = path[2] + (len(path[1].q_rad) - 1) * bridge.period_s * bridge.slowdown
                if end_s - time.monotonic() <= timeout:    # the path ends during this wait
                    time.sleep(max(0.0, end_s - time.monotonic()) + 0.002)
                    Hook.armed = False
                    worker.submit_pose(_pose(arm, 2))  # the newer target lands while it sleeps, after the end
                    return super().wait(0.0)
            return super().wait(timeout)

    real_progress = bridge.path_progress

    def progress(path_id):                           # the end is seen only by the hook's wait, never here first
        path = bridge._path
        if Hook.armed and path is not None and path[0] == path_id:
            return min(bridge._k(), len(path[1].q_rad) - 2)
        return real_progress(path_id)

    bridge.path_progress = progress
    w._cancel = Hook()
    try:
        w.submit_path(_path_poses(arm, 5), np.full(5, 0.1))
        assert _wait(lambda: w.idle() and len(bridge.targets) == 1)
        assert not Hook.armed
        path_reports = [r for r in reports if r.kind == "path"]
        assert path_reports[-1].ok and "streamed" in path_reports[-1].message, [r.message for r in reports]
        assert not any(r.status == "CANCELLED" for r in reports) and len(commands) == 5 + 1
    finally:
        w.stop()
