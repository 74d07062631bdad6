"""The telemetry a stock autopilot streams, built from a ``sitl.stock.endpoint.StockVehicle``.

GPS_RAW_INT, GLOBAL_POSITION_INT, LOCAL_POSITION_NED, BATTERY_STATUS and SYSTEM_TIME are the
drone side's own builders (``fleet.drone.telemetry``, reading the vehicle's ``autopilot``): both
autopilots send them with the same fields. HEARTBEAT comes from the autopilot model (its type, modes and states).
"""

from __future__ import annotations

import math
from collections.abc import Callable

from fleet.drone import telemetry as common
from fleet.drone.autopilot import FixType
from fleet.mavlink.codec import MAVLinkMessage, mavlink2
from sitl.stock.setpoint import enu_to_ned

GRAVITY_MPS2 = 9.81
SENSORS = (
    mavlink2.MAV_SYS_STATUS_SENSOR_3D_GYRO
    | mavlink2.MAV_SYS_STATUS_SENSOR_3D_ACCEL
    | mavlink2.MAV_SYS_STATUS_SENSOR_3D_MAG
    | mavlink2.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
    | mavlink2.MAV_SYS_STATUS_SENSOR_GPS
    | mavlink2.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
    | mavlink2.MAV_SYS_STATUS_SENSOR_BATTERY
)


def sys_status(v) -> MAVLinkMessage:
    """Sensors present, enabled and healthy (GPS only with a 3D fix or better, motors unless failed),
    and the pre-arm bit that MAVSDK's ``health.is_armable`` reads."""
    healthy = SENSORS
    if v.fix_type < FixType.FIX_3D:
        healthy &= ~mavlink2.MAV_SYS_STATUS_SENSOR_GPS
    if v.motor_failed:
        healthy &= ~mavlink2.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
    present = SENSORS | mavlink2.MAV_SYS_STATUS_PREARM_CHECK
    if v.arming_refusal() is None:
        healthy |= mavlink2.MAV_SYS_STATUS_PREARM_CHECK
    return mavlink2.MAVLink_sys_status_message(
        present, present, healthy, 250, round(common.battery_voltage_v(v.battery_pct) * 1000),
        round(v.autopilot.current_a * 100), int(v.battery_pct), 0, min(v.rejected, common.UINT16_MAX), 0, 0, 0, 0,
    )  # fmt: skip


def extended_sys_state(v) -> MAVLinkMessage:
    return mavlink2.MAVLink_extended_sys_state_message(mavlink2.MAV_VTOL_STATE_UNDEFINED, v.landed_state())


def home_position(v) -> MAVLinkMessage:
    lat, lon, alt = v.home_geodetic
    north, east, down = enu_to_ned(v.home).tolist()
    return mavlink2.MAVLink_home_position_message(
        round(lat * 1e7), round(lon * 1e7), round(alt * 1000), north, east, down, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0,
        round(v.world.clock.gps_to_unix(v.gps_time_s) * 1e6),
    )  # fmt: skip


def gps_global_origin(v) -> MAVLinkMessage:
    """The EKF origin: the fleet origin, around which LOCAL_POSITION_NED is measured."""
    lat, lon, alt = v.world.origin
    return mavlink2.MAVLink_gps_global_origin_message(
        round(lat * 1e7), round(lon * 1e7), round(alt * 1000), round(v.world.clock.gps_to_unix(v.gps_time_s) * 1e6)
    )


def attitude(v) -> MAVLinkMessage:
    """Roll and pitch that produce the acceleration the drone is commanded (its feed-forward), and the last yaw setpoint."""
    east, north, up = v.world.physics.setpoint_acc[v.index].tolist() if v.airborne else (0.0, 0.0, 0.0)
    thrust = GRAVITY_MPS2 + up
    roll = math.atan2(east, thrust)
    pitch = -math.atan2(north, thrust)
    return mavlink2.MAVLink_attitude_message(v.time_boot_ms, roll, pitch, v.yaw_rad, 0.0, 0.0, 0.0)


def heartbeat(v) -> MAVLinkMessage:
    return v.heartbeat()


def autopilot_version(v) -> MAVLinkMessage:
    uid = (v.port << 8) | v.system_id
    return mavlink2.MAVLink_autopilot_version_message(
        v.CAPABILITIES, v.FLIGHT_SW_VERSION, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, uid, [0] * 18
    )


BUILDERS: dict[int, Callable[[object], MAVLinkMessage]] = {
    mavlink2.MAVLINK_MSG_ID_HEARTBEAT: heartbeat,
    mavlink2.MAVLINK_MSG_ID_SYS_STATUS: sys_status,
    mavlink2.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: extended_sys_state,
    mavlink2.MAVLINK_MSG_ID_HOME_POSITION: home_position,
    mavlink2.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN: gps_global_origin,
    mavlink2.MAVLINK_MSG_ID_ATTITUDE: attitude,
    mavlink2.MAVLINK_MSG_ID_GPS_RAW_INT: common.gps_raw_int,
    mavlink2.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: common.global_position_int,
    mavlink2.MAVLINK_MSG_ID_LOCAL_POSITION_NED: common.local_position_ned,
    mavlink2.MAVLINK_MSG_ID_BATTERY_STATUS: common.battery_status,
    mavlink2.MAVLINK_MSG_ID_SYSTEM_TIME: common.system_time,
    mavlink2.MAVLINK_MSG_ID_AUTOPILOT_VERSION: autopilot_version,
}
STREAM_IDS: tuple[int, ...] = tuple(msg_id for msg_id in BUILDERS if msg_id != mavlink2.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
"""What is streamed; AUTOPILOT_VERSION is sent on request only."""
