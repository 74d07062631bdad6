"""The show workflow, the same for a real and a simulated fleet.

discover → map drones to slots → upload → show parameters and GPS start time → preflight (go/no-go)
→ arm in takeoff order → monitor (operator commands at any moment) → landed and disarmed.

The start time is fleet GNSS time (the median of the drones' SYSTEM_TIME) plus the countdown:
the station's own clock never decides when the drones start.
"""

from __future__ import annotations

import asyncio
import logging
import time
from collections.abc import Awaitable, Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from fleet.mavlink import params as P
from fleet.mavlink.codec import mavlink2
from fleet.mavlink.commands import MavCmd
from fleet.mavlink.ftp import mavftp_crc32
from fleet.mavlink.link import MavlinkLink
from fleet.show_clock import ShowClock
from fleet.state import DroneId
from gcs.commands import CommandClient
from gcs.landing import FlownLanding, LandingOutcome, land_show
from gcs.landing_bundles import LandingBundles
from gcs.landing_files import StoredLandings
from gcs.mapping import SlotMapping, map_by_id, map_by_position
from gcs.monitor import DroneFault, MonitorLimits, MonitorSample, ShowMonitor, ToShowFrame
from gcs.params import ParamClient
from gcs.policy import ShowPolicy
from gcs.preflight import (
    RTK_FIXED,
    PreflightLimits,
    PreflightReport,
    SlotExpectation,
    fleet_clock_offset_s,
    run_preflight,
)
from gcs.operator_commands import OperatorCommands
from gcs.reboot_recovery import REARM_MARGIN_S, RebootRecovery
from gcs.show_outcome import ShowOutcome
from gcs.show_pause import RTK_RESUME_AFTER_S, ShowPause
from gcs.upload import SHOW_FILE_PATH, UploadPolicy, UploadResult, upload_fleet

if TYPE_CHECKING:
    from gcs.fleet_landing import FleetLanding

log = logging.getLogger("droneshow.workflow")

StartAgreement = Callable[[float], Awaitable[float]]
"""Several stations, one show: takes this station's proposed GPS start time (s) and returns the start
time that every station of the show sets on its drones."""

START_RESETS = 3
"""How many times a start time that ran out during preflight is set anew before it is a no-go."""


def telemetry_streams(position_rate_hz: float) -> list[tuple[int, float]]:
    """SET_MESSAGE_INTERVAL (message id, interval µs) pairs the workflow asks of every drone:
    positions at the monitoring rate, the unused LOCAL_POSITION_NED off (-1) to spare the link and CPU."""
    return [
        (mavlink2.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 1e6 / position_rate_hz),
        (mavlink2.MAVLINK_MSG_ID_LOCAL_POSITION_NED, -1.0),
    ]


@dataclass
class ShowAssets:
    """What the workflow flies: the plan per slot, and the encoded show file of each slot.

    positions: (steps, n, 3) show-frame ENU metres every ``dt`` s, time 0 = GPS start time.
    takeoff: (n, 3) takeoff spots. files[i]: the show file of slot i.
    """

    name: str
    positions: np.ndarray
    dt: float
    takeoff: np.ndarray
    origin: tuple[float, float, float]
    heading_deg: float
    policy: ShowPolicy
    files: list[bytes]
    landings: StoredLandings | None = None
    """The landings planned before the flight for the whole show (gcs.landing_files); None: planned when commanded."""

    @property
    def duration_s(self) -> float:
        return (self.positions.shape[0] - 1) * self.dt

    def takeoff_order(self) -> np.ndarray:
        """Slots in the order their planned motion begins."""
        moved = np.linalg.norm(self.positions - self.positions[:1], axis=2) > 0.05
        return np.argsort(np.where(moved.any(axis=0), np.argmax(moved, axis=0), moved.shape[0]), kind="stable")


@dataclass(frozen=True)
class WorkflowOptions:
    """Knobs of one run. ``configured`` maps drones to slots (fleet file); None maps by position."""

    expected_drones: int
    discover_timeout_s: float = 20.0
    configured: dict[DroneId, int] | None = None
    max_mapping_distance_m: float = 3.0
    exclude_failing: bool = False
    force: bool = False
    """Fly even on a no-go (rehearsal only: to measure what a faulty drone does)."""
    monitor_rate_hz: float = 5.0
    telemetry_rate_hz: float = 5.0
    telemetry_timeout_s: float = 15.0
    """How long discovery waits for positions, GNSS time and RTK fixed before mapping anyway."""
    landing_timeout_s: float = 60.0
    """After the planned end, how long the monitor waits for the drones to land on their own before landing them."""
    down_timeout_s: float = 60.0
    """After that landing command, how long the monitor keeps watching until every drone still heard is down."""
    preflight: PreflightLimits = PreflightLimits()
    upload: UploadPolicy = UploadPolicy()
    monitor: MonitorLimits = MonitorLimits()


