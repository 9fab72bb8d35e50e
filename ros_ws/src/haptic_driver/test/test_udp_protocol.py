"""Packet layout of the UDP link: round trips, every malformed case, sequence arithmetic."""

import math
import struct
import zlib

from hypothesis import given, settings
from hypothesis import strategies as st
import numpy as np
import pytest

from haptic_driver.udp_protocol import (
    COMMAND_SIZE,
    MAGIC,
    PROTOCOL_VERSION,
    SEQUENCE_MODULUS,
    STATE_SIZE,
    CommandPacket,
    MalformedPacketError,
    PacketType,
    StatePacket,
    counts_to_metres,
    decode_command,
    decode_state,
    encode_command,
    encode_state,
    metres_to_counts,
    peek_type,
    sequence_delta,
    sequence_newer,
    sequence_next,
)

UINT32 = st.integers(0, SEQUENCE_MODULUS - 1)
UINT64 = st.integers(0, (1 << 64) - 1)
INT32 = st.integers(-(1 << 31), (1 << 31) - 1)
FLOAT32 = st.floats(width=32, allow_nan=False, allow_infinity=False)
SIX_FLOAT32 = st.tuples(*[FLOAT32] * 6)

STATE = StatePacket(
    sequence=7,
    board_time_us=123_456_789,
    encoder_counts=(6500, 6501, -3, 0, 2**31 - 1, -(2**31)),
    currents_a=(0.5, -0.25, 0.0, 1.0, -8.0, 3.0),
    status=0b1001,
    command_echo=5,
)
COMMAND = CommandPacket(
    sequence=11,
    state_echo=7,
    host_time_us=987_654_321,
    current_setpoints_a=(0.5, -0.25, 0.0, 1.0, -8.0, 3.0),
    enable=True,
)

# Raw layouts, written out independently of the module to pin the wire format.
STATE_RAW = struct.Struct('<HBBIQ6i6fII')
COMMAND_RAW = struct.Struct('<HBBIIQ6fI')


def with_crc(body: bytes) -> bytes:
    return body + struct.pack('<I', zlib.crc32(body) & 0xFFFFFFFF)


def raw_state(**overrides) -> bytes:
    fields = {
        'magic': MAGIC,
        'version': PROTOCOL_VERSION,
        'type': 1,
        'seq': 1,
        'time': 2,
        'counts': (1, 2, 3, 4, 5, 6),
        'currents': (0.0,) * 6,
        'status': 0,
        'echo': 0,
    }
    fields.update(overrides)
    return with_crc(
        STATE_RAW.pack(
            fields['magic'],
            fields['version'],
            fields['type'],
            fields['seq'],
            fields['time'],
            *fields['counts'],
            *fields['currents'],
            fields['status'],
            fields['echo'],
        )
    )


def raw_command(**overrides) -> bytes:
    fields = {
        'magic': MAGIC,
        'version': PROTOCOL_VERSION,
        'type': 2,
        'seq': 1,
        'echo': 0,
        'time': 2,
        'setpoints': (0.0,) * 6,
        'flags': 1,
    }
    fields.update(overrides)
    return with_crc(
        COMMAND_RAW.pack(
            fields['magic'],
            fields['version'],
            fields['type'],
            fields['seq'],
            fields['echo'],
            fields['time'],
            *fields['setpoints'],
            fields['flags'],
        )
    )


# -- layout and round trips ------------------------------------------------------------------


def test_sizes_and_header_bytes():
    assert STATE_SIZE == 76
    assert COMMAND_SIZE == 52
    state = encode_state(STATE)
    command = encode_command(COMMAND)
    assert len(state) == STATE_SIZE and len(command) == COMMAND_SIZE
    assert state[:4] == b'H6\x01\x01'  # magic 'H6', version 1, type STATE
    assert command[:4] == b'H6\x01\x02'
    assert state[4:8] == (7).to_bytes(4, 'little')  # little-endian sequence
    assert peek_type(state) == PacketType.STATE
    assert peek_type(command) == PacketType.COMMAND
    assert peek_type(b'xx') is None


