"""``run_show`` wiring: every show writes a flight log that replays to the same outcome, the dashboard
runs to the end on a non-terminal, the log tap is removed, and ``fly`` bridges the fleet file's ``mqtt:`` broker."""

from __future__ import annotations

import asyncio
import json
import logging
import socket
import sys
from pathlib import Path

import aiomqtt
import pytest
import yaml

from fleet.mavlink.link import MavlinkLink
from fleet.mavlink.signing import write_key
from fleet.stage import ShowStage
from gcs.station_view import EventTap
from gcs.fleet_config import FleetConfigError, load_fleet_config
from gcs.flightlog import read_flight_log
from gcs.mqtt import MqttConfigError
from gcs.operation import run_show
from gcs.workflow import WorkflowOptions
from sitl.fleet import SimFleet

from showkit import ring_show_yaml, small_assets
from testkit import REPO, run_droneshow

CAPTURE = Path(__file__).parents[1] / "data" / "rtcm" / "pygpsdata-RTCM3.log"


def test_a_rehearsal_log_replays_to_a_report_with_the_same_landed_count(tmp_path):
    show, log, report, replayed = (tmp_path / name for name in ("short.yaml", "flight.jsonl", "r.json", "r2.json"))
    show.write_text(ring_show_yaml("short", 12, allow_exclude=True, rtk_loss="hold"))
    rehearsal = run_droneshow("rehearse", str(show), "--no-ui", "--no-stdin", "--drones", "12", "--log", str(log),
                          "--report", str(report), timeout_s=120)
    assert rehearsal.returncode == 0, rehearsal.stdout[-3000:] + rehearsal.stderr[-3000:]
    replay = run_droneshow("replay", str(log), "--no-ui", "--report", str(replayed), timeout_s=60)
    assert replay.returncode == 0, replay.stderr[-3000:]
    flown, rebuilt = json.loads(report.read_text()), json.loads(replayed.read_text())
    assert flown["landed"] == flown["drones"] == 12
    assert rebuilt["landed"] == flown["landed"] and rebuilt["drones"] == flown["drones"]
    assert rebuilt["failures"] == []
    # the monitor's deviations reached the log, so the dashboard's "off plan" colour has data
    assert rebuilt["max_deviation_m"] is not None


async def test_a_show_with_the_dashboard_on_runs_to_the_end_and_leaves_no_log_tap(tmp_path, caplog):
    n = 6
    _, assets = small_assets(n)
    log_path = tmp_path / "logs" / "flight.jsonl"
    droneshow_logger = logging.getLogger("droneshow")
    handlers_before = list(droneshow_logger.handlers)
    async with MavlinkLink(bind=("127.0.0.1", 0)) as link:
        async with SimFleet(n, gcs=link.local_address, takeoff=assets.takeoff, origin=assets.origin):
            async with asyncio.timeout(90):
                result = await run_show(link, assets, WorkflowOptions(expected_drones=n), True, f"file:{CAPTURE}",
                                        log_path, stdin=False, rtk_file_period_s=0.5)
    assert result.go and len(result.landed) == n, result.failures
    assert not [r.getMessage() for r in caplog.records if r.name == "droneshow.operation"]  # no side task failed or hung
    assert droneshow_logger.handlers == handlers_before
    assert not any(isinstance(h, EventTap) for h in droneshow_logger.handlers)
    contents = read_flight_log(log_path)
    assert contents.torn_lines == contents.malformed_lines == 0
    kinds = [r["kind"] for r in contents.records]
    assert kinds[0] == "show" and "ack" in kinds
    phases = [r["phase"] for r in contents.records if r["kind"] == "phase"]
    assert phases[0] == "discover" and phases[-1] == "end" and "show" in phases
    last = [r for r in contents.records if r["kind"] == "telemetry"][-1]["drones"]
    assert len(last) == n and all(d["stage"] == ShowStage.LANDED and not d["armed"] for d in last)
    assert any(d["dev"] is not None for r in contents.records if r["kind"] == "telemetry" for d in r["drones"])


