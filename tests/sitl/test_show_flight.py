"""Show execution over real UDP: upload, arming rules, start at the GPS time, stages, failsafes."""

import time

import numpy as np
import pytest

from fleet import gpstime
from fleet.mavlink import params as P
from fleet.mavlink.commands import MavResult, arm_disarm, command_long, set_stage
from fleet.mavlink.codec import mavlink2
from fleet.mavlink.ftp import mavftp_crc32
from fleet.stage import ShowStage
from sitl.faults import FaultPlan, LinkFaults
from sitl.fleet import SimFleet
from sitl.physics import Airframe
from fleet.drone.show_loader import SHOW_PATH
from sitl_helpers import FtpPeer, command, get_param, hop_positions, set_param, show_file_bytes

DT = 0.04
SPOT = np.array([6.0, 3.0, 0.0])
TRACKING_TOLERANCE_M = 0.15  # truth vs plan, at the plan's own sample times
QUICK_LANDING = Airframe(land_speed_mps=2.5)  # for tests that only need a landing to finish


async def prepared_drone(peer, fleet, k=0, positions=None, start_in_s=1.0, authorise=True):
    """Upload a hop show to drone k, set its start ``start_in_s`` from now; returns (plan positions, start GPS s)."""
    drone = fleet.endpoints[k]
    positions = hop_positions(fleet.takeoff_show[k]) if positions is None else positions
    data = show_file_bytes(positions, DT, slot=k)
    await FtpPeer(peer, drone, fleet.vehicles[k].system_id).upload(SHOW_PATH, data)
    sysid = fleet.vehicles[k].system_id
    assert await get_param(peer, drone, P.SHOW_CRC, sysid) == mavftp_crc32(data)
    start = gpstime.unix_to_gps(time.time()) + start_in_s
    for name, value in P.gps_start_to_params(start).items():
        await set_param(peer, drone, name, value, sysid)
    if authorise:
        assert await set_param(peer, drone, P.SHOW_AUTH, 1, sysid) == 1
    return positions, round(start * 1000) / 1000


async def stage_of(peer, drone, stage, timeout_s):
    return await peer.expect("HEARTBEAT", lambda m: m.custom_mode == stage, since=peer.mark(), sender=drone, timeout_s=timeout_s)


def truth_vs_plan(fleet, k, positions, start_gps_s):
    """Max distance (m) between the recorded truth and the plan, at recorded times inside the show.

    The record must cover the show with no gap over 0.5 s (a starved simulator records less often).
    """
    record = fleet.recorder.arrays()
    t = record["gps_time_s"] - start_gps_s
    duration_s = (len(positions) - 1) * DT
    inside = (t >= 0) & (t <= duration_s)
    assert np.diff(np.concatenate([[0.0], t[inside], [duration_s]])).max() < 0.5
    planned = np.stack([np.interp(t[inside], np.arange(len(positions)) * DT, positions[:, i]) for i in range(3)], axis=1)
    return float(np.linalg.norm(record["positions"][inside, k] - planned, axis=1).max())


async def test_drone_flies_its_show_from_the_gps_start_time_through_every_stage(peer):
    async with SimFleet(1, gcs=peer.address, takeoff=SPOT[None, :]) as fleet:
        drone = fleet.endpoints[0]
        positions, start = await prepared_drone(peer, fleet, start_in_s=1.5)
        assert (await command(peer, drone, arm_disarm(1, 1, True))).result == MavResult.ACCEPTED
        await stage_of(peer, drone, ShowStage.WAITING, 2.0)
        await stage_of(peer, drone, ShowStage.TAKEOFF, 3.0)
        t0 = await get_param(peer, drone, P.SHOW_T0_S) + await get_param(peer, drone, P.SHOW_T0_MS) / 1000
        assert 0.0 <= t0 - start < 0.1  # started within one physics step of the GPS start time
        await stage_of(peer, drone, ShowStage.SHOW, 4.0)
        await stage_of(peer, drone, ShowStage.LANDING, 6.0)
        landed = await stage_of(peer, drone, ShowStage.LANDED, 6.0)
        assert not landed.base_mode & mavlink2.MAV_MODE_FLAG_SAFETY_ARMED
        assert truth_vs_plan(fleet, 0, positions, start) < TRACKING_TOLERANCE_M


