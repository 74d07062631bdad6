import struct

import pytest
from hypothesis import given
from hypothesis import strategies as st

from fleet.mavlink import params
from fleet.mavlink.codec import MavCodec, mavlink2


def roundtrip(value, param_type, name="SHOW_CRC", builder="value"):
    station, drone = MavCodec(255, 190), MavCodec(1, 1)
    if builder == "set":
        frame = params.encode_param_set(station, 1, 1, name, value, param_type)
    else:
        frame = params.encode_param_value(drone, name, value, param_type, 13, 9)
    [msg] = MavCodec(2, 1).parse_datagram(frame)
    return msg, params.decode_param(msg)


@pytest.mark.parametrize("builder", ["set", "value"])
@pytest.mark.parametrize("bits", [0, 1, 0x7F800001, 0xFFBFFFFF, 0x7FC00000, 0xFFFFFFFF, 0x80000000, 0x01000001])
def test_uint32_survives_exactly_even_as_signalling_nan(bits, builder):
    _, (name, value, ptype) = roundtrip(bits, params.UINT32, builder=builder)
    assert (name, value, ptype) == ("SHOW_CRC", bits, params.UINT32)


def test_signalling_nan_would_be_corrupted_by_a_python_float():
    """Why the module packs raw bytes: the float path quiets the NaN and changes the CRC."""
    as_float = struct.unpack("<f", struct.pack("<I", 0x7F800001))[0]
    assert struct.unpack("<I", struct.pack("<f", as_float))[0] != 0x7F800001


@given(st.integers(min_value=-(2**31), max_value=2**31 - 1))
def test_int32_bytewise_roundtrip(value):
    bits = params.value_to_bits(value, params.INT32)
    assert bits == struct.unpack("<I", struct.pack("<i", value))[0]
    assert params.bits_to_value(bits, params.INT32) == value


def test_int32_is_bytewise_not_cast():
    # 1 as INT32 byte-wise is the denormal with bit pattern 0x00000001, not 1.0
    assert params.value_to_float(1, params.INT32) == struct.unpack("<f", b"\x01\x00\x00\x00")[0]
    assert params.value_to_float(1, params.INT32) != 1.0
    assert params.value_to_float(1.5, params.REAL32) == 1.5


def test_small_types_use_the_low_bytes():
    assert params.value_to_bits(-1, params.INT8) == 0xFF
    assert params.bits_to_value(0xFFFF, params.INT16) == -1
    assert params.bits_to_value(0x12345678, params.UINT16) == 0x5678


def test_values_that_do_not_fit_are_refused():
    with pytest.raises(ValueError):
        params.value_to_bits(2**31, params.INT32)
    with pytest.raises(ValueError):
        params.value_to_bits(-1, params.UINT32)


def test_real32_and_zero_value_roundtrip_despite_mavlink2_zero_truncation():
    _, (_, value, _) = roundtrip(-12.25, params.REAL32, name="SHOW_HEADING")
    assert value == -12.25
    msg, (_, value, _) = roundtrip(0, params.INT32, name="SHOW_AUTH")
    assert value == 0


def test_param_id_padding():
    assert params.param_id_bytes("SHOW_AUTH") == b"SHOW_AUTH" + b"\x00" * 7
    assert params.param_id_bytes("A" * 16) == b"A" * 16
    for bad in ["", "A" * 17, "ÄÖ", "A\x00B"]:
        with pytest.raises(ValueError):
            params.param_id_bytes(bad)
    _, (name, _, _) = roundtrip(1, params.INT32, name="SIXTEEN_CHARS_AB")
    assert name == "SIXTEEN_CHARS_AB"


def test_param_value_carries_count_and_index():
    msg, _ = roundtrip(5, params.INT32, name="SHOW_AUTH")
    assert (msg.param_count, msg.param_index) == (13, 9)


def test_gps_start_split_hand_checked():
    assert params.gps_start_to_params(1451174418.123) == {"SHOW_START_S": 1451174418, "SHOW_START_MS": 123}
    assert params.gps_start_to_params(1451174418.9996) == {"SHOW_START_S": 1451174419, "SHOW_START_MS": 0}


