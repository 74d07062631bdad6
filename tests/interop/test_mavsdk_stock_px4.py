"""MAVSDK 4 (in-process) drives the simulated stock PX4 as an onboard agent drives a real one.

Each test makes one MAVSDK instance; keep this file at 16 or fewer (MAVSDK can crash at exit beyond).
Truth comes from the simulator's physics, never from what the model reports.
"""

from __future__ import annotations

import asyncio

import numpy as np
import pytest

pytest.importorskip("mavsdk.asyncio")

from mavsdk.asyncio.autopilot import Autopilot
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.offboard import OffboardAsync
from mavsdk.asyncio.plugins.param import ParamAsync
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync
from mavsdk.plugins.offboard import OffboardError
from mavsdk.plugins.telemetry import FixType, FlightMode, LandedState

from sitl.faults import LinkFaults
from sitl.physics import FlightMode as PhysicsMode
from sitl.stock.px4 import Px4Mode

from stock_helpers import assert_followed, first, fly_away_and_return, follow_circle, reach_rtk_fixed, send_setpoint, stock_drone

@pytest.fixture
async def px4():
    async with stock_drone("px4") as drone:
        yield drone


async def take_off(fleet, system, altitude_m: float = 2.5) -> None:
    """Arm and take off with MAVSDK; wait until the true height is within 0.2 m of ``altitude_m`` and Hold."""
    telemetry, action = TelemetryAsync(system), ActionAsync(system)
    await first(telemetry.subscribe_health(), 5.0, lambda h: h.is_global_position_ok and h.is_armable)
    await action.arm()
    await action.takeoff()
    await fleet.wait_until(lambda f: abs(f.world.physics.position[0, 2] - altitude_m) < 0.2, 15.0)
    assert await first(telemetry.subscribe_flight_mode(), 5.0, lambda m: m == FlightMode.HOLD) == FlightMode.HOLD


async def test_discovery_and_telemetry_of_a_px4_on_the_ground(px4):
    fleet, system = px4
    assert await system.autopilot_type() == Autopilot.PX4
    telemetry = TelemetryAsync(system)
    lat0, lon0, alt0 = fleet.origin
    position = await first(telemetry.subscribe_position())
    assert abs(position.latitude_deg - lat0) < 1e-4 and abs(position.longitude_deg - lon0) < 1e-4
    home = await first(telemetry.subscribe_home(), 10.0)
    assert abs(home.latitude_deg - lat0) < 1e-6 and abs(home.absolute_altitude_m - alt0) < 0.01
    origin = await telemetry.get_gps_global_origin()
    assert abs(origin.latitude_deg - lat0) < 1e-6 and abs(origin.altitude_m - alt0) < 0.01
    assert (await first(telemetry.subscribe_gps_info())).fix_type == FixType.FIX_3D
    battery = await first(telemetry.subscribe_battery())
    assert 90.0 <= battery.remaining_percent <= 100.0
    assert await first(telemetry.subscribe_landed_state()) == LandedState.ON_GROUND
    assert await first(telemetry.subscribe_flight_mode()) == FlightMode.HOLD
    assert not await first(telemetry.subscribe_armed())


async def test_rtk_fixed_once_mavsdk_sends_real_rtcm(px4):
    fleet, system = px4
    await reach_rtk_fixed(fleet, system)


async def test_params_in_px4_encoding_and_takeoff_to_mis_takeoff_alt_then_land_and_auto_disarm(px4):
    fleet, system = px4
    param = ParamAsync(system)
    assert await param.get_param_float("COM_OF_LOSS_T") == pytest.approx(1.0)
    await param.set_param_int("COM_OBL_RC_ACT", 4)
    assert fleet.vehicles[0].params["COM_OBL_RC_ACT"] == 4
    action, telemetry = ActionAsync(system), TelemetryAsync(system)
    await action.set_takeoff_altitude(4.0)  # MAVSDK writes MIS_TAKEOFF_ALT
    assert fleet.vehicles[0].params["MIS_TAKEOFF_ALT"] == 4.0
    await take_off(fleet, system, 4.0)
    assert await first(telemetry.subscribe_in_air(), 5.0, lambda a: a)
    await action.land()
    await fleet.wait_until(lambda f: f.world.physics.mode[0] == PhysicsMode.GROUND, 15.0)
    assert await first(telemetry.subscribe_landed_state(), 5.0, lambda s: s == LandedState.ON_GROUND) == LandedState.ON_GROUND
    # COM_DISARM_LAND (2 s) after touchdown
    assert await first(telemetry.subscribe_armed(), 5.0, lambda armed: not armed) is False


async def test_offboard_needs_setpoints_then_follows_a_moving_position_velocity_acceleration_setpoint(px4):
    fleet, system = px4
    offboard = OffboardAsync(system)
    with pytest.raises(OffboardError, match="NO_SETPOINT_SET"):
        await offboard.start()
    await take_off(fleet, system)
    assert_followed(await follow_circle(fleet, offboard))
    telemetry = TelemetryAsync(system)
    assert await first(telemetry.subscribe_flight_mode(), 5.0, lambda m: m == FlightMode.OFFBOARD) == FlightMode.OFFBOARD
    await offboard.stop()
    assert await first(telemetry.subscribe_flight_mode(), 5.0, lambda m: m == FlightMode.HOLD) == FlightMode.HOLD


async def test_offboard_loss_holds_for_com_fail_act_t_then_lands_by_com_obl_rc_act(px4):
    fleet, system = px4
    param = ParamAsync(system)
    await param.set_param_int("COM_OBL_RC_ACT", 4)  # Land
    await param.set_param_float("COM_FAIL_ACT_T", 1.0)
    await take_off(fleet, system)
    offboard = OffboardAsync(system)
    vehicle = fleet.vehicles[0]
    target = fleet.world.physics.position[0] + (2.0, 0.0, 0.0)
    await send_setpoint(offboard, target, np.zeros(3), np.zeros(3))
    await offboard.start()
    await fleet.wait_until(lambda f: np.linalg.norm(f.world.physics.position[0] - target) < 0.1, 10.0)
    loop = asyncio.get_running_loop()
    vehicle.shaper.faults = LinkFaults(loss_up=1.0)  # the agent's setpoints stop reaching the autopilot
    cut_s = loop.time()
    await fleet.wait_until(lambda f: vehicle.nav_mode == Px4Mode.HOLD, 3.0)
    held_after_s = loop.time() - cut_s
    await fleet.wait_until(lambda f: vehicle.mode == Px4Mode.LAND, 3.0)
    land_after_s = loop.time() - cut_s
    assert 0.9 <= held_after_s <= 1.3, f"held {held_after_s:.2f} s after the loss (COM_OF_LOSS_T 1 s)"
    assert 1.9 <= land_after_s <= 2.4, f"landing {land_after_s:.2f} s after the loss (+ COM_FAIL_ACT_T 1 s)"
    assert np.linalg.norm(fleet.world.physics.position[0, :2] - target[:2]) < 0.2  # it held, then landed in place
    await fleet.wait_until(lambda f: f.world.physics.mode[0] == PhysicsMode.GROUND, 10.0)


async def test_return_to_launch_at_rtl_return_alt_lands_at_home(px4):
    fleet, system = px4
    await ActionAsync(system).set_return_to_launch_altitude(6.0)  # MAVSDK writes RTL_RETURN_ALT
    await take_off(fleet, system)
    await fly_away_and_return(fleet, system, 6.0)