async def test_arming_refusals_wrong_spot_rtk_required_and_corrupt_file(peer):
    takeoff = np.array([[0.0, 0.0, 0.0], [3.0, 0.0, 0.0]])
    async with SimFleet(2, gcs=peer.address, takeoff=takeoff) as fleet:
        # drone 0 gets a show that starts 2 m away from where it stands
        await prepared_drone(peer, fleet, 0, positions=hop_positions((2.0, 0.0, 0.0)))
        assert (await command(peer, fleet.endpoints[0], arm_disarm(1, 1, True))).result == MavResult.DENIED
        # drone 1 is at its spot but the show requires RTK fixed, and it has a 3D fix
        await prepared_drone(peer, fleet, 1)
        await set_param(peer, fleet.endpoints[1], P.SHOW_RTK_REQ, 1, 2)
        ack = await command(peer, fleet.endpoints[1], arm_disarm(2, 1, True))
        assert ack.result == MavResult.TEMPORARILY_REJECTED
        await set_param(peer, fleet.endpoints[1], P.SHOW_RTK_REQ, 0, 2)
        assert (await command(peer, fleet.endpoints[1], arm_disarm(2, 1, True))).result == MavResult.ACCEPTED
        assert (await command(peer, fleet.endpoints[1], arm_disarm(2, 1, False))).result == MavResult.ACCEPTED
        # a corrupt upload replaces the show: CRC 0 and arming refused
        data = bytearray(show_file_bytes(hop_positions(takeoff[1])))
        data[40] ^= 0xFF
        await FtpPeer(peer, fleet.endpoints[1], 2).upload(SHOW_PATH, bytes(data))
        assert await get_param(peer, fleet.endpoints[1], P.SHOW_CRC, 2) == 0
        assert (await command(peer, fleet.endpoints[1], arm_disarm(2, 1, True))).result == MavResult.DENIED


async def test_without_authorisation_an_armed_drone_does_not_start(peer):
    async with SimFleet(1, gcs=peer.address) as fleet:
        await prepared_drone(peer, fleet, start_in_s=0.2, authorise=False)
        assert (await command(peer, fleet.endpoints[0], arm_disarm(1, 1, True))).result == MavResult.ACCEPTED
        with pytest.raises(TimeoutError):
            await stage_of(peer, fleet.endpoints[0], ShowStage.TAKEOFF, 1.5)
        assert fleet.vehicles[0].stage == ShowStage.IDLE and not fleet.vehicles[0].airborne


async def test_land_and_hold_commands_leave_the_show(peer):
    takeoff = np.array([[0.0, 0.0, 0.0], [3.0, 0.0, 0.0]])
    async with SimFleet(2, gcs=peer.address, takeoff=takeoff, airframe=QUICK_LANDING) as fleet:
        for k in range(2):
            await prepared_drone(peer, fleet, k, start_in_s=0.5)
            assert (await command(peer, fleet.endpoints[k], arm_disarm(k + 1, 1, True))).result == MavResult.ACCEPTED
        await fleet.wait_until(lambda f: all(v.position[2] > 2.5 for v in f.vehicles), 6.0)
        assert (await command(peer, fleet.endpoints[0], command_long(1, 1, mavlink2.MAV_CMD_NAV_LAND))).result == 0
        assert (await command(peer, fleet.endpoints[1], set_stage(2, 1, ShowStage.HOLD))).result == 0
        held_at = fleet.vehicles[1].position.copy()
        await stage_of(peer, fleet.endpoints[0], ShowStage.LANDED, 8.0)
        assert fleet.vehicles[1].stage == ShowStage.HOLD
        assert np.linalg.norm(fleet.vehicles[1].position - held_at) < 0.5


async def test_failsafes_battery_low_lands_and_link_loss_continues(peer):
    takeoff = np.array([[0.0, 0.0, 0.0], [3.0, 0.0, 0.0]])
    # drone 0's battery drains fast from 21 % once airborne; drone 1 loses its link both ways
    plan = FaultPlan(drones={0: {"battery_drain_pct_per_min": 60.0}})
    async with SimFleet(2, gcs=peer.address, takeoff=takeoff, faults=plan) as fleet:
        positions = {}
        for k in range(2):
            positions[k], start = await prepared_drone(peer, fleet, k, start_in_s=0.3)
            assert (await command(peer, fleet.endpoints[k], arm_disarm(k + 1, 1, True))).result == MavResult.ACCEPTED
        fleet.vehicles[1].shaper.faults = LinkFaults(loss_up=1.0, loss_down=1.0)
        await fleet.wait_until(lambda f: f.vehicles[0].position[2] > 1.0, 5.0)
        fleet.vehicles[0].battery_pct = 21.0
        await fleet.wait_until(lambda f: f.vehicles[0].stage == ShowStage.LANDING, 8.0)
        assert fleet.vehicles[0].battery_pct < 20.0
        await fleet.wait_until(lambda f: all(v.stage == ShowStage.LANDED for v in f.vehicles), 12.0)
        # the silent drone flew its whole show: it landed at the end of its path, not where it was
        assert np.linalg.norm(fleet.vehicles[1].position[:2] - positions[1][-1, :2]) < 0.2
        assert np.linalg.norm(fleet.vehicles[0].position[:2] - positions[0][-1, :2]) > 0.5


async def test_leaving_the_geofence_lands(peer):
    async with SimFleet(1, gcs=peer.address, airframe=QUICK_LANDING) as fleet:
        await prepared_drone(peer, fleet, start_in_s=0.3)
        assert (await command(peer, fleet.endpoints[0], arm_disarm(1, 1, True))).result == MavResult.ACCEPTED
        await fleet.wait_until(lambda f: f.vehicles[0].stage == ShowStage.SHOW, 5.0)
        fleet.world.physics.position[0, 0] += 20.0  # a fly-away, 20 m beyond the show's box
        await stage_of(peer, fleet.endpoints[0], ShowStage.LANDING, 2.0)
        await fleet.wait_until(lambda f: f.vehicles[0].stage == ShowStage.LANDED, 8.0)


