"""The show status that Skybrush's firmware broadcasts: a MAVLink DATA16 message of type 0x5B.

The first 14 bytes of its ``data`` (the rest is padding, or an extension this decoder does not
read), little-endian:

| bytes | field |
|---|---|
| 4 | start time: bits 0-19 the GPS time of week in seconds, bits 20-29 its milliseconds; all ones = not set |
| 2 | the light's colour, RGB565 |
| 1 | flags: show file, start time, origin, orientation, geofence, authorised, GPS time bad, geofence breached (bit 7 to 0) |
| 1 | bits 0-3 the stage, bit 7 "misplaced before takeoff" |
| 1 | GNSS: bits 0-2 the fix type (MAVLink's GPS_FIX_TYPE, capped at 7), bits 3-7 the satellites |
| 1 | bits 2-3 the authorisation scope, bit 4 "high ESC error rate", bit 5 "far from the expected position" |
| 2 | seconds since the show's start (int16, negative before it) |
| 1 + 1 | RTCM messages lately received on the primary and secondary channels, plus one (0: no channel) |

A packet shorter than 14 bytes is zero-padded, as DATA16 carries its length separately.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from enum import IntEnum, IntFlag

STATUS_TYPE = 0x5B
"""DATA16.type of a show status packet."""
STATUS = struct.Struct("<IHBBBBhBB")
"""start time, RGB565 colour, flags, stage byte, GNSS byte, scope byte, elapsed s, RTCM counts + 1."""
START_TIME_UNSET = 0xFFFFFFFF


class Stage(IntEnum):
    """Where the firmware is in the show."""

    OFF = 0
    INIT = 1
    WAIT_FOR_START_TIME = 2
    TAKEOFF = 3
    PERFORMING = 4
    RTL = 5
    LOITER = 6
    LANDING = 7
    LANDED = 8
    ERROR = 9
    TESTING_LIGHTS = 10


class StatusFlag(IntFlag):
    """The first flag byte."""

    GEOFENCE_BREACHED = 1 << 0
    GPS_TIME_BAD = 1 << 1
    AUTHORIZED_TO_START = 1 << 2
    HAS_GEOFENCE = 1 << 3
    HAS_ORIENTATION = 1 << 4
    HAS_ORIGIN = 1 << 5
    HAS_START_TIME = 1 << 6
    HAS_SHOW_FILE = 1 << 7


class AuthorizationScope(IntEnum):
    """What the start authorisation covers."""

    NONE = 0
    LIVE = 1
    REHEARSAL = 2
    LIGHTS_ONLY = 3


class StatusError(ValueError):
    """A DATA16 packet that is not a show status (wrong type)."""


@dataclass(frozen=True)
class ShowStatus:
    """One drone's show status. ``start_time_tow_ms``: GPS time of week in ms, None if not set;
    ``stage``: a :class:`Stage`, or the raw number when the firmware sends one this code does not know."""

    start_time_tow_ms: int | None
    color: tuple[int, int, int]
    flags: StatusFlag
    stage: Stage | int
    gps_fix_type: int
    satellites: int
    authorization: AuthorizationScope
    elapsed_s: int
    rtcm_counts: tuple[int | None, int | None]
    misplaced_before_takeoff: bool = False
    high_esc_error_rate: bool = False
    far_from_expected_position: bool = False


def rgb565(value: int) -> tuple[int, int, int]:
    """8-bit r, g, b of an RGB565 colour (each channel's top bits repeated into the bottom ones)."""
    r, g, b = (value >> 11) & 0x1F, (value >> 5) & 0x3F, value & 0x1F
    return (r << 3) | (r >> 2), (g << 2) | (g >> 4), (b << 3) | (b >> 2)


def to_rgb565(color: tuple[int, int, int]) -> int:
    r, g, b = color
    return ((r >> 3) << 11) | ((g >> 2) << 5) | (b >> 3)


def decode(packet_type: int, data: bytes) -> ShowStatus:
    """The status in a DATA16 message's ``type`` and ``data`` (its first ``len`` bytes)."""
    if packet_type != STATUS_TYPE:
        raise StatusError(f"DATA16 type {packet_type:#04x} is not a show status ({STATUS_TYPE:#04x})")
    start, color, flags, stage_byte, gnss, scope_byte, elapsed, rtcm1, rtcm2 = STATUS.unpack(bytes(data[: STATUS.size]).ljust(STATUS.size, b"\0"))
    stage = stage_byte & 0x0F
    return ShowStatus(
        start_time_tow_ms=None if start == START_TIME_UNSET else (start & 0xFFFFF) * 1000 + ((start >> 20) & 0x3FF),
        color=rgb565(color),
        flags=StatusFlag(flags),
        stage=Stage(stage) if stage in Stage._value2member_map_ else stage,
        gps_fix_type=gnss & 0x07,
        satellites=gnss >> 3,
        authorization=AuthorizationScope((scope_byte >> 2) & 0x03),
        elapsed_s=elapsed,
        rtcm_counts=(rtcm1 - 1 if rtcm1 else None, rtcm2 - 1 if rtcm2 else None),
        misplaced_before_takeoff=bool(stage_byte & 0x80),
        high_esc_error_rate=bool(scope_byte & 0x10),
        far_from_expected_position=bool(scope_byte & 0x20),
    )


def encode(status: ShowStatus) -> bytes:
    """The 14 data bytes of ``status`` (what a simulated Skybrush drone sends)."""
    if status.start_time_tow_ms is None:
        start = START_TIME_UNSET
    else:
        seconds, ms = divmod(int(status.start_time_tow_ms), 1000)
        start = (ms << 20) | (seconds & 0xFFFFF)
    return STATUS.pack(
        start,
        to_rgb565(status.color),
        int(status.flags),
        (int(status.stage) & 0x0F) | (0x80 if status.misplaced_before_takeoff else 0),
        (min(status.gps_fix_type, 7) & 0x07) | (min(status.satellites, 31) << 3),
        (int(status.authorization) << 2) | (0x10 if status.high_esc_error_rate else 0) | (0x20 if status.far_from_expected_position else 0),
        int(status.elapsed_s),
        0 if status.rtcm_counts[0] is None else min(status.rtcm_counts[0] + 1, 255),
        0 if status.rtcm_counts[1] is None else min(status.rtcm_counts[1] + 1, 255),
    )
