"""Several stations, one show: two ``droneshow fly`` processes, two simulated sub-fleets and one real
mosquitto; the start-time agreement and the shared abort on their own."""

from __future__ import annotations

import asyncio
import contextlib
import json
import os
import shutil
import signal
import socket
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from fleet.mavlink import params as P
from fleet.mavlink.signing import write_key
from fleet.stage import ShowStage
from gcs.flightlog import read_flight_log
from sitl.fleet import SimFleet

from ux_helpers import RTCM_CAPTURE, Mosquitto

REPO = Path(__file__).parents[2]
KEY = bytes(range(32))
USERS = {"station-a": "pw-a", "station-b": "pw-b", "operator": "pw-op"}
SHOW = """\
name: duo
drones: 6
origin: {lat: 47.397742, lon: 8.545594, alt: 488.0, heading_deg: 0.0}
takeoff: {spacing_m: 3.0, altitude_m: 3.0, row_interval_s: 0.2, color: [32, 32, 32]}
formations:
  - {name: ring, generator: ring, params: {spacing_m: 3.0, center: [0, 0, 6]}, hold_s: 20, color: [255, 40, 40]}
policy: {abort: land, allow_exclude: false, rtk_required: false, countdown_s: 5, rtk_loss: continue}
"""
needs_mosquitto = pytest.mark.skipif(shutil.which("mosquitto") is None or shutil.which("mosquitto_passwd") is None,
                                     reason="the mosquitto broker is not installed (apt-get install mosquitto)")


@pytest.fixture
def broker(tmp_path):
    mosquitto = Mosquitto(tmp_path, USERS)
    mosquitto.start()
    yield mosquitto
    mosquitto.stop()


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def station_fleet_file(directory: Path, name: str, port: int, broker: Mosquitto, n: int) -> Path:
    directory.mkdir(exist_ok=True)
    write_key(directory / "fleet.key", KEY, overwrite=True)
    user = f"station-{name.lower()}"
    path = directory / "fleet.yaml"
    path.write_text(yaml.safe_dump({
        "bind": f"127.0.0.1:{port}", "signing_key_file": "fleet.key", "expected_drones": n, "discover_timeout_s": 15,
        "rtk_source": f"file:{RTCM_CAPTURE}",
        "mqtt": {"host": "127.0.0.1", "port": broker.port, "username": user, "password": USERS[user]},
        "stations": {"names": ["A", "B"], "agree_timeout_s": 30},
    }))
    return path


async def start_fly(show: Path, fleet: Path, station: str, drones: str, log_path: Path) -> asyncio.subprocess.Process:
    return await asyncio.create_subprocess_exec(
        sys.executable, "-m", "gcs.cli", "fly", str(show), "--fleet", str(fleet), "--station", station, "--drones", drones,
        "--no-ui", "--log", str(log_path), cwd=REPO, stdin=asyncio.subprocess.DEVNULL,
        stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.STDOUT,
    )


@needs_mosquitto
async def test_two_stations_fly_their_shares_from_one_start_and_a_local_abort_on_a_lands_both(tmp_path, broker):
    from planner.show import plan_show

    show = tmp_path / "duo.yaml"
    show.write_text(SHOW)
    plan = plan_show(show)
    ports = {"A": free_udp_port(), "B": free_udp_port()}
    shares = {"A": (0, 3), "B": (3, 6)}  # 0-based show slots [first, end)
    fleets = {name: station_fleet_file(tmp_path / name, name, ports[name], broker, 3) for name in ports}
    logs = {name: tmp_path / f"{name}.jsonl" for name in ports}
    async with contextlib.AsyncExitStack() as stack:
        sims = {name: await stack.enter_async_context(SimFleet(
            3, gcs=("127.0.0.1", ports[name]), takeoff=plan.takeoff[first:end], origin=plan.origin, signing_key=KEY,
            first_drone=first)) for name, (first, end) in shares.items()}
        stations = {name: await start_fly(show, fleets[name], name, f"{first + 1}-{end}", logs[name])
                    for name, (first, end) in shares.items()}
        try:
            every = [v for sim in sims.values() for v in sim.vehicles]
            await sims["A"].wait_until(lambda _: all(v.position[2] > 2.0 for v in every), timeout_s=70)
            before_abort = {name: sim.recorder.arrays() for name, sim in sims.items()}
            os.kill(stations["A"].pid, signal.SIGINT)  # station A's operator aborts (Ctrl-C asks for abort)
            await sims["A"].wait_until(lambda _: all(v.stage == ShowStage.LANDED for v in every), timeout_s=30)
            outputs = {name: (await asyncio.wait_for(p.communicate(), 40))[0].decode() for name, p in stations.items()}
        finally:
            for process in stations.values():
                if process.returncode is None:
                    process.kill()
                    await process.wait()
        starts = [v.params.start_time_gps_s() for v in every]
        t0 = [v.params[P.SHOW_T0_S] + v.params[P.SHOW_T0_MS] / 1000 for v in every]
        truth = {name: sim.recorder.arrays() for name, sim in sims.items()}
    for name, out in outputs.items():
        assert "aborted=True" in out, out[-3000:]
        assert "fly: 3/3 landed" in out, out[-3000:]
        assert "stations agree on GPS start" in out, out[-3000:]
    # one start time for the six drones of both stations, and they really started together
    assert len(set(starts)) == 1 and starts[0] is not None
    assert max(t0) - min(t0) < 0.05
    assert all(abs(t - starts[0]) < 0.05 for t in t0)
    # each sub-fleet flew its own share of the show: the planned positions of its slots
    for name, (first, end) in shares.items():
        last_t = before_abort[name]["gps_time_s"][-1] - starts[0]
        planned = plan.positions[round(last_t / plan.dt), first:end]
        assert np.max(np.linalg.norm(before_abort[name]["positions"][-1] - planned, axis=1)) < 1.0
        record = truth[name]
        show_t = record["gps_time_s"] - starts[0]
        landed_at = show_t[np.argmax(np.all(record["stages"] == ShowStage.LANDED, axis=1))]
        assert landed_at < plan.duration_s - 10.0  # brought down by the abort, long before the plan's landing
    commands = {name: [(r["command"], r["source"]) for r in read_flight_log(path).records if r["kind"] == "command"]
                for name, path in logs.items()}
    assert commands["B"] == [("abort", "mqtt")]  # station B acted on A's abort, once
    assert "ABORT by operator" in outputs["B"] and "ABORT by operator" in outputs["A"]
