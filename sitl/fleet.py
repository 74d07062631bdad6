"""A simulated fleet: N drones on their own UDP ports in one asyncio loop, one physics task.

    async with SimFleet(4, gcs=("127.0.0.1", 14550)) as fleet:
        fleet.endpoints  # [("127.0.0.1", port), ...]

Drone k listens on ``base_port + k`` (an ephemeral port each when ``base_port`` is 0) and has
system id ``k % 250 + 1``. Takeoff spots are show-frame points (origin, heading) or a grid.
"""

from __future__ import annotations

import asyncio
import logging
import math
from collections import deque

import numpy as np

from sitl.faults import FaultPlan
from sitl.gnss import GnssConfig
from sitl.physics import Airframe, FleetPhysics
from sitl.recorder import TruthRecorder
from sitl.stock import AUTOPILOTS, setpoint_arrivals, stream_scheduler
from sitl.vehicle import SimVehicle
from sitl.world import World, show_to_world

log = logging.getLogger(__name__)

HOST = "127.0.0.1"
DEFAULT_ORIGIN = (47.397742, 8.545594, 488.0)  # lat deg, lon deg, alt m
DEFAULT_GRID_SPACING_M = 3.0
PHYSICS_RATE_HZ = 25.0
TELEMETRY_TICK_S = 0.01  # telemetry goes out in batches every 10 ms
LAG_HISTORY_S = 600.0


