"""The station verifies incoming MAVLink 2 signatures: signed drones are heard (once they answer the
liveness challenge, see test_link_admission.py), the rest dropped and counted."""

from __future__ import annotations

import asyncio
import secrets
import socket
import time

from fleet.mavlink.codec import MavCodec, mavlink2
from fleet.mavlink.commands import MavCmd
from fleet.mavlink.link import MavlinkLink
from fleet.mavlink.signing import TICKS_PER_S, TimestampStore, enable_signing, is_signed, timestamp_now
from fleet.mavlink.timesync import Timesync
from fleet.state import DroneId
from gcs.commands import CommandClient
from sitl.fleet import SimFleet
from testkit import wait_until

KEY = bytes(range(32))


def heartbeat(codec: MavCodec) -> bytes:
    message = mavlink2.MAVLink_heartbeat_message(mavlink2.MAV_TYPE_QUADROTOR, mavlink2.MAV_AUTOPILOT_PX4, 0, 0, 0, 3)
    return codec.encode(message)


async def answer_challenge(sock: socket.socket, codec: MavCodec, timeout_s: float = 5.0) -> None:
    """Receive the station's liveness challenge (a signed TIMESYNC request) on ``sock`` and answer it as firmware does."""
    loop = asyncio.get_running_loop()
    sock.setblocking(False)
    async with asyncio.timeout(timeout_s):
        while True:
            data, station = await loop.sock_recvfrom(sock, 4096)
            for message in codec.parse_datagram(data):
                if message.get_type() == "TIMESYNC" and Timesync.decode(message).is_request:
                    answer = Timesync.decode(message).answer(time.monotonic_ns(), message.get_srcSystem(), message.get_srcComponent())
                    sock.sendto(answer.encode(codec), station)
                    return


def udp_peer() -> tuple[socket.socket, DroneId]:
    """A loopback socket standing in for a drone, and the identity system id 1 would get from it."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    host, port = sock.getsockname()
    return sock, DroneId(host, port, 1)


async def test_a_signed_fleet_is_heard_and_commanded_and_unsigned_or_forged_heartbeats_are_dropped():
    async with MavlinkLink(bind=("127.0.0.1", 0), signing=KEY) as link:
        async with SimFleet(3, gcs=link.local_address, signing_key=KEY):
            drones = await link.wait_for_drones(3, timeout_s=5.0)
            assert len(drones) == 3
            outcome = await CommandClient(link).command_fleet(drones, MavCmd.SET_MESSAGE_INTERVAL, (33, 100_000))
            assert sorted(outcome.accepted) == sorted(drones)
            rejected_before = link.rejected["bad_signature"]

            unsigned_sock, unsigned_id = udp_peer()
            forged_sock, forged_id = udp_peer()
            forger = MavCodec(1, 1)
            enable_signing(forger.mav, secrets.token_bytes(32))  # signed, but with the wrong key
            with unsigned_sock, forged_sock:
                unsigned_sock.sendto(heartbeat(MavCodec(1, 1)), link.local_address)
                forged_sock.sendto(heartbeat(forger), link.local_address)
                await wait_until(lambda: link.rejected["bad_signature"] >= rejected_before + 2)
            assert unsigned_id not in link.fleet and forged_id not in link.fleet
            assert len(link.fleet) == 3


async def test_the_same_system_id_on_two_endpoints_keeps_separate_signing_timestamps():
    """Beyond 250 drones system ids repeat; a drone whose clock is behind another's is not a replay."""
    async with MavlinkLink(bind=("127.0.0.1", 0), signing=KEY) as link:
        ahead_sock, ahead_id = udp_peer()
        behind_sock, behind_id = udp_peer()
        ahead, behind = MavCodec(1, 1), MavCodec(1, 1)
        now = timestamp_now()
        enable_signing(ahead.mav, KEY, timestamp=now + 10 * TICKS_PER_S)
        enable_signing(behind.mav, KEY, timestamp=now)
        with ahead_sock, behind_sock:
            ahead_sock.sendto(heartbeat(ahead), link.local_address)
            await answer_challenge(ahead_sock, ahead)
            await wait_until(lambda: ahead_id in link.fleet)
            behind_sock.sendto(heartbeat(behind), link.local_address)
            await answer_challenge(behind_sock, behind)
            await wait_until(lambda: behind_id in link.fleet)
            # a replay within one endpoint's stream is still refused
            frame = heartbeat(behind)
            behind_sock.sendto(frame, link.local_address)
            behind_sock.sendto(frame, link.local_address)
            await wait_until(lambda: link.rejected["bad_signature"] >= 1)
        assert link.rejected["bad_signature"] == 1


async def test_the_setup_link_hears_keyless_drones_but_still_drops_wrong_signatures_and_tells_signed_from_unsigned():
    async with MavlinkLink(bind=("127.0.0.1", 0), signing=KEY, accept_unsigned=True) as link:
        keyless_sock, keyless_id = udp_peer()
        keyed_sock, keyed_id = udp_peer()
        forged_sock, forged_id = udp_peer()
        keyed, forger = MavCodec(1, 1), MavCodec(1, 1)
        enable_signing(keyed.mav, KEY)
        enable_signing(forger.mav, secrets.token_bytes(32))
        with keyless_sock, keyed_sock, forged_sock, link.subscribe({"HEARTBEAT"}) as beats:
            keyless_sock.sendto(heartbeat(MavCodec(1, 1)), link.local_address)
            keyed_sock.sendto(heartbeat(keyed), link.local_address)
            forged_sock.sendto(heartbeat(forger), link.local_address)
            await answer_challenge(keyed_sock, keyed)  # only the signed drone is challenged
            heard = dict([await beats.get(5.0), await beats.get(5.0)])
            await wait_until(lambda: link.rejected["bad_signature"] == 1)
            assert set(heard) == {keyless_id, keyed_id} and forged_id not in link.fleet
            assert not is_signed(heard[keyless_id]) and is_signed(heard[keyed_id])
            link.accept_unsigned = False  # provisioning done: from now on only signed frames count
            keyless_sock.sendto(heartbeat(MavCodec(1, 1)), link.local_address)
            await wait_until(lambda: link.rejected["bad_signature"] == 2)


async def test_a_link_that_starts_signing_never_sends_a_timestamp_behind_one_it_sent_or_reserved(tmp_path):
    store = TimestampStore(tmp_path / "ts")
    store._write(timestamp_now() + 100 * TICKS_PER_S)  # a previous run reserved timestamps 100 s ahead of the clock
    reserved = store.reserved
    async with MavlinkLink(bind=("127.0.0.1", 0), timestamps=TimestampStore(tmp_path / "ts")) as link:
        link.set_signing(KEY)
        first = link.codec.mav.signing.timestamp
        assert first >= reserved
        fresh = link.fresh_signing_timestamp()
        assert fresh >= first and link.codec.mav.signing.timestamp > fresh
        link.set_signing(bytes(32 * [7]))  # a new key: still forward
        assert link.codec.mav.signing.timestamp > fresh
