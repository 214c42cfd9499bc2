"""Joint trajectories in (trajectory_msgs/JointTrajectory, FollowJointTrajectory goals): checks, name mapping,
tolerances and the points to time. No rclpy here; messages are read by their fields.

A trajectory is refused with a TrajectoryRejected naming the problem and carrying the FollowJointTrajectory
error code that fits it (INVALID_JOINTS, INVALID_GOAL, OLD_HEADER_TIMESTAMP), so that the topic and the action
refuse the same things with the same words.

Timing and interpolation are the motion layer's (motion.time_path, as for a target_path): the C2 spline through
the points (a joint it would swing past a limit: the shape-preserving cubic), from rest to rest, its stamps kept
when the joints' velocity and acceleration limits allow them.
As joint_trajectory_controller does, a first point later than t = 0 is reached from where the arm is (that
position becomes the point at t = 0: the reference when it arrives, for its check and timing; where the arm holds
when it starts, for its execution, trajectory_executor.MotionExecutor.start), and a first point at t = 0 must be
where the arm is (within start_tolerance_rad). Velocities in the message are checked against the limits; the
spline sets its own.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from .parameters import ParameterError

INVALID_GOAL = "INVALID_GOAL"
INVALID_JOINTS = "INVALID_JOINTS"
OLD_HEADER_TIMESTAMP = "OLD_HEADER_TIMESTAMP"
PATH_TOLERANCE_VIOLATED = "PATH_TOLERANCE_VIOLATED"
GOAL_TOLERANCE_VIOLATED = "GOAL_TOLERANCE_VIOLATED"
#: A tolerance of this value in a goal means "no limit for this joint" (control_msgs/JointTolerance).
NO_LIMIT = -1.0


class TrajectoryRejected(ValueError):
    """A trajectory the node refuses; `code` is the FollowJointTrajectory result code name that fits."""

    def __init__(self, code: str, message: str) -> None:
        super().__init__(message)
        self.code = code


@dataclass(frozen=True)
class TrajectoryOptions:
    """The `trajectory.*` node parameters (defaults and meaning in parameters.PARAMETERS)."""

    action_name: str
    path_tolerance_rad: float
    goal_tolerance_rad: float
    stopped_velocity_tolerance_rad_s: float
    goal_time_tolerance_s: float
    start_tolerance_rad: float
    feedback_rate_hz: float

    #: feedback and tolerance checks at no less than this (the issue: >= 10 Hz)
    MIN_FEEDBACK_RATE_HZ = 10.0

    @classmethod
    def from_values(cls, values: dict[str, Any]) -> TrajectoryOptions:
        """From the parameter values; raises ParameterError naming the parameter."""
        def positive(name: str) -> float:
            v = values[name]
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
                raise ParameterError(f"parameter '{name}' must be a finite number > 0, got {v!r}")
            return float(v)

        name = values["trajectory.action_name"]
        if not isinstance(name, str) or not name.strip() or any(c.isspace() for c in name.strip()):
            raise ParameterError(f"parameter 'trajectory.action_name' must be a ROS name (no spaces), got {name!r}")
        rate = positive("trajectory.feedback_rate_hz")
        if rate < cls.MIN_FEEDBACK_RATE_HZ:
            raise ParameterError(f"parameter 'trajectory.feedback_rate_hz' must be >= {cls.MIN_FEEDBACK_RATE_HZ} Hz, "
                                 f"got {rate}")
        return cls(action_name=name.strip(), path_tolerance_rad=positive("trajectory.path_tolerance_rad"),
                   goal_tolerance_rad=positive("trajectory.goal_tolerance_rad"),
                   stopped_velocity_tolerance_rad_s=positive("trajectory.stopped_velocity_tolerance_rad_s"),
                   goal_time_tolerance_s=positive("trajectory.goal_time_tolerance_s"),
                   start_tolerance_rad=positive("trajectory.start_tolerance_rad"), feedback_rate_hz=rate)


# Reading a JointTrajectory ------------------------------------------------------------------------------
@dataclass(frozen=True)
class JointTrajectoryInput:
    """A checked trajectory in the arm's joint order (joints 1..7)."""

    q_rad: np.ndarray                 # (N, 7)
    v_rad_s: np.ndarray | None        # (N, 7), or None when the message gave no velocities
    time_from_start_s: np.ndarray     # (N,), strictly increasing, >= 0
    stamp_ns: int                     # header stamp; 0 = start on receipt

    @property
    def duration_s(self) -> float:
        return float(self.time_from_start_s[-1])


def _duration_s(d) -> float:
    return int(d.sec) + 1e-9 * int(d.nanosec)


