"""pymavlink's mavutil as an independent ground station provisions a simulated drone's key, MAVProxy-style.

The peer uses pymavlink's own signing (``mavfile.setup_signing``), not ``fleet.mavlink.signing``:
SETUP_SIGNING sent unsigned over the setup link, then signed commands. mavutil blocks, so it runs
in a thread while the fleet runs in the event loop.
"""

from __future__ import annotations

import asyncio
import time

from pymavlink import mavutil

from sitl.fleet import SimFleet

KEY = bytes(range(7, 39))
TIMEOUT_S = 5.0
AUTOPILOT_VERSION = mavutil.mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION


def connect(port: int, source_system: int):
    return mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=source_system, source_component=190)


def request_ack(master, timeout_s: float = TIMEOUT_S):
    """REQUEST_MESSAGE(AUTOPILOT_VERSION) and the COMMAND_ACK that answers it (None if none in ``timeout_s``)."""
    master.mav.command_long_send(master.target_system, 1, mavutil.mavlink.MAV_CMD_REQUEST_MESSAGE, 0, AUTOPILOT_VERSION, 0, 0, 0, 0, 0, 0)
    deadline = time.monotonic() + timeout_s
    while (remaining := deadline - time.monotonic()) > 0:
        ack = master.recv_match(type="COMMAND_ACK", blocking=True, timeout=remaining)
        if ack is not None and ack.command == mavutil.mavlink.MAV_CMD_REQUEST_MESSAGE:
            return ack
    return None


def provision_then_command(port: int) -> dict:
    """The MAVProxy flow: SETUP_SIGNING unsigned, then sign; and a second, keyless mavutil trying its luck."""
    station = connect(port, 255)
    station.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_GCS, mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
    if station.wait_heartbeat(timeout=TIMEOUT_S) is None:
        raise AssertionError(f"no heartbeat from port {port}")
    station.mav.setup_signing_send(station.target_system, 1, list(KEY), 0)
    station.setup_signing(KEY, sign_outgoing=True)  # pymavlink now also drops unsigned or wrongly signed frames
    signed_ack = request_ack(station)
    intruder = connect(port, 254)
    intruder.target_system = station.target_system
    intruder_ack = request_ack(intruder, timeout_s=1.0)
    return {"signed_ack": signed_ack, "intruder_ack": intruder_ack}


async def test_mavutil_provisions_the_key_and_then_only_its_signed_commands_are_answered():
    async with SimFleet(1, gcs=("127.0.0.1", 9)) as fleet:
        _, port = fleet.endpoints[0]
        outcome = await asyncio.wait_for(asyncio.to_thread(provision_then_command, port), 30.0)
        vehicle = fleet.vehicles[0]
    ack = outcome["signed_ack"]
    assert ack is not None and ack.result == mavutil.mavlink.MAV_RESULT_ACCEPTED
    assert ack.get_signed()  # verified by pymavlink against KEY
    assert outcome["intruder_ack"] is None
    assert vehicle.codec.mav.signing.secret_key == KEY
    assert vehicle.codec.rejects["bad_signature"] >= 1
