"""Live monitoring of a flying show: deviation from plan, flown separation, RTK, battery, link age.

:class:`ShowMonitor` turns the fleet record into one :class:`MonitorSample` per tick, vectorised
over drones, and raises an alert when a drone's condition changes (logged once, not every tick).
A drone that ``fleet.state.DroneState.lost`` judges silent is LOST: its last position and stage are not taken for
current (no deviation, no separation, no RTK hold from it), and the monitor keeps the first fault
of every drone (LOST, or ERROR as it reported) in :attr:`ShowMonitor.faults`.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import cKDTree

from fleet.mavlink.codec import mavlink2
from fleet.show_clock import ShowClock
from fleet.stage import ShowStage
from fleet.state import DroneId, FleetState, stage_name
from gcs.flown import plan_at

log = logging.getLogger("droneshow.monitor")

RTK_FIXED = mavlink2.GPS_FIX_TYPE_RTK_FIXED
DONE_STAGES = (ShowStage.LANDED, ShowStage.IDLE, ShowStage.ERROR)

ToShowFrame = Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray]
"""(lat_deg (n,), lon_deg (n,), alt_m (n,)) -> (n, 3) show-frame ENU metres."""


@dataclass(frozen=True)
class MonitorLimits:
    """When to alert (SI units)."""

    bubble_m: float = 2.0
    """Allowed distance from the planned position at the same show time."""
    separation_alert_m: float = 2.0
    link_timeout_s: float | None = None
    """A drone silent this long is LOST; None: as ``fleet.state.DroneState.lost`` judges it (sooner than
    ``LINK_LOST_S`` for a drone that falls silent while the others are heard)."""
    battery_alert_pct: float = 20.0
    max_position_age_s: float = 1.0
    """Positions older than this are aligned with the plan as if this old (a silent drone is a link alert)."""


@dataclass(frozen=True)
class DroneFault:
    """How a monitored drone failed, as the station saw it: ``kind`` is ``LOST`` (silent) or ``ERROR``
    (reported, e.g. a motor failure), from ``at_s`` seconds after the GPS start time (LOST: last heard)."""

    slot: int
    kind: str
    at_s: float


@dataclass
class MonitorSample:
    """The fleet at one instant, ``t_s`` seconds after the GPS start time (per-drone arrays follow
    ``ShowMonitor.drones``); ``show_time_s`` is where the show's clock is then (behind ``t_s`` after a pause).
    ``lost`` drones keep their last reported stage in ``stage``; their deviation is NaN (unknown)."""

    t_s: float
    stage: np.ndarray
    armed: np.ndarray
    deviation_m: np.ndarray
    min_separation_m: float
    rtk_fixed: np.ndarray
    battery_pct: np.ndarray
    link_age_s: np.ndarray
    lost: np.ndarray
    show_time_s: float = 0.0

    @property
    def done(self) -> np.ndarray:
        """Drones that are down and disarmed."""
        return np.isin(self.stage, DONE_STAGES) & ~self.armed

    def status_counts(self) -> dict[str, int]:
        """How many drones are in each stage, the LOST ones counted as ``LOST`` instead of their last stage."""
        counts = {stage_name(int(s)): int(c) for s, c in zip(*np.unique(self.stage[~self.lost], return_counts=True))}
        return counts | ({"LOST": int(self.lost.sum())} if self.lost.any() else {})

    def line(self) -> str:
        stages = ", ".join(f"{name}={count}" for name, count in self.status_counts().items())
        return (
            f"t={self.t_s:7.1f} s  {stages}  max dev {np.nanmax(self.deviation_m, initial=0):.2f} m  "
            f"min sep {self.min_separation_m:.2f} m  RTK {int(self.rtk_fixed.sum())}/{self.rtk_fixed.size}  "
            f"battery >= {np.nanmin(self.battery_pct, initial=100):.0f} %  link age <= {np.max(self.link_age_s, initial=0):.1f} s"
        )


@dataclass
class ShowMonitor:
    """Compares the fleet record with the plan. ``slots[i]`` is the show slot of ``drones[i]``.

    positions: (steps, n_slots, 3) planned show-frame ENU metres, ``dt`` seconds apart, compared at
    the show time ``clock`` gives (the station's copy of the pauses it commanded).
    """

    fleet: FleetState
    drones: list[DroneId]
    slots: np.ndarray
    positions: np.ndarray
    dt: float
    to_show_frame: ToShowFrame
    limits: MonitorLimits = MonitorLimits()
    clock: ShowClock = field(default_factory=ShowClock)
    alerts: list[str] = field(default_factory=list)
    rtk_samples: int = 0
    rtk_fixed_samples: int = 0
    rtk_not_fixed_s: np.ndarray = field(init=False)
    """(n,) seconds of show time (from time 0) each drone spent without RTK fixed, between samples."""
    faults: dict[DroneId, DroneFault] = field(default_factory=dict)
    """The first fault of each drone that failed while monitored (LOST: not once it is down and disarmed);
    a LOST drone heard again is taken off (the alerts keep its silence)."""
    _active: set[tuple[DroneId, str]] = field(default_factory=set)
    _last_t_s: float | None = None

    def __post_init__(self) -> None:
        self.rtk_not_fixed_s = np.zeros(len(self.drones))

    def sample(self, t_s: float, now_s: float) -> MonitorSample:
        """The fleet ``t_s`` seconds after the GPS start (station monotonic ``now_s``); raises alerts on changes."""
        states = [self.fleet[d] for d in self.drones]
        lat = np.fromiter((s.lat_deg for s in states), float, len(states))
        lon = np.fromiter((s.lon_deg for s in states), float, len(states))
        alt = np.fromiter((s.alt_m for s in states), float, len(states))
        actual = self.to_show_frame(lat, lon, alt)
        stage = np.fromiter((s.stage for s in states), np.int64, len(states))
        # Each position is as old as its last GLOBAL_POSITION_INT (hundreds of ms for a large fleet):
        # it is compared with the plan at the time it was measured, and moved along the plan to now
        # for the separation while the drone flies the show (paused or not), so that stale telemetry raises no alert.
        age_s = np.clip(now_s - np.fromiter((s.position_received_s for s in states), float, len(states)),
                        0.0, self.limits.max_position_age_s)
        show_time_s = float(self.clock.show_time(t_s))
        planned_then = plan_at(self.positions, self.dt, self.clock.show_time(t_s - age_s), self.slots)
        planned_now = plan_at(self.positions, self.dt, np.full(len(states), show_time_s), self.slots)
        following = np.isin(stage, (ShowStage.SHOW, ShowStage.HOLD))[:, None]
        estimated_now = actual + np.where(following, planned_now - planned_then, 0.0)
        link_age_s = np.fromiter((now_s - s.last_seen_s for s in states), float, len(states))
        lost = np.fromiter((s.lost(now_s, self.limits.link_timeout_s) for s in states), bool, len(states))
        estimated_now[lost] = np.nan  # where a silent drone is now is not known
        sample = MonitorSample(
            t_s=t_s,
            stage=stage,
            armed=np.fromiter((s.armed for s in states), bool, len(states)),
            deviation_m=np.where(lost, np.nan, np.linalg.norm(actual - planned_then, axis=1)),
            min_separation_m=_min_separation_m(estimated_now),
            rtk_fixed=np.fromiter((s.fix_type == RTK_FIXED for s in states), bool, len(states)),
            battery_pct=np.fromiter((s.battery_pct for s in states), float, len(states)),
            link_age_s=link_age_s,
            lost=lost,
            show_time_s=show_time_s,
        )
        self._note_faults(sample)
        self.rtk_samples += sample.rtk_fixed.size
        self.rtk_fixed_samples += int(sample.rtk_fixed.sum())
        if t_s >= 0 and self._last_t_s is not None:
            # the interval since the last sample counts against the state seen at its end
            self.rtk_not_fixed_s[~sample.rtk_fixed] += t_s - max(self._last_t_s, 0.0)
        self._last_t_s = t_s
        self._raise_alerts(sample, t_s >= 0)
        return sample

    def _note_faults(self, sample: MonitorSample) -> None:
        """Keep the first fault of each drone: ERROR (down or not), or LOST (since last heard) while not
        down and as long as it stays silent: a drone heard again flies on under the station's eyes."""
        failing = (sample.lost & ~sample.done) | (sample.stage == ShowStage.ERROR)
        for i in np.flatnonzero(failing):
            drone = self.drones[i]
            if drone not in self.faults:
                kind, at_s = ("LOST", sample.t_s - sample.link_age_s[i]) if sample.lost[i] else ("ERROR", sample.t_s)
                self.faults[drone] = DroneFault(int(self.slots[i]), kind, round(float(at_s), 2))
        for i in np.flatnonzero(~sample.lost):
            fault = self.faults.get(self.drones[i])
            if fault is not None and fault.kind == "LOST":
                del self.faults[self.drones[i]]

    def _raise_alerts(self, sample: MonitorSample, flying: bool) -> None:
        conditions = {
            "outside its bubble": flying & (sample.deviation_m > self.limits.bubble_m),
            "LOST (silent)": sample.lost,
            "battery low": sample.battery_pct < self.limits.battery_alert_pct,
            "RTK not fixed": ~sample.rtk_fixed,
            "in ERROR": sample.stage == ShowStage.ERROR,
        }
        for kind, mask in conditions.items():
            for i in np.flatnonzero(mask):
                key = (self.drones[i], kind)
                if key not in self._active:
                    self._active.add(key)
                    self.alert(f"drone {self.drones[i]} slot {self.slots[i]}: {kind} at show time {sample.t_s:.1f} s")
            cleared = {key for key in self._active if key[1] == kind} - {(self.drones[i], kind) for i in np.flatnonzero(mask)}
            self._active -= cleared
        key = (None, "separation")
        if sample.min_separation_m < self.limits.separation_alert_m:
            if key not in self._active:
                self._active.add(key)
                self.alert(f"fleet: min separation {sample.min_separation_m:.2f} m at show time {sample.t_s:.1f} s")
        else:
            self._active.discard(key)

    def alert(self, text: str) -> None:
        """Record and log one alert line."""
        self.alerts.append(text)
        log.warning("ALERT %s", text)

    @property
    def rtk_fixed_fraction(self) -> float:
        return self.rtk_fixed_samples / self.rtk_samples if self.rtk_samples else 0.0


def holding_on_rtk_loss(sample: MonitorSample) -> np.ndarray:
    """(n,) bool: drones that make the whole show pause under ``rtk_loss: hold``: flying the show (or
    paused) without RTK fixed. Such a drone flies on, and pauses on its own only if no pause comes.
    A LOST drone's last fix is not current, so it neither pauses the show nor keeps it paused."""
    return np.isin(sample.stage, (ShowStage.SHOW, ShowStage.HOLD)) & ~sample.rtk_fixed & ~sample.lost


def _min_separation_m(positions: np.ndarray) -> float:
    """The smallest distance between two drones with a known position; inf with fewer than two."""
    known = positions[np.all(np.isfinite(positions), axis=1)]
    if len(known) < 2:
        return float("inf")
    return float(cKDTree(known).query(known, k=2)[0][:, 1].min())
