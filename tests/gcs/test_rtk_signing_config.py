"""RTK forwarding, signed commands, the fleet file and keygen: each against real peers or files."""

from __future__ import annotations

import asyncio
import contextlib
import socket
import stat
import subprocess
import sys
from pathlib import Path

import pytest
from pyrtcm import RTCMReader

from fleet.mavlink.codec import MavCodec, mavlink2
from fleet.mavlink.commands import MavCmd
from fleet.mavlink.link import MavlinkLink
from fleet.mavlink.rtcm import RtcmReassembler
from fleet.mavlink.signing import load_key, write_key
from gcs.commands import CommandClient
from gcs.fleet_config import FleetConfigError, load_fleet_config
from gcs.retry import Backoff
from gcs.rtk import RtkForwarder, RtkSourceError, file_source, open_source
from sitl.fleet import SimFleet
from testkit import REPO

DATA = Path(__file__).parents[1] / "data" / "rtcm"


@contextlib.asynccontextmanager
async def heard_drone(link: MavlinkLink):
    """(a raw UDP socket that ``link`` has heard as drone 1 by one HEARTBEAT, the codec to read what it receives)."""
    codec = MavCodec(1, 1)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as peer:
        peer.bind(("127.0.0.1", 0))
        peer.setblocking(False)
        peer.sendto(codec.encode(mavlink2.MAVLink_heartbeat_message(2, 0, 0, 0, 3, 3)), link.local_address)
        await link.wait_for_drones(1, timeout_s=2.0)
        yield peer, codec


async def test_rtk_frames_reach_a_drone_whole_and_the_bad_crc_frame_is_dropped():
    capture = (DATA / "pygpsdata-MIXED-RTCM3BADCRC.log").read_bytes()
    with open(DATA / "pygpsdata-MIXED-RTCM3BADCRC.log", "rb") as stream:
        good = [raw for raw, _ in RTCMReader(stream, quitonerror=0)]  # pyrtcm's own reading, as the reference
    async with MavlinkLink(bind=("127.0.0.1", 0)) as link, heard_drone(link) as (peer, codec):
        forwarder = RtkForwarder(link, file_source(DATA / "pygpsdata-MIXED-RTCM3BADCRC.log", loop=False))
        async with asyncio.timeout(5):
            await forwarder.run()
        assert forwarder.stats.bad_frames == 1
        reassembler, received = RtcmReassembler(), []
        loop = asyncio.get_running_loop()
        async with asyncio.timeout(5):
            while len(received) < forwarder.stats.frames:
                for message in codec.parse_datagram(await loop.sock_recv(peer, 4096)):
                    frame = reassembler.push_message(message)
                    if frame:
                        received.append(frame)
    assert forwarder.stats.frames == len(good) and len(good) > 0
    assert received == [bytes(raw) for raw in good]
    assert len(capture) > sum(map(len, received))  # the broken frame did not go out


def test_bad_rtk_source_names_the_spec():
    with pytest.raises(RtkSourceError, match="tcp:nohost"):
        open_source("tcp:nohost")
    with pytest.raises(RtkSourceError, match="no such file"):
        open_source("file:/nonexistent/capture.rtcm3")


async def test_a_signed_station_commands_a_fleet_that_ignores_unsigned_commands(tmp_path):
    key_path = tmp_path / "fleet.key"
    subprocess.run([sys.executable, "-m", "gcs.cli", "keygen", str(key_path)], check=True, cwd=REPO, capture_output=True)
    assert stat.S_IMODE(key_path.stat().st_mode) == 0o600
    key = load_key(key_path)
    async with MavlinkLink(bind=("127.0.0.1", 0), signing=key) as signed, MavlinkLink(bind=("127.0.0.1", 0)) as unsigned:
        async with SimFleet(2, gcs=signed.local_address, signing_key=key) as sim:
            drones = await signed.wait_for_drones(2, timeout_s=5.0)
            outcome = await CommandClient(signed).command_fleet(drones, MavCmd.SET_MESSAGE_INTERVAL, (33, 100_000))
            assert sorted(outcome.accepted) == sorted(drones)
            # the same command, unsigned, from another station on the drones' endpoints: ignored
            for drone in drones:
                unsigned.fleet.record(drone)
            quick = Backoff(max_retries=1, base_timeout_s=0.3)
            ignored = await CommandClient(unsigned, quick).command_fleet(drones, MavCmd.SET_MESSAGE_INTERVAL, (33, 100_000))
            assert sorted(ignored.silent) == sorted(drones)
            assert len(sim.vehicles) == 2


