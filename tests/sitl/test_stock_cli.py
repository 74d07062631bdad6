"""``droneshow sitl --autopilot`` as a subprocess: stock-autopilot heartbeats from every drone, across shards."""

import asyncio
import re
import signal
import sys

from fleet.mavlink.codec import mavlink2

READY = re.compile(r"sitl: (\d+) drones ready on 127\.0\.0\.1 ports (\d+)-(\d+)")


async def sitl_heartbeats(peer, *options: str) -> dict[int, object]:
    """Start ``droneshow sitl`` with ``options`` streaming to ``peer``; the first HEARTBEAT of each of its 4 drones."""
    host, port = peer.address
    process = await asyncio.create_subprocess_exec(
        sys.executable, "-m", "gcs.cli", "sitl", "--drones", "4", "--base-port", "0", "--gcs", f"{host}:{port}", *options,
        stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.PIPE,
    )  # fmt: skip
    try:
        line = (await asyncio.wait_for(process.stdout.readline(), 60.0)).decode()  # shards start slowly on a loaded machine
        assert READY.match(line), line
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
