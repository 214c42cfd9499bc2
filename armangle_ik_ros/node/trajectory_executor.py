"""The one interface between joint-trajectory handling (topic and action) and what moves the arm.

    execution = executor.start(plan, start_at_s)    # plan: joint_trajectory.StreamPlan
    execution.started.wait(); execution.t0_s        # when the trajectory's t = 0 is (executor.clock)
    execution.stop()                                # controlled stop; execution.done / .report tell the end

WorkerExecutor streams the plan's samples through the node's MotionWorker (path_runner.py), which keeps the
node's one-target-at-a-time rule: a newer pose, path or trajectory, disable, estop or shutdown ends it. Its
stop holds the last set-point sent (the bridge ramps to it, one sample period ahead at most). When the motion
layer (issue "Motion generation") is in the node, an executor for it replaces this class, and the stop becomes
its jerk-limited controlled stop; the topic and action code stay as they are.
"""
from __future__ import annotations

import threading
import time
from collections.abc import Callable

import numpy as np

from .joint_trajectory import StreamPlan
from .report import Report


class Execution:
    """One trajectory being executed."""

    def __init__(self) -> None:
        self.started = threading.Event()
        self.t0_s: float | None = None            # clock time of the trajectory's t = 0
        self.done = threading.Event()
        self.report: Report | None = None         # how it ended (ok: every set-point was sent)
        self._stop: Callable[[], None] = lambda: None

    def stop(self) -> None:
        """Stop sending set-points (controlled stop); done is set when the executor has stopped."""
        self._stop()

    def _on_start(self, t0_s: float) -> None:
        self.t0_s = t0_s
        self.started.set()

    def _on_done(self, report: Report) -> None:
        self.report = report
        self.done.set()


class WorkerExecutor:
    """Executes a StreamPlan through MotionWorker.submit_joints, sampled every sample_period_s."""

    def __init__(self, worker, bridge, sample_period_s: float) -> None:
        self.worker = worker
        self.bridge = bridge
        self.sample_period_s = float(sample_period_s)

    @property
    def clock(self) -> Callable[[], float]:
        return getattr(self.worker, "clock", time.monotonic)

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

    def current_position(self) -> np.ndarray | None:
        m = self.measured()
        return None if m is None else m[0]

    def start(self, plan: StreamPlan, start_at_s: float | None = None) -> Execution:
        execution = Execution()
        token = self.worker.submit_joints(plan.sample_q_rad, plan.sample_t_s, on_done=execution._on_done,
                                          on_start=execution._on_start, start_at_s=start_at_s)
        execution._stop = lambda: self.worker.stop_job(token)
        return execution
