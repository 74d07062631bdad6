"""The drone-side core of droneshow: stage machine, arming rules, show program and clock, failsafes.

It flies whatever ``Autopilot`` is below it (``fleet.drone.autopilot``): the simulated one in
``sitl/`` or a stock PX4/ArduPilot through MAVSDK on the onboard agent. It has no network:
``fleet.drone.endpoint.DroneEndpoint`` adds the MAVLink endpoint on top.
"""

from __future__ import annotations

import logging
import math

import numpy as np

from fleet.drone.autopilot import Activity, Autopilot, FixType
from fleet.drone.param_table import ParamTable
from fleet.drone.show_loader import LoadedShow, ShowLoadError, load_show_program
from fleet.drone.show_program import ShowProgram
from fleet.landing_bundle import BundleError, LandingBundle
from fleet.mavlink import params as P
from fleet.mavlink.commands import MavResult
from fleet.show_clock import ShowClock
from fleet.stage import ShowStage

log = logging.getLogger(__name__)

ARM_TOLERANCE_M = 1.0  # horizontal distance to the show's first point
GROUND_TOLERANCE_M = 0.3  # height above the ground that still counts as on the ground
BATTERY_LOW_PCT = 20.0
TAKEOFF_DEFAULT_ALT_M = 2.5
RTK_LOSS_PAUSE_FALLBACK_S = 4.0
"""Under ``SHOW_RTK_LOSS = 1`` a drone flying the show without RTK fixed for this long, and not paused by the
station, pauses the show on its own (at once, so not in step with the others): the station's
synchronised pause normally comes first (it sees the fix in GPS_RAW_INT at 1 Hz and pauses 1 s ahead)."""
_SHOW_STAGES = (ShowStage.TAKEOFF, ShowStage.SHOW, ShowStage.LANDING, ShowStage.HOLD)  # HOLD: paused (no hold point)
LANDING_START_TOLERANCE_M = 0.5
"""A landing file is flown only if it starts this close to where the paused show holds the drone."""
LANDING_REST_RATE = 1e-3
"""A paused show counts as at rest for a landing below this clock rate (3 mm/s at 3 m/s): an instant sent as
float32 can fall a fraction of a microsecond before the pause ramp's end."""
FRAME_TOLERANCES = {P.SHOW_ORIG_LAT: 1, P.SHOW_ORIG_LON: 1, P.SHOW_ORIG_ALT: 0.01, P.SHOW_HEADING: 0.01}
"""How far (degE7, degE7, m, deg) a written show-frame parameter may be from the file header's value."""
_NOT_SET = np.zeros(3)


