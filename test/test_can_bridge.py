"""CanBridge against the simulated controller on python-can virtual buses (each test its own channel)."""
import dataclasses
import math
import re
import threading
import time
import uuid

import can
import numpy as np
import pytest
from can.interfaces.virtual import VirtualBus

from armangle_ik_ros.can_bridge import (
    BridgeConfig,
    BridgeError,
    BridgeState,
    CanBridge,
    JointMap,
    LimitError,
    MrjCodec,
    SupervisionConfig,
    open_bus,
)
from armangle_ik_ros.can_bridge.protocol import (
    ACK_BASE_ID,
    COMMAND_BASE_ID,
    ESTOP_ID,
    FEEDBACK_BASE_ID,
    HEARTBEAT_ID,
    SETPOINT_BASE_ID,
    CommandCode,
    ErrorCode,
    JointMode,
)
from armangle_ik_ros.kinematics.arm import ArmModel
from armangle_ik_ros.mrj_sim import MrjSimulator

ARM = ArmModel.preset("iiwa14")
CODEC = MrjCodec()
MDEG_RAD = math.pi / 180_000.0  # independent of the package constant
# The suite shares a 2-core machine with other jobs, so the in-process simulator thread can be
# starved for tens of ms, at times 100+ ms. Functional tests therefore allow 40 cycles (200 ms) of feedback
# silence and of data age (the sequence echo: stricter than silence, a starved simulator answers a batch late);
# the 3-cycle default is exercised by test_stop_one_joint_feedback_faults_within_timeout_cycles.
# Loop supervision likewise: a test thread that computes (a solve, 1e5 commands) or a loaded machine stalls the
# stream thread for 100+ ms here, so 100 periods (0.5 s) rather than the default 10; test_can_supervision trips
# it with a blocked recv. And the joints' watchdog to match (500 ms, as the node tests): at 100 ms a 100+ ms
# stall of this process faulted test_wire_eq54_path_streams_every_cycle in a fresh-clone CI run ("joint 1:
# reports fault+watchdog"); test_killed_stream_joints_hold_within_watchdog trips the 100 ms default.
FUNCTIONAL_CFG = BridgeConfig(feedback_timeout_cycles=40, watchdog_ms=500,
                              supervision=SupervisionConfig(loop_stall_periods=100))


def wait_until(pred, timeout_s=2.0, step_s=0.005):
    t_end = time.monotonic() + timeout_s
    while time.monotonic() < t_end:
        if pred():
            return True
        time.sleep(step_s)
    return pred()


class Rig:
    """Simulator, bridge and a passive listener on one fresh virtual channel."""

    def __init__(self, cfg=None, sim_kwargs=None, bridge_bus=None, start_bridge=True):
        self.channel = f"test-{uuid.uuid4().hex}"
        self.buses = []
        # The bridge's bus first: python-can's virtual bus hands a frame to each receiver in turn, in the order
        # they opened, and a receiver that reacts at once (the simulator) can answer before a later one has it. A
        # real bus delivers to all at once; with the bridge first, a frame the listener sends "from another
        # node" (an E-STOP) reaches the bridge before the joints' answers to it do (a CI run saw the joints'
        # "reports E-STOP" win the race).
        bbus = bridge_bus(self.channel) if bridge_bus else self.bus()
        if bridge_bus:
            self.buses.append(bbus)
        self.sim = MrjSimulator(self.bus(), ARM, **(sim_kwargs or {})).start()
        self.listener = self.bus()
        self.cfg = cfg or FUNCTIONAL_CFG
        self.bridge = CanBridge(bbus, ARM, self.cfg)
        if start_bridge:
            self.bridge.start()

    def bus(self):
        b = open_bus("virtual", self.channel)
        self.buses.append(b)
        return b

    def drain(self):
        """Everything the listener saw so far, in bus order."""
        out = []
        while True:
            m = self.listener.recv(timeout=0)
            if m is None:
                return out
            out.append(m)

    def close(self):
        self.bridge.close()
        self.sim.stop()
        for b in self.buses:
            b.shutdown()


@pytest.fixture
def rig():
    r = Rig()
    yield r
    r.close()


@pytest.fixture
def idle_bridge():
    """A bridge with no bus, never started: for what it checks before its state. Its Ruckig objects are released
    (nanobind reports any still alive at exit as leaks)."""
    b = CanBridge(None, ARM)
    yield b
    b.motion.release()


def setpoints_model(msgs, jmap, joint=None):
    """Decode set-point frames to model radians with our own formula: (n_frames, 7) per joint columns."""
    rows = []
    for m in msgs:
        if SETPOINT_BASE_ID < m.arbitration_id <= SETPOINT_BASE_ID + 7:
            j = m.arbitration_id - SETPOINT_BASE_ID
            if joint is None or j == joint:
                off = int.from_bytes(bytes(m.data[:4]), "little", signed=True)
                rows.append((j, jmap.zero_offset_rad[j - 1] + jmap.direction[j - 1] * off * MDEG_RAD))
    return rows


# Pure mapping / ramp ---------------------------------------------------------------------------------
def test_joint_map_rejects_bad_targets_without_clamping():
    jm = JointMap(ARM, (0.0,) * 7, (1,) * 7)
    q = ARM.mid_rad.copy()
    for bad in (np.nan, np.inf, -np.inf):
        qq = q.copy()
        qq[4] = bad
        with pytest.raises(ValueError, match=r"\[5\]"):
            jm.to_wire(qq)
    qq = q.copy()
    qq[2] = ARM.upper_rad[2] + 1e-6
    with pytest.raises(LimitError, match="joint 3"):
        jm.to_wire(qq)
    with pytest.raises(ValueError):
        jm.to_wire(np.zeros(6))
    assert np.all(jm.to_wire(ARM.upper_rad) <= jm.wire_upper_mdeg)


@pytest.mark.parametrize("bad", [
    np.zeros((7, 1)), np.zeros((1, 7)), np.zeros((1, 1, 7)),       # were flattened
    [True] * 7, np.ones(7, dtype=bool), [0.0] * 6 + [True],          # were read as 0.0 / 1.0
    np.full(7, 0.1 + 5j), [0.1] * 6 + [0.1 + 0j],                    # the imaginary part was dropped
    ["0.1"] * 7, np.array([0.1] * 7, dtype=object), None, {j: 0.0 for j in range(7)},
])
def test_targets_that_are_not_seven_real_numbers_are_refused_not_converted(idle_bridge, bad):
    b = idle_bridge                               # validation comes before the state check
    with pytest.raises(ValueError) as err:
        b.command(bad)
    assert not isinstance(err.value, LimitError) and "target must" in str(err.value)
    if bad is not None:                           # (set_zero's default pose)
        with pytest.raises(ValueError, match="target must"):
            b.set_zero(pose_model_rad=bad)        # the other entry point that takes a joint vector


