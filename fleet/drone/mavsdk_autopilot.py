"""A stock PX4 or ArduPilot Copter under the drone-side core, flown through MAVSDK (the onboard agent's autopilot).

It implements ``fleet.drone.autopilot.Autopilot`` on MAVSDK's in-process C library (the ``mavsdk``
package): telemetry subscriptions keep the latest state (MAVSDK calls them on its own thread),
requests that wait for an acknowledgement run on one worker thread in order, and setpoints go out
at once through MAVSDK's Offboard plugin (SET_POSITION_TARGET_LOCAL_NED in MAV_FRAME_LOCAL_NED).

Local frame: ENU metres around the autopilot's EKF origin (GPS_GLOBAL_ORIGIN), which is also the
origin of its LOCAL_POSITION_NED; setpoints are turned to NED on the way out.

When the real autopilot is armed: not when the station arms the drone (that may be minutes before
the GPS start, and PX4 disarms by itself after COM_DISARM_PRFLT, ArduPilot after DISARM_DELAY), but
``arm_for_start``, which the agent calls a moment before the GPS start time: PX4 gets a setpoint where
it stands, is armed and put in offboard; ArduPilot is put in GUIDED (MAVSDK's offboard start) and
armed. When its setpoint first climbs, ArduPilot gets NAV_TAKEOFF to ``TAKEOFF_ALTITUDE_M`` (it takes
no position target on the ground), and the show's targets take over once it is airborne. A drone
that missed that moment is launched the same way at its first show setpoint.

Its watchdog (a thread, so that it runs while the event loop is stuck): while MAVSDK resends the
last setpoint by itself every 50 ms, a setpoint loop that has not ticked for ``SETPOINT_STALL_S``
would leave the drone on a stale setpoint, so the watchdog stops offboard, which
puts the autopilot in Hold (PX4) or Loiter (ArduPilot); it stays there (``Activity.HOLDING``) until
the station lands or returns it.
"""

from __future__ import annotations

import asyncio
import base64
import json
import logging
import math
import threading
import time
from collections import deque
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor

import numpy as np
from mavsdk.autopilot import Autopilot as AutopilotType
from mavsdk.component_type import ComponentType
from mavsdk.connection_result import ConnectionResult
from mavsdk.logging import LogLevel, log_subscribe
from mavsdk.mavsdk import Configuration, Mavsdk
from mavsdk.plugins.action import Action
from mavsdk.plugins.mavlink_direct import MavlinkDirect
from mavsdk.plugins.offboard import AccelerationNed, Offboard, PositionNedYaw, VelocityNedYaw
from mavsdk.plugins.param import Param
from mavsdk.plugins.rtk import RtcmData, Rtk
from mavsdk.plugins.telemetry import FlightMode, LandedState, Telemetry

from fleet import geo, gpstime
from fleet.drone.autopilot import Activity, FixType
from fleet.drone.show_program import FrameTransform, show_to_local
from fleet.gnss_clock import GnssClockEstimate

log = logging.getLogger(__name__)
mavsdk_log = logging.getLogger("mavsdk")
_LOG_LEVELS = {LogLevel.DEBUG: logging.DEBUG, LogLevel.INFO: logging.INFO, LogLevel.WARN: logging.WARNING, LogLevel.ERROR: logging.ERROR}