class DroneCore:
    """Drone ``number`` of a show, flying on ``autopilot``."""

    def __init__(self, autopilot: Autopilot, number: int = 0) -> None:
        self.autopilot = autopilot
        self.number = number  # drone number in the show, for logs and ids
        self.params = ParamTable()
        self.program: ShowProgram | None = None
        self.loaded: LoadedShow | None = None  # what the header of the flyable file says
        self.armed = False
        self.motor_failed = False
        self.stage = ShowStage.IDLE
        self.gps_time_s = autopilot.gps_time_s()
        self._hold_point: np.ndarray | None = None
        self._show_start_s = 0.0  # GPS start time of the show being flown
        self.show_clock = ShowClock()  # show time of the show being flown, under pauses
        self.late_pauses = 0  # pause/continue commands applied after the elapsed time they named
        self.pause_lateness_s = 0.0  # the latest of them (s)
        self.fallback_pauses = 0  # pauses this drone began on its own (RTK loss, no pause from the station)
        self._pause_named_s = -math.inf  # the latest instant a pause or continue named (elapsed s), applied or not
        self._rtk_lost_at_s: float | None = None  # GPS time it began flying the show without RTK fixed
        self.landing: tuple[ShowProgram, int] | None = None  # the landing file's program and show id
        self._landing_at_s: float | None = None  # elapsed show time at which the landing is flown
        self._landing_late_ms = 0  # how late (ms) that activation was applied
        self._show_program: ShowProgram | None = None  # the show's program while the landing is flown
        self.bundle: LandingBundle | None = None  # the landing bundle, checked as a whole, its landings not decoded
        self.bundle_refusals = 0  # landing bundles, and landings named in one, refused as damaged (never flown)
        self._damaged_landings: set[int] = set()  # show ids of the bundle's landings refused already

    @property
    def airborne(self) -> bool:
        return self.autopilot.activity != Activity.GROUND

    @property
    def position(self) -> np.ndarray:
        """Position (3,), the autopilot's local ENU metres."""
        return self.autopilot.position

    @property
    def fix_type(self) -> FixType:
        return self.autopilot.fix_type

    @property
    def battery_pct(self) -> float:
        return self.autopilot.battery_pct

    # ---- requests from the ground -------------------------------------------------------------
    def arming_refusal(self) -> tuple[int, str] | None:
        """(MAV_RESULT, reason of at most 50 characters) why arming is refused now, or None when it is allowed."""
        if self.program is None:
            return MavResult.DENIED, "arm: no valid show file"
        if self.motor_failed:
            return MavResult.FAILED, "arm: motor failure"
        refusal = self.autopilot.arming_refusal()
        if refusal is not None:
            return MavResult.TEMPORARILY_REJECTED, f"arm: {refusal}"[:50]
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
        self._hold_point = None
        self.autopilot.return_home()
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
        ground): DENIED otherwise. A repeated or stale copy changes nothing and is ACCEPTED; so does one
        naming an instant before that of a pause or continue heard already (e.g. a retry of a pause that
        arrives after the continue that followed it).
        """
        if not self._flying_show():
            return MavResult.DENIED, 0
        if math.isfinite(at_s) and at_s > 0:  # 0 or NaN: at once, as a standard peer sends it
            if at_s < self._pause_named_s:  # a late copy or retry of a command older than one already heard
                return MavResult.ACCEPTED, 0
            self._pause_named_s = at_s
        now_s = self.autopilot.gps_time_s() - self._show_start_s
        start_s = max(at_s, now_s) if math.isfinite(at_s) else now_s
        if not self.show_clock.change_rate(start_s, 1.0 if resume else 0.0):
            return MavResult.ACCEPTED, 0
        self._report_show_clock()
        self._rtk_lost_at_s = None  # the station decided: a new fallback period from now
        late_s = now_s - at_s if math.isfinite(at_s) and at_s > 0 else 0.0
        if late_s > 0:
            self.late_pauses += 1
            self.pause_lateness_s = late_s
            log.warning("drone %d %s: %s applied %.0f ms late", self.number, self.stage.name, "continue" if resume else "pause", 1000 * late_s)
        return MavResult.ACCEPTED, max(0, round(1000 * late_s))

    def _report_show_clock(self) -> None:
        """SHOW_CLK_*: the show clock's last ramp, for a station that takes the show over."""
        for name, value in P.ramp_to_params(self.show_clock.ramps[-1] if self.show_clock.ramps else None).items():
            self.params.put(name, value)

    def load_landing(self, data: bytes) -> None:
        """Keep the landing file (accepted while armed) until ACTIVATE_LANDING names it, or refuse it;
        ignored once a landing is activated."""
        if self._landing_at_s is not None:
            log.warning("drone %d %s: landing file written while landing, ignored", self.number, self.stage.name)
            return
        try:
            program, header = load_show_program(data, self.autopilot.show_transform)
        except ShowLoadError as exc:
            log.warning("drone %d %s: landing file refused: %s", self.number, self.stage.name, exc)
            self.landing = None
            return
        self.landing = program, header.show_id

    def load_landing_bundle(self, data: bytes) -> None:
        """Keep the landing bundle (``fleet.landing_bundle``, checked as a whole; its landings are decoded
        only when ACTIVATE_LANDING names one), or refuse it (counted); ignored once a landing is activated."""
        if self._landing_at_s is not None:
            log.warning("drone %d %s: landing bundle written while landing, ignored", self.number, self.stage.name)
            return
        self._damaged_landings.clear()
        try:
            self.bundle = LandingBundle.decode(data)
        except BundleError as exc:
            self.bundle = None
            self.bundle_refusals += 1
            log.warning("drone %d %s: landing bundle refused: %s", self.number, self.stage.name, exc)

    def _landing_named(self, show_id: int) -> tuple[ShowProgram, int] | None:
        """The landing of ``show_id``: the landing file written at landing time, else the bundle's (of the show
        loaded), decoded now; None without one, or when the bundle's is damaged (refused, counted once)."""
        if self.landing is not None and self.landing[1] == show_id:
            return self.landing
        bundle = self.bundle
        if bundle is None or self.loaded is None or bundle.show_id != self.loaded.show_id or show_id in self._damaged_landings:
            return None
        data = bundle.file(show_id)
        if data is None:
            return None
        try:
            program, header = load_show_program(data, self.autopilot.show_transform)
            if header.show_id != show_id:
                raise ShowLoadError(f"its file is of show {header.show_id:#010x}")
        except ShowLoadError as exc:
            self._damaged_landings.add(show_id)
            self.bundle_refusals += 1
            log.warning("drone %d %s: landing %#010x of the bundle refused: %s", self.number, self.stage.name, show_id, exc)
            return None
        return program, show_id

    def request_landing(self, show_id: int, at_s: float) -> tuple[MavResult, int]:
        """ACTIVATE_LANDING: fly the landing of ``show_id`` (the landing file, else the bundle's) from elapsed
        time ``at_s`` (past: at once), where the show is paused at rest on the landing's first point. Returns
        the result and how late it applies (ms). TEMPORARILY_REJECTED without that landing (or with a damaged
        one); DENIED when not flying the show or not paused at its start by then; a repeat is ACCEPTED."""
        if self._landing_at_s is not None:  # a repeat says again how late the first one was applied
            same = self.landing is not None and self.landing[1] == show_id
            return (MavResult.ACCEPTED, self._landing_late_ms) if same else (MavResult.DENIED, 0)
        if not self._flying_show():
            return MavResult.DENIED, 0
        landing = self._landing_named(show_id)
        if landing is None:
            return MavResult.TEMPORARILY_REJECTED, 0
        now_s = self.autopilot.gps_time_s() - self._show_start_s
        start_s = max(at_s, now_s) if math.isfinite(at_s) else now_s
        held_at = self.program.setpoint(float(self.show_clock.show_time(start_s)))[0]
        at_rest = self.show_clock.paused(start_s) and self.show_clock.rate(start_s)[0] < LANDING_REST_RATE
        if not at_rest or np.linalg.norm(held_at - landing[0].first_point) > LANDING_START_TOLERANCE_M:
            return MavResult.DENIED, 0
        self.landing = landing
        self._landing_at_s = start_s
        self._landing_late_ms = max(0, round(1000 * (now_s - at_s))) if math.isfinite(at_s) else 0
        return MavResult.ACCEPTED, self._landing_late_ms

    def _begin_landing(self) -> None:
        """From the named instant on, the landing file is the trajectory flown, on its own show clock."""
        self._show_program, self.program = self.program, self.landing[0]
        self._show_start_s += self._landing_at_s
        self.show_clock = ShowClock()
        self._pause_named_s = -math.inf
        log.info("drone %d %s: flying the landing file", self.number, self.stage.name)

    def _flying_show(self) -> bool:
        """Flying the show's trajectory (paused or not): what a pause can act on."""
        return (
            self.stage in _SHOW_STAGES and self._hold_point is None and self.program is not None
            and self.autopilot.activity == Activity.TRACKING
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
            program, header = load_show_program(data, self.autopilot.show_transform)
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
        """Restart: disarmed, stage IDLE, volatile parameters cleared (and the landing bundle forgotten: the
        endpoint loads both stored files again); the show file and the persistent parameters stay. In the air
        the motors stop: it falls."""
        self.disarm()
        if not self.motor_failed:
            self.stage = ShowStage.IDLE
        self._hold_point = None
        self._show_start_s = 0.0
        self.landing = self._landing_at_s = self.bundle = None
        self.params.reboot()

    # ---- flight -------------------------------------------------------------------------------
    def _hold_at(self, point: np.ndarray) -> None:
        self._hold_point = np.asarray(point, dtype=np.float64)
        self.autopilot.track(self._hold_point, _NOT_SET, _NOT_SET)

    def land(self) -> None:
        """Leave whatever it does and descend vertically; it disarms on touchdown."""
        if self.airborne and not self.motor_failed:
            self.autopilot.land()
            self.stage = ShowStage.LANDING

    def disarm(self) -> None:
        self.armed = False
        if self.stage in (ShowStage.WAITING, ShowStage.LANDED):
            self.stage = ShowStage.IDLE
        if self.airborne and not self.motor_failed:
            self.autopilot.stop_motors()

    def fail_motor(self) -> None:
        """The autopilot lost a motor: it falls (or stays on the ground), keeps talking and reports ERROR."""
        self.motor_failed = True
        self.stage = ShowStage.ERROR
        if not self.airborne:
            self.armed = False

    def on_touchdown(self) -> None:
        """The autopilot reached the ground after landing or falling."""
        if self._show_program is not None:  # the show file is what flies next
            self.program, self._show_program, self.landing, self._landing_at_s = self._show_program, None, None, None
        if self.motor_failed:
            self.armed = False
            return
        self.stage = ShowStage.LANDED
        self.armed = False

    def tick(self, gps_time_s: float | None = None) -> None:
        """Advance the stage machine and send the setpoint for GPS time ``gps_time_s`` (default: the
        autopilot's GNSS time now). A simulator gives the time its physics step belongs to, so that a
        drone ticked late in a long step gets the setpoint of the step, not of the moment it was ticked."""
        self.gps_time_s = self.autopilot.gps_time_s() if gps_time_s is None else gps_time_s
        if self.motor_failed:
            return
        stage = self.stage
        if stage == ShowStage.IDLE and self.armed and self._show_ready():
            self.stage = ShowStage.WAITING
        elif stage == ShowStage.WAITING:
            self._wait_for_start()
        elif stage in _SHOW_STAGES and self._hold_point is None:
            self._fly_show()
        elif stage == ShowStage.RTL and self.autopilot.activity == Activity.LANDING:
            self.stage = ShowStage.LANDING
        elif stage == ShowStage.TAKEOFF and self._hold_point is not None:
            if abs(self.position[2] - self._hold_point[2]) < 0.2:
                self.stage = ShowStage.HOLD

    def next_instant_gps_s(self) -> float | None:
        """GPS time of the next instant the show names after the last tick (its start, a pause or continue
        ramp's start, a landing's activation), or None: a loop ticking on a schedule can tick at it as well."""
        if self.stage == ShowStage.WAITING:
            start_s = self.params.start_time_gps_s()
            instants = [] if start_s is None else [start_s]
        elif self.stage in _SHOW_STAGES:
            instants = [self._show_start_s + ramp.start_s for ramp in self.show_clock.ramps]
            if self._landing_at_s is not None and self._show_program is None:
                instants.append(self._show_start_s + self._landing_at_s)
        else:
            return None
        return min((t for t in instants if t > self.gps_time_s), default=None)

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
            self._pause_named_s = -math.inf
            self._report_show_clock()
            self._rtk_lost_at_s = None
            self.stage = ShowStage.TAKEOFF
            self._fly_show()

    def _fly_show(self) -> None:
        """Setpoints of the trajectory at the show clock's time (position, velocity and acceleration
        scaled by its rate: a = p'' rate^2 + p' d(rate)/dt)."""
        if self._landing_at_s is not None and self._show_program is None and self.gps_time_s - self._show_start_s >= self._landing_at_s:
            self._begin_landing()
        program = self.program
        elapsed_s = self.gps_time_s - self._show_start_s
        t = float(self.show_clock.show_time(elapsed_s))
        autopilot = self.autopilot
        if autopilot.activity == Activity.LANDING:
            return
        if self.battery_pct < BATTERY_LOW_PCT or not program.inside_fence(self.position):
            log.warning("drone %d %s: failsafe, landing (battery %.0f %%)", self.number, self.stage.name, self.battery_pct)
            self.land()
            return
        self._pause_on_rtk_loss(elapsed_s)
        if t >= program.duration_s:
            ground_z = autopilot.ground_z
            on_ground = self.position[2] - ground_z < GROUND_TOLERANCE_M
            if on_ground and program.last_point[2] - ground_z < GROUND_TOLERANCE_M:
                autopilot.stop_motors()
                self.on_touchdown()
            else:
                self.land()
            return
        position, velocity, acceleration = program.setpoint(t)
        rate, rate_change = self.show_clock.rate(elapsed_s)
        autopilot.track(position, velocity * rate, acceleration * rate**2 + velocity * rate_change)
        landing = self._show_program is not None
        self.stage = ShowStage.HOLD if self.show_clock.paused(elapsed_s) else ShowStage.LANDING if landing else program.stage_at(t)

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
            self._report_show_clock()
            log.warning("drone %d %s: no RTK fixed for %.0f s and no pause from the station: paused on its own",
                        self.number, self.stage.name, RTK_LOSS_PAUSE_FALLBACK_S)
