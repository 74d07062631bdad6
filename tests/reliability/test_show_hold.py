"""The whole show pauses in step, on RTK loss (``rtk_loss: hold``) or on the operator's ``hold``: a column
flying 2.6 m apart at 3 m/s keeps its separation, because every drone ramps the show's time to rest
at one instant and stays on its own path; stopping in place 0.2-1.2 s apart (the old hold) closed it."""

from __future__ import annotations

import asyncio
import dataclasses
from types import SimpleNamespace

import numpy as np
from scipy.spatial import cKDTree

from fleet.mavlink.link import MavlinkLink
from fleet.show_clock import PAUSE_RAMP_S
from fleet.stage import ShowStage
from gcs.assets import assets_from_plan
from gcs.flown import min_separation_m, plan_at
from gcs.show_pause import PAUSE_LEAD_S
from reliability_kit import RUN_TIMEOUT_S, forwarding_rtk, sim_columns, when_all_in_stage, workflow
from sitl.faults import RtkOutage
from sitl.fleet import DEFAULT_ORIGIN, SimFleet
from sitl.gnss import GnssConfig
from sitl.physics import Airframe

DT = 0.04
SPACING_M = 2.6  # the plan's separation, along the column
SPEED_M_S = 3.0  # the plan's speed limit: a drone stopping 0.3 s after the one ahead closes 0.9 m on it
ALTITUDE_M = 4.0
CLIMB_S, CRUISE_FROM_S = 3.0, 4.0
ON_PLAN_M = 0.15  # truth to the plan (the simulated controller tracks within a few cm)
FAST_RTK_LOSS = GnssConfig(silence_s=2.0)  # the receiver gives up on corrections after 2 s (default 5 s), to keep the test short
QUICK_LANDING = Airframe(land_speed_mps=2.5)


def _smooth_step(u: np.ndarray) -> np.ndarray:
    return 0.5 - 0.5 * np.cos(np.pi * np.clip(u, 0.0, 1.0))


def column_plan(n: int, cruise_to_s: float = 30.0):
    """A ShowPlan-shaped object: ``n`` drones in a column along x, SPACING_M apart, climb and cruise east
    together at SPEED_M_S (2 s speed ramps: 2.4 m/s^2) until ``cruise_to_s``, then land."""
    takeoff = np.zeros((n, 3))
    takeoff[:, 0] = SPACING_M * np.arange(n)
    land_from_s = cruise_to_s + 2.0
    t = np.arange(0.0, land_from_s + CLIMB_S + 0.5, DT)
    speed = SPEED_M_S * (_smooth_step((t - CRUISE_FROM_S) / 2.0) - _smooth_step((t - cruise_to_s) / 2.0))
    positions = np.repeat(takeoff[None], t.size, axis=0)
    positions[:, :, 0] += np.cumsum(speed * DT)[:, None]
    positions[:, :, 2] = ALTITUDE_M * (_smooth_step((t - 0.5) / CLIMB_S) - _smooth_step((t - land_from_s) / CLIMB_S))[:, None]
    return SimpleNamespace(
        name="test-column", show_id=0xC01, dt=DT, positions=positions,
        colors=np.full((t.size, n, 3), 255, dtype=np.uint8), takeoff=takeoff, origin=DEFAULT_ORIGIN, heading_deg=0.0,
        phases=[("takeoff", 0.0, CLIMB_S), ("show", CLIMB_S, land_from_s), ("landing", land_from_s, float(t[-1]))],
        policy={"countdown_s": 4, "abort": "land", "allow_exclude": False, "rtk_loss": "hold"},
    )  # fmt: skip


def at_rest(sim) -> bool:
    return bool(np.linalg.norm(sim.world.physics.velocity, axis=1).max() < 0.05)


def truth_until(sim, until_gps_s: float) -> dict[str, np.ndarray]:
    record = sim.recorder.arrays()
    keep = record["gps_time_s"] <= until_gps_s
    return {name: record[name][keep] for name in ("positions", "stages", "gps_time_s")}


