"""Supervision: the driver checks that the arm does what it is told.

The reflexes of a drive (CiA 402: following error window 0x6065 and time-out 0x6066, position limits) and of a
robot controller (libfranka: joint limits, motion discontinuity), enforced in the driver whatever the caller
sends. Each reflex has a name (REFLEXES), its default threshold in ONE place (SupervisionConfig below, or
BridgeConfig for the ones the bridge had before), a line in the README's safety section and a test that trips
it through the simulator's fault injection.

The Supervisor is pure (numpy, no bus, no threads, no kinematics): the bridge calls it under its lock for every
set-point it sends, every feedback sample it receives and every stream cycle. A reflex that trips returns the
fault's text, which starts with the reflex's name and names the joint and the value; the bridge faults with it
(streaming stops, DISABLE goes out).

Timing. Every feedback frame echoes the sequence number of the last set-point its joint applied (FEEDBACK
Fb_Seq), and a joint samples what it reports when that set-point arrives. So the supervisor dates each sample
by the send time of the set-point it echoes, not by when the frame reached the bridge: plausibility and
following error are computed on the joint's own timeline, and a late frame is late data, caught by the data
age reflex, not a fast joint. The send time is known to lie between the clock read just before bus.send() and
the one just after, and the sample was taken after that, by up to the bus's transit time (sample_delay_max_s, no
later than the feedback's reception): the checks allow for all of that interval. The expected servo runs twice,
with every set-point taking effect at the earlier and at the later read, and a sample is compared with the span
of both over its interval.

Expected position. The reference the feedback is compared with is the set-point stream passed through the
expected servo: a cascaded position/velocity loop (position gain w / (2 zeta), velocity gain 2 zeta w: a
second-order closed loop of servo_bandwidth_hz and servo_damping for small errors), its velocity limited to
the set-point frame's speed limit and, for large errors, to a braking curve (the set-points' own speed plus
sqrt(2 servo_braking_fraction a |e|)), its acceleration to servo_accel_limit_rad_s2, driven by each set-point
from its send time on, delayed by servo_lag_s (a drive's interpolation delay). Its ramp lag 2 zeta / w (17 ms
by default) is thus predicted, and so is what a late, bunched stream (a stalled host) does to the joints, so
nominal tracking stays far inside the window and what is left is the arm not doing what it is told.
"""
from __future__ import annotations

import collections
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from .protocol import IDLE_FEEDBACK_HZ, JOINTS, N_JOINTS


@dataclass(frozen=True)
class SupervisionConfig:
    """Thresholds of the supervision reflexes (the README's safety section lists each with its default)."""

    #: following error: |measured - expected| above this window (rad, per joint or one) ...
    following_error_window_rad: float | Sequence[float] = math.radians(1.0)
    #: ... for longer than this (s, on the joints' timeline) -> FAULT naming the joint.
    following_error_timeout_s: float = 0.05
    #: The expected servo: cascaded loop, second-order of this bandwidth (Hz) and damping for small errors, with
    #: this acceleration limit (rad/s^2), a braking curve at this fraction of it (None: none), the set-points
    #: delayed by servo_lag_s (s). The defaults are the simulator's (mrj_sim.SERVO_BANDWIDTH_HZ, SERVO_DAMPING,
    #: BRAKING_CURVE_FRACTION, its accel_limit_rad_s2 and following_lag_s).
    servo_bandwidth_hz: float = 15.0
    servo_damping: float = 0.8
    servo_accel_limit_rad_s2: float = 20.0
    servo_braking_fraction: float | None = 0.5
    servo_lag_s: float = 0.0
    #: A joint samples its feedback up to this long after the set-point's send (bus and adapter transit: a USB or
    #: serial adapter's jitter; on SocketCAN well under 1 ms), and no later than the feedback's reception.
    sample_delay_max_s: float = 0.01
    #: position plausibility: a measured position beyond the joint limits by more than this (rad).
    position_margin_rad: float = math.radians(1.0)
    #: jump plausibility: a step between two samples beyond jump_speed_factor * v_max * dt + jump_margin_rad.
    jump_speed_factor: float = 1.5
    jump_margin_rad: float = math.radians(1.0)
    #: velocity plausibility: a reported velocity beyond jump_speed_factor * v_max + velocity_mismatch_rad_s,
    #: or whose mean over velocity_window_s differs from the positions' mean slope by more than
    #: velocity_mismatch_rad_s (plus what sparse samples and uncertain sample times can explain).
    velocity_mismatch_rad_s: float = 0.2
    velocity_window_s: float = 0.1
    #: standstill (enable, set_zero): this many consecutive samples per joint (>= 2), each |v| <= the bridge's
    #: standstill_rad_s, within standstill_agreement_rad of each other; after ENABLE the joint's report must
    #: agree with them within the same distance.
    standstill_samples: int = 2
    standstill_agreement_rad: float = 0.001
    #: second host: enable() is refused until no other host has sent on the bus for this long (s); while
    #: ENABLED any such frame is a FAULT.
    second_host_quiet_s: float = 1.0
    #: loop supervision: the stream loop has not completed a cycle for this many periods -> FAULT. None: the
    #: joints' watchdog (BridgeConfig.watchdog_ms; 20 periods = 100 ms at the defaults): the host knows no later
    #: than its joints do, and says why (a stall the joints ride through is not a fault).
    loop_stall_periods: int | None = None
    #: recovery mode: moves at this fraction of the velocity and acceleration limits.
    recovery_speed_fraction: float = 0.1


