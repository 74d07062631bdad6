"""A simulated drone over real UDP: telemetry streams, commands, parameters, bad datagrams."""

import asyncio
import time

import pytest

from fleet.mavlink import params as P
from fleet.mavlink.codec import MavCodec, mavlink2
from fleet.mavlink.commands import MavResult, arm_disarm, command_long, request_message, set_message_interval
from fleet.stage import ShowStage
from sitl.faults import FaultPlan
from sitl.fleet import SimFleet


async def command(peer, drone, message, timeout_s=3.0):
    mark = peer.mark()
    peer.send(message, drone)
    return await peer.expect("COMMAND_ACK", lambda m: m.command == message.command, since=mark, timeout_s=timeout_s)


async def test_each_drone_has_its_own_port_and_system_id_and_heartbeats_its_stage(peer):
    async with SimFleet(3, gcs=peer.address) as fleet:
        for k, endpoint in enumerate(fleet.endpoints):
            hb = await peer.expect("HEARTBEAT", sender=endpoint)
            assert hb.get_srcSystem() == k + 1
            assert hb.type == mavlink2.MAV_TYPE_QUADROTOR
            assert hb.custom_mode == ShowStage.IDLE
            assert not hb.base_mode & mavlink2.MAV_MODE_FLAG_SAFETY_ARMED
        assert len({port for _, port in fleet.endpoints}) == 3


async def test_system_ids_repeat_after_250_drones():
    fleet = SimFleet(252)
    ids = [k % 250 + 1 for k in range(252)]
    async with fleet:
        assert [v.system_id for v in fleet.vehicles] == ids
        assert fleet.vehicles[250].system_id == 1 and fleet.vehicles[251].system_id == 2


async def test_set_message_interval_changes_the_rate_and_disables_a_stream(peer):
    async with SimFleet(1, gcs=peer.address) as fleet:
        drone = fleet.endpoints[0]
        ack = await command(peer, drone, set_message_interval(1, 1, mavlink2.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 100_000))
        assert ack.result == MavResult.ACCEPTED
        ack = await command(peer, drone, set_message_interval(1, 1, mavlink2.MAVLINK_MSG_ID_SYS_STATUS, -1))
        assert ack.result == MavResult.ACCEPTED
        await peer.expect("GLOBAL_POSITION_INT", since=peer.mark())  # the new schedule has begun
        mark, start = peer.mark(), time.monotonic()
        await asyncio.sleep(2.0)  # a measuring window, not a wait for a condition
        elapsed = time.monotonic() - start
        rate = peer.count("GLOBAL_POSITION_INT", since=mark) / elapsed
        assert 8.0 <= rate <= 11.5
        assert peer.count("SYS_STATUS", since=mark) == 0
        ack = await command(peer, drone, set_message_interval(1, 1, 99999, 100_000))
        assert ack.result == MavResult.DENIED


async def test_message_intervals_read_back_as_set_by_both_requests(peer):
    """GET_MESSAGE_INTERVAL and REQUEST_MESSAGE(MESSAGE_INTERVAL, id) answer -1 disabled, 0 unknown, else us."""
    gpi, sys_status, heartbeat = (mavlink2.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, mavlink2.MAVLINK_MSG_ID_SYS_STATUS,
                                  mavlink2.MAVLINK_MSG_ID_HEARTBEAT)
    async with SimFleet(1, gcs=peer.address) as fleet:
        drone = fleet.endpoints[0]
        assert (await command(peer, drone, set_message_interval(1, 1, gpi, 100_000))).result == MavResult.ACCEPTED
        assert (await command(peer, drone, set_message_interval(1, 1, sys_status, -1))).result == MavResult.ACCEPTED
        asked = {
            gpi: command_long(1, 1, mavlink2.MAV_CMD_GET_MESSAGE_INTERVAL, gpi),
            sys_status: request_message(1, 1, mavlink2.MAVLINK_MSG_ID_MESSAGE_INTERVAL, sys_status),
            heartbeat: command_long(1, 1, mavlink2.MAV_CMD_GET_MESSAGE_INTERVAL, heartbeat),
            9999: request_message(1, 1, mavlink2.MAVLINK_MSG_ID_MESSAGE_INTERVAL, 9999),
        }
        answers = {}
        for stream, message in asked.items():
            mark = peer.mark()
            assert (await command(peer, drone, message)).result == MavResult.ACCEPTED
            reply = await peer.expect("MESSAGE_INTERVAL", lambda m, s=stream: m.message_id == s, since=mark)
            answers[stream] = reply.interval_us
        assert answers == {gpi: 100_000, sys_status: -1, heartbeat: 1_000_000, 9999: 0}
        too_big = command_long(1, 1, mavlink2.MAV_CMD_GET_MESSAGE_INTERVAL, 99999)  # no uint16 message id
        assert (await command(peer, drone, too_big)).result == MavResult.DENIED


