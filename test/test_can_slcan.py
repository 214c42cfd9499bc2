"""The bridge and the simulator in separate processes without SocketCAN: the simulator behind a LAWICEL
(slcan) pseudo-terminal, the bridge on python-can's `slcan` interface. Plus the LAWICEL framing itself, and
a back end whose recv() returns None for non-frame lines (as slcan does for every transmit acknowledgement)."""
import os
import subprocess
import sys
import time
import uuid
from pathlib import Path

import can
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from test_can_bridge import wait_until

from armangle_ik_ros.can_bridge import BridgeConfig, BridgeState, CanBridge, SupervisionConfig, open_bus
from armangle_ik_ros.kinematics.arm import ArmModel
from armangle_ik_ros.mrj_sim import MrjSimulator
from armangle_ik_ros.mrj_sim.slcan_link import ERROR, OK, SlcanPtyGateway, decode_frame, encode_frame

pytest.importorskip("serial")  # pyserial: python-can's slcan interface needs it

ARM = ArmModel.preset("iiwa14")
REPO = Path(__file__).resolve().parents[1]
DEG_PER_RAD = 180.0 / np.pi


# LAWICEL framing ------------------------------------------------------------------------------
@settings(max_examples=300, deadline=None)
@given(ext=st.booleans(), remote=st.booleans(), data=st.binary(max_size=8), can_id=st.integers(0, 0x1FFFFFFF))
def test_frames_round_trip_through_lawicel_lines(ext, remote, data, can_id):
    can_id = can_id if ext else can_id & 0x7FF
    msg = can.Message(arbitration_id=can_id, is_extended_id=ext, is_remote_frame=remote,
                      data=b"" if remote else data, dlc=len(data))
    line = encode_frame(msg)
    assert line.endswith(OK) and line.count(OK) == 1
    back = decode_frame(line[:-1].decode())
    assert (back.arbitration_id, back.is_extended_id, back.is_remote_frame, back.dlc) == \
        (can_id, ext, remote, len(data))
    assert bytes(back.data) == (b"" if remote else data)


@pytest.mark.parametrize("line", ["", "x123", "t12", "t1238001122", "t80010", "t1239" + "00" * 9,
                                  "T1FFFFFFFF0", "r1231AA", "t12G100"])
def test_malformed_frame_lines_are_rejected(line):
    with pytest.raises(ValueError):
        decode_frame(line)


def test_gateway_commands_and_states():
    ch = f"slcan-{uuid.uuid4().hex}"
    peer = open_bus("virtual", ch)
    gw = SlcanPtyGateway(open_bus("virtual", ch))
    try:
        frame = "t2018" + "00" * 8
        assert gw.handle_line(frame) == ERROR            # closed: frames refused
        assert gw.handle_line("S8") == OK and gw.bitrate == 1_000_000
        assert gw.handle_line("O") == OK and gw.is_open
        assert gw.handle_line("S6") == ERROR             # no bitrate change while open
        assert gw.handle_line(frame) == OK
        got = peer.recv(timeout=1.0)
        assert got is not None and got.arbitration_id == 0x201 and bytes(got.data) == bytes(8)
        assert gw.handle_line("t2019") == ERROR and gw.stats["errors"] >= 3
        assert gw.handle_line("V").startswith(b"V") and gw.handle_line("F") == b"F00" + OK
        assert gw.handle_line("C") == OK and not gw.is_open
        assert gw.handle_line("?") == ERROR
    finally:
        gw.close()
        gw.bus.shutdown()
        peer.shutdown()


# A back end whose recv() returns None between frames ------------------------------------------
class AckingBus(can.BusABC):
    """Wraps a bus; every other recv() returns None at once (like slcan after an acknowledgement line)."""

    def __init__(self, inner):
        self.inner = inner
        self._flip = False
        super().__init__(channel="acking")

    def send(self, msg, timeout=None):
        self.inner.send(msg, timeout=timeout)

    def _recv_internal(self, timeout):
        self._flip = not self._flip
        if self._flip:
            return None, False
        return self.inner.recv(timeout=timeout), False

    def shutdown(self):
        super().shutdown()
        self.inner.shutdown()


def test_feedback_stays_fresh_when_recv_returns_none_between_frames():
    ch = f"ack-{uuid.uuid4().hex}"
    sim = MrjSimulator(open_bus("virtual", ch), ARM).start()
    bus = AckingBus(open_bus("virtual", ch))
    try:
        # The 3-cycle staleness and data age default is the point here; loop supervision is relaxed (see
        # test_can_bridge.FUNCTIONAL_CFG): a loaded machine stalls the stream thread, not the protocol.
        with CanBridge(bus, ARM, BridgeConfig(rate_hz=200.0, feedback_timeout_cycles=3,
                                              supervision=SupervisionConfig(loop_stall_periods=100))) as bridge:
            bridge.enable(timeout_s=2.0)
            target = ARM.mid_rad + 0.1 * ARM.half_range_rad
            bridge.command(target)
            t_end = time.monotonic() + 1.5
            while time.monotonic() < t_end:
                assert bridge.state is BridgeState.ENABLED, bridge.last_fault
                time.sleep(0.02)
            assert np.max(np.abs(bridge.measured().position_rad - target)) * DEG_PER_RAD <= 0.01
            bridge.disable()
    finally:
        sim.stop()
        sim.bus.shutdown()
        bus.shutdown()


