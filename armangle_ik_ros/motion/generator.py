"""MotionGenerator: one fresh joint reference per stream cycle, jerk-limited and time-synchronized.

Point-to-point moves and stops are Ruckig trajectories (ruckig, the online generator of MoveIt 2 and many
drivers), each computed once from the current reference state (position, velocity, acceleration) when the
target changes, so a new target mid-motion continues with position, velocity and acceleration continuous, and
all joints of a move arrive together (Ruckig's time synchronization, duration a whole number of cycles).
Timed paths (path_timing.SampledPath) are streamed sample by sample, after a Ruckig approach to their first
point when the arm is elsewhere or moving.

Pure: no rclpy, no can, no kinematics; not thread-safe (the CAN bridge calls it under its own lock).
"""
from __future__ import annotations

import enum
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from .limits import N_JOINTS, JointLimits, position_limits
from .path_timing import SampledPath, discrete_ratios

#: A path's first sample counts as "here" within this distance of the reference (rad): no approach move.
AT_PATH_START_RAD = 1e-9
#: A controlled stop's jerk, as multiples of j_max, tried in turn until the stop stays within the position and
#: velocity limits (see MotionGenerator.stop).
STOP_JERK_SCALES = (1.0, 4.0, 16.0)


class MotionError(ValueError):
    """A target or path the generator refuses (outside the limits, not finite, wrong period, not at rest at its
    ends, the generator released, ...). Nothing changed. retry_next_cycle: refused only from the current state
    (see move_to); the same target may fit a cycle later."""

    def __init__(self, message: str, retry_next_cycle: bool = False) -> None:
        super().__init__(message)
        self.retry_next_cycle = retry_next_cycle


class Mode(enum.Enum):
    HOLD = "HOLD"          # at rest at the reference position
    MOVE = "MOVE"          # point-to-point move to a target at rest
    APPROACH = "APPROACH"  # move to the first point of a path, which then streams
    PATH = "PATH"          # streaming a timed path
    STOP = "STOP"          # controlled stop: velocity and acceleration to zero within a_max (see stop())


@dataclass(frozen=True)
class Reference:
    """The reference of one cycle: where the joints are expected to be (for the wire and for supervision)."""

    position_rad: np.ndarray
    velocity_rad_s: np.ndarray
    acceleration_rad_s2: np.ndarray
    mode: Mode
    cycle: int                      # cycles since reset()
    path_id: int | None = None      # follow()'s return value while that path approaches or streams
    path_sample: int | None = None  # index into the path's samples (PATH only)


