"""The show firmware of one simulated drone: stage machine, arming rules, failsafes, battery.

It has no network: ``sitl.vehicle.SimVehicle`` adds the MAVLink endpoint on top. The physics
of the whole fleet lives in ``world.physics``; this drone is row ``index`` there.
"""

from __future__ import annotations

import logging
import math

import numpy as np

from fleet.mavlink import params as P
from fleet.mavlink.commands import MavResult
from fleet.show_clock import ShowClock
from fleet.stage import ShowStage
from sitl.faults import DroneFaults
from sitl.gnss import FixType, GnssReceiver
from sitl.param_table import ParamTable
from sitl.physics import FlightMode
from sitl.show_loader import LoadedShow, ShowLoadError, load_show_program
from sitl.show_program import ShowProgram

log = logging.getLogger(__name__)

ARM_TOLERANCE_M = 1.0  # horizontal distance to the show's first point
GROUND_TOLERANCE_M = 0.3  # height above the ground that still counts as on the ground
BATTERY_LOW_PCT = 20.0
DRAIN_FLYING_PCT_PER_MIN = 4.0
DRAIN_IDLE_PCT_PER_MIN = 0.1
HOVER_CURRENT_A, IDLE_CURRENT_A = 12.0, 0.5
TAKEOFF_DEFAULT_ALT_M = 2.5
RTL_ARRIVED_M = 0.5
RTK_LOSS_PAUSE_FALLBACK_S = 4.0
"""Under ``SHOW_RTK_LOSS = 1`` a drone flying the show without RTK fixed for this long, and not paused by the
station, pauses the show on its own (at once, so not in step with the others): the station's
synchronised pause normally comes first (it sees the fix in GPS_RAW_INT at 1 Hz and pauses 1 s ahead)."""
_SHOW_STAGES = (ShowStage.TAKEOFF, ShowStage.SHOW, ShowStage.LANDING, ShowStage.HOLD)  # HOLD: paused (no hold point)
FRAME_TOLERANCES = {P.SHOW_ORIG_LAT: 1, P.SHOW_ORIG_LON: 1, P.SHOW_ORIG_ALT: 0.01, P.SHOW_HEADING: 0.01}
"""How far (degE7, degE7, m, deg) a written show-frame parameter may be from the file header's value."""


