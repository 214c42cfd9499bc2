"""The motion worker: solves targets and hands them to the bridge's motion layer, off the ROS executor.

No rclpy here; the node hands in callbacks. Conflation policy (documented in the README's node section):
there is one pending slot, and the latest target wins. A new target_pose or target_path replaces a
target that has not been started yet (counted in stats["conflated"]) and cancels a path that is being
streamed (stats["paths_cancelled"]: a controlled stop, from which the newer target continues). Nothing
reaches the bridge unless the solve succeeded. A pose becomes one jerk-limited move (bridge.command); a
path is solved, timed within the velocity and acceleration limits (motion.time_path: its stamps kept when
feasible, else retimed or rejected by path_timing) and streamed by the bridge one sample per cycle
(bridge.follow), while the worker publishes each path point as the stream passes it. A joint trajectory
(submit_joint_trajectory: the joint_trajectory topic and the FollowJointTrajectory action, already timed with
time_path) takes the same slot and streams the same way; stop_job() ends it with a controlled stop.

The solver runs in a child process by default (solver_process=True): it is CPU-bound Python/numpy, and
in this process it would hold the GIL for milliseconds at a time while the CAN bridge's stream and
receive threads must keep a 5 ms cycle (in tests it starved them into feedback-timeout and watchdog
faults). What runs there is solver_jobs.JOBS; the jobs return plain dicts.
"""
from __future__ import annotations

import re
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..kinematics.arm import ArmModel
from ..motion import SampledPath
from ..motion.generator import AT_PATH_START_RAD
from .joint_trajectory import StreamPace
from .parameters import SolverOptions
from .report import Report, ReportStatus, points_text
from .solver_jobs import JOBS
from .solver_process import SolverProcess

_WINDOW_BINDING = re.compile(r"^joint [1-7] window\b")


#: A path is solved first with velocity windows this many times its stamps' own (room for the search, not for
#: null-space swings), then, where those alone block it, path_max_retime_factor times.
FIRST_WINDOW_SLACK = 2.0


def _windows_only(binding) -> bool:
    """Whether a path solve's binding constraints (PathResult.binding) are velocity windows and nothing else."""
    return bool(binding) and all(_WINDOW_BINDING.match(b) for b in binding)


@dataclass
class _Job:
    kind: str
    received_s: float
    T: np.ndarray | None = None
    Ts: np.ndarray | None = None
    step_s: np.ndarray | None = None
    paced_hz: float | None = None                     # a path without stamps: its points spaced at this rate
    # kind "joint_trajectory" (submit_joint_trajectory): timed already, no solving
    q: np.ndarray | None = None                       # its points (N, 7)
    sampled: SampledPath | None = None
    first_point: int = 0                              # points before it are where the arm was (not published)
    start_at_s: float | None = None
    on_start: Callable[[int], None] | None = None     # called with the bridge's path id once it follows
    on_done: Callable[[Report], None] | None = None   # called once, however the job ends
    # (state name, enable_count) of the bridge when the target arrived; None: not checked
    bridge_epoch: tuple[str, int | None] | None = None
    # first_point 1 (its point at t = 0 is where the arm was when it arrived): times the points again with that
    # one replaced by where the arm holds when the trajectory starts (q (N, 7) -> SampledPath; ValueError)
    retime: Callable[[np.ndarray], SampledPath] | None = None
    # first_point 0 (a first point given at t = 0): how far from it the arm may hold when the trajectory starts
    start_tolerance_rad: float | None = None


