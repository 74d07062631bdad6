"""Reboots of the simulated drone (docs/contracts.md, "Key provisioning and reboots"): by command 246 and by fault."""

import asyncio
import dataclasses
import time
from pathlib import Path

import pytest

from fleet import geo, gpstime
from fleet.mavlink import params as P
from fleet.mavlink.codec import RejectReason, make_mavlink, mavlink2
from fleet.mavlink.commands import MavResult, arm_disarm, command_long, request_message
from fleet.mavlink.ftp import FtpOpcode, mavftp_crc32, path_data
from fleet.mavlink.signing import enable_signing
from fleet.stage import ShowStage
from planner.errors import InputError
from sitl.faults import FaultPlan, faults_from_dict, load_faults
from sitl.fleet import DEFAULT_ORIGIN, SimFleet
from fleet.drone.show_loader import SHOW_PATH
from sitl_helpers import FtpPeer, command, get_param, hop_positions, set_param, show_file_bytes

KEY = bytes(range(32))
REBOOT_S = 1.0
REBOOT = mavlink2.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN
ARMED = mavlink2.MAV_MODE_FLAG_SAFETY_ARMED


def reboot(param1: float = 1):
    return command_long(1, 1, REBOOT, param1)


async def prepare(peer, fleet, start_in_s: float = 60.0) -> bytes:
    """Upload a show, write the persistent show parameters and a start time; returns the file."""
    drone = fleet.endpoints[0]
    data = show_file_bytes(hop_positions(fleet.takeoff_show[0]))
    await FtpPeer(peer, drone).upload(SHOW_PATH, data)
    lat, lon, alt = DEFAULT_ORIGIN
    persistent = {P.SHOW_ORIG_LAT: geo.deg_to_e7(lat), P.SHOW_ORIG_LON: geo.deg_to_e7(lon), P.SHOW_ORIG_ALT: alt,
                  P.SHOW_HEADING: 0.0, P.SHOW_RTK_LOSS: 1}  # fmt: skip
    start = P.gps_start_to_params(gpstime.unix_to_gps(time.time()) + start_in_s)
    for name, value in {**persistent, **start, P.SHOW_AUTH: 1}.items():
        assert await set_param(peer, drone, name, value) == value
    return data


async def boot_instant(peer) -> float:
    """Loop time (s) of the drone's last boot: receive time - time_boot_ms of its next GLOBAL_POSITION_INT."""
    message = await peer.expect("GLOBAL_POSITION_INT", since=peer.mark(), timeout_s=2.0)
    return asyncio.get_running_loop().time() - message.time_boot_ms / 1000


async def silence_after(peer, mark: int, timeout_s: float = 5.0) -> float:
    """Seconds from now until the next message of any kind arrives after ``mark``."""
    loop = asyncio.get_running_loop()
    started = loop.time()
    async with asyncio.timeout(timeout_s):
        while len(peer.received) <= mark:
            await asyncio.sleep(0.01)
    return loop.time() - started


async def test_a_commanded_reboot_is_silent_then_boots_disarmed_keeping_file_key_and_persistent_params(peer):
    async with SimFleet(1, gcs=peer.address, signing_key=KEY, faults=FaultPlan(fleet={"reboot_s": REBOOT_S})) as fleet:
        enable_signing(peer.mav, KEY)  # the peer drops anything not signed with KEY
        drone = fleet.endpoints[0]
        data = await prepare(peer, fleet)
        booted_before = await boot_instant(peer)
        ack = await command(peer, drone, reboot())
        assert ack.result == MavResult.ACCEPTED
        mark = peer.mark()
        peer.send_raw(P.encode_param_set(peer.codec, 1, 1, P.SHOW_AUTH, 1, P.INT32), drone)  # unheard while rebooting
        assert await silence_after(peer, mark) >= REBOOT_S - 0.1
        assert await boot_instant(peer) - booted_before >= REBOOT_S  # time_boot_ms restarted from 0 when back
        heartbeat = await peer.expect("HEARTBEAT", since=peer.mark(), timeout_s=2.0)
        assert heartbeat.custom_mode == ShowStage.IDLE and not heartbeat.base_mode & ARMED
        for name in (P.SHOW_AUTH, P.SHOW_START_S, P.SHOW_START_MS):
            assert await get_param(peer, drone, name) == 0, name
        assert await get_param(peer, drone, P.SHOW_RTK_LOSS) == 1
        assert await get_param(peer, drone, P.SHOW_ORIG_LAT) == geo.deg_to_e7(DEFAULT_ORIGIN[0])
        assert await get_param(peer, drone, P.SHOW_CRC) == mavftp_crc32(data)
        rejects = fleet.vehicles[0].codec.rejects[RejectReason.BAD_SIGNATURE]
        peer.send_raw(bytes(request_message(1, 1, 148).pack(make_mavlink(255, 190))), drone)  # unsigned
        await fleet.wait_until(lambda f: f.vehicles[0].codec.rejects[RejectReason.BAD_SIGNATURE] > rejects, 2.0)
        assert (await command(peer, drone, arm_disarm(1, 1, True))).result == MavResult.ACCEPTED  # the file is still there