def map_joint_names(names, joint_names) -> np.ndarray:
    """Index into the message's joint order for each of our joints; TrajectoryRejected(INVALID_JOINTS) when a
    name is unknown, repeated, or one of ours is missing."""
    names = [str(n) for n in names]
    ours = list(joint_names)
    repeated = sorted({n for n in names if names.count(n) > 1})
    unknown = [n for n in names if n not in ours]
    missing = [n for n in ours if n not in names]
    if repeated or unknown or missing:
        parts = []
        if unknown:
            parts.append(f"unknown joint(s) {unknown}")
        if repeated:
            parts.append(f"joint(s) named twice {repeated}")
        if missing:
            parts.append(f"missing joint(s) {missing}")
        raise TrajectoryRejected(INVALID_JOINTS, f"{'; '.join(parts)}: this arm's joints are {ours}, and a "
                                                 "trajectory must name each of them once")
    return np.array([names.index(n) for n in ours])


def _fmt_deg(x_rad: float) -> str:
    return f"{x_rad:.6g} rad ({math.degrees(x_rad):.3f} deg)"


def trajectory_from_msg(msg, joint_names, lower_rad, upper_rad, v_max_rad_s) -> JointTrajectoryInput:
    """Check a trajectory_msgs/JointTrajectory and return it in our joint order. Raises TrajectoryRejected."""
    order = map_joint_names(msg.joint_names, joint_names)
    n_names = len(order)
    points = list(msg.points)
    if not points:
        raise TrajectoryRejected(INVALID_GOAL, "trajectory has no points")
    q = np.empty((len(points), n_names))
    t = np.empty(len(points))
    with_v = [len(p.velocities) > 0 for p in points]
    if any(with_v) and not all(with_v):
        raise TrajectoryRejected(INVALID_GOAL, f"point {with_v.index(False)} has no velocities while point "
                                               f"{with_v.index(True)} has: give them for every point or none")
    v = np.empty((len(points), n_names)) if all(with_v) else None
    for i, p in enumerate(points):
        for field, values in (("positions", p.positions), ("velocities", p.velocities),
                              ("accelerations", p.accelerations)):
            if len(values) not in ((n_names,) if field == "positions" else (0, n_names)):
                raise TrajectoryRejected(INVALID_GOAL, f"point {i}: {len(values)} {field} for {n_names} joints")
        if len(p.effort):
            raise TrajectoryRejected(INVALID_GOAL, f"point {i}: effort is not supported (the arm is position "
                                                   "controlled); leave it empty")
        if len(p.accelerations) and not np.all(np.isfinite(np.asarray(p.accelerations, dtype=float))):
            # not used (the timing is ours), but a planner that sends NaN has failed: refuse rather than guess
            raise TrajectoryRejected(INVALID_GOAL, f"point {i}: accelerations not finite")
        q[i] = np.asarray(p.positions, dtype=float)[order]
        if v is not None:
            v[i] = np.asarray(p.velocities, dtype=float)[order]
        t[i] = _duration_s(p.time_from_start)
    for what, arr in (("positions", q), ("velocities", v), ("time_from_start", t)):
        if arr is not None and not np.all(np.isfinite(arr)):
            i = int(np.argwhere(~np.isfinite(arr))[0][0])
            raise TrajectoryRejected(INVALID_GOAL, f"point {i}: {what} not finite")
    if t[0] < 0:
        raise TrajectoryRejected(INVALID_GOAL, f"point 0: time_from_start {t[0]} s is negative")
    bad = np.nonzero(np.diff(t) <= 0)[0]
    if bad.size:
        k = int(bad[0]) + 1
        raise TrajectoryRejected(INVALID_GOAL, f"times must increase: point {k} (time_from_start {t[k]:.9g} s) "
                                               f"is not after point {k - 1} ({t[k - 1]:.9g} s)")
    names = list(joint_names)
    lower, upper = np.asarray(lower_rad, dtype=float), np.asarray(upper_rad, dtype=float)
    out = (q < lower) | (q > upper)
    if out.any():
        i, j = (int(x) for x in np.argwhere(out)[0])
        raise TrajectoryRejected(INVALID_GOAL, f"point {i}: joint {names[j]} at {_fmt_deg(q[i, j])} is outside its "
                                               f"limits [{_fmt_deg(lower[j])}, {_fmt_deg(upper[j])}]")
    vmax = np.asarray(v_max_rad_s, dtype=float)
    if v is not None and np.any(np.abs(v) > vmax * (1 + 1e-9)):
        i, j = (int(x) for x in np.argwhere(np.abs(v) > vmax * (1 + 1e-9))[0])
        raise TrajectoryRejected(INVALID_GOAL, f"point {i}: joint {names[j]} velocity {v[i, j]:.6g} rad/s exceeds "
                                               f"its limit {vmax[j]:.6g} rad/s")
    return JointTrajectoryInput(q, v, t, int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec))


