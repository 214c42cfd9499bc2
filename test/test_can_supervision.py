"""Supervision (issue 11): every reflex tripped through the simulator's fault injection, and nominal tracking
that trips none of them. Each test runs the bridge against the simulator on its own virtual channel.

Thresholds: the reflex under test runs at its default; the feedback and loop tolerances of FUNCTIONAL_CFG stay
relaxed (the suite shares a loaded 2-core machine) unless the test is about them.
"""
import dataclasses
import math
import re
import threading
import time
from pathlib import Path

import can
import numpy as np
import pytest
from can.interfaces.virtual import VirtualBus
from test_can_bridge import (
    ARM,
    FUNCTIONAL_CFG,
    MDEG_RAD,
    FailingBus,
    HangingBus,
    Rig,
    wait_until,
    wire_cycles,
)

from armangle_ik_ros.can_bridge import (
    REFLEXES,
    BridgeConfig,
    BridgeError,
    BridgeState,
    CanBridge,
    EstopSendError,
    LimitError,
    SupervisionConfig,
)
from armangle_ik_ros.can_bridge.protocol import (
    COMMAND_BASE_ID,
    ESTOP_ID,
    FB_POSITION_MAX_MDEG,
    CommandCode,
    JointMode,
)
from armangle_ik_ros.mrj_sim import simulator as sim_module

DEG = math.pi / 180.0
SUP = SupervisionConfig()
# FUNCTIONAL_CFG with a 500 ms joint watchdog, as the node tests: a loaded machine stalls the stream for 100+ ms
# at times, and a joint watchdog trip would hide the reflex under test (FUNCTIONAL_CFG has it too now).
# test_can_bridge.test_killed_stream_joints_hold_within_watchdog covers the 100 ms default.
CFG = dataclasses.replace(FUNCTIONAL_CFG, watchdog_ms=500)


@pytest.fixture
def rig():
    r = Rig(CFG)
    yield r
    r.close()


def enabled_rig(rig):
    assert wait_until(lambda: np.all(np.isfinite(rig.bridge.measured().position_rad)))
    rig.bridge.enable()
    return rig.bridge, rig.sim


def wait_fault(b, timeout_s=2.0):
    assert wait_until(lambda: b.state in (BridgeState.FAULT, BridgeState.ESTOP), timeout_s), b.state
    return b.last_fault


def wait_moving(b, fraction=0.3, timeout_s=3.0):
    assert wait_until(lambda: b.reference() is not None and np.max(
        np.abs(b.reference().reference.velocity_rad_s) / b.limits.velocity_rad_s) > fraction, timeout_s)


# Following error ------------------------------------------------------------------------------------
def test_stuck_joint_trips_following_error_and_restarts_from_the_measured_state(rig):
    b, sim = enabled_rig(rig)
    target = b.measured().position_rad.copy()
    target[2] += 40 * DEG
    b.command(target)
    wait_moving(b)
    sim.stick_joint(3)
    q_stuck = sim.position_rad()[2]
    why = wait_fault(b)
    assert why.startswith("following error: joint 3:"), why
    assert wait_until(lambda: sim.modes()[2] is JointMode.DISABLED, 1.0)     # the DISABLE is in
    window_deg = math.degrees(SUP.following_error_window_rad)
    assert abs(float(re.search(r"([-\d.]+) deg from", why).group(1))) > window_deg
    assert abs(sim.position_rad()[2] - q_stuck) < 1e-9          # it was blocked all along
    # The joint frees: nothing drives it on. After clear + enable the stream starts where the arm is, at rest.
    sim.free_joint(3)
    time.sleep(0.2)
    assert abs(sim.position_rad()[2] - q_stuck) < 1e-6
    b.clear_fault()
    b.enable()
    q_now = sim.position_rad()
    time.sleep(0.3)
    assert b.motion_mode().name == "HOLD"
    assert np.allclose(b.commanded(), q_now, atol=2 * MDEG_RAD)
    assert np.allclose(sim.position_rad(), q_now, atol=2 * MDEG_RAD)
    assert b.state is BridgeState.ENABLED, b.last_fault


