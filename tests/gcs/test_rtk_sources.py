"""Live RTK sources: an NTRIP caster (a test peer on loopback) and a serial base receiver (a pty).

Both serve real captures from tests/data/rtcm (pyrtcm's test data, BSD 3-Clause; see its README.md).
The forwarded corrections must reach simulated drones as GPS_RTCM_DATA, whole (each frame one
that pyrtcm reads in the capture), and bring them to RTK fixed.
"""

from __future__ import annotations

import asyncio
import base64
import contextlib
import os
import socket
import tty
from pathlib import Path

import pytest
from pyrtcm import RTCMReader

from fleet.mavlink.codec import MavCodec, mavlink2
from fleet.mavlink.link import MavlinkLink
from fleet.mavlink.rtcm import RtcmReassembler, RtcmStreamParser
from gcs.rtk import RtkForwarder, ntrip_source, open_source, serial_source
from sitl.fleet import SimFleet

DATA = Path(__file__).parents[1] / "data" / "rtcm"
NTRIP_CAPTURE = DATA / "pygpsdata-NTRIP-USCL00CHL0.log"
BASE_CAPTURE = DATA / "pygpsdata-RTCM3.log"
MOUNT, USER, PASSWORD = "USCL00CHL0", "crew", "s3cret"
FIXED_TIMEOUT_S = 20.0
RTK_FIXED = mavlink2.GPS_FIX_TYPE_RTK_FIXED
N = 3


def frames_of(capture: Path) -> set[bytes]:
    with open(capture, "rb") as stream:
        return {bytes(raw) for raw, _ in RTCMReader(stream, quitonerror=0)}


async def stream_capture(write, capture: Path, seconds: float) -> None:
    """Write ``capture`` in pieces, over and over, for at most ``seconds`` (like a base sending an epoch a second)."""
    data = capture.read_bytes()
    async with asyncio.timeout(seconds):
        while True:
            for offset in range(0, len(data), 256):
                await write(data[offset : offset + 256])
                await asyncio.sleep(0.02)


