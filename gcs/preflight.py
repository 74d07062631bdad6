"""Preflight: one row per drone with the reasons it is not ready, and the fleet's go/no-go."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from fleet.mavlink.codec import mavlink2
from fleet.state import LINK_LOST_S, DroneId, DroneState

RTK_FIXED = mavlink2.GPS_FIX_TYPE_RTK_FIXED
REBOOTED = "rebooted since the upload"
"""The reason that marks a rebooted drone: its show file, parameters and start time are to be checked and set again."""


@dataclass(frozen=True)
class PreflightLimits:
    """Thresholds of the preflight checks (SI units)."""

    link_timeout_s: float = LINK_LOST_S
    h_acc_max_m: float = 0.10
    battery_min_pct: float = 30.0
    takeoff_tolerance_m: float = 1.0
    clock_tolerance_s: float = 0.05
    """How far a drone's GNSS clock may sit from the fleet median; 200 ms is a clock fault. Each clock is
    the minimum-delay estimate over its last minute of SYSTEM_TIMEs (``fleet.gnss_clock``): at 30 % loss and
    60-160 ms latency healthy drones agree within about 10 ms (``python benchmarks/clock_check.py``)."""
    reboot_tolerance_s: float = 1.0
    """How far a drone's boot instant may move since the upload before it counts as a reboot (docs/contracts.md)."""


@dataclass(frozen=True)
class SlotExpectation:
    """What one show slot must look like: its takeoff spot (show-frame ENU, m) and show file CRC32."""

    slot: int
    takeoff_enu_m: np.ndarray
    show_crc: int


@dataclass
class PreflightRow:
    drone: DroneId
    slot: int
    reasons: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not self.reasons

    @property
    def rebooted(self) -> bool:
        return any(reason.startswith(REBOOTED) for reason in self.reasons)


@dataclass
class PreflightReport:
    rows: list[PreflightRow]
    missing_slots: list[int] = field(default_factory=list)

    @property
    def go(self) -> bool:
        return not self.missing_slots and all(row.ok for row in self.rows)

    @property
    def failing(self) -> list[PreflightRow]:
        return [row for row in self.rows if not row.ok]

    @property
    def rebooted(self) -> list[DroneId]:
        return [row.drone for row in self.rows if row.rebooted]

    def lines(self, all_rows_up_to: int = 30) -> list[str]:
        """A plain-text table: one line per drone (only the failing ones for a big fleet), then the verdict."""
        shown = self.rows if len(self.rows) <= all_rows_up_to else self.failing
        out = [f"  slot {row.slot:4d}  {row.drone}  {'OK' if row.ok else 'NO: ' + '; '.join(row.reasons)}" for row in shown]
        if len(shown) < len(self.rows):
            out.append(f"  ... and {len(self.rows) - len(shown)} more drones OK")
        out += [f"  slot {slot:4d}  missing: no drone mapped" for slot in self.missing_slots]
        out.append(f"preflight: {'GO' if self.go else 'NO-GO'} ({len(self.failing)} failing, {len(self.missing_slots)} missing)")
        return out


def fleet_clock_offset_s(states: list[DroneState]) -> float | None:
    """The median over drones of (GNSS UNIX time − station monotonic time); None if nobody has GNSS time."""
    offsets = [s.gnss_clock_offset_s for s in states if s.gnss_clock_offset_s is not None]
    return float(np.median(offsets)) if offsets else None


def boot_instant_s(state: DroneState) -> float | None:
    """Station monotonic time (s) at which the drone booted, from its least delayed recent SYSTEM_TIME
    (``fleet.gnss_clock``: a datagram delayed by a second is no reboot); None before any SYSTEM_TIME."""
    return state.clock.boot_instant_s


def check_drone(
    state: DroneState,
    expected: SlotExpectation,
    position_enu_m: np.ndarray,
    fleet_offset_s: float | None,
    now_s: float,
    limits: PreflightLimits,
    rtk_required: bool,
    booted_at_upload_s: float | None = None,
) -> list[str]:
    """Every reason ``state`` is not ready to fly ``expected``'s slot (empty when ready).
    ``booted_at_upload_s``: the drone's boot instant when its show file was verified (None: not checked)."""
    reasons = []
    booted_s = boot_instant_s(state)
    if booted_at_upload_s is not None and booted_s is not None:
        moved_s = booted_s - booted_at_upload_s
        if abs(moved_s) > limits.reboot_tolerance_s:
            reasons.append(f"{REBOOTED} (boot instant {moved_s:+.1f} s): show file, parameters and start time to set again")
    age_s = state.link_age_s(now_s)
    if age_s > limits.link_timeout_s:
        reasons.append(f"LOST: silent for {age_s:.1f} s")
    if rtk_required and state.fix_type != RTK_FIXED:
        reasons.append(f"no RTK fixed (fix type {state.fix_type})")
    if rtk_required and not state.h_acc_m <= limits.h_acc_max_m:
        reasons.append(f"h_acc {state.h_acc_m:.2f} m > {limits.h_acc_max_m:.2f} m")
    if not state.battery_pct >= limits.battery_min_pct:
        reasons.append(f"battery {state.battery_pct:.0f} % < {limits.battery_min_pct:.0f} %")
    off_m = float(np.hypot(*(position_enu_m[:2] - expected.takeoff_enu_m[:2])))
    if not off_m <= limits.takeoff_tolerance_m:
        reasons.append(f"{off_m:.2f} m from its takeoff spot" if math.isfinite(off_m) else "no position")
    offset = state.gnss_clock_offset_s
    if offset is None:
        reasons.append("no GNSS time")
    elif fleet_offset_s is not None and abs(offset - fleet_offset_s) > limits.clock_tolerance_s:
        reasons.append(f"clock fault: GNSS time {1000 * (offset - fleet_offset_s):+.0f} ms off the fleet")
    if state.show_crc != expected.show_crc:
        reasons.append(f"show CRC {state.show_crc:08x} != {expected.show_crc:08x}")
    if int(state.params.get("SHOW_START_S", 0)) <= 0:
        reasons.append("start time not set")
    if state.armed:
        reasons.append("already armed")
    return reasons


def run_preflight(
    mapping: dict[DroneId, int],
    states: dict[DroneId, DroneState],
    expectations: list[SlotExpectation],
    positions_enu_m: dict[DroneId, np.ndarray],
    now_s: float,
    limits: PreflightLimits = PreflightLimits(),
    rtk_required: bool = True,
    booted_at_upload_s: dict[DroneId, float] | None = None,
) -> PreflightReport:
    """The preflight table for the drones in ``mapping`` (drone → slot); unmapped slots are missing.
    ``booted_at_upload_s``: each drone's boot instant at the upload (station monotonic s), to detect reboots."""
    fleet_offset_s = fleet_clock_offset_s([states[d] for d in mapping])
    booted = booted_at_upload_s or {}
    rows = []
    for drone, slot in sorted(mapping.items(), key=lambda item: item[1]):
        reasons = check_drone(
            states[drone], expectations[slot], positions_enu_m[drone], fleet_offset_s, now_s, limits, rtk_required,
            booted.get(drone),
        )
        rows.append(PreflightRow(drone, slot, reasons))
    mapped = set(mapping.values())
    return PreflightReport(rows, [e.slot for e in expectations if e.slot not in mapped])
