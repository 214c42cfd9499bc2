"""MRJ-style protocol: every DBC message round-trips, the fixed set-point layout, frame checks."""
import struct

import can
import cantools
import numpy as np
import pytest

from armangle_ik_ros.can_bridge.protocol import (
    ACK_BASE_ID,
    COMMAND_BASE_ID,
    ESTOP_ID,
    FEEDBACK_BASE_ID,
    HEARTBEAT_ID,
    SETPOINT_BASE_ID,
    Ack,
    Command,
    Estop,
    Feedback,
    Heartbeat,
    MrjCodec,
    ProtocolError,
    Setpoint,
    default_dbc_path,
    frame_bits,
    stream_bus_load,
)


@pytest.fixture(scope="module")
def codec():
    return MrjCodec()


def _random_physical(signal, rng):
    """A random value representable by the signal (raw integer times scale)."""
    if signal.is_signed:
        lo, hi = -(2 ** (signal.length - 1)), 2 ** (signal.length - 1) - 1
    else:
        lo, hi = 0, 2 ** signal.length - 1
    raw = int(rng.integers(lo, hi, endpoint=True))
    return raw * signal.scale + signal.offset, raw


def test_dbc_defines_all_messages_as_classic_8_byte_frames():
    db = cantools.database.load_file(str(default_dbc_path()))
    ids = sorted(m.frame_id for m in db.messages)
    expected = sorted([ESTOP_ID, HEARTBEAT_ID] + [base + n for base in (COMMAND_BASE_ID, SETPOINT_BASE_ID,
                                                                            FEEDBACK_BASE_ID, ACK_BASE_ID)
                                                  for n in range(1, 8)])
    assert ids == expected
    for m in db.messages:
        assert not m.is_extended_frame and m.length == 8
        for s in m.signals:
            assert s.byte_order == "little_endian", (m.name, s.name)


def test_every_dbc_message_round_trips_raw_and_physical():
    db = cantools.database.load_file(str(default_dbc_path()))
    rng = np.random.default_rng(7)
    for m in db.messages:
        for _ in range(200):
            values, raws = {}, {}
            for s in m.signals:
                values[s.name], raws[s.name] = _random_physical(s, rng)
            data = m.encode(values)
            assert len(data) == 8
            back_raw = m.decode(data, decode_choices=False, scaling=False)
            assert back_raw == raws, m.name
            back = m.decode(data, decode_choices=False)
            for name, value in values.items():
                assert back[name] == pytest.approx(value, abs=1e-9), (m.name, name)


def test_setpoint_bytes_0_to_3_are_int32_le_millidegrees(codec):
    rng = np.random.default_rng(3)
    for n in range(1, 8):
        for offset in list(rng.integers(-(2**31), 2**31 - 1, 50)) + [-(2**31), 2**31 - 1, 0, 170_000, -1]:
            msg = codec.encode(Setpoint(n, int(offset), 85.3, 200, True))
            assert msg.arbitration_id == 0x200 + n and not msg.is_extended_id and msg.dlc == 8
            assert struct.unpack("<i", bytes(msg.data[:4]))[0] == offset
            # speed limit 0.1 deg/s as uint16 LE, sequence, first flag (our layout)
            assert struct.unpack("<H", bytes(msg.data[4:6]))[0] == 853
            assert msg.data[6] == 200 and msg.data[7] == 1


def test_dataclass_frames_round_trip_through_codec(codec):
    rng = np.random.default_rng(11)
    for _ in range(300):
        n = int(rng.integers(1, 8))
        frames = [
            Setpoint(n, int(rng.integers(-(2**31), 2**31 - 1)), round(float(rng.uniform(0, 6553.5)), 1),
                     int(rng.integers(0, 256)), bool(rng.integers(0, 2))),
            Feedback(n, int(rng.integers(-(2**23), 2**23 - 1)), round(float(rng.uniform(-3276.8, 3276.7)), 1),
                     *[bool(b) for b in rng.integers(0, 2, 6)], int(rng.integers(0, 256)), int(rng.integers(0, 256))),
            Command(n, int(rng.integers(0, 256)), int(rng.integers(0, 256)), int(rng.integers(0, 256)),
                    int(rng.integers(0, 2**32))),
            Ack(n, *[int(x) for x in rng.integers(0, 256, 5)], int(rng.integers(0, 2**16))),
            Heartbeat(int(rng.integers(0, 2**16)), int(rng.integers(0, 256))),
            Estop(int(rng.integers(0, 256)), int(rng.integers(0, 256))),
        ]
        for f in frames:
            back = codec.decode(codec.encode(f))
            assert type(back) is type(f)
            for key, value in vars(f).items():
                assert getattr(back, key) == pytest.approx(value, abs=1e-9), (f, key)