@contextlib.asynccontextmanager
async def ntrip_caster(capture: Path):
    """A minimal NTRIP 2 caster on 127.0.0.1 serving ``capture`` on MOUNT to USER:PASSWORD; yields (port, requests)."""
    requests: list[str] = []
    expected_auth = "Basic " + base64.b64encode(f"{USER}:{PASSWORD}".encode()).decode()

    async def serve(reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        try:
            async with asyncio.timeout(5.0):
                head = (await reader.readuntil(b"\r\n\r\n")).decode()
            requests.append(head)
            lines = head.split("\r\n")
            headers = dict(line.split(": ", 1) for line in lines[1:] if ": " in line)
            if lines[0].split(" ")[:2] != ["GET", f"/{MOUNT}"] or headers.get("Authorization") != expected_auth:
                writer.write(b"HTTP/1.1 401 Unauthorized\r\nNtrip-Version: Ntrip/2.0\r\n\r\n")
                await writer.drain()
                return
            writer.write(b"HTTP/1.1 200 OK\r\nNtrip-Version: Ntrip/2.0\r\nContent-Type: gnss/data\r\n\r\n")
            await writer.drain()

            async def write(chunk: bytes) -> None:
                writer.write(chunk)
                await writer.drain()

            with contextlib.suppress(TimeoutError, ConnectionError):
                await stream_capture(write, capture, seconds=60.0)
        finally:
            writer.close()

    server = await asyncio.start_server(serve, "127.0.0.1", 0)
    async with server:
        yield server.sockets[0].getsockname()[1], requests


@contextlib.asynccontextmanager
async def forwarding(source, n: int = N):
    """A link, ``n`` simulated drones and a raw peer posing as one more drone, with ``source`` forwarded to all.

    Yields (sim, forwarder, frames the peer reassembled)."""
    async with MavlinkLink(bind=("127.0.0.1", 0)) as link, SimFleet(n, gcs=link.local_address) as sim:
        peer = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        peer.bind(("127.0.0.1", 0))
        peer.setblocking(False)
        codec = MavCodec(200, 1)
        peer.sendto(codec.encode(mavlink2.MAVLink_heartbeat_message(2, 0, 0, 0, 3, 3)), link.local_address)
        await link.wait_for_drones(n + 1, timeout_s=10.0)
        forwarder = RtkForwarder(link, source)
        received: list[bytes] = []
        reassembler, parser = RtcmReassembler(), RtcmStreamParser()

        async def listen() -> None:  # as a drone does: reassemble, then parse the byte stream with CRC-24Q
            loop = asyncio.get_running_loop()
            while True:
                for message in codec.parse_datagram(await loop.sock_recv(peer, 4096)):
                    data = reassembler.push_message(message) if message.get_type() == "GPS_RTCM_DATA" else None
                    received.extend(frame.raw for frame in parser.feed(data or b""))

        tasks = [asyncio.create_task(forwarder.run()), asyncio.create_task(listen())]
        try:
            yield sim, forwarder, received
        finally:
            for task in tasks:
                task.cancel()
            await asyncio.gather(*tasks, return_exceptions=True)
            peer.close()


async def all_rtk_fixed(sim: SimFleet) -> None:
    await sim.wait_until(lambda s: all(v.fix_type == RTK_FIXED for v in s.vehicles), FIXED_TIMEOUT_S)


async def test_an_ntrip_caster_brings_the_fleet_to_rtk_fixed_with_whole_frames_from_its_stream():
    async with ntrip_caster(NTRIP_CAPTURE) as (port, requests):
        spec = f"ntrip://{USER}:{PASSWORD}@127.0.0.1:{port}/{MOUNT}"
        async with forwarding(open_source(spec)) as (sim, forwarder, received):
            assert all(v.fix_type != RTK_FIXED for v in sim.vehicles)
            await all_rtk_fixed(sim)
            assert forwarder.stats.bad_frames == 0 and forwarder.stats.frames > 0
            assert received and set(received) <= frames_of(NTRIP_CAPTURE)
    assert requests and requests[0].startswith(f"GET /{MOUNT} HTTP/1.1")


async def test_an_ntrip_caster_refusing_the_login_ends_the_source_with_an_error():
    async with ntrip_caster(NTRIP_CAPTURE) as (port, requests):
        source = ntrip_source("127.0.0.1", port, MOUNT, USER, "wrong")
        with pytest.raises(ConnectionError, match="ntrip"):
            async with asyncio.timeout(15.0):
                async for _ in source:
                    pytest.fail("a refused login yielded data")
    assert requests  # it did ask, and was refused


async def test_a_serial_base_receiver_on_a_pty_brings_the_fleet_to_rtk_fixed():
    master, slave = os.openpty()
    tty.setraw(slave)  # bytes pass unchanged (no CR/LF translation)
    device = os.ttyname(slave)
    loop = asyncio.get_running_loop()

    async def write(chunk: bytes) -> None:
        await loop.run_in_executor(None, os.write, master, chunk)

    try:
        async with forwarding(serial_source(device, 115200)) as (sim, forwarder, received):
            base = asyncio.create_task(stream_capture(write, BASE_CAPTURE, seconds=FIXED_TIMEOUT_S + 5))
            try:
                await all_rtk_fixed(sim)
            finally:
                base.cancel()
                await asyncio.gather(base, return_exceptions=True)
            assert forwarder.stats.bad_frames == 0 and forwarder.stats.frames > 0
            assert received and set(received) <= frames_of(BASE_CAPTURE)
            # the capture's 784-byte frame is too long for one fragmented sequence: counted, sent as stream pieces
            assert forwarder.stats.oversize_frames > 0 and 784 in {len(frame) for frame in received}
    finally:
        os.close(master)
        os.close(slave)
