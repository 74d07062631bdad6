"""The simulated autopilot under the drone-side core: row ``index`` of the fleet physics, its GNSS receiver and battery.

It implements ``fleet.drone.autopilot.Autopilot`` on ``sitl.world.World``: setpoints go into the
physics arrays, the position loop and the landing are the physics', and the GNSS fix follows the
RTCM corrections it is fed.
"""

from __future__ import annotations

import numpy as np

from fleet.drone.autopilot import Activity, FixType
from fleet.drone.show_program import FrameTransform
from sitl.gnss import GnssReceiver
from sitl.physics import FlightMode

DRAIN_FLYING_PCT_PER_MIN = 4.0
DRAIN_IDLE_PCT_PER_MIN = 0.1
HOVER_CURRENT_A, IDLE_CURRENT_A = 12.0, 0.5
RTL_ARRIVED_M = 0.5
GROUNDED_M = 0.3  # below this height above the ground, stopped motors leave the drone where it is
_ACTIVITY = {FlightMode.GROUND: Activity.GROUND, FlightMode.TRACK: Activity.TRACKING,
             FlightMode.LAND: Activity.LANDING, FlightMode.FALL: Activity.FALLING}  # fmt: skip


class SimAutopilot:
    """Row ``index`` of ``world``; ``extra_drain_pct_per_min`` and ``clock_offset_s`` come from the fault plan."""

    def __init__(self, index: int, world, clock_offset_s: float = 0.0, extra_drain_pct_per_min: float = 0.0) -> None:
        self.index = index
        self.world = world
        self.gnss = GnssReceiver(world.gnss_config, clock_offset_s)
        self.fix_type = FixType.FIX_3D
        self.battery_pct = 100.0
        self.consumed_mah = 0.0
        self.extra_drain_pct_per_min = extra_drain_pct_per_min
        self._returning = False

    # ---- state ---------------------------------------------------------------------------------
    @property
    def position(self) -> np.ndarray:
        """True position (3,), world ENU metres."""
        return self.world.physics.position[self.index]

    @property
    def velocity(self) -> np.ndarray:
        return self.world.physics.velocity[self.index]

    @property
    def estimate(self) -> np.ndarray:
        return self.world.estimate[self.index]

    @property
    def geodetic(self) -> np.ndarray:
        return self.world.geodetic[self.index]

    @property
    def ground_z(self) -> float:
        return float(self.world.physics.ground_z[self.index])

    @property
    def activity(self) -> Activity:
        activity = _ACTIVITY[int(self.world.physics.mode[self.index])]
        return Activity.RETURNING if activity == Activity.TRACKING and self._returning else activity

    @property
    def gnss_accuracy_m(self) -> tuple[float, float]:
        return self.gnss.accuracy_m(self.fix_type)

    @property
    def satellites(self) -> int:
        return self.gnss.satellites(self.fix_type)

    @property
    def current_a(self) -> float:
        return HOVER_CURRENT_A if self.activity != Activity.GROUND else IDLE_CURRENT_A

    def gps_time_s(self) -> float:
        return self.gnss.gps_time(self.world.clock.true_gps_s())

    def arming_refusal(self) -> str | None:
        return None

    def show_transform(self, origin: tuple[float, float, float], heading_deg: float) -> FrameTransform:
        return self.world.show_transform(origin, heading_deg)

    # ---- requests ------------------------------------------------------------------------------
    def track(self, position: np.ndarray, velocity: np.ndarray, acceleration: np.ndarray) -> None:
        physics, k = self.world.physics, self.index
        if physics.mode[k] == FlightMode.FALL:
            return  # motors stopped: nothing to follow a setpoint with
        self._returning = False
        physics.mode[k] = FlightMode.TRACK
        physics.setpoint_pos[k] = position
        physics.setpoint_vel[k] = velocity
        physics.setpoint_acc[k] = acceleration

    def land(self) -> None:
        self._returning = False
        if self.activity != Activity.GROUND:
            self.world.physics.mode[self.index] = FlightMode.LAND

    def return_home(self) -> None:
        if self.activity in (Activity.TRACKING, Activity.LANDING):
            self.world.physics.mode[self.index] = FlightMode.TRACK
            self._returning = True
            self._steer_home()

    def stop_motors(self) -> None:
        physics, k = self.world.physics, self.index
        self._returning = False
        if physics.mode[k] == FlightMode.GROUND:
            return
        if physics.position[k, 2] - physics.ground_z[k] < GROUNDED_M:
            physics.mode[k] = FlightMode.GROUND  # already down: nothing to fall
            physics.velocity[k] = 0.0
        else:
            physics.mode[k] = FlightMode.FALL

    def feed_rtcm(self, data: bytes) -> None:
        self.gnss.feed_rtcm(self.world.clock.true_gps_s())

    # ---- simulation ----------------------------------------------------------------------------
    def update(self, true_gps_s: float, dt_s: float) -> None:
        """One physics step of ``dt_s`` seconds: the fix, the battery, the return home."""
        fix = self.gnss.fix_type(true_gps_s)
        if fix != self.fix_type:
            self.fix_type = fix
            h, v = self.gnss.accuracy_m(fix)
            self.world.sigma_m[self.index] = (h, h, v)
        rate = DRAIN_FLYING_PCT_PER_MIN if self.activity != Activity.GROUND else DRAIN_IDLE_PCT_PER_MIN
        rate += self.extra_drain_pct_per_min
        self.battery_pct = max(0.0, self.battery_pct - rate * dt_s / 60.0)
        self.consumed_mah += self.current_a * dt_s / 3.6
        if self._returning:
            self._steer_home()

    def _steer_home(self) -> None:
        """Level to above the takeoff spot, then land."""
        physics, k = self.world.physics, self.index
        home = physics.home[k]
        physics.setpoint_pos[k] = (home[0], home[1], physics.position[k, 2])
        physics.setpoint_vel[k] = 0.0
        physics.setpoint_acc[k] = 0.0
        if float(np.hypot(*(physics.position[k, :2] - home[:2]))) < RTL_ARRIVED_M:
            self.land()
