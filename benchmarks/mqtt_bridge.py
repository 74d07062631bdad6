"""Benchmark: the MQTT bridge publishing a large fleet to a real MQTT broker, and a subscriber keeping up.

    python benchmarks/mqtt_bridge.py [--seconds 10]

Per fleet size, the bridge publishes every drone's retained state once per second (its default
rate limit) to a password-protected broker on loopback while a subscriber counts what
arrives. The table shows the achieved per-drone state rate against the 1 Hz asked for, the
bridge's CPU time per second, and the time from a signed command's publication to the abort
callable running, measured in the same run. A second table covers several stations
(``gcs/stations.py``): the time one start agreement round takes for K stations proposing at once,
and the time from one station's :meth:`~gcs.mqtt.MqttBridge.send_command` abort to another
station's abort callable while every station's bridge publishes 100 drones. The broker is the one
``gcs.broker.local_broker`` picks (mosquitto, else amqtt; ``DRONESHOW_BROKER=mosquitto`` insists),
named above the tables.
"""

from __future__ import annotations

import argparse
import asyncio
import statistics
import sys
import tempfile
import time
from pathlib import Path

import aiomqtt

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from fleet.state import DroneId, FleetState  # noqa: E402
from gcs.broker import local_broker  # noqa: E402
from gcs.station_view import OperatorActions, StationView  # noqa: E402
from gcs.mqtt import BrokerConfig, MqttBridge, sign_command  # noqa: E402
from gcs.stations import BrokerStartAgreement, SlotRange, StationsConfig  # noqa: E402

KEY = bytes(range(32))
USERS = {"station": "s", "operator": "o"}
SIZES = (100, 500, 1000)
STATION_COUNTS = (2, 4, 8)
STATION_DRONES = 100


async def measure(port: int, n: int, seconds: float) -> tuple[float, float, float]:
    fleet = FleetState()
    for k in range(n):
        s = fleet.record(DroneId("127.0.0.1", 20000 + k, k % 250 + 1))
        s.lat_deg, s.lon_deg, s.alt_m, s.fix_type, s.battery_pct = 47.39, 8.54, 500.0, 6, 90.0
    fired = asyncio.Event()
    view = StationView(fleet, phase=lambda: "show", name=f"bench{n}")
    bridge = MqttBridge(view, OperatorActions(fired.set, lambda: None, lambda: None),
                        BrokerConfig("127.0.0.1", port, "station", USERS["station"]), KEY, state_period_s=1.0)
    stop = asyncio.Event()
    received = 0
    async with aiomqtt.Client("127.0.0.1", port, username="operator", password=USERS["operator"],
                              max_queued_incoming_messages=0) as client:
        await client.subscribe(f"droneshow/bench{n}/drones/+/state")
        cpu0 = time.process_time()
        task = asyncio.create_task(bridge.run(stop))
        await asyncio.wait_for(bridge.connected.wait(), 10)

        async def count() -> None:
            nonlocal received
            async for _ in client.messages:
                received += 1

        counter = asyncio.create_task(count())
        window_start_s, published_before = time.perf_counter(), received
        await asyncio.sleep(seconds)  # the measurement window itself
        window_s = time.perf_counter() - window_start_s
        rate_hz = (received - published_before) / n / window_s
        latencies = []
        for _ in range(5):
            fired.clear()
            t0 = time.perf_counter()
            await client.publish(f"droneshow/bench{n}/cmd", sign_command(KEY, f"bench{n}", "abort"), qos=1)
            await asyncio.wait_for(fired.wait(), 10)
            latencies.append((time.perf_counter() - t0) * 1e3)
        cpu_per_s = (time.process_time() - cpu0) / (time.perf_counter() - window_start_s)
        stop.set()
        t0 = time.perf_counter()
        await asyncio.wait_for(task, 30)
        print(f"{n}: bridge stopped in {time.perf_counter() - t0:.2f} s, {dict(bridge.counters)}", file=sys.stderr)
        counter.cancel()
    return rate_hz, cpu_per_s, statistics.median(latencies)