@dataclass(frozen=True)
class Reflex:
    name: str                      # the fault text starts with it
    thresholds: tuple[str, ...]    # the fields of SupervisionConfig / BridgeConfig that set it
    summary: str


#: Every reflex of the driver (the wire step limit lives in reflex.py). The README's safety section has a line
#: for each, naming it and its thresholds (test_can_supervision checks).
REFLEXES = (
    Reflex("wire step limit", ("v_max_rad_s", "a_max_rad_s2"),
           "every set-point within v_max*dt and a_max*dt^2 of the last two, else it is not sent"),
    Reflex("following error", ("following_error_window_rad", "following_error_timeout_s"),
           "measured position too far from the expected servo response for too long"),
    Reflex("position plausibility", ("position_margin_rad",), "measured position beyond the limits + margin"),
    Reflex("jump plausibility", ("jump_speed_factor", "jump_margin_rad"),
           "a step between samples that v_max does not allow"),
    Reflex("velocity plausibility", ("velocity_mismatch_rad_s", "velocity_window_s"),
           "a velocity beyond v_max, or inconsistent with the positions"),
    Reflex("data age", ("feedback_timeout_cycles",),
           "the sequence echo lags the newest set-point by more than that many cycles (or no feedback at all)"),
    Reflex("sequence echo", (), "a joint echoes a set-point this host did not send, or goes backwards"),
    Reflex("duplicate joint", (), "one joint ID answers twice for one set-point within half the idle feedback period"),
    Reflex("second host", ("second_host_quiet_s",), "set-points, commands or heartbeats from another host on the bus"),
    Reflex("standstill", ("standstill_samples", "standstill_agreement_rad", "standstill_rad_s"),
           "ENABLE and SET_ZERO only from a confirmed standstill, else refused"),
    Reflex("watchdog echo", ("watchdog_ms",), "ENABLE refused unless every joint echoes the watchdog time"),
    Reflex("loop supervision", ("loop_stall_periods",), "the stream loop stalled (missed periods, blocked recv)"),
    Reflex("bus error", ("send_timeout_s", "bus_state_poll_hz"),
           "a send that fails or takes longer than send_timeout_s, a receive error, an error frame, bus-off"),
    Reflex("E-STOP send", ("estop_send_attempts",), "estop() retries at once and raises if the frame did not go"),
    Reflex("recovery mode", ("recovery_speed_fraction",), "a joint parked beyond its limit moves back slowly"),
    Reflex("zeroing", ("standstill_samples", "standstill_rad_s"),
           "SET_ZERO only at a confirmed standstill (bridge and joint both refuse otherwise); the zeroed pose "
           "becomes zero_offset_rad, so the limits stay in the model frame"),
    Reflex("E-STOP frame", (), "any frame on the E-STOP ID from another node, data or remote, is an E-STOP"),
)