@pytest.mark.parametrize("good", [np.zeros(7, dtype=np.int64), np.zeros(7, dtype=np.float32), [0] * 7,
                                  tuple([0.0] * 7), list(np.zeros(7))])
def test_real_numeric_targets_pass_validation(idle_bridge, good):
    b = idle_bridge
    with pytest.raises(BridgeError, match="DISABLED"):                # past validation: refused for the state
        b.command(good)
    assert b.map.validate(good).dtype == float


def test_limit_error_prints_the_target_it_refused():
    jm = JointMap(ARM, (0.0,) * 7, (1,) * 7)
    q = ARM.mid_rad.copy()
    q[6] = 1e308                                  # math.degrees(1e308) is inf: no "inf deg"
    with pytest.raises(LimitError) as err:
        jm.validate(q)
    assert f"joint 7: {float(q[6])!r} rad not in" in str(err.value) and "inf" not in str(err.value)
    q[6] = ARM.upper_rad[6] + 1e-9                # prints as the limit at 4 decimals in degrees
    with pytest.raises(LimitError) as err:
        jm.validate(q)
    assert f"joint 7: {float(q[6])!r} rad (" in str(err.value) and float(q[6]) != float(ARM.upper_rad[6])


def test_joint_map_zero_offset_and_direction():
    zero = np.deg2rad([10, -20, 0, 30, 0, -5, 1])
    sign = (1, -1, 1, -1, 1, 1, -1)
    jm = JointMap(ARM, zero, sign)
    q = np.deg2rad([15, -10, 3, 20, -7, 0, 100])
    counts = jm.to_wire(q)
    expected = np.rint(np.array(sign) * np.rad2deg(q - zero) * 1000).astype(int)
    assert counts.tolist() == expected.tolist()
    assert np.allclose(jm.to_model(counts), q, atol=1e-3 * math.pi / 180)


def test_config_validation():
    with pytest.raises(ValueError, match="velocity limit"):
        CanBridge(None, ARM, BridgeConfig(v_max_rad_s=10.0))
    with pytest.raises(ValueError, match="watchdog"):
        CanBridge(None, ARM, BridgeConfig(watchdog_ms=20, heartbeat_hz=50.0))
    with pytest.raises(ValueError, match="direction"):
        CanBridge(None, ARM, BridgeConfig(direction=(1, 1, 1, 0, 1, 1, 1)))
    with pytest.raises(ValueError, match="send_timeout_s"):
        CanBridge(None, ARM, BridgeConfig(send_timeout_s=0.0))
    with pytest.raises(ValueError, match="send_timeout_s .* below the loop stall time"):   # 100 ms: watchdog_ms
        CanBridge(None, ARM, BridgeConfig(send_timeout_s=0.1))


@pytest.mark.parametrize("change, what", [
    ({"standstill_rad_s": math.nan}, "standstill_rad_s must be in"),     # NaN: enable() took a drifting joint
    ({"standstill_rad_s": 0.5}, "standstill_rad_s must be in"),
    ({"enable_feedback_max_age_s": math.nan}, "enable_feedback_max_age_s must be in"),
    ({"supervision": SupervisionConfig(following_error_timeout_s=1e9)}, "following_error_timeout_s must be <="),
    ({"supervision": SupervisionConfig(following_error_window_rad=100.0)}, "following_error_window_rad must be in"),
    ({"supervision": SupervisionConfig(jump_speed_factor=math.inf)}, "jump_speed_factor must be in"),
])
def test_thresholds_that_would_switch_a_check_off_are_refused(change, what):
    """A NaN threshold compares False (its check passes whatever the joints do) and a huge one checks nothing:
    an adversarial probe enabled on a drifting joint (standstill NaN) and kept a stuck joint unreported
    (timeout 1e9 s). Each is refused, naming its range."""
    with pytest.raises(ValueError, match=what):
        CanBridge(None, ARM, dataclasses.replace(BridgeConfig(), **change))


def test_follow_refuses_what_is_not_a_sampled_path(idle_bridge):
    b = idle_bridge                               # checked before the state
    for bad in (None, np.zeros((10, 7)), {"q_rad": np.zeros((10, 7))}):
        with pytest.raises(TypeError, match="SampledPath"):
            b.follow(bad)


# Streaming against the simulator ---------------------------------------------------------------------
def test_enable_stream_reach_targets_disable(rig):
    b, sim = rig.bridge, rig.sim
    with pytest.raises(BridgeError):
        b.command(ARM.mid_rad)  # not enabled
    assert wait_until(lambda: np.all(np.isfinite(b.measured().position_rad)))
    b.enable()
    assert b.state is BridgeState.ENABLED
    assert sim.modes() == (JointMode.ENABLED,) * 7
    targets = [np.deg2rad([20, -30, 40, 50, -25, 35, 10]), np.deg2rad([-15, 10, -20, -30, 10, -5, -40])]
    for tgt in targets:
        b.command(tgt)

        def settled(tgt=tgt):
            m = b.measured()
            return np.all(np.abs(m.position_rad - tgt) < math.radians(0.01)) and np.all(m.velocity_rad_s == 0.0)
        assert wait_until(settled, 5.0), np.rad2deg(b.measured().position_rad - tgt)
        assert np.all(np.abs(sim.position_rad() - tgt) < math.radians(0.01))
        assert np.allclose(b.commanded(), tgt, atol=math.radians(0.001))
    b.disable()
    assert b.state is BridgeState.DISABLED
    assert sim.modes() == (JointMode.DISABLED,) * 7
    msgs = rig.drain()
    # First set-point after ENABLE equals the measured offset the joint reported after its ACK.
    for j in range(1, 8):
        ack_i = max(i for i, m in enumerate(msgs) if m.arbitration_id == ACK_BASE_ID + j
                    and m.data[0] == CommandCode.ENABLE)
        fb_i = next(i for i, m in enumerate(msgs) if i > ack_i and m.arbitration_id == FEEDBACK_BASE_ID + j)
        sp_i = next(i for i, m in enumerate(msgs) if i > ack_i and m.arbitration_id == SETPOINT_BASE_ID + j)
        assert CODEC.decode(msgs[sp_i]).offset_mdeg == CODEC.decode(msgs[fb_i]).position_mdeg
        assert msgs[sp_i].data[7] & 1  # Sp_First
    assert sim.stats["first_setpoint_mismatch"] == 0
    assert b.stats["frames_rejected"] == 0


