"""A show that went out to Skybrush's formats and came back is flown by ``droneshow rehearse``."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

from showkit import ring_show_yaml
from skybrushkit import droneshow

REPO = Path(__file__).parents[2]


def test_an_imported_skyc_rehearses_and_every_drone_lands_on_its_plan(tmp_path):
    (tmp_path / "small.yaml").write_text(ring_show_yaml("small", 6))
    for args in (("plan-show", str(tmp_path / "small.yaml"), "-o", str(tmp_path / "show")),
                 ("export", str(tmp_path / "show"), "-o", str(tmp_path / "skyb")),
                 ("import", str(tmp_path / "skyb" / "show.skyc"), "-o", str(tmp_path / "imported"))):  # fmt: skip
        run = droneshow(*args)
        assert run.returncode == 0, run.stderr
    report_path = tmp_path / "r.json"
    run = subprocess.run(
        [sys.executable, "-m", "gcs.cli", "rehearse", str(tmp_path / "imported"), "--no-ui", "--no-stdin",
         "--report", str(report_path), "--log", str(tmp_path / "flight.jsonl")],
        cwd=REPO, capture_output=True, text=True, timeout=200,
    )  # fmt: skip
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
    report = json.loads(report_path.read_text())
    assert report["drones"] == report["landed"] == 6 and report["failures"] == []
    assert report["max_deviation_m"] < 0.5 and report["min_separation_m"] >= 2.5
