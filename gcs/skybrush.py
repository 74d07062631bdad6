"""The show workflow on a fleet that runs Skybrush's firmware (``firmware: skybrush`` in the fleet file).

The steps are droneshow's (``gcs.workflow``); where the firmware speaks otherwise, this says it its way:

- upload: the drone's ``.skyb`` to ``/collmot/show.skyb`` over MAVFTP, its CRC32 read back (CalcFileCRC32);
- show parameters: the authorisation revoked first (a drone never starts on a leftover one); origin and
  orientation in one MAV_CMD_USER_2 COMMAND_INT, or, where the firmware answers UNSUPPORTED, the
  SHOW_ORIGIN_LAT/LNG and SHOW_ORIENTATION parameters; then MAV_CMD_USER_1 ``reload`` (FAILED: the
  drone refused the file);
- start time: SHOW_START_TIME, GPS time of week in whole seconds: the start is rounded up to a whole
  GPS second, so every drone and the station agree on it exactly;
- preflight: droneshow's checks, with the show file's CRC read back over MAVFTP and the start time, show,
  origin, orientation, GNSS-time and placement flags from the drone's DATA16 status;
- "arm": SHOW_START_AUTH = 1 on the cleared drones, read back: each then starts its motors 8 s
  before its takeoff and flies the show by itself;
- operator: ``abort`` revokes the authorisation on every drone and lands (or holds) those in the air;
  ``hold`` is LOITER; the firmware cannot pause the show's time, so there is no ``continue``, and
  ``rtk_loss: hold`` becomes an alert.

Parameters travel as ArduPilot encodes them (float32 values, ``fleet.skybrush.protocol.c_cast``).
"""

from __future__ import annotations

import asyncio
import dataclasses
import math
import time
from collections.abc import Iterable

import numpy as np

from fleet.mavlink.codec import AUTOPILOT_COMPONENT_ID, MAVLinkMessage, mavlink2
from fleet.mavlink.commands import MavCmd, MavResult, command_int
from fleet.mavlink.ftp import FtpError, mavftp_crc32
from fleet.mavlink.params import param_id_bytes
from fleet.skybrush.protocol import (
    RELOAD_SHOW,
    SET_COORDINATE_SYSTEM,
    SHOW_FILE_PATH,
    ShowParam,
    SkybrushCommand,
    COPTER_LOITER,
    c_cast,
    time_of_week_s,
)
from fleet.skybrush.status import AuthorizationScope, ShowStatus, StatusFlag
from fleet.state import DroneId, DroneState
from gcs.commands import CommandClient, FleetCommandResult
from gcs.ftp import FtpClient
from gcs.mapping import SlotMapping
from gcs.params import FleetParamResult
from gcs.preflight import PreflightReport, PreflightRow, SlotExpectation, check_drone, fleet_clock_offset_s
from gcs.retry import Backoff, request_fleet
from gcs.operator_commands import OPERATOR_BACKOFF
from gcs.workflow import ShowWorkflow

STATUS_WAIT_S = 3.0
"""How long preflight waits for every drone's status to show the start time just set (status comes at 2 Hz)."""
CRC_READBACK = Backoff()
"""Preflight's CalcFileCRC32 retries: up to 21 attempts, about 18 s for a drone that is gone."""
ORIGIN_ROUNDING_WARN_M = 0.05
"""A parameter-set origin moved further than this by float32 rounding is named in the log."""


