"""A drone that falls silent in the show (here in its countdown, armed) on a bad link (bad-wifi.yaml's,
from the countdown on): shown as LOST
(monitor line, dashboard, flight log, MQTT bridge) within a few seconds, not in its last stage; the
pause and continue after it go to it once, not retried; and the station does not wait for it once
the others have landed."""

from __future__ import annotations

import asyncio
import contextlib
import json
import time

import aiomqtt
import pytest
from rich.console import Console

from fleet.mavlink.commands import MavCmd
from fleet.stage import ShowStage
from gcs.dashboard import Dashboard
from gcs.station_view import OperatorActions, StationView
from gcs.flightlog import FlightLog, FlightRecorder, read_flight_log
from gcs.mqtt import BrokerConfig, MqttBridge, drone_topic_id, topic_root
from gcs.show_pause import PAUSE_EXTRA_COPIES
from reliability_kit import RUN_TIMEOUT_S, bad_wifi_from_now, commands_reaching, die_in, station, workflow

from ux_helpers import local_broker

N = 20
USERS = {"station": "station-pw", "operator": "operator-pw"}
KEY = bytes(range(32))
LOST_WITHIN_S = 5.0
"""A silent drone is shown as LOST this soon ("a few seconds")."""
NOT_WAITED_S = 10.0
"""The station is done this soon after the last healthy drone landed (its landing timeout is 60 s)."""


async def acknowledged_by(link, drones: set, command: int, timeout_s: float) -> None:
    """Wait until the station has heard each of ``drones`` acknowledge ``command`` (its exchange is then done with them)."""
    with link.subscribe({"COMMAND_ACK"}) as acks:
        async with asyncio.timeout(timeout_s):
            while drones:
                drone, ack = await acks.queue.get()
                if ack.command == command:
                    drones.discard(drone)


async def until(predicate, timeout_s: float) -> None:
    async with asyncio.timeout(timeout_s):
        while not predicate():
            await asyncio.sleep(0.05)  # polling the station's record, bounded by the timeout


@pytest.mark.xdist_group("processes")
async def test_a_silent_drone_is_shown_lost_is_not_retried_and_not_waited_for(tmp_path):
    broker = local_broker(tmp_path, USERS)
    broker.start()
    try:
        async with station(N) as (link, sim, assets):
            operator: asyncio.Queue[str] = asyncio.Queue()
            flow = workflow(link, assets, N, operator)  # the default landing timeout: 60 s after the planned end
            view = StationView(link.fleet, phase=lambda: flow.phase, start_gps_s=lambda: flow.result.start_gps_s,
                               deviation_m=flow.deviation_m, name=assets.name)
            stop = asyncio.Event()
            log_path = tmp_path / "flight.jsonl"
            bridge = MqttBridge(view, OperatorActions.to_queue(asyncio.Queue()),
                                BrokerConfig(port=broker.port, username="station", password=USERS["station"]), KEY)
            with FlightLog(log_path, gps_now_s=view.fleet_gps_now_s, start_gps_s=view.start_gps_s) as flight_log:
                side = [asyncio.create_task(FlightRecorder(view, flight_log).run(stop)),
                        asyncio.create_task(bridge.run(stop))]
                show = asyncio.create_task(flow.run())
                try:
                    await until(lambda: flow.phase == "show", RUN_TIMEOUT_S)
                    bad_wifi_from_now(sim)  # set up on a clean link (fast), flown on a bad one
                    flying = {d.port: d for d in flow.result.flying}
                    ours = [k for k, (_, port) in enumerate(sim.endpoints) if port in flying]
                    k_dead, dead = ours[0], flying[sim.endpoints[ours[0]][1]]
                    await until(lambda: all(link.fleet[d].armed for d in flying.values()), 10.0)  # as the station hears it
                    others = [sim.vehicles[k] for k in ours[1:]]
                    to_dead = commands_reaching(sim.vehicles[k_dead], MavCmd.DO_PAUSE_CONTINUE)
                    die_in(sim, k_dead, 0.0)
                    died_s = time.monotonic()
                    await until(lambda: "LOST=1" in flow.last_sample.line(), LOST_WITHIN_S + 5.0)
                    lost_after_s = time.monotonic() - died_s
                    last_heard_stage = link.fleet[dead].stage  # it died before taking off or while, as the start fell
                    console = Console(record=True, width=160)
                    console.print(Dashboard(view).render())
                    screen = console.export_text()
                    assert "LOST 1" in screen and f"{dead} (LOST, silent for" in screen, screen

                    # every other drone flying (the simulator's truth: the station hears stages late on this link)
                    await sim.wait_until(lambda _: all(v.armed and v.stage in (ShowStage.TAKEOFF, ShowStage.SHOW)
                                                       for v in others), RUN_TIMEOUT_S)
                    operator.put_nowait("hold")  # served at the workflow's next tick, once the acks are subscribed to
                    await acknowledged_by(link, set(flying.values()) - {dead}, MavCmd.DO_PAUSE_CONTINUE, 15.0)
                    await sim.wait_until(lambda s: all(v.stage == ShowStage.HOLD for v in others), 15.0)
                    operator.put_nowait("continue")
                    await sim.wait_until(lambda s: all(v.stage != ShowStage.HOLD for v in others), 15.0)
                    await sim.wait_until(lambda s: all(v.stage == ShowStage.LANDED and not v.armed for v in others),
                                         RUN_TIMEOUT_S)
                    landed_s = time.monotonic()
                    result = await asyncio.wait_for(show, NOT_WAITED_S)
                    waited_s = time.monotonic() - landed_s
                finally:
                    stop.set()
                    show.cancel()
                    with contextlib.suppress(asyncio.CancelledError):
                        await show
                    await asyncio.wait_for(asyncio.gather(*side), 15.0)
        async with aiomqtt.Client("127.0.0.1", broker.port, username="operator", password=USERS["operator"],
                                  timeout=5.0) as client:
            await client.subscribe(f"{topic_root(assets.name)}/drones/{drone_topic_id(dead)}/state")
            async with asyncio.timeout(10.0):
                retained = json.loads((await anext(client.messages)).payload)
    finally:
        broker.stop()
    assert lost_after_s < LOST_WITHIN_S, lost_after_s
    assert len(to_dead) <= 2 * (PAUSE_EXTRA_COPIES + 1), len(to_dead)  # hold and continue: the copies and one attempt
    assert waited_s < NOT_WAITED_S and sorted(result.landed) == sorted(set(flying.values()) - {dead})
    assert result.faults[str(dead)].kind == "LOST" and set(result.faults) == {str(dead)}
    assert "not landed and disarmed (LOST, last stage" in result.failures[str(dead)]
    records = [item for r in read_flight_log(log_path).records if r["kind"] == "telemetry"
               for item in r["drones"] if item["id"] == str(dead)]
    assert last_heard_stage in (ShowStage.IDLE, ShowStage.WAITING, ShowStage.TAKEOFF)
    assert records[-1]["status"] == "LOST" and records[-1]["stage"] == last_heard_stage  # the last stage heard, kept
    assert retained["status"] == "LOST", retained