def test_fleet_file_errors_name_the_key(tmp_path):
    bad = tmp_path / "fleet.yaml"
    bad.write_text("bind: '127.0.0.1:99999'\n")
    with pytest.raises(FleetConfigError, match=r"bind: expected HOST:PORT with a port"):
        load_fleet_config(bad)
    bad.write_text("drones:\n  - {slot: 0, endpoint: '127.0.0.1:14555', sysid: 300}\n")
    with pytest.raises(FleetConfigError, match=r"drones\[0\]\.sysid"):
        load_fleet_config(bad)
    bad.write_text("bnid: '127.0.0.1:1'\n")
    with pytest.raises(FleetConfigError, match="bnid: unknown key"):
        load_fleet_config(bad)


def test_the_example_fleet_file_is_valid_apart_from_its_key_file(tmp_path):
    text = (REPO / "config" / "fleet.example.yaml").read_text()
    write_key(tmp_path / "fleet.key", bytes(range(32)))
    copy = tmp_path / "fleet.yaml"
    copy.write_text(text)
    config = load_fleet_config(copy)
    assert config.signing_key == bytes(range(32))
    assert config.expected_drones == 3 and len(config.drones) == 3
    assert config.bind == ("0.0.0.0", 14550)


def test_upload_with_a_bad_fleet_file_exits_2_with_one_line(tmp_path):
    bad = tmp_path / "fleet.yaml"
    bad.write_text("expected_drones: -4\n")
    (tmp_path / "show").mkdir()
    result = subprocess.run(
        [sys.executable, "-m", "gcs.cli", "upload", str(tmp_path / "show"), "--fleet", str(bad)],
        cwd=REPO, capture_output=True, text=True, timeout=60,
    )
    assert result.returncode == 2
    assert result.stderr.strip().count("\n") == 0 and "expected_drones" in result.stderr


async def test_tcp_source_delivers_a_caster_stream_in_arbitrary_pieces():
    capture = (DATA / "pygpsdata-RTCM3.log").read_bytes()

    async def serve(reader, writer):
        for i in range(0, len(capture), 97):  # odd-sized pieces split frames anywhere
            writer.write(capture[i : i + 97])
            await writer.drain()
        writer.close()

    server = await asyncio.start_server(serve, "127.0.0.1", 0)
    port = server.sockets[0].getsockname()[1]
    with open(DATA / "pygpsdata-RTCM3.log", "rb") as stream:
        expected = len(list(RTCMReader(stream, quitonerror=0)))
    async with server, MavlinkLink(bind=("127.0.0.1", 0)) as link:
        forwarder = RtkForwarder(link, open_source(f"tcp:127.0.0.1:{port}"))
        task = asyncio.create_task(forwarder.run())
        async with asyncio.timeout(5):
            while forwarder.stats.frames < expected:
                await asyncio.sleep(0.01)
        task.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await task
    assert forwarder.stats.frames == expected and forwarder.stats.bad_frames == 0


async def test_forwarding_can_be_limited_to_chosen_message_types():
    async with MavlinkLink(bind=("127.0.0.1", 0)) as link:
        forwarder = RtkForwarder(link, file_source(DATA / "pygpsdata-MIXED-RTCM3.log", loop=False), types={1005, 1230})
        async with asyncio.timeout(5):
            await forwarder.run()
    with open(DATA / "pygpsdata-MIXED-RTCM3.log", "rb") as stream:
        wanted = [parsed for _, parsed in RTCMReader(stream, quitonerror=0) if parsed.identity in ("1005", "1230")]
    assert forwarder.stats.frames == len(wanted) == 2


async def forwarded_through_a_link_losing_every_other_datagram(copies: int) -> tuple[list[bytes], list[bytes]]:
    """(frames in the capture, frames a peer reassembles when every second datagram to it is lost)."""
    capture = DATA / "pygpsdata-MIXED-RTCM3.log"
    with open(capture, "rb") as stream:
        good = [bytes(raw) for raw, _ in RTCMReader(stream, quitonerror=0)]
    async with MavlinkLink(bind=("127.0.0.1", 0)) as link, heard_drone(link) as (peer, codec):
        forwarder = RtkForwarder(link, file_source(capture, loop=False), copies=copies)
        async with asyncio.timeout(5):
            await forwarder.run()
        reassembler, received, loop = RtcmReassembler(), [], asyncio.get_running_loop()
        with contextlib.suppress(TimeoutError):
            async with asyncio.timeout(1.0):  # everything sent is already queued on the socket
                for index in range(forwarder.stats.messages):
                    datagram = await loop.sock_recv(peer, 4096)
                    if index % 2 == 0:  # the link loses every second datagram
                        for message in codec.parse_datagram(datagram):
                            frame = reassembler.push_message(message)
                            if frame:
                                received.append(frame)
    return good, received


async def test_two_copies_of_each_correction_get_every_frame_through_a_link_losing_every_other_datagram():
    good, received = await forwarded_through_a_link_losing_every_other_datagram(copies=2)
    assert received == good
    good, received = await forwarded_through_a_link_losing_every_other_datagram(copies=1)
    assert len(received) < len(good)  # one copy: corrections are lost
