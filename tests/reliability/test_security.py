"""MAVLink 2 signing end to end: key file, a signed station flying a keyed fleet, an attacker process on loopback."""

from __future__ import annotations

import asyncio
import base64
import logging
import os
import socket
import stat
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from fleet.mavlink import params as P
from fleet.mavlink.codec import RejectReason, mavlink2
from fleet.mavlink.commands import MavCmd, command_long
from fleet.mavlink.signing import SigningKeyError, load_key
from fleet.stage import ShowStage
from fleet.state import DroneId
from gcs.commands import CommandClient
from gcs.provision import provision_fleet
from planner.errors import InputError
from reliability_kit import REPO, RUN_TIMEOUT_S, flown_figures, landed_at_s, station, when_all_in_stage, workflow

ATTACKER = Path(__file__).with_name("attacker.py")
from attacker import FORGED
STATION_STREAM = (0, 255, 190)  # (link id, system, component) of the station's signed frames


def keygen(path: Path) -> bytes:
    run = subprocess.run([sys.executable, "-m", "gcs.cli", "keygen", str(path)], cwd=REPO, capture_output=True, text=True, timeout=60)
    assert run.returncode == 0, run.stderr
    key = load_key(path)
    assert key.hex() not in run.stdout + run.stderr
    return key


def test_keygen_writes_a_0600_key_and_a_readable_key_is_refused_at_load(tmp_path):
    key_path = tmp_path / "show.key"
    key = keygen(key_path)
    assert stat.S_IMODE(key_path.stat().st_mode) == 0o600 and len(key) == 32
    os.chmod(key_path, 0o644)
    with pytest.raises(SigningKeyError, match=r"show\.key.*group/others") as refused:
        load_key(key_path)
    assert isinstance(refused.value, InputError) and "\n" not in str(refused.value)
    assert key.hex() not in str(refused.value)


def planned_landing_s(assets, slot: int) -> float:
    """Show time (s) at which ``slot``'s plan is back on the ground for good."""
    z = assets.positions[:, slot, 2]
    return float((np.flatnonzero(z > 0.05)[-1] + 1) * assets.dt)


async def test_an_attacker_cannot_disarm_land_retime_or_overwrite_a_flying_signed_drone(tmp_path, caplog, capfd):
    caplog.set_level(logging.DEBUG)
    key = keygen(tmp_path / "show.key")
    n, target = 6, 2
    async with station(n, key=key) as (link, sim, assets):
        flow = workflow(link, assets, n)
        show = asyncio.create_task(flow.run())
        await when_all_in_stage(sim, ShowStage.SHOW, timeout_s=RUN_TIMEOUT_S)
        vehicle = sim.vehicles[target]
        before = {
            "rejects": vehicle.codec.rejects[RejectReason.BAD_SIGNATURE],
            "start": vehicle.params.start_time_gps_s(),
            "crc": vehicle.params[P.SHOW_CRC],
        }
        # a land command the station signed, captured off the air (never delivered), replayed once newer frames passed
        captured = link.codec.encode(command_long(vehicle.system_id, 1, MavCmd.NAV_LAND))
        captured_ts = int.from_bytes(captured[-12:-6], "little")
        await sim.wait_until(lambda s: vehicle.codec.mav.signing.stream_timestamps.get(STATION_STREAM, 0) > captured_ts, 10.0)
        host, port = sim.endpoints[target]
        attacker = await asyncio.create_subprocess_exec(
            sys.executable, str(ATTACKER), host, str(port), str(vehicle.system_id), "--replay", captured.hex(),
            stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.PIPE,
        )  # fmt: skip
        out, err = await asyncio.wait_for(attacker.communicate(), 30.0)
        assert attacker.returncode == 0, err.decode()
        fields = dict(item.split("=") for item in out.decode().split())
        sent = int(fields["sent"])
        assert int(fields["replies"]) == 0  # not one ack, param value or FTP reply: nothing was even parsed
        assert vehicle.codec.rejects[RejectReason.BAD_SIGNATURE] - before["rejects"] >= sent
        assert vehicle.armed and vehicle.stage == ShowStage.SHOW
        result = await asyncio.wait_for(show, RUN_TIMEOUT_S)
        assert result.failures == {} and len(result.landed) == n
        assert vehicle.params.start_time_gps_s() == before["start"] == pytest.approx(result.start_gps_s, abs=1e-3)
        assert vehicle.params[P.SHOW_CRC] == before["crc"] != 0
        slot = result.mapping.slots[next(d for d in result.mapping.slots if d.port == port)]
        attacked = flown_figures(result, sim, assets, [target])
        assert attacked["max_deviation_m"] < 0.5  # its truth track still follows its plan
        assert landed_at_s(result, sim, target) == pytest.approx(planned_landing_s(assets, slot), abs=1.0)
    captured_text = caplog.text + "".join(capfd.readouterr())
    for spelling in (key.hex(), key.hex().upper(), repr(key), base64.b64encode(key).decode()):
        assert spelling not in captured_text


