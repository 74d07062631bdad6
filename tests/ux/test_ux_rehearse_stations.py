"""``droneshow rehearse --stations 2`` end to end: two simulated networks, two ``droneshow fly`` stations
and the broker the command starts; the operator's ``hold`` at station A pauses both shares in step."""

from __future__ import annotations

import asyncio
import contextlib
import json
import re
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial import cKDTree

from fleet.stage import ShowStage

from showkit import ring_show_yaml
from testkit import reaped

REPO = Path(__file__).parents[2]
MONITOR = re.compile(r"^(?P<station>[AB]) \| .*\[show\] t=\s*(?P<t>-?[\d.]+) s")
PAUSED = re.compile(r"^(?P<station>[AB]) \| .*show (?P<verb>pause|continue) at (?P<at>[\d.]+) s after the start")
AIRBORNE_M = 0.5


async def read_until(process: asyncio.subprocess.Process, pattern: re.Pattern, seen: list[str], count: int = 1,
                     where=lambda match: True) -> list[re.Match]:
    """Read ``process``' output (into ``seen``) until ``count`` lines match ``pattern`` and ``where`` (caller bounds the time)."""
    found = []
    while line := (await process.stdout.readline()).decode(errors="replace"):
        seen.append(line)
        if (match := pattern.search(line)) and where(match):
            found.append(match)
            if len(found) == count:
                return found
    raise AssertionError("rehearse exited before printing the line:\n" + "".join(seen[-60:]))


@contextlib.asynccontextmanager
async def rehearsing(tmp_path: Path, show: Path, *options: str, stdin=asyncio.subprocess.DEVNULL):
    """``droneshow rehearse SHOW --stations 2`` writing r.json, t.npz and duo-A/B.jsonl in ``tmp_path``; killed if still running after the block."""
    process = await asyncio.create_subprocess_exec(
        sys.executable, "-m", "gcs.cli", "rehearse", str(show), "--stations", "2", "--no-ui", "--report", str(tmp_path / "r.json"),
        "--truth", str(tmp_path / "t.npz"), "--log", str(tmp_path / "duo.jsonl"), *options, cwd=REPO,
        stdin=stdin, stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.STDOUT,
    )  # fmt: skip
    async with reaped(process):
        yield process


async def land_at_station_a(process, seen: list[str], landing: re.Pattern) -> list[re.Match]:
    """Type ``land`` at station A once its monitor says show time 8 s, and read the rehearsal to its end;
    returns both stations' lines matching ``landing``."""
    await read_until(process, MONITOR, seen, where=lambda m: m["station"] == "A" and float(m["t"]) >= 8.0)
    process.stdin.write(b"land\n")
    await process.stdin.drain()
    landings = await read_until(process, landing, seen, count=2)
    seen.append((await process.communicate())[0].decode(errors="replace"))
    return landings


def hold_spread_steps_and_separation_while_paused(truth_path: Path) -> tuple[int, float, float]:
    """From a rehearsal's merged truth: how many steps apart the drones' first HOLD steps are (every
    drone must hold), the smallest distance between airborne drones while any is held, and how long (s)."""
    truth = dict(np.load(truth_path))
    stages, positions = truth["stages"], truth["positions"]
    held = stages == ShowStage.HOLD
    assert held.any(axis=0).all(), "a share flew on through the pause"
    first_hold = np.argmax(held, axis=0)  # per drone, its first step in HOLD
    paused = np.flatnonzero(held.any(axis=1))
    closest = min(float(cKDTree(p).query(p, k=2)[0][:, 1].min())
                  for p in (positions[k][positions[k][:, 2] > AIRBORNE_M] for k in paused) if len(p) > 1)
    return int(first_hold.max() - first_hold.min()), closest, len(paused) * float(truth["dt_s"])


