"""Under ``rtk_loss: hold`` one drone losing RTK holds the whole show, so that no one flies into it."""

from __future__ import annotations

import asyncio
import dataclasses
from types import SimpleNamespace

import numpy as np

from fleet.mavlink.link import MavlinkLink
from fleet.stage import ShowStage
from gcs.assets import assets_from_plan
from reliability_kit import RUN_TIMEOUT_S, forwarding_rtk, when_all_in_stage, workflow
from sitl.faults import RtkOutage
from sitl.fleet import DEFAULT_ORIGIN, SimFleet

DT = 0.04
SPACING_M = 4.0
SPEED_M_S = 1.2
ALTITUDE_M = 4.0
CLIMB_S, CRUISE_FROM_S, CRUISE_TO_S, LAND_FROM_S = 3.0, 4.0, 22.0, 24.0


def _smooth_step(u: np.ndarray) -> np.ndarray:
    return 0.5 - 0.5 * np.cos(np.pi * np.clip(u, 0.0, 1.0))


def column_plan(n: int):
    """A ShowPlan-shaped object: ``n`` drones in a column along x, SPACING_M apart, climb and cruise
    east together at SPEED_M_S: a drone stopping in it is flown into by the one behind in ~3 s."""
    takeoff = np.zeros((n, 3))
    takeoff[:, 0] = SPACING_M * np.arange(n)
    t = np.arange(0.0, LAND_FROM_S + CLIMB_S + 0.5, DT)
    speed = SPEED_M_S * (_smooth_step((t - CRUISE_FROM_S) / 2.0) - _smooth_step((t - CRUISE_TO_S) / 2.0))
    positions = np.repeat(takeoff[None], t.size, axis=0)
    positions[:, :, 0] += np.cumsum(speed * DT)[:, None]
    positions[:, :, 2] = ALTITUDE_M * (_smooth_step((t - 0.5) / CLIMB_S) - _smooth_step((t - LAND_FROM_S) / CLIMB_S))[:, None]
    return SimpleNamespace(
        name="test-column", show_id=0xC01, dt=DT, positions=positions,
        colors=np.full((t.size, n, 3), 255, dtype=np.uint8), takeoff=takeoff, origin=DEFAULT_ORIGIN, heading_deg=0.0,
        phases=[("takeoff", 0.0, CLIMB_S), ("show", CLIMB_S, LAND_FROM_S), ("landing", LAND_FROM_S, float(t[-1]))],
        policy={"countdown_s": 4, "abort": "land", "allow_exclude": False, "rtk_loss": "hold"},
    )  # fmt: skip


def min_separation_m(positions: np.ndarray) -> float:
    """The smallest distance between two drones over a record ``positions`` (steps, n, 3)."""
    gaps = np.linalg.norm(positions[:, :, None, :] - positions[:, None, :, :], axis=-1)
    gaps[:, np.arange(positions.shape[1]), np.arange(positions.shape[1])] = np.inf
    return float(gaps.min())


async def test_one_drone_losing_rtk_under_hold_holds_every_drone_and_keeps_the_separation():
    n, losing = 4, 1  # drone 1 has drone 0 SPACING_M behind it
    assets = assets_from_plan(column_plan(n))
    async with MavlinkLink(bind=("127.0.0.1", 0)) as link:
        async with SimFleet(n, gcs=link.local_address, takeoff=assets.takeoff, origin=assets.origin) as sim:
            async with forwarding_rtk(link):
                operator: asyncio.Queue[str] = asyncio.Queue()
                show = asyncio.create_task(workflow(link, assets, n, operator=operator).run())
                await when_all_in_stage(sim, ShowStage.SHOW, timeout_s=RUN_TIMEOUT_S)
                vehicle = sim.vehicles[losing]
                vehicle.faults = dataclasses.replace(vehicle.faults, rtk_outages=(RtkOutage(sim.world.sim_time_s(), 60.0),))
                await when_all_in_stage(sim, ShowStage.HOLD, timeout_s=vehicle.gnss.config.silence_s + 5.0)
                held = np.array([v.position for v in sim.vehicles])
                operator.put_nowait("land")
                result = await asyncio.wait_for(show, RUN_TIMEOUT_S)
            record = sim.recorder.arrays()
    assert len(result.landed) == n and result.failures == {}
    assert any("holding the whole show" in alert for alert in result.alerts), result.alerts
    stages, times_s = record["stages"], record["gps_time_s"]
    first_held_s = times_s[np.argmax(stages[:, losing] == ShowStage.HOLD)]
    all_held_s = times_s[np.argmax(np.all(stages == ShowStage.HOLD, axis=1))]
    assert 0.0 < all_held_s - first_held_s < 1.5, all_held_s - first_held_s
    assert np.all(held[:, 2] > 1.0)  # held in the air, in the cruise
    assert min_separation_m(record["positions"]) >= 2.3
