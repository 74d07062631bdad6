"""The ground station's picture of the fleet: one record per drone, keyed by its identity."""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field
from typing import NamedTuple

CLOCK_SAMPLES = 5
"""SYSTEM_TIME samples kept per drone to estimate its clock offset."""


class DroneId(NamedTuple):
    """A drone's identity: its network endpoint together with its MAVLink system id.

    A MAVLink network holds at most 255 system ids, so the endpoint is part of the name;
    this is what lets a show exceed 255 drones.
    """

    host: str
    port: int
    sysid: int

    def __str__(self) -> str:
        return f"{self.host}:{self.port}/{self.sysid}"


@dataclass(slots=True)
class DroneState:
    """The latest telemetry of one drone. Times are station monotonic seconds unless named otherwise."""

    drone_id: DroneId
    last_seen_s: float = 0.0
    base_mode: int = 0
    armed: bool = False
    stage: int = 0
    lat_deg: float = float("nan")
    lon_deg: float = float("nan")
    alt_m: float = float("nan")
    position_received_s: float = 0.0
    """Station monotonic time at which the last GLOBAL_POSITION_INT (``lat_deg``…) arrived."""
    fix_type: int = 0
    satellites: int = 0
    h_acc_m: float = float("inf")
    battery_pct: float = float("nan")
    battery_v: float = float("nan")
    boot_ms: int = 0
    time_unix_us: int = 0
    """Last SYSTEM_TIME.time_unix_usec (the drone's GNSS-derived clock), 0 when it has none."""
    time_received_s: float = 0.0
    """Station monotonic time at which ``time_unix_us`` arrived."""
    clock_offsets_s: deque[float] = field(default_factory=lambda: deque(maxlen=CLOCK_SAMPLES))
    """The last SYSTEM_TIME offsets (drone UNIX time − station monotonic time at reception)."""
    params: dict[str, float | int] = field(default_factory=dict)
    """Last PARAM_VALUE per name, decoded to the parameter's type."""

    @property
    def show_crc(self) -> int:
        return int(self.params.get("SHOW_CRC", 0)) & 0xFFFFFFFF

    @property
    def gnss_clock_offset_s(self) -> float | None:
        """The drone's UNIX time minus station monotonic time, or None without GNSS time.

        The largest of the last few samples: delivery and station delays only ever make a sample
        arrive late (smaller), so the largest is the closest to the true offset (NTP's filter).
        """
        return max(self.clock_offsets_s) if self.clock_offsets_s else None

    @property
    def start_actual_gps_s(self) -> float | None:
        """The GPS time (s) at which the drone actually started its show, from SHOW_T0_S/MS, or None."""
        seconds = int(self.params.get("SHOW_T0_S", 0))
        if seconds <= 0:
            return None
        return seconds + int(self.params.get("SHOW_T0_MS", 0)) * 1e-3

    def link_age_s(self, now_s: float) -> float:
        return now_s - self.last_seen_s


class FleetState(dict[DroneId, DroneState]):
    """Every known drone's record, keyed by :class:`DroneId`."""

    def record(self, drone_id: DroneId) -> DroneState:
        """The record of ``drone_id``, created on first use."""
        state = self.get(drone_id)
        if state is None:
            state = self[drone_id] = DroneState(drone_id)
        return state
