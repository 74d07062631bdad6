"""pymavlink's mavutil as an independent peer of the simulated Skybrush-firmware drone: its HEARTBEAT, the
DATA16 status packet (decoded here from the documented byte layout, not by droneshow's decoder), the
USER_1 / USER_2 commands and the SHOW_ parameters in ArduPilot's float encoding. Bad command lines are
one line and exit 2."""

from __future__ import annotations

import asyncio
import struct
import subprocess
import sys
import time
from pathlib import Path

from pymavlink import mavutil

from sitl.fleet import DEFAULT_ORIGIN, SimFleet

M = mavutil.mavlink
REPO = Path(__file__).parents[2]
TIMEOUT_S = 5.0
USER_1, USER_2 = 31010, 31011
SHOW_MODE = 127


class Peer:
    """One mavutil ground station on a drone's port (blocking: run its calls with ``asyncio.to_thread``)."""

    def __init__(self, port: int) -> None:
        self.master = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=255, source_component=190)
        self.master.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)

    def receive(self, kind: str, predicate=lambda m: True):
        deadline = time.monotonic() + TIMEOUT_S
        while (remaining := deadline - time.monotonic()) > 0:
            message = self.master.recv_match(type=kind, blocking=True, timeout=remaining)
            if message is not None and predicate(message):
                return message
        raise TimeoutError(f"no matching {kind} in {TIMEOUT_S} s")

    def status(self, predicate=lambda s: True) -> dict:
        """The next DATA16 status (type 0x5B) whose decoded fields satisfy ``predicate``."""
        decoded = {}

        def matches(m) -> bool:
            if m.type != 0x5B:
                return False
            raw = bytes(m.data[: m.len]).ljust(14, b"\x00")
            start, _color, flags, flags2, gps, flags3, _elapsed = struct.unpack("<iHBBBBh", raw[:12])
            decoded.update(start=start, flags=flags, stage=flags2 & 0x0F, fix=gps & 0x07, satellites=gps >> 3,
                           scope=(flags3 >> 2) & 0x03, length=m.len)  # fmt: skip
            return predicate(decoded)

        self.receive("DATA16", matches)
        return decoded

    def command_long(self, command: int, *params: float):
        p = [float(v) for v in params] + [0.0] * (7 - len(params))
        self.master.mav.command_long_send(1, 1, command, 0, *p)
        return self.receive("COMMAND_ACK", lambda a: a.command == command)

    def command_int(self, command: int, params: tuple[float, float, float, float], x: int, y: int, z: float):
        self.master.mav.command_int_send(1, 1, M.MAV_FRAME_GLOBAL, command, 0, 0, *params, x, y, z)
        return self.receive("COMMAND_ACK", lambda a: a.command == command)

    def set_param(self, name: str, value: float):
        self.master.mav.param_set_send(1, 1, name.encode(), value, M.MAV_PARAM_TYPE_REAL32)
        return self.receive("PARAM_VALUE", lambda p: p.param_id == name)


async def run(call, *args):
    return await asyncio.wait_for(asyncio.to_thread(call, *args), 3 * TIMEOUT_S)


async def test_the_status_commands_and_parameters_as_a_mavlink_peer_sees_them():
    async with SimFleet(1, gcs=("127.0.0.1", 9), firmware="skybrush") as fleet:
        peer = Peer(fleet.endpoints[0][1])
        hb = await run(peer.receive, "HEARTBEAT")
        assert (hb.autopilot, hb.custom_mode) == (M.MAV_AUTOPILOT_ARDUPILOTMEGA, 0)  # STABILIZE until authorised
        status = await run(peer.status)
        assert status["length"] == 14 and status["start"] == -1 and status["stage"] == 0 and status["scope"] == 0
        assert status["fix"] >= 3 and status["satellites"] > 0
        # no show file yet: the reload fails; USER_2 is for COMMAND_INT only
        assert (await run(peer.command_long, USER_1, 0)).result == M.MAV_RESULT_FAILED
        assert (await run(peer.command_long, USER_2, 0)).result == M.MAV_RESULT_UNSUPPORTED
        lat_e7, lon_e7 = round(DEFAULT_ORIGIN[0] * 1e7), round(DEFAULT_ORIGIN[1] * 1e7)
        ack = await run(peer.command_int, USER_2, (0, 0, 0, 30.0), lat_e7, lon_e7, 488_000)
        assert ack.result == M.MAV_RESULT_ACCEPTED
        assert abs((await run(peer.set_param, "SHOW_ORIENTATION", 30.0)).param_value - 30.0) < 1e-6
        status = await run(peer.status, lambda s: s["flags"] & 0x30 == 0x30)  # origin and orientation set
        assert not status["flags"] & 0x80  # still no show loaded
        echo = await run(peer.set_param, "SHOW_START_TIME", 123456)
        assert echo.param_value == 123456.0
        status = await run(peer.status, lambda s: s["start"] == 123456)
        assert status["flags"] & 0x40  # has a start time
        # authorised on the ground: the firmware enters its show mode and waits for the start
        assert (await run(peer.set_param, "SHOW_START_AUTH", 1)).param_value == 1.0
        hb = await run(peer.receive, "HEARTBEAT", lambda m: m.custom_mode == SHOW_MODE)
        assert not hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
        status = await run(peer.status, lambda s: s["stage"] == 2)
        assert status["scope"] == 1 and status["flags"] & 0x04
        # a start time outside the week is refused: the echo keeps the value held
        assert (await run(peer.set_param, "SHOW_START_TIME", 700_000)).param_value == 123456.0


def _droneshow(*args: str, timeout_s: float = 60) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "gcs.cli", *args], cwd=REPO, capture_output=True, text=True, timeout=timeout_s)


def test_bad_firmware_settings_are_one_line_and_exit_2(tmp_path):
    fleet = tmp_path / "fleet.yaml"
    fleet.write_text("bind: 127.0.0.1:14550\nfirmware: px4\n")
    key = tmp_path / "key"
    key.write_bytes(bytes(32))
    key.chmod(0o600)
    cases = [
        (("fly", str(REPO / "config" / "shows" / "demo.yaml"), "--fleet", str(fleet)), f"{fleet}: firmware: must be one of droneshow, skybrush, got 'px4'"),
        (("sitl", "--firmware", "skybrush", "--autopilot", "px4", "--drones", "2"), "--autopilot: the Skybrush firmware runs on its own"),
        (("rehearse", "--firmware", "skybrush", "--signing-key", str(key), "--no-ui"), "--signing-key: provisioning a key"),
    ]  # fmt: skip
    for args, expected in cases:
        run = _droneshow(*args)
        lines = (run.stdout + run.stderr).strip().splitlines()
        assert run.returncode == 2 and len(lines) == 1 and expected in lines[0], (args, run.stdout, run.stderr)
