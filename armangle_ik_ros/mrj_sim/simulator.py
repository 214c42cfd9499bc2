"""MrjSimulator: a simulated MRJ-style 7-joint controller, a peer on a python-can bus.

It speaks the protocol of config/mrj_style.dbc through its own Bus instance, so the driver under
test cannot tell it from hardware (on the ``virtual`` interface, or any real one).

Joint coordinates: ``p`` is the physical motor angle (rad) with p = direction * (q - zero_offset_rad)
for the model angle q at start-up; the joint reports ``p - stored_zero`` (0 after SET_ZERO).

Time: like a controller that timestamps frames on arrival, the simulator acts on each received frame at its
bus timestamp (the physics are integrated up to it first), not when its thread gets round to it, so a
starved simulator thread delays its answers but does not change what the joints do.
"""
from __future__ import annotations

import collections
import heapq
import itertools
import math
import threading
import time
from collections import Counter

import can
import numpy as np

from ..can_bridge.bus import TIMESTAMP_FUTURE_S, TIMESTAMP_PAST_S, BusClock
from ..can_bridge.protocol import (
    FB_POSITION_MAX_MDEG,
    FB_POSITION_MIN_MDEG,
    IDLE_FEEDBACK_HZ,
    JOINTS,
    MDEG_PER_RAD,
    N_JOINTS,
    RAD_PER_MDEG,
    SET_ZERO_MAGIC,
    VELOCITY_MAX_DEG_S,
    WATCHDOG_MS_RANGE,
    Ack,
    AckResult,
    Command,
    CommandCode,
    ErrorCode,
    Estop,
    Feedback,
    Heartbeat,
    JointMode,
    MrjCodec,
    ProtocolError,
    Setpoint,
)

#: python-can / SocketCAN error class for bus-off, used in the injected error frame.
CAN_ERR_BUSOFF = 0x040
#: The joints' hard limits lie this far beyond the model limits (a set-point past them faults the joint).
HARD_LIMIT_MARGIN_RAD = math.radians(2.0)


#: Default servo: position loop bandwidth (Hz) and damping of the second-order closed loop.
SERVO_BANDWIDTH_HZ = 15.0
SERVO_DAMPING = 0.8
#: The braking curve decelerates at this fraction of the acceleration limit: the velocity loop lags its
#: command, and the rest of the limit is the margin that keeps a large step from overshooting.
BRAKING_CURVE_FRACTION = 0.5
#: A joint refuses ENABLE and SET_ZERO while it moves faster than this (rad/s, about 0.2 deg/s).
STANDSTILL_RAD_S = 0.0035
_ENABLED = int(JointMode.ENABLED)   # (an IntEnum compared with an array costs ~8 us a time)
#: Frames closer than this to the physics clock are handled there (the frames of one stream cycle come together).
FRAME_TIME_RESOLUTION_S = 0.0002
#: Timeout of one feedback send: a missed send is a missed slot (counted in tx_errors). 50 ms as the bridge's:
#: on slcan, pyserial reports a timeout for a frame that went out when the thread waited for the GIL.
SEND_TIMEOUT_S = 0.05