AGENT_SYSTEM_ID = 254
"""The agent's own MAVLink system id towards its autopilot (MAVSDK's, as a companion computer, component 195):
none of droneshow's drones has it (their autopilots' ids are 1-250) nor do ground stations by default (255).
ArduPilot counts the heartbeats of its SYSID_MYGCS (4.7: MAV_GCS_SYSID) for its GCS failsafe, so the crew sets
that to this id; MAVSDK's own default, 1, is drone 1's autopilot, whose other components' heartbeats would then
keep the failsafe from ever catching a dead agent."""
CONNECT_TIMEOUT_S = 30.0
"""How long to wait for the autopilot's first heartbeat, its EKF origin and its GNSS time."""
REQUEST_RETRIES = 3
SETPOINT_STALL_S = 0.25
"""The watchdog stops offboard when the setpoint loop has not ticked (``loop_ticked``) for this long
while setpoints stream (six periods of the core's 25 Hz loop; MAVSDK would resend the last one meanwhile)."""
WATCHDOG_PERIOD_S = 0.05
SPACING_SAMPLES = 100_000
LINK_TIMEOUT_S = 1.0
"""No LOCAL_POSITION_NED for this long: the link to the autopilot counts as lost (it streams at ``POSITION_RATE_HZ``)."""
POSITION_RATE_HZ = 10.0
CLOCK_MESSAGES = ("SYSTEM_TIME", "ATTITUDE")
"""The autopilot's messages whose time_boot_ms places its boot clock on the companion's monotonic clock
(SYSTEM_TIME also carries its GNSS time against that boot clock, with no delay in between)."""
MAX_ORIGIN_DISTANCE_M = 5000.0
"""The show origin must be this close to the EKF origin: the rigid map between them is flat-earth."""
ORIGIN_REFRESH_S = 5.0
ORIGIN_MOVED_M = 0.1
"""The EKF origin may move this far between loading the show and arming."""
TAKEOFF_ALTITUDE_M = 1.0
"""ArduPilot's NAV_TAKEOFF (param7) when its setpoint first climbs; its first position target ends the climb."""
TAKEOFF_CLIMB_M = 0.02
"""ArduPilot's setpoint counts as climbing once this far above the show's first setpoint of the flight (not
above the GNSS's idea of the ground, nor by a velocity that a fitted trajectory may show at rest): a drone
lifted early, whose row has not started, would be set down again by its land detector."""
TAKEOFF_LOOKAHEAD_S = 0.04
"""ArduPilot's NAV_TAKEOFF goes at the instant its setpoint is predicted (from its velocity and acceleration) to climb
past TAKEOFF_CLIMB_M within this long, one setpoint period, rather than at the first tick after it: the rows of a
takeoff start at any instant (the demo's every 0.5 s), the ticks every 40 ms, and that up-to-a-period wait, different
from row to row, was most of ArduPilot's start spread."""
LAUNCH_MAX_HEIGHT_M = 3.0
"""A setpoint on the ground launches only when it is at most this high above the ground: a launch that
comes late (e.g. after a refused arming) must not fly straight up into a show already under way."""
UNKNOWN_ACCURACY_M = 99.0
"""The GNSS accuracy reported before (or without) the autopilot's own figure."""
_ZERO = np.zeros(3)
GROUNDED_M = 0.3
"""Below this height above the ground a motor stop is a landing (which disarms on touchdown)."""
_FIX_TYPES = {3: FixType.FIX_3D, 4: FixType.FIX_3D, 5: FixType.RTK_FLOAT, 6: FixType.RTK_FIXED}


def _enu_ned(v: np.ndarray) -> tuple[float, float, float]:
    """(3,) ENU as (north, east, down), or the reverse: the same swap."""
    return float(v[1]), float(v[0]), -float(v[2])