async def test_request_message_sends_autopilot_version_with_bytewise_params_and_ftp(peer):
    async with SimFleet(1, gcs=peer.address) as fleet:
        mark = peer.mark()
        ack = await command(peer, fleet.endpoints[0], request_message(1, 1, mavlink2.MAVLINK_MSG_ID_AUTOPILOT_VERSION))
        assert ack.result == MavResult.ACCEPTED
        version = await peer.expect("AUTOPILOT_VERSION", since=mark)
        assert version.capabilities & mavlink2.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
        assert version.capabilities & mavlink2.MAV_PROTOCOL_CAPABILITY_FTP


async def test_arming_without_a_show_is_denied_and_unknown_commands_unsupported(peer):
    async with SimFleet(1, gcs=peer.address) as fleet:
        drone = fleet.endpoints[0]
        assert (await command(peer, drone, arm_disarm(1, 1, True))).result == MavResult.DENIED
        assert not fleet.vehicles[0].armed
        assert (await command(peer, drone, command_long(1, 1, 31000))).result == MavResult.UNSUPPORTED
        assert (await command(peer, drone, command_long(1, 1, mavlink2.MAV_CMD_NAV_LAND))).result == MavResult.DENIED


async def test_commands_for_another_system_id_are_not_answered(peer):
    async with SimFleet(1, gcs=peer.address) as fleet:
        with pytest.raises(TimeoutError):
            await command(peer, fleet.endpoints[0], arm_disarm(7, 1, True), timeout_s=0.5)


async def test_param_list_read_and_set_with_read_only_params_refusing_writes(peer):
    codec = MavCodec(255, 190)
    async with SimFleet(1, gcs=peer.address) as fleet:
        drone = fleet.endpoints[0]
        mark = peer.mark()
        peer.send(mavlink2.MAVLink_param_request_list_message(1, 1), drone)
        await peer.expect("PARAM_VALUE", lambda m: m.param_index == len(P.SHOW_PARAMS) - 1, since=mark)
        names = {P.decode_param(m)[0] for m, _ in peer.received[mark:] if m.get_type() == "PARAM_VALUE"}
        assert names == set(P.SHOW_PARAMS)

        start = 1_400_000_000  # GPS seconds above 2**24: a float cast would lose the last bits
        for name, value in ((P.SHOW_START_S, start + 3), (P.SHOW_CRC, 0xDEADBEEF)):
            mark = peer.mark()
            peer.send_raw(P.encode_param_set(codec, 1, 1, name, value, P.SHOW_PARAMS[name].param_type), drone)
            reply = await peer.expect("PARAM_VALUE", lambda m, n=name: P.decode_param(m)[0] == n, since=mark)
            expected = start + 3 if name == P.SHOW_START_S else 0  # SHOW_CRC is read-only
            assert P.decode_param(reply)[1] == expected
        mark = peer.mark()
        peer.send(mavlink2.MAVLink_param_request_read_message(1, 1, b"SHOW_START_S", -1), drone)
        reply = await peer.expect("PARAM_VALUE", since=mark)
        assert P.decode_param(reply)[:2] == (P.SHOW_START_S, start + 3)


async def test_system_time_follows_the_gnss_clock_with_its_offset(peer):
    plan = FaultPlan(drones={1: {"clock_offset_s": 0.5}})
    async with SimFleet(2, gcs=peer.address, faults=plan) as fleet:
        times = {}
        for k, endpoint in enumerate(fleet.endpoints):
            message = await peer.expect("SYSTEM_TIME", sender=endpoint, since=peer.mark())
            times[k] = message.time_unix_usec * 1e-6 - time.time()
        assert abs(times[0]) < 0.1
        assert abs(times[1] - 0.5) < 0.1


