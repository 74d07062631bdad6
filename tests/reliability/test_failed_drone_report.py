"""The report on a show in which one drone dies and one loses a motor mid-air, on a bad link (bad-wifi.yaml's,
from the countdown on): the figures
of the healthy drones (max deviation, min separation) apart from those of the failed ones, and each
failed drone's closest approach to any other drone, with when, as the simulator's truth has them."""

from __future__ import annotations

import asyncio

import numpy as np

from fleet.geo import enu_to_show
from fleet.stage import ShowStage
from gcs.report import rehearsal_report
from reliability_kit import RUN_TIMEOUT_S, bad_wifi_from_now, die_in, motor_failure_in, sim_columns, station, workflow

N = 20
SILENT_WAIT_S = 5.0  # how long after the planned end the station waits for drones still up (60 s by default)


async def test_the_report_keeps_healthy_figures_apart_and_gives_each_failed_drones_closest_approach():
    async with station(N) as (link, sim, assets):
        flow = workflow(link, assets, N, landing_timeout_s=SILENT_WAIT_S)
        show = asyncio.create_task(flow.run())
        async with asyncio.timeout(RUN_TIMEOUT_S):
            while flow.phase != "show":
                await asyncio.sleep(0.05)  # polling the workflow's phase, bounded by the timeout
        bad_wifi_from_now(sim)  # set up on a clean link (fast), flown on a bad one
        flying = {d.port: d for d in flow.result.flying}
        ours = [k for k, (_, port) in enumerate(sim.endpoints) if port in flying]
        await sim.wait_until(lambda s: all(s.vehicles[k].position[2] > 2.0 for k in ours), timeout_s=RUN_TIMEOUT_S)
        k_dead, k_motor = ours[0], ours[-1]
        die_in(sim, k_dead, 0.0)
        motor_failure_in(sim, k_motor, 0.0)
        died_gps_s = sim.world.clock.true_gps_s()
        result = await asyncio.wait_for(show, RUN_TIMEOUT_S)
        truth = sim.recorder.arrays()
        columns = sim_columns(result, sim)
    report = rehearsal_report(assets, result, truth)
    dead, motor = flying[sim.endpoints[k_dead][1]], flying[sim.endpoints[k_motor][1]]
    died_at_s = died_gps_s - result.start_gps_s
    flown = enu_to_show(truth["positions"].astype(np.float64), assets.heading_deg)  # (T, n, 3), column k: drone k
    t_s = truth["gps_time_s"] - result.start_gps_s

    # the healthy drones' figures leave out the falling ones (each fell more than 2 m off its plan)
    assert report.max_deviation_m < 1.0, report.summary()
    healthy = [k for k in range(N) if k not in (k_dead, k_motor)]
    between_healthy = min(np.min(np.linalg.norm(flown[:, i] - flown[:, j], axis=1)) for i in healthy for j in healthy if i < j)
    assert abs(report.min_separation_m - between_healthy) < 1e-3
    assert set(report.failed) == {str(dead), str(motor)}, report.failed
    # LOST: when last heard (positions at 5 Hz); ERROR: when first seen, in a HEARTBEAT (1 Hz, 30 % of them lost)
    motor_failed_at_s = t_s[np.argmax(truth["stages"][:, k_motor] == ShowStage.ERROR)]
    for k, drone, kind, truth_s, within_s in ((k_dead, dead, "LOST", died_at_s, 1.0),
                                              (k_motor, motor, "ERROR", motor_failed_at_s, 4.0)):
        entry = report.failed[str(drone)]
        assert (entry.slot, entry.kind) == (columns[k], kind)
        assert -0.5 < entry.at_s - truth_s < within_s, (entry, truth_s)
        after = t_s >= entry.at_s  # its closest approach from then on
        distances = np.linalg.norm(np.delete(flown[after], k, axis=1) - flown[after][:, k : k + 1], axis=2)  # (T', n - 1)
        at, other = np.unravel_index(np.argmin(distances), distances.shape)
        other_k = other if other < k else other + 1
        assert abs(entry.closest_m - distances[at, other]) < 1e-3 and entry.closest_to_slot == columns[other_k]
        assert abs(entry.closest_at_s - t_s[after][at]) < 0.05
        assert entry.max_deviation_m > 2.0, entry
        assert f"failed: slot {entry.slot} ({drone}) {kind} at" in report.summary()
