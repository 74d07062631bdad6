"""The ground station's picture of the fleet: one record per drone, keyed by its identity."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, NamedTuple

if TYPE_CHECKING:
    from fleet.skybrush.status import ShowStatus

from fleet.gnss_clock import GnssClockEstimate
from fleet.stage import ShowStage

LINK_LOST_S = 3.0
"""A drone silent this long is LOST: shown so instead of its last stage, and not waited for. A drone
streams about 10 messages a second, so at 30 % loss it is silent this long by chance with p < 1e-15;
the margin is for a starved station or simulator, whose event loop can stall for a second or two."""


def stage_name(stage: int) -> str:
    """The :class:`~fleet.stage.ShowStage` name of a reported stage (``STAGE<n>`` for an unknown one)."""
    try:
        return ShowStage(stage).name
    except ValueError:
        return f"STAGE{stage}"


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
    clock: GnssClockEstimate = field(default_factory=GnssClockEstimate)
    """The drone's GNSS clock against the station's, from its SYSTEM_TIMEs (``fleet.gnss_clock``)."""
    params: dict[str, float | int] = field(default_factory=dict)
    """Last PARAM_VALUE per name, decoded to the parameter's type."""
    custom_mode: int = 0
    """HEARTBEAT.custom_mode: the show stage of droneshow's firmware, the Copter mode of an ArduPilot."""
    show_status: ShowStatus | None = None
    """The last show status of a Skybrush-firmware drone (``fleet.skybrush.status``), None for others."""

    @property
    def show_crc(self) -> int:
        return int(self.params.get("SHOW_CRC", 0)) & 0xFFFFFFFF

    @property
    def gnss_clock_offset_s(self) -> float | None:
        """The drone's UNIX time minus station monotonic time, or None without GNSS time: the
        minimum-delay estimate over its recent SYSTEM_TIMEs, which link delays do not move."""
        return self.clock.offset_s

    @property
    def start_actual_gps_s(self) -> float | None:
        """The GPS time (s) at which the drone actually started its show, from SHOW_T0_S/MS, or None."""
        seconds = int(self.params.get("SHOW_T0_S", 0))
        if seconds <= 0:
            return None
        return seconds + int(self.params.get("SHOW_T0_MS", 0)) * 1e-3

    def link_age_s(self, now_s: float) -> float:
        return now_s - self.last_seen_s

    def lost(self, now_s: float, after_s: float = LINK_LOST_S) -> bool:
        """Whether nothing was heard from the drone for longer than ``after_s`` before ``now_s``."""
        return now_s - self.last_seen_s > after_s

    def status(self, now_s: float, lost_after_s: float = LINK_LOST_S) -> str:
        """What to show for the drone: ``LOST`` once it is lost, else its last reported stage's name."""
        return "LOST" if self.lost(now_s, lost_after_s) else stage_name(self.stage)


class FleetState(dict[DroneId, DroneState]):
    """Every known drone's record, keyed by :class:`DroneId`."""

    def record(self, drone_id: DroneId) -> DroneState:
        """The record of ``drone_id``, created on first use."""
        state = self.get(drone_id)
        if state is None:
            state = self[drone_id] = DroneState(drone_id)
        return state