def test_nominal_tracking_moves_and_a_path_trip_no_reflex(rig):
    """Pose sequences (a reversal at speed, random targets) and the eq. 54 path with every reflex at its default
    threshold: no fault, and the following error stays well inside its window."""
    from test_can_bridge import eq54_timed_path

    b = rig.bridge
    _, path = eq54_timed_path(b)
    b.enable()
    a = np.deg2rad([40, 30, -40, 30, 50, -40, 60])
    b.command(a)
    wait_moving(b)
    b.command(-a)
    assert b.wait_motion_done(timeout_s=8.0), b.last_fault
    rng = np.random.default_rng(5)
    for _ in range(3):
        b.command(rng.uniform(ARM.lower_rad, ARM.upper_rad) * 0.7)
        assert b.wait_motion_done(timeout_s=8.0), b.last_fault
    pid = b.follow(path)
    assert b.wait_motion_done(pid, timeout_s=15.0), b.last_fault
    assert b.wait_motion_done(timeout_s=3.0), b.last_fault
    err = b.supervisor.following_errors_rad()
    assert b.state is BridgeState.ENABLED, b.last_fault
    assert np.all(err < 0.5 * SUP.following_error_window_rad), np.degrees(err)
    assert b.stats.get("supervision_trips", 0) == 0


# Plausibility ---------------------------------------------------------------------------------------------
def test_one_glitched_sample_trips_jump_plausibility_and_moves_nothing(rig):
    b, sim = enabled_rig(rig)
    time.sleep(0.1)
    q0 = sim.position_rad()
    sim.mutate_feedback(2, position_offset_rad=30 * DEG, count=1)
    why = wait_fault(b)
    assert why.startswith("jump plausibility: joint 2: moved 30.0"), why
    time.sleep(0.1)
    assert np.allclose(sim.position_rad(), q0, atol=2 * MDEG_RAD)   # the glitch never became a target


def test_position_beyond_the_limits_trips_position_plausibility(rig):
    b, sim = enabled_rig(rig)
    time.sleep(0.05)
    sim.mutate_feedback(5, position_mdeg=FB_POSITION_MAX_MDEG, count=1)      # the int24 extreme
    why = wait_fault(b)
    assert why.startswith("position plausibility: joint 5: measured 8388.607 deg"), why


@pytest.mark.parametrize("kind", ["offset", "beyond_v_max"])
def test_velocity_inconsistent_with_positions_trips_velocity_plausibility(rig, kind):
    b, sim = enabled_rig(rig)
    time.sleep(0.05)
    if kind == "offset":      # a steady 0.5 rad/s that the positions do not show (a scaling or sign error)
        sim.mutate_feedback(4, velocity_offset_rad_s=0.5)
    else:
        sim.mutate_feedback(4, velocity_deg_s=3000.0, count=1)
    why = wait_fault(b)
    assert why.startswith("velocity plausibility: joint 4:"), why
    if kind == "beyond_v_max":
        assert "3000.0 deg/s" in why


# Data age -------------------------------------------------------------------------------------------------
def test_creeping_latency_trips_data_age_at_its_limit():
    n = 20
    r = Rig(dataclasses.replace(CFG, feedback_timeout_cycles=n))
    try:
        b, sim = enabled_rig(r)
        b.command(ARM.mid_rad + 0.2 * ARM.half_range_rad)
        time.sleep(0.1)
        rate = 0.2                                       # s of delay per s: 100 ms (the limit) after 0.5 s
        t0 = time.monotonic()
        sim.grow_delay(rate)
        why = wait_fault(b, 3.0)
        delay_at_fault = rate * (b.last_fault_time_s - t0)
        assert why.startswith("data age: joint"), why
        # Not before the latency reached the limit (less one cycle of echo granularity), nor long after.
        assert (n - 1) * b.period_s <= delay_at_fault <= (n + 1) * b.period_s + 0.1, delay_at_fault
    finally:
        r.close()


# ENABLE from a confirmed standstill ------------------------------------------------------------------------
def test_glitch_in_the_sample_after_enable_refuses_enable(rig):
    b, sim = rig.bridge, rig.sim
    assert wait_until(lambda: np.all(np.isfinite(b.measured().position_rad)))
    q0 = sim.position_rad()
    sim.mutate_feedback(2, position_offset_rad=30 * DEG, count=1, after_ack=CommandCode.ENABLE)
    with pytest.raises(BridgeError, match=r"ENABLE refused: standstill: joint 2: reports 30\.0"):
        b.enable()
    assert b.state is BridgeState.DISABLED
    assert wait_until(lambda: all(m is JointMode.DISABLED for m in sim.modes()), 0.5)
    assert np.allclose(sim.position_rad(), q0, atol=MDEG_RAD)