def assert_paused_in_step(truth: dict, assets, result, flow, sim) -> None:
    """Every drone entered HOLD at the same instant, stayed on its planned path, kept the plan's separation,
    and rests where the plan is at the one show time of the station's clock; nobody was late."""
    positions, stages = truth["positions"].astype(float), truth["stages"]
    first_hold = [int(np.argmax(stages[:, k] == ShowStage.HOLD)) for k in range(stages.shape[1])]
    assert max(first_hold) - min(first_hold) <= 1, first_hold  # within one physics step (40 ms)
    airborne = np.all(positions[:, :, 2] > 1.0, axis=1)
    assert min_separation_m(positions[airborne]) >= SPACING_M - ON_PLAN_M
    slots = sim_columns(result, sim)
    for k, slot in enumerate(slots):
        off_path_m, _ = cKDTree(assets.positions[:, slot]).query(positions[:, k])
        assert off_path_m.max() < ON_PLAN_M, (k, off_path_m.max())
    pause = flow.show_clock.ramps[0]
    rest_s = float(flow.show_clock.show_time(pause.start_s + PAUSE_RAMP_S))
    planned = plan_at(assets.positions, assets.dt, np.full(len(slots), rest_s), np.array(slots))
    assert np.linalg.norm(positions[-1] - planned, axis=1).max() < ON_PLAN_M
    assert result.pause_late_ms == {}


async def test_one_drone_losing_rtk_under_hold_pauses_every_drone_in_step_and_keeps_the_separation():
    n, losing = 4, 1  # drone 1 has drone 0 SPACING_M behind it
    assets = assets_from_plan(column_plan(n))
    async with MavlinkLink(bind=("127.0.0.1", 0)) as link:
        async with SimFleet(n, gcs=link.local_address, takeoff=assets.takeoff, origin=assets.origin, gnss=FAST_RTK_LOSS,
                            airframe=QUICK_LANDING) as sim:  # fmt: skip
            async with forwarding_rtk(link):
                operator: asyncio.Queue[str] = asyncio.Queue()
                flow = workflow(link, assets, n, operator=operator)
                show = asyncio.create_task(flow.run())
                await sim.wait_until(lambda s: all(v.stage == ShowStage.SHOW for v in s.vehicles) and
                                     s.vehicles[0].gps_time_s - flow.result.start_gps_s > CRUISE_FROM_S + 1.0, RUN_TIMEOUT_S)
                vehicle = sim.vehicles[losing]
                vehicle.faults = dataclasses.replace(vehicle.faults, rtk_outages=(RtkOutage(sim.world.sim_time_s(), 60.0),))
                await when_all_in_stage(sim, ShowStage.HOLD, timeout_s=FAST_RTK_LOSS.silence_s + 5.0)
                await sim.wait_until(at_rest, PAUSE_RAMP_S + 1.0)
                truth = truth_until(sim, sim.physics_gps_s)
                operator.put_nowait("land")
                result = await asyncio.wait_for(show, RUN_TIMEOUT_S)
    assert len(result.landed) == n and result.failures == {}
    assert any("pausing the whole show" in alert for alert in result.alerts), result.alerts
    assert vehicle.fallback_pauses == 0  # the station's pause came first
    assert_paused_in_step(truth, assets, result, flow, sim)


