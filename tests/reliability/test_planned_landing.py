"""``land`` in the middle of a transition: the show pauses in step, and every drone flies a planned, verified
landing to its own takeoff spot, keeping the separation (from the simulator's truth). The vertical
descent from the formation that ``land`` used to be lands the drones wherever they were."""

from __future__ import annotations

import asyncio

import numpy as np

from config import config_path
from fleet.mavlink.link import MavlinkLink
from fleet.stage import ShowStage
from gcs.assets import assets_from_plan
from gcs.flown import closest_pairs
from gcs.report import rehearsal_report
from planner.show import plan_show
from reliability_kit import (
    RUN_TIMEOUT_S, forwarding_rtk, land_mid_phase, landed_apart_on_own_spots, sim_columns, when_all_in_stage, workflow,
)
from showkit import ring_show_yaml
from sitl.faults import RtkOutage
from sitl.fleet import SimFleet
from sitl.gnss import GnssConfig

N = 20
MIN_SEPARATION_M = 2.3  # the plan's 2.5 m less what the simulated controller may track off it
ON_SPOT_M = 0.3
FIRST_MOTION_S = 12.0  # the pause (1 s lead, 4 s ramp), then planning and delivery of 20 files: 5.7 s at load 10, 8.3 s at load 16


async def test_land_mid_transition_flies_every_drone_to_its_own_spot_keeping_the_separation():
    plan = plan_show(config_path("shows", "demo.yaml"), n_drones=N)
    plan.policy.update(countdown_s=4, rtk_required=False)
    assets = assets_from_plan(plan)
    _, result, sim, truth, commanded_gps_s = await land_mid_phase(assets, N, plan.phases, "transition:helix")
    assert len(result.landed) == N and result.failures == {}, result.failures
    landed_apart_on_own_spots(result, sim, truth, assets, commanded_gps_s, MIN_SEPARATION_M, ON_SPOT_M)
    after = truth["gps_time_s"] >= commanded_gps_s
    # the landing's first motion: drones leave the paused formation (at rest) soon after the command
    stages = truth["stages"][after]
    flying_landing = np.flatnonzero((stages == ShowStage.LANDING).any(axis=1))
    assert flying_landing.size and truth["gps_time_s"][after][flying_landing[0]] - commanded_gps_s < FIRST_MOTION_S
    # the report compares each drone with what it flew: the show until the landing's instant, the landing after it
    report = rehearsal_report(assets, result, truth)
    assert report.max_deviation_m < 1.0, report.max_deviation_m


async def test_the_landing_timeout_of_a_show_paused_for_good_on_rtk_loss_flies_the_planned_landing(tmp_path):
    """``rtk_loss: hold`` and RTK never back: the show stays paused on the ring until the landing timeout, which
    lands it on a planned landing, each drone on its own spot (a vertical descent lands them under the ring)."""
    import dataclasses

    show = tmp_path / "ring.yaml"
    show.write_text(ring_show_yaml("ring", N, hold_s=6, rtk_loss="hold"))
    plan = plan_show(show)
    plan.policy.update(countdown_s=4)
    assets = assets_from_plan(plan)
    ring_s = next(a for name, a, _ in plan.phases if name.startswith("hold"))
    async with MavlinkLink(bind=("127.0.0.1", 0)) as link:
        async with SimFleet(N, gcs=link.local_address, takeoff=assets.takeoff, origin=assets.origin,
                            gnss=GnssConfig(silence_s=2.0)) as sim:
            async with forwarding_rtk(link):
                flow = workflow(link, assets, N, landing_timeout_s=2.0)
                show_task = asyncio.create_task(flow.run())
                await sim.wait_until(lambda s: flow.result.start_gps_s is not None and
                                     s.vehicles[0].gps_time_s - flow.result.start_gps_s > ring_s, RUN_TIMEOUT_S)
                vehicle = sim.vehicles[3]  # loses its corrections for good
                vehicle.faults = dataclasses.replace(vehicle.faults, rtk_outages=(RtkOutage(sim.world.sim_time_s(), 600.0),))
                await when_all_in_stage(sim, ShowStage.HOLD, timeout_s=30.0)
                paused_gps_s = sim.physics_gps_s
                result = await asyncio.wait_for(show_task, RUN_TIMEOUT_S)
                truth = sim.recorder.arrays()
    assert len(result.landed) == N and result.failures == {}, result.failures
    assert flow.landing is not None and flow.landing.rounds and not flow.landing.failed
    after = truth["gps_time_s"] >= paused_gps_s
    positions = truth["positions"][after].astype(float)
    distances, _ = closest_pairs(positions)
    assert distances.min() >= MIN_SEPARATION_M, distances.min()
    slots = sim_columns(result, sim)
    off_spot_m = np.linalg.norm(positions[-1, :, :2] - assets.takeoff[slots, :2], axis=1)
    assert off_spot_m.max() < ON_SPOT_M, off_spot_m.round(2)
