"""Faults in the fleet during a show: drones dying mid-show, an RTK outage under each rtk_loss policy."""

from __future__ import annotations

import asyncio
import contextlib
import re

import numpy as np
import pytest

from fleet.mavlink.codec import mavlink2
from fleet.show_clock import PAUSE_RAMP_S
from fleet.stage import ShowStage
from reliability_kit import RUN_TIMEOUT_S, die_in, rtk_outage_in, station, when_all_in_stage, workflow

RTK_FIXED = mavlink2.GPS_FIX_TYPE_RTK_FIXED
OUTAGE_S = 10.0
SAMPLE_S = 0.1
SILENT_WAIT_S = 5.0  # how long after the planned end the station waits for a silent drone (60 s by default)


async def not_fixed_seconds(sim, seconds: dict) -> None:
    """Add SAMPLE_S to ``seconds[port]`` each sample in which simulated drone (at ``port``) is without RTK fixed."""
    while True:
        for (_, port), vehicle in zip(sim.endpoints, sim.vehicles):
            if vehicle.fix_type != RTK_FIXED:
                seconds[port] = seconds.get(port, 0.0) + SAMPLE_S
        await asyncio.sleep(SAMPLE_S)  # a sampling period, not a wait for a condition


@pytest.mark.parametrize("n, dying", [(20, [7]), pytest.param(100, [17, 63], marks=pytest.mark.slow)])
async def test_drones_dying_mid_show_the_rest_land_and_the_dead_are_named(n, dying):
    async with station(n) as (link, sim, assets):
        show = asyncio.create_task(workflow(link, assets, n, landing_timeout_s=SILENT_WAIT_S).run())
        await sim.wait_until(lambda s: all(v.position[2] > 2.0 for v in s.vehicles), timeout_s=RUN_TIMEOUT_S)
        for k in dying:
            die_in(sim, k, 0.0)
        await sim.wait_until(lambda s: not any(s.vehicles[k].alive for k in dying), 5.0)
        died_at = {k: sim.vehicles[k].position.copy() for k in dying}
        result = await asyncio.wait_for(show, RUN_TIMEOUT_S)
        dead = {d for d in result.mapping.slots if d.port in {sim.endpoints[k][1] for k in dying}}
        assert sorted(result.landed) == sorted(d for d in result.flying if d not in dead)
        assert len(result.landed) == n - len(dying)
        assert set(result.failures) == {str(d) for d in dead}  # named, and only them
        for drone in dead:
            assert "not landed" in result.failures[str(drone)]
        assert all(z > 1.0 for z in (p[2] for p in died_at.values()))  # they really died in the air


async def test_a_dead_drone_is_reported_with_its_last_known_position():
    n, k = 3, 1
    async with station(n) as (link, sim, assets):
        show = asyncio.create_task(workflow(link, assets, n, landing_timeout_s=SILENT_WAIT_S).run())
        await when_all_in_stage(sim, ShowStage.SHOW, timeout_s=RUN_TIMEOUT_S)
        die_in(sim, k, 0.0)
        await sim.wait_until(lambda s: not s.vehicles[k].alive, 5.0)
        died_at = sim.vehicles[k].position.copy()  # world ENU around the show origin = show frame (heading 0)
        result = await asyncio.wait_for(show, RUN_TIMEOUT_S)
        drone = next(d for d in result.mapping.slots if d.port == sim.endpoints[k][1])
        reason = result.failures[str(drone)]
        match = re.search(r"last known position x=(\S+) y=(\S+) z=(\S+) m \(show frame\)", reason)
        assert match, reason
        reported = np.array([float(v) for v in match.groups()])
        # telemetry at 5 Hz: the last report is at most one period (and the fall of 0.2 s) before the death
        assert np.linalg.norm(reported - died_at) < 1.0, (reported, died_at)
        assert np.allclose(result.last_known_m[str(drone)], reported, atol=0.06)
        assert died_at[2] > 1.0 and len(result.landed) == n - 1


async def rtk_lost_in_the_show(sim, flow, duration_s: float) -> None:
    """Once the fleet waits for the start, an RTK outage of ``duration_s`` timed so that the receivers lose
    the fix (``silence_s`` after the last correction) about 3 s into the show, while it flies (2.6-8.2 s)."""
    await when_all_in_stage(sim, ShowStage.WAITING, timeout_s=RUN_TIMEOUT_S)
    to_start_s = flow.result.start_gps_s - sim.vehicles[0].gps_time_s
    rtk_outage_in(sim, to_start_s + 3.0 - sim.vehicles[0].gnss.config.silence_s, duration_s)


