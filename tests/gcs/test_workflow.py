"""Each workflow step against a simulated fleet (sitl.SimFleet in-process, real MAVLink over UDP)."""

from __future__ import annotations

import asyncio
import re

import numpy as np
import pytest

from fleet.mavlink.codec import mavlink2
from fleet.stage import ShowStage
from gcs.flown import start_shifts_s
from gcs.upload import upload_file
from gcs.workflow import WorkflowOptions

from showkit import station, workflow


async def test_the_whole_workflow_flies_and_lands_every_drone():
    n = 12
    async with station(n) as (link, sim, assets):
        flow = workflow(link, assets, n)
        async with asyncio.timeout(90):
            result = await flow.run()
        assert result.go, result.failures
        assert result.failures == {}
        assert sorted(result.landed) == sorted(result.flying) and len(result.flying) == n
        # the start time the drones hold is what the station chose, read back on every drone
        assert all(v.params.start_time_gps_s() == pytest.approx(result.start_gps_s, abs=1e-3) for v in sim.vehicles)
        assert all(v.stage == ShowStage.LANDED and not v.armed for v in sim.vehicles)
        truth = sim.recorder.arrays()
        assert truth["positions"][:, :, 2].max(axis=0).min() > 2.5  # every drone really flew its 3 m hover
        assert result.rtk_fixed_fraction > 0.9


async def test_a_fleet_that_streams_no_system_time_is_asked_for_it_before_the_start_is_chosen():
    n = 3
    async with station(n, stream_rates_hz={mavlink2.MAVLINK_MSG_ID_SYSTEM_TIME: 0.0}) as (link, sim, assets):
        flow = workflow(link, assets, n)
        async with asyncio.timeout(90):
            result = await flow.run()
        assert result.go, result.failures
        assert sorted(result.landed) == sorted(result.flying) and len(result.flying) == n


async def test_mapping_by_position_follows_where_the_drones_stand():
    n = 10
    async with station(n) as (link, sim, assets):
        mapping = await workflow(link, assets, n).discover()
        assert mapping.leftover == [] and mapping.missing == []
        by_port = {port: k for k, (_, port) in enumerate(sim.endpoints)}
        # the simulator puts drone k on takeoff spot k, so each must map to its own slot
        assert all(slot == by_port[drone.port] for drone, slot in mapping.slots.items())


async def test_preflight_refuses_no_rtk_misplaced_wrong_crc_and_a_clock_fault():
    n = 12
    no_rtk, misplaced, wrong_crc, clock_fault = 0, 1, 2, 3
    faults = {"drones": {no_rtk: {"rtk_outages": [{"start_s": 0, "duration_s": 600}]}, clock_fault: {"clock_offset_s": 0.2}}}
    async with station(n, faults=faults, takeoff_shift={misplaced: (1.6, 0.0)}) as (link, sim, assets):
        flow = workflow(link, assets, n, telemetry_timeout_s=6.0)
        mapping = await flow.discover()
        upload = await flow.upload(mapping)
        assert len(upload.verified) == n
        by_slot = {slot: drone for drone, slot in mapping.slots.items()}
        # a corrupted file arrives byte-identical (FTP CRC agrees), but the drone refuses to load it
        await upload_file(link, by_slot[wrong_crc], assets.files[wrong_crc][:-9] + b"corrupted")
        ready = await flow.set_show_params(upload.verified)
        await flow.set_start_time(ready)
        report = await flow.preflight(mapping)
        assert not report.go
        reasons = {row.slot: " | ".join(row.reasons) for row in report.rows}
        assert "no RTK fixed" in reasons[no_rtk]
        assert "from its takeoff spot" in reasons[misplaced]
        assert "show CRC" in reasons[wrong_crc]
        offset_ms = re.search(r"clock fault: GNSS time ([+-]\d+) ms off the fleet", reasons[clock_fault])
        assert offset_ms and abs(int(offset_ms.group(1)) - 200) <= 30  # the station measures over a busy loopback
        assert {slot for slot, text in reasons.items() if text} == {no_rtk, misplaced, wrong_crc, clock_fault}
        # the show allows exclusion: only the passing drones are cleared
        flow.options = WorkflowOptions(expected_drones=n, exclude_failing=True)
        cleared = flow.cleared_to_fly(report)
        assert sorted(mapping.slots[d] for d in cleared) == [s for s in range(n) if s not in (0, 1, 2, 3)]


async def test_a_drone_with_its_clock_200_ms_off_shows_in_the_measured_start_spread():
    n = 10
    async with station(n, faults={"drones": {4: {"clock_offset_s": 0.2}}}) as (link, sim, assets):
        flow = workflow(link, assets, n, force=True)
        async with asyncio.timeout(90):
            result = await flow.run()
        assert len(result.landed) == n
        truth = sim.recorder.arrays()
        slot_of_port = {d.port: slot for d, slot in result.mapping.slots.items()}
        slots = [slot_of_port[port] for _, port in sim.endpoints]  # truth column k is simulated drone k
        t_s = truth["gps_time_s"] - result.start_gps_s
        shifts = start_shifts_s(assets.positions[:, slots], assets.dt, t_s, truth["positions"].astype(float))
        others = np.delete(shifts, 4)
        # the in-process simulator shares one loaded core with the station, so its steps jitter;
        # the 5 ms target is asserted on the subprocess rehearsal (test_rehearse_cli)
        assert 1000 * (others.max() - others.min()) <= 20.0
        assert 1000 * (np.median(others) - shifts[4]) == pytest.approx(200.0, abs=20.0)  # its clock runs ahead: it starts early


async def test_an_abort_during_the_show_brings_every_drone_down():
    n = 10
    async with station(n) as (link, sim, assets):
        operator: asyncio.Queue[str] = asyncio.Queue()
        flow = workflow(link, assets, n, operator=operator)
        task = asyncio.create_task(flow.run())
        async with asyncio.timeout(60):
            await sim.wait_until(lambda s: all(v.position[2] > 1.5 for v in s.vehicles), timeout_s=60)
        operator.put_nowait("abort")
        async with asyncio.timeout(60):
            result = await task
        assert result.aborted
        assert sorted(result.landed) == sorted(result.flying) and len(result.flying) == n
        truth = sim.recorder.arrays()
        # the show paused in step and every drone came down on the planned landing (gcs.landing), on its own spot
        assert flow.show_clock.target_rate == 0.0
        slots = [{d.port: s for d, s in result.mapping.slots.items()}[port] for _, port in sim.endpoints]
        assert np.linalg.norm(truth["positions"][-1, :, :2] - assets.takeoff[slots, :2], axis=1).max() < 0.3
        assert np.all(truth["stages"][-1] == ShowStage.LANDED)