def test_encoding_matches_the_documented_layout():
    assert encode_state(STATE) == raw_state(
        seq=7,
        time=123_456_789,
        counts=STATE.encoder_counts,
        currents=STATE.currents_a,
        status=0b1001,
        echo=5,
    )
    assert encode_command(COMMAND) == raw_command(
        seq=11,
        echo=7,
        time=987_654_321,
        setpoints=COMMAND.current_setpoints_a,
        flags=1,
    )


def test_round_trip_examples():
    assert decode_state(encode_state(STATE)) == STATE
    assert decode_command(encode_command(COMMAND)) == COMMAND
    disabled = CommandPacket(0, 0, 0, (0.0,) * 6, enable=False)
    assert decode_command(encode_command(disabled)) == disabled
    # bytearray and memoryview are accepted as well (recv_into buffers)
    assert decode_state(memoryview(bytearray(encode_state(STATE)))) == STATE


@settings(deadline=None, max_examples=200)
@given(UINT32, UINT64, st.tuples(*[INT32] * 6), SIX_FLOAT32, UINT32, UINT32)
def test_state_round_trip(sequence, time_us, counts, currents, status, echo):
    packet = StatePacket(sequence, time_us, counts, currents, status, echo)
    assert decode_state(encode_state(packet)) == packet


@settings(deadline=None, max_examples=200)
@given(UINT32, UINT32, UINT64, SIX_FLOAT32, st.booleans())
def test_command_round_trip(sequence, echo, time_us, setpoints, enable):
    packet = CommandPacket(sequence, echo, time_us, setpoints, enable)
    assert decode_command(encode_command(packet)) == packet


@settings(deadline=None, max_examples=100)
@given(st.tuples(*[st.floats(-1e-3, 0.2)] * 6))
def test_metres_counts_round_trip_within_half_a_count(positions):
    counts = metres_to_counts(positions, 1e5)
    assert np.all(np.abs(counts_to_metres(counts, 1e5) - positions) <= 0.5e-5 + 1e-12)


def test_default_resolution_is_a_hundredth_of_a_millimetre():
    np.testing.assert_allclose(counts_to_metres([1, 6500], 1e5), [1e-5, 0.065])


# -- encoder refuses what the decoder would reject ----------------------------------------


@pytest.mark.parametrize(
    'packet, match',
    [
        (StatePacket(SEQUENCE_MODULUS, 0, (0,) * 6, (0.0,) * 6), 'sequence'),
        (StatePacket(0, -1, (0,) * 6, (0.0,) * 6), 'board_time_us'),
        (StatePacket(0, 0, (2**31,) + (0,) * 5, (0.0,) * 6), 'int32'),
        (StatePacket(0, 0, (0,) * 5, (0.0,) * 6), '6 values'),
        (StatePacket(0, 0, (0,) * 6, (math.nan,) + (0.0,) * 5), 'non-finite'),
        (StatePacket(0, 0, (0,) * 6, (1e39,) + (0.0,) * 5), 'float32'),
    ],
)
def test_encode_state_rejects_out_of_range(packet, match):
    with pytest.raises(ValueError, match=match):
        encode_state(packet)


def test_encode_command_rejects_non_finite_setpoint():
    with pytest.raises(ValueError, match='non-finite'):
        encode_command(CommandPacket(0, 0, 0, (math.inf,) + (0.0,) * 5, True))


# -- every malformed case --------------------------------------------------------------------


def assert_malformed(decode, data, reason, *fragments):
    with pytest.raises(MalformedPacketError) as info:
        decode(data)
    assert info.value.reason == reason
    message = str(info.value)
    assert message.startswith(f'malformed packet ({reason}): ')
    for fragment in fragments:
        assert fragment in message, message
    assert isinstance(info.value, ValueError)


@pytest.mark.parametrize('size', [0, 1, 7])
def test_too_short_for_a_header(size):
    assert_malformed(decode_state, encode_state(STATE)[:size], 'length', f'{size} bytes')


