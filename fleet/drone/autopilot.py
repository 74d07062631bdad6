"""The autopilot interface under the drone-side core: what the core reads from and asks of the flight controller.

The core (``fleet.drone.core.DroneCore``) decides *what* to fly: the stage machine, arming rules, the
show clock and its pause, failsafes. An autopilot flies it. Two implementations exist: the simulated
one on the fleet physics (``sitl.autopilot.SimAutopilot``) and a stock PX4 or ArduPilot flown through
MAVSDK by the onboard agent. Neither the core nor the ground station knows which one is below.

Frames: positions and setpoints are ENU metres in the autopilot's *local frame* (east, north, up
around a local origin that the autopilot chooses: the simulated fleet's origin, or the real
autopilot's EKF origin). ``show_transform`` maps a show frame into it.
"""

from __future__ import annotations

from enum import IntEnum
from typing import Protocol

import numpy as np

from fleet.drone.show_program import FrameTransform


class FixType(IntEnum):
    """MAVLink GPS_FIX_TYPE values the core distinguishes."""

    NO_FIX = 1
    FIX_3D = 3
    RTK_FLOAT = 5
    RTK_FIXED = 6


class Activity(IntEnum):
    """What the autopilot is doing, as far as the core is concerned."""

    GROUND = 0  # on the ground, motors off or idle
    TRACKING = 1  # following the core's setpoints (offboard / GUIDED / the simulator's tracker)
    LANDING = 2  # descending to land where it is, on its own
    RETURNING = 3  # returning to its home on its own (it lands there)
    FALLING = 4  # motors stopped in the air
    HOLDING = 5  # holding where it is on its own (its hold or loiter mode), not following the core's setpoints


class Autopilot(Protocol):
    """A flight controller under the core. Calls never block: an implementation that talks to real
    hardware queues the request and reports its effect through the state properties."""

    @property
    def position(self) -> np.ndarray:
        """Best position (3,), local ENU metres (the simulator's truth; a real autopilot's estimate)."""

    @property
    def velocity(self) -> np.ndarray:
        """Velocity (3,), local ENU m/s."""

    @property
    def estimate(self) -> np.ndarray:
        """Position (3,), local ENU metres, as the GNSS/EKF reports it (what telemetry tells the station)."""

    @property
    def geodetic(self) -> np.ndarray:
        """``estimate`` as latitude deg, longitude deg, altitude m (WGS84), (3,)."""

    @property
    def ground_z(self) -> float:
        """Height (m, local frame) of the ground at the drone's home."""

    @property
    def activity(self) -> Activity: ...

    @property
    def fix_type(self) -> FixType: ...

    @property
    def gnss_accuracy_m(self) -> tuple[float, float]:
        """1-sigma horizontal and vertical accuracy (m) of the GNSS fix."""

    @property
    def satellites(self) -> int: ...

    @property
    def battery_pct(self) -> float: ...

    @property
    def current_a(self) -> float: ...

    @property
    def consumed_mah(self) -> float: ...

    def arming_refusal(self) -> str | None:
        """Why the autopilot's own checks would refuse to arm now (at most 40 characters), or None."""

    def gps_time_s(self) -> float:
        """The GNSS receiver's GPS time now (s since the GPS epoch)."""

    def show_transform(self, origin: tuple[float, float, float], heading_deg: float) -> FrameTransform:
        """The rigid map from the show frame (WGS84 ``origin``, ``heading_deg``) into the local frame."""

    def track(self, position: np.ndarray, velocity: np.ndarray, acceleration: np.ndarray) -> None:
        """Follow this setpoint (local ENU m, m/s, m/s^2) until the next one; sent every core tick while tracking."""

    def land(self) -> None:
        """Descend and land where it is; the autopilot disarms on touchdown."""

    def return_home(self) -> None:
        """Fly to above home at the present height, then land there."""

    def stop_motors(self) -> None:
        """Disarm now: on the ground it stays there, in the air it falls (the core does this only when told to)."""

    def feed_rtcm(self, data: bytes) -> None:
        """RTCM3 corrections (whole, CRC-checked frames) for the GNSS receiver."""
