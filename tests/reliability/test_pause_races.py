"""Two races of the synchronised pause: a pause in the first second after arming, before the drones' next
HEARTBEAT (1 Hz) says they are armed; and a late retry of a pause that reaches a drone after the continue
that followed it."""

from __future__ import annotations

import asyncio

from fleet.mavlink.codec import AUTOPILOT_COMPONENT_ID
from fleet.mavlink.commands import pause_continue
from fleet.show_clock import PAUSE_RAMP_S
from fleet.stage import ShowStage
from gcs.show_pause import PAUSE_LEAD_S
from reliability_kit import RUN_TIMEOUT_S, station, workflow

N = 20


async def test_a_pause_right_after_arming_reaches_every_drone_before_its_heartbeat_says_armed():
    async with station(N) as (link, sim, assets):
        flow = workflow(link, assets, N, operator=asyncio.Queue())
        mapping = await flow.discover()
        upload = await flow.upload(mapping)
        ready = await flow.set_show_params(upload.verified)
        assert await flow.gnss_time_known(ready)
        start_gps_s = await flow.set_start_time(ready)
        report = await flow.preflight(mapping)
        assert report.go, report.lines()
        await sim.wait_until(lambda s: s.vehicles[0].gps_time_s > start_gps_s + 0.05, RUN_TIMEOUT_S)
        armed = await flow.arm(ready, mapping)  # the start is past: the drones take off at once
        assert len(armed) == N
        await sim.wait_until(lambda s: all(v.stage == ShowStage.TAKEOFF for v in s.vehicles), 1.0)  # a few 40 ms steps
        flow.operator.put_nowait("hold")  # the operator's hold, at once: before the next HEARTBEAT of most drones
        monitoring = asyncio.create_task(flow.monitor(armed, mapping, start_gps_s))
        try:
            await sim.wait_until(lambda s: all(v.stage == ShowStage.HOLD for v in s.vehicles), PAUSE_LEAD_S + 3.0)
        finally:
            monitoring.cancel()
            await asyncio.gather(monitoring, return_exceptions=True)
    assert all(v.show_clock.target_rate == 0.0 for v in sim.vehicles)


async def test_a_late_retry_of_a_pause_after_the_continue_does_not_pause_a_drone_again():
    async with station(N) as (link, sim, assets):
        operator: asyncio.Queue[str] = asyncio.Queue()
        flow = workflow(link, assets, N, operator=operator)
        show = asyncio.create_task(flow.run())
        try:
            await sim.wait_until(lambda s: flow.result.start_gps_s is not None and
                                 s.vehicles[0].gps_time_s - flow.result.start_gps_s > 3.0, RUN_TIMEOUT_S)
            operator.put_nowait("hold")
            await sim.wait_until(lambda s: all(v.stage == ShowStage.HOLD for v in s.vehicles), PAUSE_LEAD_S + 3.0)
            pause_at_s = flow.show_clock.ramps[-1].start_s
            operator.put_nowait("continue")
            await sim.wait_until(lambda s: all(v.stage != ShowStage.HOLD for v in s.vehicles), PAUSE_LEAD_S + PAUSE_RAMP_S + 3.0)
            late = sim.vehicles[7]
            drone = next(d for d in flow.result.mapping.slots if d.port == sim.endpoints[7][1])
            for _ in range(3):  # the pause's retry, delayed on the way: it names the pause's instant
                link.send(drone, pause_continue(drone.sysid, AUTOPILOT_COMPONENT_ID, False, pause_at_s))
            sent_s = late.gps_time_s
            await sim.wait_until(lambda s: late.gps_time_s > sent_s + 1.0, 10.0)
            assert late.show_clock.target_rate == 1.0 and late.stage != ShowStage.HOLD
            result = await asyncio.wait_for(show, RUN_TIMEOUT_S)
        finally:
            show.cancel()
            await asyncio.gather(show, return_exceptions=True)
    assert len(result.landed) == N and result.failures == {}, result.failures
