"""Key provisioning (gcs/provision.py, ``droneshow provision``) against simulated drones over real UDP."""

from __future__ import annotations

import asyncio
import os
import sys

import pytest

from fleet.mavlink.commands import MavCmd
from fleet.mavlink.link import MavlinkLink
from fleet.mavlink.signing import TimestampStore, enable_signing, write_key
from gcs.commands import CommandClient, CommandTimeout
from gcs.provision import provision_fleet
from gcs.retry import Backoff
from sitl.fleet import SimFleet
from testkit import REPO
from testkit import free_udp_port

KEY = bytes(range(32))
NEW_KEY = bytes(range(100, 132))
QUICK = Backoff(max_retries=4, base_timeout_s=0.2, factor=1.5, max_timeout_s=0.5)


def key_of(vehicle) -> bytes | None:
    return vehicle.codec.mav.signing.secret_key


async def test_keyless_drones_are_provisioned_and_then_ignore_an_unsigned_station_while_a_foreign_key_is_reported(tmp_path):
    store = TimestampStore(tmp_path / "station.timestamp")
    async with MavlinkLink(bind=("127.0.0.1", 0), timestamps=store) as link, MavlinkLink(bind=("127.0.0.1", 0)) as intruder:
        async with SimFleet(4, gcs=link.local_address) as sim:
            drones = await link.wait_for_drones(4, timeout_s=10.0)
            by_port = {port: k for k, (_, port) in enumerate(sim.endpoints)}
            foreign = next(d for d in drones if by_port[d.port] == 3)
            enable_signing(sim.vehicles[3].codec.mav, os.urandom(32))  # a drone that holds some other key
            before_s = store.reserved
            outcome = await provision_fleet(link, drones, KEY, QUICK)
            assert sorted(outcome.provisioned) == sorted(d for d in drones if d != foreign)
            assert list(outcome.failures) == [foreign] and "another key" in outcome.failures[foreign]
            assert [key_of(v) for v in sim.vehicles[:3]] == [KEY] * 3 and key_of(sim.vehicles[3]) != KEY
            assert link.signing_key == KEY and store.reserved > before_s  # the timestamps are reserved on disk
            # the drones now obey the signed link, and ignore an unsigned station on the same network
            provisioned = outcome.provisioned
            ok = await CommandClient(link).command_fleet(provisioned, MavCmd.SET_MESSAGE_INTERVAL, (33, 200_000))
            assert sorted(ok.accepted) == sorted(provisioned)
            for drone in provisioned:
                intruder.fleet.record(drone)
            with pytest.raises(CommandTimeout):
                await CommandClient(intruder, QUICK).command(provisioned[0], MavCmd.SET_MESSAGE_INTERVAL, (33, 100_000))


async def test_a_signed_link_rotates_the_fleet_to_a_new_key():
    async with MavlinkLink(bind=("127.0.0.1", 0), signing=KEY) as link:
        async with SimFleet(3, gcs=link.local_address, signing_key=KEY) as sim:
            drones = await link.wait_for_drones(3, timeout_s=10.0)
            outcome = await provision_fleet(link, drones, NEW_KEY, QUICK)
            assert outcome.ok and sorted(outcome.provisioned) == sorted(drones)
            assert all(key_of(v) == NEW_KEY for v in sim.vehicles) and link.signing_key == NEW_KEY
            ok = await CommandClient(link).command_fleet(drones, MavCmd.SET_MESSAGE_INTERVAL, (33, 200_000))
            assert ok.ok


async def test_droneshow_provision_gives_a_keyless_fleet_the_fleet_files_key(tmp_path):
    key = write_key(tmp_path / "show.key")
    port = free_udp_port()
    fleet_file = tmp_path / "fleet.yaml"
    fleet_file.write_text(f"bind: 127.0.0.1:{port}\nsigning_key_file: show.key\nexpected_drones: 3\ndiscover_timeout_s: 15\n")
    async with SimFleet(3, gcs=("127.0.0.1", port)) as sim:
        run = await asyncio.create_subprocess_exec(
            sys.executable, "-m", "gcs.cli", "provision", "--fleet", str(fleet_file),
            "--timestamp-file", str(tmp_path / "signing.timestamp"),
            cwd=REPO, stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.PIPE,
        )  # fmt: skip
        out, err = await asyncio.wait_for(run.communicate(), 60.0)
    assert run.returncode == 0, err.decode()
    assert "3 drones hold the key, 0 failed" in out.decode()
    assert all(key_of(v) == key for v in sim.vehicles)
    assert key.hex() not in out.decode() + err.decode()
    assert (tmp_path / "signing.timestamp").read_text().strip().isdigit()


async def test_droneshow_provision_without_a_key_file_is_a_one_line_error(tmp_path):
    fleet_file = tmp_path / "fleet.yaml"
    fleet_file.write_text("bind: 127.0.0.1:0\nexpected_drones: 1\n")
    run = await asyncio.create_subprocess_exec(
        sys.executable, "-m", "gcs.cli", "provision", "--fleet", str(fleet_file),
        cwd=REPO, stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.PIPE,
    )  # fmt: skip
    _, err = await asyncio.wait_for(run.communicate(), 60.0)
    assert run.returncode == 2
    assert err.decode().strip().count("\n") == 0 and "signing_key_file" in err.decode()
