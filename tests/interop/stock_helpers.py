"""What the MAVSDK tests of the stock-autopilot models share: one drone with MAVSDK as its peer,
waiting on telemetry, real RTCM, and a moving setpoint streamed as an onboard agent streams it."""

from __future__ import annotations

import asyncio
import base64
import math
from contextlib import asynccontextmanager
from pathlib import Path

import numpy as np
from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.offboard import OffboardAsync
from mavsdk.asyncio.plugins.rtk import RtkAsync
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync
from mavsdk.plugins.offboard import AccelerationNed, PositionNedYaw, VelocityNedYaw
from mavsdk.plugins.rtk import RtcmData
from mavsdk.plugins.telemetry import FixType

from fleet.mavlink.rtcm import RtcmStreamParser
from sitl.fleet import SimFleet
from sitl.gnss import GnssConfig
from sitl.physics import FlightMode

RTCM_CAPTURE = Path(__file__).resolve().parents[1] / "data" / "rtcm" / "pygpsdata-RTCM3.log"
FAST_RTK = GnssConfig(float_after_s=0.3, fixed_after_s=1.0, silence_s=2.0)
DISCOVERY_TIMEOUT_S = 10.0
SETPOINT_RATE_HZ = 25.0


@asynccontextmanager
async def stock_drone(autopilot: str, **fleet_options):
    """(fleet, MAVSDK system) for one simulated stock-autopilot drone; MAVSDK sends to its port."""
    async with SimFleet(1, gcs=("127.0.0.1", 9), gnss=FAST_RTK, autopilot=autopilot, **fleet_options) as fleet:
        port = fleet.endpoints[0][1]
        async with Mavsdk(Configuration.create_with_component_type(ComponentType.COMPANION_COMPUTER)) as sdk:
            await sdk.add_any_connection(f"udpout://127.0.0.1:{port}")
            system = await sdk.first_autopilot(timeout_s=DISCOVERY_TIMEOUT_S)
            assert system is not None, f"MAVSDK did not discover the simulated {autopilot}"
            yield fleet, system


async def first(generator, timeout_s: float = 5.0, predicate=lambda item: True):
    """The first item of an async generator that satisfies ``predicate``; TimeoutError after ``timeout_s``."""
    async with asyncio.timeout(timeout_s):
        async for item in generator:
            if predicate(item):
                return item


def rtcm_frames() -> list[bytes]:
    """The CRC-valid RTCM3 frames of the recorded capture that fit one GPS_RTCM_DATA sequence."""
    return [frame.raw for frame in RtcmStreamParser().feed(RTCM_CAPTURE.read_bytes()) if len(frame.raw) <= 720]


async def feed_rtcm(system, period_s: float = 0.05) -> None:
    """Send the capture through MAVSDK's Rtk plugin, over and over (cancel to stop)."""
    rtk = RtkAsync(system)
    frames = rtcm_frames()
    while True:
        for frame in frames:
            await rtk.send_rtcm_data(RtcmData(base64.b64encode(frame).decode()))
            await asyncio.sleep(period_s)