class ArduParams:
    """PARAM_SET answered by PARAM_VALUE in ArduPilot's encoding (the value as float32), each read back."""

    def __init__(self, link, backoff: Backoff = Backoff()) -> None:
        self.link = link
        self.backoff = backoff

    async def set_fleet(self, drones: Iterable[DroneId], values: dict[str, float]) -> FleetParamResult:
        """Set every parameter of ``values`` on every drone; a readback must equal the float32 value."""
        codec, mav = self.link.codec, self.link.mav
        wanted = {name: c_cast(value) for name, value in values.items()}
        echoes: dict[DroneId, dict[str, float]] = {}

        def make_request(drone: DroneId, attempt: int) -> bytes:
            echoed = echoes.setdefault(drone, {})
            return b"".join(
                codec.encode(mav.param_set_encode(drone.sysid, AUTOPILOT_COMPONENT_ID, param_id_bytes(name), value,
                                                  mavlink2.MAV_PARAM_TYPE_REAL32))  # fmt: skip
                for name, value in values.items() if echoed.get(name) != wanted[name]
            )

        def read_reply(drone: DroneId, message: MAVLinkMessage) -> dict[str, float] | None:
            name = message.param_id if isinstance(message.param_id, str) else message.param_id.decode("ascii", "replace")
            echoed = echoes.setdefault(drone, {})
            if name in wanted:
                echoed[name] = message.param_value
            return echoed if all(echoed.get(n) == v for n, v in wanted.items()) else None

        results, silent = await request_fleet(self.link, drones, make_request, {"PARAM_VALUE"}, read_reply, self.backoff)
        outcome = FleetParamResult(ok=list(results))
        for drone in silent:
            echoed = echoes.get(drone, {})
            wrong = [f"{n} read back {echoed[n]!r}, wanted {v!r}" for n, v in wanted.items() if n in echoed and echoed[n] != v]
            missing = [n for n in wanted if n not in echoed]
            outcome.failures[drone] = "; ".join(wrong + ([f"{', '.join(missing)} not acknowledged"] if missing else []))
        return outcome


async def command_int_fleet(link, drones: Iterable[DroneId], command: int, frame: int, params: tuple[float, float, float, float],
                            x: int, y: int, z: float, backoff: Backoff = Backoff()) -> FleetCommandResult:  # fmt: skip
    """COMMAND_INT to every drone, repeated to the silent ones; who accepted, refused (MAV_RESULT), stayed silent."""
    frame_bytes = {}

    def make_request(drone: DroneId, attempt: int) -> bytes:
        if drone not in frame_bytes:
            frame_bytes[drone] = link.codec.encode(command_int(drone.sysid, AUTOPILOT_COMPONENT_ID, command, frame, params, x, y, z))
        return frame_bytes[drone]

    def read_reply(drone: DroneId, ack: MAVLinkMessage) -> MAVLinkMessage | None:
        return ack if ack.command == command and ack.result != MavResult.IN_PROGRESS else None

    results, silent = await request_fleet(link, drones, make_request, {"COMMAND_ACK"}, read_reply, backoff)
    return FleetCommandResult.of_acks(command, results, silent)


def skybrush_reasons(status: ShowStatus | None, start_tow_s: int | None) -> list[str]:
    """What a drone's status says is not ready: no status, show not loaded, start time, origin, orientation, GNSS time, placement."""
    if status is None:
        return ["no show status (DATA16) heard: not Skybrush firmware?"]
    reasons = []
    if StatusFlag.HAS_SHOW_FILE not in status.flags:
        reasons.append("no show loaded with a valid takeoff time")
    if start_tow_s is not None and status.start_time_tow_ms != 1000 * start_tow_s:
        held = "none" if status.start_time_tow_ms is None else f"{status.start_time_tow_ms / 1000:g} s"
        reasons.append(f"start time of week {held}, wanted {start_tow_s} s")
    for flag, what in ((StatusFlag.HAS_ORIGIN, "show origin"), (StatusFlag.HAS_ORIENTATION, "show orientation")):
        if flag not in status.flags:
            reasons.append(f"{what} not set")
    if StatusFlag.GPS_TIME_BAD in status.flags:
        reasons.append("GPS time not usable for the start")
    if status.misplaced_before_takeoff:
        reasons.append("not at its takeoff position (the firmware's own check)")
    return reasons