async def test_a_dying_drone_goes_silent_and_falls_a_motor_failure_reports_error(peer):
    takeoff = np.array([[0.0, 0.0, 0.0], [3.0, 0.0, 0.0]])
    async with SimFleet(2, gcs=peer.address, takeoff=takeoff) as fleet:
        for k in range(2):
            await prepared_drone(peer, fleet, k, start_in_s=0.3)
            assert (await command(peer, fleet.endpoints[k], arm_disarm(k + 1, 1, True))).result == MavResult.ACCEPTED
        await fleet.wait_until(lambda f: all(v.position[2] > 3.0 for v in f.vehicles), 6.0)
        fleet.vehicles[0].die()
        fleet.vehicles[1].fail_motor()
        await stage_of(peer, fleet.endpoints[1], ShowStage.ERROR, 2.0)
        physics = fleet.world.physics
        await fleet.wait_until(lambda f: np.all(physics.position[:, 2] - physics.ground_z < 1e-6), 3.0)
        mark = peer.mark()
        await peer.expect("HEARTBEAT", sender=fleet.endpoints[1], since=mark, timeout_s=2.0)
        assert peer.count("HEARTBEAT", since=mark, sender=fleet.endpoints[0]) == 0
        with pytest.raises(TimeoutError):
            await command(peer, fleet.endpoints[0], arm_disarm(1, 1, False), timeout_s=0.5)


async def test_takeoff_command_holds_at_altitude_and_rtl_lands_at_the_takeoff_spot(peer):
    async with SimFleet(1, gcs=peer.address, takeoff=SPOT[None, :], airframe=QUICK_LANDING) as fleet:
        drone, vehicle = fleet.endpoints[0], fleet.vehicles[0]
        await prepared_drone(peer, fleet, authorise=False)
        assert (await command(peer, drone, command_long(1, 1, mavlink2.MAV_CMD_NAV_TAKEOFF))).result == MavResult.DENIED
        assert (await command(peer, drone, arm_disarm(1, 1, True))).result == MavResult.ACCEPTED
        takeoff = command_long(1, 1, mavlink2.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 3.0)
        assert (await command(peer, drone, takeoff)).result == MavResult.ACCEPTED
        await stage_of(peer, drone, ShowStage.HOLD, 5.0)
        assert abs(vehicle.position[2] - 3.0) < 0.25
        vehicle.world.physics.setpoint_pos[0, :2] += 2.5  # drift away so that RTL has somewhere to go
        await fleet.wait_until(lambda f: np.hypot(*(vehicle.position[:2] - SPOT[:2])) > 2.0, 5.0)
        assert (await command(peer, drone, command_long(1, 1, mavlink2.MAV_CMD_NAV_RETURN_TO_LAUNCH))).result == 0
        await stage_of(peer, drone, ShowStage.RTL, 2.0)
        await fleet.wait_until(lambda f: vehicle.stage == ShowStage.LANDED, 12.0)
        assert np.hypot(*(vehicle.position[:2] - SPOT[:2])) < 0.6 and not vehicle.armed


async def test_fault_plan_times_kill_one_drone_and_fail_another_motor(peer):
    plan = FaultPlan(drones={0: {"die_at_s": 0.5}, 1: {"motor_failure_at_s": 0.5}})
    async with SimFleet(2, gcs=peer.address, faults=plan) as fleet:
        await stage_of(peer, fleet.endpoints[1], ShowStage.ERROR, 3.0)
        mark = peer.mark()
        await peer.expect("HEARTBEAT", sender=fleet.endpoints[1], since=mark, timeout_s=2.0)
        assert peer.count("HEARTBEAT", since=mark, sender=fleet.endpoints[0]) == 0
        assert not fleet.vehicles[0].alive
        ack = await command(peer, fleet.endpoints[1], arm_disarm(2, 1, True))
        assert ack.result == MavResult.DENIED  # no show; a show would give FAILED (motor failure)


async def test_a_show_file_written_while_armed_is_ignored(peer):
    async with SimFleet(1, gcs=peer.address) as fleet:
        drone = fleet.endpoints[0]
        await prepared_drone(peer, fleet, authorise=False)
        vehicle = fleet.vehicles[0]
        assert (await command(peer, drone, arm_disarm(1, 1, True))).result == MavResult.ACCEPTED
        loaded = vehicle.program
        other = show_file_bytes(hop_positions(fleet.takeoff_show[0], climb_m=5.0))
        await FtpPeer(peer, drone).upload(SHOW_PATH, other)
        assert bytes(vehicle.ftp.files[SHOW_PATH]) == other
        assert vehicle.program is loaded  # still the 4 m hop it was armed with
