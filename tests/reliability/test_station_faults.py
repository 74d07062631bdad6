"""The station killed mid-show and restarted (reattach); a drone rebooting before the start or during the countdown."""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import time

import pytest

from fleet.mavlink import params as P
from fleet.mavlink.codec import mavlink2
from fleet.mavlink.commands import MavCmd
from fleet.mavlink.ftp import mavftp_crc32
from fleet.mavlink.link import MavlinkLink
from fleet.stage import ShowStage
from gcs.commands import CommandClient
from gcs.preflight import RTK_FIXED, boot_instant_s
from gcs.reattach import reattach
from gcs.upload import upload_file
from reliability_kit import RUN_TIMEOUT_S, die_in, forwarding_rtk, reboot_in, station, when_all_in_stage, workflow

BIND_ATTEMPTS = 40


@contextlib.asynccontextmanager
async def killed_mid_show(n: int):
    """Fly the small show, kill the station's workflow and socket once every drone is in the air,
    and yield (a new link on the same port, the simulated fleet, the show's assets, the first mapping)."""
    async with station(n, rtk=False) as (link, sim, assets):
        async with forwarding_rtk(link):  # the killed station's RTK forwarding dies with it
            flow = workflow(link, assets, n)
            show = asyncio.create_task(flow.run())
            await sim.wait_until(lambda s: all(v.position[2] > 1.5 for v in s.vehicles), timeout_s=RUN_TIMEOUT_S)
            show.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await show
        address = link.local_address
        await link.__aexit__(None, None, None)  # the station process is gone: its socket closes
        restarted = MavlinkLink(bind=address)
        for _ in range(BIND_ATTEMPTS):  # the old socket is released on a later loop iteration
            try:
                await restarted.__aenter__()
                break
            except OSError:
                await asyncio.sleep(0.05)
        try:
            yield restarted, sim, assets, flow.result.mapping
        finally:
            await restarted.__aexit__(None, None, None)


async def test_a_restarted_station_hears_the_same_flying_fleet_and_can_still_abort():
    n = 6
    async with killed_mid_show(n) as (link, sim, assets, mapping):
        drones = await link.wait_for_drones(n, timeout_s=5.0)
        assert sorted(drones) == sorted(mapping.slots)  # the same identities, learnt from telemetry alone
        await asyncio.wait_for(_until(lambda: all(link.fleet[d].stage == ShowStage.SHOW and link.fleet[d].armed for d in drones)), 5.0)
        crcs = [v.params[P.SHOW_CRC] for v in sim.vehicles]
        outcome = await CommandClient(link).command_fleet(drones, MavCmd.NAV_LAND)
        assert sorted(outcome.accepted) == sorted(drones)
        await when_all_in_stage(sim, ShowStage.LANDED, timeout_s=30.0)
        assert [v.params[P.SHOW_CRC] for v in sim.vehicles] == crcs  # nothing was uploaded again


async def test_a_restarted_station_resumes_the_show_workflow_without_reupload():
    n = 6
    async with killed_mid_show(n) as (link, sim, assets, mapping):
        crcs = [v.params[P.SHOW_CRC] for v in sim.vehicles]
        flow = workflow(link, assets, n)
        result = await asyncio.wait_for(reattach(flow), RUN_TIMEOUT_S)
        assert result.mapping.slots == mapping.slots and result.upload is None
        assert result.start_gps_s == pytest.approx(flow_start_s(sim), abs=1e-3)  # read back from the drones
        assert len(result.landed) == n and result.failures == {}
        assert [v.params[P.SHOW_CRC] for v in sim.vehicles] == crcs


async def test_reattach_maps_a_drone_with_an_unknown_file_by_position_and_names_the_slot_of_one_that_died_meanwhile():
    n, unknown, k = 6, 4, 2
    async with killed_mid_show(n) as (link, sim, assets, mapping):
        die_in(sim, k, 0.0)
        dead = next(d for d in mapping.slots if d.port == sim.endpoints[k][1])
        await sim.wait_until(lambda s: not s.vehicles[k].alive, 5.0)
        await asyncio.wait_for(_until(lambda: dead not in link.fleet or link.fleet[dead].link_age_s(time.monotonic()) > 2.5), 10.0)
        files = list(assets.files)
        files[unknown] = files[unknown][:-1] + bytes([files[unknown][-1] ^ 0xFF])  # another CRC than its drone holds
        async with forwarding_rtk(link):  # mapping by position needs RTK accuracy again (a 3D fix is metres off)
            alive = [d for d in mapping.slots if d != dead]
            await asyncio.wait_for(_until(lambda: all(link.fleet.get(d) and link.fleet[d].fix_type == RTK_FIXED for d in alive)), 15.0)
            result = await asyncio.wait_for(reattach(workflow(link, dataclasses.replace(assets, files=files), n)), RUN_TIMEOUT_S)
        # four by the show files they hold, the one with the unknown file by where it flies at the show time
        assert result.mapping.slots == {d: slot for d, slot in mapping.slots.items() if d != dead}
        assert list(result.failures) == [f"slot {mapping.slots[dead]}"]
        assert len(result.landed) == n - 1