async def test_a_reboot_is_refused_while_armed_and_param1_other_than_1_is_unsupported(peer):
    async with SimFleet(1, gcs=peer.address) as fleet:
        drone = fleet.endpoints[0]
        await prepare(peer, fleet)
        assert (await command(peer, drone, arm_disarm(1, 1, True))).result == MavResult.ACCEPTED
        booted_before = await boot_instant(peer)
        assert (await command(peer, drone, reboot())).result == MavResult.TEMPORARILY_REJECTED
        assert (await command(peer, drone, arm_disarm(1, 1, False))).result == MavResult.ACCEPTED
        assert (await command(peer, drone, reboot(0))).result == MavResult.UNSUPPORTED
        assert abs(await boot_instant(peer) - booted_before) < 0.1  # no reboot happened
        assert await get_param(peer, drone, P.SHOW_AUTH) == 1


async def test_a_reboot_fault_before_the_start_leaves_the_drone_disarmed_on_the_ground(peer):
    async with SimFleet(1, gcs=peer.address) as fleet:
        drone, vehicle = fleet.endpoints[0], fleet.vehicles[0]
        await prepare(peer, fleet, start_in_s=1.5)
        start_gps_s = vehicle.params.start_time_gps_s()
        assert (await command(peer, drone, arm_disarm(1, 1, True))).result == MavResult.ACCEPTED
        await fleet.wait_until(lambda f: f.vehicles[0].stage == ShowStage.WAITING, 2.0)
        # the API form of a fault file's `reboot_at_s` / `reboot_s`, set while the fleet runs
        vehicle.faults = dataclasses.replace(vehicle.faults, reboot_at_s=fleet.world.sim_time_s() + 0.1, reboot_s=0.5)
        mark = peer.mark()
        await fleet.wait_until(lambda f: f.vehicles[0].booting, 2.0)
        await fleet.wait_until(lambda f: not f.vehicles[0].booting, 2.0)
        heartbeat = await peer.expect("HEARTBEAT", since=mark, timeout_s=2.0)
        assert heartbeat.custom_mode == ShowStage.IDLE and not heartbeat.base_mode & ARMED
        await fleet.wait_until(lambda f: f.vehicles[0].gps_time_s > start_gps_s + 0.5, 3.0)
        assert vehicle.stage == ShowStage.IDLE and not vehicle.airborne and vehicle.params.start_time_gps_s() is None


async def test_a_reboot_during_an_upload_boots_from_the_half_written_file_and_refuses_it(peer):
    async with SimFleet(1, gcs=peer.address, faults=FaultPlan(fleet={"reboot_s": 0.3})) as fleet:
        drone = fleet.endpoints[0]
        ftp = FtpPeer(peer, drone)
        await ftp.upload(SHOW_PATH, show_file_bytes(hop_positions(fleet.takeoff_show[0])))
        assert await get_param(peer, drone, P.SHOW_CRC) != 0
        _, reply = await ftp.op(FtpOpcode.CREATE_FILE, data=path_data(SHOW_PATH))  # a new upload, cut by the reboot
        _, written = await ftp.op(FtpOpcode.WRITE_FILE, reply.session, 0, b"half a show file")
        written.raise_for_nak()
        assert (await command(peer, drone, reboot())).result == MavResult.ACCEPTED
        await fleet.wait_until(lambda f: not f.vehicles[0].booting, 2.0)
        assert await get_param(peer, drone, P.SHOW_CRC) == 0
        assert (await command(peer, drone, arm_disarm(1, 1, True))).result == MavResult.DENIED


def test_the_reboot_fault_loads_from_yaml_and_bad_values_name_the_key():
    plan = load_faults(Path(__file__).resolve().parents[2] / "config" / "faults" / "reboot-before-start.yaml")
    assert plan.for_drone(3).reboot_at_s == 6.0 and plan.for_drone(3).reboot_s == 2.0
    assert plan.for_drone(0).reboot_at_s is None and plan.for_drone(0).reboot_s == 2.0
    for bad, key in (({"reboot_at_s": "soon"}, "drones.1.reboot_at_s"), ({"reboot_s": -1}, "drones.1.reboot_s")):
        with pytest.raises(InputError, match=key):
            faults_from_dict({"drones": {1: bad}}, "f.yaml")