def test_truncated_and_oversized_packets():
    good = encode_state(STATE)
    assert_malformed(decode_state, good[:-1], 'length', '75 bytes', 'expected 76')
    assert_malformed(decode_state, good + b'\0', 'length', '77 bytes')
    assert_malformed(decode_command, encode_command(COMMAND)[:20], 'length', 'expected 52')


def test_wrong_magic():
    assert_malformed(decode_state, raw_state(magic=0x1234), 'magic', '0x1234', '0x3648')


def test_byte_swapped_peer_is_named():
    assert_malformed(decode_state, raw_state(magic=0x4836), 'magic', 'byte-swapped')


def test_wrong_version():
    assert_malformed(decode_state, raw_state(version=2), 'version', 'version 2')


def test_wrong_type():
    assert_malformed(decode_state, encode_command(COMMAND), 'type', 'COMMAND', 'STATE')
    assert_malformed(decode_command, encode_state(STATE), 'type', 'STATE', 'COMMAND')
    assert_malformed(decode_state, raw_state(type=9), 'type', 'unknown')


def test_bad_crc():
    data = bytearray(encode_state(STATE))
    data[20] ^= 0x01
    assert_malformed(decode_state, bytes(data), 'crc', 'CRC32')
    data = bytearray(encode_command(COMMAND))
    data[-1] ^= 0x80  # a damaged trailer is caught too
    assert_malformed(decode_command, bytes(data), 'crc')


@pytest.mark.parametrize('value', [math.nan, math.inf, -math.inf])
def test_non_finite_values_with_a_valid_crc(value):
    currents = (0.0, 0.0, value, 0.0, 0.0, 0.0)
    assert_malformed(decode_state, raw_state(currents=currents), 'non_finite', 'currents_a[2]')
    assert_malformed(
        decode_command, raw_command(setpoints=currents), 'non_finite', 'current_setpoints_a[2]'
    )


def test_unknown_command_flags():
    assert_malformed(decode_command, raw_command(flags=0b11), 'flags', '0x00000003')


@settings(deadline=None, max_examples=300)
@given(st.data())
def test_any_single_bit_flip_is_detected(data):
    good = encode_state(STATE) if data.draw(st.booleans()) else encode_command(COMMAND)
    bit = data.draw(st.integers(0, len(good) * 8 - 1))
    damaged = bytearray(good)
    damaged[bit // 8] ^= 1 << (bit % 8)
    decode = decode_state if good[3] == PacketType.STATE else decode_command
    with pytest.raises(MalformedPacketError):
        decode(bytes(damaged))


@settings(deadline=None, max_examples=300)
@given(st.binary(max_size=120))
def test_arbitrary_bytes_raise_only_malformed(data):
    for decode in (decode_state, decode_command):
        try:
            decode(data)
        except MalformedPacketError:
            pass


# -- sequence arithmetic ---------------------------------------------------------------------


def test_sequence_wrap():
    last = SEQUENCE_MODULUS - 1
    assert sequence_next(last) == 0
    assert sequence_delta(0, last) == 1
    assert sequence_delta(last, 0) == -1
    assert sequence_newer(0, last)
    assert not sequence_newer(last, 0)
    assert not sequence_newer(5, 5)
    assert sequence_delta(5, 5) == 0
    # half the circle away is "older" by convention: the delta stays in [-2**31, 2**31)
    assert sequence_delta(1 << 31, 0) == -(1 << 31)


def test_wrapped_sequence_round_trips():
    packet = StatePacket(SEQUENCE_MODULUS - 1, 0, (0,) * 6, (0.0,) * 6)
    assert decode_state(encode_state(packet)).sequence == SEQUENCE_MODULUS - 1


@given(UINT32, st.integers(-(1 << 31) + 1, (1 << 31) - 1))
def test_sequence_delta_inverts_addition(a, k):
    b = (a + k) % SEQUENCE_MODULUS
    assert sequence_delta(b, a) == k
    assert sequence_delta(a, b) == -k
    assert sequence_newer(b, a) == (k > 0)
