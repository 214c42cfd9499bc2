"""MrjSimulator as a peer on a virtual bus, driven by hand-made frames (no CanBridge)."""
import math
import time
import uuid

import can
import numpy as np
import pytest

from armangle_ik_ros.can_bridge import MrjCodec, open_bus
from armangle_ik_ros.can_bridge.protocol import (
    Ack,
    AckResult,
    Command,
    CommandCode,
    ErrorCode,
    Feedback,
    Heartbeat,
    JointMode,
    Setpoint,
)
from armangle_ik_ros.kinematics.arm import ArmModel
from armangle_ik_ros.mrj_sim import MrjSimulator, cli

ARM = ArmModel.preset("iiwa14")
CODEC = MrjCodec()


class Host:
    """A hand-driven host on the bus: sends frames, collects decoded replies."""

    def __init__(self, **sim_kwargs):
        ch = f"sim-{uuid.uuid4().hex}"
        self.sim_bus = open_bus("virtual", ch)
        self.bus = open_bus("virtual", ch)
        self.sim = MrjSimulator(self.sim_bus, ARM, **sim_kwargs).start()
        self.seq = 0

    def send(self, frame):
        self.bus.send(CODEC.encode(frame))

    def command(self, joint, code, magic=0, arg=0, timeout_s=1.0):
        self.seq = (self.seq + 1) & 0xFF
        self.send(Command(joint, code, self.seq, magic, arg))
        return self.wait_for(lambda f: isinstance(f, Ack) and f.joint == joint and f.seq == self.seq, timeout_s)

    def wait_for(self, pred, timeout_s=1.0):
        t_end = time.monotonic() + timeout_s
        while time.monotonic() < t_end:
            m = self.bus.recv(timeout=0.01)
            if m is not None:
                f = CODEC.decode(m)
                if pred(f):
                    return f
        raise AssertionError("no matching frame")

    def feedback(self, joint, timeout_s=1.0):
        return self.wait_for(lambda f: isinstance(f, Feedback) and f.joint == joint, timeout_s)

    def drain(self):
        out = []
        while (m := self.bus.recv(timeout=0)) is not None:
            out.append(CODEC.decode(m))
        return out

    def close(self):
        self.sim.stop()
        self.sim_bus.shutdown()
        self.bus.shutdown()


@pytest.fixture
def host():
    h = Host()
    yield h
    h.close()


def stream(host, joint, offsets_mdeg, period_s=0.005):
    """Set-points every period_s; returns time.monotonic() just after the last one went out."""
    t_sent = None
    for k, off in enumerate(offsets_mdeg):
        host.send(Setpoint(joint, int(off), 500.0, k & 0xFF, k == 0))
        t_sent = time.monotonic()
        host.send(Heartbeat(k, 1))
        time.sleep(period_s)
    return t_sent


def test_enable_move_is_velocity_limited_and_reaches_target(host):
    sim = host.sim
    ack = host.command(1, CommandCode.ENABLE)
    assert ack.result == AckResult.OK and ack.mode == JointMode.ENABLED
    fb = host.feedback(1)
    assert fb.enabled and fb.position_mdeg == 0
    # Step set-point of 30 deg: the joint must not jump there.
    t0 = time.monotonic()
    v, q = [], []
    while time.monotonic() - t0 < 0.8:
        host.send(Setpoint(1, 30_000, 500.0, 0, False))
        v.append(sim.velocity_rad_s()[0])
        q.append(sim.position_rad()[0])
        time.sleep(0.005)
    v, q = np.array(v), np.array(q)
    vmax = ARM.velocity_limit_rad_s[0]
    assert v.max() <= vmax + 1e-12
    assert v.max() > 0.99 * vmax  # it did run at the limit (30 deg at 85 deg/s)
    k_first_move = int(np.argmax(q > 1e-9))
    assert q[k_first_move] < math.radians(2.0)  # no jump to the target
    assert abs(q[-1] - math.radians(30)) < math.radians(0.01)
    host.drain()
    host.send(Setpoint(1, 30_000, 500.0, 0, False))
    fb = host.feedback(1)
    assert abs(fb.position_mdeg - 30_000) <= 10