class MavsdkAutopilot:
    """The autopilot at ``url`` (a MAVSDK connection URL, e.g. ``serial:///dev/ttyAMA0:921600``), reached as MAVLink
    system ``own_system_id``; ``await start()`` first."""

    def __init__(self, url: str, own_system_id: int = AGENT_SYSTEM_ID) -> None:
        self.url = url
        self.own_system_id = own_system_id
        self.kind = AutopilotType.UNKNOWN
        self.system_id = 0
        self._mavsdk: Mavsdk | None = None
        self._requests = ThreadPoolExecutor(max_workers=1, thread_name_prefix="mavsdk-requests")
        # latest telemetry, written by MAVSDK's callback thread (one reference assignment each)
        self._local = np.zeros(3)
        self._velocity = np.zeros(3)
        self._geodetic = np.zeros(3)
        self._position_heard_s = -math.inf
        self._fix = FixType.NO_FIX
        self._satellites = 0
        self._accuracy_m = (UNKNOWN_ACCURACY_M, UNKNOWN_ACCURACY_M)
        self._battery = (100.0, 0.0, 0.0)  # percent, A, mAh
        self._armed = False
        self._landed = LandedState.UNKNOWN
        self._mode = FlightMode.UNKNOWN
        self._setpoint_yaw_deg = 0.0  # heading held through a flight: the one at its launch
        self._clock = GnssClockEstimate()  # the autopilot's boot and GNSS clocks on the monotonic clock (MAVSDK's thread)
        self._gps_minus_monotonic_s: float | None = None  # GPS time - monotonic (s), from _clock
        self._ground_z = 0.0
        self.origin: tuple[float, float, float] | None = None
        """The EKF origin (lat deg, lon deg, alt m): where the local frame is anchored."""
        self._show_origin: tuple[float, float, float] | None = None
        self._origin_at_load: tuple[float, float, float] | None = None
        # the setpoint loop, as seen by the watchdog
        self._streaming = False  # offboard setpoints are being sent (MAVSDK resends the last one)
        self._launched = False  # a launch was begun in this flight (telemetry shows the arming up to 1 s later)
        self._takeoff_due = False  # ArduPilot armed: NAV_TAKEOFF when its setpoint first climbs
        self._takeoff_base_z: float | None = None  # the first show setpoint's height in this flight
        self._start_hold: np.ndarray | None = None  # armed for the start: where it holds until the show's first setpoint
        self._disarm_sent = False
        self.held_by_watchdog = False
        self.launch_failure: str | None = None
        self._last_tick_s = time.monotonic()
        self._watchdog_stop = threading.Event()
        self._watchdog: threading.Thread | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._origin_task: asyncio.Task | None = None
        self.rtcm_too_long = 0  # RTCM frames MAVSDK cannot carry in one GPS_RTCM_DATA sequence
        self.setpoint_spacing_s: deque[float] = deque(maxlen=SPACING_SAMPLES)
        """Time (s) between consecutive setpoints handed to MAVSDK (its I/O thread sends each at once), within a stream."""
        self._last_sent_s = -math.inf

    # ---- life cycle ----------------------------------------------------------------------------
    async def start(self, timeout_s: float = CONNECT_TIMEOUT_S) -> None:
        """Connect, subscribe, and wait for the EKF origin and the GNSS time; TimeoutError after ``timeout_s``,
        RuntimeError when the autopilot's system id is the agent's own."""
        self._loop = asyncio.get_running_loop()
        log_subscribe(_to_logging)
        configuration = Configuration.create_with_component_type(ComponentType.COMPANION_COMPUTER)
        configuration.system_id = self.own_system_id
        self._mavsdk = Mavsdk(configuration)
        connected = self._mavsdk.add_any_connection(self.url)  # opens the port or socket at once
        if connected != ConnectionResult.SUCCESS:
            raise ConnectionError(f"cannot open {self.url}: {connected.name}")
        system = await self._request(self._mavsdk.first_autopilot, timeout_s)
        if system is None:
            raise TimeoutError(f"no autopilot heartbeat on {self.url} within {timeout_s:.0f} s")
        self.kind = system.autopilot_type()
        self.system_id = system.get_system_id()
        if self.system_id == self.own_system_id:
            raise RuntimeError(f"the autopilot has system id {self.system_id}, the agent's own: give the agent another")
        self._telemetry, self._action = Telemetry(system), Action(system)
        self._offboard, self._rtk, self._param = Offboard(system), Rtk(system), Param(system)
        self._direct = MavlinkDirect(system)
        self._subscribe()
        await self._ask_rates()
        async with asyncio.timeout(timeout_s):
            while self._gps_minus_monotonic_s is None or not math.isfinite(self._position_heard_s):
                await asyncio.sleep(0.05)
            self.origin = await self.read_origin()
        self._ground_z = float(self._local[2])
        self._origin_task = self._loop.create_task(self._follow_origin())
        self._watchdog = threading.Thread(target=self._watch, name="setpoint-watchdog", daemon=True)
        self._watchdog.start()
        log.info("autopilot %s on %s: EKF origin %.7f %.7f %.2f m", self.kind.name, self.url, *self.origin)

    async def close(self) -> None:
        if self._origin_task is not None:
            self._origin_task.cancel()
        self._watchdog_stop.set()
        if self._watchdog is not None:
            await asyncio.to_thread(self._watchdog.join, 2 * WATCHDOG_PERIOD_S + 1.0)
        self._requests.shutdown(wait=False, cancel_futures=True)
        if self._mavsdk is not None:  # destroying waits for requests still pending in MAVSDK: not on the loop
            mavsdk, self._mavsdk = self._mavsdk, None
            await asyncio.to_thread(mavsdk.destroy)

    async def set_params(self, params: dict[str, int | float]) -> None:
        """Write autopilot parameters (an int goes as an integer parameter, a float as a real one);
        RuntimeError naming the first one the autopilot refuses."""
        for name, value in params.items():
            setter = self._param.set_param_int if isinstance(value, int) else self._param.set_param_float
            try:
                await self._request(setter, name, value)
            except Exception as exc:  # noqa: BLE001 - MAVSDK's ParamError, whatever its reason
                raise RuntimeError(f"autopilot parameter {name}={value}: {exc}") from None
            log.info("autopilot %s: %s = %s", self.kind.name, name, value)

    async def _follow_origin(self) -> None:
        """Read the EKF origin again every ORIGIN_REFRESH_S while disarmed (an estimator reset may move it)."""
        while True:
            await asyncio.sleep(ORIGIN_REFRESH_S)
            if self._armed or self._launched:
                continue
            try:  # on its own thread: a slow answer must not hold up the launch's requests behind it
                origin = await asyncio.to_thread(self._telemetry.get_gps_global_origin)
                self.origin = float(origin.latitude_deg), float(origin.longitude_deg), float(origin.altitude_m)
            except Exception as exc:  # noqa: BLE001 - kept: the last origin read stands until a read succeeds
                log.info("autopilot: EKF origin not read (%s)", exc)

    async def read_origin(self) -> tuple[float, float, float]:
        """GPS_GLOBAL_ORIGIN, asked for (MAVSDK's request, retried)."""
        origin = await self._request(self._telemetry.get_gps_global_origin)
        return float(origin.latitude_deg), float(origin.longitude_deg), float(origin.altitude_m)

    async def _request(self, call: Callable, *args):
        """A blocking MAVSDK call on the request thread (in order with the others), up to REQUEST_RETRIES times."""
        for attempt in range(REQUEST_RETRIES):
            try:
                return await self._loop.run_in_executor(self._requests, call, *args)
            except Exception as exc:  # noqa: BLE001 - MAVSDK's errors share no base class worth naming
                if attempt == REQUEST_RETRIES - 1:
                    raise
                log.warning("autopilot: %s failed (%s), retrying", getattr(call, "__name__", call), exc)

    async def _ask_rates(self) -> None:
        t = self._telemetry
        for rate_setter in (t.set_rate_position_velocity_ned, t.set_rate_position):
            try:
                await self._request(rate_setter, POSITION_RATE_HZ)
            except Exception as exc:  # noqa: BLE001 - a rate it refuses leaves its default
                log.info("autopilot: rate request refused: %s", exc)

    def _subscribe(self) -> None:
        t = self._telemetry
        t.subscribe_position_velocity_ned(self._on_local)
        t.subscribe_position(self._on_position)
        t.subscribe_gps_info(self._on_gps_info)
        t.subscribe_raw_gps(self._on_raw_gps)
        t.subscribe_battery(self._on_battery)
        t.subscribe_armed(self._on_armed)
        t.subscribe_landed_state(lambda state, _: setattr(self, "_landed", state))
        t.subscribe_flight_mode(lambda mode, _: setattr(self, "_mode", mode))
        for name in CLOCK_MESSAGES:
            self._direct.subscribe_message(name, self._on_clock_message)

    # ---- telemetry callbacks (MAVSDK's thread) -----------------------------------------------------
    def _on_local(self, pv, _user) -> None:
        p, v = pv.position, pv.velocity
        self._local = np.array([p.east_m, p.north_m, -p.down_m])
        self._velocity = np.array([v.east_m_s, v.north_m_s, -v.down_m_s])
        self._position_heard_s = time.monotonic()
        if self._landed == LandedState.ON_GROUND and not self._armed:
            self._ground_z = float(self._local[2])

    def _on_armed(self, armed, _user) -> None:
        if self._armed and not armed:
            self.held_by_watchdog = False
        self._armed = bool(armed)

    def _on_position(self, position, _user) -> None:
        self._geodetic = np.array([position.latitude_deg, position.longitude_deg, position.absolute_altitude_m])

    def _on_gps_info(self, info, _user) -> None:
        self._satellites = int(info.num_satellites)
        self._fix = _FIX_TYPES.get(int(info.fix_type), FixType.NO_FIX)  # MAVSDK's FixType has GPS_FIX_TYPE's values

    def _on_raw_gps(self, raw, _user) -> None:
        self._accuracy_m = tuple(
            float(a) if math.isfinite(a) and 0 < a < UNKNOWN_ACCURACY_M else UNKNOWN_ACCURACY_M
            for a in (raw.horizontal_uncertainty_m, raw.vertical_uncertainty_m)
        )  # fmt: skip

    def _on_battery(self, battery, _user) -> None:
        remaining, current, consumed_ah = (float(x) for x in (battery.remaining_percent, battery.current_battery_a, battery.capacity_consumed_ah))
        self._battery = (
            remaining if math.isfinite(remaining) else self._battery[0],
            current if math.isfinite(current) else 0.0,
            1000.0 * consumed_ah if math.isfinite(consumed_ah) else 0.0,
        )  # fmt: skip

    def _on_clock_message(self, message, _user) -> None:
        """A SYSTEM_TIME or ATTITUDE, as MAVSDK hands it over (late by its delivery delay, never early)."""
        self._add_clock_sample(message, time.monotonic())

    def _add_clock_sample(self, message, received_s: float) -> None:
        """Into the minimum-delay estimate (``fleet.gnss_clock``): the least delayed of the last messages places
        the boot clock; SYSTEM_TIME's GNSS time against the boot clock does not depend on delivery at all."""
        try:
            fields = json.loads(message.fields_json)
            boot_s = float(fields["time_boot_ms"]) * 1e-3
            unix_s = float(fields.get("time_unix_usec", 0)) * 1e-6
        except (ValueError, KeyError, TypeError):
            return
        clock = self._clock
        clock.add(unix_s, boot_s, received_s)
        gnss_minus_boot_s = clock.gnss_minus_boot_s
        if gnss_minus_boot_s is not None:
            unix_now_s = received_s - clock.boot_instant_s + gnss_minus_boot_s
            self._gps_minus_monotonic_s = float(gpstime.unix_to_gps(unix_now_s)) - received_s

    # ---- state ---------------------------------------------------------------------------------
    @property
    def link_lost(self) -> bool:
        """No position from the autopilot for LINK_TIMEOUT_S."""
        return time.monotonic() - self._position_heard_s > LINK_TIMEOUT_S

    @property
    def position(self) -> np.ndarray:
        return self._local

    @property
    def velocity(self) -> np.ndarray:
        return self._velocity

    @property
    def estimate(self) -> np.ndarray:
        return self._local

    @property
    def geodetic(self) -> np.ndarray:
        return self._geodetic

    @property
    def ground_z(self) -> float:
        return self._ground_z

    @property
    def activity(self) -> Activity:
        if not self._armed:
            return Activity.GROUND if self._landed in (LandedState.ON_GROUND, LandedState.UNKNOWN) else Activity.FALLING
        if self._mode == FlightMode.LAND or self._landed == LandedState.LANDING:
            return Activity.LANDING
        if self._mode == FlightMode.RETURN_TO_LAUNCH:
            return Activity.RETURNING
        if self._landed == LandedState.ON_GROUND:
            return Activity.GROUND
        if self._mode == FlightMode.OFFBOARD and not self.held_by_watchdog:
            return Activity.TRACKING
        return Activity.HOLDING

    @property
    def fix_type(self) -> FixType:
        return FixType.NO_FIX if self.link_lost else self._fix

    @property
    def gnss_accuracy_m(self) -> tuple[float, float]:
        return self._accuracy_m

    @property
    def satellites(self) -> int:
        return self._satellites

    @property
    def battery_pct(self) -> float:
        return self._battery[0]

    @property
    def current_a(self) -> float:
        return self._battery[1]

    @property
    def consumed_mah(self) -> float:
        return self._battery[2]

    def gps_time_s(self) -> float:
        return time.monotonic() + self._gps_minus_monotonic_s

    def arming_refusal(self) -> str | None:
        if self.link_lost:
            return "no autopilot link"
        if self._fix < FixType.FIX_3D:
            return "autopilot has no 3D fix"
        if self._armed or self._landed not in (LandedState.ON_GROUND, LandedState.UNKNOWN):
            return "autopilot armed or in the air"
        if self.origin is None or self._show_origin is None:
            return "no EKF origin or no show"
        if _distance_m(self.origin, self._origin_at_load) > ORIGIN_MOVED_M:
            return "EKF origin moved since the show loaded"
        distance = _distance_m(self.origin, self._show_origin)
        if distance > MAX_ORIGIN_DISTANCE_M:
            return f"show origin {distance / 1000:.0f} km from EKF origin"
        return None

    def show_transform(self, origin: tuple[float, float, float], heading_deg: float) -> FrameTransform:
        self._show_origin, self._origin_at_load = tuple(origin), self.origin
        return show_to_local(self.origin, origin, heading_deg)

    # ---- requests ------------------------------------------------------------------------------
    def arm_for_start(self) -> None:
        """Arm on the ground and hold where it stands, on setpoints (PX4 offboard, ArduPilot GUIDED), so that the
        start itself only has to move: the agent calls this at each tick from ``ARM_LEAD_S`` before the GPS start
        time until the start. The first call arms; the later ones send the same hold again, so that until the start
        too the autopilot hears the setpoint loop at its rate rather than MAVSDK's copies every 50 ms."""
        if self._launched:
            if self._start_hold is not None and self._streaming and not self.held_by_watchdog and not self.link_lost:
                self._send_setpoint(self._start_hold, _ZERO, _ZERO)
            return
        if self._armed or self.link_lost or self.activity != Activity.GROUND:
            return
        self._launched = True
        self._hold_launch_yaw()
        self._start_hold = self._local.copy()
        self._send_setpoint(self._start_hold, _ZERO, _ZERO)
        self._loop.create_task(self._launch())

    def disarm_on_ground(self) -> None:
        """Disarm an autopilot armed on the ground that the core no longer wants armed (a start cancelled)."""
        if self._armed and self.activity == Activity.GROUND and not self._disarm_sent:
            self._disarm_sent = True
            self._stop_streaming_quietly()
            self._send(self._action.disarm)

    def track(self, position: np.ndarray, velocity: np.ndarray, acceleration: np.ndarray) -> None:
        """Send the setpoint now; the first one of a flight, on the ground, launches (arms, offboard or GUIDED)."""
        if self.held_by_watchdog or self.link_lost or self.launch_failure is not None:
            return
        if self.activity in (Activity.LANDING, Activity.RETURNING, Activity.FALLING):
            return
        self._start_hold = None
        launch = not self._launched and not self._armed
        if launch and position[2] - self._ground_z > LAUNCH_MAX_HEIGHT_M:
            return
        if launch:
            self._hold_launch_yaw()
        self._send_setpoint(position, velocity, acceleration)
        if launch:
            self._launched = True
            self._loop.create_task(self._launch())
        if self._takeoff_due:  # ArduPilot takes off when its setpoint first climbs (its row may start later)
            if self._takeoff_base_z is None:
                self._takeoff_base_z = float(position[2])
            gap_m = float(position[2]) - self._takeoff_base_z - TAKEOFF_CLIMB_M
            due_in_s = _time_to_rise(gap_m, float(velocity[2]), float(acceleration[2]))
            if due_in_s is not None and due_in_s <= TAKEOFF_LOOKAHEAD_S:
                self._takeoff_due = False
                self._loop.create_task(self._take_off(due_in_s))

    def _hold_launch_yaw(self) -> None:
        yaw_deg = float(self._telemetry.attitude_euler().yaw_deg)  # the latest ATTITUDE MAVSDK holds, no request
        self._setpoint_yaw_deg = yaw_deg if math.isfinite(yaw_deg) else 0.0

    def _send_setpoint(self, position: np.ndarray, velocity: np.ndarray, acceleration: np.ndarray) -> None:
        north, east, down = _enu_ned(position)
        vn, ve, vd = _enu_ned(velocity)
        an, ae, ad = _enu_ned(acceleration)
        self._offboard.set_position_velocity_acceleration_ned(
            PositionNedYaw(north, east, down, self._setpoint_yaw_deg), VelocityNedYaw(vn, ve, vd, self._setpoint_yaw_deg),
            AccelerationNed(an, ae, ad),
        )  # fmt: skip
        sent_s = time.monotonic()
        if sent_s - self._last_sent_s < 1.0:
            self.setpoint_spacing_s.append(sent_s - self._last_sent_s)
        self._last_sent_s = sent_s
        self._streaming = True

    async def _launch(self) -> None:
        """Arm and hand control to the setpoints (PX4: arm, offboard; ArduPilot: GUIDED, arm, and its
        NAV_TAKEOFF due when the setpoint first climbs: it takes no position target on the ground)."""
        self._disarm_sent = False
        self._takeoff_due = self.kind == AutopilotType.ARDUPILOT
        self._takeoff_base_z = None
        try:
            if self.kind == AutopilotType.ARDUPILOT:
                await self._request(self._offboard.start)  # GUIDED
                await self._request(self._action.arm)
                await self._request(self._action.set_takeoff_altitude, TAKEOFF_ALTITUDE_M)  # now, not when its climb is due
            else:
                await self._request(self._action.arm)
                await self._request(self._offboard.start)
            log.info("autopilot %s: armed, following setpoints", self.kind.name)
        except Exception as exc:  # noqa: BLE001 - any refusal ends the launch the same way
            self._launch_refused(exc)

    async def _take_off(self, after_s: float) -> None:
        await asyncio.sleep(after_s)
        try:
            await self._request(self._action.takeoff)
        except Exception as exc:  # noqa: BLE001
            self._launch_refused(exc)

    def _launch_refused(self, exc: Exception) -> None:
        self.launch_failure = str(exc)[:80]
        log.warning("autopilot %s: launch refused: %s", self.kind.name, exc)
        self._stop_streaming()

    def land(self) -> None:
        self._end_flight()
        self._send(self._action.land)

    def return_home(self) -> None:
        self._end_flight()
        self._send(self._action.return_to_launch)

    def stop_motors(self) -> None:
        """On the ground (or just above it) a landing, which disarms on touchdown; in the air a kill: it falls."""
        self._end_flight()
        if self._local[2] - self._ground_z < GROUNDED_M:
            self._send(self._action.land)
        else:
            self._send(self._action.kill)

    def feed_rtcm(self, data: bytes) -> None:
        try:
            self._rtk.send_rtcm_data(RtcmData(base64.b64encode(data).decode("ascii")))
        except Exception:  # noqa: BLE001 - e.g. a frame longer than one GPS_RTCM_DATA sequence
            self.rtcm_too_long += 1

    def _send(self, call: Callable) -> None:
        """A request that the core does not wait for; a failure is logged."""
        task = self._loop.create_task(self._request(call))
        task.add_done_callback(lambda t: t.cancelled() or t.exception() is None or log.warning("autopilot: %s", t.exception()))

    def _end_flight(self) -> None:
        """The core ends the flight (land, return, motors off): the next show's setpoints launch again.
        Until then a drone its autopilot disarmed (e.g. its land detector) is not launched a second time."""
        self._launched = self._takeoff_due = False
        self._start_hold = None
        self.launch_failure = None
        self._stop_streaming_quietly()

    def _stop_streaming_quietly(self) -> None:
        """The autopilot is given another mode: MAVSDK stops resending once its heartbeat leaves offboard."""
        self._streaming = False

    def _stop_streaming(self) -> None:
        self._streaming = False
        try:
            self._offboard.stop()  # stops MAVSDK's resending, and asks for Hold / Loiter
        except Exception as exc:  # noqa: BLE001
            log.warning("autopilot: offboard stop: %s", exc)

    # ---- watchdog (its own thread) ---------------------------------------------------------------
    def loop_ticked(self) -> None:
        """The setpoint loop calls this every tick (whether or not it sends a setpoint): the watchdog's food."""
        self._last_tick_s = time.monotonic()

    def _watch(self) -> None:
        while not self._watchdog_stop.wait(WATCHDOG_PERIOD_S):
            stalled_s = time.monotonic() - self._last_tick_s
            if self._streaming and not self.held_by_watchdog and stalled_s > SETPOINT_STALL_S:
                self.held_by_watchdog = True
                log.error("autopilot %s: setpoint loop stalled for %.2f s: stopping offboard (hold)", self.kind.name, stalled_s)
                self._stop_streaming()