#: Upper bounds of thresholds beyond which a reflex would no longer be one (a 100 rad window, a 1e9 s timeout and an
#: infinite jump factor were accepted and switched their checks off).
FOLLOWING_ERROR_WINDOW_MAX_RAD = math.radians(30.0)
FOLLOWING_ERROR_TIMEOUT_MAX_S = 1.0
JUMP_SPEED_FACTOR_MAX = 10.0


def validate_config(cfg: SupervisionConfig) -> None:
    """Raise ValueError for a threshold that cannot work."""
    window = np.broadcast_to(np.asarray(cfg.following_error_window_rad, dtype=float), (N_JOINTS,))
    if not np.all(np.isfinite(window) & (window > 0) & (window <= FOLLOWING_ERROR_WINDOW_MAX_RAD)):
        raise ValueError(f"following_error_window_rad must be in (0, {FOLLOWING_ERROR_WINDOW_MAX_RAD:.4g}] rad (30 "
                         f"deg), got {cfg.following_error_window_rad!r}")
    if not cfg.following_error_timeout_s <= FOLLOWING_ERROR_TIMEOUT_MAX_S:
        raise ValueError(f"following_error_timeout_s must be <= {FOLLOWING_ERROR_TIMEOUT_MAX_S:g} s, got "
                         f"{cfg.following_error_timeout_s!r}")
    positive = ("following_error_timeout_s", "servo_bandwidth_hz", "servo_damping", "servo_accel_limit_rad_s2",
                "position_margin_rad",
                "jump_margin_rad", "velocity_mismatch_rad_s", "velocity_window_s", "standstill_agreement_rad",
                "second_host_quiet_s")
    for name in positive:
        v = float(getattr(cfg, name))
        if not (math.isfinite(v) and v > 0):
            raise ValueError(f"{name} must be > 0, got {v}")
    if cfg.servo_braking_fraction is not None and not 0 < cfg.servo_braking_fraction <= 1:
        raise ValueError(f"servo_braking_fraction must be in (0, 1] or None, got {cfg.servo_braking_fraction}")
    if not (math.isfinite(cfg.sample_delay_max_s) and cfg.sample_delay_max_s >= 0):
        raise ValueError(f"sample_delay_max_s must be >= 0, got {cfg.sample_delay_max_s}")
    if not (math.isfinite(cfg.servo_lag_s) and cfg.servo_lag_s >= 0):
        raise ValueError(f"servo_lag_s must be >= 0, got {cfg.servo_lag_s}")
    if not 1.0 <= cfg.jump_speed_factor <= JUMP_SPEED_FACTOR_MAX:
        raise ValueError(f"jump_speed_factor must be in [1, {JUMP_SPEED_FACTOR_MAX:g}] (the joints may reach v_max; "
                         f"more checks nothing), got {cfg.jump_speed_factor}")
    if int(cfg.standstill_samples) < 2:
        raise ValueError("standstill_samples must be >= 2 (one sample cannot confirm a standstill)")
    if cfg.loop_stall_periods is not None and int(cfg.loop_stall_periods) < 2:
        raise ValueError("loop_stall_periods must be >= 2")
    if not 0.0 < cfg.recovery_speed_fraction <= 0.5:
        raise ValueError(f"recovery_speed_fraction must be in (0, 0.5], got {cfg.recovery_speed_fraction}")


