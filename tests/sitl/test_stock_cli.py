"""``droneshow sitl --autopilot`` as a subprocess: stock-autopilot heartbeats from every drone, across shards."""

import asyncio
import re
import signal
import subprocess
import sys

from fleet.mavlink.codec import mavlink2
from gcs.rehearse_agents import free_port_block

READY = re.compile(r"sitl: (\d+) drones ready on 127\.0\.0\.1 ports (\d+)-(\d+)")


async def sitl_heartbeats(peer, *options: str, gcs: str | None = None) -> dict[int, object]:
    """Start ``droneshow sitl`` with ``options`` streaming to ``peer`` (or ``--gcs gcs``, the peer then talking to
    each drone first); the first HEARTBEAT of each of its 4 drones."""
    host, port = peer.address
    base_port = free_port_block(4) if gcs is not None else 0  # the peer must know the drones' ports to talk first
    process = await asyncio.create_subprocess_exec(
        sys.executable, "-m", "gcs.cli", "sitl", "--drones", "4", "--base-port", str(base_port), "--gcs", gcs or f"{host}:{port}", *options,
        stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.PIPE,
    )  # fmt: skip
    try:
        line = (await asyncio.wait_for(process.stdout.readline(), 60.0)).decode()  # shards start slowly on a loaded machine
        assert READY.match(line), line
        if gcs is not None:
            for drone_port in range(base_port, base_port + 4):
                peer.send(mavlink2.MAVLink_heartbeat_message(mavlink2.MAV_TYPE_ONBOARD_CONTROLLER, 8, 0, 0, 0, 3), ("127.0.0.1", drone_port))
        heartbeats: dict[int, object] = {}
        while len(heartbeats) < 4:
            message = await peer.expect("HEARTBEAT", since=peer.mark(), timeout_s=5.0)
            heartbeats.setdefault(message.get_srcSystem(), message)
        process.send_signal(signal.SIGINT)
        assert await asyncio.wait_for(process.wait(), 10.0) == 0
    finally:
        if process.returncode is None:
            process.kill()
            await process.wait()
    return heartbeats


async def test_sitl_autopilot_ardupilot_drones_send_arducopter_heartbeats(peer):
    heartbeats = await sitl_heartbeats(peer, "--autopilot", "ardupilot")
    assert sorted(heartbeats) == [1, 2, 3, 4]
    assert {(hb.autopilot, hb.custom_mode) for hb in heartbeats.values()} == {(mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA, 0)}


async def test_sitl_autopilot_px4_reaches_every_shard(peer):
    heartbeats = await sitl_heartbeats(peer, "--autopilot", "px4", "--shards", "2")
    assert sorted(heartbeats) == [1, 2, 3, 4]
    assert {hb.autopilot for hb in heartbeats.values()} == {mavlink2.MAV_AUTOPILOT_PX4}


async def test_sitl_autopilot_without_a_ground_station_streams_to_the_peer_that_talks_to_it(peer):
    heartbeats = await sitl_heartbeats(peer, "--autopilot", "px4", gcs="none")
    assert sorted(heartbeats) == [1, 2, 3, 4]


def test_gcs_none_without_a_stock_autopilot_is_refused_in_one_line():
    run = subprocess.run([sys.executable, "-m", "gcs.cli", "sitl", "--drones", "2", "--gcs", "none", "--duration", "1"],
                         capture_output=True, text=True, timeout=60)  # fmt: skip
    assert run.returncode == 2 and "Traceback" not in run.stderr
    assert run.stderr.strip().splitlines() == ["droneshow sitl: error: --gcs none: only with --autopilot (droneshow's firmware streams to its ground station)"]
