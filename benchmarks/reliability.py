"""Reliability table: the demo show rehearsed on the simulated fleet under each fault file of config/faults/.

    python benchmarks/reliability.py [--drones 100] [--scenarios clean lossy-wifi ...]

Each scenario is one ``droneshow rehearse --no-ui --no-stdin --drones N [--faults FILE] [--signing-key KEY]
--report R`` subprocess (simulator and station on their own processes); the table is measured from the
reports, with upload time as a ratio to the fault-free run of the same invocation.
The scenario ``station-killed`` instead flies the demo with ``droneshow fly`` against a ``droneshow sitl``
fleet, SIGKILLs the station once every drone is in SHOW, starts ``droneshow reattach`` and sends it
``abort``: it prints how long the new station took to monitor again, what it saw, and how the abort ended. "no RTK s" is the
fleet's total time without RTK fixed (drone-seconds) and the worst drone's; "lost at" is the last known
position (show frame, m) of each drone that did not come down.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import re
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
FAULTS = REPO / "config" / "faults"
SCENARIOS = {  # name: (fault file, signed, what is injected)
    "clean": (None, False, "no faults (baseline)"),
    "signed": (None, True, "keyless fleet provisioned with SETUP_SIGNING, then every frame signed"),
    "lossy-wifi": ("lossy-wifi.yaml", False, "20 % loss each way, 50 ± 30 ms latency, every drone"),
    "corrupt-quarter-pct": ("corrupt-quarter-pct.yaml", False, "1 byte flipped in 10 % of datagrams (0.26 % of telemetry bytes)"),
    "corrupt-1pct": ("corrupt-1pct.yaml", False, "1 byte flipped in 40 % of datagrams (1 % of telemetry bytes)"),
    "die-2pct": ("die-2pct.yaml", False, "drones 17 and 63 die at fleet time 60 s"),
    "rtk-outage-10s": ("rtk-outage-10s.yaml", False, "no RTK corrections for 10 s at fleet time 60 s"),
}
TIMEOUT_S = 900
CAPTURE = REPO / "config" / "rtcm" / "pygpsdata-MIXED-RTCM3.log"
MONITOR_LINE = re.compile(r"\[show\] t=\s*(?P<t>-?[\d.]+) s\s+(?P<stages>.*?)\s+max dev (?P<dev>[\d.]+) m")


def rehearse(drones: int, faults: str | None, key: Path | None, report: Path) -> tuple[int, float, str]:
    """Run one rehearsal (signed with the key file ``key`` when given); returns (exit code, wall seconds, the command line)."""
    command = [sys.executable, "-m", "gcs.cli", "rehearse", "--no-ui", "--no-stdin", "--drones", str(drones), "--report", str(report),
               "--log", str(report.with_suffix(".jsonl"))]
    if faults is not None:
        command += ["--faults", str(FAULTS / faults)]
    if key is not None:
        command += ["--signing-key", str(key)]
    started = time.monotonic()
    run = subprocess.run(command, cwd=REPO, capture_output=True, text=True, timeout=TIMEOUT_S)
    shown = "droneshow " + " ".join(command[3:]).replace(str(REPO) + "/", "").replace(str(report.with_suffix(".jsonl")), "flight.jsonl").replace(str(report), "r.json").replace(str(key), "show.key")
    return run.returncode, time.monotonic() - started, shown


def row(name: str, code: int, wall_s: float, report: dict | None, clean_upload_s: float | None) -> list[str]:
    if report is None:
        return [name, f"exit {code}", "-", "-", "-", "-", "-", "-", "-", "-", f"{wall_s:.0f}"]
    rejected = sum(report.get("extra", {}).get("link_rejected", {}).values())
    ratio = f" ({report['upload_s'] / clean_upload_s:.2f}x)" if clean_upload_s else ""
    failures = report["failures"]
    no_rtk = report.get("rtk_not_fixed_s", {})
    lost = "; ".join(f"{who.rsplit('/', 1)[0].rsplit(':', 1)[1]}: ({', '.join(f'{v:.1f}' for v in xyz)})"
                     for who, xyz in report.get("last_known_m", {}).items())
    return [
        name,
        f"{report['landed']}/{report['drones']}",
        f"{report['upload_s']:.2f}{ratio}",
        f"{report['start_spread_ms']:.1f}",
        f"{100 * report['rtk_fixed_fraction']:.1f}",
        f"{sum(no_rtk.values()):.0f} / {max(no_rtk.values(), default=0):.1f}",
        str(report["alerts"]),
        str(rejected),
        lost[:60] or "-",
        "; ".join(failures)[:70] if failures else "-",
        f"{wall_s:.0f}",
    ]


async def station_killed(drones: int, tmp: Path, from_showdir: bool = True) -> dict[str, str]:
    """The demo flown by ``droneshow fly``, the station SIGKILLed with every drone in SHOW, then
    ``droneshow reattach`` and its ``abort``; returns the figures (times in s from the reattach's launch).

    Both stations are given the planned SHOWDIR, or with ``from_showdir=False`` the show YAML (re-planned by each)."""
    show = REPO / "config" / "shows" / "demo.yaml"
    showdir = tmp / "demo"
    subprocess.run([sys.executable, "-m", "gcs.cli", "plan-show", str(show), "-o", str(showdir), "--drones", str(drones)],
                   cwd=REPO, check=True, capture_output=True, timeout=TIMEOUT_S)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    fleet = tmp / "fleet.yaml"
    fleet.write_text(json.dumps({"bind": f"127.0.0.1:{port}", "expected_drones": drones, "discover_timeout_s": 60,
                                 "rtk_source": f"file:{CAPTURE}"}))  # JSON is YAML
    show_args = [str(showdir)] if from_showdir else [str(show), "--generate", str(drones)]

    async def start(*args: str, stdin=asyncio.subprocess.DEVNULL) -> asyncio.subprocess.Process:
        return await asyncio.create_subprocess_exec(sys.executable, "-m", "gcs.cli", *args, cwd=REPO, stdin=stdin,
                                                    stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.STDOUT)

    async def until(process: asyncio.subprocess.Process, found) -> str:
        async with asyncio.timeout(TIMEOUT_S):
            while line := (await process.stdout.readline()).decode(errors="replace"):
                if found(line):
                    return line
        raise RuntimeError("the process ended before the awaited line")

    sitl = await start("sitl", "--show", str(showdir), "--gcs", f"127.0.0.1:{port}", "--base-port", "0")
    fly = reattach = None
    try:
        await until(sitl, lambda line: "ready" in line)
        asyncio.create_task(sitl.communicate())  # keep draining
        fly = await start("fly", *show_args, "--fleet", str(fleet), "--no-ui", "--log", str(tmp / "fly.jsonl"))
        await until(fly, lambda line: (m := MONITOR_LINE.search(line)) is not None and m["stages"] == f"SHOW={drones}")
        fly.kill()
        await fly.wait()
        launched = time.monotonic()
        reattach = await start("reattach", *show_args, "--fleet", str(fleet), "--no-ui", "--log", str(tmp / "re.jsonl"),
                               stdin=asyncio.subprocess.PIPE)
        first = MONITOR_LINE.search(await until(reattach, MONITOR_LINE.search))
        monitoring_s = time.monotonic() - launched
        reattach.stdin.write(b"abort\n")
        await reattach.stdin.drain()
        aborted = time.monotonic()
        out, _ = await asyncio.wait_for(reattach.communicate(), TIMEOUT_S)
        landed = re.search(r"reattach: (\d+/\d+) landed", out.decode(errors="replace"))
        return {
            "monitoring again after (s)": f"{monitoring_s:.1f}",
            "first sample": f"show time {first['t']} s, {first['stages']}, max dev {first['dev']} m",
            "abort to all down (s)": f"{time.monotonic() - aborted:.1f}",
            "landed": landed.group(1) if landed else "?",
            "exit": str(reattach.returncode),
        }
    finally:
        for process in (fly, reattach):
            if process is not None and process.returncode is None:
                process.kill()
                await process.wait()
        sitl.send_signal(2)
        await asyncio.wait_for(sitl.wait(), 60)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--drones", type=int, default=100)
    parser.add_argument("--scenarios", nargs="+", choices=[*SCENARIOS, "station-killed"], default=[*SCENARIOS, "station-killed"])
    parser.add_argument("--reattach-from", choices=["showdir", "yaml"], default="showdir",
                        help="station-killed: give both stations the planned SHOWDIR, or the show YAML to re-plan")
    args = parser.parse_args()
    killed = None
    if "station-killed" in args.scenarios:
        with tempfile.TemporaryDirectory(prefix="droneshow-reattach-") as tmp:
            killed = asyncio.run(station_killed(args.drones, Path(tmp), args.reattach_from == "showdir"))
        print(f"# station-killed: {killed}", file=sys.stderr, flush=True)
        args.scenarios.remove("station-killed")
    rows, commands, clean_upload_s = [], [], None
    with tempfile.TemporaryDirectory(prefix="droneshow-reliability-") as tmp:
        key = Path(tmp) / "show.key"
        subprocess.run([sys.executable, "-m", "gcs.cli", "keygen", str(key)], cwd=REPO, check=True, capture_output=True)
        for name in args.scenarios:
            faults, signed, injected = SCENARIOS[name]
            report_path = Path(tmp) / f"{name}.json"
            code, wall_s, command = rehearse(args.drones, faults, key if signed else None, report_path)
            report = json.loads(report_path.read_text()) if report_path.is_file() else None
            if name == "clean" and report is not None:
                clean_upload_s = report["upload_s"]
            rows.append(row(name, code, wall_s, report, clean_upload_s if name != "clean" else None))
            commands.append((name, injected, command))
            print(f"# {name}: exit {code} in {wall_s:.0f} s", file=sys.stderr, flush=True)
    header = ["scenario", "landed", "upload s (vs clean)", "start spread ms", "RTK fixed %", "no RTK s (fleet / worst)", "alerts",
              "link rejects", "lost at (port: x, y, z m)", "failures", "wall s"]
    widths = [max(len(str(r[i])) for r in [header, *rows]) for i in range(len(header))]
    for r in [header, ["-" * w for w in widths], *rows]:
        print("  ".join(str(c).ljust(w) for c, w in zip(r, widths)))
    print()
    for name, injected, command in commands:
        print(f"{name}: {injected}\n    {command}")
    if killed is not None:
        print(f"\nstation-killed ({args.drones} drones, from the {args.reattach_from}): droneshow fly killed (SIGKILL) with all in SHOW, "
              "then droneshow reattach + abort")
        for key, value in killed.items():
            print(f"    {key}: {value}")


if __name__ == "__main__":
    main()
