"""Stored landings: the landing grid, its SHOWDIR round trip, the pause that rests on a grid point, and the
landing bundles the upload writes (read back by pymavlink's mavftp) and a recheck finds replaced."""

from __future__ import annotations

import asyncio
from concurrent.futures import ThreadPoolExecutor
from types import SimpleNamespace

import numpy as np
import pytest
from pymavlink import mavutil
from pymavlink.mavftp import MAVFTP

from fleet.landing_bundle import LandingBundle, encode_bundle
from fleet.mavlink.commands import LANDING_BUNDLE_PATH
from fleet.mavlink.ftp import mavftp_crc32
from fleet.mavlink.link import MavlinkLink
from fleet.show_clock import PAUSE_RAMP_S, ShowClock
from gcs.assets import assets_from_plan, show_plan_from, with_landings
from gcs.landing_files import REST_TOLERANCE_S, StoredLandings, plan_stored_landings
from gcs.show_pause import ShowPause
from planner.config import load_planner_config
from planner.errors import InputError
from planner.landing_grid import (
    DEFAULT_GRID_S,
    landing_grid,
    landing_grid_s,
    validate_landings,
)
from planner.show import ShowPlan, save_show, show_id_of
from showkit import forwarding_rtk, workflow
from sitl.fleet import SimFleet

DT = 0.04


def hover_show(n: int = 4) -> ShowPlan:
    """n drones 3 m apart: a climb to 6 m over 2 s, a 2 s hold, a slide of 3 m along y over 2 s, a 2 s hold."""
    ground = np.column_stack([np.arange(n) * 3.0, np.zeros(n), np.zeros(n)])
    u = np.linspace(0, 1, 51)[:, None, None]
    smooth = u * u * (3 - 2 * u)
    climb = ground + smooth * np.array([0.0, 0.0, 6.0])
    hold = np.repeat(climb[-1:], 50, axis=0)
    slide = hold[-1] + smooth * np.array([0.0, 3.0, 0.0])
    positions = np.concatenate([climb, hold, slide[1:], np.repeat(slide[-1:], 50, axis=0)])
    colors = np.full(positions.shape, 200, dtype=np.uint8)
    return ShowPlan("hover", show_id_of(positions, colors, ground), DT, positions, colors, ground, (47.4, 8.5, 488.0), 0.0,
                    [("takeoff", 0.0, 2.0)], {"abort": "land"})


def test_the_grid_is_every_step_of_samples_and_a_hold_shares_one_landing():
    plan = hover_show()
    grid = landing_grid(plan.positions, DT, 0.5)
    assert np.all(np.diff(grid.samples[:-1]) == round(0.5 / DT)) and grid.samples[-1] == len(plan.positions) - 1
    # the hold from sample 50 to 99 and the end from 149 on: each grid point there takes one and the same landing
    held = grid.landing[(grid.samples >= 50) & (grid.samples <= 99)]
    assert len(set(held.tolist())) == 1
    assert len(grid.formations) < len(grid.samples)
    assert np.array_equal(plan.positions[grid.formations[grid.landing]], plan.positions[grid.samples])


@pytest.mark.parametrize("raw, error", [
    ("often", "landings: must be a mapping"),
    ({"grid": 1}, "landings.grid: unknown key"),
    ({"grid_s": -1}, "landings.grid_s: must be a number of seconds 0..60"),
    ({"grid_s": True}, "landings.grid_s: must be a number"),
])
def test_a_bad_landings_key_is_one_line_naming_it(raw, error):
    with pytest.raises(InputError, match=error) as caught:
        validate_landings("show.yaml", raw)
    assert "\n" not in str(caught.value) and str(caught.value).startswith("show.yaml: ")


def test_the_landings_key_sets_the_grid_and_without_it_none_are_stored(tmp_path):
    show = tmp_path / "show.yaml"
    show.write_text("name: x\nlandings: {grid_s: 1.5}\n")
    assert landing_grid_s(show) == 1.5
    show.write_text("name: x\nlandings: off\n")
    assert landing_grid_s(show) == 0.0
    show.write_text("name: x\nlandings: {}\n")
    assert landing_grid_s(show) == DEFAULT_GRID_S
    show.write_text("name: x\n")  # not asked for: plan-show stores none
    assert landing_grid_s(show) == 0.0


def test_stored_landings_survive_the_showdir_and_fly_as_verified(tmp_path):
    plan = hover_show()
    config = load_planner_config(None)
    with ThreadPoolExecutor(2) as pool:
        stored = plan_stored_landings(plan, 1.0, pool, config)
    save_show(tmp_path, plan)
    stored.save(tmp_path)
    back = show_plan_from(tmp_path).landings
    assert back.meta == stored.meta and np.array_equal(back.grid.samples, stored.grid.samples)
    tau = float(back.grid.times_s[3])  # mid-climb
    landing = back.at(tau + REST_TOLERANCE_S / 2)
    assert landing is not None and landing.files == stored.at(tau).files
    assert back.at(tau + 0.02) is None  # not at rest on a grid point: planned when commanded
    flown = landing.landing(DT)
    formation = plan.positions[back.grid.samples[3]]
    # the decoded files start where the show rests, keep the separation and end on the own spots (the fit's 2 cm)
    assert np.abs(flown.positions[0] - formation).max() < 0.03
    assert np.abs(flown.positions[-1] - plan.takeoff).max() < 0.03
    gaps = np.linalg.norm(flown.positions[:, :, None] - flown.positions[:, None], axis=3)[:, ~np.eye(len(plan.takeoff), dtype=bool)]
    assert gaps.min() >= config.limits.min_separation_m - 0.04


