"""A simulated drone running Skybrush's firmware: stock ArduPilot Copter (``sitl.stock.ardupilot``) plus
the firmware's show mode, as the firmware's protocol describes it (docs/skybrush.md).

What it adds to the ArduPilot model: MAVFTP with ``/collmot/show.skyb``; MAV_CMD_USER_1 (reload or
clear the show file) and MAV_CMD_USER_2 (show origin and orientation in one COMMAND_INT); the SHOW_
parameters (start time as GPS time of week, origin, orientation, authorisation, boot mode, takeoff
placement error); the show mode (Copter mode 127); and the DATA16 status packet.

The show mode, as modelled: entered when authorised on the ground (SHOW_MODE_BOOT bit 1) or at boot
(bit 0); it waits for the start time; authorised, it arms itself 8 s before its takeoff (the first
climb of its trajectory) and gives up with an error 5 s after it; from the takeoff on it follows the
trajectory of the loaded file at the show time its GNSS clock gives, in the frame the origin and
orientation give (z above the origin's altitude, or above its home when no altitude was given); at
the trajectory's end it lands and disarms. A revoked authorisation before the takeoff disarms it.
Land, RTL and hold (LOITER) leave the show mode as in ArduPilot. Not modelled: the firmware's own
takeoff controller (the trajectory's takeoff is flown as planned), geofences, collective RTL, pyro,
yaw, the DATA16 start-configuration uplink and the countdown clock (only GPS-timed starts).
"""

from __future__ import annotations

import logging
import math

import numpy as np

from fleet.drone.ftp_server import FtpServer
from fleet.mavlink import params as P
from fleet.mavlink.codec import MAVLinkMessage, mavlink2
from fleet.mavlink.commands import CommandRequest, MavResult, command_ack
from fleet.skybrush.protocol import (
    AMSL_VALID_MIN_MM,
    CLEAR_SHOW,
    DRONE_SHOW_MODE,
    RELOAD_SHOW,
    SET_COORDINATE_SYSTEM,
    SHOW_DIRECTORY,
    SHOW_FILE_PATH,
    ShowParam,
    SkybrushCommand,
    data16,
    next_start_from_week,
)
from fleet.skybrush.skyb import SkybError
from fleet.skybrush.status import AuthorizationScope, ShowStatus, StatusFlag
from fleet.skybrush.status import Stage as SkybrushStage
from fleet.stage import ShowStage
from sitl.stock.ardupilot import PARAMS as ARDUPILOT_PARAMS
from sitl.stock.ardupilot import ArduCopterVehicle
from sitl.stock.params import StockParam
from sitl.stock.setpoint import Setpoint

log = logging.getLogger(__name__)

ARM_LEAD_S = 8.0
"""The firmware starts the motors this long before its takeoff time."""
GIVE_UP_AFTER_S = 5.0
"""...and gives up (ERROR) if they have not started this long after it."""
TAKEOFF_HEIGHT_M = 2.5 * 0.7
"""Above 70 % of the firmware's 2.5 m takeoff altitude the takeoff stage becomes the performance."""
FLYING_SCOPES = (AuthorizationScope.LIVE, AuthorizationScope.REHEARSAL)
MODE_AT_BOOT, MODE_WHEN_AUTHORIZED = 1, 2

PARAMS = ARDUPILOT_PARAMS + (
    StockParam(ShowParam.START_TIME, P.INT32, -1, -1, 604799),
    StockParam(ShowParam.START_AUTH, P.INT8, AuthorizationScope.NONE, 0, 3),
    StockParam(ShowParam.ORIGIN_LAT, P.INT32, 0, -900_000_000, 900_000_000),
    StockParam(ShowParam.ORIGIN_LNG, P.INT32, 0, -1_800_000_000, 1_800_000_000),
    StockParam(ShowParam.ORIGIN_AMSL, P.INT32, AMSL_VALID_MIN_MM - 1, -2**31, 10_000_000),
    StockParam(ShowParam.ORIENTATION, P.REAL32, -1.0, -1.0, 360.0),
    StockParam(ShowParam.MODE_BOOT, P.INT8, MODE_WHEN_AUTHORIZED, 0, 3),
    StockParam("SHOW_TAKEOFF_ERR", P.REAL32, 3.0, 0.0, 20.0),
)