@dataclass
class WorkflowResult:
    """What happened, for the report."""

    mapping: SlotMapping | None = None
    upload: UploadResult | None = None
    preflight: PreflightReport | None = None
    start_gps_s: float | None = None
    flying: list[DroneId] = field(default_factory=list)
    landed: list[DroneId] = field(default_factory=list)
    failures: dict[str, str] = field(default_factory=dict)
    alerts: list[str] = field(default_factory=list)
    pause_late_ms: dict[str, int] = field(default_factory=dict)
    """Per drone that applied a pause or continue after the instant the station named: how late (ms, the last time)."""
    rtk_fixed_fraction: float = 0.0
    rtk_not_fixed_s: dict[str, float] = field(default_factory=dict)
    """Per monitored drone, seconds of show time (from time 0) without RTK fixed, from the station's record."""
    last_known_m: dict[str, list[float]] = field(default_factory=dict)
    """Per drone that did not come down: its last reported position (show frame, m)."""
    faults: dict[str, DroneFault] = field(default_factory=dict)
    """Per drone that failed while monitored (LOST, or ERROR as it reported): its slot, how and when."""
    monitor_cpu_fraction: float = 0.0
    """Station process CPU seconds per wall second while monitoring (1.0 = one core)."""
    show_clock: ShowClock = field(default_factory=ShowClock)
    """Show time against elapsed time since the start, with the pauses and continues the station commanded."""
    landings: list[FlownLanding] = field(default_factory=list)
    """The planned landing's rounds as activated (gcs.landing): from its instant each flies its own plan."""
    aborted: bool = False
    go: bool = False

    def fail(self, who: object, reason: str) -> None:
        key = str(who)
        self.failures[key] = f"{self.failures[key]}; {reason}" if key in self.failures else reason


