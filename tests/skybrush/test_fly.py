"""The station flies a simulated Skybrush-firmware fleet (real MAVLink over UDP on 127.0.0.1): upload with
CRC readback, origin (USER_2, or the parameters on older firmware), reload, start time, preflight, the
authorised show flown and landed, and abort. Figures come from the simulator's ground truth."""

from __future__ import annotations

import asyncio
import contextlib

import numpy as np

from fleet import gpstime
from fleet.mavlink.ftp import mavftp_crc32
from fleet.mavlink.link import MavlinkLink
from fleet.skybrush.protocol import SHOW_FILE_PATH, ShowParam
from fleet.stage import ShowStage
from gcs.assets import assets_from_plan
from gcs.flown import start_shifts_s
from gcs.operation import forwarding_rtk, show_frame_of
from gcs.skybrush import SkybrushWorkflow
from gcs.upload import upload_file
from gcs.workflow import WorkflowOptions
from sitl.fleet import SimFleet

from showkit import CAPTURE, small_plan


@contextlib.asynccontextmanager
async def skybrush_station(n: int, policy: dict | None = None):
    """A link, ``n`` simulated Skybrush-firmware drones on the show's takeoff spots, RTK forwarded."""
    plan = small_plan(n, policy)
    assets = assets_from_plan(plan, "skybrush")
    async with MavlinkLink(bind=("127.0.0.1", 0)) as link:
        async with SimFleet(n, gcs=link.local_address, takeoff=assets.takeoff, origin=assets.origin, firmware="skybrush") as sim:
            async with forwarding_rtk(link, f"file:{CAPTURE}"):
                yield link, sim, plan, assets


def skybrush_workflow(link, assets, n: int, operator: asyncio.Queue | None = None) -> SkybrushWorkflow:
    options = WorkflowOptions(expected_drones=n, discover_timeout_s=10.0, telemetry_timeout_s=10.0)
    return SkybrushWorkflow(link, assets, options, show_frame_of(assets), gpstime.unix_to_gps, operator)


async def set_up_to_preflight(flow: SkybrushWorkflow):
    """Discover, upload, origin and reload, start time and preflight: (mapping, upload, ready drones, start, report)."""
    async with asyncio.timeout(90):
        mapping = await flow.discover()
        upload = await flow.upload(mapping)
        ready = await flow.set_show_params(upload.verified)
        start_gps_s = await flow.set_start_time(ready)
        return mapping, upload, ready, start_gps_s, await flow.preflight(mapping)


async def test_upload_is_checked_by_crc_and_the_origin_reload_and_start_time_reach_every_drone():
    n = 5
    async with skybrush_station(n) as (link, sim, plan, assets):
        flow = skybrush_workflow(link, assets, n)
        mapping, upload, ready, start_gps_s, report = await set_up_to_preflight(flow)
        assert len(upload.verified) == n and len(ready) == n and report.go, flow.result.failures
        by_port = {port: sim.vehicles[k] for k, (_, port) in enumerate(sim.endpoints)}
        lat, lon, alt = plan.origin
        for drone, slot in mapping.slots.items():
            vehicle = by_port[drone.port]
            stored = bytes(vehicle.ftp.files[SHOW_FILE_PATH])
            assert stored == assets.files[slot] and mavftp_crc32(stored) == flow.file_crcs[drone]
            assert vehicle.show is not None  # reloaded: the firmware read the file it was sent
            # USER_2 carries the origin as integers: exact to 1e-7 degrees and 1 mm
            assert vehicle.params[ShowParam.ORIGIN_LAT] == round(lat * 1e7)
            assert vehicle.params[ShowParam.ORIGIN_LNG] == round(lon * 1e7)
            assert vehicle.params[ShowParam.ORIGIN_AMSL] == round(alt * 1000)
            assert vehicle.params[ShowParam.ORIENTATION] == plan.heading_deg
            assert vehicle.params[ShowParam.START_TIME] == int(start_gps_s) % 604800
            assert vehicle.params[ShowParam.START_AUTH] == 0  # not authorised before the go
        assert start_gps_s == int(start_gps_s)  # the firmware's start time has whole seconds
        assert all(link.fleet[d].show_status.start_time_tow_ms == 1000 * (int(start_gps_s) % 604800) for d in mapping.slots)


