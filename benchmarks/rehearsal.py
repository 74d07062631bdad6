"""The 500-drone rehearsal targets, measured on this machine.

    python -m benchmarks.rehearsal [--drones 500] [--skip-rehearsal]   (from the repository root)

1. Station CPU while monitoring N drones streaming at 5 Hz: ``droneshow sitl`` (a subprocess,
   the other core) streams telemetry with the workflow's stream settings (positions at 5 Hz,
   the rest at the drones' defaults); the station's link decodes everything and a
   ``ShowMonitor`` samples the fleet at 5 Hz for 20 s. CPU = process time / wall time.
   The baseline is pymavlink's bare decode of the same message count (≈ 11 µs per message).
2. ``droneshow rehearse --no-ui --drones N --report``: the whole demo show end to end
   (planned, uploaded, GPS-timed start, flown, landed), then the report's figures.

Prints one table with each figure and its target.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import logging
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from fleet.geo import geodetic_to_show
from fleet.mavlink.codec import MavCodec, mavlink2
from fleet.mavlink.commands import MavCmd
from fleet.mavlink.link import MavlinkLink
from gcs.commands import CommandClient
from gcs.monitor import ShowMonitor
from gcs.workflow import telemetry_streams

ORIGIN = (47.397742, 8.545594, 488.0)  # the simulator's default origin
REPO = Path(__file__).resolve().parents[1]


async def monitoring_cpu(n: int, seconds: float) -> dict[str, float]:
    """Station CPU fraction of one core while N simulated drones stream at 5 Hz and it monitors them."""
    logging.getLogger("droneshow.monitor").setLevel(logging.ERROR)  # the dummy plan's alerts are not the subject
    async with MavlinkLink(bind=("127.0.0.1", 0)) as link:
        host, port = link.local_address
        sitl = await asyncio.create_subprocess_exec(
            sys.executable, "-m", "gcs.cli", "sitl", "--drones", str(n), "--gcs", f"{host}:{port}", "--base-port", "0",
            stdout=asyncio.subprocess.PIPE, stdin=asyncio.subprocess.DEVNULL, start_new_session=True,
        )  # fmt: skip
        try:
            async with asyncio.timeout(120):
                while b"ready" not in (line := await sitl.stdout.readline()):
                    if not line:
                        raise RuntimeError("the simulator exited before it was ready")
            drones = await link.wait_for_drones(n, timeout_s=60)
            commands = CommandClient(link)
            for msg_id, interval_us in telemetry_streams(5.0):
                await commands.command_fleet(drones, MavCmd.SET_MESSAGE_INTERVAL, (msg_id, interval_us))
            plan = np.zeros((2, n, 3))
            monitor = ShowMonitor(
                link.fleet, drones, np.arange(n), plan, 1.0,
                lambda lat, lon, alt: geodetic_to_show(np.column_stack([lat, lon, alt]), ORIGIN, 0.0),
            )  # fmt: skip
            await asyncio.sleep(2.0)  # let the new rates settle before measuring
            received0, cpu0, wall0 = link._decoder.received, time.process_time(), time.monotonic()
            while time.monotonic() - wall0 < seconds:
                monitor.sample(-1.0, time.monotonic())  # before the start: no bubble alerts for the dummy plan
                await asyncio.sleep(0.2)
            cpu, wall = time.process_time() - cpu0, time.monotonic() - wall0
            messages = link._decoder.received - received0
        finally:
            os.killpg(sitl.pid, signal.SIGINT)
            await asyncio.wait_for(sitl.wait(), 30)
    return {"cpu_fraction": cpu / wall, "messages_per_s": messages / wall, "us_per_message": 1e6 * cpu / max(messages, 1)}


def bare_decode_us() -> float:
    """pymavlink's decode of one GLOBAL_POSITION_INT datagram, µs (the issue's ≈ 11 µs baseline)."""
    sender, receiver = MavCodec(1, 1), MavCodec(255, 190)
    frame = sender.encode(mavlink2.MAVLink_global_position_int_message(1, 473977420, 85455940, 490000, 2000, 0, 0, 0, 0))
    count = 20_000
    started = time.process_time()
    for _ in range(count):
        receiver.parse_datagram(frame)
    return 1e6 * (time.process_time() - started) / count


def rehearsal(n: int) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        report_path = Path(tmp) / "report.json"
        started = time.monotonic()
        run = subprocess.run(
            [sys.executable, "-m", "gcs.cli", "rehearse", "--no-ui", "--no-stdin", "--drones", str(n), "--report", str(report_path),
             "--log", str(Path(tmp) / "flight.jsonl")],
            cwd=REPO, capture_output=True, text=True, timeout=1800,
        )  # fmt: skip
        if not report_path.exists():
            raise RuntimeError(f"rehearse failed (exit {run.returncode}): {run.stderr[-2000:]}")
        report = json.loads(report_path.read_text())
        report["wall_s"] = time.monotonic() - started
        report["load_average"] = os.getloadavg()
        report["exit_code"] = run.returncode
        return report


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--drones", type=int, default=500)
    parser.add_argument("--monitor-seconds", type=float, default=20.0)
    parser.add_argument("--skip-rehearsal", action="store_true")
    args = parser.parse_args()
    n = args.drones
    rows = []
    cpu = asyncio.run(monitoring_cpu(n, args.monitor_seconds))
    bare_us = bare_decode_us()
    rows += [
        (f"station CPU, monitoring {n} drones at 5 Hz", f"{100 * cpu['cpu_fraction']:.1f} % of a core", "< 30 %"),
        ("  messages received per second", f"{cpu['messages_per_s']:.0f}", ""),
        ("  station CPU per message (decode + state + monitor)", f"{cpu['us_per_message']:.1f} us", ""),
        ("  baseline: bare pymavlink decode per message", f"{bare_us:.1f} us", "(about 11 us)"),
        ("  ratio station / bare decode", f"{cpu['us_per_message'] / bare_us:.2f}x", ""),
    ]
    if not args.skip_rehearsal:
        report = rehearsal(n)
        rows += [
            (f"rehearsal of the demo, {n} drones: landed", f"{report['landed']}/{report['drones']}", "all"),
            ("  start_spread_ms (measured from ground truth)", f"{report['start_spread_ms']:.2f}", "<= 5"),
            ("  min_separation_m (flown)", f"{report['min_separation_m']:.2f}", ">= 2.3"),
            ("  max_deviation_m (flown vs planned)", f"{report['max_deviation_m']:.2f}", ""),
            ("  upload_s (all files, CRC-verified)", f"{report['upload_s']:.2f}", "<= 5"),
            ("  station CPU while monitoring the flight", f"{100 * report['extra']['monitor_cpu_fraction']:.1f} % of a core", "< 30 %"),
            ("  rtk_fixed_fraction", f"{report['rtk_fixed_fraction']:.3f}", ""),
            ("  simulator mean step / steps over 80 ms / largest", f"{report['extra']['sim_mean_step_ms']:.0f} ms / {report['extra']['sim_late_steps']} / {report['extra']['sim_max_step_gap_ms']:.0f} ms", "(25 Hz: 40 ms / 0 / 40 ms)"),
            ("  failures", f"{len(report['failures'])}", "0"),
            ("  wall time of the whole rehearsal", f"{report['wall_s']:.0f} s", ""),
            ("  machine load average (1, 5, 15 min) at the end", " ".join(f"{v:.1f}" for v in report["load_average"]), "(2 cores)"),
        ]
    width = max(len(r[0]) for r in rows)
    print(f"\n{'figure':{width}s}  {'measured':>22s}  target")
    for name, value, target in rows:
        print(f"{name:{width}s}  {value:>22s}  {target}")


if __name__ == "__main__":
    main()