@given(st.integers(min_value=1000, max_value=2**31 * 1000 - 1))
def test_gps_start_roundtrip_exact_to_1ms(total_ms):
    split = params.gps_start_to_params(total_ms / 1000)
    assert split["SHOW_START_S"] * 1000 + split["SHOW_START_MS"] == total_ms
    back = params.params_to_gps_start(split["SHOW_START_S"], split["SHOW_START_MS"])
    assert round(back * 1000) == total_ms


def test_gps_start_out_of_range_is_refused():
    for bad in (0.0, -5.0, 2.0**31 + 1):
        with pytest.raises(ValueError):
            params.gps_start_to_params(bad)
    with pytest.raises(ValueError):
        params.params_to_gps_start(100, 1000)
    with pytest.raises(ValueError):
        params.params_to_gps_start(0, 5)


def test_show_param_table_matches_the_contract():
    assert params.SHOW_PARAMS["SHOW_CRC"].param_type == params.UINT32
    assert params.SHOW_PARAMS["SHOW_ORIG_ALT"].param_type == params.REAL32
    assert params.SHOW_PARAMS["SHOW_START_S"].param_type == params.INT32
    assert {n for n, s in params.SHOW_PARAMS.items() if s.read_only} == {"SHOW_CRC", "SHOW_T0_S", "SHOW_T0_MS", "SHOW_ID",
                                                                         *params.SHOW_CLOCK_PARAMS}
    assert all(len(params.param_id_bytes(n)) == 16 for n in params.SHOW_PARAMS)


def test_the_show_clock_parameters_carry_its_last_ramp_as_float32_and_say_when_there_is_none():
    from fleet.show_clock import ShowClock

    clock = ShowClock()
    assert params.params_to_ramp(params.ramp_to_params(None)) is None
    clock.change_rate(12.25, 0.0)
    clock.change_rate(13.5, 1.0)  # a continue during the pause's ramp: it starts from the rate reached
    values = params.ramp_to_params(clock.ramps[-1])
    assert all(params.value_to_float(v, params.REAL32) == v for v in values.values())  # exact in PARAM_VALUE
    ramp = params.params_to_ramp(values)
    assert ramp.start_s == 13.5 and ramp.to_rate == 1.0 and abs(ramp.show_time_s - clock.ramps[-1].show_time_s) < 1e-5
    assert 0 < ramp.from_rate < 1 and abs(ramp.from_rate - clock.ramps[-1].from_rate) < 1e-6
    with pytest.raises(ValueError, match="invalid show clock parameters"):
        params.params_to_ramp({**values, params.SHOW_CLK_TO: 0.5})


@pytest.mark.parametrize("value", [0x7F800001, -123456789, 1])
def test_mavsdk_param_server_agrees_on_bytewise_int32(mavsdk_autopilot, value):
    """MAVSDK's C++ parameter server is an independent byte-wise peer: both directions must be exact.

    (It ignores requests addressed to system/component 0, so these go to its 1/1.)
    """
    from mavsdk.plugins.param_server.param_server import ParamServer

    server = ParamServer(mavsdk_autopilot.server_component)
    server.provide_param_int("SHOW_START_S", value)
    request = lambda codec: codec.encode(mavlink2.MAVLink_param_request_read_message(1, 1, b"SHOW_START_S", -1))  # noqa: E731
    reply = mavsdk_autopilot.exchange(request, lambda m: m.get_type() == "PARAM_VALUE")
    assert params.decode_param(reply) == ("SHOW_START_S", value, params.INT32)

    written = value ^ 0x00F0F0F0 if value >= 0 else value + 1
    mavsdk_autopilot.exchange(
        lambda codec: params.encode_param_set(codec, 1, 1, "SHOW_START_S", written, params.INT32),
        lambda m: m.get_type() == "PARAM_VALUE" and params.decode_param(m)[1] == written,
    )
    assert server.retrieve_param_int("SHOW_START_S") == written
