"""``droneshow rehearse --firmware skybrush`` end to end: the demo show on 100 simulated Skybrush-firmware
drones, the report measured from the simulator's ground truth."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).parents[2]


@pytest.mark.slow
def test_a_100_drone_skybrush_rehearsal_lands_every_drone(tmp_path):
    report_path = tmp_path / "r.json"
    run = subprocess.run(
        [sys.executable, "-m", "gcs.cli", "rehearse", "--firmware", "skybrush", "--no-ui", "--no-stdin", "--drones", "100",
         "--report", str(report_path), "--log", str(tmp_path / "flight.jsonl")],
        cwd=REPO, capture_output=True, text=True, timeout=420,
    )  # fmt: skip
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
    report = json.loads(report_path.read_text())
    assert (report["drones"], report["landed"], report["failures"]) == (100, 100, [])
    assert report["extra"]["firmware"] == "skybrush"
    assert report["min_separation_m"] >= 2.0 and report["max_deviation_m"] < 1.5
