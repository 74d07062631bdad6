"""Flight logs: whole lines, rotation, torn and malformed lines, telemetry round trip, a killed writer."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from fleet.state import DroneId, FleetState
from gcs.flightlog import (
    FlightLog,
    FlightLogError,
    apply_drone_record,
    drone_record,
    log_files,
    read_flight_log,
)


def test_records_carry_show_and_gps_time(tmp_path):
    gps = [1_400_000_000.0]
    with FlightLog(tmp_path / "f.jsonl", gps_now_s=lambda: gps[0], start_gps_s=lambda: 1_399_999_990.0) as log:
        log.write("phase", phase="show")
        gps[0] += 2.5
        log.write("alert", text="drone x: RTK not fixed", value=float("nan"))
    records = read_flight_log(tmp_path / "f.jsonl").records
    assert [r["kind"] for r in records] == ["phase", "alert"]
    assert records[0]["t_show"] == pytest.approx(10.0)
    assert records[1]["t_show"] == pytest.approx(12.5)
    assert records[1]["value"] is None  # NaN is not JSON
    assert abs(records[0]["t_unix"] - time.time()) < 60


def test_unknown_kind_is_refused(tmp_path):
    with FlightLog(tmp_path / "f.jsonl") as log, pytest.raises(ValueError):
        log.write("gossip", text="x")


def test_rotation_keeps_n_files_and_reads_oldest_first(tmp_path):
    path = tmp_path / "f.jsonl"
    with FlightLog(path, max_bytes=400, keep=2) as log:
        for i in range(60):
            log.write("event", text=f"line {i:03d}")
    files = log_files(path)
    assert [f.name for f in files] == ["f.jsonl.2", "f.jsonl.1", "f.jsonl"]
    assert all(f.stat().st_size <= 400 for f in files)
    texts = [r["text"] for r in read_flight_log(path).records]
    numbers = [int(t.split()[1]) for t in texts]
    assert numbers == sorted(numbers) and numbers[-1] == 59  # the newest survive, in order
    assert numbers[0] > 0  # the oldest rotated away


def test_torn_last_line_and_garbage_are_skipped_and_counted(tmp_path):
    path = tmp_path / "f.jsonl"
    with FlightLog(path) as log:
        log.write("event", text="one")
        log.write("event", text="two")
    with open(path, "ab") as f:
        f.write(b'{"kind": "event", "t_gps": 1, "text": "not json\n[1, 2]\n\xff\xfe\n{"kind":"alert","t_gps":3,"te')
    contents = read_flight_log(path)
    assert [r["text"] for r in contents.records] == ["one", "two"]
    assert contents.torn_lines == 1
    assert contents.malformed_lines == 3


def test_missing_log_is_an_input_error(tmp_path):
    with pytest.raises(FlightLogError, match="no such flight log"):
        read_flight_log(tmp_path / "nothing.jsonl")


def test_drone_record_round_trip():
    fleet = FleetState()
    state = fleet.record(DroneId("127.0.0.1", 14601, 7))
    state.stage, state.armed, state.fix_type, state.satellites = 3, True, 6, 21
    state.lat_deg, state.lon_deg, state.alt_m, state.battery_pct = 47.3977421, 8.5455939, 498.25, 81.0
    state.last_seen_s = 100.0
    item = json.loads(json.dumps(drone_record(state, now_s=100.5, deviation_m=0.42)))
    rebuilt = FleetState()
    assert apply_drone_record(rebuilt, item, now_s=200.0) == pytest.approx(0.42)
    copy = rebuilt[state.drone_id]
    assert (copy.stage, copy.armed, copy.fix_type, copy.satellites) == (3, True, 6, 21)
    assert (copy.lat_deg, copy.lon_deg, copy.alt_m, copy.battery_pct) == (47.3977421, 8.5455939, 498.25, 81.0)
    assert copy.last_seen_s == pytest.approx(199.5)


WRITER = """
import sys
from gcs.flightlog import FlightLog
log = FlightLog(sys.argv[1], max_bytes=20_000, keep=50)
log.open()
print("ready", flush=True)
i = 0
while True:
    log.write("event", text="x" * (i % 300), i=i)
    i += 1
"""


def written_bytes(path: Path) -> int:
    """Bytes in the log's files now; a file that the writer rotates away while we look counts as empty."""
    total = 0
    for f in log_files(path):
        try:
            total += f.stat().st_size
        except FileNotFoundError:
            pass
    return total


def test_a_killed_writer_leaves_only_whole_lines(tmp_path):
    path = tmp_path / "crash.jsonl"
    proc = subprocess.Popen([sys.executable, "-c", WRITER, str(path)], stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline().strip() == "ready"
        deadline = time.monotonic() + 20
        while written_bytes(path) < 200_000 and time.monotonic() < deadline:
            time.sleep(0.05)  # polling the file size, bounded by the deadline
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
    contents = read_flight_log(path)
    assert contents.torn_lines == 0 and contents.malformed_lines == 0
    numbers = [r["i"] for r in contents.records]
    assert len(numbers) > 100
    assert numbers == list(range(numbers[0], numbers[0] + len(numbers)))  # no line lost or cut in between


def test_recorder_logs_a_phase_that_begins_between_snapshots(tmp_path):
    from gcs.station_view import StationView
    from gcs.flightlog import FlightRecorder

    phase = ["discover"]
    view = StationView(FleetState(), phase=lambda: phase[0])
    with FlightLog(tmp_path / "p.jsonl") as log:
        recorder = FlightRecorder(view, log)
        view.listeners.append(recorder.on_event)
        recorder.snapshot()
        phase[0] = "params"
        view.emit("event", "[params] setting the show parameters")
        phase[0] = "start"
        view.emit("event", "[start] GPS start time set")
        recorder.snapshot()
    records = read_flight_log(tmp_path / "p.jsonl").records
    assert [r["phase"] for r in records if r["kind"] == "phase"] == ["discover", "params", "start"]
    kinds = [r["kind"] for r in records]
    assert kinds.index("phase", 1) < kinds.index("event")  # the phase change comes before its first line