def _fleet(n: int, base_port: int) -> FleetState:
    fleet = FleetState()
    for k in range(n):
        s = fleet.record(DroneId("127.0.0.1", base_port + k, k % 250 + 1))
        s.lat_deg, s.lon_deg, s.alt_m, s.fix_type, s.battery_pct = 47.39, 8.54, 500.0, 6, 90.0
    return fleet


async def measure_stations(port: int, k: int, rounds: int = 5) -> tuple[float, float]:
    """Median ms of one agreement round of ``k`` stations, and of a station-to-station abort."""
    names = tuple(f"S{i}" for i in range(k))
    stations = StationsConfig(names, agree_timeout_s=30.0)
    broker = BrokerConfig("127.0.0.1", port, "station", USERS["station"])
    agreements = [BrokerStartAgreement(broker, KEY, f"stations{k}", k * STATION_DRONES, name, stations,
                                       SlotRange(i * STATION_DRONES, STATION_DRONES), "digest", countdown_s=5.0)
                  for i, name in enumerate(names)]
    round_ms = []
    for r in range(rounds):
        t0 = time.perf_counter()
        agreed = await asyncio.gather(*(a(1_400_000_000.0 + 100 * r + i) for i, a in enumerate(agreements)))
        round_ms.append((time.perf_counter() - t0) * 1e3)
        assert len(set(agreed)) == 1
    for agreement in agreements:
        await agreement.withdraw()
    fired = [asyncio.Event() for _ in names]
    bridges = [MqttBridge(StationView(_fleet(STATION_DRONES, 20000 + 1000 * i), phase=lambda: "show", name=f"stations{k}"),
                          OperatorActions(fired[i].set, lambda: None, lambda: None), broker, KEY)
               for i in range(k)]
    stop = asyncio.Event()
    tasks = [asyncio.create_task(b.run(stop)) for b in bridges]
    await asyncio.wait_for(asyncio.gather(*(b.connected.wait() for b in bridges)), 10)
    abort_ms = []
    for _ in range(rounds):
        for event in fired:
            event.clear()
        t0 = time.perf_counter()
        bridges[0].send_command("abort")
        await asyncio.wait_for(asyncio.gather(*(event.wait() for event in fired[1:])), 10)
        abort_ms.append((time.perf_counter() - t0) * 1e3)
    stop.set()
    await asyncio.wait_for(asyncio.gather(*tasks), 30)
    return statistics.median(round_ms), statistics.median(abort_ms)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=10.0)
    parser.add_argument("--drones", type=int, nargs="+", default=SIZES)
    parser.add_argument("--stations", type=int, nargs="+", default=STATION_COUNTS)
    args = parser.parse_args()
    rows, station_rows = [], []
    with tempfile.TemporaryDirectory() as tmp:
        broker = local_broker(Path(tmp), USERS)
        broker.start()
        try:
            for n in args.drones:
                rows.append((n, *asyncio.run(measure(broker.port, n, args.seconds))))
            for k in args.stations:
                station_rows.append((k, *asyncio.run(measure_stations(broker.port, k))))
        finally:
            broker.stop()
    print(f"broker: {type(broker).describe()}")
    print(f"{'drones':>6} | {'state rate Hz/drone':>19} | {'vs 1 Hz asked':>13} | {'CPU (this process)':>18} | {'command -> abort ms':>19}")
    print("-" * 88)
    for n, rate, cpu, latency in rows:
        print(f"{n:>6} | {rate:>19.2f} | {rate / 1.0:>12.0%} | {100 * cpu:>17.0f}% | {latency:>19.1f}")
    print()
    print(f"{'stations':>8} | {'agreement round ms':>18} | {'abort station 1 -> all others ms':>32}")
    print("-" * 66)
    for k, round_ms, abort_ms in station_rows:
        print(f"{k:>8} | {round_ms:>18.1f} | {abort_ms:>32.1f}")


if __name__ == "__main__":
    main()