class MrjSimulator:
    """Seven servo joints behind an MRJ-style CAN protocol.

    Each ENABLED joint is a cascaded position/velocity loop, a second-order closed loop of bandwidth
    servo_bandwidth_hz and damping servo_damping for small errors (position gain w/(2 zeta), velocity gain
    2 zeta w), with its own velocity limit (default the arm's, and the set-point frame's speed field) and
    acceleration limit, and for large errors the square-root braking curve a drive uses so that a step does
    not overshoot. following_lag_s delays every set-point before the loop sees it (a drive's interpolation
    and filter delays), so tracking error shows. DISABLED / faulted joints brake at brake_decel_rad_s2.

    Per joint also: stored zero, hard limits (fault on a set-point beyond them), watchdog (default
    100 ms; ENABLED joints need set-points, DISABLED ones the host heartbeat), E-STOP, enable /
    disable, zeroing with acknowledgement, feedback after every set-point and at 10 Hz when idle.
    """

    def __init__(self, bus: can.BusABC, arm, initial_position_rad=None, *,
                 zero_offset_rad=(0.0,) * N_JOINTS, direction=(1,) * N_JOINTS,
                 accel_limit_rad_s2=20.0, brake_decel_rad_s2=40.0, hard_limit_margin_rad=HARD_LIMIT_MARGIN_RAD,
                 servo_bandwidth_hz=SERVO_BANDWIDTH_HZ, servo_damping=SERVO_DAMPING, velocity_limit_rad_s=None,
                 following_lag_s: float = 0.0,
                 watchdog_ms: int = 100, idle_feedback_hz: float = IDLE_FEEDBACK_HZ, tick_s: float = 0.001,
                 zeroed: bool = True, seed: int = 0, dbc_path=None):
        self.bus = bus
        self.arm = arm
        self.codec = MrjCodec(dbc_path)
        self._zero_offset = _vec(zero_offset_rad, "zero_offset_rad")
        self._dir = _vec(direction, "direction")
        if not np.all(np.isin(self._dir, (-1.0, 1.0))):
            raise ValueError("direction entries must be +1 or -1")
        lower, upper = np.asarray(arm.lower_rad, float), np.asarray(arm.upper_rad, float)
        q0 = np.clip(np.zeros(N_JOINTS), lower, upper) if initial_position_rad is None else _vec(
            initial_position_rad, "initial_position_rad")
        self.vmax_rad_s = np.broadcast_to(np.asarray(
            arm.velocity_limit_rad_s if velocity_limit_rad_s is None else velocity_limit_rad_s, float),
            (N_JOINTS,)).copy()
        if not np.all(self.vmax_rad_s > 0):
            raise ValueError("velocity_limit_rad_s must be > 0")
        bw = np.broadcast_to(np.asarray(servo_bandwidth_hz, float), (N_JOINTS,))
        zeta = np.broadcast_to(np.asarray(servo_damping, float), (N_JOINTS,))
        if not (np.all(bw > 0) and np.all(zeta > 0)):
            raise ValueError("servo_bandwidth_hz and servo_damping must be > 0")
        omega = 2.0 * math.pi * bw
        self.position_gain_1_s = omega / (2.0 * zeta)
        self.velocity_gain_1_s = 2.0 * zeta * omega
        if not (math.isfinite(following_lag_s) and following_lag_s >= 0.0):
            raise ValueError("following_lag_s must be >= 0")
        self.following_lag_s = float(following_lag_s)
        self.accel_rad_s2 = np.broadcast_to(np.asarray(accel_limit_rad_s2, float), (N_JOINTS,)).copy()
        self.brake_rad_s2 = np.broadcast_to(np.asarray(brake_decel_rad_s2, float), (N_JOINTS,)).copy()
        if np.any(self.accel_rad_s2 <= 0) or np.any(self.brake_rad_s2 <= 0):
            raise ValueError("accel_limit_rad_s2 and brake_decel_rad_s2 must be > 0")
        a = self._dir * (lower - self._zero_offset)
        b = self._dir * (upper - self._zero_offset)
        self.hard_lower_rad = np.minimum(a, b) - hard_limit_margin_rad
        self.hard_upper_rad = np.maximum(a, b) + hard_limit_margin_rad
        if not (WATCHDOG_MS_RANGE[0] <= int(watchdog_ms) <= WATCHDOG_MS_RANGE[1]):
            raise ValueError(f"watchdog_ms must be in {WATCHDOG_MS_RANGE}")
        if idle_feedback_hz <= 0 or tick_s <= 0:
            raise ValueError("idle_feedback_hz and tick_s must be > 0")
        self.idle_period_s = 1.0 / float(idle_feedback_hz)
        self.tick_s = float(tick_s)
        if self.velocity_gain_1_s.max() * self.tick_s > 0.5:
            raise ValueError("servo bandwidth too high for tick_s (velocity gain * tick_s must stay <= 0.5)")

        self._lock = threading.RLock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._rng = np.random.default_rng(seed)

        self._p = self._dir * (q0 - self._zero_offset)  # physical angle
        self._v = np.zeros(N_JOINTS)
        self._sp = self._p.copy()          # what the position loop follows (set-points after the lag)
        self._lagged: collections.deque = collections.deque()   # (due time, joint index, target) in order
        self._sp_speed = np.zeros(N_JOINTS)                        # set-point speed estimate, rad/s
        self._sp_t = np.full(N_JOINTS, -np.inf)
        self._speed_cap = self.vmax_rad_s.copy()
        self._zero = np.zeros(N_JOINTS)
        self._zeroed = np.full(N_JOINTS, bool(zeroed))
        self._mode = np.full(N_JOINTS, int(JointMode.DISABLED))
        self._error = np.zeros(N_JOINTS, dtype=int)
        self._limit_flag = np.zeros(N_JOINTS, dtype=bool)
        self._wd_flag = np.zeros(N_JOINTS, dtype=bool)
        self._wd_s = np.full(N_JOINTS, int(watchdog_ms) / 1000.0)
        now = time.monotonic()
        self._t = now
        self._last_sp_t = np.full(N_JOINTS, now)
        self._last_fb_t = np.full(N_JOINTS, -np.inf)
        self._hb_t = now
        self._applied_seq = np.zeros(N_JOINTS, dtype=int)   # Sp_Seq of the last set-point applied (Fb_Seq)
        # Fault injection.
        self._drop_rx = 0.0
        self._drop_tx = 0.0
        self._delay_s = 0.0
        self._silent = np.zeros(N_JOINTS, dtype=bool)
        self._speed_factor = np.ones(N_JOINTS)
        self._bus_off = False
        self._bus_off_pending = False
        self._delayed: list = []
        self._tie = itertools.count()
        self._delay_growth = 0.0             # s of extra delay per s (grow_delay)
        self._delay_growth_t0 = 0.0
        self._stuck = np.zeros(N_JOINTS, dtype=bool)
        self._drift = np.zeros(N_JOINTS)
        self._mutations: dict[int, dict] = {}
        self._duplicates: dict[int, float] = {}
        self._second_host: dict | None = None
        self._watchdog_cap_ms = np.full(N_JOINTS, WATCHDOG_MS_RANGE[1])
        self.stats = Counter()

    # Lifecycle ---------------------------------------------------------------------------------
    def start(self) -> MrjSimulator:
        if self._thread is None:
            self._stop.clear()
            with self._lock:
                self._t = time.monotonic()
                self._hb_t = self._t
            self._thread = threading.Thread(target=self._run, name="mrj-sim", daemon=True)
            self._thread.start()
        return self

    def stop(self, timeout_s: float = 1.0) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout_s)
            self._thread = None

    def __enter__(self) -> MrjSimulator:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    # Introspection (model radians) -------------------------------------------------------------
    def position_rad(self) -> np.ndarray:
        """True joint angles in model radians (start-up mapping), whatever the stored zeros. While the
        simulator's thread runs, as of its last step (at most a tick old; reading must not move its clock
        past frames it has not handled yet); a simulator that is not started is integrated up to now."""
        with self._lock:
            self._integrate_if_idle(time.monotonic())
            return self._zero_offset + self._dir * self._p

    def _integrate_if_idle(self, now: float) -> None:
        if self._thread is None:
            self._integrate(now)

    def advance(self, now_s: float) -> None:
        """Run the joints' physics up to time now_s (time.monotonic() scale). The simulator's own thread
        does this every tick; a simulator that is not started can be stepped by hand (tests, replays)."""
        with self._lock:
            self._integrate(float(now_s))

    def velocity_rad_s(self) -> np.ndarray:
        with self._lock:
            return self._dir * self._v

    def modes(self) -> tuple:
        with self._lock:
            return tuple(JointMode(int(m)) for m in self._mode)

    def errors(self) -> tuple:
        with self._lock:
            return tuple(ErrorCode(int(e)) if int(e) in ErrorCode._value2member_map_ else int(e)
                         for e in self._error)

    def watchdog_flags(self) -> np.ndarray:
        with self._lock:
            return self._wd_flag.copy()

    # Fault injection ---------------------------------------------------------------------------
    def drop_frames(self, rx_prob: float = 0.0, tx_prob: float = 0.0) -> None:
        """Lose received / transmitted frames at random with these probabilities."""
        if not (0.0 <= rx_prob <= 1.0 and 0.0 <= tx_prob <= 1.0):
            raise ValueError("probabilities must be in [0, 1]")
        with self._lock:
            self._drop_rx, self._drop_tx = float(rx_prob), float(tx_prob)

    def delay_frames(self, delay_s: float) -> None:
        """Hold every transmitted frame back by delay_s."""
        if not delay_s >= 0.0:
            raise ValueError("delay_s must be >= 0")
        with self._lock:
            self._delay_s = float(delay_s)

    def stop_feedback(self, joint: int) -> None:
        """Joint `joint` (1..7) stops sending feedback frames (it still acts and acknowledges)."""
        with self._lock:
            self._silent[_index(joint)] = True

    def resume_feedback(self, joint: int) -> None:
        with self._lock:
            self._silent[_index(joint)] = False

    def inject_error(self, joint: int, code: int = ErrorCode.OVERCURRENT) -> None:
        """Joint `joint` faults with error code `code`: it brakes, holds and reports it."""
        with self._lock:
            self._integrate_if_idle(time.monotonic())
            i = _index(joint)
            if self._mode[i] != JointMode.ESTOP:
                self._mode[i] = JointMode.FAULT
            self._error[i] = int(code)
            self._last_fb_t[i] = -np.inf  # report at once

    def press_estop(self, joint: int) -> None:
        """An E-STOP button wired to joint `joint` (1..7): that joint stops (ESTOP, error ESTOP, it brakes and
        holds) and reports it in Fb_Estop at once; no E-STOP frame goes on the bus, so the host learns of it
        only from the feedback. CLEAR_FAULT releases it, as after an E-STOP frame."""
        with self._lock:
            self._integrate_if_idle(time.monotonic())
            self._estop(_index(joint))

    def _estop(self, joints) -> None:
        """Caller holds _lock: the joints (an index or slice) stop in ESTOP and report it at once (an E-STOP
        frame: all of them; a button wired to one joint: that one)."""
        self.stats["estops"] += 1
        self._mode[joints] = JointMode.ESTOP
        self._error[joints] = ErrorCode.ESTOP
        self._last_fb_t[joints] = -np.inf

    def slow_joint(self, joint: int, speed_factor: float) -> None:
        """Joint `joint` (1..7) moves at most speed_factor times its speed limit (0: stuck, e.g. a dragging brake
        or a collision), silently: it reports no fault and keeps acknowledging. It takes effect from the physics'
        last step (at most a tick ago): integrating up to now from this thread would move the simulator's clock."""
        if not 0.0 <= speed_factor <= 1.0:
            raise ValueError("speed_factor must be in [0, 1]")
        with self._lock:
            self._speed_factor[_index(joint)] = float(speed_factor)

    def go_bus_off(self) -> None:
        """Emit a bus-off error frame, then neither send nor receive until recover_bus()."""
        with self._lock:
            self._bus_off_pending = True

    def recover_bus(self) -> None:
        with self._lock:
            self._bus_off = False
            self._bus_off_pending = False

    def stick_joint(self, joint: int) -> None:
        """Joint `joint` is blocked (stuck brake, collision, a trapped hand): it stays where it is whatever
        its servo does, and reports and acknowledges as usual. free_joint() releases it."""
        with self._lock:
            self._stuck[_index(joint)] = True

    def free_joint(self, joint: int) -> None:
        with self._lock:
            self._stuck[_index(joint)] = False

    def drift_joint(self, joint: int, velocity_rad_s: float) -> None:
        """An external force moves joint `joint` at velocity_rad_s (physical), whatever its mode (a slipping
        brake, someone pushing the arm); 0 stops it."""
        with self._lock:
            self._drift[_index(joint)] = float(velocity_rad_s)

    def mutate_feedback(self, joint: int, *, position_offset_rad: float = 0.0, position_mdeg: int | None = None,
                        velocity_offset_rad_s: float = 0.0, velocity_deg_s: float | None = None,
                        seq_offset: int = 0, count: int | None = None, after_ack: int | None = None) -> None:
        """Corrupt what joint `joint` reports (not what it does): add position_offset_rad / velocity_offset_rad_s,
        or replace the position (counts) / velocity, and add seq_offset to the sequence echo, for the next
        `count` feedback frames (None: until clear_injections()). With after_ack (a CommandCode) the mutation
        waits until the joint has acknowledged that command (e.g. a glitch in the first sample after ENABLE)."""
        with self._lock:
            self._mutations[_index(joint)] = dict(
                dp=float(position_offset_rad), p=position_mdeg, dv=float(velocity_offset_rad_s), v=velocity_deg_s,
                dseq=int(seq_offset), count=count, armed=after_ack is None, after_ack=after_ack)

    def grow_delay(self, rate_s_per_s: float) -> None:
        """The delay of every transmitted frame grows by rate_s_per_s per second from now (creeping latency:
        a loaded bus or gateway), on top of delay_frames(). Order is kept."""
        if not rate_s_per_s >= 0.0:
            raise ValueError("rate_s_per_s must be >= 0")
        with self._lock:
            self._delay_s += self._delay_growth * (time.monotonic() - self._delay_growth_t0)
            self._delay_growth, self._delay_growth_t0 = float(rate_s_per_s), time.monotonic()

    def duplicate_joint(self, joint: int, offset_rad: float = math.radians(0.5)) -> None:
        """A second device answers as joint `joint`: every feedback of that joint is followed by another one
        with the same sequence echo from a device offset_rad away."""
        with self._lock:
            self._duplicates[_index(joint)] = float(offset_rad)

    def second_host(self, joint: int = 1, period_s: float = 0.005, offset_rad: float = 0.0) -> None:
        """Another host streams set-points to joint `joint` every period_s: the joint's position plus offset_rad,
        with its own sequence numbers. The frames go on the bus (every node sees them) and the joint obeys
        them as it obeys any set-point."""
        with self._lock:
            self._second_host = dict(i=_index(joint), period_s=float(period_s), offset_rad=float(offset_rad),
                                     next_t=time.monotonic(), seq=int(self._rng.integers(0, 256)))

    def clamp_watchdog(self, joint: int, max_ms: int) -> None:
        """Joint `joint` applies at most max_ms of SET_WATCHDOG_MS (firmware with a shorter maximum) and echoes
        the value it applied."""
        with self._lock:
            self._watchdog_cap_ms[_index(joint)] = int(max_ms)

    def clear_injections(self) -> None:
        with self._lock:
            self._drop_rx = self._drop_tx = self._delay_s = 0.0
            self._delay_growth = 0.0
            self._silent[:] = False
            self._speed_factor[:] = 1.0
            self._bus_off = self._bus_off_pending = False
            self._stuck[:] = False
            self._drift[:] = 0.0
            self._mutations.clear()
            self._duplicates.clear()
            self._second_host = None
            self._watchdog_cap_ms[:] = WATCHDOG_MS_RANGE[1]

    # Main loop ---------------------------------------------------------------------------------
    def _run(self) -> None:
        # Tick-based like a controller's servo cycle: sleep one tick, then take all queued frames.
        # One GIL hand-over per tick instead of one per frame keeps it responsive in a busy process.
        next_periodic = 0.0
        bus_clock = BusClock()
        while not self._stop.is_set():
            self._stop.wait(self.tick_s)
            # The clock before draining: every frame sent later lands in the next batch, after this time.
            now = time.monotonic()
            clock_offset_s = bus_clock.offset(now)
            batch = []
            try:
                msg = self.bus.recv(timeout=0.0)
                while msg is not None and len(batch) < 256:
                    batch.append(msg)
                    msg = self.bus.recv(timeout=0.0)
            except Exception:  # noqa: BLE001 - a broken bus must not kill the controller model
                self.stats["rx_errors"] += 1
                self._stop.wait(0.01)
            with self._lock:
                for msg in batch:
                    # (after `now` for a frame sent during the drain)
                    t_msg = msg.timestamp + clock_offset_s if msg.timestamp else now
                    if not now - TIMESTAMP_PAST_S <= t_msg <= now + TIMESTAMP_FUTURE_S:
                        t_msg = now                      # another clock's timestamp
                    t_msg = max(t_msg, self._t)          # never back in time
                    if t_msg - self._t > FRAME_TIME_RESOLUTION_S:
                        self._integrate(t_msg, exact=True)
                    self.handle_frame(msg, t_msg)
                self._integrate(now)
                if now >= next_periodic:  # watchdog, idle feedback, delayed frames
                    next_periodic = now + self.tick_s
                    self._periodic(now)

    def handle_frame(self, msg: can.Message, now: float | None = None) -> None:
        """Act on one received frame (public for tests: feed frames without a bus)."""
        now = time.monotonic() if now is None else now
        with self._lock:
            self.stats["frames_received"] += 1
            if self._bus_off:
                return
            if self._drop_rx and self._rng.random() < self._drop_rx:
                self.stats["rx_dropped"] += 1
                return
            try:
                frame = self.codec.decode(msg)
            except ProtocolError:
                self.stats["frames_rejected"] += 1
                return
            if isinstance(frame, Setpoint):
                self._on_setpoint(frame, now)
            elif isinstance(frame, Command):
                self._on_command(frame, now)
            elif isinstance(frame, Heartbeat):
                self._hb_t = now
                self.stats["heartbeats"] += 1
            elif isinstance(frame, Estop):      # data or remote frame: any frame on the E-STOP ID
                self._estop(slice(None))
            else:  # feedback / acks from another joint controller: not for us
                self.stats["frames_foreign"] += 1

    def _on_setpoint(self, sp: Setpoint, now: float) -> None:
        i = sp.joint - 1
        self.stats["setpoints"] += 1
        if self._mode[i] == JointMode.ENABLED:
            target = self._zero[i] + sp.offset_mdeg * RAD_PER_MDEG
            if target < self.hard_lower_rad[i] or target > self.hard_upper_rad[i]:
                self._mode[i] = JointMode.FAULT
                self._error[i] = ErrorCode.LIMIT
                self._limit_flag[i] = True
                self.stats["limit_faults"] += 1
            else:
                if sp.first and abs(target - self._p[i]) > math.radians(0.01):
                    self.stats["first_setpoint_mismatch"] += 1
                if self.following_lag_s > 0.0:
                    self._lagged.append((now + self.following_lag_s, i, target))
                else:
                    self._apply_setpoint(i, target, now)
                self._applied_seq[i] = int(sp.seq)
                self._speed_cap[i] = min(self.vmax_rad_s[i], math.radians(sp.speed_limit_deg_s))
                self._last_sp_t[i] = now
        self._send_feedback(i, now)

    def _on_command(self, cmd: Command, now: float) -> None:
        i = cmd.joint - 1
        mode = int(self._mode[i])
        result = AckResult.OK
        arg = 0
        self.stats["commands"] += 1
        if cmd.code == CommandCode.DISABLE:
            # Always accepted: braking is safe in every mode. FAULT / ESTOP stay latched.
            if mode == JointMode.ENABLED:
                self._mode[i] = JointMode.DISABLED
        elif cmd.code == CommandCode.CLEAR_FAULT:
            if mode in (JointMode.FAULT, JointMode.ESTOP):
                self._mode[i] = JointMode.DISABLED
            self._error[i] = ErrorCode.NONE
            self._limit_flag[i] = False
            self._wd_flag[i] = False
        elif mode == JointMode.ESTOP:
            result = AckResult.REJECTED_STATE
        elif cmd.code == CommandCode.ENABLE:
            if mode == JointMode.FAULT:
                result = AckResult.REJECTED_STATE
            elif not self._zeroed[i]:
                result = AckResult.NOT_ZEROED
            elif abs(self._v[i]) > STANDSTILL_RAD_S:
                result = AckResult.MOVING
            elif mode == JointMode.DISABLED:
                self._mode[i] = JointMode.ENABLED
                self._drop_lagged(i)
                self._sp[i] = self._p[i]  # hold where it is
                self._sp_speed[i] = 0.0
                self._v[i] = 0.0
                self._last_sp_t[i] = now
                self._wd_flag[i] = False
        elif cmd.code == CommandCode.SET_ZERO:
            if mode != JointMode.DISABLED:
                result = AckResult.REJECTED_STATE
            elif cmd.magic != SET_ZERO_MAGIC:
                result = AckResult.BAD_MAGIC
            elif abs(self._v[i]) > STANDSTILL_RAD_S:     # a zero taken while moving is off by v * latency
                result = AckResult.MOVING
            else:
                self._zero[i] = self._p[i]
                self._sp[i] = self._p[i]
                self._zeroed[i] = True
        elif cmd.code == CommandCode.SET_WATCHDOG_MS:
            if WATCHDOG_MS_RANGE[0] <= cmd.arg <= WATCHDOG_MS_RANGE[1]:
                arg = min(int(cmd.arg), int(self._watchdog_cap_ms[i]))
                self._wd_s[i] = arg / 1000.0
            else:
                result = AckResult.BAD_ARGUMENT
        else:
            result = AckResult.UNKNOWN_COMMAND
        self._tx(self.codec.encode(Ack(cmd.joint, cmd.code, cmd.seq, int(result), int(self._mode[i]),
                                       int(self._error[i]), min(arg, 0xFFFF))), now)
        mutation = self._mutations.get(i)
        if mutation is not None and mutation["after_ack"] == cmd.code:
            mutation["armed"] = True
        self._send_feedback(i, now)

    def _periodic(self, now: float) -> None:
        if self._bus_off_pending:
            self._bus_off_pending = False
            self._send_raw(can.Message(arbitration_id=CAN_ERR_BUSOFF, is_error_frame=True, dlc=8,
                                       data=bytes(8), is_extended_id=False))
            self._bus_off = True
        # Watchdog: ENABLED joints need set-points, the others the host heartbeat.
        enabled = self._mode == JointMode.ENABLED
        tripped = enabled & (now - self._last_sp_t > self._wd_s)
        if tripped.any():
            self._mode[tripped] = JointMode.FAULT
            self._error[tripped] = ErrorCode.WATCHDOG
            self._wd_flag[tripped] = True
            self._last_fb_t[tripped] = -np.inf
            self.stats["watchdog_trips"] += int(tripped.sum())
        idle_link = ~enabled & (self._mode != JointMode.FAULT)
        lost = now - self._hb_t > self._wd_s
        self._wd_flag[idle_link] = lost[idle_link]
        for i in np.nonzero(now - self._last_fb_t >= self.idle_period_s)[0]:
            self._send_feedback(int(i), now)
        while self._delayed and self._delayed[0][0] <= now:
            _, _, msg = heapq.heappop(self._delayed)
            self._send_raw(msg)
        host = self._second_host
        if host is not None and now >= host["next_t"]:
            host["next_t"] = max(host["next_t"] + host["period_s"], now)
            host["seq"] = (host["seq"] + 1) & 0xFF
            i = host["i"]
            target_mdeg = int(round((self._p[i] + host["offset_rad"] - self._zero[i]) * MDEG_PER_RAD))
            sp = Setpoint(i + 1, target_mdeg, float(np.rad2deg(self.vmax_rad_s[i])), host["seq"], False)
            self._send_raw(self.codec.encode(sp))        # on the bus for everyone ...
            self.stats["second_host_setpoints"] += 1
            self._on_setpoint(sp, now)                   # ... and this joint obeys it

    # Physics -----------------------------------------------------------------------------------
    def _apply_setpoint(self, i: int, target: float, t: float) -> None:
        """The position loop takes a new set-point; its speed is estimated from the previous one."""
        gap = t - self._sp_t[i]
        self._sp_speed[i] = min(abs(target - self._sp[i]) / gap, self.vmax_rad_s[i]) if gap > 1e-4 else 0.0
        self._sp[i] = target
        self._sp_t[i] = t

    def _drop_lagged(self, i: int) -> None:
        self._lagged = collections.deque(x for x in self._lagged if x[1] != i)

    def _integrate(self, now: float, exact: bool = False) -> None:
        """Physics up to `now`; with exact=False less than a tick is left for later."""
        dt_total = now - self._t
        # A tick stepped by hand, now = t + tick_s, differs from tick_s by rounding far from t = 0 (1e-10 s at
        # a monotonic clock of 1e6 s): within 1e-6 of a tick it is a tick, or a step is skipped and the next
        # doubled (seen as twice the acceleration limit at a host uptime of ~13 h).
        if dt_total <= 0.0 or (dt_total < self.tick_s * (1.0 - 1e-6) and not exact):
            return
        t0 = self._t
        self._t = now
        n = min(int(math.ceil(dt_total / self.tick_s)), 2000)
        dt = dt_total / n
        servo = self._mode == _ENABLED
        # Scalar floats, joint by joint: this runs every tick and for every frame with a time of its own, in the
        # node's process when the simulator is its back end, and numpy's per-call overhead on 7-element arrays
        # (~1.5 us an operation here) took the GIL from the CAN bridge's stream loop. Same IEEE operations as the
        # array form, so the same numbers, up to the sign of a zero (min/max break ties as they come).
        servo_l = servo.tolist()
        all_servo = all(servo_l)
        vlim = (np.minimum(self.vmax_rad_s, self._speed_cap) * self._speed_factor).tolist()
        kp, kv = _floats7(self.position_gain_1_s), _floats7(self.velocity_gain_1_s)
        a_servo = self.accel_rad_s2.tolist()
        braking_gain = (2.0 * BRAKING_CURVE_FRACTION * self.accel_rad_s2).tolist()
        brake = (self.brake_rad_s2 * dt).tolist()
        stuck = self._stuck.tolist()
        drift = self._drift.tolist()
        p, v = self._p.tolist(), self._v.tolist()
        sp, sp_speed = self._sp.tolist(), self._sp_speed.tolist()
        sqrt = math.sqrt
        for k in range(n):
            t_k = t0 + (k + 1) * dt
            if self._lagged and self._lagged[0][0] <= t_k:
                while self._lagged and self._lagged[0][0] <= t_k:   # delayed set-points fall due
                    due, i, target = self._lagged.popleft()
                    self._apply_setpoint(i, target, due)
                sp, sp_speed = self._sp.tolist(), self._sp_speed.tolist()
            for j in range(N_JOINTS):
                e = sp[j] - p[j]
                vj = v[j]
                if servo_l[j]:
                    # Position loop -> velocity command, limited by v and by the braking curve sqrt(2 b |e|)
                    # (plus the set-point's own speed: a moving set-point is tracked, not braked for).
                    cap = min(vlim[j], sp_speed[j] + sqrt(braking_gain[j] * abs(e)))
                    v_cmd = min(max(kp[j] * e, -cap), cap)
                    # Velocity loop -> acceleration, limited by the joint's own acceleration limit.
                    a_cmd = min(max(kv[j] * (v_cmd - vj), -a_servo[j]), a_servo[j])
                    vj = min(max(vj + a_cmd * dt, -vlim[j]), vlim[j])
                else:                                          # braking to a stop
                    vj = min(max(0.0, vj - brake[j]), vj + brake[j])
                if stuck[j]:                                   # blocked: no motion whatever the servo does
                    vj = 0.0
                if drift[j] != 0.0:                            # moved by an outside force
                    vj = drift[j]
                v[j] = vj
                p[j] = p[j] + vj * dt
        self._p, self._v = np.array(p), np.array(v)
        if not all_servo:
            # A braked joint stays where it stopped; later set-points start from there.
            self._sp = np.where(servo, self._sp, self._p)
            self._sp_speed = np.where(servo, self._sp_speed, 0.0)
            if self._lagged:
                for i in np.nonzero(~servo)[0]:
                    self._drop_lagged(int(i))

    # Transmit ----------------------------------------------------------------------------------
    def _send_feedback(self, i: int, now: float) -> None:
        # The idle repeat counts from when this goes out (the thread's clock), not from the data time of a frame
        # handled late.
        self._last_fb_t[i] = time.monotonic() if self._thread is not None else now
        if self._silent[i]:
            self.stats["feedback_suppressed"] += 1
            return
        mode = int(self._mode[i])
        p_rad, v_rad_s, seq = self._p[i], self._v[i], int(self._applied_seq[i])
        mutation = self._mutations.get(i)
        pos_mdeg = None
        vel_deg_s = None
        if mutation is not None and mutation["armed"]:
            p_rad += mutation["dp"]
            v_rad_s += mutation["dv"]
            seq += mutation["dseq"]
            pos_mdeg, vel_deg_s = mutation["p"], mutation["v"]
            self.stats["feedback_mutated"] += 1
            if mutation["count"] is not None:
                mutation["count"] -= 1
                if mutation["count"] <= 0:
                    del self._mutations[i]
        fb = self._feedback_frame(i, p_rad, v_rad_s, seq, mode, pos_mdeg, vel_deg_s)
        self._tx(self.codec.encode(fb), now)
        if self._thread is not None:
            # Again once it is out: a thread preempted before bus.send() stamps the frame late, and an idle repeat
            # timed from before would follow it closer than a controller's (the bridge sees a second device).
            self._last_fb_t[i] = time.monotonic()
        self.stats["feedback_sent"] += 1
        if i in self._duplicates:                              # a second device with the same joint ID
            dup = self._feedback_frame(i, self._p[i] + self._duplicates[i], self._v[i], int(self._applied_seq[i]),
                                       mode)
            self._tx(self.codec.encode(dup), now)
            self.stats["duplicate_feedback_sent"] += 1

    def _feedback_frame(self, i: int, p_rad: float, v_rad_s: float, seq: int, mode: int,
                        pos_mdeg: int | None = None, vel_deg_s: float | None = None) -> Feedback:
        if pos_mdeg is None:
            pos_mdeg = int(round((p_rad - self._zero[i]) * MDEG_PER_RAD))
        pos_mdeg = max(FB_POSITION_MIN_MDEG, min(FB_POSITION_MAX_MDEG, int(pos_mdeg)))
        if vel_deg_s is None:
            vel_deg_s = math.degrees(v_rad_s)
        vel = max(-VELOCITY_MAX_DEG_S, min(VELOCITY_MAX_DEG_S, float(vel_deg_s)))
        return Feedback(i + 1, pos_mdeg, vel, mode == JointMode.ENABLED, bool(self._zeroed[i]),
                        bool(self._limit_flag[i]), bool(self._wd_flag[i]), mode == JointMode.ESTOP,
                        mode == JointMode.FAULT, int(self._error[i]), seq & 0xFF)

    def _tx(self, msg: can.Message, now: float) -> None:
        if self._bus_off:
            return
        if self._drop_tx and self._rng.random() < self._drop_tx:
            self.stats["tx_dropped"] += 1
            return
        delay_s = self._delay_s + (self._delay_growth * (now - self._delay_growth_t0) if self._delay_growth else 0.0)
        if delay_s > 0.0:
            heapq.heappush(self._delayed, (now + delay_s, next(self._tie), msg))
            return
        self._send_raw(msg)

    def _send_raw(self, msg: can.Message) -> None:
        try:
            self.bus.send(msg, timeout=SEND_TIMEOUT_S)
            self.stats["frames_sent"] += 1
        except Exception:  # noqa: BLE001 - the real controller would just miss the slot
            self.stats["tx_errors"] += 1


def _floats7(x) -> list[float]:
    """A scalar or a (7,) array as 7 Python floats (np.broadcast_to costs ~12 us a call here)."""
    a = np.asarray(x, dtype=float)
    return [float(a)] * N_JOINTS if a.ndim == 0 else a.reshape(N_JOINTS).tolist()


def _vec(values, what: str) -> np.ndarray:
    arr = np.asarray(values, dtype=float).reshape(-1)
    if arr.shape != (N_JOINTS,) or not np.all(np.isfinite(arr)):
        raise ValueError(f"{what} must be {N_JOINTS} finite numbers, got {values!r}")
    return arr


def _index(joint: int) -> int:
    joint = int(joint)
    if joint not in JOINTS:
        raise ValueError(f"joint must be 1..{N_JOINTS}, got {joint}")
    return joint - 1