async def test_a_drone_provisioned_with_setup_signing_ignores_unsigned_commands(tmp_path):
    key = keygen(tmp_path / "show.key")
    async with station(1) as (link, sim, assets):
        drone = (await link.wait_for_drones(1, timeout_s=10.0))[0]
        timestamp = sim.vehicles[0].codec.mav.signing.timestamp or 1
        link.send(drone, mavlink2.MAVLink_setup_signing_message(drone.sysid, 1, list(key), timestamp))
        with link.subscribe({"COMMAND_ACK"}, drone) as acks:
            link.send(drone, command_long(drone.sysid, 1, MavCmd.REQUEST_MESSAGE, 148))  # unsigned: must be ignored now
            with pytest.raises(TimeoutError):
                await acks.get(1.0)
        # the station's side of provisioning confirms the key and then commands the drone signed
        outcome = await provision_fleet(link, [drone], key)
        assert outcome.provisioned == [drone] and link.signing_key == key
        accepted = await CommandClient(link).command_fleet([drone], MavCmd.REQUEST_MESSAGE, (148,))
        assert accepted.accepted == [drone]


def raw_sockets_allowed() -> bool:
    try:
        socket.socket(socket.AF_INET, socket.SOCK_RAW, socket.IPPROTO_UDP).close()
    except PermissionError:
        return False
    return True


TELEMETRY = {"HEARTBEAT", "SYS_STATUS", "GLOBAL_POSITION_INT", "PARAM_VALUE", "SYSTEM_TIME"}


def forged_values_in(message) -> list[str]:
    """Which of the attacker's forged values ``message`` carries."""
    found = []
    kind = message.get_type()
    if kind == "HEARTBEAT" and message.custom_mode == FORGED["custom_mode"]:
        found.append("stage")
    if kind == "SYS_STATUS" and message.battery_remaining == FORGED["battery_remaining"]:
        found.append("battery")
    if kind == "GLOBAL_POSITION_INT" and (message.lat, message.lon) == (FORGED["lat"], FORGED["lon"]):
        found.append("position")
    if kind == "PARAM_VALUE" and P.decode_param(message)[:2] == (P.SHOW_CRC, FORGED["SHOW_CRC"]):
        found.append("show CRC")
    if kind == "SYSTEM_TIME" and message.time_boot_ms == FORGED["time_boot_ms"]:
        found.append("boot time")
    return found


@pytest.mark.parametrize("spoofed", [False, True], ids=["own-endpoint", "spoofed-drone-endpoint"])
async def test_forged_telemetry_to_a_signed_station_is_rejected_counted_and_leaves_the_fleet_record_alone(spoofed):
    if spoofed and not raw_sockets_allowed():
        pytest.skip("sending from a drone's endpoint needs a raw socket (CAP_NET_RAW)")
    key, n, target = os.urandom(32), 3, 1
    async with station(n, key=key, rtk=False) as (link, sim, assets):
        await link.wait_for_drones(n, timeout_s=10.0)
        host, port = sim.endpoints[target]
        drone = DroneId(host, port, sim.vehicles[target].system_id)
        with link.subscribe({"HEARTBEAT"}, drone) as beats:
            _, genuine = await beats.get(5.0)
        known, before = set(link.drones), link.rejected["bad_signature"]
        station_host, station_port = link.local_address
        command = [sys.executable, str(ATTACKER), station_host, str(station_port), str(drone.sysid), "--as-drone"]
        if spoofed:  # from the drone's own endpoint, with a replay of its genuine signed heartbeat
            command += ["--spoof-port", str(port), "--replay", bytes(genuine._msgbuf).hex()]
        with link.subscribe(TELEMETRY) as heard:
            attacker = await asyncio.create_subprocess_exec(*command, stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.PIPE)
            out, err = await asyncio.wait_for(attacker.communicate(), 30.0)
            assert attacker.returncode == 0, err.decode()
            sent = int(dict(item.split("=") for item in out.decode().split())["sent"])
            await asyncio.wait_for(_until(lambda: link.rejected["bad_signature"] - before >= sent), 5.0)
            accepted = [heard.queue.get_nowait() for _ in range(heard.queue.qsize())]
        assert link.rejected["bad_signature"] - before == sent  # every forged frame, and nothing genuine
        assert accepted and not [(d, forged_values_in(m)) for d, m in accepted if forged_values_in(m)]
        assert set(link.drones) == known  # no phantom drone
        record = link.fleet[drone]
        assert record.stage != FORGED["custom_mode"] and record.battery_pct != FORGED["battery_remaining"]
        assert record.lat_deg == pytest.approx(assets.origin[0], abs=0.01)


async def _until(condition) -> None:
    while not condition():
        await asyncio.sleep(0.02)  # the link has no change notification for counters; the caller bounds it