def grid_takeoff(n: int, spacing_m: float) -> np.ndarray:
    """(n, 3) takeoff spots on a square grid, row by row along +x, z = 0."""
    columns = max(1, math.ceil(math.sqrt(n)))
    k = np.arange(n)
    return np.column_stack([(k % columns) * spacing_m, (k // columns) * spacing_m, np.zeros(n)]).astype(np.float64)


class SimFleet:
    """N simulated drones sharing one physics step, one telemetry scheduler and one recorder.

    ``stream_rates_hz`` overrides the default telemetry rates by message id (``fleet.drone.streams``).
    ``record=False`` keeps no ground truth (``recorder`` is None), for long runs without ``--record``.
    ``lag_samples_s`` holds how late each of the last ten minutes of physics ticks ran.
    The physics keeps real time whatever the step rate: each step advances it to the true GPS
    time of that step (``physics_gps_s``), so a starved process flies coarser, never slower.
    ``first_drone`` makes this fleet drones first_drone.. of a larger show (one shard of it):
    their ports, system ids and fault entries follow the show-wide drone number.
    ``autopilot`` ("px4" or "ardupilot", ``sitl.stock``) makes every drone behave on MAVLink as that
    stock autopilot instead of running droneshow's firmware; ``firmware="skybrush"`` (``sitl.skybrush``)
    makes every drone an ArduPilot Copter running Skybrush's show firmware. Stock autopilots take
    ``gcs=None``: no ground station, they stream to the peers that talk to them.
    """

    def __init__(
        self,
        n: int,
        gcs: tuple[str, int] | None = (HOST, 14550),
        base_port: int = 0,
        takeoff: np.ndarray | float = DEFAULT_GRID_SPACING_M,
        origin: tuple[float, float, float] = DEFAULT_ORIGIN,
        heading_deg: float = 0.0,
        faults: FaultPlan | None = None,
        signing_key: bytes | None = None,
        airframe: Airframe = Airframe(),
        gnss: GnssConfig = GnssConfig(),
        rate_hz: float = PHYSICS_RATE_HZ,
        stream_rates_hz: dict[int, float] | None = None,
        record: bool = True,
        first_drone: int = 0,
        seed: int = 0,
        autopilot: str | None = None,
        firmware: str = "droneshow",
    ) -> None:
        if n < 1:
            raise ValueError(f"a fleet needs at least one drone, got {n}")
        if firmware not in ("droneshow", "skybrush") or (firmware == "skybrush" and autopilot is not None):
            raise ValueError(f"firmware {firmware!r} with autopilot {autopilot!r}: skybrush runs on its own ArduPilot model")
        spots = grid_takeoff(n, float(takeoff)) if np.isscalar(takeoff) else np.asarray(takeoff, dtype=np.float64)
        if spots.shape != (n, 3):
            raise ValueError(f"takeoff must be ({n}, 3), got {spots.shape}")
        self.n = n
        self.gcs = gcs
        self.base_port = base_port
        self.takeoff_show = spots
        self.origin = origin
        self.heading_deg = heading_deg
        self.faults = faults or FaultPlan()
        self.signing_key = signing_key
        self.airframe = airframe
        self.gnss = gnss
        self.dt_s = 1.0 / rate_hz
        self.stream_rates_hz = stream_rates_hz
        self.record = record
        self.first_drone = first_drone
        self.seed = seed
        self.autopilot = autopilot
        self.firmware = firmware
        self.vehicles: list[SimVehicle] = []
        self.endpoints: list[tuple[str, int]] = []
        self.world: World | None = None
        self.recorder: TruthRecorder | None = None
        self.physics_gps_s = 0.0  # the true GPS time the physics state belongs to
        self.lag_samples_s: deque[float] = deque(maxlen=round(LAG_HISTORY_S * rate_hz))
        self._tasks: list[asyncio.Task] = []
        self._alive = np.ones(n, dtype=bool)
        self._transports: list[asyncio.DatagramTransport] = []

    async def __aenter__(self) -> "SimFleet":
        try:
            await self.start()
        except BaseException:
            await self.close()
            raise
        return self

    async def __aexit__(self, *exc_info) -> None:
        await self.close()

    async def start(self) -> None:
        loop = asyncio.get_running_loop()
        ground = show_to_world(self.origin, self.origin, self.heading_deg).apply(self.takeoff_show)
        physics = FleetPhysics(ground, self.airframe, seed=self.seed)
        world = World(physics, self.origin, self.gnss, stream_rates_hz=self.stream_rates_hz, seed=self.seed)
        vehicle_class = SimVehicle
        if self.autopilot is not None:
            vehicle_class = AUTOPILOTS[self.autopilot]
            world.scheduler = stream_scheduler(self.n, world.loop_time(), self.stream_rates_hz, seed=self.seed)
        if self.firmware == "skybrush":
            from sitl import skybrush

            vehicle_class = skybrush.SkybrushVehicle
            world.scheduler = skybrush.stream_scheduler(self.n, world.loop_time(), self.stream_rates_hz, seed=self.seed)
        self.world = world
        self.physics_gps_s = world.clock.true_gps_s()
        self.recorder = TruthRecorder(self.origin, self.dt_s) if self.record else None
        for k in range(self.n):
            number = self.first_drone + k
            vehicle = vehicle_class(k, world, self.gcs, self.faults.for_drone(number), self.signing_key, number)
            port = self.base_port + number if self.base_port else 0
            transport, _ = await loop.create_datagram_endpoint(lambda v=vehicle: v, local_addr=(HOST, port))
            self._transports.append(transport)
            self.vehicles.append(vehicle)
            self.endpoints.append((HOST, vehicle.port))
        self._tasks = [
            asyncio.create_task(self._every(self.dt_s, self.step, record_lag=True), name="sitl-physics"),
            asyncio.create_task(self._every(TELEMETRY_TICK_S, self.send_due_telemetry), name="sitl-telemetry"),
        ]

    async def close(self) -> None:
        for task in self._tasks:
            task.cancel()
        await asyncio.gather(*self._tasks, return_exceptions=True)
        self._tasks.clear()
        for transport in self._transports:
            transport.close()
        self._transports.clear()
        if self.recorder is not None and self.autopilot is not None:
            self.recorder.extra.update(setpoint_arrivals(self.vehicles))

    async def _every(self, period_s: float, work, record_lag: bool = False) -> None:
        """Run ``work()`` every ``period_s`` on an absolute schedule; the physics task records loop lag.

        Ticks missed while behind are skipped, not run back to back, and a late tick is followed by
        a pause of a quarter period, so that a step slower than its period still leaves the loop to
        the other tasks. The work catches up by itself (physics by elapsed time, telemetry by deadlines).
        """
        loop = asyncio.get_running_loop()
        deadline = loop.time() + period_s
        while True:
            await asyncio.sleep(max(0.0, deadline - loop.time()))
            if record_lag:
                self.lag_samples_s.append(loop.time() - deadline)
            try:
                work()
            except Exception:  # noqa: BLE001 - one bad step must not stop every drone
                log.exception("sitl fleet: %s failed", getattr(work, "__name__", work))
            deadline = max(deadline + period_s, loop.time() + period_s / 4)

    def step(self) -> None:
        """One step: physics up to the true GPS time now (in steps of at most ``dt_s``, following the
        setpoints of the last step), touchdowns, estimates, record, then firmware (new setpoints)."""
        world = self.world
        true_gps = world.clock.true_gps_s()
        elapsed_s = max(0.0, true_gps - self.physics_gps_s)
        self.physics_gps_s = true_gps
        for k in np.nonzero(world.physics.advance(elapsed_s, self.dt_s))[0]:
            self.vehicles[k].on_touchdown()
        world.refresh_estimates(elapsed_s)
        if self.recorder is not None:
            stages = np.fromiter((v.stage for v in self.vehicles), dtype=np.uint8, count=self.n)
            self.recorder.sample(true_gps, world.physics.position, stages)
        sim_time = world.sim_time_s()
        for vehicle in self.vehicles:
            vehicle.advance(true_gps, sim_time, elapsed_s)
        self._alive = np.fromiter((v.alive for v in self.vehicles), dtype=bool, count=self.n)

    def send_due_telemetry(self) -> None:
        """Send every stream message that is due (run more often than physics, so each batch is small)."""
        world = self.world
        for k, msg_id in world.scheduler.pop_due(world.loop_time(), self._alive):
            self.vehicles[k].send_stream(msg_id)

    async def wait_until(self, predicate, timeout_s: float) -> None:
        """Wait (polling each physics step) until ``predicate(fleet)`` holds; TimeoutError after ``timeout_s``."""
        async with asyncio.timeout(timeout_s):
            while not predicate(self):
                await asyncio.sleep(self.dt_s)
