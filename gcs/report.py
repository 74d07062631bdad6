"""The show report: figures measured from the flown ground truth against the plan (``gcs.flown``),
as JSON and text. ``start_spread_ms`` is the largest measured start shift minus the smallest.

The drones that failed in the show as the station saw them (LOST, or ERROR as they reported:
``gcs.monitor.DroneFault``) are reported each on its own, with its closest approach to any other
drone and when; the start spread, ``max_deviation_m`` and ``min_separation_m`` are among the other
(healthy) drones, so that a falling drone does not hide what the healthy ones did, nor they what it did.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from fleet.show_clock import ShowClock
from gcs.flown import (
    closest_approach,
    min_separation_m,
    plan_at,
    simulator_timing,
    start_shifts_s,
    truth_by_slot,
)
from gcs.landing import FlownLanding
from gcs.monitor import DroneFault
from gcs.workflow import ShowAssets, WorkflowResult


@dataclass
class FailedDrone:
    """One drone that failed in the show: how the station saw it fail (``kind`` LOST or ERROR, from
    ``at_s``), and from the ground truth its closest approach to any other drone from then on
    (``closest_m`` at ``closest_at_s``, to the drone of ``closest_to_slot``: falling, or lying where
    it fell) and its largest deviation from its plan. Times are seconds after the GPS start time."""

    slot: int
    kind: str
    at_s: float
    closest_m: float
    closest_at_s: float
    closest_to_slot: int
    max_deviation_m: float

    def line(self, who: str) -> str:
        return (f"slot {self.slot} ({who}) {self.kind} at {self.at_s:.1f} s: closest approach {self.closest_m:.2f} m "
                f"(slot {self.closest_to_slot}) at {self.closest_at_s:.1f} s, max deviation {self.max_deviation_m:.2f} m")


@dataclass
class ShowReport:
    """The figures of one flown show; ``failures`` is one line per drone that did not fly cleanly.
    ``start_spread_ms``, ``max_deviation_m`` and ``min_separation_m`` are among healthy drones, every
    one not in ``failed``."""

    show: str
    drones: int
    landed: int
    upload_s: float
    start_spread_ms: float
    max_deviation_m: float
    min_separation_m: float
    rtk_fixed_fraction: float
    failures: list[str] = field(default_factory=list)
    alerts: int = 0
    rtk_not_fixed_s: dict[str, float] = field(default_factory=dict)
    """Per drone, seconds of show time without RTK fixed (station record); the fleet total is their sum."""
    last_known_m: dict[str, list[float]] = field(default_factory=dict)
    """Per drone that did not come down: its last reported position (show frame, m)."""
    failed: dict[str, FailedDrone] = field(default_factory=dict)
    """Per drone that failed in the show (LOST or ERROR): when, its closest approach, its deviation."""
    extra: dict = field(default_factory=dict)

    @property
    def rtk_not_fixed_total_s(self) -> float:
        return round(sum(self.rtk_not_fixed_s.values()), 1)

    def to_json(self, path: Path) -> None:
        Path(path).write_text(json.dumps({**asdict(self), "rtk_not_fixed_total_s": self.rtk_not_fixed_total_s}, indent=2) + "\n")

    def summary(self) -> str:
        lines = [
            f"show {self.show}: {self.landed}/{self.drones} landed",
            f"  upload {self.upload_s:.2f} s, start spread {self.start_spread_ms:.1f} ms",
            f"  healthy drones: max deviation {self.max_deviation_m:.2f} m, min separation {self.min_separation_m:.2f} m",
            *(f"  failed: {entry.line(who)}" for who, entry in self.failed.items()),
            f"  RTK fixed {100 * self.rtk_fixed_fraction:.1f} % of samples, {self.alerts} alerts",
        ]
        without = {who: s for who, s in self.rtk_not_fixed_s.items() if s > 0}
        if without:
            worst = max(without, key=without.get)
            lines.append(f"  without RTK fixed: {self.rtk_not_fixed_total_s:.1f} drone-seconds over {len(without)} drones "
                         f"(most: {worst} {without[worst]:.1f} s)")
        if "sim_late_steps" in self.extra:
            lines.append(
                f"  simulator: {self.extra['sim_late_steps']} late steps, largest gap {self.extra['sim_max_step_gap_ms']:.0f} ms"
            )
        lines += [f"  failure: {line}" for line in self.failures]
        return "\n".join(lines)


def show_report(
    name: str,
    n_slots: int,
    planned: np.ndarray,
    dt: float,
    takeoff: np.ndarray,
    heading_deg: float,
    start_gps_s: float | None,
    flown_slots: list[int],
    landed: int,
    upload_s: float,
    rtk_fixed_fraction: float,
    failures: dict[str, str],
    alerts: int,
    truth: dict[str, np.ndarray],
    rtk_not_fixed_s: dict[str, float] | None = None,
    last_known_m: dict[str, list[float]] | None = None,
    show_clock: ShowClock | None = None,
    faults: dict[str, DroneFault] | None = None,
    landings: list[FlownLanding] | None = None,
) -> ShowReport:
    """The report of a rehearsal, with figures measured from the simulator's ground-truth ``truth``
    (``sitl.recorder`` npz: positions (k, n, 3) world ENU around the show origin, gps_time_s (k,)).

    planned: (steps, n_slots, 3) show frame; ``takeoff`` (n_slots, 3). ``flown_slots`` are the slots
    whose drones were armed. ``rtk_not_fixed_s`` and ``last_known_m`` come from the station's record
    (:class:`gcs.workflow.WorkflowResult`), as do ``show_clock`` (the flown positions are compared
    with the plan at the show time it gives, pauses included, not at the elapsed time) and ``faults``
    (the drones that failed in the show, by drone). From a planned landing's instant on, the drones that flew
    it (``landings``: its rounds) are compared with it, not with the show.
    """
    flown_by_slot = truth_by_slot(truth, takeoff, heading_deg)
    faults = faults or {}
    failed_slots = sorted(fault.slot for fault in faults.values())
    healthy = np.setdiff1d(np.arange(n_slots), failed_slots)
    figures = {"start_spread_ms": float("nan"), "max_deviation_m": float("nan")}
    slots = np.array(sorted(flown_slots), dtype=np.int64)
    elapsed_s = np.asarray(truth["gps_time_s"], dtype=np.float64) - (start_gps_s if start_gps_s is not None else np.nan)
    t_s = show_clock.show_time(elapsed_s) if show_clock is not None else elapsed_s
    if start_gps_s is not None and slots.size:
        # fitted before the first pause, where show time runs with elapsed time (a long pause, or a planned
        # landing, which stays paused, left most samples at one show time: a zero step between them)
        first_pause_s = show_clock.ramps[0].start_s if show_clock is not None and show_clock.ramps else np.inf
        unpaused = elapsed_s < first_pause_s
        shifts = start_shifts_s(planned[:, slots], dt, elapsed_s[unpaused], flown_by_slot[unpaused][:, slots])
        flown_healthy = np.isin(slots, healthy)
        if flown_healthy.any():
            figures["start_spread_ms"] = float(1000 * (shifts[flown_healthy].max() - shifts[flown_healthy].min()))
        figures["max_deviation_m"] = flown_deviation_m(planned, dt, t_s, elapsed_s, flown_by_slot, slots[flown_healthy],
                                                       landings or [])
        figures["start_shift_ms"] = {int(s): round(1000 * float(v), 2) for s, v in zip(slots, shifts)}
    failed = {}
    for who, fault in sorted(faults.items(), key=lambda item: item[1].slot):
        since = min(int(np.searchsorted(elapsed_s, fault.at_s)), len(elapsed_s) - 1)
        closest_m, at, other = closest_approach(flown_by_slot[since:], fault.slot)
        deviation_m = flown_deviation_m(planned, dt, t_s, elapsed_s, flown_by_slot, np.array([fault.slot]), landings or [])
        failed[who] = FailedDrone(fault.slot, fault.kind, fault.at_s, round(closest_m, 3),
                                  round(float(elapsed_s[since + at]), 2), other, round(deviation_m, 3))
    return ShowReport(
        show=name,
        drones=n_slots,
        landed=landed,
        upload_s=round(upload_s, 3),
        start_spread_ms=round(figures["start_spread_ms"], 2),
        max_deviation_m=round(figures["max_deviation_m"], 3),
        min_separation_m=round(min_separation_m(flown_by_slot[:, healthy]), 3),
        rtk_fixed_fraction=round(rtk_fixed_fraction, 4),
        failures=[f"{who}: {reason}" for who, reason in failures.items()],
        alerts=alerts,
        rtk_not_fixed_s=dict(rtk_not_fixed_s or {}),
        last_known_m=dict(last_known_m or {}),
        failed=failed,
        extra={"start_shift_ms": figures.get("start_shift_ms", {}), **simulator_timing(truth)},
    )


def flown_deviation_m(
    planned: np.ndarray, dt: float, t_s: np.ndarray, elapsed_s: np.ndarray, flown: np.ndarray, slots: np.ndarray,
    landings: list[FlownLanding],
) -> float:
    """The largest distance between a drone of ``slots`` and what it was to fly: ``planned`` (steps, n, 3) at show
    times ``t_s`` (T,) within the show, and from each of ``landings``' instants (elapsed s, ``elapsed_s`` (T,))
    its landing, until that ends. ``flown`` (T, n, 3), show frame, by slot."""
    k = slots.size
    target = plan_at(planned, dt, np.broadcast_to(t_s[:, None], (t_s.size, k)), slots[None, :])
    compared = np.broadcast_to(((t_s >= 0) & (t_s <= (planned.shape[0] - 1) * dt))[:, None], (t_s.size, k)).copy()
    for landing in landings:
        columns = np.flatnonzero(np.isin(slots, landing.slots))
        since = np.flatnonzero(elapsed_s >= landing.at_s)
        if not columns.size or not since.size:
            continue
        landing_t = np.broadcast_to((elapsed_s[since] - landing.at_s)[:, None], (since.size, columns.size))
        target[np.ix_(since, columns)] = plan_at(landing.positions, landing.dt, landing_t, slots[columns][None, :])
        compared[np.ix_(since, columns)] = landing_t <= (landing.positions.shape[0] - 1) * landing.dt
    distances = np.linalg.norm(flown[:, slots] - target, axis=2)
    return float(np.max(distances[compared], initial=0.0))


def rehearsal_report(assets: ShowAssets, result: WorkflowResult, truth: dict[str, np.ndarray]) -> ShowReport:
    """The report of ``result``, a workflow that flew ``assets`` on a simulated fleet, measured from the
    simulator's ground truth ``truth`` (:func:`show_report`)."""
    slots = result.mapping.slots if result.mapping else {}
    report = show_report(
        name=assets.name,
        n_slots=len(assets.files),
        planned=assets.positions,
        dt=assets.dt,
        takeoff=assets.takeoff,
        heading_deg=assets.heading_deg,
        start_gps_s=result.start_gps_s,
        flown_slots=[slots[d] for d in result.flying],
        landed=len(result.landed),
        upload_s=result.upload.elapsed_s if result.upload else float("nan"),
        rtk_fixed_fraction=result.rtk_fixed_fraction,
        failures=result.failures,
        alerts=len(result.alerts),
        truth=truth,
        rtk_not_fixed_s=result.rtk_not_fixed_s,
        last_known_m=result.last_known_m,
        show_clock=result.show_clock,
        faults=result.faults,
        landings=result.landings,
    )
    report.extra["monitor_cpu_fraction"] = round(result.monitor_cpu_fraction, 4)
    return report