def test_speed_limit_field_caps_velocity(host):
    host.command(2, CommandCode.ENABLE)
    t0 = time.monotonic()
    q0 = host.sim.position_rad()[1]
    while time.monotonic() - t0 < 0.3:
        host.send(Setpoint(2, 90_000, 10.0, 0, False))  # 10 deg/s
        time.sleep(0.005)
    dq = host.sim.position_rad()[1] - q0
    assert 0 < dq <= math.radians(10.0) * (time.monotonic() - t0) * 1.05


def test_feedback_after_every_setpoint_and_10hz_idle(host):
    host.drain()
    time.sleep(0.5)
    idle = [f for f in host.drain() if isinstance(f, Feedback) and f.joint == 4]
    assert 3 <= len(idle) <= 7  # 10 Hz for 0.5 s
    host.command(4, CommandCode.ENABLE)
    host.drain()
    for k in range(20):
        host.send(Setpoint(4, 0, 100.0, k, False))
    time.sleep(0.1)
    fbs = [f for f in host.drain() if isinstance(f, Feedback) and f.joint == 4]
    assert len(fbs) >= 20


def test_watchdog_holds_and_reports(host):
    sim = host.sim
    host.command(3, CommandCode.ENABLE)
    # ~80 deg/s ramp; the watchdog counts from the last set-point's arrival (its bus timestamp)
    t_last = stream(host, 3, np.arange(0, 40_000, 400), 0.005)
    fb = host.wait_for(lambda f: isinstance(f, Feedback) and f.joint == 3 and f.watchdog, 1.0)
    t_trip = time.monotonic()
    assert fb.fault and fb.error == ErrorCode.WATCHDOG
    assert 0.09 <= t_trip - t_last <= 0.2
    time.sleep(0.1)
    p1 = sim.position_rad()[2]
    time.sleep(0.05)
    assert sim.position_rad()[2] == p1 and sim.velocity_rad_s()[2] == 0.0
    # Set-points are ignored until CLEAR_FAULT.
    host.send(Setpoint(3, 0, 100.0, 0, False))
    time.sleep(0.05)
    assert sim.position_rad()[2] == p1
    assert host.command(3, CommandCode.CLEAR_FAULT).mode == JointMode.DISABLED


def test_set_watchdog_ms(host):
    assert host.command(5, CommandCode.SET_WATCHDOG_MS, arg=5).result == AckResult.BAD_ARGUMENT
    ack = host.command(5, CommandCode.SET_WATCHDOG_MS, arg=300)
    assert ack.result == AckResult.OK and ack.arg == 300
    host.command(5, CommandCode.ENABLE)
    host.send(Setpoint(5, 0, 100.0, 0, False))
    t0 = time.monotonic()
    host.wait_for(lambda f: isinstance(f, Feedback) and f.joint == 5 and f.watchdog, 1.0)
    assert time.monotonic() - t0 >= 0.28


def test_set_zero_needs_disabled_and_magic(host):
    sim = host.sim
    host.command(6, CommandCode.ENABLE)
    stream(host, 6, np.arange(0, 20_000, 400))
    assert host.command(6, CommandCode.SET_ZERO, magic=0xA5).result == AckResult.REJECTED_STATE
    assert host.command(6, CommandCode.DISABLE).mode == JointMode.DISABLED
    time.sleep(0.1)  # braking to a stop
    assert sim.velocity_rad_s()[5] == 0.0
    assert host.command(6, CommandCode.SET_ZERO, magic=0x00).result == AckResult.BAD_MAGIC
    q_before = sim.position_rad()[5]
    assert host.command(6, CommandCode.SET_ZERO, magic=0xA5).result == AckResult.OK
    fb = host.feedback(6)
    assert fb.position_mdeg == 0 and fb.zeroed
    assert sim.position_rad()[5] == pytest.approx(q_before)


def test_setpoint_beyond_hard_limit_faults(host):
    host.command(7, CommandCode.ENABLE)
    beyond = int(math.degrees(ARM.upper_rad[6]) * 1000) + 2_500  # limit + 2.5 deg (> 2 deg margin)
    host.send(Setpoint(7, beyond, 100.0, 0, False))
    fb = host.wait_for(lambda f: isinstance(f, Feedback) and f.joint == 7 and f.fault, 1.0)
    assert fb.limit and fb.error == ErrorCode.LIMIT
    assert host.sim.modes()[6] is JointMode.FAULT
    assert host.command(7, CommandCode.ENABLE).result == AckResult.REJECTED_STATE


