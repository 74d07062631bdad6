"""``droneshow reattach --station B --drones 4-6``: a station of a two-station show, killed while the show is
paused, takes back its share only, learns the pause from its drones, and is one of the show again:
station A's continue and abort reach its drones. Two ``droneshow fly``, one reattach, a real mosquitto."""

from __future__ import annotations

import asyncio
import contextlib
import re
import sys

import pytest

from fleet.show_clock import PAUSE_RAMP_S
from fleet.stage import ShowStage
from sitl.fleet import SimFleet

from test_ux_stations import KEY, REPO, USERS, free_udp_port, start_fly, station_fleet_file  # noqa: F401 (USERS: the broker's)

from showkit import ring_show_yaml

MONITOR = re.compile(r"\[show\] t=\s*(?P<t>-?[\d.]+) s\s+(?P<stages>.*?)\s+max dev (?P<dev>[\d.]+) m")
PAUSED_AT = re.compile(r"show pause at (?P<at>[\d.]+) s after the start")
LEARNT = re.compile(r"the show paused at (?P<at>[\d.]+) s after the start \(show time (?P<tau>[\d.]+) s\), as the drones")
REATTACHED = re.compile(r"reattached at show time (?P<tau>[\d.]+) s \(GPS start [\d.]+ s, paused\): 3 drones")


class Output:
    """A process' output lines, read as they come."""

    def __init__(self, process: asyncio.subprocess.Process) -> None:
        self.process, self.lines = process, []
        self.task = asyncio.create_task(self._read())

    async def _read(self) -> None:
        while line := await self.process.stdout.readline():
            self.lines.append(line.decode(errors="replace"))

    async def match(self, pattern: re.Pattern, where=lambda m: True, since: int = 0) -> re.Match:
        """The first line from ``since`` on matching ``pattern`` and ``where`` (the caller bounds the time)."""
        while True:
            for line in self.lines[since:]:
                if (m := pattern.search(line)) and where(m):
                    return m
            if self.task.done():
                raise AssertionError("the process exited before printing the line:\n" + "".join(self.lines[-40:]))
            await asyncio.sleep(0.05)  # polling the collected lines, bounded by the caller's timeout

    def text(self) -> str:
        return "".join(self.lines)


async def say(process: asyncio.subprocess.Process, line: str) -> None:
    process.stdin.write(f"{line}\n".encode())
    await process.stdin.drain()


@pytest.mark.xdist_group("processes")
async def test_a_station_killed_in_a_pause_reattaches_its_share_into_the_pause_and_follows_the_other_station(tmp_path, broker):
    from planner.show import plan_show, save_show

    show = tmp_path / "duo.yaml"
    show.write_text(ring_show_yaml("duo", 6, hold_s=30))
    plan = plan_show(show)
    save_show(tmp_path / "showdir", plan)
    ports = {"A": free_udp_port(), "B": free_udp_port()}
    shares = {"A": (0, 3), "B": (3, 6)}
    processes: list[asyncio.subprocess.Process] = []
    async with contextlib.AsyncExitStack() as stack:
        sims = {name: await stack.enter_async_context(SimFleet(
            3, gcs=("127.0.0.1", ports[name]), takeoff=plan.takeoff[first:end], origin=plan.origin, signing_key=KEY,
            first_drone=first)) for name, (first, end) in shares.items()}
        fleets = {name: station_fleet_file(tmp_path / name, name, ports[name], broker) for name in shares}
        every = [v for sim in sims.values() for v in sim.vehicles]
        try:
            for n, (first, end) in shares.items():
                processes.append(await start_fly(show, fleets[n], n, f"{first + 1}-{end}", tmp_path / f"{n}.jsonl",
                                                 stdin=asyncio.subprocess.PIPE))
            a, b = processes
            out_a, out_b = Output(a), Output(b)
            async with asyncio.timeout(180):
                # climbing towards the ring: station A's operator holds, both shares pause
                await out_a.match(MONITOR, where=lambda m: float(m["t"]) >= 4.0)
                await say(a, "hold")
                paused = await out_a.match(PAUSED_AT)
                await sims["A"].wait_until(lambda _: all(v.stage == ShowStage.HOLD for v in every), timeout_s=30)
                # at rest: the pause ramp is over (monitor lines count elapsed time since the start)
                await out_a.match(MONITOR, where=lambda m: float(m["t"]) >= float(paused["at"]) + PAUSE_RAMP_S)
                b.kill()  # station B dies while the show is paused
                await b.wait()
                re_b = await asyncio.create_subprocess_exec(
                    sys.executable, "-m", "gcs.cli", "reattach", str(tmp_path / "showdir"), "--fleet", str(fleets["B"]),
                    "--station", "B", "--drones", "4-6", "--no-ui", "--log", str(tmp_path / "re-B.jsonl"), cwd=REPO,
                    stdin=asyncio.subprocess.PIPE, stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.STDOUT)
                processes.append(re_b)
                out_re = Output(re_b)
                learnt = await out_re.match(LEARNT)
                reattached = await out_re.match(REATTACHED)
                held = await out_re.match(MONITOR, where=lambda m: m["stages"] == "HOLD=3")
                # station A's operator continues: the reattached station B takes its share along
                await say(a, "continue")
                await sims["A"].wait_until(lambda _: all(v.stage == ShowStage.SHOW for v in every), timeout_s=30)
                flown = await out_re.match(MONITOR, where=lambda m: m["stages"] == "SHOW=3")
                await say(a, "abort")
                outputs = await asyncio.gather(a.wait(), re_b.wait())
        finally:
            for process in processes:
                if process.returncode is None:
                    process.kill()
                    await process.wait()
        landed = all(v.stage == ShowStage.LANDED and not v.armed for v in every)
    text = out_re.text()
    assert outputs == [0, 0], out_a.text()[-3000:] + text[-3000:]
    # the reattached station learnt the pause the drones are in: the instant station A chose, and the paused show time
    assert float(learnt["at"]) == float(paused["at"]), (learnt.group(0), paused.group(0))
    assert abs(float(reattached["tau"]) - float(learnt["tau"]) - 2.0) < 0.05  # a pause lets show time run 2 s on
    assert float(held["dev"]) < 1.0 and float(flown["dev"]) < 1.0, (held.group(0), flown.group(0))  # on plan at that show time
    assert "stations: continue at GPS" in text and "from station A (operator)" in text
    assert "reattach: 3/3 landed" in text and "ABORT by operator" in text
    assert "station B, slots 4-6" in (tmp_path / "re-B.jsonl").read_text()
    assert landed
