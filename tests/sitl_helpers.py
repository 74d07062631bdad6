"""Ground-side helpers for the simulator tests: pymavlink frames over real UDP sockets."""

from __future__ import annotations

import asyncio
from collections.abc import Callable

import numpy as np

from fleet import showfile
from fleet.mavlink import params as P
from fleet.mavlink.codec import MavCodec, mavlink2
from fleet.mavlink.ftp import MAX_DATA_LEN, FtpOpcode, FtpPayload, ftp_message, path_data
from sitl.fleet import DEFAULT_ORIGIN

HOST = "127.0.0.1"


class GroundPeer(asyncio.DatagramProtocol):
    """Sends pymavlink messages as system 255/190 and keeps every message it receives, with its sender."""

    def __init__(self) -> None:
        self.codec = MavCodec(255, 190)  # parses each datagram on its own, so a corrupt one cannot eat the next
        self.mav = self.codec.mav
        self.received: list[tuple[mavlink2.MAVLink_message, tuple[str, int]]] = []
        self.datagrams = 0
        self._arrived = asyncio.Event()
        self.transport: asyncio.DatagramTransport | None = None

    @property
    def address(self) -> tuple[str, int]:
        return self.transport.get_extra_info("sockname")[:2]

    def connection_made(self, transport) -> None:
        self.transport = transport

    def datagram_received(self, data: bytes, addr) -> None:
        self.datagrams += 1
        for message in self.codec.parse_datagram(data):
            self.received.append((message, addr))
        self._arrived.set()

    def send(self, message: mavlink2.MAVLink_message, to: tuple[str, int]) -> None:
        self.transport.sendto(bytes(message.pack(self.mav)), to)

    def send_raw(self, frame: bytes, to: tuple[str, int]) -> None:
        self.transport.sendto(frame, to)

    def mark(self) -> int:
        """An index into ``received``; ``expect(since=mark)`` only looks at later messages."""
        return len(self.received)

    async def expect(
        self,
        type_name: str,
        predicate: Callable[[mavlink2.MAVLink_message], bool] = lambda m: True,
        since: int = 0,
        timeout_s: float = 3.0,
        sender: tuple[str, int] | None = None,
    ) -> mavlink2.MAVLink_message:
        """The first message of ``type_name`` after ``since`` that satisfies ``predicate``; TimeoutError otherwise."""
        index = since
        async with asyncio.timeout(timeout_s):
            while True:
                while index < len(self.received):
                    message, addr = self.received[index]
                    index += 1
                    if message.get_type() == type_name and (sender is None or addr == sender) and predicate(message):
                        return message
                self._arrived.clear()
                await self._arrived.wait()

    def count(self, type_name: str, since: int = 0, sender: tuple[str, int] | None = None) -> int:
        return sum(
            1 for m, addr in self.received[since:] if m.get_type() == type_name and (sender is None or addr == sender)
        )


class FtpPeer:
    """A minimal MAVFTP client on a GroundPeer, one request at a time, built on fleet.mavlink.ftp."""

    def __init__(self, peer: GroundPeer, drone: tuple[str, int], target_system: int = 1) -> None:
        self.peer, self.drone, self.target_system, self.seq = peer, drone, target_system, 0

    async def op(self, opcode, session=0, offset=0, data=b"", size=None, resend=None):
        """Send one request (or ``resend`` an earlier one); returns (request, reply payload)."""
        request = resend or FtpPayload(self.seq, session, opcode, len(data) if size is None else size, 0, 0, offset, data)
        self.seq = (request.seq_number + 1) & 0xFFFF
        mark = self.peer.mark()
        self.peer.send(ftp_message(request, self.target_system, 1), self.drone)
        expected_seq = (request.seq_number + 1) & 0xFFFF
        message = await self.peer.expect(
            "FILE_TRANSFER_PROTOCOL", lambda m: FtpPayload.decode(bytes(m.payload)).seq_number == expected_seq, since=mark
        )
        return request, FtpPayload.decode(bytes(message.payload))

    async def upload(self, path: str, data: bytes) -> None:
        _, reply = await self.op(FtpOpcode.CREATE_FILE, data=path_data(path))
        reply.raise_for_nak()
        session = reply.session
        for offset in range(0, len(data), MAX_DATA_LEN):
            _, reply = await self.op(FtpOpcode.WRITE_FILE, session, offset, data[offset : offset + MAX_DATA_LEN])
            reply.raise_for_nak()
        _, reply = await self.op(FtpOpcode.TERMINATE_SESSION, session)
        reply.raise_for_nak()


async def set_param(peer: GroundPeer, drone, name: str, value, target_system: int = 1):
    """PARAM_SET ``name`` (its contract type, byte-wise; signed when the peer signs) and return the value the drone echoes."""
    mark = peer.mark()
    peer.send_raw(P.encode_param_set(peer.codec, target_system, 1, name, value, P.SHOW_PARAMS[name].param_type), drone)
    reply = await peer.expect("PARAM_VALUE", lambda m: P.decode_param(m)[0] == name, since=mark)
    return P.decode_param(reply)[1]


async def get_param(peer: GroundPeer, drone, name: str, target_system: int = 1):
    mark = peer.mark()
    peer.send(mavlink2.MAVLink_param_request_read_message(target_system, 1, name.encode(), -1), drone)
    reply = await peer.expect("PARAM_VALUE", lambda m: P.decode_param(m)[0] == name, since=mark)
    return P.decode_param(reply)[1]


async def command(peer: GroundPeer, drone, message, timeout_s: float = 3.0):
    """Send a COMMAND_LONG and return its COMMAND_ACK."""
    mark = peer.mark()
    peer.send(message, drone)
    return await peer.expect("COMMAND_ACK", lambda m: m.command == message.command, since=mark, timeout_s=timeout_s)


def hop_positions(spot, climb_m: float = 4.0, shift_m: float = 3.0, dt: float = 0.04):
    """(steps, 3) planned samples: rest, climb, slide along +x, descend, rest; smooth (min-jerk legs)."""
    spot = np.asarray(spot, dtype=np.float64)
    legs = [(np.zeros(3), 0.5), ((0.0, 0.0, climb_m), 2.0), ((shift_m, 0.0, climb_m), 2.0), ((shift_m, 0.0, 0.0), 2.0)]
    samples, here = [spot + legs[0][0]], spot.copy()
    for target, duration in legs:
        target = spot + np.asarray(target)
        tau = np.arange(1, round(duration / dt) + 1) * dt / duration
        s = 10 * tau**3 - 15 * tau**4 + 6 * tau**5
        samples.extend(here + s[:, None] * (target - here))
        here = target
    samples.extend([here] * round(0.5 / dt))
    return np.array(samples)


def show_file_bytes(positions, dt: float = 0.04, slot: int = 0, origin=DEFAULT_ORIGIN, heading_deg: float = 0.0) -> bytes:
    colors = np.full(positions.shape, 200, dtype=np.uint8)
    trajectory = showfile.fit_show(positions, colors, dt, slot, 4242, origin, heading_deg)
    return showfile.encode(trajectory)