def test_any_estop_frame_stops_all_until_clear(host):
    host.command(1, CommandCode.ENABLE)
    host.bus.send(can.Message(arbitration_id=0x010, data=b"", is_extended_id=False))  # empty E-STOP
    fb = host.wait_for(lambda f: isinstance(f, Feedback) and f.estop, 1.0)
    assert fb.error == ErrorCode.ESTOP
    assert host.sim.modes() == (JointMode.ESTOP,) * 7
    assert host.command(1, CommandCode.ENABLE).result == AckResult.REJECTED_STATE
    assert host.command(1, CommandCode.DISABLE).result == AckResult.OK  # always allowed
    assert host.command(1, CommandCode.CLEAR_FAULT).mode == JointMode.DISABLED
    assert host.command(1, CommandCode.ENABLE).result == AckResult.OK


def test_estop_button_on_one_joint_stops_it_and_sends_no_frame(host):
    host.command(3, CommandCode.ENABLE)
    host.drain()
    host.sim.press_estop(3)
    fb = host.wait_for(lambda f: isinstance(f, Feedback) and f.joint == 3 and f.estop, 1.0)
    assert fb.error == ErrorCode.ESTOP and not fb.enabled
    assert host.sim.modes()[2] is JointMode.ESTOP
    assert all(m is not JointMode.ESTOP for k, m in enumerate(host.sim.modes()) if k != 2)
    assert not any(m.arbitration_id == 0x010 for m in host.drain())    # the host learns it from feedback only
    assert host.command(3, CommandCode.ENABLE).result == AckResult.REJECTED_STATE
    assert host.command(3, CommandCode.CLEAR_FAULT).mode == JointMode.DISABLED


def test_not_zeroed_joint_refuses_enable():
    h = Host(zeroed=False)
    try:
        assert h.command(1, CommandCode.ENABLE).result == AckResult.NOT_ZEROED
        assert h.command(1, CommandCode.SET_ZERO, magic=0xA5).result == AckResult.OK
        assert h.command(1, CommandCode.ENABLE).result == AckResult.OK
    finally:
        h.close()


def test_fault_injection(host):
    sim = host.sim
    sim.stop_feedback(2)
    host.drain()
    time.sleep(0.3)
    assert not any(isinstance(f, Feedback) and f.joint == 2 for f in host.drain())
    sim.resume_feedback(2)
    host.feedback(2)
    sim.inject_error(4, ErrorCode.OVERTEMP)
    fb = host.wait_for(lambda f: isinstance(f, Feedback) and f.joint == 4 and f.fault, 0.5)
    assert fb.error == ErrorCode.OVERTEMP
    sim.delay_frames(0.1)
    host.drain()
    t0 = time.monotonic()
    ack = host.command(1, CommandCode.DISABLE)
    assert ack.result == AckResult.OK and time.monotonic() - t0 >= 0.09
    sim.delay_frames(0.0)
    time.sleep(0.15)  # let the frames already held back go out
    sim.drop_frames(tx_prob=1.0)
    host.drain()
    time.sleep(0.25)
    assert host.drain() == []
    sim.drop_frames()
    sim.go_bus_off()
    err = None
    t_end = time.monotonic() + 1.0
    while err is None and time.monotonic() < t_end:
        m = host.bus.recv(timeout=0.01)
        if m is not None and m.is_error_frame:
            err = m
    assert err is not None
    time.sleep(0.25)
    assert host.bus.recv(timeout=0) is None or all(not isinstance(f, Feedback) for f in host.drain())
    sim.recover_bus()
    host.feedback(1)


# Issue 11: the sequence echo, refusals at standstill, and the fault injection the supervision tests use ------
def test_feedback_echoes_the_sequence_of_the_last_applied_setpoint(host):
    host.command(2, CommandCode.ENABLE)
    host.drain()
    for seq in (17, 18, 200):
        host.send(Setpoint(2, 1000, 100.0, seq, False))
        fb = host.wait_for(lambda f, seq=seq: isinstance(f, Feedback) and f.joint == 2 and f.seq == seq)
        assert fb.enabled
    time.sleep(0.25)                                            # idle: the echo repeats
    idle = [f for f in host.drain() if isinstance(f, Feedback) and f.joint == 2]
    assert idle and all(f.seq == 200 for f in idle)
    host.command(2, CommandCode.DISABLE)
    host.drain()
    host.send(Setpoint(2, 5000, 100.0, 201, False))              # ignored while disabled: not applied
    assert host.feedback(2).seq == 200


