"""Joint trajectories in (trajectory_msgs/JointTrajectory, FollowJointTrajectory goals): checks, name mapping,
tolerances, timing and the samples to stream. No rclpy here; messages are read by their fields.

A trajectory is refused with a TrajectoryRejected naming the problem and carrying the FollowJointTrajectory
error code that fits it (INVALID_JOINTS, INVALID_GOAL, OLD_HEADER_TIMESTAMP), so that the topic and the action
refuse the same things with the same words.

Timing and interpolation follow joint_trajectory_controller's conventions: positions only are joined linearly,
positions and velocities by cubic Hermite segments; a first point later than t = 0 is reached from where the
arm is; a first point at t = 0 must be where the arm is (within start_tolerance_rad).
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
    stream_rate_hz: float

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
                   start_tolerance_rad=positive("trajectory.start_tolerance_rad"), feedback_rate_hz=rate,
                   stream_rate_hz=positive("trajectory.stream_rate_hz"))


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


# Timing and samples -------------------------------------------------------------------------------------
class TimedTrajectory:
    """The trajectory as a function of time from its start: linear between points given by position only,
    cubic Hermite where velocities are given; at rest at the last point after its time."""

    def __init__(self, t_s: np.ndarray, q_rad: np.ndarray, v_rad_s: np.ndarray | None) -> None:
        self.t_s = np.asarray(t_s, dtype=float)
        self.q_rad = np.asarray(q_rad, dtype=float)
        self.v_rad_s = None if v_rad_s is None else np.asarray(v_rad_s, dtype=float)

    @property
    def duration_s(self) -> float:
        return float(self.t_s[-1])

    def at(self, t_s) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Position, velocity and acceleration at times t_s (scalar or (K,)): each (7,) or (K, 7)."""
        t = np.atleast_1d(np.asarray(t_s, dtype=float))
        scalar = np.ndim(t_s) == 0
        if len(self.t_s) == 1:
            q = np.broadcast_to(self.q_rad[0], (len(t), self.q_rad.shape[1])).copy()
            v, a = np.zeros_like(q), np.zeros_like(q)
        else:
            tc = np.clip(t, self.t_s[0], self.t_s[-1])
            k = np.clip(np.searchsorted(self.t_s, tc, side="right") - 1, 0, len(self.t_s) - 2)
            h = (self.t_s[k + 1] - self.t_s[k])[:, None]
            s = ((tc - self.t_s[k])[:, None]) / h
            q0, q1 = self.q_rad[k], self.q_rad[k + 1]
            if self.v_rad_s is None:
                q = q0 + s * (q1 - q0)
                v = (q1 - q0) / h
                a = np.zeros_like(q)
            else:
                m0, m1 = self.v_rad_s[k] * h, self.v_rad_s[k + 1] * h
                # Cubic Hermite basis on s in [0, 1]; velocities scaled by the segment length h.
                q = ((2 * s**3 - 3 * s**2 + 1) * q0 + (s**3 - 2 * s**2 + s) * m0 + (-2 * s**3 + 3 * s**2) * q1
                     + (s**3 - s**2) * m1)
                v = ((6 * s**2 - 6 * s) * q0 + (3 * s**2 - 4 * s + 1) * m0 + (-6 * s**2 + 6 * s) * q1
                     + (3 * s**2 - 2 * s) * m1) / h
                a = ((12 * s - 6) * q0 + (6 * s - 4) * m0 + (-12 * s + 6) * q1 + (6 * s - 2) * m1) / h**2
            after = (t > self.t_s[-1])[:, None]
            v = np.where(after, 0.0, v)
            a = np.where(after | (t < self.t_s[0])[:, None], 0.0, a)
        if scalar:
            return q[0], v[0], a[0]
        return q, v, a


