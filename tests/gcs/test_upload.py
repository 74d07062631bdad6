"""Uploads to the simulated fleet over a faulty link: retries, resends and resume keep files whole."""

from __future__ import annotations

import asyncio
import os
import time

from fleet.mavlink.link import MavlinkLink
from gcs.retry import Backoff
from gcs.upload import SHOW_FILE_PATH, UploadPolicy, upload_fleet
from sitl.faults import LinkFaults, faults_from_dict
from sitl.fleet import SimFleet


async def test_upload_survives_a_lossy_link_with_retries_and_resume():
    lossy = faults_from_dict({"fleet": {"link": {"loss_up": 0.15, "loss_down": 0.15, "reorder": 0.05, "duplicate": 0.05}}})
    async with MavlinkLink(bind=("127.0.0.1", 0)) as link:
        async with SimFleet(6, gcs=link.local_address, faults=lossy) as sim:
            drones = await link.wait_for_drones(6, timeout_s=10.0)
            assert len(drones) == 6
            files = {drone: os.urandom(6000 + 37 * k) for k, drone in enumerate(drones)}
            result = await upload_fleet(link, files, UploadPolicy(window=6))
            assert result.failures == {}
            by_port = {port: k for k, (_, port) in enumerate(sim.endpoints)}
            for drone, data in files.items():
                stored = sim.vehicles[by_port[drone.port]].ftp.files["/show/show.bin"]
                assert bytes(stored) == data


async def test_an_upload_resumes_after_a_blackout_longer_than_its_retries_and_a_silent_drone_fails_by_its_deadline():
    # each request gets 3 attempts within 0.45 s; the blackout lasts 2 s, so only resuming gets through it
    policy = UploadPolicy(window=4, deadline_s=8.0, backoff=Backoff(max_retries=2, base_timeout_s=0.1, factor=1.5, max_timeout_s=0.2))
    async with MavlinkLink(bind=("127.0.0.1", 0)) as link:
        async with SimFleet(2, gcs=link.local_address) as sim:
            drones = await link.wait_for_drones(2, timeout_s=10.0)
            by_port = {port: k for k, (_, port) in enumerate(sim.endpoints)}
            recovering, silent = sorted(drones, key=lambda d: by_port[d.port])
            files = {drone: os.urandom(30_000) for drone in drones}
            for vehicle in sim.vehicles:  # 40 ms round trips: the upload takes over a second, so the
                vehicle.shaper.faults = LinkFaults(latency_s=0.02)  # blackout below surely falls inside it
            started = time.monotonic()
            upload = asyncio.create_task(upload_fleet(link, files, policy))
            # the blackout starts once both drones hold part of their file
            await sim.wait_until(lambda s: all(len(v.ftp.files.get(SHOW_FILE_PATH, b"")) >= 5_000 for v in s.vehicles), 10.0)
            for vehicle in sim.vehicles:
                vehicle.shaper.faults = LinkFaults(loss_up=1.0, loss_down=1.0)
            assert not upload.done()
            await asyncio.sleep(2.0)  # the injected blackout
            sim.vehicles[by_port[recovering.port]].shaper.faults = LinkFaults()
            result = await asyncio.wait_for(upload, 20.0)
    assert result.verified == [recovering]
    assert bytes(sim.vehicles[by_port[recovering.port]].ftp.files[SHOW_FILE_PATH]) == files[recovering]
    assert list(result.failures) == [silent] and "upload failed" in result.failures[silent]
    # bounded: the silent drone is given up at its deadline (plus at most one request's attempts)
    assert policy.deadline_s <= time.monotonic() - started < policy.deadline_s + 2.0