def test_glitch_before_enable_is_waited_out_and_nothing_moves(rig):
    b, sim = rig.bridge, rig.sim
    assert wait_until(lambda: np.all(np.isfinite(b.measured().position_rad)))
    q0 = sim.position_rad()
    sim.mutate_feedback(3, position_offset_rad=30 * DEG, count=1)
    assert wait_until(lambda: abs(b.measured().position_rad[2] - q0[2]) > 29 * DEG, 1.0)   # the glitch is in
    cfg = b.config
    assert b.supervisor.standstill(time.monotonic(), cfg.enable_feedback_max_age_s, cfg.standstill_rad_s)[0] is None
    b.enable()                       # waits for two consistent samples after the glitch: the real position
    time.sleep(0.2)
    assert np.allclose(b.commanded(), q0, atol=2 * MDEG_RAD)
    assert np.allclose(sim.position_rad(), q0, atol=2 * MDEG_RAD)


def test_a_moving_joint_is_refused_enable_and_set_zero(rig):
    b, sim = rig.bridge, rig.sim
    sim.drift_joint(6, 0.01)         # 0.57 deg/s: above the 0.002 rad/s standstill
    time.sleep(0.25)
    with pytest.raises(BridgeError, match="enable refused: standstill: no confirmed standstill: joint 6: moving"):
        b.enable(timeout_s=0.5)
    with pytest.raises(BridgeError, match="set_zero refused: standstill: .*joint 6: moving"):
        b.set_zero(timeout_s=0.5)
    sim.drift_joint(6, 0.0)
    b.enable()
    assert b.state is BridgeState.ENABLED


# One master, one device per joint ---------------------------------------------------------------------------
def test_second_device_on_a_joint_id_trips_duplicate_joint(rig):
    b, sim = enabled_rig(rig)
    sim.duplicate_joint(4)
    why = wait_fault(b)
    assert why.startswith("duplicate joint: joint 4: answered twice"), why


def test_second_host_trips_a_fault_and_blocks_enable_until_quiet(rig):
    b, sim = enabled_rig(rig)
    sim.second_host(joint=2)
    why = wait_fault(b)
    assert why.startswith("second host: SETPOINT frame 0x202"), why
    b.clear_fault()
    with pytest.raises(BridgeError, match="second host"):
        b.enable()
    sim.clear_injections()
    time.sleep(SUP.second_host_quiet_s + 0.1)
    b.enable()
    assert b.state is BridgeState.ENABLED


def test_feedback_contradicting_the_sequence_echo_trips_sequence_echo(rig):
    b, sim = enabled_rig(rig)
    time.sleep(0.05)
    sim.mutate_feedback(6, seq_offset=77, count=1)
    why = wait_fault(b)
    assert why.startswith("sequence echo: joint 6:"), why


# E-STOP --------------------------------------------------------------------------------------------------
def test_estop_that_cannot_be_sent_retries_at_once_raises_and_goes_out_later():
    r = Rig(CFG, bridge_bus=FailingBus)
    try:
        b, sim = enabled_rig(r)
        r.drain()
        b.bus.fail_send = True
        with pytest.raises(EstopSendError, match="E-STOP send: the frame could not be sent"):
            b.estop()
        assert b.state is BridgeState.ESTOP
        assert b.stats["estop_send_retries"] == b.config.estop_send_attempts - 1
        assert "E-STOP send" in b.last_fault
        b.bus.fail_send = False                  # the bus takes frames again: the loop sends it at once
        t0 = time.monotonic()
        assert wait_until(lambda: any(m.arbitration_id == ESTOP_ID for m in r.drain()), 1.0)
        assert time.monotonic() - t0 < 0.5
        assert wait_until(lambda: all(m is JointMode.ESTOP for m in sim.modes()), 0.5)
    finally:
        r.close()


