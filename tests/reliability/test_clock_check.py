"""The preflight clock check on a bad link: 30 % loss, 60-160 ms latency, duplicates, reordering and
corruption (config/faults/bad-wifi.yaml's link) do not move a healthy drone's GNSS clock estimate,
and a drone whose GNSS clock is really off is caught, whichever way."""

from __future__ import annotations

import asyncio
import time

import numpy as np

from fleet.mavlink.codec import mavlink2
from fleet.mavlink.commands import MavCmd
from gcs.commands import CommandClient
from gcs.preflight import PreflightLimits, SlotExpectation, fleet_clock_offset_s, run_preflight
from reliability_kit import bad_wifi_link, station

N = 20
CLOCK_FAULTS_S = {4: 0.1, 11: -0.08}
"""Simulated drone index -> GNSS clock error (``clock_offset_s``): ahead and behind, both beyond the 50 ms tolerance."""
SYSTEM_TIME_HZ = 5.0
"""Asked of every drone so that the test fills the estimate in seconds (the default stream is 1 Hz)."""
WARM_UP_SAMPLES = 30
CHECKS = 10
CHECK_PERIOD_S = 0.5
AGREEMENT_MS = 25.0
"""How close every healthy drone's estimate stays to the fleet's: the largest of 5 samples (the
check before) misses it at 30 % loss and 60-160 ms with p ~ 0.07 per drone and check."""


async def test_latency_and_jitter_do_not_flag_a_healthy_clock_and_a_real_clock_fault_is_caught():
    faults = {"fleet": {"link": bad_wifi_link()}, "drones": {k: {"clock_offset_s": s} for k, s in CLOCK_FAULTS_S.items()}}
    async with station(N, faults=faults, rtk=False) as (link, sim, assets):
        drones = sorted(await link.wait_for_drones(N, timeout_s=30.0), key=lambda d: d.sysid)  # sysid k + 1: drone k
        faulty = {drones[k] for k in CLOCK_FAULTS_S}
        heard = dict.fromkeys(drones, 0)
        with link.subscribe({"SYSTEM_TIME"}) as times:
            outcome = await CommandClient(link).command_fleet(
                drones, MavCmd.SET_MESSAGE_INTERVAL, (mavlink2.MAVLINK_MSG_ID_SYSTEM_TIME, 1e6 / SYSTEM_TIME_HZ))
            assert outcome.ok, outcome.failures()
            async with asyncio.timeout(60.0):
                while min(heard.values()) < WARM_UP_SAMPLES:
                    drone, _ = await times.get(timeout_s=10.0)
                    heard[drone] = heard.get(drone, 0) + 1
        mapping = {d: slot for slot, d in enumerate(drones)}
        expectations = [SlotExpectation(slot, assets.takeoff[slot], 0) for slot in range(N)]
        positions = {d: assets.takeoff[slot] for d, slot in mapping.items()}
        worst_ms = 0.0
        for _ in range(CHECKS):
            states = [link.fleet[d] for d in drones]
            fleet_offset_s = fleet_clock_offset_s(states)
            report = run_preflight(mapping, link.fleet, expectations, positions, time.monotonic(), PreflightLimits(),
                                   rtk_required=False)
            flagged = {row.drone for row in report.rows if any(r.startswith("clock fault") for r in row.reasons)}
            assert flagged == faulty, [(str(r.drone), r.reasons) for r in report.rows if r.drone in flagged ^ faulty]
            healthy_ms = [1000 * (link.fleet[d].gnss_clock_offset_s - fleet_offset_s) for d in drones if d not in faulty]
            worst_ms = max(worst_ms, float(np.max(np.abs(healthy_ms))))
            assert worst_ms < AGREEMENT_MS, sorted(np.round(healthy_ms, 1))
            await asyncio.sleep(CHECK_PERIOD_S)  # the period between checks, not a wait for a condition
        for k, offset_s in CLOCK_FAULTS_S.items():  # and each faulty clock is estimated as far off as it is
            off_s = link.fleet[drones[k]].gnss_clock_offset_s - fleet_offset_s
            assert abs(off_s - offset_s) < AGREEMENT_MS / 1000, (k, off_s)