class SkybrushWorkflow(ShowWorkflow):
    """:class:`~gcs.workflow.ShowWorkflow` on Skybrush-firmware drones (see the module docstring)."""

    show_file_path = SHOW_FILE_PATH

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.arduparams = ArduParams(self.link)
        self.file_crcs: dict[DroneId, int | None] = {}
        self.authorized: set[DroneId] = set()
        self._rtk_hold_said = False

    # -- show parameters -----------------------------------------------------------------------------

    async def set_show_params(self, drones: list[DroneId]) -> list[DroneId]:
        """Authorisation revoked, origin and orientation (USER_2, or the parameters), then the show reloaded."""
        self.phase = "params"
        revoked = await self._authorize(drones, AuthorizationScope.NONE)
        lat, lon, alt = self.assets.origin
        lat_e7, lon_e7 = round(lat * 1e7), round(lon * 1e7)
        heading = float(self.assets.heading_deg) % 360
        outcome = await command_int_fleet(self.link, revoked, SkybrushCommand.USER_2, mavlink2.MAV_FRAME_GLOBAL,
                                          (SET_COORDINATE_SYSTEM, 0, 0, heading), lat_e7, lon_e7, round(alt * 1000))  # fmt: skip
        placed = list(outcome.accepted)
        older = [d for d, result in outcome.refused.items() if result == MavResult.UNSUPPORTED]
        if older:
            placed += await self._origin_by_params(older, lat_e7, lon_e7, heading)
        for drone, reason in outcome.failures().items():
            if drone not in older:
                self.result.fail(drone, f"show origin: {reason}")
        reload = await self.commands.command_fleet(placed, SkybrushCommand.USER_1, (RELOAD_SHOW,))
        for drone, result in reload.refused.items():
            self.result.fail(drone, f"show file not loaded (USER_1 reload {MavResult(result).name}): the drone refused it")
        for drone in reload.silent:
            self.result.fail(drone, "USER_1 reload not acknowledged")
        self.say(f"origin and orientation set on {len(placed)}/{len(drones)} drones ({len(older)} by parameters), "
                 f"show reloaded on {len(reload.accepted)}")  # fmt: skip
        return reload.accepted

    async def _origin_by_params(self, drones: list[DroneId], lat_e7: int, lon_e7: int, heading: float) -> list[DroneId]:
        """Firmware without USER_2: SHOW_ORIGIN_LAT/LNG and SHOW_ORIENTATION, as float32 (z then counts from each home)."""
        values = {ShowParam.ORIGIN_LAT: lat_e7, ShowParam.ORIGIN_LNG: lon_e7, ShowParam.ORIENTATION: heading}
        outcome = await self.arduparams.set_fleet(drones, values)
        for drone, reason in outcome.failures.items():
            self.result.fail(drone, f"show origin parameters: {reason}")
        north_m = (c_cast(lat_e7) - lat_e7) * 1e-7 * 111_320
        east_m = (c_cast(lon_e7) - lon_e7) * 1e-7 * 111_320 * math.cos(math.radians(lat_e7 * 1e-7))
        moved_m = math.hypot(north_m, east_m)
        if moved_m > ORIGIN_ROUNDING_WARN_M:
            self.say(f"{len(drones)} drones without USER_2 took the origin as parameters: float32 moves it "
                     f"{north_m:+.2f} m north, {east_m:+.2f} m east, the same on each (takeoff check still applies)")  # fmt: skip
        return outcome.ok

    async def _authorize(self, drones: Iterable[DroneId], scope: AuthorizationScope) -> list[DroneId]:
        """SHOW_START_AUTH = ``scope`` on ``drones``, read back; returns those that took it."""
        outcome = await self.arduparams.set_fleet(drones, {ShowParam.START_AUTH: int(scope)})
        for drone, reason in outcome.failures.items():
            self.result.fail(drone, f"authorisation {scope.name}: {reason}")
        return outcome.ok

    # -- start time ------------------------------------------------------------------------------------

    @staticmethod
    def start_resolution(gps_s: float) -> float:
        """The firmware holds whole seconds: the next whole GPS second."""
        return float(math.ceil(gps_s - 1e-9))

    async def write_start_time(self, drones: list[DroneId], start_gps_s: float) -> FleetParamResult:
        """SHOW_START_TIME, the start's GPS time of week, read back."""
        return await self.arduparams.set_fleet(drones, {ShowParam.START_TIME: time_of_week_s(start_gps_s)})

    # -- preflight -------------------------------------------------------------------------------------

    async def preflight(self, mapping: SlotMapping) -> PreflightReport:
        """droneshow's checks, with the file CRC read back over MAVFTP and the firmware's status flags."""
        self.phase = "preflight"
        drones = list(mapping.slots)
        await self.commands.command_fleet(drones, MavCmd.REQUEST_MESSAGE, (mavlink2.MAVLINK_MSG_ID_SYSTEM_TIME,))
        crcs = await asyncio.gather(*(self._readback_crc(drone) for drone in drones))
        self.file_crcs.update(zip(drones, crcs))
        start_tow = time_of_week_s(self.result.start_gps_s) if self.result.start_gps_s is not None else None
        await self._await_status(drones, start_tow)
        positions = dict(zip(drones, self.positions_of(drones)))
        fleet_offset_s = fleet_clock_offset_s([self.link.fleet[d] for d in drones])
        now_s = time.monotonic()
        rows = []
        for drone, slot in sorted(mapping.slots.items(), key=lambda item: item[1]):
            state = self.link.fleet[drone]
            expected = SlotExpectation(slot, self.assets.takeoff[slot], mavftp_crc32(self.assets.files[slot]))
            # the shared checks read the show CRC and start time where droneshow's firmware reports them: here
            # they are the MAVFTP readback and the status's start time
            view = _as_droneshow_state(state, self.file_crcs.get(drone))
            reasons = check_drone(view, expected, positions[drone], fleet_offset_s, now_s, self.options.preflight,
                                  self.assets.policy.rtk_required, self.booted_at_upload_s.get(drone))  # fmt: skip
            rows.append(PreflightRow(drone, slot, reasons + skybrush_reasons(state.show_status, start_tow)))
        mapped = set(mapping.slots.values())
        report = PreflightReport(rows, [slot for slot in range(len(self.assets.files)) if slot not in mapped])
        for line in report.lines():
            self.say(line)
        self.result.preflight = report
        return report

    async def _readback_crc(self, drone: DroneId) -> int | None:
        """The drone's CalcFileCRC32 of its show file, with the station's patient default retries (a loaded
        drone answers late; the upload's own readback had its resume budget), None when it cannot say."""
        try:
            async with FtpClient(self.link, drone, CRC_READBACK) as ftp:
                return await ftp.crc32(self.show_file_path)
        except FtpError as exc:
            self.say(f"drone {drone}: no show file CRC: {exc}")
            return None

    async def _await_status(self, drones: list[DroneId], start_tow: int | None) -> None:
        """Wait (bounded) until every drone's status shows the start time just set, so preflight reads fresh flags."""
        deadline = time.monotonic() + STATUS_WAIT_S
        while time.monotonic() < deadline:
            statuses = [self.link.fleet[d].show_status for d in drones]
            if all(s is not None and s.start_time_tow_ms == (None if start_tow is None else 1000 * start_tow) for s in statuses):
                return
            await asyncio.sleep(0.1)  # polling the fleet record, bounded by the deadline

    # -- "arming": the authorisation ----------------------------------------------------------------------

    async def arm(self, drones: list[DroneId], mapping: SlotMapping) -> list[DroneId]:
        """Authorise the cleared drones in takeoff order; each starts its motors itself before its takeoff."""
        self.phase = "arm"
        rank = {int(slot): k for k, slot in enumerate(self.assets.takeoff_order())}
        ordered = sorted(drones, key=lambda d: rank[mapping.slots[d]])
        authorized = await self._authorize(ordered, AuthorizationScope.LIVE)
        self.authorized |= set(authorized)
        self.say(f"{len(authorized)}/{len(ordered)} authorised to start (each starts its motors 8 s before its takeoff)")
        return [d for d in ordered if d in set(authorized)]

    async def _rearm(self, drone: DroneId, mapping: SlotMapping, start_gps_s: float) -> None:
        """A drone that rebooted during the countdown: recheck it, set it again and authorise it, if there is time."""
        phase = self.phase
        self.say(f"drone {drone} slot {mapping.slots[drone]} rebooted during the countdown: rechecking it")
        ready = await self.recheck_rebooted([drone], mapping, start_gps_s)
        self.phase = phase
        if ready and not self.result.aborted:
            authorized = await self._authorize(ready, AuthorizationScope.LIVE)
            self.say(f"drone {drone}: {'authorised again' if authorized else 'not authorised again'}")

    async def loaded_after_reboot(self, drones: list[DroneId], files: dict[DroneId, bytes]) -> list[DroneId]:
        """All of them: the firmware reports no file CRC, and the reload that follows names a drone that refuses its file."""
        return drones

    # -- operator and policy -----------------------------------------------------------------------------

    def _show_hold_due(self, sample) -> bool:
        """``rtk_loss: hold`` needs the show's time paused, which the firmware cannot: say so once."""
        if self.assets.policy.rtk_loss == "hold" and not self._rtk_hold_said and bool(np.any(~sample.rtk_fixed)) and sample.t_s >= 0:
            self._rtk_hold_said = True
            self._show_monitor.alert("fleet: rtk_loss: hold cannot pause a Skybrush show: the drones fly on; 'hold' or 'land' if needed")
        return False

    plans_landing = False
    """The Skybrush firmware takes no landing file: ``land`` is its own LAND, vertical."""

    async def operator_command(self, line: str, drones: list[DroneId], mapping: SlotMapping) -> None:
        """``abort`` (authorisation revoked everywhere, then the show's abort action), ``hold`` (LOITER), ``land [SLOT]``, ``return``."""
        words = line.split()
        verb = words[0].lower() if words else ""
        if verb == "abort":
            self.result.aborted = True
            self.say(f"ABORT by operator: authorisation revoked on every drone, all {self.assets.policy.abort}")
            await self._authorize(drones, AuthorizationScope.NONE)
            verb = self.assets.policy.abort
            if verb == "land":
                await super().operator_command("land", drones, mapping)
                return
        if verb == "hold":
            outcome = await CommandClient(self.link, OPERATOR_BACKOFF).command_fleet(
                drones, MavCmd.DO_SET_MODE, (mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, COPTER_LOITER))
            self.say(f"hold (LOITER): {len(outcome.accepted)}/{len(drones)} acknowledged")
            for drone, reason in outcome.failures().items():
                self.result.fail(drone, reason)
            return
        if verb == "continue":
            self.say("continue: the Skybrush firmware cannot resume a show after a hold; 'land' or 'return'")
            return
        await super().operator_command(line, drones, mapping)


def _as_droneshow_state(state: DroneState, file_crc: int | None) -> DroneState:
    """A copy of ``state`` whose SHOW_CRC is the MAVFTP readback and whose SHOW_START_S is set when
    the status shows a start time (whether it is the right one, :func:`skybrush_reasons` says): the
    names the shared preflight checks read."""
    status = state.show_status
    started = status is not None and status.start_time_tow_ms is not None
    params = {**state.params, "SHOW_CRC": file_crc if file_crc is not None else 0, "SHOW_START_S": 1 if started else 0}
    return dataclasses.replace(state, params=params)


WORKFLOWS: dict[str, type[ShowWorkflow]] = {"droneshow": ShowWorkflow, "skybrush": SkybrushWorkflow}
"""The workflow of each show firmware (the fleet file's ``firmware``, ``rehearse --firmware``)."""