def test_node_logs_an_unsent_estop_as_error_and_publishes_it():
    pytest.importorskip("rclpy")
    from armangle_ik_ros.node.ik_node import ArmAngleIkNode

    calls = []

    class Logger:
        def error(self, text):
            calls.append(("error", text))

    class Bridge:
        def estop(self):
            raise EstopSendError("E-STOP requested by host; E-STOP send: the frame could not be sent (3 attempts)")

    node = type("FakeNode", (), {})()
    node.worker = type("W", (), {"cancel": lambda self, why=None: calls.append(("cancel", why))})()
    node.bridge = Bridge()
    node.get_logger = lambda: Logger()
    node._publish_diagnostics = lambda: calls.append(("diagnostics",))
    with pytest.raises(EstopSendError):
        ArmAngleIkNode._estop(node)
    assert calls[0] == ("cancel", "estop")
    assert calls[1][0] == "error" and "E-STOP frame NOT sent" in calls[1][1]
    assert calls[2] == ("diagnostics",)


def test_remote_frame_on_the_estop_id_is_an_estop_for_bridge_and_simulator(rig):
    b, sim = enabled_rig(rig)
    rig.listener.send(can.Message(arbitration_id=ESTOP_ID, is_remote_frame=True, dlc=0, is_extended_id=False))
    assert wait_until(lambda: b.state is BridgeState.ESTOP, 1.0)
    assert "remote frame" in b.last_fault
    assert wait_until(lambda: all(m is JointMode.ESTOP for m in sim.modes()), 0.5)


@pytest.mark.parametrize("source", ["joint", "frame"])
def test_estop_reported_by_a_joint_is_kept_as_an_estop_frame_is(rig, source):
    # A button wired to a joint (Fb_Estop in its feedback, nothing on the E-STOP ID) and an E-STOP frame from
    # another node: the same ESTOP, dated, supervision stopped, DISABLE to every joint.
    b, sim = enabled_rig(rig)
    target = b.measured().position_rad.copy()
    target[3] += 20 * DEG
    b.command(target)
    wait_moving(b)
    rig.drain()
    t0 = time.monotonic()
    if source == "joint":
        sim.press_estop(4)
    else:
        rig.listener.send(can.Message(arbitration_id=ESTOP_ID, data=bytes([1, 9]), is_extended_id=False))
    assert wait_until(lambda: b.state is BridgeState.ESTOP, 1.0), b.state
    assert ("joint 4" if source == "joint" else "another node") in b.last_fault and "E-STOP" in b.last_fault
    assert b.last_fault_time_s is not None and t0 <= b.last_fault_time_s <= time.monotonic()
    assert not b.supervisor.streaming
    disabled = set()
    assert wait_until(lambda: disabled.update(
        m.arbitration_id - COMMAND_BASE_ID for m in rig.drain()
        if COMMAND_BASE_ID < m.arbitration_id <= COMMAND_BASE_ID + 7 and m.data[0] == CommandCode.DISABLE)
        or disabled == set(range(1, 8)), 1.0), disabled
    b.clear_fault()
    assert b.state is BridgeState.DISABLED and b.last_fault_time_s is None


# Zeroing -------------------------------------------------------------------------------------------------
def test_set_zero_away_from_zero_keeps_the_limits_in_the_model_frame(rig):
    """Zeroed at a true 100 deg: zero_offset_rad becomes 100 deg, and the limits still hold the true joint."""
    b, sim = enabled_rig(rig)
    q = b.measured().position_rad.copy()
    q[0] = 100 * DEG
    b.command(q)
    assert b.wait_motion_done(timeout_s=10.0), b.last_fault
    b.disable()
    b.set_zero()
    assert b.zero_offset_rad[0] == pytest.approx(sim.position_rad()[0], abs=2 * MDEG_RAD)
    assert abs(b.zero_offset_rad[0] - 100 * DEG) < 0.01 * DEG
    assert wait_until(lambda: abs(b.measured().position_rad[0] - sim.position_rad()[0]) <= 2 * MDEG_RAD)
    b.enable()
    q[0] = 169 * DEG
    b.command(q)
    assert b.wait_motion_done(timeout_s=10.0), b.last_fault
    assert wait_until(lambda: abs(sim.position_rad()[0] - 169 * DEG) < 0.01 * DEG, 2.0)
    q[0] = 171 * DEG
    with pytest.raises(LimitError):
        b.command(q)