class ShowWorkflow(ShowPause, OperatorCommands, RebootRecovery, ShowOutcome, LandingBundles):
    """Runs one show over ``link``. ``operator`` delivers operator commands as text lines:
    ``abort``, ``hold``, ``continue``, ``land SLOT``, ``return``. ``to_show_frame`` converts WGS84 to the show frame;
    ``unix_to_gps`` converts UNIX seconds to GPS seconds. ``agree_start`` (several stations) turns this
    station's proposed start time into the one the whole show agreed on."""

    show_file_path = SHOW_FILE_PATH
    """Where the drones keep their show file."""
    plans_landing = True
    """``land`` of the whole show flies a planned landing (``gcs.landing``); drones that take no landing
    file (another firmware) are sent NAV_LAND instead."""

    def __init__(
        self,
        link: MavlinkLink,
        assets: ShowAssets,
        options: WorkflowOptions,
        to_show_frame: ToShowFrame,
        unix_to_gps: Callable[[float], float],
        operator: asyncio.Queue[str] | None = None,
        progress: Callable[[int], None] | None = None,
        agree_start: StartAgreement | None = None,
    ) -> None:
        self.link = link
        self.assets = assets
        self.options = options
        self.to_show_frame = to_show_frame
        self.unix_to_gps = unix_to_gps
        self.operator = operator if operator is not None else asyncio.Queue()
        self.progress = progress
        self.agree_start = agree_start
        self.commands = CommandClient(link)
        self.params = ParamClient(link)
        self.result = WorkflowResult()
        self.phase = "idle"
        self.start_set_s = 0.0
        """How long the last setting of the start time took (s): a new one leaves room for as much."""
        self.booted_at_upload_s: dict[DroneId, float] = {}
        """Each verified drone's boot instant (station monotonic s) when its upload was verified: a later
        change means it rebooted, losing its start time and authorisation."""
        self.bundled: set[DroneId] = set()
        """The drones holding their landing bundle, verified by CRC32 (gcs.landing_bundles): a stored landing sends them no file."""
        self.landing: LandingOutcome | None = None
        """The planned landing (gcs.landing), once commanded: the show does not continue after it."""
        self.landing_delay_s = 0.0
        """How much later than the planned end a planned landing (gcs.landing) ends: the landing timeout waits for it."""
        self.fleet_landing: FleetLanding | None = None
        """Several stations: the landing of the whole show that every station plans alike and flies its share of
        (gcs.fleet_landing); None: this station's landing is its own."""
        self._init_pause()
        self._show_monitor: ShowMonitor | None = None
        self.monitored: list[DroneId] = []
        """The drones the monitor watches (in :attr:`last_sample`'s order), once the show is flying."""
        self.last_sample: MonitorSample | None = None

    @property
    def show_monitor(self) -> ShowMonitor | None:
        """The monitor of the flying show (None before it flies)."""
        return self._show_monitor

    @property
    def show_clock(self) -> ShowClock:
        """The pauses and continues this station commanded, as every drone applies them (``fleet.show_clock``)."""
        return self.result.show_clock

    def say(self, text: str) -> None:
        log.info("[%s] %s", self.phase, text)

    def deviation_m(self) -> dict[DroneId, float]:
        """Metres off plan per monitored drone, from the monitor's last sample (empty before the show)."""
        sample = self.last_sample
        if sample is None:
            return {}
        return dict(zip(self.monitored, sample.deviation_m.tolist()))

    # -- steps -----------------------------------------------------------------------------------

    async def discover(self) -> SlotMapping:
        """Wait for the fleet, then map drones to slots (by configured id, or by nearest takeoff spot)."""
        self.phase = "discover"
        drones = await self.link.wait_for_drones(self.options.expected_drones, self.options.discover_timeout_s)
        self.say(f"{len(drones)} drones heard, {self.options.expected_drones} expected")
        await self.await_telemetry(drones, self.assets.policy.rtk_required or self.options.configured is None)
        n_slots = len(self.assets.files)
        if self.options.configured is not None:
            mapping = map_by_id(drones, self.options.configured, n_slots)
        else:
            mapping = map_by_position(
                drones, self.positions_of(drones), self.assets.takeoff, self.options.max_mapping_distance_m
            )
        for line in mapping.lines():
            self.say(line)
        for drone in mapping.leftover:
            self.result.fail(drone, "left over: no show slot")
        for slot in mapping.missing:
            self.result.fail(f"slot {slot}", "missing: no drone")
        self.result.mapping = mapping
        return mapping

    async def await_telemetry(self, drones: list[DroneId], need_rtk: bool) -> None:
        """Ask for positions at the monitoring rate; wait (bounded) for every drone's position and GNSS
        time, and for RTK fixed if ``need_rtk`` (the show requires it, or drones are mapped by takeoff
        position, which needs RTK accuracy on a 3 m grid)."""
        await self._request_streams(drones)
        deadline = time.monotonic() + self.options.telemetry_timeout_s
        while time.monotonic() < deadline:
            states = [self.link.fleet[d] for d in drones]
            if all(
                np.isfinite(s.lat_deg) and s.time_unix_us and (s.fix_type == RTK_FIXED or not need_rtk) for s in states
            ):
                return
            await asyncio.sleep(0.1)  # polling the fleet record, bounded by the deadline
        self.say(f"telemetry incomplete after {self.options.telemetry_timeout_s:.0f} s (mapping and preflight will say who)")

    async def _request_streams(self, drones: list[DroneId]) -> None:
        for msg_id, interval_us in telemetry_streams(self.options.telemetry_rate_hz):
            await self.commands.command_fleet(drones, MavCmd.SET_MESSAGE_INTERVAL, (msg_id, interval_us))

    def positions_of(self, drones: list[DroneId]) -> np.ndarray:
        """(n, 3) show-frame positions of ``drones`` from their last GLOBAL_POSITION_INT (NaN if none)."""
        states = [self.link.fleet[d] for d in drones]
        return self.to_show_frame(
            np.array([s.lat_deg for s in states]), np.array([s.lon_deg for s in states]), np.array([s.alt_m for s in states])
        )

    async def upload(self, mapping: SlotMapping) -> UploadResult:
        self.phase = "upload"
        files = {drone: self.assets.files[slot] for drone, slot in mapping.slots.items()}
        self.say(f"uploading {len(files)} show files ({sum(map(len, files.values()))} bytes)")
        result = await upload_fleet(self.link, files, self.options.upload, self.progress, self.show_file_path)
        for drone, reason in result.failures.items():
            self.result.fail(drone, reason)
        self.say(f"{len(result.verified)} verified by CRC32 in {result.elapsed_s:.2f} s, {len(result.failures)} failed")
        self.result.upload = result
        await self.upload_bundles(mapping, result.verified)
        self._note_boot_instants(result.verified)
        return result

    async def set_show_params(self, drones: list[DroneId]) -> list[DroneId]:
        """Origin, heading, RTK policy and authorisation on every drone, each read back; returns those that took all."""
        self.phase = "params"
        lat, lon, alt = self.assets.origin
        policy = self.assets.policy
        values = {
            P.SHOW_ORIG_LAT: round(lat * 1e7),
            P.SHOW_ORIG_LON: round(lon * 1e7),
            P.SHOW_ORIG_ALT: float(np.float32(alt)),
            P.SHOW_HEADING: float(np.float32(self.assets.heading_deg)),
            P.SHOW_RTK_REQ: int(policy.rtk_required),
            P.SHOW_RTK_LOSS: int(policy.rtk_loss == "hold"),
            P.SHOW_AUTH: 1,
        }
        outcome = await self.params.set_many_fleet(drones, values)
        for drone, reason in outcome.failures.items():
            self.result.fail(drone, reason)
        return [d for d in drones if d in set(outcome.ok)]

    def fleet_gps_now_s(self, drones: list[DroneId]) -> float:
        """Fleet GNSS time now: the drones' median SYSTEM_TIME carried forward by the station's monotonic clock."""
        offset_s = fleet_clock_offset_s([self.link.fleet[d] for d in drones])
        if offset_s is None:
            raise RuntimeError("no drone reports GNSS time (SYSTEM_TIME)")
        return self.unix_to_gps(time.monotonic() + offset_s)

    async def gnss_time_known(self, drones: list[DroneId]) -> bool:
        """Whether the fleet's GNSS time can be estimated; SYSTEM_TIME is asked for once (bounded retries) if not yet."""
        if fleet_clock_offset_s([self.link.fleet[d] for d in drones]) is None:
            await self.commands.command_fleet(drones, MavCmd.REQUEST_MESSAGE, (mavlink2.MAVLINK_MSG_ID_SYSTEM_TIME,))
        return fleet_clock_offset_s([self.link.fleet[d] for d in drones]) is not None

    async def set_start_time(self, drones: list[DroneId], lead_s: float = 0.0) -> float:
        """Set the GPS start time (fleet time now + countdown + ``lead_s``) on ``drones``, each read back."""
        self.phase = "start"
        began_s = time.monotonic()
        start_gps_s = self.start_resolution(self.fleet_gps_now_s(drones or list(self.link.fleet)) + self.assets.policy.countdown_s + lead_s)
        if self.agree_start is not None:
            start_gps_s = self.start_resolution(await self.agree_start(start_gps_s))
        outcome = await self.write_start_time(drones, start_gps_s)
        for drone, reason in outcome.failures.items():
            self.result.fail(drone, reason)
        self.say(f"GPS start time {start_gps_s:.3f} s set and read back on {len(outcome.ok)}/{len(drones)} drones")
        self.result.start_gps_s = start_gps_s
        self.start_set_s = time.monotonic() - began_s
        return start_gps_s

    @staticmethod
    def start_resolution(gps_s: float) -> float:
        """A start time as the drones hold it: 1 ms steps."""
        return round(gps_s, 3)

    async def write_start_time(self, drones: list[DroneId], start_gps_s: float):
        """Set ``start_gps_s`` on ``drones``, read back (a ``gcs.params.FleetParamResult``)."""
        return await self.params.set_start_time_fleet(drones, start_gps_s)

    async def preflight(self, mapping: SlotMapping) -> PreflightReport:
        """The go/no-go table, from fresh boot times (SYSTEM_TIME on request), show CRCs and start times."""
        self.phase = "preflight"
        drones = list(mapping.slots)
        # a fresh SYSTEM_TIME first (it follows the ack), so a reboot shows in the boot instant; the
        # parameter reads after it then also wait out a drone that is rebooting right now
        await self.commands.command_fleet(drones, MavCmd.REQUEST_MESSAGE, (mavlink2.MAVLINK_MSG_ID_SYSTEM_TIME,))
        for name in (P.SHOW_CRC, P.SHOW_START_S):
            await self.params.get_fleet(drones, name)  # fresh values into the fleet record
        expectations = [
            SlotExpectation(slot, self.assets.takeoff[slot], mavftp_crc32(data)) for slot, data in enumerate(self.assets.files)
        ]
        positions = dict(zip(drones, self.positions_of(drones)))
        report = run_preflight(
            mapping.slots, self.link.fleet, expectations, positions, time.monotonic(), self.options.preflight,
            self.assets.policy.rtk_required, self.booted_at_upload_s,
        )
        for line in report.lines():
            self.say(line)
        self.result.preflight = report
        return report

    def cleared_to_fly(self, report: PreflightReport) -> list[DroneId]:
        """The drones that fly: all on GO; on NO-GO the passing ones if exclusion is allowed and asked for."""
        if report.go or self.options.force:
            if not report.go:
                self.say("NO-GO overridden (--force): flying every mapped drone")
            return [row.drone for row in report.rows]
        if self.options.exclude_failing and self.assets.policy.allow_exclude:
            self.say(f"excluding {len(report.failing)} failing drones (the show allows it)")
            return [row.drone for row in report.rows if row.ok]
        reason = "the show does not allow excluding drones" if self.options.exclude_failing else "no --exclude-failing"
        self.say(f"NO-GO: not flying ({reason})")
        return []

    async def arm(self, drones: list[DroneId], mapping: SlotMapping) -> list[DroneId]:
        """Arm in takeoff order; returns the armed drones."""
        self.phase = "arm"
        rank = {int(slot): k for k, slot in enumerate(self.assets.takeoff_order())}
        ordered = sorted(drones, key=lambda d: rank[mapping.slots[d]])
        outcome = await self.commands.command_fleet(ordered, MavCmd.COMPONENT_ARM_DISARM, (1,))
        self.note_armed(outcome.accepted)
        for drone, reason in outcome.failures().items():
            self.result.fail(drone, reason)
        self.say(f"{len(outcome.accepted)}/{len(ordered)} armed in takeoff order")
        return [d for d in ordered if d in set(outcome.accepted)]

    async def monitor(self, drones: list[DroneId], mapping: SlotMapping, start_gps_s: float) -> None:
        """Watch the show until every flying drone is down and disarmed; serve operator commands meanwhile.

        A drone that reboots during the countdown is rechecked and armed again while there is time.
        At ``landing_timeout_s`` after the planned end the drones still up are sent NAV_LAND, and the
        monitor keeps watching (at most ``down_timeout_s`` more) until every drone still heard is down."""
        self.phase = "show"
        monitor = self._show_monitor = ShowMonitor(
            self.link.fleet, drones, np.array([mapping.slots[d] for d in drones]), self.assets.positions,
            self.assets.dt, self.to_show_frame, self.options.monitor, self.show_clock,
        )
        period_s = 1.0 / self.options.monitor_rate_hz
        deadline_gps_s = start_gps_s + self.assets.duration_s + self.options.landing_timeout_s
        landing_sent = False
        rearming: set[DroneId] = set()
        tasks: set[asyncio.Task] = set()
        last_line_s = -1e9
        cpu_start_s, wall_start_s = time.process_time(), time.monotonic()
        sample: MonitorSample | None = None
        self.monitored = list(drones)
        while True:
            now_gps_s = self.fleet_gps_now_s(drones)
            sample = self.last_sample = monitor.sample(now_gps_s - start_gps_s, time.monotonic())
            if time.monotonic() - last_line_s >= 5.0:
                self.say(sample.line())
                last_line_s = time.monotonic()
            settled = sample.done | sample.lost  # a LOST drone is not waited for, unless all are (the station's link)
            if settled.all() and not sample.lost.all() and (now_gps_s > start_gps_s or self.result.aborted):
                break
            if landing_sent and (settled.all() or now_gps_s > deadline_gps_s):
                break
            work = [self.operator_command(self.operator.get_nowait(), drones, mapping) for _ in range(self.operator.qsize())]
            timed_out = now_gps_s > deadline_gps_s + self.show_clock.delay_s() + self.landing_delay_s  # pauses, landings delay the end
            if timed_out and self.landing is None and self.plans_landing and self.show_clock.target_rate == 0.0:
                # still paused (e.g. RTK never came back): down from the formation on a planned landing
                self.say("landing timeout: the show is still paused: landing it on a planned landing")
                work.append(land_show(self, drones))
            elif timed_out and not landing_sent and (self.landing is None or self.landing.finished):
                up = [d for d, done, lost in zip(drones, sample.done, sample.lost) if not done and not lost]
                self.say(f"landing timeout: landing the {len(up)} drones still up and heard")
                await self.commands.command_fleet(up, MavCmd.NAV_LAND)
                landing_sent, deadline_gps_s = True, now_gps_s + self.options.down_timeout_s
                continue
            work += [self.apply_pause(drones, sample, resume, at_gps_ms) for resume, at_gps_ms in self._fleet_pauses]
            self._fleet_pauses.clear()
            if self._show_hold_due(sample):
                self.show_held = self.paused_on_rtk_loss = True
                work.append(self._hold_show(drones, sample, monitor))
            elif self._rtk_resume_due(sample):
                self.paused_on_rtk_loss = False
                monitor.alert(f"fleet: RTK fixed again on every drone for {RTK_RESUME_AFTER_S:.0f} s: continuing the show")
                work.append(self.pause_show(drones, sample, resume=True))
            if now_gps_s < start_gps_s - REARM_MARGIN_S and not self.result.aborted:
                rebooted = self._rebooted(drones) - rearming
                rearming |= rebooted
                work += [self._rearm(drone, mapping, start_gps_s) for drone in rebooted]
            for job in work:
                task = asyncio.create_task(job)
                tasks.add(task)
                task.add_done_callback(tasks.discard)
            await asyncio.sleep(period_s)
        for task in list(tasks):
            await asyncio.wait_for(task, timeout=30.0)
        wall_s = time.monotonic() - wall_start_s
        self.result.monitor_cpu_fraction = (time.process_time() - cpu_start_s) / wall_s if wall_s > 0 else 0.0
        self.phase = "end"
        self._report_outcome(drones, sample, monitor)

    # -- the whole show --------------------------------------------------------------------------

    async def run(self) -> WorkflowResult:
        """Every step in order; a no-go stops before arming."""
        mapping = await self.discover()
        if not mapping.slots:
            bad_signatures = self.link.rejected["bad_signature"]
            hint = f" ({bad_signatures} frames with a bad signature: do the drones hold this signing key?)" if bad_signatures else ""
            self.say(f"NO-GO: no drone to fly{hint}")
            return self.result
        upload = await self.upload(mapping)
        ready = await self.set_show_params(upload.verified)
        if not ready:
            self.say("NO-GO: no drone took its show file and show parameters")
            return self.result
        if not await self.gnss_time_known(ready):
            self.say("NO-GO: no drone reports GNSS time (SYSTEM_TIME), so there is no clock to start the show on")
            return self.result
        start_gps_s = await self.set_start_time(ready)
        report = await self.preflight(mapping)
        if report.rebooted:
            await self.recheck_rebooted(report.rebooted, mapping, start_gps_s)
            report = await self.preflight(mapping)
        for row in report.failing:
            self.result.fail(row.drone, "preflight: " + "; ".join(row.reasons))
        cleared = self.cleared_to_fly(report)
        self.result.go = report.go
        if not cleared:
            return self.result
        if self._abort_requested():
            self.say("ABORT by operator before arming: nothing flies")
            self.result.aborted = True
            return self.result
        margin_s = start_gps_s - self.fleet_gps_now_s(cleared)
        for _ in range(START_RESETS):
            if margin_s >= 1.0 or not cleared:
                break
            # preflight on a slow link can outlast the countdown: choose the start once more, now that the
            # fleet is cleared (set and read back on every cleared drone, as the first time), leaving room
            # for a setting as slow as the last one
            self.say(f"the countdown ran out during preflight ({margin_s:.1f} s left): setting a new start time")
            failed_before = set(self.result.failures)
            start_gps_s = await self.set_start_time(cleared, lead_s=2 * self.start_set_s)
            cleared = [d for d in cleared if d in failed_before or d not in self.result.failures]
            margin_s = start_gps_s - self.fleet_gps_now_s(cleared) if cleared else 0.0
        if margin_s < 1.0:
            self.say(f"NO-GO: the countdown ran out before arming ({margin_s:.1f} s left); raise policy.countdown_s")
            self.result.go = False
            return self.result
        armed = await self.arm(cleared, mapping)
        self.result.flying = armed
        if armed:
            await self.monitor(armed, mapping, start_gps_s)
        return self.result
