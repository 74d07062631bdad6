"""Simulated drones that run Skybrush's firmware (``droneshow sitl --firmware skybrush``): the stock
ArduPilot Copter model with the firmware's show mode, show file, commands, parameters and status.

``stream_scheduler`` is the telemetry schedule of a fleet of them, at the rates the firmware asks of
its ground link (status and position twice a second, GNSS and system status once); the stock streams
a show fleet's ground link does without (attitude, local position, landed state, home, EKF origin)
are off until a peer asks for them with SET_MESSAGE_INTERVAL, as a Skybrush fleet's SRx_ rates are set.
"""

from __future__ import annotations

from fleet.drone.streams import StreamScheduler
from fleet.mavlink.codec import mavlink2
from sitl.skybrush.vehicle import SkybrushVehicle
from sitl.stock import DEFAULT_RATES_HZ as STOCK_RATES_HZ
from sitl.stock.telemetry import STREAM_IDS as STOCK_STREAM_IDS

M = mavlink2
STREAM_IDS = STOCK_STREAM_IDS + (M.MAVLINK_MSG_ID_DATA16,)
DEFAULT_RATES_HZ = {
    **STOCK_RATES_HZ,
    M.MAVLINK_MSG_ID_DATA16: 2.0,
    M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 2.0,
    M.MAVLINK_MSG_ID_SYS_STATUS: 1.0,
    M.MAVLINK_MSG_ID_GPS_RAW_INT: 1.0,
    M.MAVLINK_MSG_ID_ATTITUDE: 0.0,
    M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 0.0,
    M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 0.0,
    M.MAVLINK_MSG_ID_HOME_POSITION: 0.0,
    M.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN: 0.0,
}


def stream_scheduler(n: int, now_s: float, rates_hz: dict[int, float] | None = None, seed: int = 0) -> StreamScheduler:
    """The telemetry schedule of n Skybrush-firmware drones; ``rates_hz`` overrides defaults by message id."""
    return StreamScheduler(n, now_s, {**DEFAULT_RATES_HZ, **(rates_hz or {})}, seed=seed, stream_ids=STREAM_IDS)


__all__ = ["SkybrushVehicle", "stream_scheduler"]