# Tolerances ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Tolerances:
    """Per joint (7,), inf where a joint is not checked."""

    path_position_rad: np.ndarray
    path_velocity_rad_s: np.ndarray
    goal_position_rad: np.ndarray
    goal_velocity_rad_s: np.ndarray
    goal_time_s: float
    #: joints whose goal asked for an acceleration tolerance, which is not checked (no measured acceleration)
    acceleration_ignored: tuple[str, ...] = ()


def _tolerance_values(items, joint_names, what: str, position: np.ndarray, velocity: np.ndarray,
                      ignored: list[str]) -> None:
    names = list(joint_names)
    for tol in items:
        if tol.name not in names:
            raise TrajectoryRejected(INVALID_JOINTS, f"{what} names unknown joint {tol.name!r}; this arm's joints "
                                                     f"are {names}")
        j = names.index(tol.name)
        for field, arr in (("position", position), ("velocity", velocity), ("acceleration", None)):
            value = float(getattr(tol, field))
            if value == 0.0:
                continue                                  # not given: the default stays
            if not (value > 0 or value == NO_LIMIT) or not math.isfinite(value):
                raise TrajectoryRejected(INVALID_GOAL, f"{what} of joint {tol.name}: {field} {value} is neither > 0, "
                                                       "0 (default) nor -1 (no limit)")
            if arr is None:
                ignored.append(tol.name)
            else:
                arr[j] = math.inf if value == NO_LIMIT else value


def tolerances_from_goal(goal, joint_names, options: TrajectoryOptions) -> Tolerances:
    """The goal's path_tolerance, goal_tolerance and goal_time_tolerance over the parameters' defaults.
    Raises TrajectoryRejected (unknown joint: INVALID_JOINTS; a negative value other than -1: INVALID_GOAL)."""
    n = len(joint_names)
    path_p, path_v = np.full(n, options.path_tolerance_rad), np.full(n, math.inf)
    goal_p, goal_v = np.full(n, options.goal_tolerance_rad), np.full(n, options.stopped_velocity_tolerance_rad_s)
    ignored: list[str] = []
    _tolerance_values(goal.path_tolerance, joint_names, "path_tolerance", path_p, path_v, ignored)
    _tolerance_values(goal.goal_tolerance, joint_names, "goal_tolerance", goal_p, goal_v, ignored)
    goal_time = _duration_s(goal.goal_time_tolerance)
    if goal_time < 0 or not math.isfinite(goal_time):
        raise TrajectoryRejected(INVALID_GOAL, f"goal_time_tolerance {goal_time} s is negative")
    return Tolerances(path_p, path_v, goal_p, goal_v, goal_time if goal_time > 0 else options.goal_time_tolerance_s,
                      tuple(dict.fromkeys(ignored)))


def path_violation(tol: Tolerances, joint_names, desired_q, desired_v, actual_q, actual_v, t_s: float) -> str | None:
    """A message naming the joint furthest outside its path tolerance at time t_s, or None."""
    for what, unit, desired, actual, limit in (("position", "rad", desired_q, actual_q, tol.path_position_rad),
                                               ("velocity", "rad/s", desired_v, actual_v, tol.path_velocity_rad_s)):
        err = np.abs(actual - desired)
        if np.any(err > limit):
            j = int(np.argmax(err / limit))
            return (f"joint {joint_names[j]} {what} error {err[j]:.6g} {unit} exceeds the path tolerance "
                    f"{limit[j]:.6g} {unit} at t = {t_s:.3f} s (desired {desired[j]:.6g}, actual {actual[j]:.6g})")
    return None


def goal_violation(tol: Tolerances, joint_names, final_q, actual_q, actual_v) -> str | None:
    """A message naming the joint furthest outside its goal tolerance, or None when all are within."""
    for what, unit, err, limit in (("position", "rad", np.abs(actual_q - final_q), tol.goal_position_rad),
                                   ("velocity", "rad/s", np.abs(actual_v), tol.goal_velocity_rad_s)):
        if np.any(err > limit):
            j = int(np.argmax(err / limit))
            return (f"joint {joint_names[j]} {what} error {err[j]:.6g} {unit} exceeds the goal tolerance "
                    f"{limit[j]:.6g} {unit}")
    return None