async def test_older_firmware_without_user_2_gets_the_origin_as_float32_parameters():
    n = 3
    async with skybrush_station(n) as (link, sim, plan, assets):
        for vehicle in sim.vehicles:
            vehicle.supports_user2 = False
        flow = skybrush_workflow(link, assets, n)
        _, _, ready, _, report = await set_up_to_preflight(flow)
        assert len(ready) == n and report.go, flow.result.failures
        lat_e7 = round(plan.origin[0] * 1e7)
        for vehicle in sim.vehicles:
            held = vehicle.params[ShowParam.ORIGIN_LAT]
            assert held == float(np.float32(lat_e7)) and abs(held - lat_e7) <= 32  # float32's step near 47 degrees
            assert vehicle.params[ShowParam.ORIGIN_AMSL] < -10_000_000  # no altitude: z counts from each home


async def test_a_drone_that_refuses_its_file_is_named_and_not_authorised():
    n = 3
    async with skybrush_station(n) as (link, sim, plan, assets):
        flow = skybrush_workflow(link, assets, n)
        async with asyncio.timeout(90):
            mapping = await flow.discover()
            upload = await flow.upload(mapping)
            bad = next(d for d, slot in mapping.slots.items() if slot == 1)
            # byte-identical over MAVFTP (its CRC agrees), but the .skyb's own CRC32 does not
            await upload_file(link, bad, assets.files[1][:-4] + b"\x00\x00\x00\x00", SHOW_FILE_PATH)
            ready = await flow.set_show_params(upload.verified)
        assert bad not in ready and len(ready) == n - 1
        assert "show file not loaded (USER_1 reload FAILED)" in flow.result.failures[str(bad)]


async def test_an_authorised_show_is_flown_on_time_and_every_drone_lands():
    n = 6
    async with skybrush_station(n) as (link, sim, plan, assets):
        flow = skybrush_workflow(link, assets, n)
        async with asyncio.timeout(120):
            result = await flow.run()
        assert result.go and result.failures == {}, result.failures
        assert sorted(result.landed) == sorted(result.flying) and len(result.flying) == n
        assert all(v.stage == ShowStage.LANDED and not v.armed for v in sim.vehicles)
        truth = sim.recorder.arrays()
        by_port = {port: k for k, (_, port) in enumerate(sim.endpoints)}
        order = [by_port[d.port] for d, _ in sorted(result.mapping.slots.items(), key=lambda item: item[1])]
        flown = truth["positions"][:, order]  # world frame = show frame here (same origin, heading 0)
        assert flown[:, :, 2].max(axis=0).min() > 2.5  # every drone really flew its 3 m hover
        t = truth["gps_time_s"] - result.start_gps_s
        shifts_s = start_shifts_s(plan.positions, plan.dt, t, flown)
        assert np.abs(shifts_s).max() < 0.1  # each took off with its plan at the whole-second start


async def test_abort_during_the_countdown_revokes_the_authorisation_and_nothing_takes_off():
    n = 4
    operator: asyncio.Queue[str] = asyncio.Queue()
    async with skybrush_station(n, policy={"countdown_s": 8}) as (link, sim, plan, assets):
        flow = skybrush_workflow(link, assets, n, operator)
        run = asyncio.create_task(flow.run())
        async with asyncio.timeout(60):
            while flow.phase != "show":
                await asyncio.sleep(0.05)
            await sim.wait_until(lambda s: all(v.params[ShowParam.START_AUTH] == 1 for v in s.vehicles), 5)
            operator.put_nowait("abort")
            await sim.wait_until(lambda s: all(v.params[ShowParam.START_AUTH] == 0 for v in s.vehicles), 10)
            start_gps_s = flow.result.start_gps_s
            await sim.wait_until(lambda s: s.physics_gps_s > start_gps_s + 3.0, 30)  # past every takeoff
            run.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await run
        assert flow.result.aborted
        truth = sim.recorder.arrays()
        assert truth["positions"][:, :, 2].max() < 0.05 and not any(v.armed for v in sim.vehicles)


async def test_abort_in_flight_lands_every_drone():
    n = 4
    operator: asyncio.Queue[str] = asyncio.Queue()
    async with skybrush_station(n) as (link, sim, plan, assets):
        flow = skybrush_workflow(link, assets, n, operator)
        run = asyncio.create_task(flow.run())
        async with asyncio.timeout(90):
            await sim.wait_until(lambda s: all(v.flight.height_m > 2.0 for v in s.vehicles), 40)
            operator.put_nowait("abort")
            result = await run
        assert result.aborted and sorted(result.landed) == sorted(result.flying) and len(result.flying) == n
        truth = sim.recorder.arrays()
        # they came down at once (LAND), not at the show's own landing 4 s later: no hover after the abort
        assert all(v.mode == 9 and not v.armed for v in sim.vehicles)
        assert truth["positions"][-1, :, 2].max() < 0.05