@pytest.mark.parametrize("kwargs", [
    dict(arbitration_id=0x201, data=bytes(7)),                       # short
    dict(arbitration_id=0x281, data=bytes(8), is_extended_id=True),  # 29-bit
    dict(arbitration_id=0x281, is_remote_frame=True, dlc=8),         # remote
    dict(arbitration_id=0x2FF, data=bytes(8)),                       # unknown ID
    dict(arbitration_id=0x288, data=bytes(8)),                       # joint 8 does not exist
    dict(arbitration_id=0x000, data=bytes(8)),
])
def test_invalid_frames_raise_protocol_error(codec, kwargs):
    kwargs.setdefault("is_extended_id", False)
    with pytest.raises(ProtocolError):
        codec.decode(can.Message(**kwargs))


def test_error_frame_is_not_decoded(codec):
    with pytest.raises(ProtocolError):
        codec.decode(can.Message(is_error_frame=True, arbitration_id=0x40, data=bytes(8)))


def test_any_frame_on_estop_id_is_an_estop(codec):
    for data in (b"", b"\x01", bytes(8)):
        assert isinstance(codec.decode(can.Message(arbitration_id=ESTOP_ID, data=data, is_extended_id=False)),
                          Estop)


def test_remote_frame_on_estop_id_is_an_estop_and_others_are_not(codec):
    got = codec.decode(can.Message(arbitration_id=ESTOP_ID, is_remote_frame=True, dlc=0, is_extended_id=False))
    assert isinstance(got, Estop) and got.remote
    with pytest.raises(ProtocolError):       # the same ID with 29 bits is another frame
        codec.decode(can.Message(arbitration_id=ESTOP_ID, is_remote_frame=True, dlc=0, is_extended_id=True))


def test_feedback_is_int24_position_then_the_sequence_echo(codec):
    rng = np.random.default_rng(5)
    for n in range(1, 8):
        for pos in list(rng.integers(-(2**23), 2**23 - 1, 30)) + [-(2**23), 2**23 - 1, 0, -1]:
            seq = int(rng.integers(0, 256))
            msg = codec.encode(Feedback(n, int(pos), -12.3, True, True, False, False, False, False, 0, seq))
            assert msg.arbitration_id == 0x280 + n
            assert int.from_bytes(bytes(msg.data[:3]), "little", signed=True) == pos
            assert msg.data[3] == seq
            assert struct.unpack("<h", bytes(msg.data[4:6]))[0] == -123
            assert codec.decode(msg).seq == seq


def test_codec_refuses_a_dbc_that_moves_the_setpoint_offset(tmp_path):
    text = default_dbc_path().read_text().replace(
        'SG_ Sp_Offset : 0|32@1- (1,0)', 'SG_ Sp_Offset : 0|32@1- (10,0)', 1)
    bad = tmp_path / "bad.dbc"
    bad.write_text(text)
    with pytest.raises(ValueError, match="Sp_Offset"):
        MrjCodec(bad)


def test_frame_bits_and_bus_load():
    # Classic 2.0A data frame fields: SOF, 11-bit ID, RTR, IDE, r0, DLC(4), data, CRC(15), CRC delimiter,
    # ACK slot + delimiter, EOF(7), then 3 bits interframe space.
    fields = 1 + 11 + 1 + 1 + 1 + 4 + 15 + 1 + 2 + 7 + 3
    assert frame_bits(8) == fields + 64
    assert frame_bits(0) == fields
    assert frame_bits(8, worst_case_stuffing=True) > frame_bits(8)
    frames_per_s = 7 * 200 * 2 + 50
    assert stream_bus_load(200.0, 50.0, 1_000_000) == pytest.approx(frames_per_s * (fields + 64) / 1e6)