# The points to time ------------------------------------------------------------------------------------
@dataclass(frozen=True)
class TrajectoryPoints:
    """What motion.time_path times: the trajectory's points from t = 0, where the arm is (N, 7) and (N,)."""

    q_rad: np.ndarray
    time_s: np.ndarray
    stamp_ns: int                 # header stamp (0: start on receipt)
    prepended_start: bool         # the arm's position was added as the point at t = 0

    @property
    def final_q_rad(self) -> np.ndarray:
        return self.q_rad[-1]

    @property
    def duration_s(self) -> float:
        """As stamped (the motion layer may retime it slower)."""
        return float(self.time_s[-1])


def points_to_time(traj: JointTrajectoryInput, q_measured_rad, q_reference_rad, start_tolerance_rad: float,
                   joint_names) -> TrajectoryPoints:
    """The points of a checked trajectory from where the arm is: q_measured_rad (what the joints report, for
    the start tolerance) and q_reference_rad (where the stream is, the point a later first point is reached
    from; None: the measured position). Raises TrajectoryRejected(INVALID_GOAL)."""
    names = list(joint_names)
    q, t = traj.q_rad, traj.time_from_start_s
    here = None if q_measured_rad is None else np.asarray(q_measured_rad, dtype=float)
    if here is None or here.shape != (len(names),) or not np.all(np.isfinite(here)):
        raise TrajectoryRejected(INVALID_GOAL, "the arm's position is not known yet (no feedback from every joint)")
    if t[0] > 0:
        start = here if q_reference_rad is None else np.asarray(q_reference_rad, dtype=float)
        return TrajectoryPoints(np.vstack([start, q]), np.concatenate([[0.0], t]), traj.stamp_ns, True)
    off = np.abs(q[0] - here)
    if np.any(off > start_tolerance_rad):
        j = int(np.argmax(off))
        raise TrajectoryRejected(INVALID_GOAL, f"the trajectory starts at t = 0 with joint {names[j]} at "
                                               f"{q[0, j]:.6g} rad, but it is at {here[j]:.6g} rad "
                                               f"({off[j]:.6g} rad away, start tolerance {start_tolerance_rad:g}"
                                               " rad); start at the current position or later than t = 0")
    return TrajectoryPoints(q.copy(), t.copy(), traj.stamp_ns, False)


#: A trajectory that streamed more than this factor slower than it was timed says so in its result.
STREAM_STRETCH_REPORTED = 1.05


class StreamPace:
    """How long the stream took for the path samples it was seen passing, by the bridge's cycle stamps.

    The bridge sends one sample per cycle, so each step on the wire stays within v_max and a_max; a stream loop
    that runs late (a busy process, the simulator in it) therefore stretches the trajectory: it never runs
    faster than timed, but may run slower, and a result that says "done" must then say by how much."""

    def __init__(self, dt_s: float, late_cycles_at_start: int) -> None:
        self.dt_s = float(dt_s)
        self._late_at_start = int(late_cycles_at_start)
        self._first: tuple[int, float] | None = None
        self._last: tuple[int, float] | None = None

    def observe(self, path_sample: int | None, cycle_stamp_s: float) -> None:
        """A cycle of this trajectory's path (its sample index and stamp); approach cycles (None) are ignored."""
        if path_sample is None:
            return
        if self._first is None:
            self._first = (int(path_sample), float(cycle_stamp_s))
        self._last = (int(path_sample), float(cycle_stamp_s))

    def timed_and_streamed_s(self) -> tuple[float, float] | None:
        """(seconds of samples passed, seconds the stream took for them), None before two samples were seen."""
        if self._first is None or self._last[0] <= self._first[0]:
            return None
        return (self._last[0] - self._first[0]) * self.dt_s, self._last[1] - self._first[1]

    def stretch_text(self, late_cycles_now: int) -> str:
        """'' when the stream kept its time (within STREAM_STRETCH_REPORTED and one period), else what the result
        must add."""
        spans = self.timed_and_streamed_s()
        if spans is None:
            return ""
        timed_s, streamed_s = spans
        # A cycle up to a period late is caught up at once (no time lost), so its stamp may be one period late.
        if streamed_s <= STREAM_STRETCH_REPORTED * timed_s + self.dt_s:
            return ""
        late = int(late_cycles_now) - self._late_at_start
        return (f"; it took {streamed_s / timed_s:.2f}x its timed duration to stream ({streamed_s:.3f} s for "
                f"{timed_s:.3f} s of samples: the stream loop fell more than a cycle behind {late} times while it "
                "ran, and the bridge sends one sample per cycle)")
