"""Flight logs recorded from a live simulated fleet, replayed as lines, on the dashboard, and as a report."""

from __future__ import annotations

import asyncio
import json
import time

import numpy as np
import pytest

from fleet.geo import show_to_geodetic
from fleet.mavlink.commands import MavCmd
from fleet.mavlink.codec import mavlink2
from fleet.mavlink.link import MavlinkLink
from fleet.stage import ShowStage
from gcs.cli import main
from gcs.cli.replay import log_report, play
from gcs.commands import CommandClient
from gcs.station_view import StationView
from gcs.flightlog import FlightLog, FlightRecorder, read_flight_log
from sitl.fleet import SimFleet

from ux_helpers import recording_console

ORIGIN = (47.397742, 8.545594, 488.0)
GPS0 = 1_400_000_000.0


async def test_recorder_logs_a_live_fleet_and_replay_rebuilds_it(tmp_path, capsys):
    path = tmp_path / "show.jsonl"
    async with MavlinkLink() as link, SimFleet(2, gcs=link.local_address, origin=ORIGIN) as sim:
        assert len(await link.wait_for_drones(2, timeout_s=10.0)) == 2
        view = StationView(link.fleet, phase=lambda: "rehearsal", name="demo")
        with FlightLog(path, gps_now_s=view.fleet_gps_now_s, start_gps_s=view.start_gps_s) as log:
            stop = asyncio.Event()
            recorder = FlightRecorder(view, log, {"origin": list(ORIGIN), "heading_deg": 0.0}, period_s=0.2, link=link)
            task = asyncio.create_task(recorder.run(stop))
            outcome = await CommandClient(link).command_fleet(
                link.drones, MavCmd.SET_MESSAGE_INTERVAL, (mavlink2.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 200_000)
            )
            assert outcome.ok
            view.emit("alert", "drone X slot 0: RTK not fixed at show time 0.0 s")
            view.emit("command", "land", "dashboard")
            await sim.wait_until(lambda f: all(np.isfinite(s.lat_deg) for s in link.fleet.values()), timeout_s=5.0)
            written = log.lines_written
            async with asyncio.timeout(5.0):  # a few more snapshots, now with positions
                while log.lines_written < written + 3:
                    await asyncio.sleep(0.05)
            stop.set()
            await asyncio.wait_for(task, 5.0)

    records = read_flight_log(path).records
    assert records[0]["kind"] == "show" and records[0]["name"] == "demo"
    assert [r["phase"] for r in records if r["kind"] == "phase"] == ["rehearsal"]
    acks = [r for r in records if r["kind"] == "ack" and r["command"] == MavCmd.SET_MESSAGE_INTERVAL]
    assert sorted({r["drone"] for r in acks}) == sorted(str(d) for d in link.drones)
    assert [(r["command"], r["source"]) for r in records if r["kind"] == "command"] == [("land", "dashboard")]
    snapshots = [r for r in records if r["kind"] == "telemetry"]
    assert len(snapshots) >= 3 and all(len(r["drones"]) == 2 for r in snapshots)
    assert snapshots[-1]["drones"][0]["lat"] == pytest.approx(ORIGIN[0], abs=1e-3)

    report_path = tmp_path / "report.json"
    assert main(["replay", str(path), "--no-ui", "--report", str(report_path)]) == 0
    out = capsys.readouterr().out
    assert "ALERT drone X slot 0: RTK not fixed" in out and "phase rehearsal" in out and "COMMAND land (dashboard)" in out
    report = json.loads(report_path.read_text())
    assert report["drones"] == 2 and report["alerts"] == 1 and report["landed"] == 0  # idle on the ground
    assert report["extra"]["acks_by_result"]["0"] >= 2
    assert report["min_separation_m"] is None  # nobody flew


