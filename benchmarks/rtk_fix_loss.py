"""How many simulated drones lose RTK fixed on a faulty link, for the receiver's DGNSS timeout and the
forwarder's GPS_RTCM_DATA copies: a real fleet on 127.0.0.1, the bundled capture replayed as in a rehearsal.

    python -m benchmarks.rtk_fix_loss --drones 100 --seconds 60 --faults config/faults/lossy-wifi.yaml

Prints one row per (timeout, copies): drones that lost RTK fixed, the outages counted by the receivers,
the longest gap between valid frames (median / p99 / max over drones) and the station's longest send gap.
"""

from __future__ import annotations

import argparse
import asyncio
import time

import numpy as np

from fleet.mavlink.link import MavlinkLink
from gcs.cli.rehearse import BUNDLED_CAPTURE, CAPTURE_PERIOD_S
from gcs.rtk import RtkForwarder, file_source
from sitl.faults import load_faults
from sitl.fleet import SimFleet
from sitl.gnss import FixType, GnssConfig

WARMUP_S = 6.0  # for every drone to reach RTK fixed before counting


async def measure(drones: int, faults: str | None, seconds: float, silence_s: float, copies: int) -> dict:
    async with MavlinkLink(bind=("127.0.0.1", 0)) as link:
        plan = load_faults(faults) if faults else None
        async with SimFleet(drones, gcs=link.local_address, faults=plan, gnss=GnssConfig(silence_s=silence_s)) as sim:
            async with asyncio.timeout(30.0):
                while len(link.fleet) < drones:
                    await asyncio.sleep(0.2)
            forwarder = RtkForwarder(link, file_source(BUNDLED_CAPTURE, period_s=CAPTURE_PERIOD_S), copies=copies)
            task = asyncio.create_task(forwarder.run())
            try:
                await asyncio.sleep(WARMUP_S)
                for vehicle in sim.vehicles:
                    vehicle.gnss.longest_gap_s, vehicle.gnss.outages = 0.0, 0
                lost: set[int] = set()
                end_s = time.monotonic() + seconds
                while time.monotonic() < end_s:
                    lost |= {i for i, v in enumerate(sim.vehicles) if v.fix_type != FixType.RTK_FIXED}
                    await asyncio.sleep(0.1)  # a sampling period
            finally:
                task.cancel()
            gaps = np.array([v.gnss.longest_gap_s for v in sim.vehicles])
            return {
                "lost": len(lost), "outages": sum(v.gnss.outages for v in sim.vehicles),
                "gap": (np.median(gaps), np.percentile(gaps, 99), gaps.max()), "send_gap": forwarder.stats.longest_gap_s,
            }  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--drones", type=int, default=100)
    parser.add_argument("--seconds", type=float, default=60.0)
    parser.add_argument("--faults", help="fault plan YAML (e.g. config/faults/lossy-wifi.yaml)")
    parser.add_argument("--cases", default="3:1,5:1,5:2", help="TIMEOUT_S:COPIES pairs, comma-separated")
    args = parser.parse_args()
    print(f"{args.drones} drones, {args.faults or 'no faults'}, {args.seconds:.0f} s, capture every {CAPTURE_PERIOD_S} s")
    print(f"{'timeout s':>9} {'copies':>6} {'lost fix':>8} {'outages':>7} {'gap med/p99/max s':>18} {'send gap s':>10}")
    for case in args.cases.split(","):
        silence_s, copies = float(case.split(":")[0]), int(case.split(":")[1])
        row = asyncio.run(measure(args.drones, args.faults, args.seconds, silence_s, copies))
        gap = "/".join(f"{g:.2f}" for g in row["gap"])
        print(f"{silence_s:>9.1f} {copies:>6} {row['lost']:>8} {row['outages']:>7} {gap:>18} {row['send_gap']:>10.2f}")


if __name__ == "__main__":
    main()
