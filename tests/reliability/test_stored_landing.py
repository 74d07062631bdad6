"""``land`` mid-transition on a show with stored landings: the pause is timed so that the show rests on a
point of the landing grid, and the drones fly the landing planned and encoded before the flight, nothing
planned at landing time, from the landing bundle each got with the show (no file written then; a drone
whose bundle was not verified gets its file): the first drone descends about 6 s after the command (the 1 s
lead, up to one grid step, the 4 s ramp, then the descent), each on its own spot, keeping the separation
(from the simulator's truth)."""

from __future__ import annotations

from concurrent.futures import ProcessPoolExecutor

import numpy as np
import pytest

import gcs.landing
from config import config_path
from fleet.mavlink.commands import LANDING_FILE_PATH
from fleet.stage import ShowStage
from gcs.landing_bundles import LandingBundles
from gcs.assets import assets_from_plan, with_landings
from gcs.landing_files import plan_stored_landings
from gcs.report import rehearsal_report
from planner.show import plan_show
from reliability_kit import land_mid_phase, landed_apart_on_own_spots, sim_columns

N = 20
GRID_S = 0.5
MIN_SEPARATION_M = 2.3  # the plan's 2.5 m less what the simulated controller may track off it
ON_SPOT_M = 0.3
FIRST_DESCENT_S = 6.5  # the pause's 1 s lead, the wait for the grid point (< 0.5 s), its 4 s ramp, 0.6 s to descend
# 0.2 m: 5.6-6.1 s, and up to 0.25 s more seen under load; a 100-drone live plan took 8.9-14.4 s (benchmarks/landing.py)
UNBUNDLED_SLOT = 3
"""The slot whose landing bundle the station counts as not verified: it gets its landing file when commanded."""
DESCENT_M = 0.2


@pytest.fixture(scope="module")
def stored_plan():
    plan = plan_show(config_path("shows", "demo.yaml"), n_drones=N)
    plan.policy.update(countdown_s=4, rtk_required=False)
    with ProcessPoolExecutor(max_workers=2) as pool:
        return with_landings(plan, plan_stored_landings(plan, GRID_S, pool))


async def test_land_mid_transition_flies_the_stored_landing_from_the_bundles_from_a_grid_point_within_6_5_s(
        stored_plan, monkeypatch):
    plan = stored_plan
    assets = assets_from_plan(plan)

    def no_planning(*args, **kwargs):
        raise AssertionError("a landing was planned at landing time")

    upload_bundles = LandingBundles.upload_bundles

    async def one_not_verified(self, mapping, drones):
        await upload_bundles(self, mapping, drones)
        self.bundled -= {d for d in drones if mapping.slots[d] == UNBUNDLED_SLOT}  # as when its write fails

    monkeypatch.setattr(gcs.landing, "draft_landing", no_planning)
    monkeypatch.setattr(LandingBundles, "upload_bundles", one_not_verified)
    flow, result, sim, truth, commanded_gps_s = await land_mid_phase(assets, N, plan.phases, "transition:helix")
    assert len(result.landed) == N and result.failures == {}, result.failures
    first = flow.landing.rounds[0]
    assert first.stored and len(first.flying) == N and first.bundled == N - 1, (first.stored, len(first.flying), first.bundled)
    # a landing file was written to the one drone whose bundle was not verified, and to no other
    written = [slot for slot, vehicle in zip(sim_columns(result, sim), sim.vehicles) if LANDING_FILE_PATH in vehicle.ftp.files]
    assert written == [UNBUNDLED_SLOT], written
    # the show came to rest on a grid point: the landing flown is the one stored for it
    rest_show_s = float(flow.show_clock.show_time(result.landings[0].at_s))
    assert np.min(np.abs(plan.landings.grid.times_s - rest_show_s)) < 0.005, rest_show_s
    positions = landed_apart_on_own_spots(result, sim, truth, assets, commanded_gps_s, MIN_SEPARATION_M, ON_SPOT_M)
    after = truth["gps_time_s"] >= commanded_gps_s
    # the first descent in the truth: a drone flying the landing 0.2 m below where it rested
    t_s = truth["gps_time_s"][after] - commanded_gps_s
    stages = truth["stages"][after]
    landing_from = int(np.argmax((stages == ShowStage.LANDING).any(axis=1)))
    lower = positions[landing_from, :, 2] - positions[landing_from:, :, 2] > DESCENT_M
    descent = np.flatnonzero(lower.any(axis=1))
    assert descent.size and t_s[landing_from + descent[0]] <= FIRST_DESCENT_S, t_s[landing_from + descent[0]]
    report = rehearsal_report(assets, result, truth)
    assert report.max_deviation_m < 1.0, report.max_deviation_m