@contextlib.asynccontextmanager
async def counting_rtk_loss(sim):
    seconds: dict = {}
    task = asyncio.create_task(not_fixed_seconds(sim, seconds))
    try:
        yield seconds
    finally:
        task.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await task


async def test_rtk_outage_of_10_s_alerts_and_with_continue_the_show_flies_on_and_lands():
    n = 10
    async with station(n, policy={"rtk_loss": "continue"}) as (link, sim, assets):
        show = asyncio.create_task(workflow(link, assets, n).run())
        await when_all_in_stage(sim, ShowStage.SHOW, timeout_s=RUN_TIMEOUT_S)
        async with counting_rtk_loss(sim) as not_fixed:
            rtk_outage_in(sim, 0.0, OUTAGE_S)
            await sim.wait_until(lambda s: all(v.fix_type != RTK_FIXED for v in s.vehicles), 10.0)
            assert all(v.stage in (ShowStage.SHOW, ShowStage.LANDING, ShowStage.LANDED) for v in sim.vehicles)
            result = await asyncio.wait_for(show, RUN_TIMEOUT_S)
        assert result.failures == {} and len(result.landed) == n
        rtk_alerts = [a for a in result.alerts if "RTK not fixed" in a]
        assert len(rtk_alerts) >= n  # one per drone at least
        assert result.rtk_fixed_fraction < 0.9
        # corrections stop, the receiver falls back after its silence timeout, the show lands before they return
        assert all(1.0 < not_fixed.get(d.port, 0.0) < OUTAGE_S + 3.0 for d in result.landed)
        # the station's own figure per drone agrees with the simulator's truth (telemetry lags by a period or two)
        for drone in result.landed:
            assert abs(result.rtk_not_fixed_s[str(drone)] - not_fixed[drone.port]) < 1.5, (drone, result.rtk_not_fixed_s)


async def test_rtk_outage_with_hold_policy_pauses_the_show_to_rest_and_lands_on_the_operator_command():
    n = 6
    async with station(n, policy={"rtk_loss": "hold"}) as (link, sim, assets):
        operator: asyncio.Queue[str] = asyncio.Queue()
        flow = workflow(link, assets, n, operator=operator)
        show = asyncio.create_task(flow.run())
        await rtk_lost_in_the_show(sim, flow, OUTAGE_S)
        await when_all_in_stage(sim, ShowStage.HOLD, timeout_s=RUN_TIMEOUT_S)
        await sim.wait_until(lambda s: np.linalg.norm(s.world.physics.velocity, axis=1).max() < 0.05, PAUSE_RAMP_S + 1.0)
        held = np.array([v.position for v in sim.vehicles])
        held_at_s = sim.world.sim_time_s()
        await sim.wait_until(lambda s: s.world.sim_time_s() > held_at_s + 2.0, 5.0)
        assert np.all(held[:, 2] > 1.0)
        assert np.abs(np.array([v.position for v in sim.vehicles]) - held).max() < 0.1  # at rest, not flying on
        operator.put_nowait("land")
        result = await asyncio.wait_for(show, RUN_TIMEOUT_S)
        assert len(result.landed) == n
        assert any("RTK not fixed" in a for a in result.alerts)


async def test_rtk_outage_with_hold_and_no_operator_ends_with_every_drone_landed_not_held():
    n = 4
    async with station(n, policy={"rtk_loss": "hold"}) as (link, sim, assets):
        flow = workflow(link, assets, n, landing_timeout_s=2.0)
        show = asyncio.create_task(flow.run())
        await rtk_lost_in_the_show(sim, flow, 3 * OUTAGE_S)  # outlasts the show and the landing timeout
        await when_all_in_stage(sim, ShowStage.HOLD, timeout_s=RUN_TIMEOUT_S)
        result = await asyncio.wait_for(show, RUN_TIMEOUT_S)
        assert sorted(result.landed) == sorted(result.flying) and len(result.landed) == n, result.failures
        assert result.failures == {}
        assert all(v.stage == ShowStage.LANDED and not v.armed for v in sim.vehicles)
        assert all(result.rtk_not_fixed_s[str(d)] > 2.0 for d in result.landed)
