"""``droneshow reattach`` end to end: a real ``droneshow fly`` killed mid-show (SIGKILL), then a new
station process, given the show's SHOWDIR, takes the flying fleet over from telemetry, with no upload,
and its abort lands all."""

from __future__ import annotations

import asyncio
import re
import time
from pathlib import Path

import yaml

from fleet import gpstime
from fleet.mavlink import params as P
from fleet.stage import ShowStage
from sitl.fleet import SimFleet
from testkit import free_udp_port, reaped, start_droneshow

CAPTURE = Path(__file__).parents[1] / "data" / "rtcm" / "pygpsdata-RTCM3.log"
N = 6
HOVER_SHOW = f"""\
name: hover
drones: {N}
origin: {{lat: 47.397742, lon: 8.545594, alt: 488.0, heading_deg: 0.0}}
takeoff: {{spacing_m: 3.0, altitude_m: 3.0, row_interval_s: 0.2, color: [32, 32, 32]}}
formations:
  - {{name: ring, generator: ring, params: {{spacing_m: 3.0, center: [0, 0, 6]}}, hold_s: 25, color: [255, 40, 40]}}
policy: {{abort: land, allow_exclude: false, rtk_required: false, countdown_s: 5, rtk_loss: continue}}
"""
MONITOR_LINE = re.compile(r"\[show\] t=\s*(?P<t>-?[\d.]+) s\s+(?P<stages>.*?)\s+max dev (?P<dev>[\d.]+) m.*RTK (?P<rtk>\d+)/")
FIXED_LINE = re.compile(MONITOR_LINE.pattern.replace(r"(?P<rtk>\d+)", f"(?P<rtk>{N})"))


async def line_matching(process: asyncio.subprocess.Process, pattern: re.Pattern, seen: list[str]) -> re.Match:
    """Read ``process``' output (into ``seen``) up to the first line matching ``pattern`` (caller bounds the time)."""
    while line := (await process.stdout.readline()).decode(errors="replace"):
        seen.append(line)
        if match := pattern.search(line):
            return match
    raise AssertionError("the station exited before printing the line:\n" + "".join(seen[-40:]))


def count_ftp_requests(sim: SimFleet) -> list[int]:
    """From now on, every MAVFTP request any simulated drone serves adds 1 to the returned counter."""
    counter = [0]
    for vehicle in sim.vehicles:
        serve = vehicle.ftp.handle

        def counting(payload: bytes, serve=serve) -> list[bytes]:
            counter[0] += 1
            return serve(payload)

        vehicle.ftp.handle = counting
    return counter


async def test_a_station_killed_mid_show_is_replaced_by_droneshow_reattach_whose_abort_lands_all(tmp_path):
    from planner.show import plan_show, save_show

    show = tmp_path / "hover.yaml"
    show.write_text(HOVER_SHOW)
    plan = plan_show(show)
    save_show(tmp_path / "showdir", plan)  # what plan-show writes: the same plan as fly's, read back
    port = free_udp_port()
    fleet = tmp_path / "fleet.yaml"
    fleet.write_text(yaml.safe_dump({"bind": f"127.0.0.1:{port}", "expected_drones": N, "discover_timeout_s": 20,
                                     "rtk_source": f"file:{CAPTURE}"}))
    async with SimFleet(N, gcs=("127.0.0.1", port), takeoff=plan.takeoff, origin=plan.origin) as sim:
        async with reaped(await start_droneshow("fly", str(show), "--fleet", str(fleet), "--no-ui", "--log", str(tmp_path / "fly.jsonl"))) as fly:
            # killed in the ring's hover (6 m): the drones' straight legs end there, so z tells they arrived
            await sim.wait_until(lambda s: all(v.stage == ShowStage.SHOW and v.position[2] > 5.9 for v in s.vehicles), 120)
            fly.kill()  # SIGKILL: no cleanup, no landing command
            await asyncio.wait_for(fly.wait(), 10)
        crcs = [v.params[P.SHOW_CRC] for v in sim.vehicles]
        (start_gps_s,) = {v.params.start_time_gps_s() for v in sim.vehicles}
        ftp_requests = count_ftp_requests(sim)
        assert all(v.armed and v.stage == ShowStage.SHOW for v in sim.vehicles)

        seen: list[str] = []
        reattach = await start_droneshow("reattach", str(tmp_path / "showdir"), "--fleet", str(fleet), "--no-ui", "--log", str(tmp_path / "re.jsonl"),
                                   stdin=asyncio.subprocess.PIPE)
        async with reaped(reattach):
            async with asyncio.timeout(60):
                first = await line_matching(reattach, MONITOR_LINE, seen)
                # the killed station's RTK corrections stopped with it; the new one's bring RTK fixed back
                fixed = await line_matching(reattach, FIXED_LINE, seen)
            show_time_now_s = gpstime.unix_to_gps(time.time()) - start_gps_s
            assert all(v.stage == ShowStage.SHOW for v in sim.vehicles), "the show must still be flying when reattached"
            requests_before_abort = ftp_requests[0]  # the abort's planned landing writes landing files
            reattach.stdin.write(b"abort\n")
            await reattach.stdin.drain()
            async with asyncio.timeout(60):
                out, _ = await reattach.communicate()
            seen.append(out.decode(errors="replace"))
        text = "".join(seen)
        assert reattach.returncode == 0, text[-4000:]
        # the same state as the killed station saw: every drone in SHOW, on its plan (RTK-accurate) at the right show time
        assert first["stages"] == fixed["stages"] == f"SHOW={N}", (first.group(0), fixed.group(0))
        assert float(fixed["dev"]) < 1.0, fixed.group(0)
        assert abs(float(fixed["t"]) - show_time_now_s) < 1.0, (fixed.group(0), show_time_now_s)
        assert "ABORT by operator: all land" in text
        assert f"reattach: {N}/{N} landed" in text
        assert all(v.stage == ShowStage.LANDED and not v.armed for v in sim.vehicles)
        assert all(v.position[2] < 0.5 for v in sim.vehicles)
        assert requests_before_abort == 0  # nothing uploaded to reattach, not even a CRC check
        assert [v.params[P.SHOW_CRC] for v in sim.vehicles] == crcs
