"""MAVLink 2 signing on the drone, and link faults applied in its datagram path."""

import asyncio
import time

import pytest

from fleet.mavlink.codec import RejectReason, make_mavlink, mavlink2
from fleet.mavlink.commands import MavResult, arm_disarm, request_message
from fleet.mavlink.signing import TICKS_PER_S, enable_signing, is_signed, timestamp_now
from sitl.faults import FaultPlan
from sitl.fleet import SimFleet
from sitl_helpers import command

KEY = bytes(range(32))


async def test_a_drone_with_a_key_answers_only_signed_frames_and_rejects_replays(peer):
    async with SimFleet(1, gcs=peer.address, signing_key=KEY) as fleet:
        drone, vehicle = fleet.endpoints[0], fleet.vehicles[0]
        with pytest.raises(TimeoutError):  # unsigned
            await command(peer, drone, arm_disarm(1, 1, True), timeout_s=0.5)
        wrong = make_mavlink(255, 190)
        enable_signing(wrong, bytes(32))
        peer.send_raw(bytes(request_message(1, 1, 148).pack(wrong)), drone)
        enable_signing(peer.mav, KEY)
        frame = bytes(arm_disarm(1, 1, True).pack(peer.mav))
        mark = peer.mark()
        peer.send_raw(frame, drone)
        ack = await peer.expect("COMMAND_ACK", since=mark)
        assert ack.result == MavResult.DENIED and is_signed(ack)  # no show, but answered, and signed
        peer.send_raw(frame, drone)  # the same frame again is a replay
        with pytest.raises(TimeoutError):
            await peer.expect("COMMAND_ACK", since=peer.mark(), timeout_s=0.5)
        assert vehicle.codec.rejects[RejectReason.BAD_SIGNATURE] >= 3


async def test_a_keyed_drone_signs_with_timestamps_that_keep_up_with_its_gnss_clock(peer):
    """A station started later refuses a new stream over a minute behind its clock, so the drone's must keep up."""
    async with SimFleet(1, gcs=peer.address, signing_key=KEY):
        enable_signing(peer.mav, KEY)
        started = timestamp_now()
        heartbeat = await peer.expect(
            "HEARTBEAT", lambda m: signing_timestamp(m) >= started + 2 * TICKS_PER_S, since=peer.mark(), timeout_s=5.0
        )
        assert is_signed(heartbeat)
        assert abs(signing_timestamp(heartbeat) - timestamp_now()) < 1.1 * TICKS_PER_S


def signing_timestamp(message) -> int:
    """The 48-bit timestamp in the signature block of a received signed frame."""
    return int.from_bytes(bytes(message.get_msgbuf()[-12:-6]), "little")


async def test_downlink_loss_drops_about_the_configured_share_of_telemetry(peer):
    plan = FaultPlan(drones={1: {"link": {"loss_down": 0.5}}})
    async with SimFleet(2, gcs=peer.address, faults=plan) as fleet:
        for drone in fleet.endpoints:
            for msg_id in (mavlink2.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, mavlink2.MAVLINK_MSG_ID_LOCAL_POSITION_NED):
                peer.send(mavlink2.MAVLink_command_long_message(0, 1, 511, 0, msg_id, 40_000, 0, 0, 0, 0, 0), drone)
        await peer.expect("GLOBAL_POSITION_INT", sender=fleet.endpoints[1], since=peer.mark())
        mark = peer.mark()
        await asyncio.sleep(2.0)  # a measuring window
        clean = peer.count("LOCAL_POSITION_NED", since=mark, sender=fleet.endpoints[0])
        lossy = peer.count("LOCAL_POSITION_NED", since=mark, sender=fleet.endpoints[1])
        assert clean > 40
        assert 0.3 < lossy / clean < 0.7
        assert fleet.vehicles[1].shaper.dropped_down > 0 and fleet.vehicles[0].shaper.dropped_down == 0


async def test_latency_delays_replies_and_corruption_is_counted_not_crashing(peer):
    plan = FaultPlan(drones={0: {"link": {"latency_s": 0.2}}, 1: {"link": {"corrupt": 1.0}}})
    async with SimFleet(2, gcs=peer.address, faults=plan) as fleet:
        started = time.monotonic()
        ack = await command(peer, fleet.endpoints[0], request_message(1, 1, 148))
        assert ack.result == MavResult.ACCEPTED
        assert time.monotonic() - started >= 0.4  # 0.2 s up and 0.2 s down
        for _ in range(20):
            peer.send(request_message(2, 1, 148), fleet.endpoints[1])
        await fleet.wait_until(lambda f: f.vehicles[1].rejected >= 15, 3.0)


async def test_duplicated_uplink_is_answered_twice_and_reordering_still_delivers_everything(peer):
    plan = FaultPlan(drones={0: {"link": {"duplicate": 1.0}}, 1: {"link": {"reorder": 0.5}}})
    async with SimFleet(2, gcs=peer.address, faults=plan) as fleet:
        mark = peer.mark()
        peer.send(request_message(1, 1, 148), fleet.endpoints[0])
        await peer.expect("AUTOPILOT_VERSION", sender=fleet.endpoints[0], since=mark)
        # duplicated both ways: 2 requests in, each reply out twice
        await asyncio.wait_for(_until(lambda: peer.count("AUTOPILOT_VERSION", mark, fleet.endpoints[0]) >= 4), 2.0)
        mark = peer.mark()
        for i in range(20):
            peer.send(mavlink2.MAVLink_param_request_read_message(2, 1, b"", i % 13), fleet.endpoints[1])
        await asyncio.wait_for(_until(lambda: peer.count("PARAM_VALUE", mark, fleet.endpoints[1]) >= 20), 3.0)


async def _until(condition, poll_s: float = 0.02):
    while not condition():
        await asyncio.sleep(poll_s)