def test_landings_of_another_show_are_refused_in_one_line(tmp_path):
    plan = hover_show()
    with ThreadPoolExecutor(2) as pool:
        plan_stored_landings(plan, 2.0, pool).save(tmp_path)
    with pytest.raises(InputError, match="not of this show 0x00004321: plan-show again"):
        StoredLandings.load(tmp_path, 0x4321)


def pausing_station(landings, start_gps_s: float = 1000.0) -> SimpleNamespace:
    return SimpleNamespace(assets=SimpleNamespace(landings=landings), result=SimpleNamespace(start_gps_s=start_gps_s),
                           plans_landing=True, show_clock=ShowClock())


@pytest.mark.parametrize("asked_s", [3.0, 3.013, 3.49, 5.77])
def test_a_pause_begins_so_that_the_show_rests_on_the_next_grid_point(asked_s):
    plan = hover_show()
    landings = StoredLandings(plan.show_id, landing_grid(plan.positions, DT, 0.5), [], 0.5)
    station = pausing_station(landings)
    at_gps_ms = ShowPause._rest_on_grid(station, round((1000.0 + asked_s) * 1000))
    at_s = float(np.float32(at_gps_ms / 1000 - 1000.0))  # as the drones read it
    assert asked_s - 0.001 <= at_s < asked_s + 0.48 + 0.001
    clock = ShowClock()
    clock.change_rate(at_s, 0.0)
    rest_show_s = float(clock.show_time(at_s + PAUSE_RAMP_S))
    assert np.min(np.abs(landings.grid.times_s - rest_show_s)) < REST_TOLERANCE_S / 2, rest_show_s


def test_a_pause_during_a_continue_ramp_or_of_a_show_without_landings_is_not_moved():
    plan = hover_show()
    landings = StoredLandings(plan.show_id, landing_grid(plan.positions, DT, 0.5), [], 0.5)
    assert ShowPause._rest_on_grid(pausing_station(None), 1_003_013) == 1_003_013
    station = pausing_station(landings)
    station.show_clock.change_rate(1.0, 0.0)
    station.show_clock.change_rate(2.0, 1.0)  # ramping back to rate 1 until 6 s
    assert ShowPause._rest_on_grid(station, 1_003_013) == 1_003_013


def read_back_with_pymavlink(port: int, path: str) -> bytes:
    """``path`` on the drone at 127.0.0.1:``port``, read by pymavlink's mavftp (an independent MAVFTP peer)."""
    master = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=254, source_component=190)
    try:
        master.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_GCS, mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        assert master.wait_heartbeat(timeout=10) is not None
        got: list[bytes] = []
        ftp = MAVFTP(master, target_system=master.target_system, target_component=1)
        ftp.cmd_get([path], callback=lambda handle: got.append(handle.read()) if handle is not None else None)
        ftp.process_ftp_reply("OpenFileRO", timeout=10)
        assert got, f"pymavlink read nothing of {path}"
        return got[0]
    finally:
        master.close()


async def test_each_drone_gets_its_landing_bundle_and_a_replaced_one_is_found_and_written_again():
    plan = hover_show(3)
    with ThreadPoolExecutor(2) as pool:
        plan = with_landings(plan, plan_stored_landings(plan, 1.0, pool))
    assets = assets_from_plan(plan)
    landing_ids = {m["show_id"] for m in plan.landings.meta}
    async with MavlinkLink(bind=("127.0.0.1", 0)) as link:
        async with SimFleet(3, gcs=link.local_address, takeoff=assets.takeoff, origin=assets.origin) as sim, forwarding_rtk(link):
            flow = workflow(link, assets, 3)
            mapping = await asyncio.wait_for(flow.discover(), 30)
            await asyncio.wait_for(flow.upload(mapping), 30)
            drones = sorted(mapping.slots, key=mapping.slots.get)
            assert flow.bundled == set(drones)
            vehicle_of = {port: vehicle for (_, port), vehicle in zip(sim.endpoints, sim.vehicles)}
            for drone in drones:
                vehicle = vehicle_of[drone.port]
                expected = plan.landings.bundle(mapping.slots[drone])
                assert bytes(vehicle.ftp.files[LANDING_BUNDLE_PATH]) == expected
                assert vehicle.bundle is not None and set(vehicle.bundle.index) == landing_ids and vehicle.landing is None
            # an independent peer reads the bundle back whole: its MAVFTP CRC32 is the station's, and it decodes
            victim = drones[1]
            read = await asyncio.to_thread(read_back_with_pymavlink, victim.port, LANDING_BUNDLE_PATH)
            assert mavftp_crc32(read) == mavftp_crc32(plan.landings.bundle(1))
            assert set(LandingBundle.decode(read).index) == landing_ids
            # the victim's bundle replaced (an older show's): a recheck finds it, and writes it again when asked to
            older = encode_bundle(plan.show_id, {1: b"not this show's landing"})
            vehicle_of[victim.port].ftp.files[LANDING_BUNDLE_PATH] = bytearray(older)
            await asyncio.wait_for(flow.recheck_bundles(mapping, drones, rewrite=False), 30)
            assert flow.bundled == set(drones) - {victim}
            await asyncio.wait_for(flow.recheck_bundles(mapping, drones), 30)
            assert flow.bundled == set(drones)
            assert bytes(vehicle_of[victim.port].ftp.files[LANDING_BUNDLE_PATH]) == plan.landings.bundle(1)