def test_zero_offset_and_direction_end_to_end():
    zero = np.deg2rad([10, -20, 5, 30, 0, -5, 2])
    sign = (1, -1, 1, -1, 1, -1, 1)
    q0 = np.deg2rad([12, -15, 0, 25, 3, 0, 0])
    r = Rig(dataclasses.replace(FUNCTIONAL_CFG, zero_offset_rad=tuple(zero), direction=sign),
            dict(zero_offset_rad=zero, direction=sign, initial_position_rad=q0))
    try:
        b = r.bridge
        assert wait_until(lambda: np.all(np.abs(b.measured().position_rad - q0) < math.radians(0.001)))
        b.enable()
        tgt = np.deg2rad([25, -40, 15, 10, -10, 20, -10])
        b.command(tgt)
        assert wait_until(lambda: np.all(np.abs(r.sim.position_rad() - tgt) < math.radians(0.01)), 5.0)
    finally:
        r.close()


def test_fuzz_command_1e5_targets_wire_stays_safe(rig):
    b = rig.bridge
    b.enable()
    jm = b.map
    rng = np.random.default_rng(42)
    n = 100_000
    targets = rng.uniform(ARM.lower_rad, ARM.upper_rad, (n, 7))
    kind = rng.integers(0, 4, n)
    targets[kind == 1] *= rng.uniform(1.0, 50.0, (int((kind == 1).sum()), 7))
    special = rng.choice([np.nan, np.inf, -np.inf, 1e308, -1e308], (n, 7))
    mask = (kind == 2)[:, None] & (rng.random((n, 7)) < 0.4)
    targets[mask] = special[mask]
    valid = np.all(np.isfinite(targets), axis=1) & np.all((targets >= ARM.lower_rad) & (targets <= ARM.upper_rad),
                                                          axis=1)
    accepted = rejected = 0
    for k in range(n):
        if k % 64 == 0:
            # A real caller is not a pure busy loop; let the stream thread have the GIL now and then
            # (without this a CPU-bound caller starves every other Python thread: see the report).
            time.sleep(0)
        try:
            b.command(targets[k])
            accepted += 1
        except (ValueError, LimitError):
            rejected += 1
    time.sleep(0.05)
    assert b.state is BridgeState.ENABLED, b.last_fault
    b.disable()
    assert accepted == int(valid.sum()) and accepted + rejected == n
    rows = setpoints_model(rig.drain(), jm)
    assert len(rows) > 7 * 20
    per_joint = {j: np.array([q for jj, q in rows if jj == j]) for j in range(1, 8)}
    for j, q in per_joint.items():
        lo, hi, vmax = ARM.lower_rad[j - 1], ARM.upper_rad[j - 1], ARM.velocity_limit_rad_s[j - 1]
        assert np.all(q >= lo - 1e-12) and np.all(q <= hi + 1e-12), j
        assert np.all(np.abs(np.diff(q)) <= vmax / b.config.rate_hz + 1e-12), j
    assert rig.sim.stats["limit_faults"] == 0


def test_stop_one_joint_feedback_faults_within_timeout_cycles():
    rig = Rig(BridgeConfig())  # the default: 3 cycles
    try:
        _check_stop_feedback(rig)
    finally:
        rig.close()


def _check_stop_feedback(rig):
    b, sim = rig.bridge, rig.sim
    n_cycles = b.config.feedback_timeout_cycles
    assert n_cycles == 3
    b.enable()
    b.command(np.deg2rad([30, 20, 10, 0, 0, 0, 0]))
    time.sleep(0.1)
    sim.stop_feedback(3)
    assert wait_until(lambda: b.state is BridgeState.FAULT, 1.0)
    # Silence is a feedback timeout; when joint 3's last answers were already late (a loaded machine), its echo
    # ages past the same limit first and the data age reflex names it: either way joint 3, within N cycles.
    assert re.match(r"(joint 3: feedback timeout|data age: joint 3:)", b.last_fault), b.last_fault
    time.sleep(0.05)
    msgs = rig.drain()
    last_fb = max(i for i, m in enumerate(msgs) if m.arbitration_id == FEEDBACK_BASE_ID + 3)
    unanswered = [i for i, m in enumerate(msgs) if i > last_fb and m.arbitration_id == SETPOINT_BASE_ID + 3]
    # N cycles without an answer, plus at most one sent before the receive thread handled that last answer.
    assert 1 <= len(unanswered) <= n_cycles + 1
    first_disable = min(i for i, m in enumerate(msgs) if m.arbitration_id == COMMAND_BASE_ID + 1
                        and m.data[0] == CommandCode.DISABLE and i > last_fb)
    assert not any(SETPOINT_BASE_ID < m.arbitration_id <= SETPOINT_BASE_ID + 7 for m in msgs[first_disable:])
    disabled = {m.arbitration_id - COMMAND_BASE_ID for m in msgs[first_disable:]
                if COMMAND_BASE_ID < m.arbitration_id <= COMMAND_BASE_ID + 7 and m.data[0] == CommandCode.DISABLE}
    assert disabled == set(range(1, 8))
    with pytest.raises(BridgeError):
        b.command(ARM.mid_rad)
    sim.resume_feedback(3)
    b.clear_fault()
    assert b.state is BridgeState.DISABLED
    b.enable()
    assert b.state is BridgeState.ENABLED


def test_estop_frame_on_wire_within_one_cycle(rig):
    b, sim = rig.bridge, rig.sim
    b.enable()
    b.command(np.deg2rad([40, 0, 0, 0, 0, 0, 0]))
    time.sleep(0.05)
    rig.drain()
    t0 = time.monotonic()
    b.estop()
    got = None
    while time.monotonic() - t0 < 1.0:
        m = rig.listener.recv(timeout=0.01)
        if m is not None and m.arbitration_id == ESTOP_ID:
            got = time.monotonic()
            break
    assert got is not None and got - t0 < b.period_s
    assert b.state is BridgeState.ESTOP
    assert b.last_fault_time_s is not None and not b.supervisor.streaming   # as an E-STOP from elsewhere
    assert wait_until(lambda: sim.modes() == (JointMode.ESTOP,) * 7, 0.5)
    with pytest.raises(BridgeError):
        b.enable()
    b.clear_fault()
    assert b.state is BridgeState.DISABLED and sim.modes() == (JointMode.DISABLED,) * 7
    b.enable()
    assert b.state is BridgeState.ENABLED


