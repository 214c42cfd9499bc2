"""The one interface between joint-trajectory handling (topic and action) and the motion layer.

    timed = executor.time(points)                  # motion.time_path, in the solver process; TrajectoryRejected
    execution = executor.start(timed, start_at_s)  # the bridge follows it (bridge.follow), through the worker
    execution.started.wait(); execution.path_id
    executor.reference()                           # the motion layer's reference of the latest stream cycle
    execution.stop()                               # controlled stop (bridge.stop_motion), within a_max and j_max
    execution.done, .report, .end_s                # how it ended (report.stream_stretch: the worker's StreamPace);
                                                   # when the stream passed its last sample

Timing is the path timing of a target_path (motion.time_path: the stamps kept when the velocity and acceleration
limits allow them, else retimed slower with a warning giving the factor, or refused with path_timing 'reject').
It runs in the worker's solver process: TOPP-RA is Python-heavy and would take the GIL from the CAN bridge's
stream thread. Execution goes through the node's MotionWorker (path_runner.py), which keeps the node's
one-target-at-a-time rule: a newer pose, path or trajectory, disable, estop or shutdown ends it with a
controlled stop.
"""
from __future__ import annotations

import dataclasses
import threading
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ..motion import Reference, SampledPath
from . import joint_trajectory as jt
from .report import Report


@dataclass(frozen=True)
class TimedTrajectory:
    """A trajectory's points and the motion layer's samples of them (one per stream cycle)."""

    points: jt.TrajectoryPoints
    sampled: SampledPath
    timing: str                     # "stamps kept", or how it was retimed
    bridge_epoch: tuple | None = None   # the worker's bridge_epoch() when the timing began (see MotionWorker._stale)
    received_s: float | None = None     # and its clock then
    start_tolerance_rad: float | None = None    # a first point at t = 0: how far from it the arm may start

    @property
    def duration_s(self) -> float:
        """As it will run (the stamped duration times the retime factor)."""
        return self.sampled.duration_s

    @property
    def retime_factor(self) -> float:
        return self.sampled.retime_factor

    @property
    def final_q_rad(self) -> np.ndarray:
        return self.points.final_q_rad


class Execution:
    """One trajectory being executed."""

    def __init__(self, clock: Callable[[], float]) -> None:
        self._clock = clock
        self.started = threading.Event()
        self.path_id: int | None = None           # the bridge's id for it (in each cycle's Reference)
        self.done = threading.Event()
        self.report: Report | None = None         # how it ended (ok: streamed to its last sample)
        self.end_s: float | None = None           # clock time the stream was seen past its last sample
        #: what runs: the TimedTrajectory started, or it timed again from where the arm held at its start
        self.timed: TimedTrajectory | None = None
        self._stop: Callable[[], None] = lambda: None

    def stop(self) -> None:
        """Controlled stop; done is set once the executor has stopped (or if it had ended)."""
        self._stop()

    def _on_start(self, path_id: int) -> None:
        self.path_id = path_id
        self.started.set()

    def _on_done(self, report: Report) -> None:
        self.report = report                      # first: a reader that sees end_s finds the report
        if report.ok:
            self.end_s = self._clock()
        self.done.set()


class MotionExecutor:
    """Times trajectories with the worker's solver process and runs them through its slot."""

    def __init__(self, worker, bridge) -> None:
        self.worker = worker
        self.bridge = bridge

    @property
    def clock(self) -> Callable[[], float]:
        return self.worker.clock

    @property
    def period_s(self) -> float:
        return float(self.bridge.period_s)

    def measured(self) -> tuple[np.ndarray, np.ndarray] | None:
        """Measured (position_rad, velocity_rad_s), each (7,), or None until every joint has reported."""
        try:
            m = self.bridge.measured()
        except Exception:  # noqa: BLE001 - no feedback yet, or the bridge is closing
            return None
        q, v = np.asarray(m.position_rad, dtype=float), np.asarray(m.velocity_rad_s, dtype=float)
        if q.shape != (7,) or not (np.all(np.isfinite(q)) and np.all(np.isfinite(v))):
            return None
        return q, v

    def reference(self) -> Reference | None:
        """The motion layer's reference of the latest stream cycle (None before the first set-point)."""
        cycle = self.bridge.reference()
        return None if cycle is None else cycle.reference

    def time(self, traj: jt.JointTrajectoryInput, start_tolerance_rad: float, joint_names) -> TimedTrajectory:
        """The points from where the arm is (jt.points_to_time), timed by the motion layer. Raises
        TrajectoryRejected (INVALID_GOAL: start too far, too fast with path_timing 'reject', a sample outside the
        joint limits)."""
        # before the timing, which can wait minutes for the solver's warm-up
        received_s, epoch = self.worker.clock(), self.worker.bridge_epoch()
        measured = self.measured()
        ref = self.reference()
        points = jt.points_to_time(traj, None if measured is None else measured[0],
                                   None if ref is None else ref.position_rad, start_tolerance_rad, joint_names)
        if len(points.q_rad) == 1:          # one point at t = 0, where the arm is: the approach moves there
            q = np.repeat(points.q_rad, 2, axis=0)
            zero = np.zeros_like(q)
            held = SampledPath(self.period_s, q, zero, zero.copy(), np.zeros(1), 0.0, stamps_kept=True, timing="stamps")
            return TimedTrajectory(points, held, "one point, where the arm is", epoch, received_s, start_tolerance_rad)
        res = self.worker.time_path(points.q_rad, points.time_s)
        if not res["ok"]:
            raise jt.TrajectoryRejected(jt.INVALID_GOAL, f"cannot time the trajectory: {res['message']}")
        return TimedTrajectory(points, res["path"], res["message"], epoch, received_s, start_tolerance_rad)

    def start(self, timed: TimedTrajectory, start_at_s: float | None = None) -> Execution:
        """Follow `timed` (not before start_at_s). The worker first stops whatever moves. Its point at t = 0 where
        the arm was when it arrived (a first point later than t = 0) becomes where the arm then holds: if that is
        elsewhere, it is timed again from there (execution.timed then says so). A first point given at t = 0 must
        still be within the start tolerance of where the arm holds (it may have moved since the goal arrived), or
        the trajectory is refused; within it, the approach from rest moves there."""
        execution = Execution(self.clock)
        execution.timed = timed

        def retime(q_rad: np.ndarray) -> SampledPath:
            res = self.worker.time_path(q_rad, timed.points.time_s)
            if not res["ok"]:
                raise ValueError(f"cannot time the trajectory: {res['message']}")
            execution.timed = dataclasses.replace(timed, points=dataclasses.replace(timed.points, q_rad=q_rad),
                                                  sampled=res["path"], timing=res["message"])
            return res["path"]

        token = self.worker.submit_joint_trajectory(timed.points.q_rad, timed.sampled, on_done=execution._on_done,
                                                    on_start=execution._on_start, start_at_s=start_at_s,
                                                    first_point=1 if timed.points.prepended_start else 0,
                                                    bridge_epoch=timed.bridge_epoch, received_s=timed.received_s,
                                                    retime=retime if timed.points.prepended_start else None,
                                                    start_tolerance_rad=None if timed.points.prepended_start
                                                    else timed.start_tolerance_rad)
        execution._stop = lambda: self.worker.stop_job(token)
        return execution