class MotionGenerator:
    """Per-cycle references for 7 joints within `limits`, inside [lower_rad, upper_rad], every dt_s."""

    def __init__(self, limits: JointLimits, dt_s: float, lower_rad: ArrayLike, upper_rad: ArrayLike) -> None:
        from ruckig import DurationDiscretization, InputParameter, Ruckig, RuckigError, Synchronization, Trajectory

        self.dt_s = float(dt_s)
        if not (self.dt_s > 0 and math.isfinite(self.dt_s)):
            raise ValueError(f"dt_s must be finite and > 0, got {dt_s}")
        self.limits = limits
        self.lower_rad, self.upper_rad = position_limits(np.asarray(lower_rad, dtype=float).reshape(N_JOINTS),
                                                         np.asarray(upper_rad, dtype=float).reshape(N_JOINTS))
        self._otg = Ruckig(N_JOINTS, self.dt_s)           # calculate() once per target; sampled per cycle
        self._inp = InputParameter(N_JOINTS)
        self._inp.max_velocity = limits.velocity_rad_s.tolist()
        self._inp.max_acceleration = limits.acceleration_rad_s2.tolist()
        self._inp.max_jerk = limits.jerk_rad_s3.tolist()
        self._inp.synchronization = Synchronization.Time
        self._inp.duration_discretization = DurationDiscretization.Discrete
        self._new_trajectory = lambda: Trajectory(N_JOINTS)
        self._ruckig_error = RuckigError
        self._traj = None
        self._goal: np.ndarray | None = None
        self._t_s = 0.0
        self._path: SampledPath | None = None
        self._path_k = 0
        self._path_id = 0
        #: The id of the last path streamed to its last sample (a stop or a newer target does not set it).
        self.last_finished_path_id: int | None = None
        self._cycle = 0
        self._mode = Mode.HOLD
        self._p = np.zeros(N_JOINTS)
        self._p_last = self._p                 # the reference of the cycle before (a move's first step changes it)
        self._v = np.zeros(N_JOINTS)
        self._a = np.zeros(N_JOINTS)
        self._stop_pending = False             # stop() found no brake that fits: tried again every cycle

    # State -----------------------------------------------------------------------------------------------
    @property
    def mode(self) -> Mode:
        return self._mode

    @property
    def at_rest(self) -> bool:
        """True when holding still (HOLD): the reference no longer moves."""
        return self._mode is Mode.HOLD

    def reference(self) -> Reference:
        return Reference(self._p.copy(), self._v.copy(), self._a.copy(), self._mode, self._cycle,
                         self._path_id if self._mode in (Mode.APPROACH, Mode.PATH) else None,
                         self._path_k if self._mode is Mode.PATH else None)

    def release(self) -> None:
        """Drop the Ruckig objects (the owner is closing): nanobind reports each Ruckig instance still alive at
        interpreter exit as a leak, ~30 lines at every node exit. The generator plans nothing after this:
        step() holds the last reference, stop() returns 0, move_to() and follow() raise MotionError."""
        self._otg = None
        self._inp = None
        self._traj = None
        self._mode = Mode.HOLD  # step() holds the last reference, plans nothing

    def reset(self, q_rad: ArrayLike) -> None:
        """Hold at rest at q_rad (e.g. the measured position at ENABLE); forgets any move or path. Raises
        MotionError (not 7 finite angles); nothing changes then. Not checked against the limits: the bridge's
        recovery mode enables where the arm stands, outside them."""
        q = np.asarray(q_rad, dtype=float)
        if q.shape != (N_JOINTS,):
            raise MotionError(f"reset position must be {N_JOINTS} joint angles (rad), got shape {q.shape}")
        if not np.all(np.isfinite(q)):
            raise MotionError(f"reset position must be finite, got {q.tolist()}")
        self._p, self._v, self._a = q.copy(), np.zeros(N_JOINTS), np.zeros(N_JOINTS)
        self._p_last = self._p
        self._traj, self._path, self._mode, self._cycle = None, None, Mode.HOLD, 0
        self._stop_pending = False

    # Commands ---------------------------------------------------------------------------------------------
    def move_to(self, q_rad: ArrayLike) -> float:
        """Move to q_rad and stop there, from the current state (latest target wins). Returns the duration (s).
        Raises MotionError (not 7 finite angles, outside the limits, the move would swing outside them, or
        released); nothing changes then. From a timed path's sample (not jerk-limited: its acceleration there
        can exceed a_max, and a jerk-limited move first has to take it away), a move whose first step would
        break a_max from the last one, or whose velocity would pass v_max, is refused with retry_next_cycle
        (the path goes on; the same target fits a sample or two later)."""
        self._require_planner()
        q = np.asarray(q_rad, dtype=float)
        if q.shape != (N_JOINTS,):
            raise MotionError(f"target must be {N_JOINTS} joint angles (rad), got shape {q.shape}")
        if not np.all(np.isfinite(q)):
            # NaN passes _check_inside (every comparison False); Ruckig would raise its own error type.
            raise MotionError(f"target must be finite, got {q.tolist()}")
        self._check_inside(q, "target")
        traj = self._plan(q)
        self._start(traj, Mode.MOVE, q)
        return float(traj.duration)

    def follow(self, path: SampledPath) -> int:
        """Stream a timed path: a Ruckig approach to its first sample if needed, then one sample per cycle.
        Returns the path's id (in every Reference while it runs). Raises TypeError (not a SampledPath) or
        MotionError (wrong period, outside the limits, beyond v_max / a_max including the steps from rest onto
        its first sample and off its last, or released); nothing changes then."""
        if not isinstance(path, SampledPath):
            raise TypeError(f"follow() needs a SampledPath (motion.time_path), got {type(path).__name__}")
        self._require_planner()
        if abs(path.dt_s - self.dt_s) > 1e-12 * self.dt_s:
            raise MotionError(f"path sampled every {path.dt_s} s, the stream runs every {self.dt_s} s")
        q = np.asarray(path.q_rad, dtype=float)
        if q.ndim != 2 or q.shape[1] != N_JOINTS or len(q) < 2 or not np.all(np.isfinite(q)):
            raise MotionError(f"path samples must be (M >= 2, {N_JOINTS}) finite, got {q.shape}")
        # The velocities and accelerations are the state a stop or a newer target starts from (a NaN there made
        # Ruckig raise at disable(), with the path still streaming).
        for name in ("v_rad_s", "a_rad_s2"):
            x = np.asarray(getattr(path, name), dtype=float)
            if x.shape != q.shape or not np.all(np.isfinite(x)):
                raise MotionError(f"path {name} must be finite, of the samples' shape {q.shape}, got shape {x.shape}"
                                  + ("" if x.shape != q.shape else " with non-finite values"))
        self._check_inside(q, "path")
        # The stream holds still before the first sample (after the approach, or holding there) and after the
        # last: a path that starts or ends moving steps onto / off it far beyond a_max, and the wire step reflex
        # would fault the arm at speed. Check the samples as streamed, held at both ends.
        rv, ra = discrete_ratios(np.vstack([q[:1], q, q[-1:]]), self.dt_s, self.limits)
        if rv > 1.0 + 1e-9 or ra > 1.0 + 1e-9:
            raise MotionError(f"path samples exceed the limits ({100 * rv:.1f} % of v_max, {100 * ra:.1f} % of "
                              "a_max, from rest at its first sample to rest at its last); time it with time_path() "
                              "first")
        here = (np.max(np.abs(q[0] - self._p)) <= AT_PATH_START_RAD and self._mode is Mode.HOLD)
        traj = None if here else self._plan(q[0])
        self._path_id += 1
        self._path, self._path_k = path, 0
        if here:
            self._traj, self._mode = None, Mode.PATH
        else:
            self._start(traj, Mode.APPROACH, q[0])
        return self._path_id

    def stop(self) -> float:
        """Controlled stop from the current state: velocity and acceleration to zero within a_max, wherever
        that ends, never past a position limit or v_max. Returns its duration (s); 0 when already at rest.

        First the joints brake together within j_max (time-synchronized, a whole number of cycles). Where that
        would carry a joint past a limit or v_max -- a move ending on a limit, braked late with the duration
        rounded up to whole cycles; a timed path (not jerk-limited) accelerating hard near v_max, where a
        jerk-limited brake first has to take the acceleration away -- each joint brakes on its own as fast as it
        can, with j_max, then STOP_JERK_SCALES times it. If none fits, the motion in progress goes on (a move
        or an approach ends at rest within the limits; a path's samples stay within them) and the stop is tried
        again every cycle until one fits; the duration returned is then the motion's own remaining time."""
        if self._mode is Mode.HOLD:
            return 0.0
        self._require_planner()
        duration = self._start_stop()
        if duration is not None:
            return duration
        self._stop_pending = True
        if self._mode is Mode.PATH:
            return (len(self._path.q_rad) - 1 - self._path_k) * self.dt_s
        return max(float(self._traj.duration) - self._t_s, 0.0)

    # One cycle --------------------------------------------------------------------------------------------
    def step(self) -> Reference:
        """Advance one cycle and return its reference."""
        self._cycle += 1
        if self._stop_pending and self._mode is not Mode.HOLD and self._otg is not None:
            self._start_stop()
        self._p_last = self._p
        if self._mode in (Mode.MOVE, Mode.APPROACH, Mode.STOP):
            self._t_s += self.dt_s
            done = self._t_s >= self._traj.duration - 1e-9
            p, v, a = self._traj.at_time(min(self._t_s, self._traj.duration))
            self._p, self._v, self._a = np.array(p), np.array(v), np.array(a)
            if done:                                   # at rest, exactly at the goal (not Ruckig's round-off)
                self._v[:] = 0.0
                self._a[:] = 0.0
                self._traj = None
                if self._goal is not None:
                    self._p = self._goal.copy()
                # an approach ends in its path, unless a stop waits for a brake that fits: it stays there then
                self._mode = Mode.PATH if self._mode is Mode.APPROACH and not self._stop_pending else Mode.HOLD
                self._path_k = 0
                if self._mode is Mode.HOLD:
                    self._path = None
        elif self._mode is Mode.PATH:
            path = self._path
            self._path_k += 1
            k = self._path_k
            self._p = np.array(path.q_rad[k], dtype=float)
            self._v = np.array(path.v_rad_s[k], dtype=float)
            self._a = np.array(path.a_rad_s2[k], dtype=float)
            if k >= len(path.q_rad) - 1:
                self._v[:] = 0.0
                self._a[:] = 0.0
                self._mode = Mode.HOLD
                self._path = None
                self.last_finished_path_id = self._path_id   # streamed to its last sample (not stopped)
        if self._mode is Mode.HOLD:
            self._stop_pending = False
        return self.reference()

    # Internals --------------------------------------------------------------------------------------------
    def _require_planner(self) -> None:
        if self._otg is None:
            raise MotionError("the motion generator was released (its owner closed); it plans nothing")

    def _check_inside(self, q: np.ndarray, what: str) -> None:
        out = (q < self.lower_rad - 1e-12) | (q > self.upper_rad + 1e-12)
        if out.any():
            j = int(np.argwhere(out)[0][-1]) + 1
            raise MotionError(f"{what} outside the joint limits (joint {j})")

    def _calculate(self):
        inp = self._inp
        inp.current_position = self._p.tolist()
        inp.current_velocity = self._v.tolist()
        inp.current_acceleration = self._a.tolist()
        traj = self._new_trajectory()
        try:
            result = self._otg.calculate(inp, traj)
        except self._ruckig_error as exc:         # an input Ruckig refuses (e.g. a NaN state)
            raise MotionError(f"Ruckig could not plan the move: {exc}") from exc
        if int(result) < 0:
            raise MotionError(f"Ruckig could not plan the move: {result}")
        return traj

    def _start_stop(self) -> float | None:
        """Start the first brake that fits (_brake), dropping any path; its duration (s), or None (nothing
        changed) if none fits."""
        traj = self._brake()
        if traj is None:
            return None
        self._start(traj, Mode.STOP, None)
        self._path = None
        return float(traj.duration)

    def _brake(self):
        """The first stop from the current state that stays within the position limits and v_max (see stop()),
        or None."""
        from ruckig import ControlInterface, DurationDiscretization, Synchronization

        inp = self._inp
        inp.control_interface = ControlInterface.Velocity
        inp.target_velocity = [0.0] * N_JOINTS
        inp.target_acceleration = [0.0] * N_JOINTS
        try:
            traj = self._calculate()
            if self._stop_fits(traj):
                return traj
            inp.synchronization = Synchronization.No
            inp.duration_discretization = DurationDiscretization.Continuous
            for scale in STOP_JERK_SCALES:
                inp.max_jerk = (self.limits.jerk_rad_s3 * scale).tolist()
                traj = self._calculate()
                if self._stop_fits(traj):
                    return traj
            return None
        finally:
            inp.control_interface = ControlInterface.Position
            inp.synchronization = Synchronization.Time
            inp.duration_discretization = DurationDiscretization.Discrete
            inp.max_jerk = self.limits.jerk_rad_s3.tolist()

    def _stop_fits(self, traj) -> bool:
        """traj, sampled as step() streams it, stays within the position limits, and _steps_fit."""
        lo = np.array([e.min for e in traj.position_extrema])
        hi = np.array([e.max for e in traj.position_extrema])
        if np.any(lo < self.lower_rad - 1e-12) or np.any(hi > self.upper_rad + 1e-12):
            return False
        return self._steps_fit(traj)

    def _steps_fit(self, traj) -> bool:
        """traj's steps as step() streams it within v_max, and its first step's change from the last step within
        a_max (the junction with what came before: from a timed path's sample, whose acceleration a jerk-limited
        trajectory cannot drop at once, it can break the wire step reflex). Sampled until every joint
        decelerates (v a <= 0: from there each |v| only falls, and so do the steps)."""
        duration = float(traj.duration)
        n = max(int(math.ceil(duration / self.dt_s - 1e-9)), 1)
        v_step = self.limits.velocity_rad_s * self.dt_s * (1.0 + 1e-9)
        prev = self._p
        for i in range(1, n + 1):
            p, v, a = (np.asarray(x) for x in traj.at_time(min(i * self.dt_s, duration)))
            step = p - prev
            if np.any(np.abs(step) > v_step):
                return False
            if i == 1:
                change = step - (self._p - self._p_last)
                if np.any(np.abs(change) > self.limits.acceleration_rad_s2 * self.dt_s ** 2 * (1.0 + 1e-6) + 1e-15):
                    return False
            if np.all(v * a <= 0.0):
                return True
            prev = p
        return True

    def _plan(self, q_target: np.ndarray):
        inp = self._inp
        inp.target_position = q_target.tolist()
        inp.target_velocity = [0.0] * N_JOINTS
        inp.target_acceleration = [0.0] * N_JOINTS
        traj = self._calculate()
        # A retarget mid-motion may swing past the current position before it turns: refuse what would leave
        # the joint limits (the motion in progress goes on).
        lo = np.array([e.min for e in traj.position_extrema])
        hi = np.array([e.max for e in traj.position_extrema])
        out = (lo < self.lower_rad - 1e-12) | (hi > self.upper_rad + 1e-12)
        if out.any():
            j = int(np.argmax(out)) + 1
            raise MotionError(f"the move to this target would leave the limits of joint {j} while braking "
                              f"from the current motion ({np.degrees(lo[j - 1]):.3f}..{np.degrees(hi[j - 1]):.3f} "
                              f"deg); the motion in progress goes on")
        if self._mode is Mode.PATH and not self._steps_fit(traj):
            raise MotionError("the move from this path sample would break v_max or a_max (the path's acceleration "
                              "here is more than a jerk-limited move can take away in one cycle); the path goes on",
                              retry_next_cycle=True)
        return traj

    def _start(self, traj, mode: Mode, goal: np.ndarray | None) -> None:
        self._traj, self._t_s, self._mode = traj, 0.0, mode
        self._stop_pending = False
        self._goal = None if goal is None else np.array(goal, dtype=float)
        if traj.duration <= 0.0:                       # already there, at rest
            self._traj, self._mode = None, Mode.HOLD if mode is not Mode.APPROACH else Mode.PATH
            self._v[:] = 0.0
            self._a[:] = 0.0