async def test_a_drone_rebooting_before_the_start_blocks_the_go_until_rechecked():
    n, rebooting = 4, 2
    async with station(n) as (link, sim, assets):
        flow = workflow(link, assets, n)
        mapping = await flow.discover()
        await flow.upload(mapping)
        start_gps_s = await flow.set_start_time(await flow.set_show_params(list(mapping.slots)))
        drone = next(d for d, slot in mapping.slots.items() if slot == rebooting)
        vehicle = next(v for (_, port), v in zip(sim.endpoints, sim.vehicles) if port == drone.port)
        ack = await CommandClient(link).command_fleet([drone], mavlink2.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, (1,))
        assert ack.accepted == [drone], ack.failures()
        report = await flow.preflight(mapping)
        assert not report.go and [row.slot for row in report.failing] == [rebooting]
        assert report.rebooted == [drone] and "reboot" in "; ".join(report.failing[0].reasons)
        assert vehicle.params.start_time_gps_s() is None and vehicle.params[P.SHOW_AUTH] == 0  # it forgot them
        await upload_file(link, drone, assets.files[0])  # and its show file is now another slot's
        assert await flow.recheck_rebooted(report.rebooted, mapping, start_gps_s) == [drone]
        assert vehicle.params[P.SHOW_CRC] == mavftp_crc32(assets.files[rebooting])  # the recheck uploaded it again
        report = await flow.preflight(mapping)
        assert report.go, report.lines()
        assert vehicle.params.start_time_gps_s() == pytest.approx(start_gps_s, abs=1e-3) and vehicle.params[P.SHOW_AUTH] == 1


async def test_a_drone_rebooted_by_a_fault_after_its_start_time_was_set_is_rechecked_and_flies_the_show():
    n, k = 4, 1
    async with station(n) as (link, sim, assets):
        flow = workflow(link, assets, n)
        set_start_time = flow.set_start_time

        async def set_start_time_then_reboot(drones, **options):
            """The station's step, then (the first time) drone k's ``reboot`` fault fires (before preflight, long
            before the start). A loaded machine may make the station set the start once more, with options."""
            start_gps_s = await set_start_time(drones, **options)
            if not options:
                reboot_in(sim, k, 0.0)
                await sim.wait_until(lambda s: s.vehicles[k].params.start_time_gps_s() is None, timeout_s=5.0)
            return start_gps_s

        flow.set_start_time = set_start_time_then_reboot
        result = await asyncio.wait_for(flow.run(), RUN_TIMEOUT_S)
        drone = next(d for d in result.mapping.slots if d.port == sim.endpoints[k][1])
        assert result.preflight.go and result.failures == {}, result.failures
        assert len(result.landed) == n and drone in result.landed
        assert sim.vehicles[k].stage == ShowStage.LANDED and sim.vehicles[k].params[P.SHOW_T0_S] > 0  # it flew
        assert flow.booted_at_upload_s[drone] == pytest.approx(boot_instant_s(link.fleet[drone]), abs=1.0)  # the new boot


async def test_a_drone_rebooting_during_the_countdown_is_rechecked_armed_again_and_flies():
    n, k = 4, 1
    async with station(n, policy={"countdown_s": 10}) as (link, sim, assets):
        flow = workflow(link, assets, n)
        show = asyncio.create_task(flow.run())
        await sim.wait_until(lambda s: s.vehicles[k].armed, timeout_s=RUN_TIMEOUT_S)
        reboot_in(sim, k, 0.0)
        await sim.wait_until(lambda s: not s.vehicles[k].armed, timeout_s=5.0)  # the reboot disarmed it
        result = await asyncio.wait_for(show, RUN_TIMEOUT_S)
        assert result.failures == {} and len(result.landed) == n, result.failures
        assert sim.vehicles[k].params[P.SHOW_T0_S] > 0 and sim.vehicles[k].stage == ShowStage.LANDED  # it flew
        drone = next(d for d in result.mapping.slots if d.port == sim.endpoints[k][1])
        assert flow.booted_at_upload_s[drone] == pytest.approx(boot_instant_s(link.fleet[drone]), abs=1.0)


def flow_start_s(sim) -> float:
    """The GPS start time the simulated drones hold (the first station set it)."""
    (start_s,) = {v.params.start_time_gps_s() for v in sim.vehicles}
    return start_s


async def _until(condition, period_s: float = 0.05) -> None:
    """Poll ``condition`` (bounded by the caller's timeout)."""
    while not condition():
        await asyncio.sleep(period_s)
