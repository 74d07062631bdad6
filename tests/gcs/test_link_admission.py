"""Admission on a signed link: a signed frame replayed from a new endpoint makes no drone record, and
a genuine drone at a new endpoint is admitted once it answers the station's TIMESYNC challenge."""

from __future__ import annotations

import asyncio
import logging
import os
import socket
import time

from pymavlink.dialects.v20 import ardupilotmega as pymavlink2

from fleet.mavlink.admission import ChallengePolicy
from fleet.mavlink.codec import MavCodec, mavlink2
from fleet.mavlink.commands import MavCmd
from fleet.mavlink.link import MavlinkLink
from fleet.mavlink.signing import enable_signing, is_signed
from fleet.mavlink.timesync import Timesync
from fleet.state import DroneId
from gcs.commands import CommandClient
from sitl.fleet import SimFleet
from testkit import wait_until

KEY = os.urandom(32)
STATION = (255, 190)  # the station's system and component ids
OTHER_STATION = (254, 190)  # another key holder: its own signing stream, so it cannot make the station's look replayed
STATION_STREAM = (0, *STATION)  # (link id, system, component) of the station's signed frames
TELEMETRY = {"HEARTBEAT", "SYS_STATUS", "GLOBAL_POSITION_INT", "GPS_RAW_INT", "SYSTEM_TIME", "BATTERY_STATUS"}


def loopback_socket() -> socket.socket:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.setblocking(False)
    return sock


async def next_message(sock: socket.socket, parser: pymavlink2.MAVLink, mtype: str, timeout_s: float = 5.0):
    """The next ``mtype`` message arriving on ``sock``, parsed by ``parser``, and its raw frame."""
    loop = asyncio.get_running_loop()
    async with asyncio.timeout(timeout_s):
        while True:
            data = await loop.sock_recv(sock, 4096)
            for message in parser.parse_buffer(data) or []:
                if message.get_type() == mtype:
                    return message, bytes(message.get_msgbuf())


async def captured_frames(link: MavlinkLink, drone: DroneId, count: int) -> list[bytes]:
    """``count`` signed frames of ``drone`` as they went over the air, in order, from a HEARTBEAT on."""
    frames: list[bytes] = []
    with link.subscribe(TELEMETRY, drone) as heard:
        while len(frames) < count:
            _, message = await heard.get(5.0)
            if frames or message.get_type() == "HEARTBEAT":
                frames.append(bytes(message.get_msgbuf()))
    return frames


async def answer_to_another_request(drone: tuple[str, int], sysid: int, nonce: int) -> bytes:
    """The drone's signed answer to a TIMESYNC request that a key holder (another station, system 254) sent it."""
    station_codec = MavCodec(*OTHER_STATION)
    enable_signing(station_codec.mav, KEY)
    with loopback_socket() as sock:
        sock.sendto(Timesync(0, nonce, sysid, 1).encode(station_codec), drone)
        loop = asyncio.get_running_loop()
        async with asyncio.timeout(5.0):
            while True:
                for message in station_codec.parse_datagram(await loop.sock_recv(sock, 4096)):
                    if message.get_type() == "TIMESYNC":
                        answer = Timesync.decode(message)
                        # the simulated firmware answers as ArduPilot and PX4 do: signed, echoed, addressed back
                        assert is_signed(message) and message.get_srcSystem() == sysid
                        assert answer.ts1_ns == nonce and answer.tc1_ns > 0
                        assert (answer.target_system, answer.target_component) == OTHER_STATION
                        return bytes(message.get_msgbuf())


async def test_a_signed_frame_replayed_from_a_new_endpoint_makes_no_drone_record_and_is_counted(caplog):
    caplog.set_level(logging.WARNING, logger="droneshow.link")
    n, target = 3, 1
    policy = ChallengePolicy(attempts=3, timeout_s=0.0)  # re-challenge on every frame: the bound shows at once
    async with MavlinkLink(bind=("127.0.0.1", 0), signing=KEY, challenges=policy) as link:
        async with SimFleet(n, gcs=link.local_address, signing_key=KEY) as sim:
            drones = await link.wait_for_drones(n, timeout_s=10.0)
            assert len(drones) == n
            assert link.rejected["unproven_endpoint"] == 0  # genuine drones answered: nothing they sent was lost
            victim = DroneId(*sim.endpoints[target], sim.vehicles[target].system_id)
            captured = await captured_frames(link, victim, policy.attempts)
            captured.append(await answer_to_another_request(sim.endpoints[target], victim.sysid, nonce=12345))
            known, bad_before = set(link.drones), link.rejected["bad_signature"]

            with loopback_socket() as attacker:  # a new endpoint that holds no key, only captured frames
                attacker_id = DroneId(*attacker.getsockname(), victim.sysid)
                parser = pymavlink2.MAVLink(None)  # keyless: reads signed frames without checking them
                nonces = set()
                for frame in captured[:-1]:
                    attacker.sendto(frame, link.local_address)
                    challenge, raw = await next_message(attacker, parser, "TIMESYNC")  # the station asks for proof
                    request = Timesync.decode(challenge)
                    assert request.is_request and raw[2] & mavlink2.MAVLINK_IFLAG_SIGNED
                    assert (request.target_system, request.target_component) == (victim.sysid, 1)
                    nonces.add(request.ts1_ns)
                assert len(nonces) == 1 and 12345 not in nonces
                attacker.sendto(captured[-1], link.local_address)  # the only signed answer it has echoes another number
                await wait_until(lambda: link.rejected["unproven_endpoint"] == len(captured))
                attacker.sendto(captured[0], link.local_address)  # once more: now a replay within the endpoint's stream
                await wait_until(lambda: link.rejected["bad_signature"] == bad_before + 1)
                try:
                    extra = attacker.recv(4096)
                except BlockingIOError:
                    extra = None
                assert extra is None, "no challenge beyond the policy's attempts"

            assert attacker_id not in link.fleet and set(link.drones) == known  # no phantom drone
            assert any(str(attacker_id) in r.getMessage() for r in caplog.records if r.levelno == logging.WARNING)
            # the genuine drones are unaffected: still heard, and they obey signed commands
            attack_over_s = time.monotonic()  # the clock of the fleet record's last_seen_s
            await wait_until(lambda: all(link.fleet[d].last_seen_s > attack_over_s for d in drones))
            outcome = await CommandClient(link).command_fleet(drones, MavCmd.SET_MESSAGE_INTERVAL, (33, 100_000))
            assert sorted(outcome.accepted) == sorted(drones)


async def test_a_genuine_drone_at_a_new_endpoint_is_admitted_once_it_answers_the_challenge():
    async with MavlinkLink(bind=("127.0.0.1", 0), signing=KEY) as link:
        async with SimFleet(1, gcs=link.local_address, signing_key=KEY):
            (before,) = await link.wait_for_drones(1, timeout_s=10.0)
        async with SimFleet(1, gcs=link.local_address, signing_key=KEY) as sim:  # the same drone, back on a new port
            moved = DroneId(*sim.endpoints[0], sim.vehicles[0].system_id)
            assert moved.sysid == before.sysid and moved.port != before.port
            assert moved in await link.wait_for_drones(2, timeout_s=10.0)
            # before any command, the station sent it one signed frame: the challenge it answered
            assert STATION_STREAM in sim.vehicles[0].codec.mav.signing.stream_timestamps
            outcome = await CommandClient(link).command_fleet([moved], MavCmd.SET_MESSAGE_INTERVAL, (33, 100_000))
            assert outcome.accepted == [moved]
            assert link.rejected["unproven_endpoint"] == 0