def test_set_zero_and_enable_are_refused_while_a_joint_moves(host):
    sim = host.sim
    sim.drift_joint(3, 0.02)                                    # pushed by hand, brake slipping
    time.sleep(0.05)
    assert host.command(3, CommandCode.SET_ZERO, magic=0xA5).result == AckResult.MOVING
    assert host.command(3, CommandCode.ENABLE).result == AckResult.MOVING
    sim.drift_joint(3, 0.0)
    time.sleep(0.02)
    assert host.command(3, CommandCode.SET_ZERO, magic=0xA5).result == AckResult.OK


def test_remote_frame_on_the_estop_id_stops_all(host):
    host.command(1, CommandCode.ENABLE)
    host.bus.send(can.Message(arbitration_id=0x010, is_remote_frame=True, dlc=0, is_extended_id=False))
    host.wait_for(lambda f: isinstance(f, Feedback) and f.estop, 1.0)
    assert host.sim.modes() == (JointMode.ESTOP,) * 7


def test_clamped_watchdog_echoes_what_the_joint_applied(host):
    host.sim.clamp_watchdog(4, 50)
    ack = host.command(4, CommandCode.SET_WATCHDOG_MS, arg=300)
    assert ack.result == AckResult.OK and ack.arg == 50
    assert host.command(5, CommandCode.SET_WATCHDOG_MS, arg=300).arg == 300


def test_stuck_joint_stays_put_and_reports(host):
    sim = host.sim
    host.command(1, CommandCode.ENABLE)
    sim.stick_joint(1)
    q0 = sim.position_rad()[0]
    stream(host, 1, np.full(40, 10_000))
    assert sim.position_rad()[0] == q0 and host.feedback(1).enabled
    sim.free_joint(1)                                            # freed while still ENABLED: the servo goes on
    stream(host, 1, np.full(40, 10_000))
    assert sim.position_rad()[0] > q0 + math.radians(1.0)


def test_duplicate_joint_answers_each_setpoint_twice(host):
    host.command(6, CommandCode.ENABLE)
    host.sim.duplicate_joint(6, offset_rad=math.radians(0.5))
    host.drain()
    host.send(Setpoint(6, 0, 100.0, 42, False))
    time.sleep(0.05)
    fbs = [f for f in host.drain() if isinstance(f, Feedback) and f.joint == 6 and f.seq == 42]
    assert len(fbs) == 2 and abs(fbs[1].position_mdeg - fbs[0].position_mdeg) == 500


def test_second_host_streams_setpoints_the_joint_obeys(host):
    host.command(2, CommandCode.ENABLE)
    host.sim.second_host(joint=2, period_s=0.005, offset_rad=math.radians(1.0))
    time.sleep(0.3)
    frames = host.drain()
    foreign = [f for f in frames if isinstance(f, Setpoint) and f.joint == 2]
    assert len(foreign) >= 20
    fbs = [f for f in frames if isinstance(f, Feedback) and f.joint == 2]
    assert {f.seq for f in fbs} & {f.seq for f in foreign}      # it applied them (its echo shows their seq)
    assert host.sim.position_rad()[1] > math.radians(1.0)        # and moved: 1 deg ahead each time


def test_growing_delay_makes_the_answers_later_and_later(host):
    host.command(3, CommandCode.SET_WATCHDOG_MS, arg=5000)
    host.command(3, CommandCode.ENABLE)
    t_start = time.monotonic()
    host.sim.grow_delay(0.2)                                     # +0.2 s of delay per second

    def latency(k):
        t0 = time.monotonic()
        host.send(Setpoint(3, 0, 100.0, k, False))
        host.wait_for(lambda f: isinstance(f, Feedback) and f.joint == 3 and f.seq == k, 1.0)
        return time.monotonic() - t0
    lat0 = latency(1)
    time.sleep(max(0.0, t_start + 0.4 - time.monotonic()))
    lat1 = latency(2)                                            # sent 0.4 s on: 80 ms more delay
    assert lat1 > lat0 + 0.06, (lat0, lat1)