# Two processes over a pseudo-terminal ---------------------------------------------------------
def test_bridge_drives_the_simulator_in_another_process_over_slcan(tmp_path):
    link = tmp_path / "mrj0"
    env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    sim = subprocess.Popen([sys.executable, "-m", "armangle_ik_ros.mrj_sim.cli", "--slcan-link", str(link),
                            "--status-hz", "0"], cwd=REPO, env=env, stdout=subprocess.PIPE,
                           stderr=subprocess.STDOUT, text=True)
    try:
        t_end = time.monotonic() + 30.0
        while not link.is_symlink() and time.monotonic() < t_end and sim.poll() is None:
            time.sleep(0.05)
        assert link.is_symlink(), "the simulator did not create its slcan link"
        bus = open_bus("slcan", str(link), 1_000_000, sleep_after_open=0)
        try:
            # 60 cycles (300 ms) of staleness and data age, not the default 3: two Python processes share 2 cores in CI
            # and the pty adds latency spikes under load (loop supervision relaxed likewise); a fresh-clone CI on an
            # otherwise idle VM once saw 21 cycles (105 ms) here. The reflexes themselves are tripped by fault
            # injection in test_can_supervision; this test is the two-process link.
            with CanBridge(bus, ARM, BridgeConfig(rate_hz=200.0, feedback_timeout_cycles=60,
                                                  supervision=SupervisionConfig(loop_stall_periods=100))) as bridge:
                bridge.enable(timeout_s=3.0)
                rng = np.random.default_rng(3)
                for _ in range(2):
                    target = ARM.mid_rad + rng.uniform(-0.2, 0.2, 7) * ARM.half_range_rad
                    bridge.command(target)
                    t_end = time.monotonic() + 10.0
                    while time.monotonic() < t_end:
                        err_deg = np.max(np.abs(bridge.measured().position_rad - target)) * DEG_PER_RAD
                        if err_deg <= 0.01 or bridge.state is not BridgeState.ENABLED:
                            break
                        time.sleep(0.01)
                    assert bridge.state is BridgeState.ENABLED, bridge.last_fault
                    assert err_deg <= 0.01
                bridge.disable()
                assert bridge.state is BridgeState.DISABLED
        finally:
            bus.shutdown()
    finally:
        sim.terminate()
        out, _ = sim.communicate(timeout=10)
    assert sim.returncode == 0, out
    assert "slcan adapter on /dev/pts/" in out
    assert not link.exists() and not link.is_symlink()  # removed on SIGTERM


class _WaitAfterWrite:
    """serial.serialposix's `os`, whose write() returns only after WAIT_S: the wait for the GIL that a thread
    has after os.write() released it (a 60 ms garbage collection elsewhere in the node did that)."""

    WAIT_S = 0.02

    def __getattr__(self, name):
        return getattr(os, name)

    @staticmethod
    def write(fd, data):
        n = os.write(fd, data)
        time.sleep(_WaitAfterWrite.WAIT_S)
        return n


def test_a_wait_for_the_gil_after_a_complete_write_does_not_fail_a_send_at_the_bridge_timeout(monkeypatch):
    """pyserial checks its write timer after os.write() returns, so a frame that went out is reported as
    "Write timeout" when the thread then waited longer than the timeout: at the old 10 ms every such send
    failed. At the bridge's send_timeout_s the same sends go through (and every frame reaches the bus)."""
    import serial.serialposix

    ch = f"gil-wait-{uuid.uuid4().hex}"
    gw = SlcanPtyGateway(open_bus("virtual", ch)).start()
    listener = open_bus("virtual", ch)
    bus = open_bus("slcan", gw.channel, 1_000_000, sleep_after_open=0)
    msg = can.Message(arbitration_id=0x7F0, is_extended_id=False, data=bytes(8))   # not an MRJ id

    def send_all(timeout_s, n=5):
        errors = []
        for _ in range(n):
            try:
                bus.send(msg, timeout=timeout_s)
            except can.CanError as exc:
                errors.append(repr(exc.__cause__))
        received = 0
        while listener.recv(timeout=0.5) is not None:
            received += 1
            if received == n:
                break
        return errors, received

    try:
        assert wait_until(lambda: gw.is_open, 5.0)
        monkeypatch.setattr(serial.serialposix, "os", _WaitAfterWrite())
        errors, received = send_all(0.01)
        assert len(errors) == 5 and received == 5, (errors, received)    # sent, yet reported as timed out
        assert "Write timeout" in errors[0], errors
        assert BridgeConfig().send_timeout_s >= 2 * _WaitAfterWrite.WAIT_S  # room for scheduling on top
        errors, received = send_all(BridgeConfig().send_timeout_s)
        assert errors == [] and received == 5, (errors, received)
    finally:
        monkeypatch.undo()
        bus.shutdown()
        listener.shutdown()
        gw.close()
        gw.bus.shutdown()
