"""``droneshow rehearse SHOWDIR --stations 2`` on a SHOWDIR with stored landings: each station writes its share's
landing bundles with the show, and a ``land`` at station A lands both shares on the stored landing with no
landing file written, from the activation the stations agree on."""

from __future__ import annotations

import asyncio
import json
import re
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest

from fleet.stage import ShowStage
from test_ux_rehearse_stations import land_at_station_a, read_until, rehearsing

BUNDLED = re.compile(r"^(?P<station>[AB]) \| .*planned landing \((?P<method>\w+)\): (?P<flying>\d+) drones fly it"
                     r".*stored before the flight, (?P<bundled>\d+) from their bundles")
WRITTEN = re.compile(r"^(?P<station>[AB]) \| .*?(?P<count>\d+) landing bundles \(\d+ bytes each\) verified by CRC32")


@pytest.mark.slow
@pytest.mark.xdist_group("processes")
async def test_two_stations_write_their_shares_bundles_and_land_both_from_them_without_a_file(tmp_path):
    from config import config_path
    from gcs.flown import closest_pairs
    from gcs.landing_files import plan_stored_landings
    from planner.show import plan_show, save_show

    plan = plan_show(config_path("shows", "demo.yaml"), 20)
    with ThreadPoolExecutor(2) as pool:  # the grid points a land at show time 8-10 s rests on
        landings = plan_stored_landings(plan, 0.5, pool, within=[(10.0, 14.0)])
    showdir = tmp_path / "show"
    save_show(showdir, plan)
    landings.save(showdir)
    seen: list[str] = []
    async with rehearsing(tmp_path, showdir, stdin=asyncio.subprocess.PIPE) as process:
        async with asyncio.timeout(300):
            written = await read_until(process, WRITTEN, seen, count=2)
            rounds = await land_at_station_a(process, seen, BUNDLED)
    text = "".join(seen)
    assert process.returncode == 0, text[-4000:]
    assert {m["station"] for m in written} == {"A", "B"}
    assert {m["station"] for m in rounds} == {"A", "B"}  # each station flies its share of the stored landing
    assert sum(int(m["flying"]) for m in rounds) == sum(int(m["bundled"]) for m in rounds) == 20, text[-4000:]
    assert "landing file not delivered" not in text
    report = json.loads((tmp_path / "r.json").read_text())
    assert report["drones"] == report["landed"] == 20 and report["failures"] == [], report
    truth = dict(np.load(tmp_path / "t.npz"))
    since_pause = int(np.argmax((truth["stages"] == ShowStage.HOLD).any(axis=1)))
    distances, _ = closest_pairs(truth["positions"][since_pause:].astype(float))
    assert distances.min() >= 2.3, distances.min()
