"""Lossy and corrupting links (config/faults/*.yaml) on every drone, through the whole workflow."""

from __future__ import annotations

import asyncio
import time

import pytest

from fleet.mavlink.codec import RejectReason
from fleet.stage import ShowStage
from gcs.upload import SHOW_FILE_PATH
from reliability_kit import RUN_TIMEOUT_S, flown_figures, station, workflow


LOSSY_COUNTDOWN_S = 12  # arming on a lossy link needs more than the demo's countdown; a late preflight re-sets the start


async def fly(n: int, faults: str | None):
    """Fly the small show on ``n`` drones under ``faults``; returns (result, figures, link rejects, drone rejects)."""
    async with station(n, policy={"countdown_s": LOSSY_COUNTDOWN_S}, faults=faults) as (link, sim, assets):
        result = await asyncio.wait_for(workflow(link, assets, n).run(), RUN_TIMEOUT_S)
        figures = flown_figures(result, sim, assets)
        drone_rejects = sum(v.codec.rejects[RejectReason.BAD_CRC] for v in sim.vehicles)
        assert result.failures == {} and result.go and len(result.flying) == n
        assert all(v.stage == ShowStage.LANDED and not v.armed for v in sim.vehicles), [(v.stage, v.armed) for v in sim.vehicles]
        return result, figures, dict(link.rejected), drone_rejects


@pytest.mark.parametrize("n", [10, pytest.param(100, marks=pytest.mark.slow)])
async def test_20_percent_loss_and_50_ms_latency_upload_verified_start_together_all_landed(n):
    result, figures, _, _ = await fly(n, "lossy-wifi.yaml")
    assert len(result.upload.verified) == n and result.upload.failures == {}  # every CRC32 read back and equal
    assert result.failures == {} and len(result.landed) == n
    # the start is GPS time on each drone, so link latency does not spread it; the in-process simulator
    # shares a loaded core with the station, hence the looser bound here (5 ms is asserted in the benchmark)
    assert figures["start_spread_ms"] <= 20.0
    assert figures["max_deviation_m"] < 0.5


@pytest.mark.parametrize("n", [6, pytest.param(100, marks=pytest.mark.slow)])
async def test_a_quarter_percent_of_bytes_corrupted_is_rejected_by_crc_and_counted_and_the_show_completes(n):
    result, _, link_rejects, drone_rejects = await fly(n, "corrupt-quarter-pct.yaml")
    assert result.failures == {} and len(result.landed) == n
    assert link_rejects.get(RejectReason.BAD_CRC.value, 0) > 0  # the station's counter
    assert drone_rejects > 0  # the drones' counters


async def test_one_percent_of_bytes_corrupted_is_counted_survived_and_uploads_and_parameters_still_get_through():
    # CI's share: the preparation steps; the slow variant below flies the whole show to the end
    n = 4
    async with station(n, faults="corrupt-1pct.yaml") as (link, sim, assets):
        flow = workflow(link, assets, n)
        mapping = await asyncio.wait_for(flow.discover(), RUN_TIMEOUT_S)
        upload = await asyncio.wait_for(flow.upload(mapping), RUN_TIMEOUT_S)
        prepared = await asyncio.wait_for(flow.set_show_params(upload.verified), RUN_TIMEOUT_S)
        assert len(mapping.slots) == n and sorted(upload.verified) == sorted(mapping.slots) == sorted(prepared)
        by_port = {port: k for k, (_, port) in enumerate(sim.endpoints)}
        for drone, slot in mapping.slots.items():  # what the drones hold, byte for byte
            assert bytes(sim.vehicles[by_port[drone.port]].ftp.files[SHOW_FILE_PATH]) == assets.files[slot]
        assert link.rejected.get(RejectReason.BAD_CRC.value, 0) > 0
        assert sum(v.codec.rejects[RejectReason.BAD_CRC] for v in sim.vehicles) > 0
        assert all(v.alive for v in sim.vehicles)
        # both ends still talk: a fresh heartbeat from every drone afterwards
        heard_after = time.monotonic()
        async with asyncio.timeout(10.0):
            while not all(link.fleet[d].last_seen_s > heard_after for d in link.drones):
                with link.subscribe({"HEARTBEAT"}) as beats:
                    await beats.get(10.0)


@pytest.mark.slow
async def test_one_percent_of_bytes_corrupted_the_show_still_completes():
    # 40 % of datagrams corrupted each way: a round trip fails with p = 0.64, the station's 21 attempts with p < 1e-4;
    # uploads resume within their deadline
    result, _, _, _ = await fly(10, "corrupt-1pct.yaml")
    assert result.failures == {} and len(result.landed) == 10