def test_joint_error_code_faults_bridge_naming_joint(rig):
    b, sim = rig.bridge, rig.sim
    b.enable()
    sim.inject_error(5, ErrorCode.OVERCURRENT)
    assert wait_until(lambda: b.state is BridgeState.FAULT, 0.5)
    assert "joint 5" in b.last_fault and "OVERCURRENT" in b.last_fault


def test_missing_joint_at_enable_is_a_fault(rig):
    b, sim = rig.bridge, rig.sim
    sim.stop_feedback(6)
    time.sleep(b.config.enable_feedback_max_age_s + 0.05)
    with pytest.raises(BridgeError, match="joint 6"):
        b.enable(timeout_s=0.3)
    assert b.state is BridgeState.FAULT
    assert all(m is not JointMode.ENABLED for m in sim.modes())


def test_set_zero_only_when_disabled(rig):
    b, sim = rig.bridge, rig.sim
    b.enable()
    b.command(np.deg2rad([10, 5, 0, 0, 0, 0, 0]))
    assert wait_until(lambda: abs(b.measured().position_rad[0] - math.radians(10)) < 1e-4, 3.0)
    with pytest.raises(BridgeError):
        b.set_zero()
    b.disable()
    q = b.measured().position_rad.copy()
    b.set_zero()
    # Zeroed in place: the joints report offset 0 here, zero_offset_rad is this pose, the model frame is kept.
    assert np.allclose(b.zero_offset_rad, q, atol=1e-9)
    assert wait_until(lambda: np.allclose(b.measured().position_rad, q, atol=MDEG_RAD))
    assert abs(sim.position_rad()[0] - math.radians(10)) < 1e-4  # the arm did not move


def test_close_sends_disable(rig):
    b, sim = rig.bridge, rig.sim
    b.enable()
    rig.drain()
    b.close()
    assert b.state is BridgeState.CLOSED
    msgs = rig.drain()
    disabled = {m.arbitration_id - COMMAND_BASE_ID for m in msgs
                if COMMAND_BASE_ID < m.arbitration_id <= COMMAND_BASE_ID + 7 and m.data[0] == CommandCode.DISABLE}
    assert disabled == set(range(1, 8))
    assert wait_until(lambda: sim.modes() == (JointMode.DISABLED,) * 7, 0.5)


# Hung host and bus errors ------------------------------------------------------------------------
class HangingBus(VirtualBus):
    """A bus whose send() blocks while `hang` is set: a host that stopped."""

    def __init__(self, channel):
        super().__init__(channel=channel)
        self.hang = threading.Event()
        self.release = threading.Event()

    def send(self, msg, timeout=None):
        if self.hang.is_set():
            self.release.wait(5.0)
        super().send(msg, timeout)


class FailingBus(VirtualBus):
    def __init__(self, channel):
        super().__init__(channel=channel)
        self.fail_send = False
        self.fail_recv = False
        self.bus_off = False

    def send(self, msg, timeout=None):
        if self.fail_send:
            # As python-can's slcan back end does: a fixed text, the cause chained.
            raise can.CanOperationError("simulated: could not write") from TimeoutError("simulated: write timeout")
        super().send(msg, timeout)

    def _recv_internal(self, timeout):
        if self.fail_recv:
            raise can.CanOperationError("simulated: adapter unplugged")
        return super()._recv_internal(timeout)

    @property
    def state(self):
        return can.BusState.ERROR if self.bus_off else can.BusState.ACTIVE


def test_killed_stream_joints_hold_within_watchdog():
    r = Rig(dataclasses.replace(FUNCTIONAL_CFG, watchdog_ms=BridgeConfig().watchdog_ms), bridge_bus=HangingBus)
    try:
        b, sim = r.bridge, r.sim
        b.enable()
        b.command(np.deg2rad([150, 100, -150, 100, 150, 100, 150]))
        # Moving fast when the host dies (the move is jerk-limited: wait for it to be at speed).
        assert wait_until(lambda: np.max(np.abs(sim.velocity_rad_s())) > 0.5, 2.0), sim.velocity_rad_s()
        b.bus.hang.set()
        t_hang = time.monotonic()
        wd_s = b.config.watchdog_ms / 1000.0
        held = wait_until(lambda: sim.watchdog_flags().all() and np.all(sim.velocity_rad_s() == 0.0), wd_s + 0.15)
        t_held = time.monotonic()
        assert held, (sim.watchdog_flags(), sim.velocity_rad_s())
        assert t_held - t_hang <= wd_s + 0.15
        assert sim.modes() == (JointMode.FAULT,) * 7
        assert all(e == ErrorCode.WATCHDOG for e in sim.errors())
        p1 = sim.position_rad()
        time.sleep(0.05)
        assert np.array_equal(sim.position_rad(), p1)  # holding
    finally:
        r.bridge.bus.release.set()
        r.close()


@pytest.mark.parametrize("failure", ["send", "recv", "bus_off_state", "error_frame"])
def test_bus_errors_lead_to_fault_not_crash(failure):
    r = Rig(bridge_bus=FailingBus)
    try:
        b = r.bridge
        b.enable()
        if failure == "send":
            b.bus.fail_send = True
        elif failure == "recv":
            b.bus.fail_recv = True
        elif failure == "bus_off_state":
            b.bus.bus_off = True
        else:
            r.sim.go_bus_off()
        assert wait_until(lambda: b.state is BridgeState.FAULT, 1.0), b.state
        assert b.last_fault.startswith("bus error"), b.last_fault
        assert all(t.is_alive() for t in b._threads)
        if failure == "error_frame":
            assert b.stats["error_frames"] >= 1
        if failure == "send":   # the fault names the back end's cause, not only its fixed text
            assert "could not write (TimeoutError: simulated: write timeout)" in b.last_fault, b.last_fault
        b.bus.fail_send = b.bus.fail_recv = b.bus.bus_off = False
        r.sim.recover_bus()
    finally:
        t0 = time.monotonic()
        r.close()
        assert time.monotonic() - t0 < 3.0  # no hang on shutdown


