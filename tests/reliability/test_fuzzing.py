"""Random and mutated datagrams (hypothesis, bounded) at the station's port and at a drone's port at once.

Neither end crashes or hangs, and the rejects are counted. The same holds for a keyed drone and a
station on the setup link (signing, but also hearing unsigned frames), fed signed frames mutated too.
The show-file decoder and the RTCM reassembler are fuzzed in tests/fleet (test_showfile.py, test_rtcm.py).
"""

from __future__ import annotations

import asyncio
import socket

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from fleet.mavlink.codec import MavCodec, mavlink2
from fleet.mavlink.link import MavlinkLink
from fleet.mavlink.signing import enable_signing
from sitl.fleet import SimFleet

ANSWER_TIMEOUT_S = 5.0

KEY = bytes(range(32))


def valid_frames(key: bytes | None) -> list[bytes]:
    """Well-formed frames of both directions, signed with ``key`` when given."""
    drone, station = MavCodec(1, 1), MavCodec(255, 190)
    if key is not None:
        enable_signing(drone.mav, key)
        enable_signing(station.mav, key)
    return [
        drone.encode(mavlink2.MAVLink_heartbeat_message(2, 3, 0, 3, 4, 3)),
        drone.encode(mavlink2.MAVLink_command_ack_message(400, 0, 0, 0, 255, 190)),
        drone.encode(mavlink2.MAVLink_param_value_message(b"SHOW_CRC", 0.0, 6, 20, 3)),
        station.encode(mavlink2.MAVLink_command_long_message(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)),
        station.encode(mavlink2.MAVLink_param_set_message(1, 1, b"SHOW_START_S", 1.0, 6)),
        station.encode(mavlink2.MAVLink_file_transfer_protocol_message(0, 1, 1, [7] * 251)),
        station.encode(mavlink2.MAVLink_gps_rtcm_data_message(0, 180, [0xD3] * 180)),
        # unmutated, a no-op: the drone's own key again (or, keyless, a removal), so only mutations test it
        station.encode(mavlink2.MAVLink_setup_signing_message(1, 1, list(key or bytes(32)), 1 if key else 0)),
    ]


@st.composite
def mutated_frame(draw, frames: list[bytes]) -> bytes:
    """One of ``frames`` with 1..4 bytes overwritten, or cut short."""
    frame = bytearray(draw(st.sampled_from(frames)))
    for _ in range(draw(st.integers(1, 4))):
        frame[draw(st.integers(0, len(frame) - 1))] = draw(st.integers(0, 255))
    return bytes(frame[: draw(st.integers(1, len(frame)))])


def datagrams(key: bytes | None = None):
    frames = valid_frames(key)
    return st.lists(st.one_of(st.binary(min_size=1, max_size=300), mutated_frame(frames)), min_size=20, max_size=200)


async def fire(datagrams: list[bytes], key: bytes | None = None) -> None:
    async with (
        MavlinkLink(bind=("127.0.0.1", 0), signing=key, accept_unsigned=key is not None) as link,
        SimFleet(1, gcs=link.local_address, record=False, signing_key=key) as sim,
    ):
        drone = (await link.wait_for_drones(1, timeout_s=ANSWER_TIMEOUT_S))[0]
        vehicle = sim.vehicles[0]
        link_before, drone_before = sum(link.rejected.values()), vehicle.rejected
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as hostile:
            hostile.bind(("127.0.0.1", 0))
            for i, data in enumerate(datagrams):
                hostile.sendto(data, link.local_address)
                hostile.sendto(data, sim.endpoints[0])
                if i % 20 == 19:
                    await asyncio.sleep(0.005)  # let both ends read their sockets (bounded buffers)
            # both still answer: the drone acknowledges a command from the station over the same sockets
            with link.subscribe({"COMMAND_ACK"}, drone) as acks:
                link.send(drone, mavlink2.MAVLink_command_long_message(drone.sysid, 1, 512, 0, 0, 0, 0, 0, 0, 0, 0))
                _, ack = await acks.get(ANSWER_TIMEOUT_S)
        assert ack.command == 512
        assert sum(link.rejected.values()) > link_before
        assert vehicle.rejected > drone_before
        assert vehicle.alive
        if key is not None:
            assert vehicle.codec.mav.signing.secret_key == key  # no mutated SETUP_SIGNING took the drone over


FUZZ_SETTINGS = settings(deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])


@settings(FUZZ_SETTINGS, max_examples=12)
@given(datagrams())
def test_random_and_mutated_datagrams_at_both_ports_are_counted_and_neither_end_stops(datagrams):
    asyncio.run(asyncio.wait_for(fire(datagrams), 30.0))


@settings(FUZZ_SETTINGS, max_examples=6)
@given(datagrams(KEY))
def test_mutated_signed_frames_at_a_keyed_drone_and_a_setup_link_station_are_counted_and_neither_end_stops(datagrams):
    asyncio.run(asyncio.wait_for(fire(datagrams, KEY), 30.0))