@pytest.mark.xdist_group("processes")
async def test_rehearse_with_two_stations_holds_both_shares_in_one_step_from_station_a_and_lands_all(tmp_path):
    show = tmp_path / "duo.yaml"
    show.write_text(ring_show_yaml("duo", 20, hold_s=4))
    seen: list[str] = []
    async with rehearsing(tmp_path, show, stdin=asyncio.subprocess.PIPE) as process:
        async with asyncio.timeout(240):
            # mid-climb towards the ring, drones of both shares moving: station A's operator holds
            await read_until(process, MONITOR, seen, where=lambda m: m["station"] == "A" and float(m["t"]) >= 5.0)
            process.stdin.write(b"hold\n")
            await process.stdin.drain()
            pauses = await read_until(process, PAUSED, seen, count=2)
            # paused for two of station B's monitor lines (5 s apart), then station A's operator continues
            await read_until(process, MONITOR, seen, count=2, where=lambda m: m["station"] == "B")
            process.stdin.write(b"continue\n")
            await process.stdin.drain()
            continues = await read_until(process, PAUSED, seen, count=2)
            seen.append((await process.communicate())[0].decode(errors="replace"))
    text = "".join(seen)
    assert process.returncode == 0, text[-4000:]
    # both stations applied the pause, and the continue, at the instant station A chose
    assert {m["station"] for m in pauses} == {m["station"] for m in continues} == {"A", "B"}
    assert {m["verb"] for m in pauses} == {"pause"} and len({m["at"] for m in pauses}) == 1, [m.group(0) for m in pauses]
    assert {m["verb"] for m in continues} == {"continue"} and len({m["at"] for m in continues}) == 1
    assert "stations: pause at GPS" in text and "from station A (operator)" in text  # station B names who paused
    report = json.loads((tmp_path / "r.json").read_text())
    assert report["drones"] == report["landed"] == 20 and report["failures"] == [], report
    assert [p["continue"] for p in report["extra"]["pauses"]] == [False, True]
    assert report["max_deviation_m"] < 1.0  # the flown paths against the plan at the stations' show clock
    spread_steps, closest, paused_s = hold_spread_steps_and_separation_while_paused(tmp_path / "t.npz")
    assert spread_steps <= 1  # every drone of both shares within one 40 ms step
    assert paused_s > 6.0 and closest >= 2.3, (paused_s, closest)


RTK_LOST_AT_B = """\
drones:
  13:  # the fourth drone of station B's share loses its corrections from the start, for 70 s
    rtk_outages:
      - {start_s: 0.0, duration_s: 70.0}
"""


@pytest.mark.slow  # about 2 minutes: the show stays paused until the outage ends, then 5 s more
async def test_rehearse_with_two_stations_pauses_both_shares_when_a_drone_of_station_b_loses_rtk(tmp_path):
    show, faults = tmp_path / "duo.yaml", tmp_path / "rtk.yaml"
    show.write_text(ring_show_yaml("duo", 20, hold_s=4, rtk_loss="hold"))
    faults.write_text(RTK_LOST_AT_B)
    seen: list[str] = []
    async with rehearsing(tmp_path, show, "--no-stdin", "--faults", str(faults)) as process:
        async with asyncio.timeout(300):
            pauses = await read_until(process, PAUSED, seen, count=2, where=lambda m: m["verb"] == "pause")
            continues = await read_until(process, PAUSED, seen, count=2, where=lambda m: m["verb"] == "continue")
            seen.append((await process.communicate())[0].decode(errors="replace"))
    text = "".join(seen)
    assert process.returncode == 0, text[-4000:]
    assert {m["station"] for m in pauses} == {m["station"] for m in continues} == {"A", "B"}
    assert len({m["at"] for m in pauses}) == 1 and len({m["at"] for m in continues}) == 1
    assert "pausing the whole show (rtk_loss: hold)" in text and "from station B (station)" in text  # A names B's pause
    report = json.loads((tmp_path / "r.json").read_text())
    assert report["drones"] == report["landed"] == 20 and report["failures"] == [], report
    spread_steps, closest, _ = hold_spread_steps_and_separation_while_paused(tmp_path / "t.npz")
    assert spread_steps <= 1 and closest >= 2.3, (spread_steps, closest)

