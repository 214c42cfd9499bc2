"""CanBridge: stream joint set-points to an MRJ-style controller and read back what the joints do.

No kinematics here: the bridge knows frames, timing, reflexes, joint limits and the angle <-> offset map.
What it streams comes from the motion layer (armangle_ik_ros.motion.MotionGenerator): every cycle one fresh
reference, jerk-limited and time-synchronized for moves, sampled from a timed path for paths; the wire step
limit reflex (reflex.py) checks each set-point against the previous two before it is sent.

One thread, the stream loop, does both directions. At each tick it drains every received frame without
blocking, checks staleness, then sends; between ticks it keeps receiving until the next one is due. So the
staleness check sees every frame already on the wire whatever the thread scheduling, acknowledgements are
handled as they arrive, and a cycle needs the GIL a few times, not once per frame. Lock order: ``_tx_lock``
(bus writes) is always taken before ``_lock`` (state), never the other way round.

Supervision (supervision.py) checks that the arm does what it is told: every feedback sample (plausibility,
sequence echo, following error against the expected servo response) and every cycle (data age). A second
thread, the monitor, faults when the stream loop stalls (missed periods, a blocked recv). Each reflex that
trips is a FAULT whose text starts with the reflex's name and names the joint.
"""
from __future__ import annotations

import atexit
import collections
import enum
import logging
import math
import threading
import time
import types
import weakref
from collections.abc import Sequence
from dataclasses import dataclass, field

import can
import numpy as np

from ..motion import JointLimits, Mode, MotionError, MotionGenerator, Reference, SampledPath
from .bus import BusClock, monotonic_stamp
from .joint_map import JointMap, LimitError
from .protocol import (
    JOINTS,
    MDEG_PER_RAD,
    N_JOINTS,
    RAD_PER_MDEG,
    SET_ZERO_MAGIC,
    SPEED_LIMIT_MAX_DEG_S,
    WATCHDOG_MS_RANGE,
    Ack,
    AckResult,
    Command,
    CommandCode,
    Estop,
    Feedback,
    Heartbeat,
    HostState,
    MrjCodec,
    ProtocolError,
    Setpoint,
    error_name,
    stream_bus_load,
)
from .reflex import WireStepReflex
from .supervision import SupervisionConfig, Supervisor

log = logging.getLogger(__name__)
#: Every record a bridge logs carries its log_owner token as this attribute (LogRecord extra): a handler that
#: serves several bridges in one process (two arms' nodes) routes each record to its own bridge's node.
LOG_OWNER_ATTR = "armangle_owner"


class BridgeError(RuntimeError):
    """An operation the bridge could not do (wrong state, no acknowledgement, missing joint, ...)."""


class EstopSendError(BridgeError):
    """estop() latched E-STOP but could not put the frame on the bus (after retrying at once). The stream loop
    keeps trying every cycle; the joints may still be moving until one goes out or their watchdog trips."""


class BridgeState(enum.Enum):
    DISABLED = "DISABLED"
    ENABLED = "ENABLED"
    FAULT = "FAULT"
    ESTOP = "ESTOP"
    CLOSED = "CLOSED"


_HOST_STATE = {BridgeState.DISABLED: HostState.DISABLED, BridgeState.ENABLED: HostState.ENABLED,
               BridgeState.FAULT: HostState.FAULT, BridgeState.ESTOP: HostState.ESTOP,
               BridgeState.CLOSED: HostState.CLOSED}


@dataclass(frozen=True)
class Measured:
    """Latest feedback per joint, model units. NaN where a joint has not reported yet."""
    position_rad: np.ndarray
    velocity_rad_s: np.ndarray
    stamp_s: np.ndarray  # time.monotonic() at reception


@dataclass(frozen=True)
class JointStatus:
    enabled: bool
    zeroed: bool
    limit: bool
    watchdog: bool
    estop: bool
    fault: bool
    error: int
    stamp_s: float

    @property
    def error_name(self) -> str:
        return error_name(self.error)


#: Upper bounds of BridgeConfig's enable checks (beyond them a check would pass whatever the joints do).
STANDSTILL_MAX_RAD_S = 0.1
ENABLE_FEEDBACK_MAX_AGE_MAX_S = 5.0


@dataclass(frozen=True)
class BridgeConfig:
    rate_hz: float = 200.0
    #: Model angle (rad) of each joint when its controller reports offset 0 (the user's zeroing pose).
    zero_offset_rad: Sequence[float] = (0.0,) * N_JOINTS
    #: +1 or -1: controller offset = direction * (model angle - zero_offset).
    direction: Sequence[int] = (1,) * N_JOINTS
    #: Per-joint (or one) limits of the motion on the wire; None -> the arm's (velocity_limit_rad_s,
    #: acceleration_limit_rad_s2, jerk_limit_rad_s3). Never above the arm's.
    v_max_rad_s: object | None = None
    a_max_rad_s2: object | None = None
    j_max_rad_s3: object | None = None
    #: disable() while moving: controlled stop, then DISABLE once the reference is at rest and every joint
    #: reports |velocity| <= standstill_rad_s; after this long DISABLE goes out regardless (a warning).
    stop_timeout_s: float = 2.0
    #: Feedback older than this many cycles while streaming -> FAULT.
    feedback_timeout_cycles: int = 3
    heartbeat_hz: float = 50.0
    #: Joint watchdog, sent to every joint before ENABLE.
    watchdog_ms: int = 100
    #: enable() needs feedback from every joint no older than this (joints report at 10 Hz when idle).
    enable_feedback_max_age_s: float = 0.35
    #: enable() waits (up to its timeout) until every joint reports |velocity| <= this.
    standstill_rad_s: float = 0.002
    #: Timeout of one bus.send() -> FAULT "bus error on send"; must be below the loop stall time (100 ms at the
    #: defaults), so that a bus that really blocks is reported as one. Not 10 ms: pyserial (the slcan back end)
    #: checks its write timer after waiting for the GIL and then raises "Write timeout" for data that went out
    #: (a 60 ms garbage collection in the node did that; benchmarks/bench_slcan_write_timeout.py).
    send_timeout_s: float = 0.05
    #: E-STOP frame repeat rate while in ESTOP (the first one goes out at once from estop()).
    estop_repeat_hz: float = 10.0
    #: estop() tries this many sends at once before it raises EstopSendError (then the loop retries each cycle).
    estop_send_attempts: int = 3
    #: How often the loop polls bus.state for bus-off.
    bus_state_poll_hz: float = 10.0
    #: Only for the bus-load warning; the bus itself is opened by open_bus().
    bitrate: int = 1_000_000
    dbc_path: str | None = None
    #: Thresholds of the supervision reflexes (following error, plausibility, standstill, loop, recovery).
    supervision: SupervisionConfig = field(default_factory=SupervisionConfig)


@dataclass(frozen=True)
class CycleReference:
    """What the stream sent in one cycle and what the motion layer expects there (for supervision)."""

    reference: Reference           # motion layer: position, velocity, acceleration (model units)
    setpoint_mdeg: np.ndarray      # the counts on the wire
    stamp_s: float                 # time.monotonic() of the cycle
    cycle: int                     # stream cycles since ENABLE


