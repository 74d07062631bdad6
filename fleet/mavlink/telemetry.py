"""Decode telemetry messages into the fleet record (:mod:`fleet.state`).

One small function per message type, looked up by type name: the link calls
:meth:`TelemetryDecoder.update` for every received message, so each update is a dict lookup and
a few attribute stores (500 drones at 5 Hz must cost well under a third of a core).
"""

from __future__ import annotations

from collections.abc import Callable

from fleet.mavlink.codec import MAVLinkMessage, mavlink2
from fleet.mavlink.params import decode_param
from fleet.skybrush.protocol import show_stage, status_of
from fleet.state import DroneId, DroneState, FleetState

_ARMED = mavlink2.MAV_MODE_FLAG_SAFETY_ARMED
_ARDUPILOT = mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA
_UINT16_UNKNOWN = 0xFFFF
_UINT32_UNKNOWN = 0xFFFFFFFF


def _heartbeat(state: DroneState, m: MAVLinkMessage) -> None:
    state.base_mode = m.base_mode
    state.armed = bool(m.base_mode & _ARMED)
    state.custom_mode = m.custom_mode
    # an ArduPilot's custom_mode is a Copter mode (the Skybrush firmware's show mode among them), not a show stage
    state.stage = show_stage(m.custom_mode, state.armed, state.show_status) if m.autopilot == _ARDUPILOT else m.custom_mode


def _data16(state: DroneState, m: MAVLinkMessage) -> None:
    status = status_of(m)
    if status is not None:
        state.show_status = status
        state.stage = show_stage(state.custom_mode, state.armed, status)


def _sys_status(state: DroneState, m: MAVLinkMessage) -> None:
    if m.battery_remaining >= 0:
        state.battery_pct = float(m.battery_remaining)
    if m.voltage_battery != _UINT16_UNKNOWN:
        state.battery_v = m.voltage_battery * 1e-3


def _battery_status(state: DroneState, m: MAVLinkMessage) -> None:
    if m.battery_remaining >= 0:
        state.battery_pct = float(m.battery_remaining)
    if m.voltages[0] != _UINT16_UNKNOWN:
        state.battery_v = m.voltages[0] * 1e-3


def _gps_raw_int(state: DroneState, m: MAVLinkMessage) -> None:
    state.fix_type = m.fix_type
    state.satellites = m.satellites_visible
    h_acc_mm = getattr(m, "h_acc", 0)
    state.h_acc_m = h_acc_mm * 1e-3 if 0 < h_acc_mm < _UINT32_UNKNOWN else float("inf")


def _global_position_int(state: DroneState, m: MAVLinkMessage) -> None:
    state.lat_deg = m.lat * 1e-7
    state.lon_deg = m.lon * 1e-7
    state.alt_m = m.alt * 1e-3


def _param_value(state: DroneState, m: MAVLinkMessage) -> None:
    name, value, _ = decode_param(m)
    state.params[name] = value


_UPDATERS: dict[str, Callable[[DroneState, MAVLinkMessage], None]] = {
    "HEARTBEAT": _heartbeat,
    "SYS_STATUS": _sys_status,
    "BATTERY_STATUS": _battery_status,
    "GPS_RAW_INT": _gps_raw_int,
    "GLOBAL_POSITION_INT": _global_position_int,
    "PARAM_VALUE": _param_value,
    "DATA16": _data16,
}


class TelemetryDecoder:
    """Applies received messages to a :class:`~fleet.state.FleetState`."""

    def __init__(self, fleet: FleetState) -> None:
        self.fleet = fleet

    def update(self, drone_id: DroneId, mtype: str, message: MAVLinkMessage, now_s: float) -> None:
        """Record that ``drone_id`` was heard at ``now_s`` (monotonic) and apply ``message`` of type ``mtype``."""
        state = self.fleet[drone_id]
        state.heard(now_s)
        if mtype == "SYSTEM_TIME":
            state.boot_ms = message.time_boot_ms
            state.time_unix_us = message.time_unix_usec
            state.time_received_s = now_s
            state.clock.add(message.time_unix_usec * 1e-6, message.time_boot_ms * 1e-3, now_s)
            return
        if mtype == "GLOBAL_POSITION_INT":
            state.position_received_s = now_s
        updater = _UPDATERS.get(mtype)
        if updater is not None:
            updater(state, message)