def test_rehearse_stations_without_a_broker_or_with_options_it_cannot_take_is_one_line_and_exit_2(tmp_path, monkeypatch, capsys):
    import gcs.broker
    from gcs.cli import main

    show = tmp_path / "duo.yaml"
    show.write_text(ring_show_yaml("duo", 4))
    for args, message in ((["--stations", "27"], "--stations: must be 1..26, got 27"),
                          (["--stations", "0"], "--stations: must be 1..26, got 0"),
                          (["--stations", "2", "--force"], "--force: not with --stations"),
                          (["--stations", "2", "--rtk-types", "1005"], "--rtk-types: not with --stations")):
        assert main(["rehearse", str(show), "--no-ui", "--no-stdin", *args]) == 2
        err = capsys.readouterr().err
        assert err.startswith("droneshow rehearse: error: ") and message in err and err.count("\n") == 1, err
    monkeypatch.setenv("PATH", str(tmp_path))  # neither on PATH nor in the Debian package's /usr/sbin
    monkeypatch.setattr(gcs.broker, "SBIN", tmp_path)
    monkeypatch.setitem(sys.modules, "amqtt", None)  # and amqtt not installed either
    monkeypatch.delenv("DRONESHOW_BROKER", raising=False)
    assert main(["rehearse", str(show), "--no-ui", "--no-stdin", "--stations", "2"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "mosquitto not found on PATH or in" in err and "apt-get install mosquitto" in err, err
    assert "pip install amqtt" in err, err


LANDING = re.compile(r"^(?P<station>[AB]) \| .*planned landing \((?P<method>\w+)\): (?P<flying>\d+) drones fly it")


@pytest.mark.xdist_group("processes")
async def test_land_at_station_a_mid_transition_lands_both_shares_on_one_plan_keeping_the_separation(tmp_path):
    from config import config_path
    from gcs.flown import closest_pairs, truth_by_slot
    from planner.show import plan_show

    plan = plan_show(config_path("shows", "demo.yaml"), 20)
    seen: list[str] = []
    async with rehearsing(tmp_path, config_path("shows", "demo.yaml"), "--drones", "20",
                          stdin=asyncio.subprocess.PIPE) as process:
        async with asyncio.timeout(300):
            # mid-way to the sphere, both shares climbing and crossing: station A's operator lands the show
            landings = await land_at_station_a(process, seen, LANDING)
    text = "".join(seen)
    assert process.returncode == 0, text[-4000:]
    assert {m["station"] for m in landings} == {"A", "B"}  # each station flies its share of one landing
    assert sum(int(m["flying"]) for m in landings) == 20 and len({m["method"] for m in landings}) == 1
    assert "the whole show lands from show time" in text
    assert "share is not paused" not in text  # station B waits for the relayed pause, not pausing at its own instant
    report = json.loads((tmp_path / "r.json").read_text())
    assert report["drones"] == report["landed"] == 20 and report["failures"] == [], report
    assert report["max_deviation_m"] < 1.0, report  # from the landing's instant, each drone against the landing plan
    truth = dict(np.load(tmp_path / "t.npz"))
    held = (truth["stages"] == ShowStage.HOLD).any(axis=1)
    since_pause = int(np.argmax(held))
    distances, _ = closest_pairs(truth["positions"][since_pause:].astype(float))
    assert distances.min() >= 2.3, distances.min()  # from the pause to the ground, both shares
    landed = truth_by_slot(truth, plan.takeoff, plan.heading_deg)[-1]
    assert np.linalg.norm(landed[:, :2] - plan.takeoff[:, :2], axis=1).max() < 0.3  # each on its own spot
    assert truth["gps_time_s"][-1] - truth["gps_time_s"][since_pause] < plan.duration_s  # landed, not flown to the end
