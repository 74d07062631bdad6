"""Benchmark: N simulated drones (one process, or --shards), telemetry at 5 Hz, received by pymavlink elsewhere.

    python benchmarks/sitl.py [--drones 500] [--rate-hz 5] [--seconds 20] [--streams A,B,...] [--shards 1]

A receiver process parses every datagram with pymavlink and counts messages per drone and
type; the fleet process(es) measure their event-loop lag (how late each physics tick runs)
and CPU. The table shows achieved against requested rates (target: within 5 %) and the
loop lag (target: p99 under 20 ms).
"""

from __future__ import annotations

import argparse
import asyncio
import multiprocessing as mp
import os
import socket
import sys
import time
from collections import Counter
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from fleet.mavlink.codec import make_mavlink, mavlink2  # noqa: E402
from sitl.fleet import SimFleet  # noqa: E402
from sitl.shards import shard_slice  # noqa: E402
from fleet.drone.streams import DEFAULT_RATES_HZ  # noqa: E402

WARMUP_S = 3.0
FAST_STREAMS = ("GLOBAL_POSITION_INT", "LOCAL_POSITION_NED", "GPS_RAW_INT", "SYS_STATUS")
ALL_STREAMS = FAST_STREAMS + ("HEARTBEAT", "BATTERY_STATUS", "SYSTEM_TIME")


def receive(sock: socket.socket, start_at: float, stop_at: float, results) -> None:
    """Count messages by (type, sysid) that arrive between ``start_at`` and ``stop_at`` (time.time())."""
    mav = make_mavlink(255, 190)
    counts: Counter = Counter()
    bad = datagrams = 0
    sock.settimeout(0.5)
    cpu0 = time.process_time()
    while time.time() < stop_at:
        try:
            data = sock.recv(65536)
        except TimeoutError:
            continue
        if time.time() < start_at:
            continue
        datagrams += 1
        for message in mav.parse_buffer(data) or []:
            if isinstance(message, mavlink2.MAVLink_bad_data):
                bad += 1
            else:
                counts[(message.get_type(), message.get_srcSystem())] += 1
    results.put((dict(counts), bad, datagrams, (time.process_time() - cpu0) / (stop_at - start_at)))


async def run_fleet(drones: slice, rates_hz: dict[str, float], gcs: tuple[str, int], seconds: float) -> dict:
    rates = {getattr(mavlink2, f"MAVLINK_MSG_ID_{name}"): rate for name, rate in rates_hz.items()}
    n = drones.stop - drones.start
    async with SimFleet(n, gcs=gcs, stream_rates_hz=rates, record=False, first_drone=drones.start) as fleet:
        await asyncio.sleep(WARMUP_S)
        fleet.lag_samples_s.clear()
        cpu0, wall0 = time.process_time(), time.monotonic()
        await asyncio.sleep(seconds)
        cpu = (time.process_time() - cpu0) / (time.monotonic() - wall0)
        lags = np.array(fleet.lag_samples_s) * 1000
        sent = sum(v.codec.mav.total_packets_sent for v in fleet.vehicles)
    return {"cpu": cpu, "lag_ms": lags, "sent": sent}


def run_shard(drones: slice, rates_hz: dict[str, float], gcs: tuple[str, int], seconds: float, results) -> None:
    results.put(asyncio.run(run_fleet(drones, rates_hz, gcs, seconds)))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--drones", type=int, default=500)
    parser.add_argument("--rate-hz", type=float, default=5.0)
    parser.add_argument("--seconds", type=float, default=20.0)
    parser.add_argument("--streams", default=",".join(FAST_STREAMS), help="streams at --rate-hz (others at their defaults)")
    parser.add_argument("--shards", type=int, default=1, help="fleet processes, as `droneshow sitl --shards` runs them")
    args = parser.parse_args()
    fast = tuple(args.streams.split(","))
    requested = {name: DEFAULT_RATES_HZ[getattr(mavlink2, f"MAVLINK_MSG_ID_{name}")] for name in ALL_STREAMS}
    requested.update({name: args.rate_hz for name in fast})

    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 8 << 20)
    sock.bind(("127.0.0.1", 0))
    gcs = sock.getsockname()
    start_at = time.time() + WARMUP_S + 1.0  # the fleet needs about a second to bind its sockets
    stop_at = start_at + args.seconds - 1.0
    results: mp.Queue = mp.Queue()
    receiver = mp.Process(target=receive, args=(sock, start_at, stop_at, results))
    receiver.start()
    fleet_results: mp.Queue = mp.Queue()
    shards = [
        mp.Process(target=run_shard, args=(shard_slice(args.drones, i, args.shards), requested, gcs, args.seconds, fleet_results))
        for i in range(args.shards)
    ]
    for shard in shards:
        shard.start()
    per_shard = [fleet_results.get(timeout=args.seconds + 60) for _ in shards]
    for shard in shards:
        shard.join(timeout=10)
    fleet = {
        "cpu": sum(r["cpu"] for r in per_shard),
        "lag_ms": np.concatenate([r["lag_ms"] for r in per_shard]),
        "sent": sum(r["sent"] for r in per_shard),
    }
    counts, bad, datagrams, receiver_cpu = results.get(timeout=30)
    receiver.join(timeout=10)
    window = stop_at - start_at

    print(f"sitl benchmark: {args.drones} drones, {','.join(fast)} at {args.rate_hz:g} Hz, {window:.0f} s window, "
          f"{os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.1f} at the end")  # fmt: skip
    print(f"{'stream':22} {'requested Hz':>12} {'achieved Hz (mean)':>19} {'min drone':>10} {'ratio':>7}")
    worst = 0.0
    for name, rate in requested.items():
        per_drone = np.array([counts.get((name, k % 250 + 1), 0) for k in range(min(args.drones, 250))], dtype=float)
        per_drone /= window * np.array([len(range(k, args.drones, 250)) for k in range(min(args.drones, 250))])
        ratio = per_drone.mean() / rate
        worst = max(worst, abs(ratio - 1.0))
        print(f"{name:22} {rate:12.2f} {per_drone.mean():19.3f} {per_drone.min():10.2f} {ratio:7.3f}")
    lag = fleet["lag_ms"]
    print(f"{'loop lag ms':22} p50 {np.percentile(lag, 50):6.2f}  p99 {np.percentile(lag, 99):6.2f}  max {lag.max():6.2f}"
          f"  (target p99 < 20)")  # fmt: skip
    steps_hz = len(lag) / args.shards / args.seconds
    print(f"{'physics steps/s':22} {steps_hz:.1f} per process (25 = real time; a slower fleet skips steps, its physics still keeps real time)")
    print(f"{'CPU (cores)':22} fleet {fleet['cpu']:.2f} in {args.shards} process(es)  receiver {receiver_cpu:.2f}")
    print(f"{'datagrams':22} received {datagrams} in window, bad {bad}, sent by fleet in total {fleet['sent']}")
    verdict = "PASS" if worst <= 0.05 and np.percentile(lag, 99) < 20 else "FAIL"
    print(f"worst rate deviation {worst * 100:.1f} % (target 5 %): {verdict}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
