"""A plain pymavlink ground script (no droneshow code): upload show files, check them, set the start, arm.

    python pymavlink_show_client.py [--start-in S] [--origin LAT,LON,ALT] [--heading DEG] PORT=FILE [PORT=FILE ...]

For each drone on 127.0.0.1:PORT (several at once, ``--workers``) it uploads FILE to
/show/show.bin with pymavlink's mavftp (GPL, used here only as an independent test peer), checks
that the drone's SHOW_CRC is the file's MAVFTP CRC32, writes the show frame (``--origin``,
``--heading``) and SHOW_AUTH byte-wise as the MAVLink parameter protocol specifies and reads every
value back. Then it sets one GPS start time on every drone and arms them. It prints
``upload_s=...`` (wall time of the first phase) and ``start_gps_s=...``, and exits non-zero with a
one-line reason on any failure.
"""

from __future__ import annotations

import argparse
import struct
import sys
import time
import zlib
from concurrent.futures import ThreadPoolExecutor

from pymavlink import mavutil
from pymavlink.mavftp import MAVFTP, MAVFTPSettings

GPS_EPOCH_UNIX_S = 315_964_800  # 1980-01-06
LEAP_SECONDS = 18  # GPS - UTC since 2017
TIMEOUT_S = 10.0
SHOW_PATH = "/show/show.bin"
MAVLINK2_HEADER_LEN = 10
INT32, UINT32, REAL32 = (mavutil.mavlink.MAV_PARAM_TYPE_INT32, mavutil.mavlink.MAV_PARAM_TYPE_UINT32,
                         mavutil.mavlink.MAV_PARAM_TYPE_REAL32)  # fmt: skip
_FORMATS = {INT32: "<i", UINT32: "<I", REAL32: "<f"}


class ClientError(Exception):
    """One drone's step failed; the message names the port."""


def mavftp_crc32(data: bytes) -> int:
    """The MAVFTP CRC32 (ArduPilot's crc_crc32: reflected 0x04C11DB7, seed 0, no final xor), via zlib's."""
    return zlib.crc32(data, 0xFFFFFFFF) ^ 0xFFFFFFFF


def set_param(master, port: int, name: str, value: int | float, param_type: int) -> None:
    """PARAM_SET byte-wise and check the PARAM_VALUE echo bit for bit.

    The four bytes travel in the float field; a bit pattern that is a signalling NaN (e.g. a small
    negative INT32) would not survive a Python float, and the echo check reports it.
    """
    bits = struct.pack(_FORMATS[param_type], value)
    master.mav.param_set_send(master.target_system, 1, name.encode(), struct.unpack("<f", bits)[0], param_type)
    if read_param_bits(master, port, name) != bits:
        raise ClientError(f"port {port}: {name} not set to {value!r}")


def read_param_bits(master, port: int, name: str, request: bool = False) -> bytes:
    """The raw 4 value bytes of the next PARAM_VALUE for ``name`` (asking for it when ``request``)."""
    if request:
        master.mav.param_request_read_send(master.target_system, 1, name.encode(), -1)
    deadline = time.monotonic() + TIMEOUT_S
    while (remaining := deadline - time.monotonic()) > 0:
        reply = master.recv_match(type="PARAM_VALUE", blocking=True, timeout=remaining)
        if reply is not None and reply.param_id == name:
            # param_value is the payload's first field, after the 10-byte MAVLink 2 header (pymavlink's
            # get_payload() starts at byte 6, right for MAVLink 1 only)
            return bytes(reply.get_msgbuf()[MAVLINK2_HEADER_LEN : MAVLINK2_HEADER_LEN + 4])
    raise ClientError(f"port {port}: no PARAM_VALUE for {name}")


