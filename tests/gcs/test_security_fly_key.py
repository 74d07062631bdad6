"""``droneshow fly --signing-key KEY``: the key named on the command line (the fleet file names none)
signs everything the keyed drones act on; a wrong key is a clear NO-GO and nothing reaches the drones."""

from __future__ import annotations

import asyncio
import sys
from pathlib import Path

import yaml

from fleet.mavlink import params as P
from fleet.mavlink.codec import RejectReason
from fleet.mavlink.signing import write_key
from fleet.stage import ShowStage
from sitl.fleet import SimFleet

from showkit import CAPTURE, REPO, ring_show_yaml
from testkit import free_udp_port

N = 3
STATION_STREAM = (0, 255, 190)  # (link id, system, component) of the station's signed frames
FLY_TIMEOUT_S = 120.0


def keyless_fleet_file(tmp_path: Path, port: int, discover_timeout_s: float) -> Path:
    """A fleet file for the simulated drones that names no signing key."""
    path = tmp_path / "fleet.yaml"
    path.write_text(yaml.safe_dump({"bind": f"127.0.0.1:{port}", "expected_drones": N,
                                    "discover_timeout_s": discover_timeout_s, "rtk_source": f"file:{CAPTURE}"}))
    return path


async def fly_with_key(tmp_path: Path, drones_key: bytes, key_path: Path, discover_timeout_s: float) -> tuple[int, str, SimFleet]:
    """``droneshow fly --signing-key key_path`` against N simulated drones holding ``drones_key``."""
    from planner.show import plan_show

    show = tmp_path / "keyed.yaml"
    show.write_text(ring_show_yaml("keyed", N, hold_s=0.5))
    plan = plan_show(show)
    port = free_udp_port()
    fleet = keyless_fleet_file(tmp_path, port, discover_timeout_s)
    async with SimFleet(N, gcs=("127.0.0.1", port), takeoff=plan.takeoff, origin=plan.origin, signing_key=drones_key) as sim:
        fly = await asyncio.create_subprocess_exec(
            sys.executable, "-m", "gcs.cli", "fly", str(show), "--fleet", str(fleet), "--signing-key", str(key_path),
            "--no-ui", "--log", str(tmp_path / "fly.jsonl"), cwd=REPO, stdin=asyncio.subprocess.DEVNULL,
            stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.STDOUT,
        )  # fmt: skip
        try:
            out, _ = await asyncio.wait_for(fly.communicate(), FLY_TIMEOUT_S)
        finally:
            if fly.returncode is None:
                fly.kill()
                await fly.wait()
    return fly.returncode, out.decode(errors="replace"), sim


async def test_fly_signs_with_the_signing_key_option_and_the_keyed_drones_obey(tmp_path):
    key = write_key(tmp_path / "show.key")
    returncode, out, sim = await fly_with_key(tmp_path, key, tmp_path / "show.key", discover_timeout_s=10)
    assert returncode == 0, out[-3000:]
    assert f"fly: {N}/{N} landed" in out
    for vehicle in sim.vehicles:
        # a keyed drone ignores unsigned or wrongly signed frames: it flew on the station's signed ones, and refused none
        assert vehicle.codec.rejects[RejectReason.BAD_SIGNATURE] == 0
        assert STATION_STREAM in vehicle.codec.mav.signing.stream_timestamps
        assert vehicle.params[P.SHOW_CRC] != 0 and vehicle.stage == ShowStage.LANDED and not vehicle.armed
    assert key.hex() not in out


async def test_fly_with_a_wrong_signing_key_is_a_clear_no_go_and_nothing_reaches_the_drones(tmp_path):
    drones_key = write_key(tmp_path / "fleet.key")
    wrong = tmp_path / "wrong.key"
    write_key(wrong)
    returncode, out, sim = await fly_with_key(tmp_path, drones_key, wrong, discover_timeout_s=3)
    assert returncode == 1, out[-3000:]
    assert "Traceback" not in out
    no_go = [line for line in out.splitlines() if "NO-GO: no drone to fly" in line]
    assert len(no_go) == 1 and "bad signature" in no_go[0] and "signing key" in no_go[0]
    assert "fly: 0/0 landed, go=False" in out
    for vehicle in sim.vehicles:
        assert vehicle.codec.received == 0 and vehicle.codec.rejected == 0  # not one datagram reached it
        assert vehicle.params[P.SHOW_CRC] == 0 and not vehicle.armed and not vehicle.ftp.files
    assert drones_key.hex() not in out and wrong.read_bytes().hex() not in out
