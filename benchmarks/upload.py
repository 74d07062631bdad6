"""Show-file upload throughput to 100 simulated drones: ours against stop-and-wait MAVFTP.

    python -m benchmarks.upload [--drones 100] [--seconds 90] [--latency-ms 0 5]   (from the repository root)

Starts ``droneshow sitl`` as a subprocess (the drones on the other core), once per one-way link
latency (the simulator's ``link.latency_s`` fault: 0 is bare loopback, 5 ms is a good Wi-Fi
link), encodes one show file
per drone (a smooth 3D path of ``--seconds`` fitted by ``fleet.showfile``), and uploads them all
with CRC32 readback three ways in the same run:

- stop-and-wait: one write in flight, one drone at a time (what Skybrush's server does);
- stop-and-wait per drone, drones overlapped (64 at a time);
- ours: 8 writes in flight per drone, 64 drones at a time (the defaults of ``gcs.upload``).

Prints a table of files/s, the ratio to stop-and-wait, and the CPU each side used during the upload
(station: this process; simulator: the ``sitl`` process tree), in % of one core: a side near 100 %
is what limits the throughput. ``--faults FILE`` adds a run over that fault file's link (e.g.
config/faults/lossy-wifi.yaml).
"""

from __future__ import annotations

import argparse
import asyncio
import os
import signal
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from fleet import showfile
from fleet.mavlink.link import MavlinkLink
from gcs.upload import UploadPolicy, upload_fleet

ORIGIN = (47.397742, 8.545594, 488.0)


def show_files(n: int, seconds: float, dt: float = 0.04) -> list[bytes]:
    """One realistic show file per drone: a smooth Lissajous path with colour changes."""
    t = np.arange(0.0, seconds, dt)
    files = []
    for slot in range(n):
        phase = 2 * np.pi * slot / n
        positions = np.column_stack([
            3.0 * slot % 30 + 8 * np.sin(0.21 * t + phase),
            3.0 * (slot // 10) + 6 * np.sin(0.17 * t + 2 * phase),
            10 + 4 * np.sin(0.13 * t + phase),
        ])  # fmt: skip
        colors = (127 + 127 * np.sin(np.column_stack([0.3 * t, 0.5 * t, 0.7 * t]) + phase)).astype(np.uint8)
        files.append(showfile.encode(showfile.fit_show(positions, colors, dt, slot, 1, ORIGIN, 0.0)))
    return files


async def start_sitl(n: int, gcs: tuple[str, int], faults: Path) -> asyncio.subprocess.Process:
    sitl = await asyncio.create_subprocess_exec(
        sys.executable, "-m", "gcs.cli", "sitl", "--drones", str(n), "--gcs", f"{gcs[0]}:{gcs[1]}", "--base-port", "0",
        "--faults", str(faults), stdout=asyncio.subprocess.PIPE, stdin=asyncio.subprocess.DEVNULL, start_new_session=True,
    )  # fmt: skip
    async with asyncio.timeout(60):
        while b"ready" not in (line := await sitl.stdout.readline()):
            if not line:
                raise RuntimeError("the simulator exited before it was ready")
    return sitl


def cpu_s(pid: int) -> float:
    """User + system CPU seconds of process ``pid`` and its waited-for children (Linux /proc)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return sum(int(x) for x in fields[11:15]) / os.sysconf("SC_CLK_TCK")


async def main(n: int, seconds: float, latencies_ms: list[float], faults: Path | None) -> None:
    files = show_files(n, seconds)
    print(f"{n} show files of {np.mean([len(f) for f in files]):.0f} bytes on average ({seconds:.0f} s of show each)")
    for latency_ms in latencies_ms:
        await measure(n, files, f"fleet:\n  link:\n    latency_s: {latency_ms / 1000}\n", f"{latency_ms:g} ms one-way latency")
    if faults is not None:
        await measure(n, files, faults.read_text(), faults.name)


async def measure(n: int, files: list[bytes], faults_yaml: str, label: str) -> None:
    configurations = [
        ("stop-and-wait, one drone at a time", UploadPolicy(concurrency=1, window=1)),
        ("stop-and-wait per drone, 64 drones overlapped", UploadPolicy(concurrency=64, window=1)),
        ("ours: 8 writes in flight, 16 drones overlapped", UploadPolicy(concurrency=16)),
        ("ours: 8 writes in flight, 64 drones overlapped", UploadPolicy()),
    ]
    rows = []
    faults = Path(tempfile.mkstemp(suffix=".yaml")[1])
    faults.write_text(faults_yaml)
    async with MavlinkLink(bind=("127.0.0.1", 0)) as link:
        sitl = await start_sitl(n, link.local_address, faults)
        try:
            drones = await link.wait_for_drones(n, timeout_s=30)
            assert len(drones) == n, f"only {len(drones)} of {n} drones heard"
            by_drone = dict(zip(sorted(drones, key=lambda d: d.port), files))
            for name, policy in configurations:
                started, station_cpu, sitl_cpu = time.perf_counter(), time.process_time(), cpu_s(sitl.pid)
                result = await upload_fleet(link, by_drone, policy)
                elapsed = time.perf_counter() - started
                cpu = (time.process_time() - station_cpu, cpu_s(sitl.pid) - sitl_cpu)
                rows.append((name, elapsed, len(result.verified), cpu))
                for drone, reason in list(result.failures.items())[:3]:
                    print(f"  {name}: {drone}: {reason}")
        finally:
            os.killpg(sitl.pid, signal.SIGINT)
            await asyncio.wait_for(sitl.wait(), 30)
            faults.unlink()
    baseline = n / rows[0][1]
    print(f"\n{f'upload to {n} drones, {label}':50s} {'time s':>8s} {'files/s':>9s} {'vs stop-and-wait':>17s} "
          f"{'verified':>9s} {'station CPU':>12s} {'sitl CPU':>9s}")  # fmt: skip
    for name, elapsed, verified, (station_cpu, sitl_cpu) in rows:
        print(f"{name:50s} {elapsed:8.2f} {n / elapsed:9.1f} {n / elapsed / baseline:16.1f}x {verified:5d}/{n} "
              f"{100 * station_cpu / elapsed:11.0f}% {100 * sitl_cpu / elapsed:8.0f}%")  # fmt: skip


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--drones", type=int, default=100)
    parser.add_argument("--seconds", type=float, default=90.0, help="show length per file (sets the file size)")
    parser.add_argument("--latency-ms", type=float, nargs="+", default=[0.0, 5.0], help="one-way link latencies to run")
    parser.add_argument("--faults", type=Path, help="also run over this fault file's link (config/faults/*.yaml)")
    args = parser.parse_args()
    asyncio.run(main(args.drones, args.seconds, args.latency_ms, args.faults))
