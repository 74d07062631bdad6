"""An attacker on the show network: a separate pymavlink process that imports nothing of droneshow.

    python attacker.py HOST PORT SYSID [--replay HEX] [--repeat N] [--as-drone] [--spoof-port P]

Posing as the station (system 255, component 190), it sends to one drone: an unsigned disarm,
land, SHOW_START_S write, GPS_RTCM_DATA and MAVFTP overwrite of /show/show.bin; a start time
signed with a wrong key; and the ``--replay`` frame (a captured signed one) as it is. Then it
listens for a second and prints ``sent=N replies=M`` (M: datagrams the drone sent back).

``--as-drone``: posing as drone SYSID instead, it sends forged telemetry to the station at
HOST:PORT, unsigned and signed with a wrong key (see :data:`FORGED`). ``--spoof-port P`` sends
every datagram from 127.0.0.1:P (a raw socket, needs CAP_NET_RAW), i.e. from a real drone's endpoint.
"""

from __future__ import annotations

import argparse
import os
import socket
import struct
import time

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

LISTEN_S = 1.0
FORGED_START_S = 1_000_000_000
FORGED = {"custom_mode": 8, "battery_remaining": 3, "lat": 0, "lon": 0, "SHOW_CRC": 0xBAD, "time_boot_ms": 7}
"""Telemetry values a genuine drone does not send: stage ERROR, battery 3 %, position (0, 0), a
show CRC, and a boot time that would look like a reboot."""


def int32_as_float(value: int) -> float:
    """An INT32 parameter carried byte-wise in PARAM_SET's float field."""
    return struct.unpack("<f", struct.pack("<i", value))[0]


def ftp(seq: int, opcode: int, data: bytes = b"", offset: int = 0, session: int = 0) -> list[int]:
    """A MAVFTP payload: seq u16, session u8, opcode u8, size u8, req u8, burst u8, pad u8, offset u32, data."""
    header = struct.pack("<HBBBBBBI", seq, session, opcode, len(data), 0, 0, 0, offset)
    return list((header + data).ljust(251, b"\0"))


def attack_frames(mav: mavlink2.MAVLink, forger: mavlink2.MAVLink, sysid: int) -> list[bytes]:
    frames = [
        mav.command_long_encode(sysid, 1, 400, 0, 0, 21196, 0, 0, 0, 0, 0),  # forced disarm
        mav.command_long_encode(sysid, 1, 21, 0, 0, 0, 0, 0, 0, 0, 0),  # land
        mav.param_set_encode(sysid, 1, b"SHOW_START_S", int32_as_float(FORGED_START_S), 6),
        mav.gps_rtcm_data_encode(0, 10, list(os.urandom(10)) + [0] * 170),
        mav.file_transfer_protocol_encode(0, sysid, 1, ftp(1, 6, b"/show/show.bin\0")),  # CREATE_FILE
        mav.file_transfer_protocol_encode(0, sysid, 1, ftp(2, 7, os.urandom(200))),  # WRITE_FILE
        mav.file_transfer_protocol_encode(0, sysid, 1, ftp(3, 1)),  # TERMINATE_SESSION
    ]
    packed = [bytes(m.pack(mav)) for m in frames]
    packed.append(bytes(forger.param_set_encode(sysid, 1, b"SHOW_START_S", int32_as_float(FORGED_START_S), 6).pack(forger)))
    return packed


def forged_telemetry(mav: mavlink2.MAVLink) -> list[bytes]:
    """Telemetry of an armed drone in stage ERROR, far away, with a flat battery, a wrong show CRC and a fresh boot."""
    messages = [
        mav.heartbeat_encode(2, 12, mavlink2.MAV_MODE_FLAG_SAFETY_ARMED | 1, FORGED["custom_mode"], 4),
        mav.sys_status_encode(0, 0, 0, 500, 10_000, -1, FORGED["battery_remaining"], 0, 0, 0, 0, 0, 0),
        mav.global_position_int_encode(1000, FORGED["lat"], FORGED["lon"], 5000, 5000, 0, 0, 0, 0),
        mav.param_value_encode(b"SHOW_CRC", struct.unpack("<f", struct.pack("<I", FORGED["SHOW_CRC"]))[0], 7, 13, 9),
        mav.system_time_encode(int(time.time() * 1e6), FORGED["time_boot_ms"]),
    ]
    return [bytes(m.pack(mav)) for m in messages]


def spoofing_sender(port: int):
    """A function sending a datagram from 127.0.0.1:``port``: a raw UDP header (checksum 0, i.e. none)."""
    raw = socket.socket(socket.AF_INET, socket.SOCK_RAW, socket.IPPROTO_UDP)

    def send(frame: bytes, to: tuple[str, int]) -> None:
        raw.sendto(struct.pack("!HHHH", port, to[1], 8 + len(frame), 0) + frame, (to[0], 0))

    return send


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("host")
    parser.add_argument("port", type=int)
    parser.add_argument("sysid", type=int)
    parser.add_argument("--replay", default="", help="a captured frame, hex")
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--as-drone", action="store_true", help="forge drone SYSID's telemetry to a station")
    parser.add_argument("--spoof-port", type=int, help="send from 127.0.0.1:PORT (raw socket)")
    args = parser.parse_args()
    system, component = (args.sysid, 1) if args.as_drone else (255, 190)
    mav = mavlink2.MAVLink(None, srcSystem=system, srcComponent=component)
    forger = mavlink2.MAVLink(None, srcSystem=system, srcComponent=component)
    forger.signing.secret_key = os.urandom(32)
    forger.signing.sign_outgoing = True
    forger.signing.timestamp = int((time.time() - 1420070400) * 100_000) + 10**9  # far in the future
    if args.as_drone:
        frames = forged_telemetry(mav) + forged_telemetry(forger)
    else:
        frames = attack_frames(mav, forger, args.sysid)
    if args.replay:
        frames.append(bytes.fromhex(args.replay))
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    send = spoofing_sender(args.spoof_port) if args.spoof_port else sock.sendto
    sent = 0
    for _ in range(args.repeat):
        for frame in frames:
            send(frame, (args.host, args.port))
            sent += 1
    replies = 0
    sock.settimeout(0.1)
    deadline = time.monotonic() + LISTEN_S
    while time.monotonic() < deadline:
        try:
            sock.recv(65536)
            replies += 1
        except TimeoutError:
            pass
    print(f"sent={sent} replies={replies}")


if __name__ == "__main__":
    main()