class SkybrushVehicle(ArduCopterVehicle):
    """An ArduPilot Copter with Skybrush's show mode. ``supports_user2=False`` models older firmware,
    which answers MAV_CMD_USER_2 with UNSUPPORTED (the station then sets the parameters)."""

    PARAMS = PARAMS

    def __init__(self, *args, supports_user2: bool = True, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.supports_user2 = supports_user2
        self.ftp = FtpServer()
        self.ftp.directories.add(SHOW_DIRECTORY)
        self.show = None
        """The loaded show (``sitl.skybrush.show.LoadedShow``), None before a successful reload."""
        self.show_stage = SkybrushStage.OFF
        self._motors_started = False
        self._start_anchor_gps_s: float | None = None
        self._transform_key: tuple | None = None
        self._transform = None
        self._handlers["FILE_TRANSFER_PROTOCOL"] = self._on_ftp
        if self.params[ShowParam.MODE_BOOT] & MODE_AT_BOOT:
            self._enter_show_mode()

    # ---- what it reports ------------------------------------------------------------------------
    @property
    def in_show_mode(self) -> bool:
        return self.mode == DRONE_SHOW_MODE

    @property
    def stage(self) -> ShowStage:
        if not self.in_show_mode or self.motor_failed:
            return super().stage
        return {
            SkybrushStage.WAIT_FOR_START_TIME: ShowStage.WAITING, SkybrushStage.TAKEOFF: ShowStage.TAKEOFF,
            SkybrushStage.PERFORMING: ShowStage.SHOW, SkybrushStage.LANDING: ShowStage.LANDING,
            SkybrushStage.LANDED: ShowStage.LANDED, SkybrushStage.ERROR: ShowStage.ERROR,
        }.get(self.show_stage, ShowStage.IDLE)  # fmt: skip

    def send_stream(self, msg_id: int) -> None:
        if msg_id == mavlink2.MAVLINK_MSG_ID_DATA16:
            self.send(data16(self.status()))
        else:
            super().send_stream(msg_id)

    def status(self) -> ShowStatus:
        """The status packet as the firmware fills it now."""
        flags = StatusFlag(0)
        if self.show is not None and self.show.takeoff_s is not None:
            flags |= StatusFlag.HAS_SHOW_FILE
        if self._start_gps_s() is not None:
            flags |= StatusFlag.HAS_START_TIME
        if self._origin() is not None:
            flags |= StatusFlag.HAS_ORIGIN
        if self.params[ShowParam.ORIENTATION] >= 0:
            flags |= StatusFlag.HAS_ORIENTATION
        authorization = int(self.params[ShowParam.START_AUTH])
        if authorization != AuthorizationScope.NONE:
            flags |= StatusFlag.AUTHORIZED_TO_START
        if not self.has_position:
            flags |= StatusFlag.GPS_TIME_BAD
        start_tow = int(self.params[ShowParam.START_TIME])
        elapsed = self._show_time_s()
        return ShowStatus(
            start_time_tow_ms=1000 * start_tow if start_tow >= 0 else None,  # whole seconds: the firmware has no more
            color=self.show.color(elapsed) if self.show is not None and elapsed is not None else (0, 0, 0),
            flags=flags,
            stage=self.show_stage if self.in_show_mode else SkybrushStage.OFF,
            gps_fix_type=int(self.fix_type),
            satellites=self.gnss.satellites(self.fix_type),
            authorization=AuthorizationScope(authorization),
            elapsed_s=max(-32768, min(32767, int(elapsed))) if elapsed is not None else 0,
            rtcm_counts=(None, None),
            misplaced_before_takeoff=self._misplaced(),
        )

    # ---- show coordinate system and clock -------------------------------------------------------
    def _origin(self) -> tuple[float, float, float] | None:
        """(lat_deg, lon_deg, alt_m) of the show origin; alt is the home's when no AMSL was set."""
        lat, lon = self.params[ShowParam.ORIGIN_LAT], self.params[ShowParam.ORIGIN_LNG]
        if lat == 0 and lon == 0:
            return None
        amsl_mm = self.params[ShowParam.ORIGIN_AMSL]
        alt_m = amsl_mm / 1000 if amsl_mm >= AMSL_VALID_MIN_MM else self.world.origin[2] + float(self.home[2])
        return lat * 1e-7, lon * 1e-7, alt_m

    def _start_gps_s(self) -> float | None:
        """The start time (GPS s): SHOW_START_TIME read in this week, or the next, when first needed after it was written."""
        tow = int(self.params[ShowParam.START_TIME])
        if tow < 0 or not self.has_position:
            return None
        if self._start_anchor_gps_s is None:
            self._start_anchor_gps_s = next_start_from_week(tow, self.gps_time_s)
        return self._start_anchor_gps_s

    def _show_time_s(self) -> float | None:
        start = self._start_gps_s()
        return None if start is None else self.gps_time_s - start

    def _misplaced(self) -> bool:
        if self.show is None or self._origin() is None or self.params[ShowParam.ORIENTATION] < 0 or self.airborne:
            return False
        takeoff = self._show_transform().apply(self.show.show_frame_motion(0.0)[0])
        limit = self.params["SHOW_TAKEOFF_ERR"]
        return limit > 0 and float(np.hypot(*(takeoff - self.position)[:2])) > limit

    def _show_transform(self):
        """Show frame (the origin and orientation as set now) into the world frame; recomputed only when they change."""
        key = (self._origin(), float(self.params[ShowParam.ORIENTATION]))
        if self._transform_key != key:
            self._transform_key, self._transform = key, self.world.show_transform(*key)
        return self._transform

    # ---- commands, parameters, MAVFTP -------------------------------------------------------------
    def _on_command(self, m: MAVLinkMessage, addr) -> None:
        if not self._for_me(m) or m.command not in (SkybrushCommand.USER_1, SkybrushCommand.USER_2):
            super()._on_command(m, addr)
            return
        request = CommandRequest.from_message(m)
        if request.command == SkybrushCommand.USER_1:
            result = self._user_1(request)
        else:
            result = self._user_2(request)
        self.send(command_ack(request, result, requester_system=m.get_srcSystem(), requester_component=m.get_srcComponent()), addr)

    def _user_1(self, request: CommandRequest) -> MavResult:
        code = request.params[0]
        if code == RELOAD_SHOW:
            return MavResult.ACCEPTED if self._reload() else MavResult.FAILED
        if code == CLEAR_SHOW:
            self.ftp.files.pop(SHOW_FILE_PATH, None)
            self.show = None
            return MavResult.ACCEPTED
        return MavResult.UNSUPPORTED

    def _user_2(self, request: CommandRequest) -> MavResult:
        """COMMAND_INT only (x/y are degE7 integers there; a float would lose them)."""
        if not self.supports_user2 or request.frame is None or request.params[0] != SET_COORDINATE_SYSTEM:
            return MavResult.UNSUPPORTED
        lat, lon, amsl_mm, orientation = int(request.params[4]), int(request.params[5]), request.params[6], request.params[3]
        if not (abs(lat) <= 900_000_000 and abs(lon) <= 1_800_000_000 and math.isfinite(amsl_mm) and amsl_mm < 10_000_000
                and math.isfinite(orientation)):  # fmt: skip
            return MavResult.FAILED
        values = {ShowParam.ORIGIN_LAT: lat, ShowParam.ORIGIN_LNG: lon, ShowParam.ORIGIN_AMSL: int(amsl_mm),
                  ShowParam.ORIENTATION: orientation % 360}  # fmt: skip
        self.params.values.update({name: float(value) for name, value in values.items()})  # stored exactly, not through float32
        return MavResult.ACCEPTED

    def _reload(self) -> bool:
        from sitl.skybrush.show import LoadedShow

        data = self.ftp.files.get(SHOW_FILE_PATH)
        if data is None:
            self.say("Show file not found")
            self.show = None
            return False
        try:
            self.show = LoadedShow.from_file(bytes(data), SHOW_FILE_PATH)
        except SkybError as exc:
            self.say(f"Show file rejected: {exc}")
            self.show = None
            return False
        log.info("drone %d: show loaded (%.1f s, takeoff at %s s)", self.number, self.show.duration_s, self.show.takeoff_s)
        return True

    def _on_param_set(self, m, addr) -> None:
        super()._on_param_set(m, addr)
        if not self._for_me(m):
            return
        name = m.param_id if isinstance(m.param_id, str) else m.param_id.decode("ascii", "replace")
        if name == ShowParam.START_TIME:
            self._start_anchor_gps_s = None
        elif name == ShowParam.START_AUTH and self.params[ShowParam.START_AUTH] != AuthorizationScope.NONE:
            if self.params[ShowParam.MODE_BOOT] & MODE_WHEN_AUTHORIZED and not self.airborne and not self.armed:
                self._enter_show_mode()

    def _on_ftp(self, m, addr) -> None:
        if m.target_system not in (0, self.system_id):
            return
        for reply in self.ftp.handle(bytes(m.payload)):
            self.send(mavlink2.MAVLink_file_transfer_protocol_message(0, m.get_srcSystem(), m.get_srcComponent(), list(reply)), addr)

    # ---- modes --------------------------------------------------------------------------------
    def set_mode(self, base_mode: int, custom_mode: int, custom_sub_mode: int) -> MavResult:
        if custom_mode == DRONE_SHOW_MODE and base_mode & mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            if not self.in_show_mode:
                self._enter_show_mode()
            return MavResult.ACCEPTED
        return super().set_mode(base_mode, custom_mode, custom_sub_mode)

    def _enter_show_mode(self) -> None:
        self._enter(DRONE_SHOW_MODE)
        self.show_stage = SkybrushStage.LOITER if self.airborne else SkybrushStage.WAIT_FOR_START_TIME
        self._motors_started = False

    def arming_refusal(self) -> tuple[MavResult, str] | None:
        if self.in_show_mode and not self.has_position:
            return MavResult.FAILED, "PreArm: Need Position Estimate"
        return super().arming_refusal()

    def _taking_off(self) -> bool:
        return self.in_show_mode and self.show_stage in (SkybrushStage.WAIT_FOR_START_TIME, SkybrushStage.TAKEOFF) or super()._taking_off()

    def on_landed(self) -> None:
        if self.in_show_mode and self.show_stage in (SkybrushStage.TAKEOFF, SkybrushStage.PERFORMING, SkybrushStage.LANDING):
            self.show_stage = SkybrushStage.LANDED
        super().on_landed()

    # ---- flying -------------------------------------------------------------------------------
    def fly(self, dt_s: float, now_s: float) -> None:
        if not self.in_show_mode:
            super().fly(dt_s, now_s)
        elif self.show_stage == SkybrushStage.WAIT_FOR_START_TIME:
            self._wait_for_start()
        elif self.show_stage in (SkybrushStage.TAKEOFF, SkybrushStage.PERFORMING):
            self._perform(now_s)
        elif self.show_stage == SkybrushStage.LOITER and self.airborne:
            self._hold()

    def _ready(self) -> bool:
        return (self.show is not None and self.show.takeoff_s is not None and self._origin() is not None
                and self.params[ShowParam.ORIENTATION] >= 0 and self.has_position and not self._misplaced())  # fmt: skip

    def _wait_for_start(self) -> None:
        """Arm ARM_LEAD_S before the takeoff when authorised, take off at it; disarm if the authorisation goes."""
        show_time = self._show_time_s()
        if show_time is None or self.show is None or self.show.takeoff_s is None:
            return
        until_takeoff_s = self.show.takeoff_s - show_time
        if self.params[ShowParam.START_AUTH] not in FLYING_SCOPES:
            if self._motors_started and self.armed:
                self.disarm()
            self._motors_started = False
            return
        if until_takeoff_s < -(GIVE_UP_AFTER_S + 1) and not self._motors_started:
            self.show_stage = SkybrushStage.LANDED
        elif until_takeoff_s <= ARM_LEAD_S and not self._motors_started:
            if until_takeoff_s < -GIVE_UP_AFTER_S:
                self.say("Failed to start motors, giving up")
                self.show_stage = SkybrushStage.ERROR
            elif self._ready() and self.arm(force=False)[0] == MavResult.ACCEPTED:
                self._motors_started = True
        if until_takeoff_s <= 0 and self._motors_started and self.armed:
            if not self._ready():
                self.say("Takeoff cancelled by show manager")
                self.show_stage = SkybrushStage.ERROR
                return
            self.show_stage = SkybrushStage.TAKEOFF

    def _perform(self, now_s: float) -> None:
        """Follow the trajectory at the show time; land once it has ended."""
        show_time = self._show_time_s()
        if show_time is None:
            self.show_stage = SkybrushStage.LOITER  # lost the clock: hold where it is
            return
        if show_time >= self.show.duration_s:
            self.show_stage = SkybrushStage.LANDING
            self.flight.land()
            return
        to_world = self._show_transform()
        position, velocity, acceleration = self.show.show_frame_motion(show_time)
        setpoint = Setpoint(to_world.apply(position), to_world.rotation @ velocity, to_world.rotation @ acceleration, math.nan, now_s)
        if self.flight.follow(setpoint, now_s):
            self.on_landed()
        elif self.show_stage == SkybrushStage.TAKEOFF and self.flight.height_m >= TAKEOFF_HEIGHT_M:
            self.show_stage = SkybrushStage.PERFORMING

    def _fail_motor(self, reason: str) -> None:
        super()._fail_motor(reason)
        if self.in_show_mode:
            self.show_stage = SkybrushStage.ERROR