def test_mutated_feedback_counts_and_waits_for_its_ack(host):
    sim = host.sim
    host.command(5, CommandCode.SET_WATCHDOG_MS, arg=5000)
    sim.mutate_feedback(5, position_offset_rad=math.radians(30.0), count=1, after_ack=CommandCode.ENABLE)
    host.drain()
    time.sleep(0.25)
    assert all(abs(f.position_mdeg) < 100 for f in host.drain() if isinstance(f, Feedback) and f.joint == 5)
    host.send(Command(5, CommandCode.ENABLE, 99))
    first = host.wait_for(lambda f: isinstance(f, Feedback) and f.joint == 5)   # the one after the ACK
    assert first.position_mdeg == 30_000
    assert abs(host.feedback(5).position_mdeg) < 100                             # once only
    sim.mutate_feedback(5, seq_offset=3, velocity_deg_s=-999.0)
    host.send(Setpoint(5, 0, 100.0, 10, False))
    fb = host.wait_for(lambda f: isinstance(f, Feedback) and f.joint == 5 and f.seq == 13)
    assert fb.velocity_deg_s == pytest.approx(-999.0)
    sim.clear_injections()
    host.send(Setpoint(5, 0, 100.0, 11, False))
    assert host.wait_for(lambda f: isinstance(f, Feedback) and f.joint == 5 and f.seq == 11).velocity_deg_s == 0.0


def test_frames_are_acted_on_at_their_bus_timestamps_when_the_thread_is_late(host):
    """A starved simulator thread answers late, but the joint does what a controller that stamps frames on
    arrival does: set-points sent 5 ms apart while the thread was held are applied 5 ms apart."""
    sim = host.sim
    host.command(1, CommandCode.ENABLE)
    step_mdeg = 300                                              # 60 deg/s ramp at 5 ms
    k = 0
    for _ in range(60):                                          # up to speed
        host.send(Setpoint(1, k * step_mdeg, 500.0, k & 0xFF, False))
        k += 1
        time.sleep(0.005)
    host.drain()
    seqs = []
    with sim._lock:                                              # the simulator thread cannot run meanwhile
        for _ in range(12):
            host.send(Setpoint(1, k * step_mdeg, 500.0, k & 0xFF, False))
            seqs.append(k & 0xFF)
            k += 1
            time.sleep(0.005)
    time.sleep(0.05)
    fbs = {f.seq: f for f in host.drain() if isinstance(f, Feedback) and f.joint == 1 and f.seq in seqs}
    pos = np.array([fbs[s].position_mdeg for s in seqs])
    # Each answer shows the joint further on by about a step (the sleeps' jitter aside), not one position for
    # the whole batch.
    assert np.all(np.diff(pos) > 100), np.diff(pos)


def test_receive_fuzz_1e5_frames_never_crash():
    bus = open_bus("virtual", f"simfuzz-{uuid.uuid4().hex}")  # nobody listens: replies go nowhere
    try:
        sim = MrjSimulator(bus, ARM)
        rng = np.random.default_rng(77)
        n = 100_000
        ids = rng.choice(np.r_[0x010, 0x011, 0x101:0x108, 0x201:0x208, 0x281:0x288, 0x301:0x308,
                               rng.integers(0, 0x800, 64)], n)
        dlcs = np.where(rng.random(n) < 0.8, 8, rng.integers(0, 9, n))
        payload = rng.integers(0, 256, (n, 8), dtype=np.uint8)
        known = CODEC.known_ids
        expected_rejected = 0
        for k in range(n):
            fid, dlc = int(ids[k]), int(dlcs[k])
            m = can.Message(arbitration_id=fid, data=payload[k, :dlc].tobytes(), is_extended_id=False)
            expected_rejected += fid not in known or (fid != 0x010 and dlc != 8)
            sim.handle_frame(m)
        assert sim.stats["frames_received"] == n
        assert sim.stats["frames_rejected"] == expected_rejected
        q = sim.position_rad()
        assert np.all(np.isfinite(q))
    finally:
        bus.shutdown()


def test_cli_demo_runs():
    ch = f"cli-{uuid.uuid4().hex}"
    # 40 cycles and 100 periods: the suite shares its CPUs (see test_can_bridge.FUNCTIONAL_CFG).
    assert cli.main(["--demo", "--channel", ch, "--feedback-timeout-cycles", "40", "--loop-stall-periods", "100"]) == 0
    assert cli.main(["--duration-s", "0.2", "--status-hz", "0", "--channel", ch]) == 0


