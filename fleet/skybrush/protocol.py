"""What a ground station and a drone running Skybrush's firmware (an ArduPilot Copter fork with a show
mode) say to each other, beyond stock ArduPilot: the show file's path, two user commands, the show
parameters, the show mode and the authorisation scopes; the show status (``fleet.skybrush.status``) as a DATA16 message, and
droneshow's stage of such a drone. See docs/skybrush.md.

Parameters travel as ArduPilot sends them: the value cast to float32 (``PARAM_ENCODE_C_CAST``), so an
integer above 2**24 loses its low bits (a latitude in 1e-7 degrees keeps a multiple of 32 near 47°).
"""

from __future__ import annotations

import math
import struct
from enum import IntEnum

from fleet.mavlink.codec import MAVLinkMessage, mavlink2
from fleet.skybrush.status import STATUS_TYPE, ShowStatus, Stage, decode, encode
from fleet.stage import ShowStage

SHOW_FILE_PATH = "/collmot/show.skyb"
"""Where the firmware reads its show file; it does so on boot and on USER_1 ``reload``."""
SHOW_DIRECTORY = "/collmot"
DRONE_SHOW_MODE = 127
"""The Copter mode number (HEARTBEAT.custom_mode) of the firmware's show mode."""
GPS_WEEK_S = 604_800
AMSL_UNSET_MM = -32_768_000
"""USER_2's altitude when the show is flown relative to the takeoff spot, not above sea level."""
AMSL_VALID_MIN_MM = -10_000_000
"""An origin altitude below this (mm) means "none": the show's z is then above the drone's home."""


class SkybrushCommand(IntEnum):
    """The MAV_CMD numbers the firmware serves beyond stock ArduPilot (MAVLink's user range)."""

    USER_1 = 31010
    """param1 0: reload the show file; 1: clear the show (COMMAND_LONG or COMMAND_INT)."""
    USER_2 = 31011
    """param1 0: set the show origin and orientation at once, COMMAND_INT only: param4 orientation
    (degrees clockwise from north of the show's +X), x/y latitude/longitude (1e-7 degrees), z AMSL (mm)."""


RELOAD_SHOW = 0
CLEAR_SHOW = 1
SET_COORDINATE_SYSTEM = 0


class ShowParam:
    """The firmware's show parameters (group ``SHOW_``)."""

    START_TIME = "SHOW_START_TIME"
    """GPS time of week, whole seconds (-1: none). A value already past this week means next week's."""
    START_AUTH = "SHOW_START_AUTH"
    ORIGIN_LAT = "SHOW_ORIGIN_LAT"
    """1e-7 degrees (0: none)."""
    ORIGIN_LNG = "SHOW_ORIGIN_LNG"
    ORIGIN_AMSL = "SHOW_ORIGIN_AMSL"
    """mm above sea level (below -10 km: none)."""
    ORIENTATION = "SHOW_ORIENTATION"
    """Degrees clockwise from north of the show's +X (-1: none)."""
    MODE_BOOT = "SHOW_MODE_BOOT"
    """Bit 0: enter the show mode at boot; bit 1: enter it when authorised."""


def c_cast(value: float) -> float:
    """``value`` as it survives ArduPilot's float32 parameter field (what a readback returns)."""
    return struct.unpack("<f", struct.pack("<f", value))[0]


def time_of_week_s(gps_s: float) -> int:
    """A GPS time (s since 1980-01-06) as the whole-second time of week SHOW_START_TIME carries."""
    return int(math.floor(gps_s)) % GPS_WEEK_S


def next_start_from_week(start_tow_s: int, now_gps_s: float) -> float:
    """The GPS time (s) at which a drone whose GNSS reads ``now_gps_s`` starts for ``start_tow_s``:
    in this week if still ahead, else in the next (the firmware's reading)."""
    week_start = math.floor(now_gps_s / GPS_WEEK_S) * GPS_WEEK_S
    start = week_start + start_tow_s
    return float(start if start > now_gps_s else start + GPS_WEEK_S)


# -- the show status (fleet.skybrush.status) on the link, and droneshow's stage of a Skybrush drone ------

COPTER_LAND, COPTER_RTL, COPTER_LOITER, COPTER_BRAKE = 9, 6, 5, 17
"""The Copter modes an operator command puts a drone in (land, return, hold)."""
_SHOW_STAGES = {
    Stage.OFF: ShowStage.IDLE,
    Stage.INIT: ShowStage.IDLE,
    Stage.WAIT_FOR_START_TIME: ShowStage.WAITING,
    Stage.TAKEOFF: ShowStage.TAKEOFF,
    Stage.PERFORMING: ShowStage.SHOW,
    Stage.RTL: ShowStage.RTL,
    Stage.LOITER: ShowStage.HOLD,
    Stage.LANDING: ShowStage.LANDING,
    Stage.LANDED: ShowStage.LANDED,
    Stage.ERROR: ShowStage.ERROR,
    Stage.TESTING_LIGHTS: ShowStage.WAITING,
}


def status_of(message: MAVLinkMessage) -> ShowStatus | None:
    """The show status a received DATA16 carries, None for another kind of DATA16 (never raises)."""
    if message.type != STATUS_TYPE:
        return None
    return decode(message.type, bytes(message.data)[: min(message.len, 16)])


def data16(status: ShowStatus) -> MAVLinkMessage:
    """The DATA16 message that carries ``status``."""
    data = encode(status)
    return mavlink2.MAVLink_data16_message(STATUS_TYPE, len(data), list(data.ljust(16, b"\x00")))


def show_stage(custom_mode: int, armed: bool, status: ShowStatus | None) -> ShowStage:
    """droneshow's stage of a Skybrush-firmware drone: the show mode's own stage from ``status``, else
    what the Copter mode of its HEARTBEAT does (LAND and RTL end LANDED once disarmed)."""
    if custom_mode == DRONE_SHOW_MODE and status is not None:
        return _SHOW_STAGES.get(status.stage, ShowStage.ERROR)
    if custom_mode in (COPTER_LAND, COPTER_RTL):
        if not armed:
            return ShowStage.LANDED
        return ShowStage.LANDING if custom_mode == COPTER_LAND else ShowStage.RTL
    if not armed:
        return ShowStage.IDLE
    return ShowStage.SHOW if custom_mode == DRONE_SHOW_MODE else ShowStage.HOLD