async def test_gps_raw_int_reports_a_3d_fix_with_metre_accuracy(peer):
    async with SimFleet(1, gcs=peer.address) as fleet:
        gps = await peer.expect("GPS_RAW_INT", since=peer.mark())
        assert gps.fix_type == 3 and gps.satellites_visible > 5
        assert 500 <= gps.h_acc <= 5000  # mm
        position = await peer.expect("GLOBAL_POSITION_INT", since=peer.mark())
        assert abs(position.lat * 1e-7 - fleet.origin[0]) < 1e-3


async def test_malformed_and_corrupt_datagrams_are_counted_and_survived(peer):
    async with SimFleet(1, gcs=peer.address) as fleet:
        drone = fleet.endpoints[0]
        good = bytes(mavlink2.MAVLink_param_request_read_message(1, 1, b"SHOW_AUTH", -1).pack(peer.mav))
        corrupt = bytearray(good)
        corrupt[12] ^= 0xFF
        for junk in (b"\x00\x01garbage", bytes(corrupt), b"\xfd" + bytes(300)):
            peer.send_raw(junk, drone)
        mark = peer.mark()
        peer.send_raw(bytes(mavlink2.MAVLink_param_request_read_message(1, 1, b"SHOW_AUTH", -1).pack(peer.mav)), drone)
        await peer.expect("PARAM_VALUE", since=mark)
        assert fleet.vehicles[0].rejected >= 3
        sys_status = await peer.expect("SYS_STATUS", since=peer.mark())
        assert sys_status.errors_comm >= 3



async def test_nan_and_infinite_command_params_are_answered_not_fatal(peer):
    async with SimFleet(1, gcs=peer.address) as fleet:
        drone = fleet.endpoints[0]
        nan, inf = float("nan"), float("inf")
        assert (await command(peer, drone, command_long(1, 1, 400, 1.0, nan))).result == MavResult.DENIED
        assert (await command(peer, drone, command_long(1, 1, 511, inf, 1e5))).result == MavResult.DENIED
        assert (await command(peer, drone, command_long(1, 1, 512, nan))).result == MavResult.DENIED
        assert (await command(peer, drone, command_long(1, 1, 176, 1.0, inf))).result == MavResult.UNSUPPORTED
        await peer.expect("HEARTBEAT", since=peer.mark())  # still alive and streaming


async def test_fuzzed_datagrams_never_stop_the_drone(peer):
    """Random bytes and randomly damaged valid frames of every handled type: counted, survived."""
    import random

    rng = random.Random(7)
    codec = MavCodec(255, 190)
    valid = [
        mavlink2.MAVLink_command_long_message(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0),
        mavlink2.MAVLink_param_set_message(1, 1, b"SHOW_AUTH", 0.0, 6),
        mavlink2.MAVLink_param_request_read_message(1, 1, b"SHOW_CRC", -1),
        mavlink2.MAVLink_file_transfer_protocol_message(0, 1, 1, [rng.randrange(256) for _ in range(251)]),
        mavlink2.MAVLink_gps_rtcm_data_message(rng.randrange(256), 180, [rng.randrange(256) for _ in range(180)]),
    ]
    async with SimFleet(1, gcs=peer.address) as fleet:
        drone = fleet.endpoints[0]
        for i in range(600):
            if i % 3 == 0:
                data = bytes(rng.randrange(256) for _ in range(rng.randrange(1, 300)))
            else:
                frame = bytearray(codec.encode(rng.choice(valid)))
                for _ in range(rng.randrange(1, 4)):
                    frame[rng.randrange(len(frame))] = rng.randrange(256)
                data = bytes(frame)
            peer.send_raw(data, drone)
            if i % 50 == 0:
                await asyncio.sleep(0.01)  # let the drone read its socket
        # random FTP payloads and RTCM fragments that pass the CRC reach their handlers too
        for i in range(100):
            peer.send(mavlink2.MAVLink_file_transfer_protocol_message(0, 1, 1, [rng.randrange(256) for _ in range(251)]), drone)
            peer.send(mavlink2.MAVLink_gps_rtcm_data_message(rng.randrange(256), rng.randrange(256), [rng.randrange(256) for _ in range(180)]), drone)
            if i % 20 == 0:
                await asyncio.sleep(0.01)  # keep within the socket's receive buffer
        await asyncio.sleep(0.2)
        mark = peer.mark()
        peer.send(mavlink2.MAVLink_param_request_read_message(1, 1, b"SHOW_AUTH", -1), drone)
        await peer.expect("PARAM_VALUE", since=mark)
        assert fleet.vehicles[0].rejected >= 300
        await peer.expect("HEARTBEAT", since=peer.mark())
