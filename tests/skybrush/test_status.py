"""The Skybrush firmware's show status (DATA16, type 0x5B), sent by pymavlink over UDP on 127.0.0.1 and decoded."""

from __future__ import annotations

import os
import socket
import struct
import time

import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil

from fleet.skybrush import status


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def _send_and_receive(packet_type: int, data: bytes):
    """A DATA16 message from a pymavlink sender, as a pymavlink receiver parses it off the socket."""
    port = _free_port()
    receiver = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}")
    sender = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=7, source_component=1)
    try:
        deadline = time.monotonic() + 5.0
        while time.monotonic() < deadline:
            sender.mav.data16_send(packet_type, len(data), data.ljust(16, b"\0"))
            message = receiver.recv_match(type="DATA16", blocking=True, timeout=0.2)
            if message is not None:
                return message
        raise AssertionError("no DATA16 within 5 s")
    finally:
        sender.close()
        receiver.close()


def test_a_status_packet_decodes_field_by_field():
    # start 345600.250 s of the GPS week; red; show file, start time, origin, orientation and authorised;
    # waiting for the start, "misplaced"; RTK fixed (6) with 17 satellites; live scope, far from its
    # position; 12 s before the start; 5 RTCM messages on the primary channel, no secondary
    data = struct.pack("<IHBBBBhBB", (250 << 20) | 345600, 0xF800, 0xF4, 0x82, 6 | (17 << 3), (1 << 2) | 0x20, -12, 6, 0)
    message = _send_and_receive(status.STATUS_TYPE, data)
    decoded = status.decode(message.type, bytes(message.data[: message.len]))
    assert decoded.start_time_tow_ms == 345_600_250
    assert decoded.color == (255, 0, 0)
    assert decoded.flags == (status.StatusFlag.HAS_SHOW_FILE | status.StatusFlag.HAS_START_TIME | status.StatusFlag.HAS_ORIGIN
                             | status.StatusFlag.HAS_ORIENTATION | status.StatusFlag.AUTHORIZED_TO_START)  # fmt: skip
    assert decoded.stage is status.Stage.WAIT_FOR_START_TIME and decoded.misplaced_before_takeoff
    assert (decoded.gps_fix_type, decoded.satellites) == (6, 17)
    assert decoded.authorization is status.AuthorizationScope.LIVE and decoded.far_from_expected_position
    assert not decoded.high_esc_error_rate
    assert decoded.elapsed_s == -12 and decoded.rtcm_counts == (5, None)
    assert status.encode(decoded) == data


def test_an_unset_start_time_a_short_packet_and_an_unknown_stage_are_read_as_such():
    data = struct.pack("<IHBB", 0xFFFFFFFF, 0x07E0, 0x80, 0x0C)  # 8 bytes: the rest reads as zero
    decoded = status.decode(status.STATUS_TYPE, data)
    assert decoded.start_time_tow_ms is None and decoded.color == (0, 255, 0)
    assert decoded.stage == 12 and not isinstance(decoded.stage, status.Stage)
    assert decoded.rtcm_counts == (None, None) and decoded.elapsed_s == 0


def test_another_data16_type_is_refused():
    with pytest.raises(status.StatusError, match="0x5a is not a show status"):
        status.decode(0x5A, bytes(14))
