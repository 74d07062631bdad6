"""What the liveness challenge costs a genuine drone: time from its first datagram to its fleet record.

    python -m benchmarks.admission --drones 100 [--faults config/faults/lossy-wifi.yaml] [--runs 3]

A real simulated fleet on 127.0.0.1 talks to a station link, unsigned and then signed (every drone
then answers the station's TIMESYNC challenge before it is admitted). Per drone, the time from the
first datagram the station received from its endpoint to the creation of its record (on a HEARTBEAT,
signed or not), and, signed, to its admission (the challenge's round trip); the same fleet seed each
time, so the difference is the challenge's cost. Prints median / p90 / max over drones (ms), the
time until every drone was known, and the link's counters.
"""

from __future__ import annotations

import argparse
import asyncio
import os
import time

import numpy as np

from fleet.mavlink.link import MavlinkLink
from sitl.faults import load_faults
from sitl.fleet import SimFleet

DISCOVERY_TIMEOUT_S = 60.0


async def measure(drones: int, signed: bool, faults: str | None) -> dict:
    key = os.urandom(32) if signed else None
    first_s: dict[tuple[str, int], float] = {}
    record_delay_s: list[float] = []
    admission_delay_s: list[float] = []
    async with MavlinkLink(bind=("127.0.0.1", 0), signing=key) as link:
        receive = link._on_datagram

        def timed(data: bytes, endpoint: tuple[str, int]) -> None:  # instruments the link's datagram handler
            first_s.setdefault(endpoint, time.monotonic())
            known, admitted = len(link.fleet), set(link._admission.admitted)
            receive(data, endpoint)
            now = time.monotonic()
            if len(link.fleet) > known:
                record_delay_s.extend(now - first_s[(d.host, d.port)] for d in list(link.fleet)[known:])
            if len(link._admission.admitted) > len(admitted):
                admission_delay_s.extend(now - first_s[(d.host, d.port)] for d in link._admission.admitted - admitted)

        link._on_datagram = timed
        plan = load_faults(faults) if faults else None
        started_s = time.monotonic()
        async with SimFleet(drones, gcs=link.local_address, faults=plan, signing_key=key, record=False):
            known = await link.wait_for_drones(drones, DISCOVERY_TIMEOUT_S)
            all_known_s = time.monotonic() - started_s
            rejected = dict(link.rejected)
    return {"known": len(known), "record": _spread_ms(record_delay_s), "admission": _spread_ms(admission_delay_s),
            "all_known_s": all_known_s, "rejected": rejected}


def _spread_ms(delays_s: list[float]) -> str:
    if not delays_s:
        return "-"
    ms = 1000 * np.asarray(delays_s)
    return f"{np.median(ms):.1f} / {np.percentile(ms, 90):.1f} / {ms.max():.1f}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--drones", type=int, default=100)
    parser.add_argument("--faults", help="fault YAML for every drone (e.g. config/faults/lossy-wifi.yaml)")
    parser.add_argument("--runs", type=int, default=1)
    args = parser.parse_args()
    print("link      run  known  first frame -> record, ms  -> admitted, ms  all known s  counters  (median / p90 / max)")
    for run in range(args.runs):
        for signed in (False, True):
            row = asyncio.run(measure(args.drones, signed, args.faults))
            print(f"{'signed' if signed else 'unsigned':9} {run:3}  {row['known']:5}  {row['record']:>24}  {row['admission']:>14}"
                  f"  {row['all_known_s']:11.2f}  {row['rejected']}")


if __name__ == "__main__":
    main()