class Circle:
    """A horizontal circle around ``centre`` (3,) world ENU, entered at its east-most point:
    position, velocity and acceleration (each (3,) ENU) at ``t`` seconds."""

    def __init__(self, centre: np.ndarray, radius_m: float, omega_radps: float) -> None:
        self.centre = np.asarray(centre, dtype=np.float64)
        self.radius_m = radius_m
        self.omega = omega_radps

    def state(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        r, w = self.radius_m, self.omega
        c, s = math.cos(w * t), math.sin(w * t)
        position = self.centre + (r * c, r * s, 0.0)
        velocity = np.array([-r * w * s, r * w * c, 0.0])
        return position, velocity, -w * w * (position - self.centre)


async def send_setpoint(offboard: OffboardAsync, position: np.ndarray, velocity: np.ndarray, acceleration: np.ndarray) -> None:
    """One SET_POSITION_TARGET_LOCAL_NED (position + velocity + acceleration) from ENU vectors."""
    e, n, u = position.tolist()
    ve, vn, vu = velocity.tolist()
    ae, an, au = acceleration.tolist()
    await offboard.set_position_velocity_acceleration_ned(
        PositionNedYaw(n, e, -u, 0.0), VelocityNedYaw(vn, ve, -vu, 0.0), AccelerationNed(an, ae, -au)
    )


STALL_PERIODS, STALL_RECOVERY_S = 2, 0.5
"""Samples this soon after the sender itself ran STALL_PERIODS periods late (a starved test process,
not the autopilot) are not measured."""


async def fly_circle(fleet, offboard: OffboardAsync, circle: Circle, duration_s: float, settle_s: float) -> np.ndarray:
    """Stream ``circle`` at SETPOINT_RATE_HZ against absolute time for ``duration_s``; return the distances
    (m) between the physics' true position and the circle at the instant that position belongs to
    (the last physics step, ``fleet.physics_gps_s``), one per setpoint sent after ``settle_s``.

    At least half the samples must have been measured (see STALL_RECOVERY_S)."""
    loop = asyncio.get_running_loop()
    period_s = 1.0 / SETPOINT_RATE_HZ
    start = loop.time()
    tick = 0
    stalled_at = -math.inf
    errors = []
    while (elapsed := loop.time() - start) < duration_s:
        if elapsed - tick * period_s > STALL_PERIODS * period_s:  # late: skip what was missed, measure again once recovered
            stalled_at = elapsed
            tick = int(elapsed / period_s)
        await send_setpoint(offboard, *circle.state(elapsed))
        truth_elapsed = elapsed - (fleet.world.clock.true_gps_s() - fleet.physics_gps_s)
        if truth_elapsed > settle_s and elapsed - stalled_at > STALL_RECOVERY_S:
            errors.append(float(np.linalg.norm(fleet.world.physics.position[0] - circle.state(truth_elapsed)[0])))
        tick += 1
        await asyncio.sleep(max(0.0, start + tick * period_s - loop.time()))
    expected = (duration_s - settle_s) * SETPOINT_RATE_HZ
    assert len(errors) >= expected / 2, f"only {len(errors)} of {expected:.0f} samples measured: the test process was starved"
    return np.array(errors)


async def reach_rtk_fixed(fleet, system) -> None:
    """Feed the recorded RTCM through MAVSDK until its gps_info says RTK fixed; every frame got through intact."""
    feeder = asyncio.create_task(feed_rtcm(system))
    try:
        gps = await first(TelemetryAsync(system).subscribe_gps_info(), 10.0, lambda g: g.fix_type == FixType.RTK_FIXED)
    finally:
        feeder.cancel()
    assert gps.fix_type == FixType.RTK_FIXED
    parser = fleet.vehicles[0].rtcm_parser
    assert parser.good_frames > 0 and parser.bad_frames == 0


async def fly_away_and_return(fleet, system, return_height_m: float) -> None:
    """From a hover: offboard 8 m east and 4 m north, then MAVSDK's return_to_launch; the true track climbs
    to ``return_height_m`` above home, lands within 0.3 m of home, and the autopilot disarms."""
    offboard = OffboardAsync(system)
    physics = fleet.world.physics
    away = physics.position[0] + (8.0, 4.0, 0.0)
    await send_setpoint(offboard, away, np.zeros(3), np.zeros(3))
    await offboard.start()
    await fleet.wait_until(lambda f: np.linalg.norm(physics.position[0] - away) < 0.2, 10.0)
    await ActionAsync(system).return_to_launch()
    home = physics.home[0]
    await fleet.wait_until(lambda f: physics.position[0, 2] > home[2] + return_height_m - 0.2, 10.0)
    await fleet.wait_until(lambda f: physics.mode[0] == FlightMode.GROUND, 30.0)
    assert np.linalg.norm(physics.position[0, :2] - home[:2]) < 0.3
    assert await first(TelemetryAsync(system).subscribe_armed(), 5.0, lambda armed: not armed) is False


FOLLOW_P95_M, FOLLOW_MAX_M = 0.10, 0.50
"""Distance between the true position and a moving pos+vel+acc setpoint (3 m circle at 2.4 m/s) that 95 %
of the samples, and all of them, stay within. The margin over the model's own error covers a setpoint that
MAVSDK's thread sends late on a loaded machine (the model, like PX4, takes a setpoint as meant for its arrival)."""


def assert_followed(errors: np.ndarray) -> None:
    p95, worst = float(np.percentile(errors, 95)), float(errors.max())
    assert p95 < FOLLOW_P95_M and worst < FOLLOW_MAX_M, f"followed the circle within {p95:.3f} m (p95), {worst:.3f} m (max)"


async def follow_circle(fleet, offboard: OffboardAsync) -> np.ndarray:
    """From a hover: start ``offboard`` (GUIDED on ArduPilot) on a 3 m circle at 0.8 rad/s through the hover
    point, stream it for 8 s; the errors (m) of the true position after 3 s. MAVSDK keeps resending the
    last setpoint while ``offboard`` lives."""
    circle = Circle(fleet.world.physics.position[0] - (3.0, 0.0, 0.0), 3.0, 0.8)
    await send_setpoint(offboard, *circle.state(0.0))
    await offboard.start()
    return await fly_circle(fleet, offboard, circle, duration_s=8.0, settle_s=3.0)