class ExpectedServo:
    """What a joint's servo does with a held set-point r: velocity command kp (r - x) within +-v_limit and the
    braking curve s + sqrt(2 f a_limit |r - x|) (s: the set-points' own speed), velocity loop kv (v_cmd - v)
    within +-a_limit (kp = w / (2 zeta), kv = 2 zeta w: for small errors the closed loop
    x'' = w^2 (r - x) - 2 zeta w x'). Semi-implicit Euler in steps of at most step_s (a drive's servo tick)."""

    #: A set-point held this long has been reached and the joint is at rest (the default servo settles in ~50 ms,
    #: a few degrees at the velocity limit in well under this).
    SETTLED_S = 0.25

    def __init__(self, bandwidth_hz: float, damping: float, accel_limit_rad_s2: float,
                 braking_fraction: float | None = None, step_s: float = 0.001):
        w = 2.0 * math.pi * float(bandwidth_hz)
        self.kp = w / (2.0 * float(damping))
        self.kv = 2.0 * float(damping) * w
        self.a_limit = float(accel_limit_rad_s2)
        self.brake = None if braking_fraction is None else 2.0 * float(braking_fraction) * self.a_limit
        self.step_s = float(min(step_s, 0.25 / self.kv))      # stable: kv * step well below 1
        self.v_limit = np.full(N_JOINTS, np.inf)

    def set_point_speed(self, r_new: np.ndarray, r_old: np.ndarray, gap_s: np.ndarray) -> np.ndarray:
        """The set-points' own speed, as the drive estimates it from two consecutive ones gap_s apart."""
        with np.errstate(divide="ignore", invalid="ignore"):
            s = np.minimum(np.abs(r_new - r_old) / gap_s, self.v_limit)
        return np.where(gap_s > 1e-4, s, 0.0)

    def propagate(self, p: np.ndarray, v: np.ndarray, r: np.ndarray, h: np.ndarray,
                  sp_speed: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(position, velocity) of all rows after h seconds (per row) with the input held at r."""
        h = np.maximum(h, 0.0)
        long = h > self.SETTLED_S
        h = np.minimum(h, self.SETTLED_S)
        h_max = float(h.max())
        if h_max <= 0.0:
            return p.copy(), v.copy()
        n = int(math.ceil(h_max / self.step_s))
        dt = h / n
        vlim, alim, brake = self.v_limit, self.a_limit, self.brake
        for _ in range(n):
            e = r - p
            cap = vlim if brake is None else np.minimum(vlim, sp_speed + np.sqrt(brake * np.abs(e)))
            v_cmd = np.minimum(np.maximum(self.kp * e, -cap), cap)
            a = np.minimum(np.maximum(self.kv * (v_cmd - v), -alim), alim)
            v = np.minimum(np.maximum(v + a * dt, -vlim), vlim)
            p = p + v * dt
        if long.any():                   # held longer than SETTLED_S (a stalled stream): at rest at the set-point
            p, v = np.where(long, r, p), np.where(long, 0.0, v)
        return p, v

    def propagate_one(self, i: int, p: float, v: float, r: float, h: float, sp_speed: float) -> float:
        """Position of model row i after h seconds from (p, v) with the input held at r (scalar)."""
        if h <= 0.0:
            return p
        if h > self.SETTLED_S:
            return r
        n = int(math.ceil(h / self.step_s))
        dt = h / n
        vlim, alim, brake = float(self.v_limit[i]), self.a_limit, self.brake
        for _ in range(n):
            e = r - p
            cap = vlim if brake is None else min(vlim, sp_speed + math.sqrt(brake * abs(e)))
            v_cmd = min(max(self.kp * e, -cap), cap)
            a = min(max(self.kv * (v_cmd - v), -alim), alim)
            v = min(max(v + a * dt, -vlim), vlim)
            p += v * dt
        return p


class Supervisor:
    """The checks on every sample and cycle while streaming, and the standstill confirmation; see the module.

    v_max_rad_s: the joints' own velocity limits (the arm's), lower_rad / upper_rad the joint limits (model
    radians), period_s the stream period, data_age_cycles the data age limit (BridgeConfig.feedback_timeout_cycles).
    Per-sample state is kept in Python lists: the checks run 1400 times a second on the stream thread.
    """

    HISTORY = 64            # cycles of expected-servo history kept (covers servo_lag_s up to 64 periods)
    VELOCITY_GAP_PERIODS = 20.0
    #: A send whose before/after clock reads differ by more than this has an uncertain time (a thread switch).
    SEND_TIME_RESOLUTION_S = 0.0005

    def __init__(self, cfg: SupervisionConfig, period_s: float, data_age_cycles: int, v_max_rad_s,
                 lower_rad, upper_rad):
        validate_config(cfg)
        self.cfg = cfg
        self.period_s = float(period_s)
        self.data_age_cycles = int(data_age_cycles)
        if not 1 <= self.data_age_cycles < 128:
            raise ValueError("the data age limit must be 1..127 cycles (the sequence echo is 8 bits)")
        if cfg.servo_lag_s > (self.HISTORY - 2) * self.period_s:
            raise ValueError(f"servo_lag_s must be below {(self.HISTORY - 2) * self.period_s:.3f} s")
        self.v_max_rad_s = np.broadcast_to(np.asarray(v_max_rad_s, dtype=float), (N_JOINTS,)).copy()
        self.lower_rad = np.asarray(lower_rad, dtype=float).copy()
        self.upper_rad = np.asarray(upper_rad, dtype=float).copy()
        self.window_rad = np.broadcast_to(np.asarray(cfg.following_error_window_rad, dtype=float), (N_JOINTS,)).copy()
        self.servo = ExpectedServo(cfg.servo_bandwidth_hz, cfg.servo_damping, cfg.servo_accel_limit_rad_s2,
                                   cfg.servo_braking_fraction)
        self.n_velocity = max(2, int(round(cfg.velocity_window_s / self.period_s)))
        self._recent = [collections.deque(maxlen=int(cfg.standstill_samples)) for _ in JOINTS]
        self.max_following_error_rad = np.zeros(N_JOINTS)   # largest |error| seen since start() (benchmarks)
        self.max_data_age_cycles = 0
        self.streaming = False
        # Per joint, as floats (see the class docstring).
        self._window = self.window_rad.tolist()
        self._v_cap = (cfg.jump_speed_factor * self.v_max_rad_s + cfg.velocity_mismatch_rad_s).tolist()
        self._jump_rate = (cfg.jump_speed_factor * self.v_max_rad_s).tolist()

    # Samples at any time (standstill) ----------------------------------------------------------------------
    def record(self, i: int, p_rad: float, v_rad_s: float, now_s: float) -> None:
        self._recent[i].append((now_s, p_rad, v_rad_s))

    def forget_samples(self) -> None:
        """After a change of the angle map (set_zero): older samples are in the old frame."""
        for d in self._recent:
            d.clear()

    def standstill(self, now_s: float, max_age_s: float, still_rad_s: float) -> tuple[np.ndarray | None, str]:
        """(positions, "") when every joint's last standstill_samples samples are fresh (the newest within
        max_age_s, the others within one idle feedback period more each), still and agree, else (None, why) for
        the first joint that is not."""
        cfg = self.cfg
        q = np.empty(N_JOINTS)
        for i, samples in enumerate(self._recent):
            n = i + 1
            if len(samples) < samples.maxlen:
                return None, f"joint {n}: {len(samples)} of {samples.maxlen} samples"
            t = np.array([s[0] for s in samples])
            p = np.array([s[1] for s in samples])
            v = np.array([s[2] for s in samples])
            allowed = max_age_s + np.arange(len(t))[::-1] / IDLE_FEEDBACK_HZ
            if np.any(now_s - t > allowed):
                return None, f"joint {n}: samples up to {1000 * (now_s - t.min()):.0f} ms old"
            if np.any(np.abs(v) > still_rad_s):
                return None, f"joint {n}: moving ({math.degrees(v[np.argmax(np.abs(v))]):.3f} deg/s)"
            if p.max() - p.min() > cfg.standstill_agreement_rad:
                return None, (f"joint {n}: samples disagree ({', '.join(f'{math.degrees(x):.3f}' for x in p)} "
                              f"deg, more than {math.degrees(cfg.standstill_agreement_rad):.3f} deg apart)")
            q[i] = p[-1]
        return q, ""

    def agrees(self, q_before_rad: np.ndarray, q_now_rad: np.ndarray) -> str:
        """"" when every joint's report after ENABLE agrees with its standstill before, else why not."""
        d = np.abs(np.asarray(q_now_rad) - q_before_rad)
        bad = d > self.cfg.standstill_agreement_rad
        if not bad.any():
            return ""
        i = int(np.argmax(bad))
        return (f"standstill: joint {i + 1}: reports {math.degrees(q_now_rad[i]):.3f} deg after ENABLE, it stood at "
                f"{math.degrees(q_before_rad[i]):.3f} deg before (more than "
                f"{math.degrees(self.cfg.standstill_agreement_rad):.3f} deg apart)")

    # Stream -----------------------------------------------------------------------------------------------
    def start(self, q_rad, echo_seq, now_s: float, lower_rad=None, upper_rad=None, speed_limit_rad_s=None) -> None:
        """At ENABLE: the joints stand at q_rad (model) and echo echo_seq (their last applied set-point, from
        before this stream). lower_rad / upper_rad: the position plausibility range (recovery mode widens it);
        speed_limit_rad_s: the set-point frames' speed limit (the servo's velocity limit; default v_max)."""
        q = np.asarray(q_rad, dtype=float).copy()
        v_limit = (self.v_max_rad_s.copy() if speed_limit_rad_s is None else
                   np.minimum(self.v_max_rad_s, np.asarray(speed_limit_rad_s, dtype=float)))
        self.servo.v_limit = np.concatenate([v_limit, v_limit])     # rows 0-6 early, 7-13 late
        lo = self.lower_rad if lower_rad is None else np.asarray(lower_rad, dtype=float)
        hi = self.upper_rad if upper_rad is None else np.asarray(upper_rad, dtype=float)
        m = self.cfg.position_margin_rad
        self._lo, self._hi = (lo - m).tolist(), (hi + m).tolist()
        self._pre_echo = [int(e) for e in echo_seq]
        self._answered = [False] * N_JOINTS                    # echoed a set-point of this stream yet
        self._seq_cycle = [-1] * 256                           # stream cycle each sequence number was sent in
        self._seq_t = [None] * 256                             # its send time per joint
        self._last_echo_cycle = [-1] * N_JOINTS
        self._last_answer_stamp = [-math.inf] * N_JOINTS      # bus timestamp of each joint's newest answer
        self._last_echo_cycle_arr = np.full(N_JOINTS, -1, dtype=np.int64)
        t0 = float(now_s)
        # Expected servo (no lag), twice (rows 0-6: each set-point from the clock read before its send, rows 7-13:
        # from the read after): state at the last send, and a history (times, state, input) per cycle for the
        # look-up at a sample's time.
        q2 = np.concatenate([q, q])
        self._mp, self._mv, self._mr, self._mt = q2.copy(), np.zeros(2 * N_JOINTS), q2.copy(), np.full(2 * N_JOINTS, t0)
        self._ms = np.zeros(2 * N_JOINTS)                        # the set-points' own speed (braking curve)
        ql = q.tolist()
        q2l = q2.tolist()
        zeros = [0.0] * 2 * N_JOINTS
        self._hist = collections.deque([([t0] * 2 * N_JOINTS, q2l, zeros, q2l, zeros)],
                                       maxlen=max(self.HISTORY, self.data_age_cycles + 8))
        # Plausibility: the previous sample per joint, and the velocity integral over the last samples.
        self._prev_t, self._prev_p, self._prev_v = [t0] * N_JOINTS, list(ql), [0.0] * N_JOINTS   # t: earliest
        self._vel_hist = [collections.deque([(t0, ql[i], 0.0, 0.0, 0.0, 0.0, 0.0)], maxlen=self.n_velocity + 1)
                          for i in range(N_JOINTS)]
        self._fe_since = [None] * N_JOINTS
        self._max_err = [0.0] * N_JOINTS
        self.max_following_error_rad = np.zeros(N_JOINTS)
        self.max_data_age_cycles = 0
        self.streaming = True

    def stop(self) -> None:
        if self.streaming:
            self.max_following_error_rad = np.array(self._max_err)
        self.streaming = False

    def on_setpoint(self, seq: int, cycle: int, q_rad, t_send_s, t_sent_s=None) -> None:
        """Set-point `seq` of stream cycle `cycle` (model radians) went out; per joint, t_send_s is the clock read
        just before bus.send() and t_sent_s the one just after (default: the same)."""
        t_b = np.asarray(t_send_s, dtype=float)
        t_a = t_b if t_sent_s is None else np.asarray(t_sent_s, dtype=float)
        t = np.concatenate([t_b, t_a])
        p, v = self.servo.propagate(self._mp, self._mv, self._mr, t - self._mt, self._ms)
        q = np.asarray(q_rad, dtype=float)
        q2 = np.concatenate([q, q])
        self._ms = self.servo.set_point_speed(q2, self._mr, t - self._mt)
        self._hist.append((t.tolist(), p.tolist(), v.tolist(), q2.tolist(), self._ms.tolist()))
        self._mp, self._mv, self._mr, self._mt = p, v, q2, t
        self._seq_cycle[seq & 0xFF] = int(cycle)
        self._seq_t[seq & 0xFF] = (t_b.tolist(), t_a.tolist())

    def expected(self, i: int, t_s: float, late: bool = False) -> float:
        """Expected position of joint i at time t_s (the set-points delayed by servo_lag_s), with each set-point
        taking effect at the clock read before its send (late=False) or after it (late=True)."""
        s = t_s - self.cfg.servo_lag_s
        k = i + N_JOINTS if late else i
        for t, p, v, r, sp in reversed(self._hist):
            if t[k] <= s:
                return self.servo.propagate_one(k, p[k], v[k], r[k], s - t[k], sp[k])
        return self._hist[0][1][k]            # before the history (only at the start): where it started

    def on_feedback(self, i: int, p_rad: float, v_rad_s: float, echo: int, rx_s: float) -> str | None:
        """One feedback sample of joint i while streaming; rx_s: when its frame arrived (time.monotonic() scale:
        the bus's reception timestamp, or when the bridge took it). Returns the fault, or None."""
        n = i + 1
        cfg = self.cfg
        if not self._lo[i] <= p_rad <= self._hi[i]:
            m = cfg.position_margin_rad
            return (f"position plausibility: joint {n}: measured {math.degrees(p_rad):.3f} deg, outside "
                    f"[{math.degrees(self._lo[i]):.3f}, {math.degrees(self._hi[i]):.3f}] deg (limits + "
                    f"{math.degrees(m):.2f} deg)")
        if abs(v_rad_s) > self._v_cap[i]:
            return (f"velocity plausibility: joint {n}: reports {math.degrees(v_rad_s):.1f} deg/s, beyond "
                    f"{math.degrees(self._v_cap[i]):.1f} deg/s")
        echo &= 0xFF
        cycle = self._seq_cycle[echo]
        last = self._last_echo_cycle[i]
        if cycle < 0:
            if not self._answered[i] and echo == self._pre_echo[i]:
                return None                   # has not applied this stream's first set-point yet
            return (f"sequence echo: joint {n}: echoes set-point seq {echo}, which this host has not sent since "
                    "ENABLE (another host, or a device that is not this joint?)")
        if cycle < last:
            return (f"sequence echo: joint {n}: echoes seq {echo} (cycle {cycle}) after cycle {last}: the echo "
                    "went backwards (another host, or a second device?)")
        if cycle == last:
            # The joint repeats itself when no set-point came for an idle period (a stalled host); a second
            # answer within half of that is a second device.
            if rx_s - self._last_answer_stamp[i] >= 0.5 / IDLE_FEEDBACK_HZ:
                self._last_answer_stamp[i] = rx_s
                return None
            return (f"duplicate joint: joint {n}: answered twice for set-point seq {echo} within "
                    f"{1000 * (rx_s - self._last_answer_stamp[i]):.1f} ms (two devices with one joint ID?)")
        self._last_answer_stamp[i] = rx_s
        self._answered[i] = True
        self._last_echo_cycle[i] = cycle
        self._last_echo_cycle_arr[i] = cycle
        t_b, t_a = self._seq_t[echo]
        t = t_b[i]                                          # the sample lies in [t, t_late]
        t_late = max(t_a[i], min(rx_s, t + cfg.sample_delay_max_s))
        uncertain = t_late - t > self.SEND_TIME_RESOLUTION_S
        # Jump: what v_max allows since the previous sample (on the joint's timeline, the longest it can be).
        dt = max(t_late - self._prev_t[i], 0.0)
        step = p_rad - self._prev_p[i]
        allowed = self._jump_rate[i] * dt + cfg.jump_margin_rad
        if abs(step) > allowed:
            return (f"jump plausibility: joint {n}: moved {math.degrees(step):.3f} deg in {1000 * dt:.1f} ms "
                    f"(v_max allows {math.degrees(allowed):.3f} deg)")
        # Velocity against the positions: the reported velocity integrated (trapezoid) over the window against the
        # distance moved, allowing what the sampling can explain if the reported velocities are true: a_servo h^2 / 4
        # per interval (the most a velocity within the servo's acceleration limit can leave the trapezoid), and for
        # sample times late by up to u, what summation by parts leaves of the trapezoid's time errors:
        # u_0 |v_0 + v_1| / 2 + u_n |v_n + v_n-1| / 2 + u_max sum |v_k - v_k-1| (the reported velocities, so a
        # joint at rest is held to the bare velocity_mismatch_rad_s). Across a gap of more than
        # VELOCITY_GAP_PERIODS the window starts again.
        hist = self._vel_hist[i]
        unc = t_late - t
        if not hist or t - hist[-1][0] > self.VELOCITY_GAP_PERIODS * self.period_s:
            hist.clear()
            hist.append((t, p_rad, 0.0, 0.0, unc, v_rad_s, 0.0))
        else:
            t_prev, _, integral_prev, trap_prev, _, v_prev, dv_prev = hist[-1]
            h = max(t - t_prev, 0.0)
            integral = integral_prev + 0.5 * (v_rad_s + v_prev) * h
            hist.append((t, p_rad, integral, trap_prev + 0.25 * self.servo.a_limit * h * h, unc, v_rad_s,
                         dv_prev + abs(v_rad_s - v_prev)))
        if len(hist) == hist.maxlen:
            t0, p0, i0, b0, u0, v0, dv0 = hist[0]
            v1 = hist[1][5]
            v_before = hist[-2][5]
            _, _, integral, trap, _, _, dv = hist[-1]
            span = t - t0
            if span > 0.5 * cfg.velocity_window_s:
                u_max = max(x[4] for x in hist)
                slack = ((trap - b0) + 0.5 * u0 * abs(v0 + v1) + 0.5 * unc * abs(v_rad_s + v_before)
                         + u_max * (dv - dv0))
                mismatch = ((integral - i0) - (p_rad - p0)) / span
                if abs(mismatch) > cfg.velocity_mismatch_rad_s + slack / span:
                    return (f"velocity plausibility: joint {n}: reported velocity averages "
                            f"{math.degrees((integral - i0) / span):.2f} deg/s over {1000 * span:.0f} ms, the "
                            f"positions moved at {math.degrees((p_rad - p0) / span):.2f} deg/s")
        self._prev_t[i], self._prev_p[i], self._prev_v[i] = t, p_rad, v_rad_s
        # Following error against the expected servo response: the span of both runs, at both ends of the
        # sample's time interval.
        expect = [self.expected(i, t), self.expected(i, t, late=True)]
        if uncertain:
            expect += [self.expected(i, t_late), self.expected(i, t_late, late=True)]
        lo_e, hi_e = min(expect), max(expect)
        err = p_rad - hi_e if p_rad > hi_e else (p_rad - lo_e if p_rad < lo_e else 0.0)
        if abs(err) > self._max_err[i]:
            self._max_err[i] = abs(err)
        if abs(err) > self._window[i]:
            since = self._fe_since[i]
            if since is None:
                self._fe_since[i] = t
            elif t - since >= cfg.following_error_timeout_s:
                return (f"following error: joint {n}: {math.degrees(err):.3f} deg from the expected position "
                        f"(window {math.degrees(self._window[i]):.3f} deg) for {1000 * (t - since):.0f} ms")
        else:
            self._fe_since[i] = None
        return None

    def following_errors_rad(self) -> np.ndarray:
        """Largest |measured - expected| per joint since start() (benchmarks, the soak)."""
        return np.array(self._max_err) if self.streaming else self.max_following_error_rad.copy()

    def check_cycle(self, cycle: int) -> str | None:
        """Before stream cycle `cycle` goes out (cycles 0..cycle-1 have been sent): the data age reflex."""
        newest = cycle - 1
        if newest < 0:
            return None
        lag = newest - self._last_echo_cycle_arr
        worst = int(np.argmax(lag))
        lag_w = int(lag[worst])
        if lag_w > self.max_data_age_cycles and self._last_echo_cycle[worst] >= 0:
            self.max_data_age_cycles = lag_w
        if lag_w <= self.data_age_cycles:
            return None
        n = worst + 1
        if self._last_echo_cycle[worst] < 0:
            return (f"data age: joint {n}: has not answered any of the {cycle} set-points since ENABLE "
                    f"(limit {self.data_age_cycles} cycles)")
        return (f"data age: joint {n}: its newest feedback answers the set-point of {lag_w} cycles ago "
                f"({1000 * lag_w * self.period_s:.0f} ms; limit {self.data_age_cycles} cycles)")
