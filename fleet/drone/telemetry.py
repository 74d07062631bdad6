"""The telemetry messages a drone sends, built from the core's and the autopilot's state.

Each builder takes the endpoint (``fleet.drone.endpoint.DroneEndpoint``) and returns a pymavlink
message. Positions are the autopilot's GNSS estimates (``estimate`` local ENU metres, ``geodetic``
lat/lon/alt), velocities its velocity.
"""

from __future__ import annotations

import math
from collections.abc import Callable

from fleet import gpstime
from fleet.mavlink.codec import MAVLinkMessage, mavlink2
from fleet.stage import ShowStage

UINT16_MAX = 0xFFFF
CELLS = 4
CELL_FULL_V, CELL_EMPTY_V = 4.2, 3.5
CAPABILITIES = (
    mavlink2.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    | mavlink2.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
    | mavlink2.MAV_PROTOCOL_CAPABILITY_FTP
    | mavlink2.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
    | mavlink2.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
)
FLIGHT_SW_VERSION = (0 << 24) | (1 << 16) | (0 << 8) | 255  # 0.1.0 official
_SENSORS = (
    mavlink2.MAV_SYS_STATUS_SENSOR_3D_GYRO
    | mavlink2.MAV_SYS_STATUS_SENSOR_3D_ACCEL
    | mavlink2.MAV_SYS_STATUS_SENSOR_GPS
    | mavlink2.MAV_SYS_STATUS_SENSOR_BATTERY
)


def battery_voltage_v(remaining_pct: float) -> float:
    """Pack voltage of the simulated 4-cell LiPo at ``remaining_pct`` (linear model)."""
    return CELLS * (CELL_EMPTY_V + (CELL_FULL_V - CELL_EMPTY_V) * max(0.0, remaining_pct) / 100.0)


def heartbeat(v) -> MAVLinkMessage:
    base_mode = mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    if v.armed:
        base_mode |= mavlink2.MAV_MODE_FLAG_SAFETY_ARMED
    if v.stage == ShowStage.ERROR:
        status = mavlink2.MAV_STATE_CRITICAL
    elif v.airborne:
        status = mavlink2.MAV_STATE_ACTIVE
    else:
        status = mavlink2.MAV_STATE_STANDBY
    return mavlink2.MAVLink_heartbeat_message(
        mavlink2.MAV_TYPE_QUADROTOR, mavlink2.MAV_AUTOPILOT_GENERIC, base_mode, int(v.stage), status, 3
    )


def sys_status(v) -> MAVLinkMessage:
    return mavlink2.MAVLink_sys_status_message(
        _SENSORS, _SENSORS, _SENSORS, 100, round(battery_voltage_v(v.battery_pct) * 1000),
        round(v.autopilot.current_a * 100), int(v.battery_pct), 0, min(v.rejected, UINT16_MAX), 0, 0, 0, 0,
    )


def battery_status(v) -> MAVLinkMessage:
    voltages = [round(battery_voltage_v(v.battery_pct) * 1000)] + [UINT16_MAX] * 9
    return mavlink2.MAVLink_battery_status_message(
        0, mavlink2.MAV_BATTERY_FUNCTION_ALL, mavlink2.MAV_BATTERY_TYPE_LIPO, 0x7FFF, voltages,
        round(v.autopilot.current_a * 100), round(v.autopilot.consumed_mah), -1, int(v.battery_pct),
    )


def gps_raw_int(v) -> MAVLinkMessage:
    autopilot = v.autopilot
    fix = autopilot.fix_type
    h_acc, v_acc = autopilot.gnss_accuracy_m
    lat, lon, alt = autopilot.geodetic.tolist()
    ve, vn, _ = autopilot.velocity.tolist()
    ground_speed = math.hypot(ve, vn)
    cog = (math.degrees(math.atan2(ve, vn)) % 360.0) if ground_speed > 0.1 else 0.0
    return mavlink2.MAVLink_gps_raw_int_message(
        round(v.gps_time_s * 1e6) & 0xFFFFFFFFFFFFFFFF, int(fix), round(lat * 1e7), round(lon * 1e7), round(alt * 1000),
        max(1, round(h_acc * 100)), max(1, round(v_acc * 100)), round(ground_speed * 100), round(cog * 100),
        autopilot.satellites, round(alt * 1000), round(h_acc * 1000), round(v_acc * 1000), 20, 0, 0,
    )


def global_position_int(v) -> MAVLinkMessage:
    autopilot = v.autopilot
    lat, lon, alt = autopilot.geodetic.tolist()
    east, north, up = autopilot.estimate.tolist()
    ve, vn, vu = autopilot.velocity.tolist()
    relative_alt = up - autopilot.ground_z
    return mavlink2.MAVLink_global_position_int_message(
        v.time_boot_ms, round(lat * 1e7), round(lon * 1e7), round(alt * 1000), round(relative_alt * 1000),
        round(vn * 100), round(ve * 100), round(-vu * 100), UINT16_MAX,
    )


def local_position_ned(v) -> MAVLinkMessage:
    east, north, up = v.autopilot.estimate.tolist()
    ve, vn, vu = v.autopilot.velocity.tolist()
    return mavlink2.MAVLink_local_position_ned_message(
        v.time_boot_ms, north, east, -up, vn, ve, -vu
    )


def system_time(v) -> MAVLinkMessage:
    # the receiver's clock read as the message leaves, not at the last physics step (a starved simulator steps late)
    unix_s = gpstime.gps_to_unix(v.autopilot.gps_time_s())
    return mavlink2.MAVLink_system_time_message(round(unix_s * 1e6), v.time_boot_ms & 0xFFFFFFFF)


def autopilot_version(v) -> MAVLinkMessage:
    uid = (v.port << 8) | v.system_id
    return mavlink2.MAVLink_autopilot_version_message(
        CAPABILITIES, FLIGHT_SW_VERSION, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, uid, [0] * 18
    )


def statustext(text: str, severity: int = mavlink2.MAV_SEVERITY_WARNING) -> MAVLinkMessage:
    """A one-chunk STATUSTEXT; ``text`` is at most 50 characters."""
    return mavlink2.MAVLink_statustext_message(severity, text.encode("ascii", "replace")[:50], 0, 0)


BUILDERS: dict[int, Callable[[object], MAVLinkMessage]] = {
    mavlink2.MAVLINK_MSG_ID_HEARTBEAT: heartbeat,
    mavlink2.MAVLINK_MSG_ID_SYS_STATUS: sys_status,
    mavlink2.MAVLINK_MSG_ID_BATTERY_STATUS: battery_status,
    mavlink2.MAVLINK_MSG_ID_GPS_RAW_INT: gps_raw_int,
    mavlink2.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: global_position_int,
    mavlink2.MAVLINK_MSG_ID_LOCAL_POSITION_NED: local_position_ned,
    mavlink2.MAVLINK_MSG_ID_SYSTEM_TIME: system_time,
    mavlink2.MAVLINK_MSG_ID_AUTOPILOT_VERSION: autopilot_version,
}