def upload(master, port: int, path: str) -> None:
    settings = MAVFTPSettings(
        [("debug", int, 0), ("pkt_loss_tx", int, 0), ("pkt_loss_rx", int, 0), ("max_backlog", int, 5),
         ("burst_read_size", int, 80), ("write_size", int, 239), ("write_qsize", int, 5),
         ("idle_detection_time", float, 1.2), ("read_retry_time", float, 1.0), ("retry_time", float, 0.5)]
    )  # fmt: skip
    ftp = MAVFTP(master, target_system=master.target_system, target_component=1, settings=settings)
    ftp.cmd_put([path, SHOW_PATH])
    result = ftp.process_ftp_reply("put", timeout=TIMEOUT_S)  # "put": done at the last write's ack
    if result.error_code != 0:
        raise ClientError(f"port {port}: upload of {path} failed: error {result.error_code}")
    with open(path, "rb") as handle:
        expected = mavftp_crc32(handle.read())
    (crc,) = struct.unpack("<I", read_param_bits(master, port, "SHOW_CRC", request=True))
    if crc != expected:
        raise ClientError(f"port {port}: SHOW_CRC {crc:#010x}, the file's MAVFTP CRC32 is {expected:#010x}")


def connect(port: int):
    master = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=255, source_component=190)
    master.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_GCS, mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
    return master


def prepare(master, port: int, path: str, frame: dict[str, tuple[int | float, int]]):
    """Upload and check the file, write the show frame and the authorisation."""
    if master.wait_heartbeat(timeout=TIMEOUT_S) is None:
        raise ClientError(f"port {port}: no heartbeat")
    upload(master, port, path)
    for name, (value, param_type) in {**frame, "SHOW_AUTH": (1, INT32)}.items():
        set_param(master, port, name, value, param_type)
    return master


def start_and_arm(master, port: int, start_ms: int) -> None:
    set_param(master, port, "SHOW_START_S", start_ms // 1000, INT32)
    set_param(master, port, "SHOW_START_MS", start_ms % 1000, INT32)
    master.mav.command_long_send(master.target_system, 1, mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
    ack = master.recv_match(type="COMMAND_ACK", blocking=True, timeout=TIMEOUT_S)
    if ack is None or ack.result != mavutil.mavlink.MAV_RESULT_ACCEPTED:
        raise ClientError(f"port {port}: arming refused: {ack}")


def show_frame(origin: str | None, heading_deg: float | None) -> dict[str, tuple[int | float, int]]:
    frame: dict[str, tuple[int | float, int]] = {}
    if origin is not None:
        lat, lon, alt = (float(v) for v in origin.split(","))
        frame |= {"SHOW_ORIG_LAT": (round(lat * 1e7), INT32), "SHOW_ORIG_LON": (round(lon * 1e7), INT32),
                  "SHOW_ORIG_ALT": (alt, REAL32)}  # fmt: skip
    if heading_deg is not None:
        frame["SHOW_HEADING"] = (heading_deg, REAL32)
    return frame


def main() -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("--start-in", type=float, default=3.0, help="seconds from the end of the uploads to the show start")
    parser.add_argument("--origin", help="LAT,LON,ALT of the show frame (degrees, degrees, m)")
    parser.add_argument("--heading", type=float, help="heading of the show frame's +y axis, degrees")
    parser.add_argument("--workers", type=int, default=10, help="drones prepared at once")
    parser.add_argument("drones", nargs="+", help="PORT=FILE")
    args = parser.parse_args()
    jobs = [(int(port), path) for port, path in (item.split("=", 1) for item in args.drones)]
    frame = show_frame(args.origin, args.heading)
    started = time.monotonic()
    try:
        with ThreadPoolExecutor(args.workers) as pool:
            masters = [connect(port) for port, _ in jobs]
            list(pool.map(lambda job, m: prepare(m, job[0], job[1], frame), jobs, masters))
            print(f"upload_s={time.monotonic() - started:.2f}", flush=True)
            start_ms = round((time.time() - GPS_EPOCH_UNIX_S + LEAP_SECONDS + args.start_in) * 1000)
            list(pool.map(lambda job, m: start_and_arm(m, job[0], start_ms), jobs, masters))
    except ClientError as exc:
        print(f"pymavlink_show_client: {exc}", file=sys.stderr)
        return 1
    if time.time() - GPS_EPOCH_UNIX_S + LEAP_SECONDS >= start_ms / 1000:
        print("pymavlink_show_client: the start passed before every drone was armed; raise --start-in", file=sys.stderr)
        return 1
    print(f"start_gps_s={start_ms / 1000:.3f}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