def test_set_zero_at_a_calibration_pose_moves_the_frame_as_asked(rig):
    b = rig.bridge
    assert wait_until(lambda: np.all(np.isfinite(b.measured().position_rad)))
    pose = np.deg2rad([10, 0, 0, 0, 0, 0, -20])
    b.set_zero(joints=(1, 7), pose_model_rad=pose)
    assert np.allclose(b.zero_offset_rad[[0, 6]], pose[[0, 6]])
    assert wait_until(lambda: np.allclose(b.measured().position_rad[[0, 6]], pose[[0, 6]], atol=MDEG_RAD))
    with pytest.raises(LimitError):
        b.set_zero(pose_model_rad=np.full(7, 3.0))       # outside the limits: refused, nothing sent


def test_a_joint_refuses_set_zero_while_moving_even_when_the_bridge_would_not():
    """The controller's own refusal: with the bridge's standstill thresholds opened up (50 mrad/s, samples within
    10 mrad) a joint drifting at 10 mrad/s passes the bridge's check, the joint answers MOVING, and nothing changes
    on either side."""
    r = Rig(dataclasses.replace(CFG, standstill_rad_s=0.05, supervision=dataclasses.replace(
        CFG.supervision, standstill_agreement_rad=0.01)))
    try:
        b, sim = r.bridge, r.sim
        assert wait_until(lambda: np.all(np.isfinite(b.measured().position_rad)))
        zero_before = b.zero_offset_rad.copy()
        sim.drift_joint(6, 0.01)
        time.sleep(0.25)
        with pytest.raises(BridgeError, match=r"joint 6: SET_ZERO rejected \(MOVING"):
            b.set_zero(joints=(6,))
        assert np.array_equal(b.zero_offset_rad, zero_before)
        sim.drift_joint(6, 0.0)
        time.sleep(0.1)
        assert abs(b.measured().position_rad[5] - sim.position_rad()[5]) <= 2 * MDEG_RAD   # frames still agree
    finally:
        r.close()


# SET_WATCHDOG_MS echo ------------------------------------------------------------------------------------
def test_watchdog_echo_that_differs_refuses_enable(rig):
    b, sim = rig.bridge, rig.sim
    sim.clamp_watchdog(3, 50)
    with pytest.raises(BridgeError, match=f"watchdog echo: joint 3 applied SET_WATCHDOG_MS 50 ms, "
                                          f"{b.config.watchdog_ms} ms were requested"):
        b.enable()
    assert b.state is BridgeState.DISABLED
    assert all(m is not JointMode.ENABLED for m in sim.modes())


# Loop supervision ----------------------------------------------------------------------------------------
class BlockingRecvBus(VirtualBus):
    """A bus whose recv() blocks while `block` is set (a driver stuck in the kernel)."""

    def __init__(self, channel):
        super().__init__(channel=channel)
        self.block = threading.Event()
        self.release = threading.Event()

    def _recv_internal(self, timeout):
        if self.block.is_set():
            self.release.wait(5.0)
        return super()._recv_internal(timeout)


LOOP_CFG = dataclasses.replace(CFG, supervision=SupervisionConfig(loop_stall_periods=20))


@pytest.mark.parametrize("where", ["recv", "send"])
def test_blocked_stream_loop_trips_loop_supervision_and_refuses_commands(where):
    r = Rig(LOOP_CFG, bridge_bus=BlockingRecvBus if where == "recv" else HangingBus)
    try:
        b, sim = enabled_rig(r)
        (b.bus.block if where == "recv" else b.bus.hang).set()
        t0 = time.monotonic()
        why = wait_fault(b, 2.0)
        assert why.startswith("loop supervision: the stream loop has not completed a cycle"), why
        assert f"blocked in {where}" in why
        assert b.last_fault_time_s - t0 < 0.5
        with pytest.raises(BridgeError, match="FAULT"):
            b.command(ARM.mid_rad)
        # The monitor sent DISABLE itself (the loop could not): the joints brake before their watchdog.
        if where == "recv":
            assert wait_until(lambda: all(m is JointMode.DISABLED for m in sim.modes()), 1.0), sim.modes()
    finally:
        r.bridge.bus.release.set()
        r.bridge.bus.block.clear() if where == "recv" else r.bridge.bus.hang.clear()
        r.close()


def test_command_is_refused_while_the_loop_is_not_alive(rig):
    b, _ = enabled_rig(rig)
    b._stop.set()                        # the stream thread (and the monitor) end: a dead loop, still ENABLED
    for t in b._threads:
        t.join(1.0)
    time.sleep(b.loop_stall_periods * b.period_s + 0.01)
    assert b.state is BridgeState.ENABLED and not b.loop_alive()
    with pytest.raises(BridgeError, match="loop supervision: the stream loop has not run"):
        b.command(ARM.mid_rad)