class CanBridge:
    """Stream set-points to the seven joints of an MRJ-style controller; thread-safe.

    ``bus`` is any python-can bus (the caller owns it and shuts it down); ``arm`` supplies the joint
    limits and the velocity, acceleration and jerk limits. Call ``start()``, then ``enable()``, then
    ``command(q_rad)`` as often as you like (latest target wins: a jerk-limited, time-synchronized move
    from wherever the reference is) or ``follow(path)`` for a timed path (motion.time_path).
    ``disable()`` stops in a controlled way first; ``estop()`` does not wait; ``close()`` disables.
    """

    def __init__(self, bus: can.BusABC, arm, config: BridgeConfig | None = None, log_owner: object | None = None):
        #: What every record this bridge logs carries as LOG_OWNER_ATTR: log_owner (the caller's token, so that
        #: it can route the records from the first one on), else a token of its own; never the bridge (no cycle).
        self.log_owner = log_owner if log_owner is not None else object()
        self._log = logging.LoggerAdapter(log, {LOG_OWNER_ATTR: self.log_owner})
        self._enable_count = 0
        self.bus = bus
        self.arm = arm
        self.config = cfg = config if config is not None else BridgeConfig()
        self.map = JointMap(arm, cfg.zero_offset_rad, cfg.direction)
        rate_hz = float(cfg.rate_hz)
        if not math.isfinite(rate_hz) or rate_hz <= 0:
            raise ValueError(f"rate_hz must be > 0, got {rate_hz}")
        self.period_s = 1.0 / rate_hz
        # Thresholds of the enable checks: a NaN compares False (the check passes), a huge one checks nothing.
        for name, top in (("standstill_rad_s", STANDSTILL_MAX_RAD_S),
                          ("enable_feedback_max_age_s", ENABLE_FEEDBACK_MAX_AGE_MAX_S)):
            value = float(getattr(cfg, name))
            if not 0.0 < value <= top:
                raise ValueError(f"{name} must be in (0, {top:g}], got {value!r}")
        #: The limits of the motion on the wire (what the reflex holds the set-points to).
        self.limits = JointLimits.from_arm(arm, cfg.v_max_rad_s, cfg.a_max_rad_s2, cfg.j_max_rad_s3)
        if np.any(self.limits.velocity_rad_s * self.period_s * MDEG_PER_RAD < 1.0):
            raise ValueError(f"v_max*dt is below one count (0.001 deg) at {rate_hz} Hz; lower the rate")
        self.reflex = WireStepReflex(self.limits.velocity_rad_s, self.limits.acceleration_rad_s2, self.period_s)
        dv, da = self.reflex.planning_margin()
        try:
            #: What the motion generator plans within: the limits less the wire's rounding.
            self.planning_limits = self.limits.reduced(dv, da)
        except ValueError as exc:    # the rounding margin would take more than half of a_max: refused, not capped
            j = int(np.argmin(self.limits.acceleration_rad_s2))      # the joint that sets the rate allowed
            max_rate_hz = rate_hz * math.sqrt(float(self.limits.acceleration_rad_s2.min()) / (2.0 * da))
            raise ValueError(f"a_max of joint {j + 1} ({float(self.limits.acceleration_rad_s2[j]):.4g} rad/s^2) is too "
                             f"low for the wire's rounding at {rate_hz:g} Hz: the motion plans within a_max less one "
                             f"count per dt^2 ({da:.4g} rad/s^2), which needs a_max >= {2.0 * da:.4g} rad/s^2; raise "
                             f"a_max or lower rate_hz to {math.floor(max_rate_hz):g} Hz or less") from exc
        self.motion = MotionGenerator(self.planning_limits, self.period_s, self.map.lower_rad, self.map.upper_rad)
        # Speed limit field of the set-point frame: 0.1 deg/s, rounded down.
        self.speed_limit_deg_s = np.minimum(np.floor(np.rad2deg(self.limits.velocity_rad_s) * 10.0) / 10.0,
                                            SPEED_LIMIT_MAX_DEG_S)
        if not cfg.stop_timeout_s > 0:
            raise ValueError(f"stop_timeout_s must be > 0, got {cfg.stop_timeout_s}")
        if not 1 <= int(cfg.feedback_timeout_cycles) < 128:
            raise ValueError("feedback_timeout_cycles must be 1..127 (the sequence echo is 8 bits)")
        if int(cfg.estop_send_attempts) < 1:
            raise ValueError("estop_send_attempts must be >= 1")
        if not (cfg.heartbeat_hz > 0 and cfg.estop_repeat_hz > 0 and cfg.bus_state_poll_hz > 0):
            raise ValueError("heartbeat_hz, estop_repeat_hz and bus_state_poll_hz must be > 0")
        wd = int(cfg.watchdog_ms)
        if not WATCHDOG_MS_RANGE[0] <= wd <= WATCHDOG_MS_RANGE[1]:
            raise ValueError(f"watchdog_ms must be in {WATCHDOG_MS_RANGE}, got {wd}")
        slowest_s = max(self.period_s, 1.0 / cfg.heartbeat_hz)
        if wd / 1000.0 < 2.0 * slowest_s:
            raise ValueError(f"watchdog_ms={wd} is shorter than two stream/heartbeat periods "
                             f"({2000.0 * slowest_s:.1f} ms); the joints would trip while the host is fine")
        load = stream_bus_load(cfg.rate_hz, cfg.heartbeat_hz, cfg.bitrate)
        if load > 0.8:
            self._log.warning("stream at %.0f Hz needs %.0f%% of a %d bit/s bus: feedback will be late on a real bus",
                              cfg.rate_hz, 100 * load, cfg.bitrate)
        self.codec = MrjCodec(cfg.dbc_path)
        self._n_stale = int(cfg.feedback_timeout_cycles)
        sup = cfg.supervision
        #: Following error, plausibility, sequence echo, data age, standstill (supervision.py). The joints' own
        #: velocity limits (the arm's) bound the plausible motion, whatever the wire is limited to.
        self.supervisor = Supervisor(sup, self.period_s, self._n_stale, arm.velocity_limit_rad_s,
                                     self.map.lower_rad, self.map.upper_rad)
        #: Loop supervision: no completed cycle for this many periods while ENABLED -> FAULT.
        self.loop_stall_periods = (int(sup.loop_stall_periods) if sup.loop_stall_periods is not None
                                   else max(2, int(wd / 1000.0 / self.period_s)))
        self._stall_limit_s = self.loop_stall_periods * self.period_s
        if not 0 < cfg.send_timeout_s < self._stall_limit_s:
            raise ValueError(f"send_timeout_s must be > 0 and below the loop stall time ({self._stall_limit_s:g} s, "
                             f"from watchdog_ms or loop_stall_periods), got {cfg.send_timeout_s}")
        # The stream objects of normal operation; recovery mode (enable(recovery=True)) swaps in slow ones.
        self._normal_stream = (self.map, self.motion, self.reflex, self.speed_limit_deg_s)
        self._stream_map = self.map
        self._recovery = False

        self._lock = threading.RLock()
        self._tx_lock = threading.Lock()
        self._op_lock = threading.Lock()  # one blocking operation (enable, ...) at a time
        self._cond = threading.Condition(self._lock)
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []

        self._state = BridgeState.DISABLED
        self._last_fault: str | None = None
        self._disable_pending = False
        self._estop_latched = False
        self._started = False

        nan7 = np.full(N_JOINTS, np.nan)
        self._fb_mdeg = np.zeros(N_JOINTS, dtype=np.int64)
        self._fb_pos = nan7.copy()
        self._fb_vel = nan7.copy()
        self._fb_stamp = np.full(N_JOINTS, -np.inf)
        self._fb_rx = np.zeros(N_JOINTS, dtype=np.int64)  # reception index of the latest feedback
        self._rx_index = 0
        self._fb_status: list[Feedback | None] = [None] * N_JOINTS
        self._acks: dict[int, tuple[Ack, float]] = {}
        self._cmd_seq = 0
        self._sp_seq = 0
        self._hb_counter = 0
        self._estop_counter = 0
        self._last_sp = np.zeros(N_JOINTS, dtype=np.int64)
        self._first_pending = False
        self._stopping = False               # disable() waits for a controlled stop
        self._pending_target: np.ndarray | None = None   # command() -> planned at the next cycle
        self._last_refusal: str | None = None
        self._enabled_cycles = 0
        self._last_cycle: CycleReference | None = None
        self._sp_valid = False
        self._cycle_sends: collections.deque = collections.deque(maxlen=self._n_stale)
        self._pending_setpoints: tuple | None = None     # (seq, cycle, q_rad) of the frames _cycle sends
        self._stats = collections.Counter()
        self._max_period_s = 0.0
        self._atexit = None
        self._last_fault_t: float | None = None
        self._last_tx_error = ""
        self._estop_unsent = False
        self._loop_tick_t = time.monotonic()
        self._loop_where = ""
        self._stall_reported = False
        self._foreign_host_t = -math.inf
        self._bus_clock = BusClock()
        self._zero_unconfirmed: str | None = None

    # Public state ------------------------------------------------------------------------------
    @property
    def state(self) -> BridgeState:
        with self._lock:
            return self._state

    @property
    def last_fault(self) -> str | None:
        with self._lock:
            return self._last_fault

    @property
    def last_fault_time_s(self) -> float | None:
        """time.monotonic() when the bridge entered its current FAULT / ESTOP (None when not faulted)."""
        with self._lock:
            return self._last_fault_t

    @property
    def zero_offset_rad(self) -> np.ndarray:
        """Model angle of each joint where its controller reports offset 0 (changes with set_zero())."""
        with self._lock:
            return self.map.zero_offset_rad.copy()

    @property
    def recovery(self) -> bool:
        """True while ENABLED in recovery mode (enable(recovery=True))."""
        with self._lock:
            return self._recovery and self._state is BridgeState.ENABLED

    def loop_alive(self) -> bool:
        """The stream loop completed a cycle within the last loop_stall_periods periods."""
        return self._started and self._state is not BridgeState.CLOSED and (
            time.monotonic() - self._loop_tick_t <= self._stall_limit_s)

    @property
    def stats(self) -> dict:
        with self._lock:
            out = dict(self._stats)
            out.setdefault("frames_sent", 0)
            out.setdefault("frames_received", 0)
            out.setdefault("frames_rejected", 0)
            out["max_period_s"] = self._max_period_s
            return out

    def measured(self) -> Measured:
        with self._lock:
            return Measured(self._fb_pos.copy(), self._fb_vel.copy(), self._fb_stamp.copy())

    def joint_status(self) -> tuple:
        """Last reported status bits per joint (None where a joint has not reported)."""
        with self._lock:
            return tuple(None if fb is None else JointStatus(fb.enabled, fb.zeroed, fb.limit, fb.watchdog,
                                                             fb.estop, fb.fault, fb.error,
                                                             float(self._fb_stamp[i]))
                         for i, fb in enumerate(self._fb_status))

    def commanded(self) -> np.ndarray:
        """Last set-point put on the wire, model radians (NaN before the first one)."""
        with self._lock:
            if not self._sp_valid:
                return np.full(N_JOINTS, np.nan)
            return self.map.to_model(self._last_sp)

    def reference(self) -> CycleReference | None:
        """The latest cycle: the motion layer's reference (expected position, velocity, acceleration) and
        the set-point sent for it. None before the first set-point after ENABLE. A supervision layer reads
        this every cycle to compare with the feedback (following error, plausibility)."""
        with self._lock:
            return self._last_cycle

    def motion_mode(self) -> Mode:
        """What the motion layer is doing (HOLD when at rest)."""
        with self._lock:
            return self.motion.mode

    def wait_motion_done(self, path_id: int | None = None, timeout_s: float | None = None) -> bool:
        """Wait until the motion is at rest (or, with path_id, until that path is no longer running).
        Returns False on timeout or when streaming stopped (not ENABLED)."""
        def finished():
            if path_id is None:
                return self.motion.at_rest and self._pending_target is None
            return self._running_path_id() != path_id
        with self._lock:
            self._cond.wait_for(lambda: self._state is not BridgeState.ENABLED or finished(), timeout_s)
            return self._state is BridgeState.ENABLED and finished()

    @property
    def enable_count(self) -> int:
        """How many times the bridge has entered ENABLED: a caller holding work from before can tell that a
        disable, fault or E-STOP (and an enable) came in between, even where the state reads ENABLED again."""
        with self._lock:
            return self._enable_count

    def path_finished(self, path_id: int) -> bool:
        """Path `path_id` was streamed to its last sample (not stopped, replaced or cut short)."""
        with self._lock:
            return self.motion.last_finished_path_id == path_id

    def path_progress(self, path_id: int) -> int | None:
        """Index of the sample of path `path_id` streamed last; -1 while it approaches its start; None when
        it is not running (finished, replaced, stopped)."""
        with self._lock:
            ref = self.motion.reference()
            if ref.path_id != path_id:
                return None
            return -1 if ref.path_sample is None else int(ref.path_sample)

    def _running_path_id(self) -> int | None:
        return self.motion.reference().path_id

    # Lifecycle ---------------------------------------------------------------------------------
    def start(self) -> CanBridge:
        with self._lock:
            if self._state is BridgeState.CLOSED:
                raise BridgeError("bridge is closed")
            if self._started:
                return self
            self._started = True
        self._loop_tick_t = time.monotonic()
        self._threads = [threading.Thread(target=self._loop, name="can-bridge", daemon=True),
                         threading.Thread(target=self._monitor, name="can-bridge-monitor", daemon=True)]
        for t in self._threads:
            t.start()
        ref = weakref.ref(self)

        def _close_at_exit():
            bridge = ref()
            if bridge is not None:
                bridge.close()
        self._atexit = _close_at_exit
        atexit.register(_close_at_exit)
        return self

    def close(self, timeout_s: float = 1.0) -> None:
        """Stop streaming, send DISABLE to every joint (best effort) and stop the stream thread. No controlled
        stop here: call disable() first for one."""
        with self._lock:
            if self._state is BridgeState.CLOSED:
                return
            self._state = BridgeState.CLOSED
            self._cond.notify_all()
        self._stop.set()
        for t in self._threads:
            if t is not threading.current_thread():
                t.join(timeout_s)
        self._mrj_disable_broadcast(lock_timeout_s=0.2, send_unlocked_on_timeout=True)
        self._send_frame(Heartbeat(self._hb_counter, HostState.CLOSED), fault_on_error=False, lock_timeout_s=0.2)
        if self._atexit is not None:
            atexit.unregister(self._atexit)
            self._atexit = None
        if not any(t.is_alive() for t in self._threads if t is not threading.current_thread()):
            with self._lock:
                self.motion.release()  # CLOSED, and no stream thread left to step it

    def __enter__(self) -> CanBridge:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.close()

    # Commands ----------------------------------------------------------------------------------
    def command(self, q_rad) -> None:
        """Set a new target (model radians, joints 1..7), latest wins. At the next cycle the motion layer plans
        a move there from the current reference (position, velocity, acceleration), all joints arriving
        together, within the planning limits; targets arriving faster than the stream rate are conflated
        (stats["targets_conflated"]), so a caller's rate never costs the stream more than one plan a cycle.

        Raises ValueError (not 7 real numbers: a (7,) integer / float array or a sequence of 7 reals, never
        converted from bool, complex, strings or another shape; or not finite), LimitError (outside the limits),
        BridgeError (not ENABLED, or stopping); nothing changes then. A target whose move from the current
        motion would swing outside the limits while braking is refused at planning: the motion in progress goes
        on, a warning is logged and stats["targets_refused"] / last_refusal say so.
        """
        q = self.map.validate(q_rad)
        with self._lock:
            self._require_streaming("command")
            if self._pending_target is not None:
                self._stats["targets_conflated"] += 1
            self._pending_target = q.copy()
            self._stats["commands"] += 1
            self._cond.notify_all()

    @property
    def last_refusal(self) -> str | None:
        """Why the latest refused target was refused at planning (None if none was)."""
        with self._lock:
            return self._last_refusal

    def follow(self, path: SampledPath) -> int:
        """Stream a timed path (motion.time_path, sampled at this bridge's period): a jerk-limited approach to
        its first sample if the reference is elsewhere, then one sample per cycle. Replaces any move or path in
        progress. Returns the path id for path_progress() / wait_motion_done().

        Raises TypeError (not a SampledPath), ValueError / LimitError (wrong period, samples outside the limits or
        beyond v_max / a_max, including the steps from rest onto its first sample and off its last), BridgeError
        (not ENABLED, or stopping). Nothing changes then.
        """
        if not isinstance(path, SampledPath):
            raise TypeError(f"follow() needs a SampledPath (motion.time_path), got {type(path).__name__}")
        q = np.asarray(path.q_rad, dtype=float)
        if q.ndim != 2 or q.shape[1] != N_JOINTS or not np.all(np.isfinite(q)):
            raise ValueError(f"path samples must be (M, {N_JOINTS}) finite joint angles")
        out = (q < self.map.lower_rad) | (q > self.map.upper_rad)
        if out.any():
            k, j = np.argwhere(out)[0]
            raise LimitError(f"path sample {k} outside the joint limits (joint {j + 1})")
        with self._lock:
            self._require_streaming("follow a path")
            if self._recovery:
                raise BridgeError("recovery mode: only command() moves back into range; disable() and enable() "
                                  "normally to follow paths")
            path_id = self.motion.follow(path)
            self._pending_target = None
            self._stats["paths"] += 1
            self._cond.notify_all()
            return path_id

    def stop_motion(self) -> float:
        """Controlled stop (within a_max, never past a joint limit or v_max; see MotionGenerator.stop) of whatever
        moves; stays ENABLED, holding where it stops.
        Returns the stop's duration (s). For a cancelled path or target."""
        with self._lock:
            self._require_streaming("stop")
            self._pending_target = None
            duration = self.motion.stop()
            self._cond.notify_all()
            return duration

    def _require_streaming(self, what: str) -> None:
        """Caller holds _lock."""
        if self._state is not BridgeState.ENABLED:
            raise BridgeError(f"cannot {what} in state {self._state.name}"
                              + (f" ({self._last_fault})" if self._last_fault else ""))
        if self._stopping:
            raise BridgeError(f"cannot {what}: stopping for disable")
        gap = time.monotonic() - self._loop_tick_t
        if gap > self._stall_limit_s:
            raise BridgeError(f"cannot {what}: loop supervision: the stream loop has not run for "
                              f"{1000 * gap:.0f} ms{' (' + self._loop_where + ')' if self._loop_where else ''}")

    def estop(self) -> None:
        """E-STOP: the frame goes out from this thread at once, then repeats until clear_fault().

        If the bus refuses the frame, estop() tries again at once (estop_send_attempts in all) and then raises
        EstopSendError: E-STOP stays latched and the stream loop tries every cycle until a frame goes out, but
        the caller must know that the joints have not been told yet."""
        with self._lock:
            if self._state is BridgeState.CLOSED:
                raise BridgeError("bridge is closed")
            if self._state is not BridgeState.ESTOP or self._last_fault_t is None:
                self._last_fault_t = time.monotonic()
            self._state = BridgeState.ESTOP
            self.supervisor.stop()                     # streaming stops here too, as in _enter_estop
            self._estop_latched = True
            self._last_fault = "E-STOP requested by host"
            self._estop_counter = (self._estop_counter + 1) & 0xFF
            counter = self._estop_counter
            self._cond.notify_all()
        attempts = int(self.config.estop_send_attempts)
        for attempt in range(attempts):
            # E-STOP must not wait behind a stuck stream thread: after one period, send regardless.
            if self._mrj_estop_frame(counter, lock_timeout_s=self.period_s, send_unlocked_on_timeout=True):
                with self._lock:
                    self._estop_unsent = False
                    if attempt:
                        self._stats["estop_send_retries"] += attempt
                return
        with self._lock:
            self._estop_unsent = True
            self._stats["estop_send_retries"] += attempts - 1
            self._stats["estop_send_failures"] += 1
            self._last_fault = (f"E-STOP requested by host; E-STOP send: the frame could not be sent "
                                f"({attempts} attempts, {self._last_tx_error or 'TX lock held'}); retrying every "
                                "cycle")
            reason = self._last_fault
        self._log.error("CAN bridge: %s", reason)
        raise EstopSendError(reason)

    def enable(self, timeout_s: float = 1.0, recovery: bool = False) -> None:
        """DISABLED -> ENABLED: confirm a standstill of every joint (fresh, healthy, zeroed, >= standstill_samples
        samples that agree), set the watchdog (each joint must echo it), ENABLE, check that each joint's report
        after ENABLE agrees with its standstill, and start streaming from there. Raises BridgeError when any of it
        fails; the joints are disabled again then.

        A joint measured outside its limits is refused, unless recovery=True: then the whole stream runs at
        supervision.recovery_speed_fraction of the limits, the range of the parked joints is widened to where
        they stand (never further out), command() targets must lie inside the limits, and follow() is refused,
        until disable()."""
        deadline = time.monotonic() + float(timeout_s)
        with self._op_lock:
            with self._lock:
                self._require_running()
                if self._state is not BridgeState.DISABLED:
                    raise BridgeError(f"cannot enable in state {self._state.name}"
                                      + (f" ({self._last_fault})" if self._last_fault else ""))
                if self._zero_unconfirmed:
                    raise BridgeError(f"cannot enable: {self._zero_unconfirmed}; run set_zero() again")
                self._require_one_master("enable")
            q_still = self._wait_standstill_samples(deadline, "enable")
            with self._lock:
                for j in JOINTS:
                    fb = self._fb_status[j - 1]
                    if fb.fault or fb.estop or fb.limit:
                        raise BridgeError(f"joint {j}: reports {'E-STOP' if fb.estop else 'fault'} "
                                          f"(error {error_name(fb.error)}); call clear_fault()")
                    if not fb.zeroed:
                        raise BridgeError(f"joint {j}: not zeroed; call set_zero() first")
                inside = self.map.wire_within_limits(self._fb_mdeg)
                if not inside.all() and not recovery:
                    j = int(np.argmin(inside)) + 1
                    lo, hi = np.degrees(self.map.lower_rad[j - 1]), np.degrees(self.map.upper_rad[j - 1])
                    raise BridgeError(
                        f"joint {j}: measured {math.degrees(self._fb_pos[j - 1]):.3f} deg is outside the joint limits "
                        f"[{lo:.3f}, {hi:.3f}] deg; enable(recovery=True) moves it back at "
                        f"{100 * self.config.supervision.recovery_speed_fraction:.0f} % of the limits")
            # 2. watchdog, then ENABLE, each acknowledged by every joint.
            try:
                acked = self._mrj_enable_handshake(deadline)
                self._finish_enable(acked, deadline, q_still, recovery)
            except BaseException:
                self._mrj_disable_broadcast()      # some joints may have enabled: take them all down again
                raise

    def _require_one_master(self, what: str) -> None:
        """Caller holds _lock."""
        quiet_s = self.config.supervision.second_host_quiet_s
        ago = time.monotonic() - self._foreign_host_t
        if ago < quiet_s:
            raise BridgeError(f"cannot {what}: second host: another host sent frames on the bus {ago:.2f} s ago "
                              f"(this bridge must be the only master; quiet for {quiet_s:.1f} s first)")

    def _wait_standstill_samples(self, deadline: float, what: str) -> np.ndarray:
        """Wait (until deadline) for a confirmed standstill of every joint; return its model positions. Raises
        BridgeError (a joint with no fresh feedback at all is a FAULT, as before)."""
        max_age = self.config.enable_feedback_max_age_s
        still = self.config.standstill_rad_s
        sup = self.supervisor
        with self._lock:
            self._cond.wait_for(lambda: self._state is not BridgeState.DISABLED or sup.standstill(
                time.monotonic(), max_age, still)[0] is not None, max(0.0, deadline - time.monotonic()))
            self._require_state(BridgeState.DISABLED, what)
            age = time.monotonic() - self._fb_stamp
            missing = [j for j in JOINTS if not age[j - 1] <= max_age]
            if missing:
                self._enter_fault(f"joint {missing[0]}: no feedback (missing joint(s) {missing})")
                raise BridgeError(self._last_fault)
            q, why = sup.standstill(time.monotonic(), max_age, still)
            if q is None:
                raise BridgeError(f"{what} refused: standstill: no confirmed standstill: {why}")
            return q

    def _finish_enable(self, acked: np.ndarray, deadline: float, q_still: np.ndarray | None = None,
                       recovery: bool = False) -> None:
        # 3. the first set-point is the position measured after the joint acknowledged ENABLE.
        with self._lock:
            ok = self._cond.wait_for(lambda: self._state is not BridgeState.DISABLED or np.all(
                self._fb_rx > acked), max(0.0, deadline - time.monotonic()))
            if self._state is BridgeState.DISABLED and not ok:
                late = [j for j in JOINTS if not self._fb_rx[j - 1] > acked[j - 1]]
                self._enter_fault(f"joint {late[0]}: no feedback after ENABLE")
            if self._state is not BridgeState.DISABLED:
                self._disable_pending = True
                raise BridgeError(f"enable aborted: {self._state.name} ({self._last_fault})")
            not_on = [j for j in JOINTS if not self._fb_status[j - 1].enabled]
            if not_on:
                self._enter_fault(f"joint {not_on[0]}: acknowledged ENABLE but reports disabled")
                raise BridgeError(self._last_fault)
            q_now = self.map.to_model(self._fb_mdeg)
            if q_still is not None:
                why = self.supervisor.agrees(q_still, q_now)
                if why:          # a glitch, or the joint moved: never stream from a position nobody confirmed
                    self._stats["enable_refused_standstill"] += 1
                    raise BridgeError(f"ENABLE refused: {why}")
            self._select_stream(recovery, q_now)
            if not self._stream_map.wire_within_limits(self._fb_mdeg).all():
                self._enter_fault("a joint moved outside the limits while enabling")
                raise BridgeError(self._last_fault)
            self._last_sp = self._fb_mdeg.copy()
            self.motion.reset(self.map.to_model(self._last_sp))
            self._pending_target = None
            self.reflex.reset(self._last_sp)
            self.supervisor.start(q_now, [fb.seq for fb in self._fb_status], time.monotonic(),
                                  self._stream_map.lower_rad, self._stream_map.upper_rad,
                                  np.deg2rad(self.speed_limit_deg_s))
            self._last_cycle = None
            self._enabled_cycles = 0
            self._stopping = False
            self._first_pending = True
            self._cycle_sends.clear()
            self._state = BridgeState.ENABLED
            self._enable_count += 1
            self._last_fault = None
            self._last_fault_t = None
            self._cond.notify_all()
        if self._recovery:
            lo_deg, hi_deg = np.degrees(self._stream_map.lower_rad), np.degrees(self._stream_map.upper_rad)
            self._log.warning("CAN bridge ENABLED in recovery mode: %.0f %% of the limits, range widened to %s deg",
                              100 * self.config.supervision.recovery_speed_fraction,
                              [f"[{a:.2f}, {b:.2f}]" for a, b in zip(lo_deg, hi_deg, strict=True)])

    def _select_stream(self, recovery: bool, q_rad: np.ndarray) -> None:
        """Caller holds _lock. The map, motion generator, reflex and speed field of this stream: the normal ones,
        or in recovery mode slow ones whose range reaches the parked joints (two counts of slack) and no further."""
        self._recovery = bool(recovery)
        if not recovery:
            self._stream_map, self.motion, self.reflex, self.speed_limit_deg_s = self._normal_stream
            return
        f = self.config.supervision.recovery_speed_fraction
        slack = 2 * RAD_PER_MDEG
        lo = np.minimum(self.map.lower_rad, q_rad - slack)
        hi = np.maximum(self.map.upper_rad, q_rad + slack)
        slow = JointLimits(self.limits.velocity_rad_s * f, self.limits.acceleration_rad_s2 * f,
                           self.limits.jerk_rad_s3 * f)
        self._stream_map = JointMap(types.SimpleNamespace(lower_rad=lo, upper_rad=hi), self.map.zero_offset_rad,
                                    self.map.direction)
        # The reflex holds the wire to the slow velocity; its acceleration bound stays the normal one (a tenth of
        # it is below the wire's rounding), the slow acceleration is the planner's.
        self.reflex = WireStepReflex(slow.velocity_rad_s, self.limits.acceleration_rad_s2, self.period_s)
        self.motion = MotionGenerator(slow, self.period_s, lo, hi)
        self.speed_limit_deg_s = np.floor(np.rad2deg(slow.velocity_rad_s) * 10.0) / 10.0

    def disable(self, timeout_s: float = 0.5) -> None:
        """Controlled stop, then DISABLE every joint (they brake and hold).

        While ENABLED: the motion layer stops within a_max and j_max (streaming goes on), and DISABLE goes out
        once the reference is at rest and every joint reports standstill, or after config.stop_timeout_s
        (logged, counted in stats["stop_timeouts"]). timeout_s bounds the wait for the acknowledgements. In
        FAULT/ESTOP the DISABLE frames are sent at once but the state stays until clear_fault().
        """
        with self._op_lock:
            with self._lock:
                self._require_running()
                stop = self._state is BridgeState.ENABLED
                if stop:
                    self._stopping = True
                    self._pending_target = None
                    try:
                        self.motion.stop()
                    except MotionError as exc:         # no stop could be planned: the arm is disabled at once
                        self._enter_fault(f"controlled stop could not be planned ({exc}); disabling at once")
                        stop = False
                    self._cond.notify_all()
            if stop:
                self._wait_standstill(self.config.stop_timeout_s)
            deadline = time.monotonic() + float(timeout_s)
            with self._lock:
                self._stopping = False
                if self._state is BridgeState.ENABLED:
                    self._state = BridgeState.DISABLED
                    self._cond.notify_all()
                keep = self._state
            if keep is not BridgeState.DISABLED:
                self._mrj_disable_broadcast()
                return
            self._command_all(CommandCode.DISABLE, deadline)

    def _wait_standstill(self, timeout_s: float) -> None:
        """Wait until the reference is at rest and every joint reports |v| <= standstill (or streaming ends)."""
        still = self.config.standstill_rad_s

        def stopped():
            return self._state is not BridgeState.ENABLED or (
                self.motion.at_rest and self._last_cycle is not None and self._last_cycle.reference.mode is Mode.HOLD
                and bool(np.all(np.abs(self._fb_vel) <= still)))
        with self._lock:
            if not self._cond.wait_for(stopped, timeout_s):
                self._stats["stop_timeouts"] += 1
                self._log.warning("CAN bridge: controlled stop not at standstill after %.2f s (reference %s, joint "
                                  "velocities %s rad/s); disabling anyway", timeout_s, self.motion.mode.name,
                                  np.round(self._fb_vel, 4).tolist())

    def clear_fault(self, timeout_s: float = 1.0) -> None:
        """FAULT/ESTOP -> DISABLED: send CLEAR_FAULT (and DISABLE) to every joint and wait for the
        acknowledgements. Raises BridgeError if a joint does not confirm."""
        deadline = time.monotonic() + float(timeout_s)
        with self._op_lock:
            with self._lock:
                self._require_running()
                if self._state not in (BridgeState.FAULT, BridgeState.ESTOP, BridgeState.DISABLED):
                    raise BridgeError(f"cannot clear faults in state {self._state.name}")
                self._estop_latched = False  # stop repeating E-STOP before the joints are cleared
                self._disable_pending = False
            self._mrj_clear_faults(deadline)
            with self._lock:
                if self._state is BridgeState.CLOSED:
                    raise BridgeError("bridge closed while clearing faults")
                if self._estop_latched:
                    raise BridgeError("E-STOP requested again while clearing faults")
                self._state = BridgeState.DISABLED
                self._last_fault = None
                self._last_fault_t = None
                self._cond.notify_all()

    def set_zero(self, joints: Sequence[int] | None = None, pose_model_rad=None, timeout_s: float = 1.0) -> None:
        """Zero the given joints (default all) where they stand. DISABLED and at a confirmed standstill only.

        What zeroing means: each joint's controller stores its current position as its zero (it reports offset 0
        there from now on), and the bridge's zero_offset_rad for that joint becomes the model angle of this pose,
        so both sides agree and the limits stay in the model frame. That angle is pose_model_rad (7 angles, the
        pose the arm is known to be in: a calibration), or by default the measured model angle (re-zeroing in
        place: nothing moves in the model frame). The new zero_offset_rad is logged and in zero_offset_rad; put
        it in the configuration (can.zero_offset_rad) for the next start.

        Refused (BridgeError, nothing changed) when a joint is not at a confirmed standstill, the pose is outside
        the limits, or a joint rejects SET_ZERO (the controller refuses while moving too). A joint that
        acknowledges but does not then report offset 0 leaves the bridge unable to enable until set_zero()
        succeeds.
        """
        deadline = time.monotonic() + float(timeout_s)
        joints = tuple(JOINTS if joints is None else (int(j) for j in joints))
        if not joints or any(j not in JOINTS for j in joints):
            raise ValueError(f"joints must be numbers in 1..{N_JOINTS}, got {joints}")
        pose = None if pose_model_rad is None else self.map.validate(pose_model_rad)
        with self._op_lock:
            with self._lock:
                self._require_running()
                if self._state is not BridgeState.DISABLED:
                    raise BridgeError(f"set_zero needs DISABLED, state is {self._state.name}")
            q_still = self._wait_standstill_samples(deadline, "set_zero")
            zero = self.map.zero_offset_rad.copy()
            for j in joints:
                zero[j - 1] = (q_still if pose is None else pose)[j - 1]
            new_map = JointMap(self.arm, zero, self.map.direction)   # ValueError before anything is sent
            acked, acks = self._mrj_set_zero(joints, deadline)
            took = [j for j in joints if acks[j].result == AckResult.OK]
            with self._lock:
                if took:
                    # The controllers that acknowledged store the zero at this pose now: the map follows them.
                    keep = self.map.zero_offset_rad.copy()
                    keep[[j - 1 for j in took]] = zero[[j - 1 for j in took]]
                    self._set_map(JointMap(self.arm, keep, self.map.direction) if len(took) < len(joints)
                                  else new_map)
                # Feedback with the new zero, so that measured() is in the new frame and the zero is confirmed.
                self._cond.wait_for(lambda: all(self._fb_rx[j - 1] > acked[j - 1] for j in took),
                                    max(0.0, deadline - time.monotonic()))
                tol_counts = self.config.supervision.standstill_agreement_rad * MDEG_PER_RAD
                off = [j for j in took if not (self._fb_rx[j - 1] > acked[j - 1]
                                               and abs(int(self._fb_mdeg[j - 1])) <= tol_counts)]
                if off:
                    j = off[0]
                    self._zero_unconfirmed = (f"zeroing: joint {j} acknowledged SET_ZERO but reports offset "
                                              f"{int(self._fb_mdeg[j - 1])} counts, not 0")
                    raise BridgeError(self._zero_unconfirmed)
                self._zero_unconfirmed = None
                zero_now = self.map.zero_offset_rad.tolist()
            self._log.info("CAN bridge: joints %s zeroed; zero_offset_rad is now %s (set can.zero_offset_rad to keep "
                           "it)", took, [round(z, 9) for z in zero_now])
            rejected = [j for j in joints if j not in took]
            if rejected:
                j = rejected[0]
                raise BridgeError(f"joint {j}: SET_ZERO rejected ({_ack_result_name(acks[j].result)}, error "
                                  f"{error_name(acks[j].error)}); joints {took} were zeroed")

    def _set_map(self, new_map: JointMap) -> None:
        """Caller holds _lock, DISABLED: a new angle map (after set_zero); samples in the old frame are dropped."""
        self.map = new_map
        self._normal_stream = (new_map,) + self._normal_stream[1:]
        self._stream_map = new_map
        self._fb_pos = np.where(np.isfinite(self._fb_pos), new_map.to_model(self._fb_mdeg), np.nan)
        self.supervisor.forget_samples()

    # MRJ-specific sequences (config/mrj_style.dbc, docs/can_protocol.md) -----------------------------
    def _mrj_enable_handshake(self, deadline: float) -> np.ndarray:
        """SET_WATCHDOG_MS (the joints trip without set-points for that long once enabled), each joint echoing
        the value it applied (watchdog echo: a different one refuses ENABLE), then ENABLE, each acknowledged by
        every joint. Returns the reception index of each joint's ENABLE acknowledgement."""
        wd = int(self.config.watchdog_ms)
        _, acks = self._command_all(CommandCode.SET_WATCHDOG_MS, deadline, arg=wd, reject_raises=True)
        for n in JOINTS:
            if int(acks[n].arg) != wd:
                with self._lock:
                    self._stats["watchdog_echo_mismatch"] += 1
                raise BridgeError(f"ENABLE refused: watchdog echo: joint {n} applied SET_WATCHDOG_MS "
                                  f"{int(acks[n].arg)} ms, {wd} ms were requested")
        return self._command_all(CommandCode.ENABLE, deadline)

    def _mrj_set_zero(self, joints: Sequence[int], deadline: float) -> tuple[np.ndarray, dict]:
        """SET_ZERO with its magic byte (a joint refuses a SET_ZERO without it, or while it moves), acknowledged
        per joint. Returns (reception indices, {joint: Ack}); a rejection does not raise."""
        return self._command_all(CommandCode.SET_ZERO, deadline, magic=SET_ZERO_MAGIC, joints=joints,
                                 reject_raises=False)

    def _mrj_clear_faults(self, deadline: float) -> None:
        """CLEAR_FAULT, then DISABLE, to every joint, whatever the bridge state meanwhile."""
        self._command_all(CommandCode.CLEAR_FAULT, deadline, require_state=False)
        self._command_all(CommandCode.DISABLE, deadline, require_state=False)

    def _mrj_disable_broadcast(self, lock_timeout_s: float = -1, send_unlocked_on_timeout: bool = False) -> None:
        """DISABLE to every joint, not waiting for acknowledgements (best effort: bus errors do not fault)."""
        seq = self._next_cmd_seq()
        for n in JOINTS:
            self._send_frame(Command(n, CommandCode.DISABLE, seq), fault_on_error=False,
                             lock_timeout_s=lock_timeout_s, send_unlocked_on_timeout=send_unlocked_on_timeout)

    def _mrj_disable_frames(self) -> list[can.Message]:
        """The DISABLE broadcast as encoded frames, for the stream loop (caller holds _lock)."""
        self._cmd_seq = (self._cmd_seq + 1) & 0xFF
        return [self.codec.encode(Command(n, CommandCode.DISABLE, self._cmd_seq)) for n in JOINTS]

    def _mrj_estop_frame(self, counter: int, lock_timeout_s: float = -1,
                         send_unlocked_on_timeout: bool = False) -> bool:
        """One E-STOP frame (every joint stops on any E-STOP frame); repeated by the loop while latched."""
        return self._send_frame(Estop(counter, 0), fault_on_error=False, lock_timeout_s=lock_timeout_s,
                                send_unlocked_on_timeout=send_unlocked_on_timeout)

    # Internals: commands and acks ---------------------------------------------------------------
    def _require_running(self) -> None:
        if self._state is BridgeState.CLOSED:
            raise BridgeError("bridge is closed")
        if not self._started:
            raise BridgeError("bridge not started; call start() first")

    def _require_state(self, state: BridgeState, what: str) -> None:
        if self._state is not state:
            raise BridgeError(f"{what} aborted: state is {self._state.name}"
                              + (f" ({self._last_fault})" if self._last_fault else ""))

    def _next_cmd_seq(self) -> int:
        with self._lock:
            self._cmd_seq = (self._cmd_seq + 1) & 0xFF
            return self._cmd_seq

    def _command_all(self, code: CommandCode, deadline: float, arg: int = 0, magic: int = 0,
                     joints: Sequence[int] = JOINTS, require_state: bool = True, reject_raises: bool | None = None):
        """Send one command to the joints and wait for every acknowledgement. Returns, per joint,
        the reception index of its acknowledgement (0 for joints not addressed). Raises BridgeError
        naming the first joint that failed (no acknowledgement, or a rejection).

        With reject_raises given, returns (indices, {joint: Ack}) instead, and with reject_raises=False a
        rejection does not raise (the caller reads each Ack's result)."""
        seq = self._next_cmd_seq()
        for n in joints:
            if not self._send_frame(Command(n, code, seq, magic, arg), fault_on_error=False):
                raise BridgeError(f"joint {n}: cannot send {code.name} (bus error)")
        start_state = self.state

        def done():
            if require_state and self._state is not start_state:
                return True
            return all(n in self._acks and self._acks[n][0].seq == seq and self._acks[n][0].cmd == code
                       for n in joints)
        with self._lock:
            self._cond.wait_for(done, max(0.0, deadline - time.monotonic()))
            if self._state is BridgeState.CLOSED or (require_state and self._state is not start_state):
                raise BridgeError(f"{code.name} aborted: state is {self._state.name}"
                                  + (f" ({self._last_fault})" if self._last_fault else ""))
            acked = np.zeros(N_JOINTS, dtype=np.int64)
            acks = {}
            for n in joints:
                got = self._acks.get(n)
                if got is None or got[0].seq != seq or got[0].cmd != code:
                    if code is not CommandCode.DISABLE and self._state is BridgeState.DISABLED:
                        self._enter_fault(f"joint {n}: no acknowledgement of {code.name}")
                    raise BridgeError(f"joint {n}: no acknowledgement of {code.name}")
                ack, rx_index = got
                if ack.result != AckResult.OK and reject_raises is not False:
                    raise BridgeError(f"joint {n}: {code.name} rejected ({_ack_result_name(ack.result)}, error "
                                      f"{error_name(ack.error)})")
                acked[n - 1] = rx_index
                acks[n] = ack
            return acked if reject_raises is None else (acked, acks)

    # Internals: faults -------------------------------------------------------------------------
    def _enter_fault(self, reason: str) -> None:
        """Caller holds _lock. ESTOP stays ESTOP (more severe); in FAULT the first reason is kept (the cause;
        what follows from it is logged and counted)."""
        if self._state is BridgeState.CLOSED:
            return
        self._stats["faults"] += 1
        if self._state not in (BridgeState.ESTOP, BridgeState.FAULT):
            self._state = BridgeState.FAULT
            self._last_fault = reason
            self._last_fault_t = time.monotonic()
            self.supervisor.stop()
        self._disable_pending = True
        self._cond.notify_all()
        self._log.error("CAN bridge FAULT: %s", reason)

    def _enter_estop(self, reason: str, now: float) -> None:
        """Caller holds _lock. An E-STOP the joints acted on without this host (an E-STOP frame from another node,
        a joint reporting Fb_Estop): ESTOP, streaming stops, DISABLE goes out. One place, so that both keep the
        same books (last_fault_time_s, the supervisor's streaming flag)."""
        self._state = BridgeState.ESTOP
        self._last_fault = reason
        self._last_fault_t = now
        self._disable_pending = True
        self.supervisor.stop()
        self._cond.notify_all()
        self._log.error("CAN bridge ESTOP: %s", reason)

    def _fault(self, reason: str) -> None:
        with self._lock:
            self._enter_fault(reason)

    def _send_frame(self, frame, fault_on_error: bool = True, lock_timeout_s: float = -1,
                    send_unlocked_on_timeout: bool = False) -> bool:
        try:
            msg = self.codec.encode(frame)
        except Exception as exc:  # noqa: BLE001 - an encode error is a bug; do not send garbage
            self._fault(f"cannot encode {type(frame).__name__}: {exc}")
            return False
        if not self._tx_lock.acquire(timeout=lock_timeout_s):
            # The stream thread is stuck inside bus.send(). Waiting longer will not help.
            with self._lock:
                self._stats["tx_lock_timeouts"] += 1
            return self._send_locked(msg, fault_on_error) if send_unlocked_on_timeout else False
        try:
            return self._send_locked(msg, fault_on_error)
        finally:
            self._tx_lock.release()

    def _send_locked(self, msg: can.Message, fault_on_error: bool = True) -> bool:
        try:
            self.bus.send(msg, timeout=self.config.send_timeout_s)
        except (can.CanError, OSError, ValueError) as exc:
            # python-can back ends wrap the cause in a fixed text ("Could not write to serial device"); name it.
            cause = f" ({type(exc.__cause__).__name__}: {exc.__cause__})" if exc.__cause__ is not None else ""
            with self._lock:
                self._stats["tx_errors"] += 1
                self._last_tx_error = f"{type(exc).__name__}: {exc}{cause}"
                if fault_on_error:
                    self._enter_fault(f"bus error on send of 0x{msg.arbitration_id:03X}: {exc}{cause}")
            return False
        with self._lock:
            self._stats["frames_sent"] += 1
        return True

    # Receive side ------------------------------------------------------------------------------
    def handle_frame(self, msg: can.Message, now_s: float | None = None) -> bool:
        """Process one received frame (the stream loop calls this; public for tests and replays).
        Returns True if the frame was used; anything else is counted and ignored."""
        now = time.monotonic() if now_s is None else now_s
        with self._lock:
            self._stats["frames_received"] += 1
            self._rx_index += 1
            rx_index = self._rx_index
            if msg.is_error_frame:
                self._stats["error_frames"] += 1
                self._enter_fault(f"bus error: error frame on the bus (0x{msg.arbitration_id:X})")
                return False
        try:
            frame = self.codec.decode(msg)
        except ProtocolError:
            with self._lock:
                self._stats["frames_rejected"] += 1
            return False
        with self._lock:
            if isinstance(frame, Feedback):
                self._fb_rx[frame.joint - 1] = rx_index
                return self._on_feedback(frame, now, monotonic_stamp(msg, now, self._bus_clock.offset(now)))
            if isinstance(frame, Ack):
                self._acks[frame.joint] = (frame, rx_index)
                self._stats["acks_received"] += 1
                self._cond.notify_all()
                return True
            # Host-side frames from someone else (this bridge does not receive its own): another host on the bus.
            self._stats["frames_foreign"] += 1
            if isinstance(frame, Estop):
                # Any frame on the E-STOP ID is an E-STOP (docs/can_protocol.md), remote frames too: the joints
                # stop, and so does this bridge until clear_fault().
                if self._state not in (BridgeState.CLOSED, BridgeState.ESTOP):
                    self._enter_estop("E-STOP frame from another node on the bus"
                                      + (" (remote frame)" if frame.remote else ""), now)
                return False
            self._foreign_host_t = now
            if self._state is BridgeState.ENABLED:
                kind = type(frame).__name__.upper()
                self._enter_fault(f"second host: {kind} frame 0x{msg.arbitration_id:03X} from another host on the "
                                  "bus (this bridge must be the only master)")
            return False

    def _on_feedback(self, fb: Feedback, now: float, rx_s: float | None = None) -> bool:
        i = fb.joint - 1
        self._fb_mdeg[i] = fb.position_mdeg
        self._fb_pos[i] = pos = self.map.zero_offset_rad[i] + self.map.direction[i] * (fb.position_mdeg * RAD_PER_MDEG)
        self._fb_vel[i] = vel = self.map.direction[i] * math.radians(fb.velocity_deg_s)
        self._fb_stamp[i] = now
        self._fb_status[i] = fb
        self._stats["feedback_received"] += 1
        self.supervisor.record(i, pos, vel, now)
        if self._state is BridgeState.ENABLED:
            if fb.estop:
                self._enter_estop(f"joint {fb.joint}: reports E-STOP", now)
            elif fb.fault or fb.watchdog or fb.limit or fb.error:
                flags = [n for n, on in (("fault", fb.fault), ("watchdog", fb.watchdog), ("limit", fb.limit)) if on]
                self._enter_fault(f"joint {fb.joint}: reports {'+'.join(flags) or 'error'} "
                                  f"(error {error_name(fb.error)})")
            elif not fb.enabled:
                self._enter_fault(f"joint {fb.joint}: reports disabled while streaming")
            else:
                why = self.supervisor.on_feedback(i, pos, vel, fb.seq, now if rx_s is None else rx_s)
                if why is not None:
                    self._stats["supervision_trips"] += 1
                    self._enter_fault(why)
        self._cond.notify_all()
        return True

    def _receive(self, deadline: float, max_frames: int = 10_000) -> None:
        """Handle received frames until `deadline` (monotonic); with a past deadline, just drain
        what is queued (bounded, so a flooded bus cannot stall the stream)."""
        for _ in range(max_frames):
            remaining = deadline - time.monotonic()
            try:
                self._loop_where = "blocked in recv"
                msg = self.bus.recv(timeout=max(0.0, remaining))
                self._loop_where = ""
            except Exception as exc:  # noqa: BLE001 - any back-end failure is a bus error, never a crash
                with self._lock:
                    self._stats["rx_errors"] += 1
                    self._enter_fault(f"bus error on receive: {exc}")
                self._stop.wait(max(0.0, min(remaining, 0.05)))  # no busy loop on a dead bus
                if remaining <= 0 or self._stop.is_set():
                    return
                continue
            if msg is None:
                if remaining <= 0 or self._stop.is_set():
                    return
                continue
            try:
                self.handle_frame(msg)
            except Exception as exc:  # noqa: BLE001 - logged with its traceback, and the bridge faults
                self._log.exception("CAN bridge: frame handler failed")
                self._fault(f"internal error handling 0x{msg.arbitration_id:X}: {exc}")

    # Streaming loop ----------------------------------------------------------------------------
    def _loop(self) -> None:
        cfg = self.config
        period = self.period_s
        next_t = time.monotonic()
        next_hb = next_t
        next_estop = next_t
        next_poll = next_t
        last_start = None
        while not self._stop.is_set():
            now = time.monotonic()
            if last_start is not None:
                self._max_period_s = max(self._max_period_s, now - last_start)
                if now - last_start > self._stall_limit_s:
                    self._on_loop_stall(now - last_start, "late")
                self._stall_reported = False
            last_start = now
            self._loop_tick_t = now
            try:
                self._receive(now)  # drain what arrived since the last wait
                self._cycle(time.monotonic())
                if now >= next_hb:
                    next_hb = max(next_hb + 1.0 / cfg.heartbeat_hz, now)
                    with self._lock:
                        self._hb_counter = (self._hb_counter + 1) & 0xFFFF
                        hb = Heartbeat(self._hb_counter, _HOST_STATE[self._state])
                    self._loop_where = "blocked in send"
                    self._send_frame(hb)
                    self._loop_where = ""
                if now >= next_estop or self._estop_unsent:
                    next_estop = now + 1.0 / cfg.estop_repeat_hz
                    with self._lock:
                        repeat = self._estop_latched and self._state is not BridgeState.CLOSED
                        counter = self._estop_counter
                    self._loop_where = "blocked in send"
                    sent = repeat and self._mrj_estop_frame(counter)
                    self._loop_where = ""
                    if sent and self._estop_unsent:
                        with self._lock:
                            self._estop_unsent = False
                        self._log.warning("CAN bridge: E-STOP frame sent by the stream loop after estop() could not")
                if now >= next_poll:
                    next_poll = now + 1.0 / cfg.bus_state_poll_hz
                    self._poll_bus_state()
            except Exception as exc:  # noqa: BLE001 - logged with its traceback, and the bridge faults
                self._log.exception("CAN bridge: stream cycle failed")
                self._fault(f"internal error in stream loop: {exc}")
            next_t += period
            delay = next_t - time.monotonic()
            if delay < -period:  # more than a cycle late: resync instead of bursting frames
                with self._lock:
                    self._stats["late_cycles"] += 1
                next_t = time.monotonic()
                delay = 0.0
            if delay > 0:
                # Receive while waiting for the next tick, not just at it: acknowledgements land at once,
                # and a back end whose recv() also returns None for non-frame lines (slcan returns it for
                # every transmit acknowledgement) cannot end a drain early and let feedback pile up.
                self._receive(next_t)

    def _on_loop_stall(self, gap_s: float, where: str) -> bool:
        """The stream loop did not complete a cycle for gap_s. While ENABLED: FAULT (loop supervision); else
        counted and logged. Returns True when it faulted (the caller sends DISABLE if the loop cannot)."""
        with self._lock:
            if self._stall_reported:
                return False
            self._stall_reported = True
            self._stats["loop_stalls"] += 1
            n = self.loop_stall_periods
            text = (f"loop supervision: the stream loop has not completed a cycle for {1000 * gap_s:.0f} ms "
                    f"(limit {n} periods, {1000 * self._stall_limit_s:.0f} ms){', ' + where if where else ''}")
            if self._state is BridgeState.ENABLED:
                self._enter_fault(text)
                return True
            if self._state is not BridgeState.CLOSED:
                self._log.warning("CAN bridge (%s): %s", self._state.name, text)
            return False

    def _monitor(self) -> None:
        """Second thread: FAULT when the stream loop stalls (blocked in recv or send, starved, or dead)."""
        while not self._stop.wait(2.0 * self.period_s):
            gap = time.monotonic() - self._loop_tick_t
            if gap > self._stall_limit_s and self._on_loop_stall(gap, self._loop_where or "stalled"):
                # The loop cannot send the DISABLE itself; do it from here (not waiting long for its TX lock).
                self._mrj_disable_broadcast(lock_timeout_s=self.period_s, send_unlocked_on_timeout=True)

    def _cycle(self, now: float) -> None:
        with self._tx_lock:
            with self._lock:
                self._stats["cycles"] += 1
                if self._disable_pending and self._state in (BridgeState.FAULT, BridgeState.ESTOP):
                    self._disable_pending = False
                    send_disable = True
                else:
                    send_disable = False
                msgs = []
                if self._state is BridgeState.ENABLED:
                    msgs = self._stream_frames(now)
                    if msgs is None:  # went stale
                        msgs, send_disable = [], True
                        self._disable_pending = False
                if send_disable:
                    msgs += self._mrj_disable_frames()
                pending, self._pending_setpoints = self._pending_setpoints, None
            # The joint samples its feedback when the set-point arrives: the supervisor dates it by the clock
            # reads around each send.
            t_send, t_sent = np.full(N_JOINTS, np.nan), np.full(N_JOINTS, np.nan)
            self._loop_where = "blocked in send"
            for k, m in enumerate(msgs):
                stamp = pending is not None and k < N_JOINTS
                if stamp:
                    t_send[k] = time.monotonic()
                ok = self._send_locked(m)
                if stamp:
                    t_sent[k] = time.monotonic()
                if not ok:
                    break
            self._loop_where = ""
            if pending is not None and np.all(np.isfinite(t_sent)):
                with self._lock:
                    if self._state is BridgeState.ENABLED:
                        self.supervisor.on_setpoint(*pending, t_send, t_sent)

    def _stream_frames(self, now: float) -> list[can.Message] | None:
        """Caller holds both locks. Returns the set-point frames of this cycle, or None on FAULT."""
        if len(self._cycle_sends) == self._n_stale:
            ref = self._cycle_sends[0]  # start of the cycle N cycles ago
            stale = self._fb_stamp < ref
            if stale.any():
                j = int(np.argmax(stale)) + 1
                self._enter_fault(f"joint {j}: feedback timeout (none for {self._n_stale} cycles, "
                                  f"{1000.0 * (now - self._fb_stamp[j - 1]):.1f} ms)")
                return None
        why = self.supervisor.check_cycle(self._enabled_cycles)    # data age: the sequence echo
        if why is not None:
            self._stats["supervision_trips"] += 1
            self._enter_fault(why)
            return None
        self._cycle_sends.append(now)
        first = self._first_pending
        if first:
            # The first set-point after ENABLE is the measured position, whatever was commanded since.
            ref, nxt = self.motion.reference(), self._last_sp.copy()
        else:
            if self._pending_target is not None:
                self._plan_pending()
            ref = self.motion.step()
            nxt = self._stream_map.to_counts(ref.position_rad)
            trip = self.reflex.check(nxt)
            if trip is not None:                       # never on the wire: fault, DISABLE goes out instead
                self._stats["reflex_trips"] += 1
                self._enter_fault(trip)
                return None
        self.reflex.accept(nxt)
        self._first_pending = False
        self._sp_seq = (self._sp_seq + 1) & 0xFF
        msgs = [self.codec.encode(Setpoint(n, int(nxt[n - 1]), float(self.speed_limit_deg_s[n - 1]),
                                           self._sp_seq, first)) for n in JOINTS]
        self._last_sp = nxt
        self._sp_valid = True
        self._pending_setpoints = (self._sp_seq, self._enabled_cycles, self.map.to_model(nxt))
        self._last_cycle = CycleReference(ref, nxt, now, self._enabled_cycles)
        self._enabled_cycles += 1
        if ref.mode is Mode.HOLD or ref.path_sample is not None:
            self._cond.notify_all()                    # wait_motion_done / path progress / standstill
        self._stats["setpoints_sent"] += N_JOINTS
        return msgs

    def _plan_pending(self) -> None:
        """Caller holds _lock: plan the latest command() target from the current reference."""
        q, self._pending_target = self._pending_target, None
        try:
            self.motion.move_to(q)
        except MotionError as exc:                     # braking would leave the limits, ...
            if exc.retry_next_cycle:                   # ... or not from this path sample: planned again next cycle
                self._pending_target = q
                return
            self._stats["targets_refused"] += 1
            self._last_refusal = str(exc)
            self._log.warning("CAN bridge: target refused: %s", exc)

    def _poll_bus_state(self) -> None:
        try:
            state = self.bus.state
        except Exception:  # noqa: BLE001 - back ends without a state property
            return
        if state == can.BusState.ERROR:
            self._fault("bus error: bus-off (bus state ERROR)")


def _ack_result_name(result: int) -> str:
    try:
        return AckResult(result).name
    except ValueError:
        return f"result {result}"


__all__ = ["BridgeConfig", "BridgeError", "BridgeState", "CanBridge", "CycleReference", "EstopSendError", "JointMap",
           "JointStatus", "LimitError", "Measured"]
