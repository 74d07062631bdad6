"""The ground station's picture of the fleet: one record per drone, keyed by its identity."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, NamedTuple

if TYPE_CHECKING:
    from fleet.skybrush.status import ShowStatus

from fleet.gnss_clock import GnssClockEstimate
from fleet.stage import ShowStage

LINK_LOST_S = 3.0
"""A drone silent this long is LOST whatever else is known: shown so instead of its last stage, and not
waited for. The margin is for a starved station or simulator, whose event loop can stall for a second or two."""
LOST_AFTER_GAPS = 12.0
"""A drone is LOST sooner, after this many of its usual gaps between datagrams (``DroneState.gap_s``), while
the station hears the rest of the fleet steadily. A droneshow drone sends about 13 datagrams a second: at
30 % loss its mean gap is 0.11 s, 12 gaps are 1.3 s, about 17 datagrams all lost by chance (p = 0.3^17 < 1e-8
per datagram: < 0.002 false LOST in a 10-minute show of 20 drones)."""
LOST_AFTER_MIN_S = 1.2
"""The early LOST never comes sooner than this (a clean link's gaps are short; latency jitter is not)."""
DEAF_GAP_S = 0.5
"""The station heard nobody for this long: it was deaf (its event loop stalled, or its radio), and the
datagrams queued meanwhile are read one per loop turn, so silences that began before are not judged early."""
GAP_WEIGHT = 1.0 / 32.0
"""The weight of each new gap in a drone's running mean gap (about the last 30 datagrams)."""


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
class StationHearing:
    """When the station last heard any drone, and since when without a gap of ``DEAF_GAP_S``."""

    last_s: float = -float("inf")
    steady_since_s: float = float("inf")

    def heard(self, now_s: float) -> None:
        if now_s - self.last_s > DEAF_GAP_S:
            self.steady_since_s = now_s
        self.last_s = max(self.last_s, now_s)

    def steady(self, since_s: float, now_s: float) -> bool:
        """Whether the station has heard the fleet without a deaf gap from ``since_s`` up to ``now_s``."""
        return self.steady_since_s <= since_s and now_s - self.last_s <= DEAF_GAP_S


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
    gap_s: float = float("inf")
    """The running mean (s) of the gaps between the datagrams heard from the drone (inf before two)."""
    hearing: StationHearing = field(default_factory=StationHearing)
    """How steadily the station hears its fleet (shared by every record of a ``FleetState``)."""

    def heard(self, now_s: float) -> None:
        """A datagram from the drone arrived at ``now_s`` (several messages of one datagram share it)."""
        gap_s = now_s - self.last_seen_s
        if self.last_seen_s and gap_s > 0.0:
            self.gap_s = gap_s if self.gap_s == float("inf") else self.gap_s + GAP_WEIGHT * (gap_s - self.gap_s)
        self.last_seen_s = now_s
        self.hearing.heard(now_s)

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

    @property
    def early_lost_after_s(self) -> float:
        """The silence (s) after which the drone is LOST while the station hears the others steadily:
        ``LOST_AFTER_GAPS`` of its usual gaps, within ``LOST_AFTER_MIN_S`` .. ``LINK_LOST_S``."""
        return min(LINK_LOST_S, max(LOST_AFTER_MIN_S, LOST_AFTER_GAPS * self.gap_s))

    def lost(self, now_s: float, after_s: float | None = None) -> bool:
        """Whether nothing was heard from the drone for longer than ``after_s`` before ``now_s``; without
        ``after_s``: for longer than ``LINK_LOST_S``, or than ``early_lost_after_s`` while the station has
        heard the fleet steadily (no gap of ``DEAF_GAP_S``) since the drone's last datagram."""
        silent_s = now_s - self.last_seen_s
        if after_s is not None:
            return silent_s > after_s
        if silent_s > LINK_LOST_S:
            return True
        return silent_s > self.early_lost_after_s and self.hearing.steady(self.last_seen_s, now_s)

    def status(self, now_s: float, lost_after_s: float | None = None) -> str:
        """What to show for the drone: ``LOST`` once it is lost, else its last reported stage's name."""
        return "LOST" if self.lost(now_s, lost_after_s) else stage_name(self.stage)


class FleetState(dict[DroneId, DroneState]):
    """Every known drone's record, keyed by :class:`DroneId`; the records share one ``StationHearing``."""

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.hearing = StationHearing()

    def record(self, drone_id: DroneId) -> DroneState:
        """The record of ``drone_id``, created on first use."""
        state = self.get(drone_id)
        if state is None:
            state = self[drone_id] = DroneState(drone_id, hearing=self.hearing)
        return state