# Receive-side fuzz -----------------------------------------------------------------------------------
def _random_frames(rng, n):
    known = [ESTOP_ID, HEARTBEAT_ID] + [base + j for base in (COMMAND_BASE_ID, SETPOINT_BASE_ID, FEEDBACK_BASE_ID,
                                                             ACK_BASE_ID) for j in range(1, 8)]
    frames = []
    for _ in range(n):
        r = rng.random()
        ext = bool(rng.random() < 0.05)
        if r < 0.6:
            fid = int(rng.choice(known))
        elif r < 0.9:
            fid = int(rng.integers(0, 0x800))
        else:
            fid = int(rng.integers(0, 0x20000000)) if ext else int(rng.integers(0x300, 0x800))
        dlc = 8 if rng.random() < 0.7 else int(rng.integers(0, 9))
        remote = bool(rng.random() < 0.03)
        data = rng.integers(0, 256, dlc, dtype=np.uint8).tobytes()
        frames.append(can.Message(arbitration_id=fid, is_extended_id=ext, is_remote_frame=remote,
                                  data=None if remote else data, dlc=dlc))
    return frames


def _expected_valid(m, known):
    if m.is_remote_frame and m.arbitration_id == ESTOP_ID and not m.is_extended_id:
        return True                    # any frame on the E-STOP ID is an E-STOP, remote frames too
    if m.is_extended_id or m.is_remote_frame or m.arbitration_id not in known:
        return False
    return m.arbitration_id == ESTOP_ID or m.dlc == 8


def test_receive_fuzz_1e5_frames_counted_and_ignored():
    bus = open_bus("virtual", f"fuzz-{uuid.uuid4().hex}")
    try:
        b = CanBridge(bus, ARM, BridgeConfig())  # not started: feed the handler directly
        rng = np.random.default_rng(123)
        frames = _random_frames(rng, 100_000)
        known = CODEC.known_ids
        used = sum(bool(b.handle_frame(m)) for m in frames)
        st = b.stats
        expected_invalid = sum(not _expected_valid(m, known) for m in frames)
        assert st["frames_received"] == len(frames)
        assert st["frames_rejected"] == expected_invalid
        assert used + st["frames_rejected"] + st.get("frames_foreign", 0) == len(frames)
        assert used == st["feedback_received"] + st["acks_received"]
        m = b.measured()
        assert m.position_rad.shape == (7,)
    finally:
        bus.shutdown()


def test_receive_fuzz_over_the_bus_while_streaming(rig):
    b = rig.bridge
    b.enable()
    b.command(np.deg2rad([10, 10, 10, 10, 10, 10, 10]))
    injector = rig.bus()
    rng = np.random.default_rng(9)
    frames = _random_frames(rng, 3000)
    for m in frames:
        injector.send(m)
    expected_invalid = sum(not _expected_valid(m, CODEC.known_ids) for m in frames)
    assert wait_until(lambda: b.stats["frames_rejected"] >= expected_invalid, 5.0)
    time.sleep(0.05)
    assert all(t.is_alive() for t in b._threads)
    assert b.stats["frames_rejected"] == expected_invalid  # the simulator sends no invalid frames
    # Random frames include E-STOPs, faults and foreign set-points: the bridge must have left ENABLED
    # safely, and must still be able to recover.
    assert b.state in (BridgeState.FAULT, BridgeState.ESTOP)
    # The simulator answers the random commands too; let it work through them before clearing.
    assert wait_until(lambda: rig.sim.stats["frames_received"] >= len(frames), 10.0)
    b.clear_fault(timeout_s=5.0)
    assert b.state is BridgeState.DISABLED


# Motion on the wire (issue 10): set-points recorded by the listener ---------------------------------
def wire_cycles(msgs):
    """(K, 7) set-point counts, one row per stream cycle (frames of one cycle share Sp_Seq). The first and the
    last cycle may be cut (a drain runs while the stream thread sends a cycle's frames) and are then left out;
    every other cycle must be complete."""
    rows, cur, seq = [], {}, None
    for m in msgs:
        if not SETPOINT_BASE_ID < m.arbitration_id <= SETPOINT_BASE_ID + 7:
            continue
        j = m.arbitration_id - SETPOINT_BASE_ID
        s = m.data[6]
        if seq is not None and s != seq:
            first_cut = not rows and len(cur) < 7 and sorted(cur) == list(range(8 - len(cur), 8))
            assert len(cur) == 7 or first_cut, f"incomplete cycle {seq}: joints {sorted(cur)}"
            if len(cur) == 7:
                rows.append([cur[k] for k in range(1, 8)])
            cur = {}
        seq = s
        cur[j] = int.from_bytes(bytes(m.data[:4]), "little", signed=True)
    if len(cur) == 7:
        rows.append([cur[k] for k in range(1, 8)])
    return np.array(rows, dtype=np.int64).reshape(-1, 7)


def test_wire_cycles_leaves_out_a_cut_first_and_last_cycle_only():
    """A drain can start or end inside a cycle's seven frames; a cycle cut anywhere else is a defect."""
    def frames(seq, joints):
        return [can.Message(arbitration_id=SETPOINT_BASE_ID + j, data=bytes([j, 0, 0, 0, 0, 0, seq, 0]),
                            is_extended_id=False) for j in joints]

    msgs = frames(5, range(3, 8)) + frames(6, range(1, 8)) + frames(7, range(1, 8)) + frames(8, range(1, 4))
    c = wire_cycles(msgs)
    assert c.shape == (2, 7) and c[:, 0].tolist() == [1, 1] and c[0].tolist() == list(range(1, 8))
    with pytest.raises(AssertionError, match="incomplete cycle 6"):
        wire_cycles(frames(5, range(1, 8)) + frames(6, range(1, 6)) + frames(7, range(1, 8)))
    with pytest.raises(AssertionError, match="incomplete cycle 5"):            # a first cycle missing its tail
        wire_cycles(frames(5, range(1, 4)) + frames(6, range(1, 8)))


def assert_wire_within(c, bridge, jerk_stride=None):
    """Per joint and cycle: |dc| <= v_max dt + 1 count, |d2c| <= a_max dt^2 + 1 count (the limits in counts,
    computed here), and with jerk_stride m the m-cycle third difference within j_max (m dt)^3 + its
    rounding (4 counts): the wire's 0.001 deg cannot show jerk cycle by cycle (j_max dt^3 < 1 count)."""
    dt = bridge.period_s
    lim = bridge.limits
    v_counts = lim.velocity_rad_s * dt / MDEG_RAD + 1
    a_counts = lim.acceleration_rad_s2 * dt**2 / MDEG_RAD + 1
    assert len(c) >= 3 * (jerk_stride or 1) + 1, f"only {len(c)} cycles recorded"
    d1, d2 = np.abs(np.diff(c, axis=0)), np.abs(np.diff(c, 2, axis=0))
    assert np.all(d1 <= v_counts), (d1.max(axis=0), v_counts)
    assert np.all(d2 <= a_counts), (d2.max(axis=0), a_counts)
    if jerk_stride:
        m = jerk_stride
        d3 = np.abs(c[3 * m:] - 3 * c[2 * m:-m] + 3 * c[m:-2 * m] - c[:-3 * m])
        j_counts = lim.jerk_rad_s3 * (m * dt) ** 3 / MDEG_RAD + 4
        assert np.all(d3 <= j_counts), (d3.max(axis=0), j_counts)
    return d1.max(axis=0), d2.max(axis=0)


