"""``droneshow rehearse`` end to end: the demo show planned, flown by the simulator subprocess, measured."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest
import yaml

from showkit import ring_show_yaml
from testkit import REPO



@pytest.mark.xdist_group("processes")
def test_a_100_drone_rehearsal_lands_every_drone_on_time_and_apart(tmp_path):
    report_path = tmp_path / "r.json"
    run = subprocess.run(
        [sys.executable, "-m", "gcs.cli", "rehearse", "--no-ui", "--no-stdin", "--drones", "100", "--report", str(report_path),
         "--log", str(tmp_path / "flight.jsonl")],
        cwd=REPO, capture_output=True, text=True, timeout=280,
    )  # fmt: skip
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
    report = json.loads(report_path.read_text())
    assert report["drones"] == 100
    assert report["landed"] == 100
    assert report["failures"] == []
    assert report["start_spread_ms"] <= 5.0
    assert report["min_separation_m"] >= 2.3
    assert report["max_deviation_m"] < 1.0
    assert 0 < report["upload_s"] < 10
    assert "landed" in run.stdout and "start spread" in run.stdout  # the human summary


def test_a_bad_show_yaml_is_one_line_and_exit_2_before_anything_starts(tmp_path):
    show = yaml.safe_load((REPO / "config" / "shows" / "demo.yaml").read_text())
    show["policy"]["abort"] = "explode"
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump(show))
    run = subprocess.run(
        [sys.executable, "-m", "gcs.cli", "rehearse", "--no-ui", "--no-stdin", str(bad)],
        cwd=REPO, capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert run.returncode == 2
    assert len(run.stderr.strip().splitlines()) == 1 and "abort" in run.stderr
    assert "sitl" not in run.stdout  # nothing was started


SMALL_SHOW = ring_show_yaml("small", 6)


def key_spellings(key: bytes) -> list[bytes]:
    """The forms a leaked key would take in a text file: raw, hex either case, base64, a Python bytes repr."""
    import base64

    return [key, key.hex().encode(), key.hex().upper().encode(), base64.b64encode(key), repr(key).encode(),
            str(list(key)).encode()]


def test_a_signed_rehearsal_provisions_the_keyless_fleet_lands_and_never_shows_the_key(tmp_path):
    key_path, show, report_path, log_path = (tmp_path / name for name in ("show.key", "small.yaml", "r.json", "f.jsonl"))
    show.write_text(SMALL_SHOW)
    keygen = subprocess.run([sys.executable, "-m", "gcs.cli", "keygen", str(key_path)], cwd=REPO, capture_output=True, timeout=30)
    assert keygen.returncode == 0, keygen.stderr
    run = subprocess.run(
        [sys.executable, "-m", "gcs.cli", "rehearse", str(show), "--no-ui", "--no-stdin", "--signing-key", str(key_path),
         "--report", str(report_path), "--log", str(log_path)],
        cwd=REPO, capture_output=True, timeout=150,
    )  # fmt: skip
    output = run.stdout + run.stderr
    assert run.returncode == 0, output.decode(errors="replace")[-3000:]
    assert b"[provision] 6/6 drones provisioned" in output
    report = json.loads(report_path.read_text())
    assert report["landed"] == report["drones"] == 6 and report["failures"] == [] and report["extra"]["signed"] is True
    # landing proves the signing both ways: provisioned drones ignore unsigned commands, and the station,
    # once it holds the key, drops unsigned telemetry
    leaks = {name: blob for name, blob in (("output", output), ("report", report_path.read_bytes()), ("flight log", log_path.read_bytes()))
             if any(spelling in blob for spelling in key_spellings(key_path.read_bytes()))}
    assert leaks == {}, sorted(leaks)


def test_a_signing_key_that_others_can_read_is_refused_in_one_line_before_anything_starts(tmp_path):
    key_path = tmp_path / "open.key"
    key_path.write_bytes(bytes(range(32)))
    key_path.chmod(0o644)
    run = subprocess.run(
        [sys.executable, "-m", "gcs.cli", "rehearse", "--no-ui", "--no-stdin", "--signing-key", str(key_path)],
        cwd=REPO, capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert run.returncode == 2
    assert len(run.stderr.strip().splitlines()) == 1 and "open.key" in run.stderr
    assert "sitl" not in run.stdout
