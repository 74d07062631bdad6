"""Simulated drones that behave on MAVLink as stock PX4 or ArduPilot Copter do (``droneshow sitl --autopilot``).

``AUTOPILOTS`` maps the ``--autopilot`` choice to the vehicle class; ``stream_scheduler`` is the
telemetry schedule of a fleet of them, at the autopilot's default rates; ``setpoint_arrivals`` what
their truth record adds.
"""

from __future__ import annotations

import numpy as np

from fleet import gpstime
from fleet.drone.streams import StreamScheduler
from fleet.mavlink.codec import mavlink2
from sitl.stock.ardupilot import ArduCopterVehicle
from sitl.stock.endpoint import StockVehicle
from sitl.stock.px4 import Px4Vehicle
from sitl.stock.telemetry import STREAM_IDS

AUTOPILOTS: dict[str, type[StockVehicle]] = {"px4": Px4Vehicle, "ardupilot": ArduCopterVehicle}

M = mavlink2
DEFAULT_RATES_HZ: dict[int, float] = {
    M.MAVLINK_MSG_ID_HEARTBEAT: 1.0,
    M.MAVLINK_MSG_ID_SYS_STATUS: 1.0,
    M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 1.0,
    M.MAVLINK_MSG_ID_HOME_POSITION: 0.5,
    M.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN: 0.1,
    M.MAVLINK_MSG_ID_ATTITUDE: 10.0,
    M.MAVLINK_MSG_ID_GPS_RAW_INT: 1.0,
    M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 5.0,
    M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 5.0,
    M.MAVLINK_MSG_ID_BATTERY_STATUS: 0.5,
    M.MAVLINK_MSG_ID_SYSTEM_TIME: 1.0,
}
"""Default stream rates, near both autopilots' defaults on a ground-station link (PX4's "normal"
MAVLink mode, ArduPilot's SRx_ defaults); a peer changes them with SET_MESSAGE_INTERVAL."""


def setpoint_arrivals(vehicles: list[StockVehicle]) -> dict[str, np.ndarray]:
    """``setpoint_arrivals_gps_s``: (n, k) float64, each drone's SET_POSITION_TARGET_LOCAL_NED arrivals (true GPS s),
    NaN after its last; ``setpoint_repeats``: (n, k) bool, whether each repeated the one before it field for field,
    False after its last; the part of the truth record that measures setpoint spacing on the wire."""
    k = max((len(v.setpoint_arrivals_unix_s) for v in vehicles), default=0)
    arrivals = np.full((len(vehicles), k), np.nan)
    repeats = np.zeros((len(vehicles), k), dtype=bool)
    for row, repeats_row, vehicle in zip(arrivals, repeats, vehicles):
        row[: len(vehicle.setpoint_arrivals_unix_s)] = vehicle.setpoint_arrivals_unix_s
        repeats_row[: len(vehicle.setpoint_repeats)] = vehicle.setpoint_repeats
    return {"setpoint_arrivals_gps_s": gpstime.unix_to_gps(arrivals), "setpoint_repeats": repeats}


def stream_scheduler(n: int, now_s: float, rates_hz: dict[int, float] | None = None, seed: int = 0) -> StreamScheduler:
    """The telemetry schedule of n stock-autopilot drones; ``rates_hz`` overrides defaults by message id.
    A drone's streams fall due together (its slower streams with some of its faster ones), each drone at its own
    phase: what is due in one tick leaves in one datagram (``StockVehicle.send_stream``)."""
    scheduler = StreamScheduler(n, now_s, {**DEFAULT_RATES_HZ, **(rates_hz or {})}, seed=seed, stream_ids=STREAM_IDS)
    fastest_s = np.min(np.where(np.isfinite(scheduler.interval_s), scheduler.interval_s, np.inf), axis=1, keepdims=True)
    phase = np.random.default_rng(seed).random((n, 1))
    scheduler.next_due_s[:] = now_s + phase * np.where(np.isfinite(fastest_s), fastest_s, 1.0)
    return scheduler