@dataclass
class MotionWorker:
    """Solves targets (latest wins) and streams the answers to the bridge, on a thread of its own."""

    arm: ArmModel
    solver: SolverOptions
    v_max_rad_s: np.ndarray
    bridge: object                                   # CanBridge (command, commanded, measured)
    on_report: Callable[[Report], None]
    on_command: Callable[[np.ndarray], None]
    on_trajectory: Callable[[np.ndarray, np.ndarray], None]   # (q_rad (N,7), time_from_start_s (N,))
    clock: Callable[[], float] = time.monotonic
    solver_process: bool = True
    path_timing: str = "retime"                      # or "reject" (parameters.PATH_TIMINGS)
    path_max_retime_factor: float = 10.0
    stats: dict = field(default_factory=lambda: {
        "poses": 0, "paths": 0, "joint_trajectories": 0, "conflated": 0, "paths_cancelled": 0,
        "joint_trajectories_cancelled": 0, "commands": 0, "rejected": 0})

    def __post_init__(self) -> None:
        self._lock = threading.Lock()
        self._wake = threading.Condition(self._lock)
        self._pending: _Job | None = None
        self._cancel = threading.Event()     # set when a newer job arrives or on stop
        self._cancel_why: str | None = None  # what set it, for the report (the first reason since the job began)
        self._stopping = False
        self._thread = threading.Thread(target=self._run, name="armangle_ik_motion", daemon=True)
        self._busy = False
        self._current: _Job | None = None
        self._solver = None                  # SolverProcess when solver_process, else in-thread
        self._solve_lock = threading.Lock()  # time_path() is called from other threads too
        self._last_target: np.ndarray | None = None
        self.ready = threading.Event()       # set once the solver is warm (imports, JIT) and serving
        self.warm_up_s: float | None = None

    def _solve(self, job: str, *args: object) -> Any:
        with self._solve_lock:
            if self._solver is None:
                return JOBS[job](*args)
            if not self._solver.alive():          # it died: the next target gets a fresh one
                self._solver.close()
                self._solver = SolverProcess()
            return self._solver.call(job, *args)

    def time_path(self, q_rad: np.ndarray, time_s: np.ndarray) -> dict:
        """motion.time_path of joint points q_rad (N >= 2, 7) stamped time_s, within the bridge's planning limits,
        at its stream period, with this worker's path_timing policy; in the solver process (blocks the caller
        while the solver is busy). Returns solver_jobs.time_path_job's dict (ok, message, factor, path)."""
        lim = self.bridge.planning_limits
        return self._solve("time_path", np.asarray(q_rad, dtype=float),
                           (lim.velocity_rad_s, lim.acceleration_rad_s2, lim.jerk_rad_s3), self.bridge.period_s,
                           np.asarray(time_s, dtype=float), self.path_timing, self.arm.lower_rad, self.arm.upper_rad)

    # Called from ROS callbacks: O(1), never blocks on the solver ---------------------------------------
    def start(self) -> None:
        """Start the worker thread (and the solver process, warmed up so the first target is not slow)."""
        if self.solver_process:
            self._solver = SolverProcess()
        self._thread.start()

    def stop(self, timeout_s: float = 2.0) -> None:
        with self._lock:
            self._stopping = True
            dropped, self._pending = self._pending, None
            self._cancelled_by("shutdown")
            self._wake.notify_all()
        _drop(dropped, "the node is shutting down")
        if self._thread.is_alive():
            self._thread.join(timeout_s)
        if self._solver is not None:
            self._solver.close()
            self._solver = None

    def submit_pose(self, T: np.ndarray, received_s: float | None = None, bridge_epoch: tuple | None = None) -> None:
        """A pose target (latest wins). received_s, bridge_epoch: self.clock() and bridge_epoch() when it arrived
        (before any TF wait; now, if not given)."""
        self._submit(_Job("pose", self.clock() if received_s is None else received_s, T=np.asarray(T, float),
                          bridge_epoch=self.bridge_epoch() if bridge_epoch is None else bridge_epoch))

    def submit_path(self, Ts: np.ndarray, step_s: np.ndarray, received_s: float | None = None,
                    bridge_epoch: tuple | None = None, paced_hz: float | None = None) -> None:
        """A path target (latest wins); received_s, bridge_epoch as for submit_pose. paced_hz: the rate its
        step_s came from where its poses had no stamps (path_rate_hz), for the reports; None: its stamps."""
        self._submit(_Job("path", self.clock() if received_s is None else received_s,
                          Ts=np.asarray(Ts, float), step_s=np.asarray(step_s, float), paced_hz=paced_hz,
                          bridge_epoch=self.bridge_epoch() if bridge_epoch is None else bridge_epoch))

    def submit_joint_trajectory(self, q_rad: np.ndarray, sampled: SampledPath, on_done: Callable[[Report], None],
                                on_start: Callable[[int], None] | None = None, start_at_s: float | None = None,
                                first_point: int = 0, bridge_epoch: tuple | None = None,
                                received_s: float | None = None,
                                retime: Callable[[np.ndarray], SampledPath] | None = None,
                                start_tolerance_rad: float | None = None) -> object:
        """Follow a timed joint trajectory: its points q_rad (N, 7) and their samples (time_path), not before
        start_at_s (self.clock). It takes the slot like any target (latest wins). on_start(path_id) is called when
        the bridge follows it, on_done(report) once when it ends (streamed to its end, cancelled, refused). Points
        before first_point (where the arm was) are not published on joint_target. bridge_epoch, received_s:
        bridge_epoch() and self.clock() when the goal arrived (before its timing, which can wait for the solver):
        refused if the bridge was not ENABLED then or has been re-enabled since. retime (with first_point 1: point 0
        is where the arm was when it arrived): at the start, whatever moves comes to a controlled stop and, where the
        arm then holds elsewhere than point 0 (it moved since, or was stopped), the points are timed again from
        there (retime(q) with q[0] replaced), so that the trajectory never first goes back to where the arm was.
        start_tolerance_rad (with first_point 0: a first point given at t = 0): at the start, whatever moves comes to
        a controlled stop, and the trajectory is refused if the arm then holds farther than this from its first
        point (it moved since the goal arrived); within it, the approach moves there from rest (never turning a
        moving arm back). Returns a token for stop_job()."""
        job = _Job("joint_trajectory", self.clock() if received_s is None else received_s,
                   q=np.array(q_rad, dtype=float), sampled=sampled,
                   first_point=int(first_point), start_at_s=start_at_s, on_start=on_start, on_done=on_done,
                   bridge_epoch=bridge_epoch, retime=retime, start_tolerance_rad=start_tolerance_rad)
        self._submit(job)
        return job

    def stop_job(self, token: object) -> None:
        """Stop the job submit_joint_trajectory returned, if it is still pending or running (others are untouched):
        a controlled stop (bridge.stop_motion), after which the bridge holds where it stopped."""
        with self._lock:
            if self._pending is token:
                self._pending = None
                done = token
            else:
                done = None
                if self._current is token:
                    self._cancelled_by("a stop")
        _drop(done, "stopped before it started")

    def cancel(self, why: str = "disable or estop") -> None:
        """Drop a pending target and stop a path being streamed (disable / estop: `why`, for the reports)."""
        with self._lock:
            dropped, self._pending = self._pending, None
            self._last_target = None
            self._cancelled_by(why)
        _drop(dropped, f"cancelled before it started ({why})")

    def _cancelled_by(self, why: str) -> None:
        """Caller holds _lock: set the cancel flag, keeping the first reason since the running job began."""
        if not self._cancel.is_set() or self._cancel_why is None:
            self._cancel_why = why
        self._cancel.set()

    def idle(self) -> bool:
        with self._lock:
            return self._pending is None and not self._busy

    def _submit(self, job: _Job) -> None:
        with self._lock:
            dropped = self._pending
            if dropped is not None:
                self.stats["conflated"] += 1
            self._pending = job
            self._cancelled_by("a newer target")   # a path being streamed yields to it
            self._wake.notify()
        _drop(dropped, "replaced by a newer target before it started")

    # Worker thread --------------------------------------------------------------------------------------
    def _run(self) -> None:
        # Warm up first: targets arriving meanwhile wait in the slot (latest wins).
        try:
            self.warm_up_s = self._solve("warm_up", self.arm, self.solver.kwargs(), self._solver is not None)
        except Exception as exc:  # noqa: BLE001 - report; each target will try (and report) again
            with self._lock:
                stopping = self._stopping
            if not stopping:  # stop() closing the solver process mid warm-up is a shutdown, not a failure
                self.on_report(Report("solver", False, ReportStatus.INTERNAL_ERROR,
                                      f"solver warm-up failed: {exc}"))
        self.ready.set()
        while True:
            with self._lock:
                while self._pending is None and not self._stopping:
                    self._wake.wait()
                if self._stopping:
                    return
                job, self._pending = self._pending, None
                self._cancel.clear()
                self._cancel_why = None
                self._busy = True
                self._current = job
            try:
                if job.kind == "pose":
                    self.stats["poses"] += 1
                    self._do_pose(job)
                elif job.kind == "joint_trajectory":
                    self.stats["joint_trajectories"] += 1
                    self._do_joint_trajectory(job)
                else:
                    self.stats["paths"] += 1
                    self._do_path(job)
            except Exception as exc:  # noqa: BLE001 - the node must survive any failure of one target
                self.stats["rejected"] += 1
                self.on_report(Report(job.kind, False, ReportStatus.INTERNAL_ERROR, f"{type(exc).__name__}: {exc}"))
            finally:
                with self._lock:
                    self._busy = False
                    self._current = None

    def _current_q(self) -> np.ndarray | None:
        """Where the arm is heading: our last target (not the bridge's set-point, which moves and
        would make a repeated pose re-solve to a different arm angle), else the bridge's set-point,
        else the measured position, else unknown. cancel() (disable / estop) forgets the last target."""
        for get in (lambda: self._last_target, self.bridge.commanded,
                    lambda: getattr(self.bridge.measured(), "position_rad", None)):
            try:
                q = get()
            except Exception:  # noqa: BLE001 - no command / no feedback yet
                q = None
            if q is not None:
                q = np.asarray(q, dtype=float)
                if q.shape == (7,) and np.all(np.isfinite(q)):
                    return q
        return None

    def bridge_epoch(self) -> tuple[str, int | None]:
        """The bridge's state and enable_count now: what a target carries from its arrival (see _stale)."""
        return _state_name(self.bridge), getattr(self.bridge, "enable_count", None)

    def _stale(self, job: _Job) -> str | None:
        """A target that arrived while the bridge was not ENABLED, or before a disable, fault or E-STOP (and an
        enable) that came while it waited (the solver's warm-up, its solve, its timing), is not sent to the
        ENABLED bridge of now: with a warm solver it would have been refused at once, or cancelled. None: send it
        (or let the bridge refuse it itself)."""
        if job.bridge_epoch is None:
            return None
        state_then, count_then = job.bridge_epoch
        state_now, count_now = self.bridge_epoch()
        if state_now != "ENABLED":
            return None
        age_s = self.clock() - job.received_s
        if state_then != "ENABLED":
            return (f"not sent: it arrived while the bridge was {state_then} ({age_s:.3f} s ago, before an "
                    "enable); send it again")
        if count_then != count_now:
            return (f"not sent: it arrived {age_s:.3f} s ago, before the bridge was disabled (or faulted) and "
                    "enabled again; send it again")
        return None

    def _command(self, q: np.ndarray) -> str | None:
        """Send one target to the bridge; returns an error message instead of raising."""
        try:
            self.bridge.command(q)
        except Exception as exc:  # noqa: BLE001 - LimitError, ValueError, or a bridge state refusal
            return f"bridge refused the command: {type(exc).__name__}: {exc}"
        self.stats["commands"] += 1
        self._last_target = np.array(q, dtype=float)
        self.on_command(np.array(q, dtype=float))
        return None

    def _do_pose(self, job: _Job) -> None:
        q_prev = self._current_q()
        res = self._solve("pose", self.arm, job.T, q_prev, self.solver.preferred_config,
                          self.solver.kwargs())
        rep = Report("pose", res["ok"], res["status"], res["message"], psi_rad=res["psi"] if res["ok"] else None,
                     domain_rad=res["domain"], config=res["config"] if res["ok"] else None,
                     solve_time_s=res["solve_time_s"])
        if res["ok"]:
            err = self._stale(job) or self._command(res["q"])
            if err is not None:
                rep.ok, rep.status, rep.message = False, ReportStatus.BRIDGE_REFUSED, err
            else:
                rep.latency_s = self.clock() - job.received_s
        if not rep.ok:
            self.stats["rejected"] += 1
        self.on_report(rep)

    def _do_path(self, job: _Job) -> None:
        Ts, n = job.Ts, len(job.Ts)
        q_now = self._current_q()
        steps = np.array(job.step_s, dtype=float)
        # The solver's per-step velocity windows keep the path continuous. First at FIRST_WINDOW_SLACK times the
        # stamps' own: windows far wider than the steps let the path objective swing the null space (a probe: 0.89
        # rad steps, a 2.5 rad elbow swing between poses 4 cm apart, with the windows 10x wide). Only where those
        # windows alone block it (stamps too fast), again path_max_retime_factor wide, since the timing below
        # decides (retime, or reject with the factor).
        def solved(window_factor):
            return self._solve("path", self.arm, Ts, q_now, steps * window_factor, self.v_max_rad_s,
                               self.solver.preferred_config, self.solver.kwargs())
        slack = min(FIRST_WINDOW_SLACK, self.path_max_retime_factor)
        path = solved(slack)
        if not path["ok"] and _windows_only(path.get("binding")) and self.path_max_retime_factor > slack:
            path = solved(self.path_max_retime_factor)
        q = path["q"]
        rep = Report("path", path["ok"], path["status"], path["message"], psi_rad=path["psi_last"],
                     domain_rad=path["domain_last"], config=path["config"], solve_time_s=path["solve_time_s"],
                     failed_index=path["failed_index"], n_points=n, config_changes=path["config_changes"],
                     max_joint_step_rad=path["max_joint_step_rad"], max_step_ratio=path["max_step_ratio"])
        if not path["ok"] or len(q) != n:
            idx = path["failed_index"] if path["failed_index"] is not None else len(q)
            rep.ok = False
            rep.failed_index = idx
            rep.message = f"path stopped at point {idx} of {n} ({path['status']}): {path['message']}"
            if _windows_only(path.get("binding")):
                # No limit blocks it, only the continuity windows: the stamps are too fast for the joints. Said
                # first; the solver's own account (JOINT_LIMITS: no motion within the windows) after it.
                rep.status = ReportStatus.PATH_TOO_FAST
                rep.message = (f"path stopped at point {idx} of {n}: too fast for the joints: only the velocity "
                               f"windows block it: between points {idx - 1} and {idx} a joint would move faster "
                               f"than path_max_retime_factor ({self.path_max_retime_factor:g}) times v_max over "
                               f"their stamps{_paced(job)}: {_slower(job)}, or, where the joints jump there (the "
                               "poses close, the joints far apart: a singularity, a domain split), add poses "
                               f"between them (the path solver: {path['status']}: {path['message']})")
            self.stats["rejected"] += 1
            self.on_report(rep)
            return
        if self._refused_if_stale(rep, n, job):      # before the timing (it can wait); _follow looks again
            return
        if n == 1:                                   # nothing to time: a move to the one point, checked just above
            self._stream_one_point(rep, q[0])
            return
        timed = self.time_path(q, np.cumsum(steps))
        rep.retime_factor = timed["factor"]
        if not timed["ok"]:
            rep.ok = False
            rep.status = (ReportStatus.JOINT_LIMITS if timed.get("leaves_limits") else
                          ReportStatus.INVALID_INPUT if timed.get("too_long") else ReportStatus.PATH_TOO_FAST)
            rep.message = f"path of {points_text(n)} not streamed: {timed['message']}{_paced(job)}"
            self.stats["rejected"] += 1
            self.on_report(rep)
            return
        sampled = timed["path"]
        # Steps against v_max over the time the stream gives them (the solver's windows were wider).
        gaps = np.diff(sampled.point_time_s)
        rep.max_step_ratio = float(np.max(np.abs(np.diff(q, axis=0)) / (self.v_max_rad_s * gaps[:, None])))
        # time_from_start counts from the path's first point (the approach move to it comes before).
        self.on_trajectory(q, sampled.point_time_s)
        if self._cancel.is_set():
            self._cancelled(rep, 0, n)
            return
        path_id = self._follow(rep, sampled, n, job)
        if path_id is None:
            return
        rep.message = (f"path of {points_text(n)} solved and timed ({timed['message']}{_paced(job, True)}); "
                       f"streaming for {sampled.duration_s:.3f} s after the move to its first point")
        self.on_report(rep)
        if self._watch_path(rep, path_id, q, sampled.point_sample()):
            rep.message = (f"path of {points_text(n)} streamed ({_kept(rep)}{_paced(job, True)}); largest joint step "
                           f"{rep.max_joint_step_rad:.6g} rad; {rep.config_changes} configuration changes"
                           f"{rep.stream_stretch}")
            self.on_report(rep)

    def _refuse(self, rep: Report, status: ReportStatus, failed_index: int | None, message: str) -> None:
        """Report rep as refused (status, failed_index, message) and count it."""
        rep.ok, rep.status, rep.failed_index, rep.message = False, status, failed_index, message
        self.stats["rejected"] += 1
        self.on_report(rep)

    def _refused_if_stale(self, rep: Report, n: int, job: _Job) -> bool:
        """Report a path or joint trajectory of n points that _stale() refuses (BRIDGE_REFUSED); True if it did."""
        stale = self._stale(job)
        if stale:
            self._refuse(rep, ReportStatus.BRIDGE_REFUSED, 0, f"{_what(rep)} of {points_text(n)} not streamed: {stale}")
        return bool(stale)

    def _follow(self, rep: Report, sampled: SampledPath, n: int, job: _Job) -> int | None:
        """bridge.follow(sampled): the path id, or None (reported) if the job is stale (_stale: checked here, the
        last moment, after its timing and any wait for its start stamp) or the bridge refused it."""
        if self._refused_if_stale(rep, n, job):
            return None
        try:
            return self.bridge.follow(sampled)
        except Exception as exc:  # noqa: BLE001 - LimitError, ValueError, or a bridge state refusal
            self._refuse(rep, ReportStatus.BRIDGE_REFUSED, 0, f"{_what(rep)} of {points_text(n)} not streamed: "
                         f"bridge refused it: {type(exc).__name__}: {exc}")
            return None

    def _watch_path(self, rep: Report, path_id: int, q: np.ndarray, point_sample: np.ndarray) -> bool:
        """Publish each point as the stream passes it; stop in a controlled way if cancelled. True once the
        stream has passed the last point (rep.stream_stretch: StreamPace's text, '' unless the stream ran > 5 %
        slower than timed); False (reported) if cancelled or streaming stopped (FAULT, ESTOP)."""
        n, published = len(q), 0
        period = float(self.bridge.period_s)
        pace = StreamPace(period, self._late_cycles())
        finished = getattr(self.bridge, "path_finished", None)
        while True:
            if self._cancel.wait(period):
                if (finished is not None and finished(path_id)) or _state_name(self.bridge) != "ENABLED":
                    break                            # it ended just before the newer target came; or a fault: below
                self._cancelled(rep, published, n)
                return False
            # A bridge that stops streaming (FAULT, ESTOP) no longer steps its reference: path_progress would keep
            # the last sample, and this loop would wait until the next target (then report the path cancelled).
            if _state_name(self.bridge) != "ENABLED":
                break
            k = self.bridge.path_progress(path_id)
            if k is None:                            # finished, or stopped (by disable, estop, a newer target)
                break
            cycle = self.bridge.reference()
            if cycle is not None and cycle.reference.path_id == path_id:
                pace.observe(cycle.reference.path_sample, cycle.stamp_s)
            while published < n and point_sample[published] <= k:
                self._published(q[published])
                published += 1
        # Stopped, not finished (path_progress is None for both): cancel() (disable, estop) or a newer target came
        # after the last wait, and the bridge stopped the path while it still reads ENABLED (a disable waits for
        # standstill first). A bridge that says which (path_finished) decides; else the cancel flag does.
        done = finished is not None and finished(path_id)   # streamed to its end, whatever came after
        stopped = not done if finished is not None else self._cancel.is_set()
        if stopped and _state_name(self.bridge) == "ENABLED":
            self._cancelled(rep, published, n)
            return False
        state = _state_name(self.bridge)
        if state != "ENABLED" and not done:
            self._refuse(rep, ReportStatus.BRIDGE_REFUSED, published,
                         f"{_what(rep)} stopped at point {published} of {n}: bridge {state}"
                         + (f" ({self.bridge.last_fault})" if getattr(self.bridge, "last_fault", None) else ""))
            return False
        while published < n:                         # the last samples: at the end, at rest
            self._published(q[published])
            published += 1
        rep.stream_stretch = pace.stretch_text(self._late_cycles())
        return True

    def _late_cycles(self) -> int:
        return int(self.bridge.stats.get("late_cycles", 0))

    def _published(self, q: np.ndarray) -> None:
        self.stats["commands"] += 1
        self._last_target = np.array(q, dtype=float)
        self.on_command(np.array(q, dtype=float))

    def _cancelled(self, rep: Report, at: int, n: int) -> None:
        try:
            self.bridge.stop_motion()                # controlled; a newer target continues from the stop
        except Exception:  # noqa: BLE001 - not streaming (disabled, estop, closed): nothing to stop
            pass
        self.stats["paths_cancelled" if rep.kind == "path" else "joint_trajectories_cancelled"] += 1
        rep.ok, rep.status = False, ReportStatus.CANCELLED
        with self._lock:
            why = self._cancel_why
        by = (f"by {why}" if why is not None else "(newer target, stop, disable, estop or shutdown)")
        rep.message = f"{_what(rep)} cancelled {by} after {at} of its {points_text(n)}; a controlled stop"
        self.on_report(rep)

    def _stream_one_point(self, rep: Report, q: np.ndarray) -> None:
        err = self._command(q)
        if err is not None:
            rep.ok, rep.status, rep.failed_index = False, ReportStatus.BRIDGE_REFUSED, 0
            rep.message = f"path stopped at point 0 of 1: {err}"
            self.stats["rejected"] += 1
        else:
            self.on_trajectory(q[None, :], np.zeros(1))
            rep.message = "path of 1 point: moving to it"
        self.on_report(rep)

    def _do_joint_trajectory(self, job: _Job) -> None:
        sampled, q = job.sampled, job.q[job.first_point:]
        n = len(q)
        rep = Report("joint_trajectory", True, ReportStatus.OK, "", n_points=n, retime_factor=sampled.retime_factor)
        try:
            if self._refused_if_stale(rep, n, job):  # early (before its start stamp); _follow looks again
                return
            delay = 0.0 if job.start_at_s is None else job.start_at_s - self.clock()
            if delay > 0 and self._cancel.wait(delay) or self._cancel.is_set():
                self._cancelled(rep, 0, n)
                return
            if job.start_tolerance_rad is not None or job.retime is not None:
                # whatever moves stops first: the trajectory starts from where the arm then holds
                here = self._held_reference()
                if here is None or self._cancel.is_set():
                    self._cancelled(rep, 0, n)
                    return
                off = np.abs(here - job.q[0]) if here is not False else np.zeros(7)
                tolerance = job.start_tolerance_rad
                if job.first_point == 0 and tolerance is not None and np.max(off) > tolerance:
                    j = int(np.argmax(off))
                    self._refuse(rep, ReportStatus.INVALID_INPUT, 0,
                                 f"joint trajectory of {points_text(n)} not streamed: when it started the arm held "
                                 f"joint {j + 1} {off[j]:.6g} rad from its first point (t = 0), beyond the start "
                                 f"tolerance ({tolerance:g} rad): the arm moved since it arrived; start it later "
                                 "than t = 0 to be joined from where the arm is")
                    return
                if job.first_point == 1 and job.retime is not None and np.max(off) > AT_PATH_START_RAD:
                    q_all = job.q.copy()
                    q_all[0] = here
                    try:
                        sampled = job.retime(q_all)
                    except ValueError as exc:
                        self._refuse(rep, ReportStatus.INVALID_INPUT, 0, f"joint trajectory of {points_text(n)} "
                                     f"not streamed: timed again from where the arm holds at its start, {exc}")
                        return
                    job.q, rep.retime_factor = q_all, sampled.retime_factor
                    if self._cancel.is_set():
                        self._cancelled(rep, 0, n)
                        return
            self.on_trajectory(job.q, sampled.point_time_s)
            path_id = self._follow(rep, sampled, n, job)
            if path_id is None:
                return
            if job.on_start is not None:
                job.on_start(path_id)
            rep.message = (f"joint trajectory of {points_text(n)} timed ({_kept(rep)}); streaming for "
                           f"{sampled.duration_s:.3f} s after the move to its first point")
            self.on_report(rep)
            if self._watch_path(rep, path_id, q, sampled.point_sample()[job.first_point:]):
                rep.message = f"joint trajectory of {points_text(n)} streamed ({_kept(rep)}){rep.stream_stretch}"
                self.on_report(rep)
        except Exception as exc:
            rep.ok, rep.status, rep.message = False, ReportStatus.INTERNAL_ERROR, f"{type(exc).__name__}: {exc}"
            raise
        finally:
            if job.on_done is not None:
                job.on_done(rep)

    def _held_reference(self) -> np.ndarray | None | bool:
        """Bring whatever moves to a controlled stop (a preempted trajectory's stop, a pose move) and return the
        reference position where it holds; None if a newer target or a stop came meanwhile; False where the bridge
        cannot say (not streaming, or one without wait_motion_done: follow() decides then)."""
        stop, at_rest = getattr(self.bridge, "stop_motion", None), getattr(self.bridge, "wait_motion_done", None)
        if stop is None or at_rest is None:
            return False
        try:
            stop()
        except Exception:  # noqa: BLE001 - not streaming: _follow refuses and reports it
            return False
        period = float(self.bridge.period_s)
        while not at_rest(timeout_s=period):
            if self._cancel.is_set():
                return None
            if _state_name(self.bridge) != "ENABLED":
                return False
        cycle = self.bridge.reference()
        if cycle is None:
            return False
        return np.asarray(cycle.reference.position_rad, dtype=float)


def _state_name(bridge: object) -> str:
    state = bridge.state
    return getattr(state, "name", str(state))


def _what(rep: Report) -> str:
    return rep.kind.replace("_", " ")


def _paced(job: _Job, nested: bool = False) -> str:
    """What a path's 'stamps' were where its poses had none (the node spaced them at path_rate_hz); nested: for
    the inside of a parenthesis."""
    if job.paced_hz is None:
        return ""
    what = f"its poses have no stamps: spaced at path_rate_hz, {job.paced_hz:g} Hz"
    return f"; {what}" if nested else f" ({what})"


def _slower(job: _Job) -> str:
    return "stamp the path slower" if job.paced_hz is None else "lower path_rate_hz or stamp the path"


def _kept(rep: Report) -> str:
    if not rep.retime_factor or rep.retime_factor <= 1.0 + 1e-9:
        return "its stamps kept"
    return f"retimed {rep.retime_factor:.3f}x slower than its stamps"


def _drop(job: _Job | None, why: str) -> None:
    """A job that never ran: tell whoever waits for it."""
    if job is not None and job.on_done is not None:
        job.on_done(Report(job.kind, False, ReportStatus.CANCELLED, f"{job.kind.replace('_', ' ')} {why}"))
