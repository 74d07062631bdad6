"""What the drones of one simulated fleet share: physics, stream deadlines, clock, frame, GNSS estimates.

The world frame is ENU metres (x east, y north, z up) around the fleet origin, with no
rotation; show-frame points (rotated by a heading) are moved into it with ``show_transform``.
"""

from __future__ import annotations

import asyncio
import time

import numpy as np

from fleet import geo, gpstime
from sitl.gnss import GnssConfig, PositionNoise
from sitl.physics import FleetPhysics
from fleet.drone.show_program import FrameTransform, show_to_local
from fleet.drone.streams import StreamScheduler


class SimClock:
    """True GPS time of the simulation, from the host's UNIX clock."""

    @staticmethod
    def true_gps_s() -> float:
        return gpstime.unix_to_gps(time.time())

    @staticmethod
    def gps_to_unix(gps_s: float) -> float:
        return gpstime.gps_to_unix(gps_s)


class World:
    """Shared state of a fleet; ``estimate`` / ``geodetic`` (n, 3) are refreshed by ``refresh_estimates``."""

    def __init__(
        self,
        physics: FleetPhysics,
        origin: tuple[float, float, float],
        gnss_config: GnssConfig = GnssConfig(),
        clock: SimClock = SimClock(),
        stream_rates_hz: dict[int, float] | None = None,
        seed: int = 0,
    ) -> None:
        self.physics = physics
        self.origin = tuple(float(v) for v in origin)
        self.gnss_config = gnss_config
        self.clock = clock
        self.loop = asyncio.get_running_loop()
        self.scheduler = StreamScheduler(physics.n, self.loop.time(), stream_rates_hz, seed=seed)
        self.noise = PositionNoise(physics.n, seed=seed)
        h, v = gnss_config.noise_h_m[0], gnss_config.noise_v_m[0]
        self.sigma_m = np.tile((h, h, v), (physics.n, 1))  # each receiver's 1-sigma error now, m
        self.estimate = physics.position.copy()
        self.geodetic = self.to_geodetic(self.estimate)
        self._start_loop_s = self.loop.time()

    def loop_time(self) -> float:
        return self.loop.time()

    def sim_time_s(self) -> float:
        """Seconds since the fleet started (the time base of fault plans)."""
        return self.loop.time() - self._start_loop_s

    def to_geodetic(self, enu: np.ndarray) -> np.ndarray:
        """(n, 3) latitude deg, longitude deg, altitude m (WGS84) of world ENU points (n, 3)."""
        return geo.show_to_geodetic(enu, self.origin, 0.0)

    def show_transform(self, origin: tuple[float, float, float], heading_deg: float) -> FrameTransform:
        """The rigid map from a show frame (``origin``, ``heading_deg``) into this world frame."""
        return show_to_world(self.origin, origin, heading_deg)

    def refresh_estimates(self, dt_s: float) -> None:
        """New GNSS estimates of every drone, with errors of ``sigma_m``."""
        self.estimate = self.physics.position + self.noise.step(self.sigma_m, dt_s)
        self.geodetic = self.to_geodetic(self.estimate)


show_to_world = show_to_local
"""The rigid map from a show frame (``origin``, ``heading_deg``) into the world frame at ``world_origin``."""