def test_fuzz_wire_also_within_acceleration(rig):
    """Many targets at a high rate (latest wins): every cycle within v and a, and jerk over 8 cycles."""
    b = rig.bridge
    b.enable()
    rig.drain()
    rng = np.random.default_rng(3)
    for _ in range(300):
        b.command(rng.uniform(ARM.lower_rad, ARM.upper_rad) * 0.8)
        time.sleep(rng.uniform(0.0, 0.02))
    b.stop_motion()
    assert b.wait_motion_done(timeout_s=5.0)
    assert b.state is BridgeState.ENABLED, b.last_fault
    c = wire_cycles(rig.drain())
    assert len(c) > 100
    d1, d2 = assert_wire_within(c, b, jerk_stride=8)
    assert np.all(d2 >= 0.5 * b.limits.acceleration_rad_s2 * b.period_s**2 / MDEG_RAD)  # used the limits
    assert b.stats.get("reflex_trips", 0) == 0


@pytest.mark.parametrize("how", ["stop_motion", "disable"])
def test_a_late_stop_of_a_move_onto_a_limit_does_not_fault(rig, how):
    """stop_motion() or disable() in the last ~0.3 s of a move onto a joint limit: the brake carried the joint
    past the limit, the wire clipped it there and the step reflex faulted the arm (an adversarial probe: 57 of
    the last 66 cycles). It stops within the limit now, as any other stop."""
    b = rig.bridge
    b.enable()
    target = np.zeros(7)
    target[3] = ARM.upper_rad[3]
    b.command(target)
    # decelerating onto the limit, ~30 cycles before the end of the move
    assert wait_until(lambda: (r := b.reference()) is not None and r.reference.position_rad[3] > target[3] - 0.05,
                      timeout_s=5.0, step_s=0.001)
    getattr(b, how)()
    if how == "stop_motion":
        assert b.wait_motion_done(timeout_s=5.0)
    assert b.state is (BridgeState.ENABLED if how == "stop_motion" else BridgeState.DISABLED), b.last_fault
    assert b.stats.get("reflex_trips", 0) == 0


@pytest.mark.parametrize("cfg, allowed", [(BridgeConfig(a_max_rad_s2=0.5), "119 Hz"),
                                           (BridgeConfig(rate_hz=1000.0), "387 Hz")])
def test_an_a_max_too_low_for_the_rounding_margin_is_refused(cfg, allowed):
    """The motion plans within a_max less one count per dt^2 of rounding (0.70 rad/s^2 at 200 Hz). Where that
    takes more than half of a_max, the margin was silently capped at half, and rounding then tripped the wire
    step reflex on an ordinary move (a probe: a_max 0.5 rad/s^2). Refused, naming the rate that would do."""
    with pytest.raises(ValueError, match=f"too low for the wire's rounding at .*lower rate_hz to {allowed} or less"):
        CanBridge(None, ARM, cfg)
    ok = CanBridge(None, ARM, BridgeConfig(rate_hz=380.0))      # below the rate it names for the arm's a_max
    ok.motion.release()


def test_a_disable_whose_stop_cannot_be_planned_faults_at_once(rig, monkeypatch):
    """If the controlled stop cannot be planned (MotionError: Ruckig refusing the state), disable() raised and
    left the bridge 'stopping for disable', still ENABLED and streaming. It faults instead: DISABLE goes out."""
    from armangle_ik_ros.motion import Mode, MotionError

    b = rig.bridge
    b.enable()
    target = np.zeros(7)
    target[0] = 0.5
    b.command(target)
    assert wait_until(lambda: b.motion_mode() is Mode.MOVE)

    def refuse():
        raise MotionError("Ruckig could not plan the move: test")
    monkeypatch.setattr(b.motion, "stop", refuse)
    b.disable()
    assert b.state is BridgeState.FAULT and "controlled stop could not be planned" in b.last_fault, b.last_fault
    assert wait_until(lambda: all(m is not JointMode.ENABLED for m in rig.sim.modes()), 2.0), rig.sim.modes()


def _reflex_trips(q, limits, dt_s):
    """The wire step reflex over references q (K, 7), rounded to counts as the stream sends them."""
    from armangle_ik_ros.can_bridge.protocol import MDEG_PER_RAD
    from armangle_ik_ros.can_bridge.reflex import WireStepReflex

    counts = np.rint(np.asarray(q) * MDEG_PER_RAD).astype(np.int64)
    reflex = WireStepReflex(limits.velocity_rad_s, limits.acceleration_rad_s2, dt_s)
    reflex.reset(counts[0])
    trips = []
    for k in range(1, len(counts)):
        why = reflex.check(counts[k])
        if why:
            trips.append((k, why))
        reflex.accept(counts[k])
    return trips