def test_loop_stall_default_is_the_joint_watchdog():
    b = CanBridge(None, ARM, BridgeConfig())
    assert b.loop_stall_periods == int(b.config.watchdog_ms / 1000 / b.period_s) == 20


# Recovery from beyond the soft limit ---------------------------------------------------------------------
def test_joint_parked_beyond_its_limit_recovers_slowly_into_range():
    q0 = ARM.mid_rad.copy()
    q0[1] = ARM.upper_rad[1] + 1.0 * DEG               # beyond the soft limit, inside the hard one (+2 deg)
    r = Rig(CFG, sim_kwargs=dict(initial_position_rad=q0))
    try:
        b, sim = r.bridge, r.sim
        assert wait_until(lambda: np.all(np.isfinite(b.measured().position_rad)))
        with pytest.raises(BridgeError, match=r"joint 2: measured .* outside the joint limits.*recovery=True"):
            b.enable()
        b.enable(recovery=True)
        assert b.recovery
        from armangle_ik_ros.motion import time_path

        with pytest.raises(BridgeError, match="recovery mode"):
            b.follow(time_path(np.array([ARM.mid_rad, ARM.mid_rad + 0.01]), b.planning_limits, b.period_s,
                               default_dt_s=0.1))
        target = q0.copy()
        target[1] = ARM.upper_rad[1] - 5.0 * DEG
        r.drain()
        b.command(target)
        assert b.wait_motion_done(timeout_s=10.0), b.last_fault
        c = wire_cycles(r.drain())
        f = SUP.recovery_speed_fraction
        v_counts = f * b.limits.velocity_rad_s * b.period_s / MDEG_RAD + 1
        assert np.all(np.abs(np.diff(c, axis=0)) <= v_counts)                 # slow on the wire
        j2 = b.map.to_model(c)[:, 1]
        assert np.all(np.diff(j2) <= 1e-12) and j2.max() <= q0[1] + 2 * MDEG_RAD   # only back into range
        assert wait_until(lambda: abs(sim.position_rad()[1] - target[1]) < 0.01 * DEG, 2.0)
        with pytest.raises(LimitError):
            b.command(q0)                                  # back out again: no
        b.disable()
        b.enable()                                         # inside now: normal mode
        assert not b.recovery
    finally:
        r.close()


# Each reflex named, with its threshold, in the README's safety section ------------------------------------
def test_every_reflex_has_a_readme_line_with_its_thresholds():
    readme = (Path(__file__).resolve().parent.parent / "README.md").read_text()
    section = readme.split("## Safety behaviour", 1)[1].split("\n## ", 1)[0]
    items = [" ".join(item.split()) for item in section.split("\n- ")[1:]]
    for reflex in REFLEXES:
        item = [text for text in items if text.startswith(f"**{reflex.name}**")]
        assert item, f"README safety section has no item for {reflex.name!r}"
        for field in reflex.thresholds:
            assert f"`{field}`" in item[0], (reflex.name, field)