async def test_the_operators_hold_pauses_the_show_in_step_within_the_acceleration_limit_and_continue_resumes_it():
    n = 3
    assets = assets_from_plan(column_plan(n, cruise_to_s=8.0))
    async with MavlinkLink(bind=("127.0.0.1", 0)) as link:
        async with SimFleet(n, gcs=link.local_address, takeoff=assets.takeoff, origin=assets.origin, airframe=QUICK_LANDING) as sim:
            async with forwarding_rtk(link):
                operator: asyncio.Queue[str] = asyncio.Queue()
                flow = workflow(link, assets, n, operator=operator)
                show = asyncio.create_task(flow.run())
                await sim.wait_until(lambda s: flow.result.start_gps_s is not None and
                                     s.vehicles[0].gps_time_s - flow.result.start_gps_s > CRUISE_FROM_S + 1.5, RUN_TIMEOUT_S)
                operator.put_nowait("hold")  # at full speed
                await when_all_in_stage(sim, ShowStage.HOLD, timeout_s=PAUSE_LEAD_S + 2.0)
                await sim.wait_until(at_rest, PAUSE_RAMP_S + 1.0)
                truth = truth_until(sim, sim.physics_gps_s)
                operator.put_nowait("continue")
                await when_all_in_stage(sim, ShowStage.SHOW, timeout_s=PAUSE_LEAD_S + 2.0)
                result = await asyncio.wait_for(show, RUN_TIMEOUT_S)
                record = sim.recorder.arrays()
    assert len(result.landed) == n and result.failures == {}
    assert_paused_in_step(truth, assets, result, flow, sim)
    t, positions = truth["gps_time_s"], truth["positions"].astype(float)
    velocity = np.diff(positions, axis=0) / np.diff(t)[:, None, None]
    acceleration = np.diff(velocity, axis=0) / np.diff(t)[1:, None, None]
    pausing = t[2:] > flow.result.start_gps_s + flow.show_clock.ramps[0].start_s - 0.2
    assert np.linalg.norm(acceleration[pausing], axis=2).max() < 3.5  # the ramp: <= 3.23 m/s^2 planned, 6 allowed
    # after the continue the show flew on to its end and landed by itself, as late as the pause delayed it
    delay_s = flow.show_clock.delay_s()
    landed_s = record["gps_time_s"][np.argmax(np.all(record["stages"] == ShowStage.LANDED, axis=1))] - flow.result.start_gps_s
    assert delay_s > PAUSE_RAMP_S and abs(landed_s - (assets.duration_s + delay_s)) < 1.0, (landed_s, delay_s)


async def test_a_show_paused_on_rtk_loss_continues_by_itself_once_rtk_is_back_and_lands_on_its_plan():
    # without the continue the pause lasts until the landing timeout, which lands every drone
    # vertically where it rests: here metres east of the plan's landing spots
    n, losing, outage_s = 3, 1, 3.0
    assets = assets_from_plan(column_plan(n, cruise_to_s=8.0))
    async with MavlinkLink(bind=("127.0.0.1", 0)) as link:
        async with SimFleet(n, gcs=link.local_address, takeoff=assets.takeoff, origin=assets.origin, gnss=FAST_RTK_LOSS,
                            airframe=QUICK_LANDING) as sim:  # fmt: skip
            async with forwarding_rtk(link):
                flow = workflow(link, assets, n, operator=asyncio.Queue())
                show = asyncio.create_task(flow.run())
                await sim.wait_until(lambda s: all(v.stage == ShowStage.SHOW for v in s.vehicles) and
                                     s.vehicles[0].gps_time_s - flow.result.start_gps_s > CRUISE_FROM_S + 0.5, RUN_TIMEOUT_S)
                vehicle = sim.vehicles[losing]
                vehicle.faults = dataclasses.replace(vehicle.faults, rtk_outages=(RtkOutage(sim.world.sim_time_s(), outage_s),))
                await when_all_in_stage(sim, ShowStage.HOLD, timeout_s=FAST_RTK_LOSS.silence_s + 5.0)
                result = await asyncio.wait_for(show, RUN_TIMEOUT_S)
                final = sim.world.physics.position.copy()
    assert len(result.landed) == n and result.failures == {}
    assert any("continuing the show" in alert for alert in result.alerts), result.alerts
    assert [ramp.to_rate for ramp in flow.show_clock.ramps] == [0.0, 1.0]
    slots = sim_columns(result, sim)
    planned_end = assets.positions[-1, slots]
    assert np.linalg.norm(final[:, :2] - planned_end[:, :2], axis=1).max() < 0.3  # landed where the plan lands