@pytest.mark.parametrize("what", ["stop", "retarget"])
def test_a_stop_or_retarget_from_a_path_sample_keeps_the_wire_step_limit(what):
    """A timed path's stored acceleration at a sample can exceed a_max (1.38x here) while its second
    differences stay within it; a jerk-limited brake or move starting from that acceleration made the first
    step's change break the wire step reflex (a review: 5 of 160 stops at such samples at 100 Hz faulted the
    arm). A stop that would is put off to the next sample; so is a retarget (retry_next_cycle, planned again by
    the bridge's next cycle)."""
    from armangle_ik_ros.motion import MotionError, MotionGenerator, time_path

    dt = 0.01
    bridge = CanBridge(None, ARM, BridgeConfig(rate_hz=1.0 / dt))
    limits, planning = bridge.limits, bridge.planning_limits
    bridge.motion.release()
    rng = np.random.default_rng(2)
    lo, hi = ARM.lower_rad, ARM.upper_rad
    for _ in range(6):
        n = rng.integers(3, 7)
        pts = rng.uniform(lo * 0.9, hi * 0.9, size=(n, 7))
        path = time_path(pts, planning, dt, time_s=np.cumsum(np.r_[0, rng.uniform(0.05, 0.3, n - 1)]), lower_rad=lo,
                         upper_rad=hi)
        peak = np.max(np.abs(path.a_rad_s2) / planning.acceleration_rad_s2, axis=1)
        for k in np.argsort(-peak)[:4]:
            if not 1 <= k < len(path.q_rad) - 1:
                continue
            gen = MotionGenerator(planning, dt, lo, hi)
            gen.reset(pts[0])
            gen.follow(path)
            q = [gen.reference().position_rad]
            pending = False
            for cycle in range(1, 20000):
                if cycle == k + 1 or pending:
                    pending = False
                    if what == "stop":
                        gen.stop()
                    else:
                        try:
                            gen.move_to(path.q_rad[min(k + 30, len(path.q_rad) - 1)])
                        except MotionError as exc:
                            assert exc.retry_next_cycle, exc
                            pending = True
                q.append(gen.step().position_rad)
                if gen.at_rest and cycle > k + 1 and not pending:
                    break
            assert _reflex_trips(q, limits, dt) == [], (k, peak[k])


def _moving_span(c):
    moving = np.any(np.diff(c, axis=0) != 0, axis=1)
    idx = np.nonzero(moving)[0]
    return idx[0], idx[-1] + 1


def test_wire_step_target_from_rest(rig):
    b, sim = rig.bridge, rig.sim
    b.enable()
    rig.drain()
    target = np.deg2rad([20, -30, 40, 50, -25, 35, 10])
    b.command(target)
    # The move the bridge plans (from rest at the measured position) is deterministic: plan it again here.
    from armangle_ik_ros.motion import MotionGenerator

    replica = MotionGenerator(b.planning_limits, b.period_s, ARM.lower_rad, ARM.upper_rad)
    replica.reset(b.map.to_model(b.map.to_counts(b.measured().position_rad)))
    duration = replica.move_to(target)
    assert b.wait_motion_done(timeout_s=5.0)
    time.sleep(0.05)
    c = wire_cycles(rig.drain())
    assert_wire_within(c, b, jerk_stride=8)
    final = b.map.to_wire(target)
    assert np.array_equal(c[-1], final)
    # Time-synchronized: every joint starts in the same cycle and makes its last step in the same cycle.
    d = np.diff(c, axis=0) != 0
    first = d.argmax(axis=0)
    last = len(d) - 1 - d[::-1].argmax(axis=0)
    assert first.max() - first.min() <= 1 and last.max() - last.min() <= 1, (first, last)
    # (at each end, a step or two of the jerk-limited profile is below one count)
    assert abs((last.max() - first.min() + 1) * b.period_s - duration) <= 3 * b.period_s
    # From rest: the first steps are small (jerk-limited start), not v_max*dt.
    assert np.all(np.abs(c[first.min() + 1] - c[first.min()]) <= 2)
    assert wait_until(lambda: np.all(np.abs(sim.position_rad() - target) < math.radians(0.01)), 3.0)


def test_wire_retarget_mid_motion_reversal(rig):
    b = rig.bridge
    b.enable()
    rig.drain()
    a = np.deg2rad([40, 30, -40, 30, 50, -40, 60])
    b.command(a)
    assert wait_until(lambda: b.reference() is not None and np.all(
        np.abs(b.reference().reference.velocity_rad_s) > 0.3 * b.limits.velocity_rad_s), 2.0)
    b.command(-a)                                  # reverse while at speed
    assert b.wait_motion_done(timeout_s=6.0)
    c = wire_cycles(rig.drain())
    assert_wire_within(c, b, jerk_stride=8)
    steps = np.diff(c, axis=0)
    for j in range(7):
        s = np.sign(steps[:, j][steps[:, j] != 0])
        assert s[0] == np.sign(a[j]) and s[-1] == -np.sign(a[j])   # went out, turned round
        assert np.count_nonzero(np.diff(s)) == 1                     # one reversal, no chatter
    assert np.array_equal(c[-1], b.map.to_wire(-a))


def _eq54_joint_path(n, q_start):
    from armangle_ik_ros.kinematics import solve_path
    from armangle_ik_ros.paper_targets import eq54_circle

    res = solve_path(ARM, eq54_circle(1000)[:n], q_start_rad=q_start, dt_s=0.01)
    assert res.ok, res.message
    return res.q_rad


def assert_no_held_setpoints(c):
    """While the path streams: some joint moves every cycle, and no joint holds for a cycle between two steps
    of 2+ counts in the same direction (the old 'move one cycle, hold the next' stutter)."""
    i0, i1 = _moving_span(c)
    steps = np.diff(c[i0:i1 + 1], axis=0)
    assert np.all(np.any(steps != 0, axis=1)), np.nonzero(~np.any(steps != 0, axis=1))[0]
    for j in range(7):
        s = steps[:, j]
        held = (s[1:-1] == 0) & (np.abs(s[:-2]) >= 2) & (np.abs(s[2:]) >= 2) & (np.sign(s[:-2]) == np.sign(s[2:]))
        assert not held.any(), (j + 1, np.nonzero(held)[0])


def streamed_path(c, path, bridge):
    """The cycles of c that carried the path's samples (exactly its samples, in counts, one per cycle)."""
    p = bridge.map.to_counts(path.q_rad)
    for o in range(len(c) - len(p) + 1):
        if np.array_equal(c[o:o + len(p)], p):
            return c[o:o + len(p)]
    raise AssertionError("the path's samples are not on the wire one per cycle")


def eq54_timed_path(bridge, n=300):
    """(joint path, timed path) of the eq. 54 circle's first n points from the measured position, stamped at the
    paper's 100 Hz. Solve before enabling: a solve in this process holds the GIL long enough to starve the
    stream thread."""
    from armangle_ik_ros.motion import time_path

    assert wait_until(lambda: np.all(np.isfinite(bridge.measured().position_rad)))
    q = _eq54_joint_path(n, bridge.measured().position_rad)
    return q, time_path(q, bridge.planning_limits, bridge.period_s, time_s=np.arange(len(q)) * 0.01,
                        lower_rad=ARM.lower_rad, upper_rad=ARM.upper_rad)