# Servo model (issue 10): second-order position loop, own limits, following lag ------------------------
class Stepped:
    """A simulator that is not started, fed frames and stepped through time by hand: deterministic."""

    def __init__(self, **kwargs):
        self.bus = open_bus("virtual", f"step-{uuid.uuid4().hex}")
        self.sim = MrjSimulator(self.bus, ARM, **kwargs)
        # Simulated time far ahead of the clock, so that position_rad() (which integrates up to now) does not move.
        self.t = time.monotonic() + 1e6
        self.sim.advance(self.t)
        self.sim.handle_frame(CODEC.encode(Command(1, CommandCode.ENABLE, 1)), self.t)

    def run(self, setpoint_mdeg, duration_s, period_s=0.001):
        """Joint 1: set-point(s) every 5 ms, physics every period_s. setpoint_mdeg: a number or f(t)."""
        out, next_sp = [], self.t
        for _ in range(int(round(duration_s / period_s))):
            if self.t >= next_sp - 1e-12:
                sp = setpoint_mdeg(self.t) if callable(setpoint_mdeg) else setpoint_mdeg
                self.sim.handle_frame(CODEC.encode(Setpoint(1, int(sp), 500.0, 0, False)), self.t)
                next_sp += 0.005
            self.t += period_s
            self.sim.advance(self.t)
            out.append((self.t, self.sim.position_rad()[0], self.sim.velocity_rad_s()[0]))
        return np.array(out)

    def close(self):
        self.bus.shutdown()


def test_servo_small_step_is_second_order_with_the_set_damping():
    # A small step stays in the linear range: overshoot and peak time are those of a second-order loop,
    # exp(-pi zeta / sqrt(1 - zeta^2)) and pi / (w sqrt(1 - zeta^2)).
    zeta, f_hz = 0.5, 10.0
    s = Stepped(servo_damping=zeta, servo_bandwidth_hz=f_hz)
    try:
        step = math.radians(0.2)
        r = s.run(200, 0.3)
    finally:
        s.close()
    t, q = r[:, 0] - r[0, 0], r[:, 1]
    overshoot = (q.max() - step) / step
    w = 2 * math.pi * f_hz
    assert overshoot == pytest.approx(math.exp(-math.pi * zeta / math.sqrt(1 - zeta**2)), abs=0.02)
    assert t[np.argmax(q)] == pytest.approx(math.pi / (w * math.sqrt(1 - zeta**2)), abs=0.003)
    assert abs(q[-1] - step) < 1e-6


def test_servo_ramp_lags_by_velocity_over_position_gain_plus_following_lag():
    v = 0.5  # rad/s, a ramp set-point
    lags = {}
    for extra_s in (0.0, 0.02):
        s = Stepped(servo_bandwidth_hz=15.0, servo_damping=0.8, following_lag_s=extra_s)
        try:
            r = s.run(lambda t, t0=s.t: math.degrees(v * (t - t0)) * 1000, 0.6)
            t0 = r[0, 0] - 0.001
        finally:
            s.close()
        t, q = r[:, 0] - t0, r[:, 1]
        late = t > 0.4
        lags[extra_s] = float(np.mean(v * t[late] - q[late]))
        assert np.allclose(r[late, 2], v, atol=0.01)           # tracking the speed, lagging in position
    kp = 2 * math.pi * 15.0 / (2 * 0.8)
    half_period = v * 0.005 / 2                               # set-points are held for 5 ms
    assert lags[0.0] == pytest.approx(v / kp + half_period, rel=0.05)
    assert lags[0.02] - lags[0.0] == pytest.approx(v * 0.02, rel=0.05)


def test_servo_big_step_respects_its_own_limits_without_overshoot():
    s = Stepped(accel_limit_rad_s2=10.0, velocity_limit_rad_s=1.0)
    try:
        r = s.run(40_000, 1.5)
    finally:
        s.close()
    q, v = r[:, 1], r[:, 2]
    a = np.diff(v) / 0.001
    assert np.abs(v).max() <= 1.0 + 1e-12 and np.abs(v).max() > 0.99
    assert np.abs(a).max() <= 10.0 * (1 + 1e-6)                  # (simulated clock round-off)
    # The braking curve: no step overshoot, only the linear loop's last few thousandths of a degree.
    assert q.max() <= math.radians(40.0 + 0.005)
    assert abs(q[-1] - math.radians(40.0)) < 1e-5