def _to_logging(level: LogLevel, message: str, file: str | None, line: int) -> bool:
    """MAVSDK's own log lines go to the ``mavsdk`` logger instead of its coloured stdout."""
    mavsdk_log.log(_LOG_LEVELS.get(level, logging.INFO), "%s", message)
    return True


def _time_to_rise(gap_m: float, velocity_mps: float, acceleration_mps2: float) -> float | None:
    """Seconds until a height ``gap_m`` below (negative) a threshold, moving at ``velocity_mps`` and
    ``acceleration_mps2`` (up positive), reaches it: 0 when above it already, None when it never does."""
    if gap_m >= 0:
        return 0.0
    if abs(acceleration_mps2) < 1e-9:
        return -gap_m / velocity_mps if velocity_mps > 0 else None
    discriminant = velocity_mps**2 - 2 * acceleration_mps2 * gap_m
    if discriminant < 0:
        return None
    roots = ((-velocity_mps + sign * math.sqrt(discriminant)) / acceleration_mps2 for sign in (1, -1))
    return min((t for t in roots if t > 0), default=None)


def _distance_m(a: tuple[float, float, float], b: tuple[float, float, float]) -> float:
    """Horizontal distance (m) between two WGS84 points."""
    east, north, _ = geo.geodetic_to_show(np.array(a), b, 0.0)
    return float(math.hypot(east, north))