def _constructed_log(path, torn: bool = False) -> None:
    """Two drones 4 m apart; drone B loses RTK in the last snapshot; A lands, B does not."""
    gps = [GPS0]
    start = GPS0 + 2.0
    lla = show_to_geodetic(np.array([[0.0, 0.0, 10.0], [4.0, 0.0, 10.0]]), ORIGIN, 0.0)

    def item(name, k, stage, fix, dev, armed=True):
        return {"id": name, "stage": stage, "armed": armed, "lat": float(lla[k, 0]), "lon": float(lla[k, 1]),
                "alt": float(lla[k, 2]), "fix": fix, "sats": 20, "bat": 80.0, "age": 0.1, "dev": dev}

    a, b = "127.0.0.1:40001/1", "127.0.0.1:40002/2"
    with FlightLog(path, gps_now_s=lambda: gps[0], start_gps_s=lambda: start) as log:
        log.write("show", name="constructed", origin=list(ORIGIN), heading_deg=0.0, drones=2)
        log.write("phase", phase="show")
        log.write("telemetry", drones=[item(a, 0, ShowStage.WAITING, 6, None), item(b, 1, ShowStage.WAITING, 3, None)])
        for k, (dev_a, dev_b, fix_b) in enumerate([(0.3, 0.2, 6), (0.5, 1.1, 3)]):
            gps[0] = start + 1.0 + k
            log.write("telemetry", drones=[item(a, 0, ShowStage.SHOW, 6, dev_a), item(b, 1, ShowStage.SHOW, fix_b, dev_b)])
        log.write("alert", text=f"drone {b} slot 1: RTK not fixed at show time 2.0 s")
        log.write("command", command="abort", source="dashboard")
        gps[0] += 1.0
        log.write("telemetry", drones=[item(a, 0, ShowStage.LANDED, 6, 0.0, armed=False),
                                       item(b, 1, ShowStage.LANDING, 3, 0.1)])
    if torn:
        with open(path, "ab") as f:
            f.write(b'{"kind":"telemetry","t_gps":1400000')


def test_report_from_a_log_carries_what_the_log_holds(tmp_path):
    path = tmp_path / "c.jsonl"
    _constructed_log(path, torn=True)
    report = log_report(read_flight_log(path))
    assert (report.show, report.drones, report.landed, report.alerts) == ("constructed", 2, 1, 1)
    assert report.max_deviation_m == pytest.approx(1.1)
    assert report.min_separation_m == pytest.approx(4.0, abs=0.05)
    assert report.rtk_fixed_fraction == pytest.approx(4 / 6)  # samples from show time 0 on: A 3×fixed, B 1 of 3
    assert report.failures == ["drone 127.0.0.1:40002/2: not landed and disarmed (stage LANDING)"]
    assert report.extra["torn_lines"] == 1 and report.extra["commands"] == 1
    assert report.extra["start_gps_s"] == pytest.approx(GPS0 + 2.0)


async def test_replay_plays_through_the_dashboard(tmp_path):
    path = tmp_path / "c.jsonl"
    _constructed_log(path)
    hour_ago = [{**r, "t_unix": r["t_unix"] - 3600.0} for r in read_flight_log(path).records]
    path.write_text("".join(json.dumps(r) + "\n" for r in hour_ago))  # a log from an hour ago
    console = recording_console()
    await asyncio.wait_for(play(read_flight_log(path).records, speed=20.0, console=console), 10.0)
    text = console.export_text()
    assert "constructed" in text and "phase show" in text
    assert "RTK not fixed: 127.0.0.1:40002/2" in text
    assert "drone 127.0.0.1:40002/2 slot 1: RTK not fixed at show time 2.0 s" in text
    assert "T+00:03.0" in text  # the countdown follows the log's clock
    logged_at = next(r["t_unix"] for r in read_flight_log(path).records if r["kind"] == "alert")
    assert time.strftime("%H:%M:%S", time.localtime(logged_at)) + " drone 127.0.0.1:40002/2" in text


def test_replay_errors_are_one_line(tmp_path, capsys):
    assert main(["replay", str(tmp_path / "missing.jsonl"), "--no-ui"]) == 2
    assert "no such flight log" in capsys.readouterr().err
    empty = tmp_path / "empty.jsonl"
    empty.write_text("not json\n")
    assert main(["replay", str(empty), "--no-ui"]) == 2
    assert "no readable records" in capsys.readouterr().err
    assert main(["replay", str(empty), "--speed", "0"]) == 2
