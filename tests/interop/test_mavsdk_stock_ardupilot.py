"""MAVSDK 4 (in-process) drives the simulated stock ArduPilot Copter as an onboard agent drives a real one.

Each test makes one MAVSDK instance; keep this file at 16 or fewer (MAVSDK can crash at exit beyond).
Truth comes from the simulator's physics, never from what the model reports.
"""

from __future__ import annotations


import numpy as np
import pytest

pytest.importorskip("mavsdk.asyncio")

from mavsdk.asyncio.autopilot import Autopilot
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.offboard import OffboardAsync
from mavsdk.asyncio.plugins.param import ParamAsync
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync
from mavsdk.plugins.telemetry import FixType, FlightMode, LandedState

from sitl.faults import LinkFaults
from sitl.physics import FlightMode as PhysicsMode
from sitl.stock.ardupilot import CopterMode

from stock_helpers import assert_followed, first, fly_away_and_return, follow_circle, reach_rtk_fixed, send_setpoint, stock_drone

@pytest.fixture
async def copter():
    async with stock_drone("ardupilot") as drone:
        yield drone


async def take_off(fleet, system, altitude_m: float = 3.0) -> None:
    """MAVSDK's takeoff on ArduPilot: arm, GUIDED, NAV_TAKEOFF; wait for the true height."""
    action = ActionAsync(system)
    await first(TelemetryAsync(system).subscribe_health(), 5.0, lambda h: h.is_global_position_ok and h.is_armable)
    await action.set_takeoff_altitude(altitude_m)
    await action.arm()
    await action.takeoff()
    await fleet.wait_until(lambda f: abs(f.world.physics.position[0, 2] - altitude_m) < 0.2, 15.0)


async def test_discovery_and_telemetry_of_an_arducopter_on_the_ground(copter):
    fleet, system = copter
    assert await system.autopilot_type() == Autopilot.ARDUPILOT
    telemetry = TelemetryAsync(system)
    lat0, lon0, alt0 = fleet.origin
    position = await first(telemetry.subscribe_position())
    assert abs(position.latitude_deg - lat0) < 1e-4 and abs(position.longitude_deg - lon0) < 1e-4
    home = await first(telemetry.subscribe_home(), 10.0)
    assert abs(home.latitude_deg - lat0) < 1e-6 and abs(home.absolute_altitude_m - alt0) < 0.01
    origin = await telemetry.get_gps_global_origin()
    assert abs(origin.longitude_deg - lon0) < 1e-6
    assert (await first(telemetry.subscribe_gps_info())).fix_type == FixType.FIX_3D
    assert (await first(telemetry.subscribe_battery())).voltage_v > 14.0
    assert await first(telemetry.subscribe_landed_state()) == LandedState.ON_GROUND
    assert await first(telemetry.subscribe_flight_mode()) == FlightMode.STABILIZED


async def test_rtk_fixed_once_mavsdk_sends_real_rtcm(copter):
    fleet, system = copter
    await reach_rtk_fixed(fleet, system)


async def test_guided_takeoff_then_land_disarms_on_touchdown(copter):
    fleet, system = copter
    await take_off(fleet, system, 3.0)
    vehicle = fleet.vehicles[0]
    assert vehicle.mode == CopterMode.GUIDED
    telemetry = TelemetryAsync(system)
    assert await first(telemetry.subscribe_in_air(), 5.0, lambda a: a)
    await ActionAsync(system).land()
    assert await first(telemetry.subscribe_flight_mode(), 5.0, lambda m: m == FlightMode.LAND) == FlightMode.LAND
    await fleet.wait_until(lambda f: f.world.physics.mode[0] == PhysicsMode.GROUND, 15.0)
    assert await first(telemetry.subscribe_armed(), 5.0, lambda armed: not armed) is False


async def test_guided_follows_a_moving_position_velocity_acceleration_setpoint(copter):
    fleet, system = copter
    await take_off(fleet, system, 3.0)
    assert_followed(await follow_circle(fleet, OffboardAsync(system)))  # MAVSDK's offboard is GUIDED on ArduPilot
    assert fleet.vehicles[0].mode == CopterMode.GUIDED


async def test_guided_keeps_the_last_position_after_guid_timeout_when_the_agent_goes_silent(copter):
    fleet, system = copter
    await ParamAsync(system).set_param_float("GUID_TIMEOUT", 1.0)
    assert fleet.vehicles[0].params["GUID_TIMEOUT"] == 1.0
    await take_off(fleet, system, 3.0)
    offboard = OffboardAsync(system)
    hover = fleet.world.physics.position[0].copy()
    target = hover + (4.0, 0.0, 0.0)
    drift = np.array([1.0, 0.0, 0.0])  # the velocity feed-forward points on past the target
    await send_setpoint(offboard, target, drift, np.zeros(3))
    await offboard.start()
    fleet.vehicles[0].shaper.faults = LinkFaults(loss_up=1.0)
    vehicle = fleet.vehicles[0]
    # GUID_TIMEOUT after the last target arrived, its velocity is dropped and its position kept
    await fleet.wait_until(lambda f: vehicle.guided_target is not None and not vehicle.guided_target.has_velocity_or_acceleration, 5.0)
    await fleet.wait_until(lambda f: np.linalg.norm(f.world.physics.velocity[0]) < 0.05, 5.0)
    assert np.linalg.norm(fleet.world.physics.position[0] - target) < 0.1
    assert fleet.world.physics.mode[0] == PhysicsMode.TRACK and fleet.vehicles[0].mode == CopterMode.GUIDED


async def test_return_to_launch_at_rtl_alt_lands_at_home(copter):
    fleet, system = copter
    param = ParamAsync(system)
    await param.set_param_int("RTL_ALT", 600)  # cm
    await param.set_param_int("RTL_LOIT_TIME", 1000)  # ms
    await take_off(fleet, system, 3.0)
    await fly_away_and_return(fleet, system, 6.0)
