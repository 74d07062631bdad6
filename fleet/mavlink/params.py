"""Show parameters and their encoding in PARAM_SET / PARAM_VALUE.

droneshow encodes integer parameters *byte-wise*, as the MAVLink parameter protocol specifies
(``MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE``): the little-endian bytes of the INT32 or
UINT32 value are copied into the 4 bytes of the float32 ``param_value`` field, so every 32-bit
value survives exactly. (ArduPilot instead casts the integer to float, which loses bits above 2**24.)

A Python float cannot hold every float32 bit pattern: a signalling NaN (exponent all ones, top
mantissa bit clear) becomes a quiet NaN on its way through a double, which would corrupt about
0.4 % of all UINT32 values such as ``SHOW_CRC``. So frames are built from, and read into, raw
payload bytes here (:func:`encode_param_set`, :func:`encode_param_value`, :func:`decode_param`)
rather than through pymavlink's float field.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

from fleet.mavlink.codec import MAVLinkMessage, MavCodec, mavlink2
from fleet.show_clock import RateRamp

PARAM_ID_LEN = 16

INT8 = mavlink2.MAV_PARAM_TYPE_INT8
UINT8 = mavlink2.MAV_PARAM_TYPE_UINT8
INT16 = mavlink2.MAV_PARAM_TYPE_INT16
UINT16 = mavlink2.MAV_PARAM_TYPE_UINT16
INT32 = mavlink2.MAV_PARAM_TYPE_INT32
UINT32 = mavlink2.MAV_PARAM_TYPE_UINT32
REAL32 = mavlink2.MAV_PARAM_TYPE_REAL32

# struct format of each type inside the 4-byte little-endian union
_FORMATS = {INT8: "<b", UINT8: "<B", INT16: "<h", UINT16: "<H", INT32: "<i", UINT32: "<I", REAL32: "<f"}

SHOW_START_S = "SHOW_START_S"
SHOW_START_MS = "SHOW_START_MS"
SHOW_AUTH = "SHOW_AUTH"
SHOW_ORIG_LAT = "SHOW_ORIG_LAT"
SHOW_ORIG_LON = "SHOW_ORIG_LON"
SHOW_ORIG_ALT = "SHOW_ORIG_ALT"
SHOW_HEADING = "SHOW_HEADING"
SHOW_RTK_REQ = "SHOW_RTK_REQ"
SHOW_RTK_LOSS = "SHOW_RTK_LOSS"
SHOW_CRC = "SHOW_CRC"
SHOW_T0_S = "SHOW_T0_S"
SHOW_T0_MS = "SHOW_T0_MS"
SHOW_ID = "SHOW_ID"
SHOW_CLK_AT = "SHOW_CLK_AT"
SHOW_CLK_TAU = "SHOW_CLK_TAU"
SHOW_CLK_FROM = "SHOW_CLK_FROM"
SHOW_CLK_TO = "SHOW_CLK_TO"
SHOW_CLOCK_PARAMS = (SHOW_CLK_AT, SHOW_CLK_TAU, SHOW_CLK_FROM, SHOW_CLK_TO)
"""The drone's show clock, read only: its last pause or continue ramp (``fleet.show_clock.RateRamp``),
from elapsed time SHOW_CLK_AT (s since the start, -1: none), where show time is SHOW_CLK_TAU, rate
SHOW_CLK_FROM to SHOW_CLK_TO (0 paused, 1 running). A station that takes over a paused show learns the pause from them."""


@dataclass(frozen=True)
class ParamSpec:
    """One show parameter: its MAV_PARAM_TYPE, its value at boot, and whether only the drone writes it."""

    name: str
    param_type: int
    default: int | float = 0
    read_only: bool = False


SHOW_PARAMS: dict[str, ParamSpec] = {
    spec.name: spec
    for spec in (
        ParamSpec(SHOW_START_S, INT32),
        ParamSpec(SHOW_START_MS, INT32),
        ParamSpec(SHOW_AUTH, INT32),
        ParamSpec(SHOW_ORIG_LAT, INT32),
        ParamSpec(SHOW_ORIG_LON, INT32),
        ParamSpec(SHOW_ORIG_ALT, REAL32, 0.0),
        ParamSpec(SHOW_HEADING, REAL32, 0.0),
        ParamSpec(SHOW_RTK_REQ, INT32),
        ParamSpec(SHOW_RTK_LOSS, INT32),
        ParamSpec(SHOW_CRC, UINT32, read_only=True),
        ParamSpec(SHOW_T0_S, INT32, read_only=True),
        ParamSpec(SHOW_T0_MS, INT32, read_only=True),
        ParamSpec(SHOW_ID, UINT32, read_only=True),
        ParamSpec(SHOW_CLK_AT, REAL32, -1.0, read_only=True),
        ParamSpec(SHOW_CLK_TAU, REAL32, 0.0, read_only=True),
        ParamSpec(SHOW_CLK_FROM, REAL32, 1.0, read_only=True),
        ParamSpec(SHOW_CLK_TO, REAL32, 1.0, read_only=True),
    )
}


def value_to_bits(value: int | float, param_type: int) -> int:
    """The 32-bit pattern that carries ``value`` byte-wise; ValueError if it does not fit the type."""
    fmt = _FORMATS.get(param_type)
    if fmt is None:
        raise ValueError(f"unsupported MAV_PARAM_TYPE {param_type}")
    try:
        raw = struct.pack(fmt, value if param_type == REAL32 else int(value))
    except struct.error as exc:
        raise ValueError(f"value {value!r} does not fit MAV_PARAM_TYPE {param_type}: {exc}") from None
    return int.from_bytes(raw.ljust(4, b"\x00"), "little")


def bits_to_value(bits: int, param_type: int) -> int | float:
    """The value that the 32-bit pattern ``bits`` carries for ``param_type``."""
    fmt = _FORMATS.get(param_type)
    if fmt is None:
        raise ValueError(f"unsupported MAV_PARAM_TYPE {param_type}")
    raw = (bits & 0xFFFFFFFF).to_bytes(4, "little")
    return struct.unpack(fmt, raw[: struct.calcsize(fmt)])[0]


def value_to_float(value: int | float, param_type: int) -> float:
    """``value`` as the float a byte-wise peer puts in ``param_value`` (may be a quiet NaN, see module doc)."""
    return struct.unpack("<f", value_to_bits(value, param_type).to_bytes(4, "little"))[0]


def param_id_bytes(name: str) -> bytes:
    """``name`` as the 16-byte, NUL-padded param_id (no terminator when it is exactly 16 chars)."""
    raw = name.encode("ascii", errors="strict") if name.isascii() else b""
    if not raw or len(raw) > PARAM_ID_LEN or b"\x00" in raw:
        raise ValueError(f"parameter name {name!r} must be 1..16 ASCII characters")
    return raw.ljust(PARAM_ID_LEN, b"\x00")


def _payload_with_bits(message: MAVLinkMessage, bits: int) -> bytes:
    """The wire payload of a PARAM_SET / PARAM_VALUE with ``bits`` in its param_value field."""
    fields = [message._param_id_raw if name == "param_id" else getattr(message, name) for name in message.ordered_fieldnames]
    payload = bytearray(message.unpacker.pack(*fields))
    payload[0:4] = bits.to_bytes(4, "little")  # param_value is the first wire field of both messages
    return bytes(payload)


def encode_param_set(codec: MavCodec, target_system: int, target_component: int, name: str, value: int | float, param_type: int) -> bytes:
    """A PARAM_SET frame carrying ``value`` byte-wise and exactly."""
    message = mavlink2.MAVLink_param_set_message(target_system, target_component, param_id_bytes(name), 0.0, param_type)
    return codec.encode(message, _payload_with_bits(message, value_to_bits(value, param_type)))


def encode_param_value(codec: MavCodec, name: str, value: int | float, param_type: int, param_count: int, param_index: int) -> bytes:
    """A PARAM_VALUE frame carrying ``value`` byte-wise and exactly."""
    message = mavlink2.MAVLink_param_value_message(param_id_bytes(name), 0.0, param_type, param_count, param_index)
    return codec.encode(message, _payload_with_bits(message, value_to_bits(value, param_type)))


def param_value_bits(message: MAVLinkMessage) -> int:
    """The exact 32 bits of ``param_value`` in a received PARAM_SET or PARAM_VALUE frame."""
    frame = bytes(message.get_msgbuf())
    header_len = 10 if frame[0] == mavlink2.PROTOCOL_MARKER_V2 else 6
    payload_len = frame[1]
    # MAVLink 2 strips trailing zero bytes from the payload; restore them
    payload = frame[header_len : header_len + payload_len].ljust(4, b"\x00")
    return int.from_bytes(payload[:4], "little")


def decode_param(message: MAVLinkMessage) -> tuple[str, int | float, int]:
    """(name, value, param_type) of a received PARAM_SET or PARAM_VALUE, value decoded byte-wise."""
    name = message.param_id if isinstance(message.param_id, str) else message.param_id.decode("ascii", "replace")
    return name, bits_to_value(param_value_bits(message), message.param_type), message.param_type


def gps_start_to_params(gps_time_s: float) -> dict[str, int]:
    """A GPS start time (s since 1980-01-06) as ``{SHOW_START_S, SHOW_START_MS}``, rounded to 1 ms."""
    total_ms = round(gps_time_s * 1000)
    if total_ms < 1000 or total_ms // 1000 > 0x7FFFFFFF:
        raise ValueError(f"GPS start time {gps_time_s!r} s is outside 1 s .. 2**31 s")
    seconds, millis = divmod(total_ms, 1000)
    return {SHOW_START_S: seconds, SHOW_START_MS: millis}


def params_to_gps_start(start_s: int, start_ms: int) -> float:
    """The GPS start time in seconds from ``SHOW_START_S`` and ``SHOW_START_MS``; ValueError if invalid."""
    if start_s <= 0 or not 0 <= start_ms <= 999:
        raise ValueError(f"invalid start time parameters SHOW_START_S={start_s} SHOW_START_MS={start_ms}")
    return start_s + start_ms / 1000.0


def ramp_to_params(ramp: RateRamp | None) -> dict[str, float]:
    """A show clock's last ramp (None: none yet) as the SHOW_CLK_* values (float32, as the drone holds them)."""
    if ramp is None:
        return {name: SHOW_PARAMS[name].default for name in SHOW_CLOCK_PARAMS}
    values = (ramp.start_s, ramp.show_time_s, ramp.from_rate, ramp.to_rate)
    return {name: float(struct.unpack("<f", struct.pack("<f", v))[0]) for name, v in zip(SHOW_CLOCK_PARAMS, values)}


def params_to_ramp(values: dict[str, float]) -> RateRamp | None:
    """The ramp the SHOW_CLK_* ``values`` describe; None when the clock has none; ValueError if invalid."""
    at_s, tau_s, from_rate, to_rate = (float(values[name]) for name in SHOW_CLOCK_PARAMS)
    if at_s == -1.0:
        return None
    if not (at_s >= 0 and tau_s >= 0 and 0 <= from_rate <= 1 and to_rate in (0.0, 1.0)):
        raise ValueError(f"invalid show clock parameters {SHOW_CLK_AT}={at_s} {SHOW_CLK_TAU}={tau_s} "
                         f"{SHOW_CLK_FROM}={from_rate} {SHOW_CLK_TO}={to_rate}")
    return RateRamp(at_s, tau_s, from_rate, to_rate)