@dataclass(frozen=True)
class StreamPlan:
    """What to stream: samples every dt_s of the timed trajectory (the last one exactly at its end)."""

    trajectory: TimedTrajectory
    sample_t_s: np.ndarray        # (K,) from 0 to trajectory.duration_s
    sample_q_rad: np.ndarray      # (K, 7)
    stamp_ns: int                 # header stamp (0: start on receipt)
    prepended_start: bool         # True when the arm's position was added as the point at t = 0

    @property
    def duration_s(self) -> float:
        return self.trajectory.duration_s


def plan_stream(traj: JointTrajectoryInput, q_start_rad, dt_s: float, lower_rad, upper_rad, v_max_rad_s,
                start_tolerance_rad: float, joint_names) -> StreamPlan:
    """Time the trajectory from the arm's position q_start_rad and sample it every dt_s; checks the samples
    against the joint limits and v_max (the bridge would clamp a faster one; the motion layer will retime
    instead). Raises TrajectoryRejected(INVALID_GOAL)."""
    names = list(joint_names)
    q, v, t = traj.q_rad, traj.v_rad_s, traj.time_from_start_s
    q_start = None if q_start_rad is None else np.asarray(q_start_rad, dtype=float)
    prepended = False
    if t[0] > 0:
        if q_start is None or not np.all(np.isfinite(q_start)):
            raise TrajectoryRejected(INVALID_GOAL, "the arm's position is not known yet (no feedback): cannot reach "
                                                   "the first point")
        q = np.vstack([q_start, q])
        v = None if v is None else np.vstack([np.zeros(len(q_start)), v])
        t = np.concatenate([[0.0], t])
        prepended = True
    elif q_start is not None and np.all(np.isfinite(q_start)):
        off = np.abs(q[0] - q_start)
        if np.any(off > start_tolerance_rad):
            j = int(np.argmax(off))
            raise TrajectoryRejected(INVALID_GOAL, f"the trajectory starts at t = 0 with joint {names[j]} at "
                                                   f"{q[0, j]:.6g} rad, but it is at {q_start[j]:.6g} rad "
                                                   f"({off[j]:.6g} rad away, start tolerance {start_tolerance_rad:g}"
                                                   " rad); start at the current position or later than t = 0")
    timed = TimedTrajectory(t, q, v)
    n = int(math.ceil(timed.duration_s / dt_s - 1e-9))     # 0 for a single point at t = 0: one sample
    ts = np.minimum(np.arange(n + 1) * dt_s, timed.duration_s)
    qs = timed.at(ts)[0]
    qs[-1] = q[-1]
    lower, upper = np.asarray(lower_rad, dtype=float), np.asarray(upper_rad, dtype=float)
    out = (qs < lower - 1e-12) | (qs > upper + 1e-12)
    if out.any():
        k, j = (int(x) for x in np.argwhere(out)[0])
        raise TrajectoryRejected(INVALID_GOAL, f"between its points the trajectory leaves the limits of joint "
                                               f"{names[j]} ({_fmt_deg(qs[k, j])} at t = {ts[k]:.3f} s)")
    if len(ts) > 1:
        speed = np.abs(np.diff(qs, axis=0)) / np.diff(ts)[:, None]
        ratio = speed / np.asarray(v_max_rad_s, dtype=float)
        if np.max(ratio) > 1 + 1e-9:
            k, j = (int(x) for x in np.unravel_index(int(np.argmax(ratio)), ratio.shape))
            where = ("from the arm's position to the first point" if prepended and ts[k] < t[1]
                     else f"at t = {ts[k]:.3f} s")
            raise TrajectoryRejected(INVALID_GOAL, f"too fast: joint {names[j]} needs {speed[k, j]:.6g} rad/s "
                                                   f"{where}, its limit is {v_max_rad_s[j]:.6g} rad/s; slow the "
                                                   f"trajectory down by {np.max(ratio):.3f}x or more")
    return StreamPlan(timed, ts, qs, traj.stamp_ns, prepended)