def fleet_file(tmp_path, body: str, key: bool = True) -> Path:
    if key:
        write_key(tmp_path / "fleet.key", bytes(range(32)), overwrite=True)
        body = "signing_key_file: fleet.key\n" + body
    path = tmp_path / "fleet.yaml"
    path.write_text(body)
    return path


def test_the_fleet_file_mqtt_section_is_validated_and_needs_the_signing_key(tmp_path):
    ok = load_fleet_config(fleet_file(tmp_path, "mqtt: {host: 127.0.0.1, port: 1884, username: s, password: p}\n"))
    assert (ok.mqtt.host, ok.mqtt.port, ok.mqtt.username, ok.mqtt.password) == ("127.0.0.1", 1884, "s", "p")
    assert load_fleet_config(fleet_file(tmp_path, "bind: '127.0.0.1:0'\n")).mqtt is None
    with pytest.raises(MqttConfigError, match=r"fleet.yaml: mqtt.port"):
        load_fleet_config(fleet_file(tmp_path, "mqtt: {host: h, port: 0, username: s, password: p}\n"))
    with pytest.raises(FleetConfigError, match=r"fleet.yaml: mqtt: needs signing_key_file"):
        load_fleet_config(fleet_file(tmp_path, "mqtt: {host: h, username: s, password: p}\n", key=False))


async def test_fly_with_a_signed_fleet_and_the_fleet_files_broker_publishes_states_and_logs_the_flight(tmp_path):
    from planner.show import plan_show
    from ux_helpers import local_broker

    n = 4
    show = tmp_path / "short.yaml"
    show.write_text(ring_show_yaml("short", n, allow_exclude=True, rtk_loss="hold"))
    plan = plan_show(show)
    users = {"station": "station-pw", "operator": "operator-pw"}
    broker = local_broker(tmp_path, users)
    broker.start()
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        probe.bind(("127.0.0.1", 0))
        station_port = probe.getsockname()[1]
    key = bytes(range(32))
    fleet = fleet_file(tmp_path, yaml.safe_dump({
        "bind": f"127.0.0.1:{station_port}", "expected_drones": n, "discover_timeout_s": 10, "rtk_source": f"file:{CAPTURE}",
        "mqtt": {"host": "127.0.0.1", "port": broker.port, "username": "station", "password": users["station"]},
    }))
    log_path = tmp_path / "fly.jsonl"
    try:
        async with SimFleet(n, gcs=("127.0.0.1", station_port), takeoff=plan.takeoff, origin=plan.origin, signing_key=key):
            fly = await asyncio.create_subprocess_exec(
                sys.executable, "-m", "gcs.cli", "fly", str(show), "--fleet", str(fleet), "--no-ui", "--log", str(log_path),
                cwd=REPO, stdin=asyncio.subprocess.DEVNULL, stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.PIPE,
            )
            try:
                async with aiomqtt.Client("127.0.0.1", broker.port, username="operator", password=users["operator"],
                                          timeout=5.0) as client:
                    await client.subscribe("droneshow/short/drones/+/state")
                    states: dict[str, dict] = {}
                    async with asyncio.timeout(60):
                        async for message in client.messages:
                            states[message.topic.value] = json.loads(message.payload)
                            if len(states) == n:
                                break
                out, err = await asyncio.wait_for(fly.communicate(), 90)
            finally:
                if fly.returncode is None:
                    fly.kill()
                    await fly.wait()
    finally:
        broker.stop()
    assert fly.returncode == 0, out.decode()[-3000:] + err.decode()[-3000:]
    assert f"fly: {n}/{n} landed" in out.decode()
    assert len(states) == n and all("stage" in state for state in states.values())
    last = [r for r in read_flight_log(log_path).records if r["kind"] == "telemetry"][-1]["drones"]
    assert len(last) == n and all(d["stage"] == ShowStage.LANDED and not d["armed"] for d in last)