#: The test(s) that trip each reflex of REFLEXES through the simulator's fault injection (or the bus).
TRIPPED_BY = {
    "wire step limit": ["test_can_bridge.test_wire_step_limit_reflex_trips_on_a_bad_reference"],
    "following error": ["test_stuck_joint_trips_following_error_and_restarts_from_the_measured_state"],
    "position plausibility": ["test_position_beyond_the_limits_trips_position_plausibility"],
    "jump plausibility": ["test_one_glitched_sample_trips_jump_plausibility_and_moves_nothing"],
    "velocity plausibility": ["test_velocity_inconsistent_with_positions_trips_velocity_plausibility"],
    "data age": ["test_creeping_latency_trips_data_age_at_its_limit",
                 "test_can_bridge.test_stop_one_joint_feedback_faults_within_timeout_cycles"],
    "sequence echo": ["test_feedback_contradicting_the_sequence_echo_trips_sequence_echo"],
    "duplicate joint": ["test_second_device_on_a_joint_id_trips_duplicate_joint"],
    "second host": ["test_second_host_trips_a_fault_and_blocks_enable_until_quiet"],
    "standstill": ["test_glitch_in_the_sample_after_enable_refuses_enable",
                   "test_a_moving_joint_is_refused_enable_and_set_zero"],
    "watchdog echo": ["test_watchdog_echo_that_differs_refuses_enable"],
    "loop supervision": ["test_blocked_stream_loop_trips_loop_supervision_and_refuses_commands",
                         "test_command_is_refused_while_the_loop_is_not_alive"],
    "bus error": ["test_can_bridge.test_bus_errors_lead_to_fault_not_crash"],
    "E-STOP send": ["test_estop_that_cannot_be_sent_retries_at_once_raises_and_goes_out_later",
                    "test_node_logs_an_unsent_estop_as_error_and_publishes_it"],
    "recovery mode": ["test_joint_parked_beyond_its_limit_recovers_slowly_into_range"],
    "zeroing": ["test_a_moving_joint_is_refused_enable_and_set_zero",
                "test_a_joint_refuses_set_zero_while_moving_even_when_the_bridge_would_not",
                "test_set_zero_away_from_zero_keeps_the_limits_in_the_model_frame"],
    "E-STOP frame": ["test_remote_frame_on_the_estop_id_is_an_estop_for_bridge_and_simulator",
                     "test_estop_reported_by_a_joint_is_kept_as_an_estop_frame_is"],
}


def test_every_reflex_has_a_test_that_trips_it():
    import test_can_bridge

    assert set(TRIPPED_BY) == {r.name for r in REFLEXES}
    for reflex, tests in TRIPPED_BY.items():
        for name in tests:
            module, _, func = name.rpartition(".")
            assert callable(getattr(test_can_bridge, func, None) if module else globals().get(func)), (reflex, name)


def test_expected_servo_defaults_are_the_simulators():
    assert SUP.servo_bandwidth_hz == sim_module.SERVO_BANDWIDTH_HZ
    assert SUP.servo_damping == sim_module.SERVO_DAMPING
    import inspect

    sig = inspect.signature(sim_module.MrjSimulator)
    assert SUP.servo_accel_limit_rad_s2 == sig.parameters["accel_limit_rad_s2"].default
    assert SUP.servo_lag_s == sig.parameters["following_lag_s"].default
    assert SUP.servo_braking_fraction == sim_module.BRAKING_CURVE_FRACTION


# Feedback timing -----------------------------------------------------------------------------------------
def test_feedback_is_dated_by_its_bus_timestamp_on_the_monotonic_clock():
    """A frame's reception time is its bus timestamp (time.time()) moved to the monotonic clock, where that is
    plausible; another clock's stamp, or none, is the time the bridge took it; never later than that."""
    from armangle_ik_ros.can_bridge.bus import TIMESTAMP_PAST_S, bus_clock_offset_s, monotonic_stamp

    offset = bus_clock_offset_s()
    now = time.monotonic()
    assert abs((time.time() + offset) - time.monotonic()) < 0.01
    wall = now - offset
    assert monotonic_stamp(can.Message(timestamp=wall - 0.2), now, offset) == pytest.approx(now - 0.2, abs=1e-6)
    assert monotonic_stamp(can.Message(timestamp=wall + 0.05), now, offset) == now      # not after the read
    assert monotonic_stamp(can.Message(timestamp=wall + 5.0), now, offset) == now       # another clock
    assert monotonic_stamp(can.Message(timestamp=wall - 2 * TIMESTAMP_PAST_S), now, offset) == now
    assert monotonic_stamp(can.Message(timestamp=0.0), now, offset) == now              # unstamped


def test_bus_clock_keeps_its_estimate_through_a_preempted_read(monkeypatch):
    """A clock read that a thread switch widened (every one of a few, on a loaded machine) is off by up to half its
    width: BusClock keeps the narrower estimate it has, and takes a good read when one comes."""
    from armangle_ik_ros.can_bridge import bus

    reads = iter([(100.0, 10e-6), (100.020, 0.040), (100.0003, 20e-6)])
    monkeypatch.setattr(bus, "measure_clock_offset", lambda: next(reads))
    clock = bus.BusClock()
    t = time.monotonic()
    assert clock.offset(t) == 100.0
    assert clock.offset(t + bus.BusClock.REFRESH_S + 0.01) == 100.0          # the 40 ms wide read: ignored
    assert clock.offset(t + 2 * bus.BusClock.REFRESH_S + 0.02) == 100.0003   # a narrow one: taken