class ShowFirmware:
    """Row ``index`` of a fleet whose shared state is ``world`` (``sitl.world.World``)."""

    def __init__(self, index: int, world, faults: DroneFaults = DroneFaults(), number: int | None = None) -> None:
        self.index = index  # row in the fleet's arrays
        self.number = index if number is None else number  # drone number in the show, for logs and ids
        self.world = world
        self.faults = faults
        self.gnss = GnssReceiver(world.gnss_config, faults.clock_offset_s)
        self.params = ParamTable()
        self.program: ShowProgram | None = None
        self.loaded: LoadedShow | None = None  # what the header of the flyable file says
        self.armed = False
        self.alive = True
        self.motor_failed = False
        self.stage = ShowStage.IDLE
        self.battery_pct = 100.0
        self.consumed_mah = 0.0
        self.fix_type = FixType.FIX_3D
        self.gps_time_s = world.clock.true_gps_s()
        self._hold_point: np.ndarray | None = None
        self._show_start_s = 0.0  # GPS start time of the show being flown
        self.show_clock = ShowClock()  # show time of the show being flown, under pauses
        self.late_pauses = 0  # pause/continue commands applied after the elapsed time they named
        self.pause_lateness_s = 0.0  # the latest of them (s)
        self.fallback_pauses = 0  # pauses this drone began on its own (RTK loss, no pause from the station)
        self._rtk_lost_at_s: float | None = None  # GPS time it began flying the show without RTK fixed
        self.back_at_s = 0.0  # loop time at which a reboot ends (the drone is silent until then)
        self._fault_reboot_done_at_s: float | None = None  # the fault plan's reboot_at_s, once done

    @property
    def airborne(self) -> bool:
        return int(self.world.physics.mode[self.index]) != FlightMode.GROUND

    @property
    def position(self) -> np.ndarray:
        """True position (3,), world ENU metres."""
        return self.world.physics.position[self.index]

    @property
    def booting(self) -> bool:
        """Rebooting: it neither hears nor sends anything."""
        return self.world.loop_time() < self.back_at_s

    @property
    def current_a(self) -> float:
        return HOVER_CURRENT_A if self.airborne else IDLE_CURRENT_A

    # ---- requests from the ground -------------------------------------------------------------
    def arming_refusal(self) -> tuple[int, str] | None:
        """(MAV_RESULT, reason of at most 50 characters) why arming is refused now, or None when it is allowed."""
        if self.program is None:
            return MavResult.DENIED, "arm: no valid show file"
        if self.motor_failed:
            return MavResult.FAILED, "arm: motor failure"
        if self.airborne:
            return MavResult.DENIED, "arm: not on the ground"
        mismatch = self.frame_mismatch()
        if mismatch is not None:
            return MavResult.DENIED, f"arm: {mismatch} differs from show file"
        if self.params[P.SHOW_RTK_REQ] == 1 and self.fix_type != FixType.RTK_FIXED:
            return MavResult.TEMPORARILY_REJECTED, "arm: RTK fix required"
        offset = self.position[:2] - self.program.first_point[:2]
        if float(np.hypot(*offset)) > ARM_TOLERANCE_M:
            return MavResult.DENIED, "arm: not at the show's first point"
        return None

    def frame_mismatch(self) -> str | None:
        """The first show-frame parameter the station wrote that disagrees with the file header (``FRAME_TOLERANCES``)."""
        header = self.loaded.frame_params()
        for name, tolerance in FRAME_TOLERANCES.items():
            if name not in self.params.written:
                continue
            difference = float(self.params[name]) - float(header[name])
            if name == P.SHOW_HEADING:
                difference = (difference + 180.0) % 360.0 - 180.0
            if not abs(difference) <= tolerance:  # NaN disagrees too
                return name
        return None

    def request_arm(self, arm: bool, force: bool = False) -> tuple[MavResult, str | None]:
        """COMPONENT_ARM_DISARM: arm when ``arming_refusal`` allows; disarm on the ground or when forced.

        Returns the result and, for a refused arming, its reason.
        """
        if arm:
            if self.armed:
                return MavResult.ACCEPTED, None
            refusal = self.arming_refusal()
            if refusal is not None:
                log.info("drone %d %s: %s", self.number, self.stage.name, refusal[1])
                return refusal
            self.armed = True
            if self.stage == ShowStage.LANDED:
                self.stage = ShowStage.IDLE  # ready for the next show
            return MavResult.ACCEPTED, None
        if self.airborne and not force:
            return MavResult.DENIED, None
        self.disarm()
        return MavResult.ACCEPTED, None

    def request_takeoff(self, altitude_m: float) -> MavResult:
        """NAV_TAKEOFF: climb ``altitude_m`` (default when not in 0..100 m, e.g. NaN) and hold."""
        if not self.armed or self.airborne or self.stage == ShowStage.WAITING:
            return MavResult.DENIED
        altitude = altitude_m if 0 < altitude_m < 100 else TAKEOFF_DEFAULT_ALT_M
        self._hold_at(self.position + (0.0, 0.0, altitude))
        self.stage = ShowStage.TAKEOFF
        return MavResult.ACCEPTED

    def request_land(self) -> MavResult:
        """NAV_LAND: land now if airborne, or cancel a wait for the start."""
        if self.airborne:
            self.land()
            return MavResult.ACCEPTED
        if self.stage == ShowStage.WAITING:
            self._cancel_wait()
            return MavResult.ACCEPTED
        return MavResult.DENIED

    def request_rtl(self) -> MavResult:
        """NAV_RETURN_TO_LAUNCH: fly level to above the takeoff spot, then land."""
        if not self.airborne:
            return MavResult.DENIED
        self.stage = ShowStage.RTL
        self.world.physics.mode[self.index] = FlightMode.TRACK
        return MavResult.ACCEPTED

    def request_hold(self) -> MavResult:
        """DO_SET_MODE HOLD: this drone alone holds in place at once if airborne (off its path, unlike a
        pause), or cancels a wait for the start."""
        if self.airborne:
            self._hold_at(self.position.copy())
            self.stage = ShowStage.HOLD
        elif self.stage == ShowStage.WAITING:
            self._cancel_wait()
        return MavResult.ACCEPTED

    def request_pause(self, resume: bool, at_s: float) -> tuple[MavResult, int]:
        """DO_PAUSE_CONTINUE: ramp the show's time to rest (or back to rate 1) from elapsed time ``at_s``
        since the start (NaN or past: at once). Returns the result and how late it was applied (ms).

        Only while flying the show's trajectory (not held in place, landing on command, RTL or on the
        ground): DENIED otherwise. A repeated or stale copy changes nothing and is ACCEPTED.
        """
        if not self._flying_show():
            return MavResult.DENIED, 0
        now_s = self.gnss.gps_time(self.world.clock.true_gps_s()) - self._show_start_s
        start_s = max(at_s, now_s) if math.isfinite(at_s) else now_s
        if not self.show_clock.change_rate(start_s, 1.0 if resume else 0.0):
            return MavResult.ACCEPTED, 0
        self._rtk_lost_at_s = None  # the station decided: a new fallback period from now
        late_s = now_s - at_s if math.isfinite(at_s) and at_s > 0 else 0.0
        if late_s > 0:
            self.late_pauses += 1
            self.pause_lateness_s = late_s
            log.warning("drone %d %s: %s applied %.0f ms late", self.number, self.stage.name, "continue" if resume else "pause", 1000 * late_s)
        return MavResult.ACCEPTED, max(0, round(1000 * late_s))

    def _flying_show(self) -> bool:
        """Flying the show's trajectory (paused or not): what a pause can act on."""
        return (
            self.stage in _SHOW_STAGES and self._hold_point is None and self.program is not None
            and int(self.world.physics.mode[self.index]) == FlightMode.TRACK
        )  # fmt: skip

    def _cancel_wait(self) -> None:
        """An abort before the start: disarm and withdraw the start authorisation, so that the drone
        stays on the ground until the station authorises a start again."""
        self.params.put(P.SHOW_AUTH, 0)
        self.disarm()

    def load_show(self, data: bytes) -> None:
        """(Re)load the show file: fly it from now on, or refuse it and report SHOW_CRC 0.

        While armed the loaded show stays: a file written then is ignored until the next write.
        The header's origin and heading fill only the SHOW_ORIG_* / SHOW_HEADING the station has
        not written; what it wrote stays, and arming checks it against the header.
        """
        if self.armed:
            log.warning("drone %d %s: show file written while armed, ignored", self.number, self.stage.name)
            return
        try:
            program, header = load_show_program(data, self.world)
        except ShowLoadError as exc:
            log.warning("drone %d %s: show file refused: %s", self.number, self.stage.name, exc)
            self.program = self.loaded = None
            self.params.put(P.SHOW_CRC, 0)
            self.params.put(P.SHOW_ID, 0)
            return
        self.program, self.loaded = program, header
        self.params.put(P.SHOW_CRC, header.crc32)
        self.params.put(P.SHOW_ID, header.show_id)
        for name, value in header.frame_params().items():
            if name not in self.params.written:
                self.params.put(name, value)

    def reboot(self) -> None:
        """Restart: silent for ``faults.reboot_s``, then disarmed, stage IDLE, volatile parameters cleared.

        The show file and the persistent parameters stay. In the air the motors stop: it falls.
        """
        log.warning("drone %d %s: rebooting for %.1f s", self.number, self.stage.name, self.faults.reboot_s)
        self.disarm()
        if not self.motor_failed:
            self.stage = ShowStage.IDLE
        self._hold_point = None
        self._show_start_s = 0.0
        self.params.reboot()
        self.back_at_s = self.world.loop_time() + self.faults.reboot_s

    # ---- flight -------------------------------------------------------------------------------
    def _hold_at(self, point: np.ndarray) -> None:
        physics = self.world.physics
        self._hold_point = np.asarray(point, dtype=np.float64)
        physics.mode[self.index] = FlightMode.TRACK
        physics.setpoint_pos[self.index] = self._hold_point
        physics.setpoint_vel[self.index] = 0.0
        physics.setpoint_acc[self.index] = 0.0

    def land(self) -> None:
        """Leave whatever it does and descend vertically; it disarms on touchdown."""
        if self.airborne and not self.motor_failed:
            self.world.physics.mode[self.index] = FlightMode.LAND
            self.stage = ShowStage.LANDING

    def disarm(self) -> None:
        self.armed = False
        if self.stage in (ShowStage.WAITING, ShowStage.LANDED):
            self.stage = ShowStage.IDLE
        if self.airborne and not self.motor_failed:
            self.world.physics.mode[self.index] = FlightMode.FALL

    def die(self) -> None:
        """The drone stops answering and falls."""
        self.alive = False
        self.world.physics.mode[self.index] = FlightMode.FALL if self.airborne else FlightMode.GROUND

    def fail_motor(self) -> None:
        """A motor fails: the drone falls, keeps talking and reports ERROR."""
        self.motor_failed = True
        self.stage = ShowStage.ERROR
        if self.airborne:
            self.world.physics.mode[self.index] = FlightMode.FALL
        else:
            self.armed = False

    def on_touchdown(self) -> None:
        """Physics saw this drone reach the ground after landing or falling."""
        if self.motor_failed or not self.alive:
            self.armed = False
            return
        self.stage = ShowStage.LANDED
        self.armed = False

    def tick(self, true_gps_s: float, sim_time_s: float, dt_s: float) -> None:
        """Advance the firmware by one physics step of ``dt_s`` seconds (before physics moves)."""
        if not self.alive:
            return
        f = self.faults
        if f.die_at_s is not None and sim_time_s >= f.die_at_s:
            self.die()
            return
        if f.motor_failure_at_s is not None and sim_time_s >= f.motor_failure_at_s and not self.motor_failed:
            self.fail_motor()
        if f.reboot_at_s is not None and sim_time_s >= f.reboot_at_s and self._fault_reboot_done_at_s != f.reboot_at_s:
            self._fault_reboot_done_at_s = f.reboot_at_s
            self.reboot()
        self.gps_time_s = self.gnss.gps_time(true_gps_s)
        fix = self.gnss.fix_type(true_gps_s)
        if fix != self.fix_type:
            self.fix_type = fix
            h, v = self.gnss.accuracy_m(fix)
            self.world.sigma_m[self.index] = (h, h, v)
        self._drain_battery(dt_s)
        if self.motor_failed:
            return
        stage = self.stage
        if stage == ShowStage.IDLE and self.armed and self._show_ready():
            self.stage = ShowStage.WAITING
        elif stage == ShowStage.WAITING:
            self._wait_for_start()
        elif stage in _SHOW_STAGES and self._hold_point is None:
            self._fly_show()
        elif stage == ShowStage.RTL:
            self._return_home()
        elif stage == ShowStage.TAKEOFF and self._hold_point is not None:
            if abs(self.position[2] - self._hold_point[2]) < 0.2:
                self.stage = ShowStage.HOLD

    def _show_ready(self) -> bool:
        return self.program is not None and self.params[P.SHOW_AUTH] == 1 and self.params.start_time_gps_s() is not None

    def _wait_for_start(self) -> None:
        if not self._show_ready() or not self.armed:
            self.stage = ShowStage.IDLE
            return
        start = self.params.start_time_gps_s()
        if self.gps_time_s >= start:
            t0_ms = round(self.gps_time_s * 1000)
            self.params.put(P.SHOW_T0_S, t0_ms // 1000)
            self.params.put(P.SHOW_T0_MS, t0_ms % 1000)
            self._hold_point = None
            self._show_start_s = start  # later writes of SHOW_START_* do not move a running show
            self.show_clock = ShowClock()
            self._rtk_lost_at_s = None
            self.world.physics.mode[self.index] = FlightMode.TRACK
            self.stage = ShowStage.TAKEOFF
            self._fly_show()

    def _fly_show(self) -> None:
        """Setpoints of the trajectory at the show clock's time (position, velocity and acceleration
        scaled by its rate: a = p'' rate^2 + p' d(rate)/dt)."""
        program = self.program
        elapsed_s = self.gps_time_s - self._show_start_s
        t = float(self.show_clock.show_time(elapsed_s))
        physics = self.world.physics
        k = self.index
        if physics.mode[k] == FlightMode.LAND:
            return
        if self.battery_pct < BATTERY_LOW_PCT or not program.inside_fence(self.position):
            log.warning("drone %d %s: failsafe, landing (battery %.0f %%)", self.number, self.stage.name, self.battery_pct)
            self.land()
            return
        self._pause_on_rtk_loss(elapsed_s)
        if t >= program.duration_s:
            on_ground = self.position[2] - physics.ground_z[k] < GROUND_TOLERANCE_M
            if on_ground and program.last_point[2] - physics.ground_z[k] < GROUND_TOLERANCE_M:
                physics.mode[k] = FlightMode.GROUND
                physics.velocity[k] = 0.0
                self.on_touchdown()
            else:
                self.land()
            return
        position, velocity, acceleration = program.setpoint(t)
        rate, rate_change = self.show_clock.rate(elapsed_s)
        physics.setpoint_pos[k] = position
        physics.setpoint_vel[k] = velocity * rate
        physics.setpoint_acc[k] = acceleration * rate**2 + velocity * rate_change
        self.stage = ShowStage.HOLD if self.show_clock.paused(elapsed_s) else program.stage_at(t)

    def _pause_on_rtk_loss(self, elapsed_s: float) -> None:
        """``SHOW_RTK_LOSS = 1``: fly on without RTK fixed (the station pauses the whole show in step),
        but pause on its own after RTK_LOSS_PAUSE_FALLBACK_S without a pause."""
        if self.params[P.SHOW_RTK_LOSS] != 1 or self.stage != ShowStage.SHOW or self.fix_type == FixType.RTK_FIXED:
            self._rtk_lost_at_s = None
            return
        if self._rtk_lost_at_s is None:
            self._rtk_lost_at_s = self.gps_time_s
        elif self.gps_time_s - self._rtk_lost_at_s >= RTK_LOSS_PAUSE_FALLBACK_S and self.show_clock.change_rate(elapsed_s, 0.0):
            self.fallback_pauses += 1
            log.warning("drone %d %s: no RTK fixed for %.0f s and no pause from the station: paused on its own",
                        self.number, self.stage.name, RTK_LOSS_PAUSE_FALLBACK_S)

    def _return_home(self) -> None:
        physics = self.world.physics
        k = self.index
        home = physics.home[k]
        target = np.array([home[0], home[1], self.position[2]])
        physics.setpoint_pos[k] = target
        physics.setpoint_vel[k] = 0.0
        physics.setpoint_acc[k] = 0.0
        if float(np.hypot(*(self.position[:2] - home[:2]))) < RTL_ARRIVED_M:
            self.land()

    def _drain_battery(self, dt_s: float) -> None:
        rate = DRAIN_FLYING_PCT_PER_MIN if self.airborne else DRAIN_IDLE_PCT_PER_MIN
        rate += self.faults.battery_drain_pct_per_min
        self.battery_pct = max(0.0, self.battery_pct - rate * dt_s / 60.0)
        self.consumed_mah += self.current_a * dt_s / 3.6
        if self.battery_pct <= 0.0 and self.airborne:
            self.fail_motor()
