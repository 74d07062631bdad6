"""Benchmark: the operator dashboard and the flight log at fleet sizes up to 2000 drones.

    python benchmarks/dashboard.py [--frames 40]

Per fleet size: the time to build and render one dashboard frame into a 160-column terminal
(the Live view refreshes at 4 Hz, so the CPU share is 4 × that), against the obvious baseline
of a rich Table with one row per drone rendered in the same run; and the time to write one
telemetry snapshot of every drone into the JSONL flight log. Target: a 500-drone frame well
under 50 ms (under 20 % of a core at 4 Hz).
"""

from __future__ import annotations

import argparse
import io
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from rich.console import Console
from rich.table import Table

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from fleet.stage import ShowStage  # noqa: E402
from fleet.state import DroneId, FleetState  # noqa: E402
from gcs.dashboard import Dashboard, stage_name  # noqa: E402
from gcs.station_view import StationView  # noqa: E402
from gcs.flightlog import FlightLog, drone_record  # noqa: E402

SIZES = (100, 500, 1000, 2000)


def make_fleet(n: int, now_s: float, seed: int = 0) -> FleetState:
    """A fleet mid-show: mostly SHOW, a few without RTK, a few low on battery, one silent."""
    rng = np.random.default_rng(seed)
    fleet = FleetState()
    for k in range(n):
        s = fleet.record(DroneId("127.0.0.1", 20000 + k, k % 250 + 1))
        s.last_seen_s = now_s - (10.0 if k == 7 else rng.uniform(0, 0.5))
        s.stage = int(rng.choice([ShowStage.SHOW] * 8 + [ShowStage.TAKEOFF, ShowStage.LANDING]))
        s.fix_type = 3 if rng.random() < 0.03 else 6
        s.battery_pct = float(rng.uniform(15, 95))
        s.lat_deg, s.lon_deg, s.alt_m = 47.39 + rng.normal() * 1e-4, 8.54 + rng.normal() * 1e-4, 500.0
        s.armed = True
    return fleet


def table_baseline(view: StationView) -> Table:
    table = Table("drone", "stage", "RTK", "battery", "link age")
    now = view.now_s()
    for s in view.fleet.values():
        table.add_row(str(s.drone_id), stage_name(s.stage), str(s.fix_type), f"{s.battery_pct:.0f}", f"{now - s.last_seen_s:.1f}")
    return table


def time_ms(render, console: Console, frames: int) -> list[float]:
    out = []
    for _ in range(frames):
        t0 = time.perf_counter()
        console.print(render())
        out.append((time.perf_counter() - t0) * 1e3)
        console.file.seek(0)
        console.file.truncate()
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=40)
    args = parser.parse_args()
    console = Console(file=io.StringIO(), width=160, force_terminal=True, color_system="truecolor")
    rows = []
    for n in SIZES:
        now = time.monotonic()
        view = StationView(make_fleet(n, now), phase=lambda: "show", start_gps_s=lambda: 1.4e9, gps_now_s=lambda: 1.4e9 + 42.0)
        view.emit("alert", "drone 127.0.0.1:20007/8 slot 7: link lost at show time 42.0 s")
        dashboard = Dashboard(view, columns=70)
        ours = time_ms(dashboard.render, console, args.frames)
        baseline = time_ms(lambda v=view: table_baseline(v), console, max(3, args.frames // 8))
        with tempfile.TemporaryDirectory() as tmp, FlightLog(Path(tmp) / "bench.jsonl", gps_now_s=lambda: 1.4e9) as log:
            t0 = time.perf_counter()
            for _ in range(args.frames):
                log.write("telemetry", drones=[drone_record(s, now) for s in view.fleet.values()])
            log_ms = (time.perf_counter() - t0) * 1e3 / args.frames
            line_kb = log.path.stat().st_size / args.frames / 1e3
        rows.append((n, statistics.median(ours), np.percentile(ours, 95), statistics.median(baseline), log_ms, line_kb))
    print(f"{'drones':>6} | {'frame ms (median)':>17} | {'p95 ms':>7} | {'CPU @4 Hz':>9} | {'table baseline ms':>17} | "
          f"{'speed-up':>8} | {'log snapshot ms':>15} | {'snapshot kB':>11}")
    print("-" * 112)
    for n, med, p95, base, log_ms, kb in rows:
        print(f"{n:>6} | {med:>17.1f} | {p95:>7.1f} | {4 * med / 10:>8.1f}% | {base:>17.1f} | {base / med:>7.1f}x | "
              f"{log_ms:>15.2f} | {kb:>11.1f}")


if __name__ == "__main__":
    main()