def test_wire_eq54_path_streams_every_cycle(rig):
    b = rig.bridge
    q, path = eq54_timed_path(b)
    b.enable()
    assert 1.0 <= path.retime_factor < 1.05       # it only starts and ends at rest: stamps kept in between
    rig.drain()
    pid = b.follow(path)
    assert b.wait_motion_done(pid, timeout_s=15.0)
    assert b.wait_motion_done(timeout_s=1.0)
    c = wire_cycles(rig.drain())
    assert_wire_within(c, b)
    streamed = streamed_path(c, path, b)            # after the approach, one sample per cycle
    assert_no_held_setpoints(streamed)
    # It follows the path: at each point's time the set-point is at that point (rounding and sampling).
    k = np.round(path.point_time_s / b.period_s).astype(int)
    q_wire = b.map.to_model(streamed[k])
    tol = b.limits.velocity_rad_s * b.period_s + 2 * MDEG_RAD
    assert np.all(np.abs(q_wire - q) <= tol)


def test_wire_too_fast_path_is_retimed_or_rejected(rig, caplog):
    import logging

    from armangle_ik_ros.motion import PathTimingError, time_path

    b = rig.bridge
    assert wait_until(lambda: np.all(np.isfinite(b.measured().position_rad)))
    q = _eq54_joint_path(200, b.measured().position_rad)
    stamps = np.arange(len(q)) * 0.002              # 5x the paper's rate: far beyond a_max
    with pytest.raises(PathTimingError, match="rejected"):
        time_path(q, b.planning_limits, b.period_s, time_s=stamps, policy="reject")
    with caplog.at_level(logging.WARNING):
        path = time_path(q, b.planning_limits, b.period_s, time_s=stamps)
    assert path.retime_factor > 1.2 and "too fast" in caplog.text
    b.enable()
    rig.drain()
    pid = b.follow(path)
    assert b.wait_motion_done(pid, timeout_s=10.0)
    c = wire_cycles(rig.drain())
    assert_wire_within(c, b)
    streamed = streamed_path(c, path, b)
    assert_no_held_setpoints(streamed)
    i0, i1 = _moving_span(streamed)
    # It took the retimed duration on the wire (a few cycles at each end move less than a count).
    assert i1 - i0 >= 0.9 * len(path.q_rad) > 1.1 * stamps[-1] / b.period_s


def test_wire_disable_while_moving_is_a_controlled_stop(rig):
    b, sim = rig.bridge, rig.sim
    b.enable()
    rig.drain()
    b.command(np.deg2rad([150, 100, -150, 100, 150, 100, 150]))
    assert wait_until(lambda: b.reference() is not None and np.max(
        np.abs(b.reference().reference.velocity_rad_s) / b.limits.velocity_rad_s) > 0.9, 2.0)
    t0 = time.monotonic()
    b.disable()
    assert time.monotonic() - t0 < b.config.stop_timeout_s
    assert b.state is BridgeState.DISABLED and b.stats.get("stop_timeouts", 0) == 0
    msgs = rig.drain()
    first_disable = min(i for i, m in enumerate(msgs) if COMMAND_BASE_ID < m.arbitration_id <= COMMAND_BASE_ID + 7
                        and m.data[0] == CommandCode.DISABLE)
    c = wire_cycles(msgs[:first_disable])
    assert not wire_cycles(msgs[first_disable:]).size                 # no set-point after DISABLE
    assert_wire_within(c, b, jerk_stride=8)
    assert np.all(c[-1] == c[-2])                                      # the reference was at rest
    assert np.abs(np.diff(c, axis=0)).max() > 0.9 * (b.limits.velocity_rad_s * b.period_s / MDEG_RAD).min()
    # Every joint reported standstill before DISABLE went out.
    last_fb = {}
    for m in msgs[:first_disable]:
        if FEEDBACK_BASE_ID < m.arbitration_id <= FEEDBACK_BASE_ID + 7:
            last_fb[m.arbitration_id - FEEDBACK_BASE_ID] = CODEC.decode(m)
    assert all(abs(math.radians(f.velocity_deg_s)) <= b.config.standstill_rad_s for f in last_fb.values())
    assert wait_until(lambda: sim.modes() == (JointMode.DISABLED,) * 7, 0.5)


def test_wire_step_limit_reflex_trips_on_a_bad_reference(rig):
    """Fault injection in the motion layer: a reference that jumps 2 deg in one cycle. The reflex must keep it
    off the wire, fault the bridge naming the joint, and DISABLE."""
    from armangle_ik_ros.motion import Mode, Reference

    b, sim = rig.bridge, rig.sim
    b.enable()
    rig.drain()
    b.command(ARM.mid_rad + 0.05)
    time.sleep(0.1)
    good_step = b.motion.step

    def jump():
        ref = good_step()
        p = ref.position_rad.copy()
        p[2] += math.radians(2.0)
        return Reference(p, ref.velocity_rad_s, ref.acceleration_rad_s2, Mode.MOVE, ref.cycle)
    b.motion.step = jump
    assert wait_until(lambda: b.state is BridgeState.FAULT, 1.0)
    assert "wire step limit reflex: joint 3" in b.last_fault and b.stats["reflex_trips"] == 1
    time.sleep(0.05)
    msgs = rig.drain()
    c = wire_cycles(msgs)
    assert_wire_within(c, b)                        # the jump never reached the wire
    disabled = {m.arbitration_id - COMMAND_BASE_ID for m in msgs
                if COMMAND_BASE_ID < m.arbitration_id <= COMMAND_BASE_ID + 7 and m.data[0] == CommandCode.DISABLE}
    assert disabled == set(range(1, 8))
    assert wait_until(lambda: sim.modes() == (JointMode.DISABLED,) * 7, 0.5)


def test_enable_count_and_path_finished_tell_a_finished_path_from_a_stopped_one(rig):
    """What the node's worker reads (path_runner): enable_count grows with each enable, and path_finished is True
    only for a path streamed to its last sample: not for one stopped part-way (stop_motion, as a disable or a
    newer target does), nor for a later path until it ends."""
    b = rig.bridge
    assert b.enable_count == 0
    q, path = eq54_timed_path(b, 200)
    b.enable()
    assert b.enable_count == 1
    pid = b.follow(path)
    assert not b.path_finished(pid)
    assert b.wait_motion_done(pid, timeout_s=15.0) and b.path_finished(pid)
    pid2 = b.follow(path)                            # again (an approach back to its start): stopped
    assert wait_until(lambda: (b.path_progress(pid2) or -1) > 5, 10.0)
    b.stop_motion()
    assert b.wait_motion_done(timeout_s=5.0)
    assert b.path_progress(pid2) is None and not b.path_finished(pid2) and b.path_finished(pid)
    b.disable()
    b.enable()
    assert b.enable_count == 2
