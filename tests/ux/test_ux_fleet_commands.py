"""Fleet commands between stations (``gcs.mqtt.FleetCommand``): signed, carrying their instant, acted on by
every station in the broker's order (the sender too, once), refused when forged, replayed or unknown;
and their use for one show clock across stations (``gcs.stations.relay_pauses``). A real mosquitto."""

from __future__ import annotations

import asyncio
import json

import aiomqtt
import pytest

from fleet.state import FleetState
from gcs.station_view import OperatorActions, StationView
from gcs.mqtt import FLEET_ECHO_TIMEOUT_S, BrokerConfig, CommandRefused, CommandVerifier, FleetCommand, MqttBridge, sign_fleet_command
from gcs.stations import relay_pauses

from ux_helpers import LocalBroker

KEY = bytes(range(32))
USERS = {"station-a": "pw-a", "station-b": "pw-b", "operator": "pw-op"}
NOTHING = OperatorActions(lambda: None, lambda: None, lambda: None)


def bridge(broker: LocalBroker, name: str) -> MqttBridge:
    user = f"station-{name.lower()}"
    return MqttBridge(StationView(FleetState(), name="duo"), NOTHING, BrokerConfig("127.0.0.1", broker.port, user, USERS[user]),
                      KEY, station=name)


def test_a_fleet_command_is_signed_over_its_instant_and_args_and_a_forged_or_replayed_one_is_refused():
    clock = [1_700_000_000.0]
    verifier = CommandVerifier(KEY, "duo", clock=lambda: clock[0])
    pause = FleetCommand("pause", 1_400_000_123_456, "A", {"by": "operator"})
    payload = sign_fleet_command(KEY, "duo", pause, "n1", ts_ms=int(clock[0] * 1000))
    assert verifier.verify_fleet(payload) == pause
    with pytest.raises(CommandRefused, match="replayed nonce"):
        verifier.verify_fleet(payload)
    for field, value in (("at_gps_ms", pause.at_gps_ms + 1000), ("args", {"by": "station"}), ("station", "B"),
                         ("command", "continue")):
        forged = json.loads(sign_fleet_command(KEY, "duo", pause, f"n-{field}", ts_ms=int(clock[0] * 1000)))
        forged[field] = value
        with pytest.raises(CommandRefused, match="bad signature"):
            verifier.verify_fleet(json.dumps(forged).encode())
    other_key = sign_fleet_command(b"\x07" * 32, "duo", pause, "n2", ts_ms=int(clock[0] * 1000))
    stale = sign_fleet_command(KEY, "duo", pause, "n3", ts_ms=int((clock[0] - 60) * 1000))
    nested = json.loads(sign_fleet_command(KEY, "duo", pause, "n4", ts_ms=int(clock[0] * 1000)))
    nested["args"] = {"by": ["operator"]}
    for bad, why in ((other_key, "bad signature"), (stale, "stale"), (b"\xff", "not JSON"), (b"[1]", "not a JSON object"),
                     (json.dumps(nested).encode(), "malformed fleet command"), (b'{"command": "pause"}', "unsigned")):
        with pytest.raises(CommandRefused, match=why):
            verifier.verify_fleet(bad)


async def test_every_station_acts_on_fleet_commands_in_the_brokers_order_its_own_once_and_refuses_the_rest(broker):
    bridges = {name: bridge(broker, name) for name in ("A", "B")}
    heard: dict[str, list[FleetCommand]] = {"A": [], "B": []}
    for name, b in bridges.items():
        b.on_fleet_command("pause", heard[name].append)
    stop = asyncio.Event()
    tasks = [asyncio.create_task(b.run(stop)) for b in bridges.values()]
    try:
        async with asyncio.timeout(20), aiomqtt.Client("127.0.0.1", broker.port, username="operator",
                                                       password=USERS["operator"]) as spy:
            await spy.subscribe("droneshow/duo/fleet", qos=1)
            await asyncio.gather(*(b.connected.wait() for b in bridges.values()))
            # both stations pause at once, each at its own instant: both act on the same one first
            bridges["A"].send_fleet_command(FleetCommand("pause", 1_000, "A"))
            bridges["B"].send_fleet_command(FleetCommand("pause", 2_000, "B"))
            captured = []
            async for message in spy.messages:
                captured.append(bytes(message.payload))
                if len(captured) == 2:
                    break
            while min(len(h) for h in heard.values()) < 2:
                await asyncio.sleep(0.02)  # polling the handlers, bounded by the timeout
            # a replay of A's, a forged one, and a signed one nobody handles
            from_a = next(p for p in captured if json.loads(p)["station"] == "A")
            await spy.publish("droneshow/duo/fleet", from_a, qos=1)
            forged = json.loads(sign_fleet_command(KEY, "duo", FleetCommand("pause", 3_000, "A"), "n8"))
            forged["at_gps_ms"] += 500
            await spy.publish("droneshow/duo/fleet", json.dumps(forged).encode(), qos=1)
            await spy.publish("droneshow/duo/fleet", sign_fleet_command(KEY, "duo", FleetCommand("dance", 5, "X"), "n9"), qos=1)
            while any(b.counters["fleet_commands_refused"] + b.counters["own_commands_echoed"] < 3 for b in bridges.values()):
                await asyncio.sleep(0.02)  # polling the counters, bounded by the timeout
    finally:
        stop.set()
        await asyncio.wait_for(asyncio.gather(*tasks), 10)
    order = [json.loads(p)["at_gps_ms"] for p in captured]  # as the broker delivered them
    assert [c.at_gps_ms for c in heard["A"]] == [c.at_gps_ms for c in heard["B"]] == order
    assert bridges["A"].counters["fleet_commands_refused"] == 2 and bridges["A"].counters["own_commands_echoed"] == 1
    assert bridges["B"].counters["fleet_commands_refused"] == 3  # A's replay, the forgery, the unknown name
    assert bridges["B"].counters["own_commands_echoed"] == 0
    assert bridges["A"].counters["fleet_commands_unechoed"] == bridges["B"].counters["fleet_commands_unechoed"] == 0


async def test_without_the_brokers_echo_a_station_acts_on_its_own_command_once_and_the_others_get_it_later(broker):
    sender, receiver = bridge(broker, "A"), bridge(broker, "B")
    heard: dict[str, list[int]] = {"A": [], "B": []}
    sender.on_fleet_command("pause", lambda c: heard["A"].append(c.at_gps_ms))
    receiver.on_fleet_command("pause", lambda c: heard["B"].append(c.at_gps_ms))
    loop = asyncio.get_running_loop()
    sent_at = loop.time()
    sender.send_fleet_command(FleetCommand("pause", 7_000, "A"))  # not connected yet
    stop = asyncio.Event()
    tasks = [asyncio.create_task(receiver.run(stop))]
    try:
        async with asyncio.timeout(20):
            while not heard["A"]:
                await asyncio.sleep(0.01)  # polling the handler, bounded by the timeout
            acted_after_s = loop.time() - sent_at
            await receiver.connected.wait()
            tasks.append(asyncio.create_task(sender.run(stop)))
            while not heard["B"] or sender.counters["own_commands_echoed"] < 1:
                await asyncio.sleep(0.02)  # polling, bounded by the timeout
    finally:
        stop.set()
        await asyncio.wait_for(asyncio.gather(*tasks), 10)
    assert FLEET_ECHO_TIMEOUT_S <= acted_after_s < FLEET_ECHO_TIMEOUT_S + 0.5
    assert heard == {"A": [7_000], "B": [7_000]}  # the sender acted once, not again on the late echo
    assert sender.counters["fleet_commands_unechoed"] == 1


class PausingWorkflow:
    """What ``relay_pauses`` needs of a workflow: where the pauses of every station arrive."""

    def __init__(self) -> None:
        self.share_pause = None
        self.pauses: list[tuple[bool, int, bool]] = []

    def fleet_pause(self, resume: bool, at_gps_ms: int, by_operator: bool) -> None:
        self.pauses.append((resume, at_gps_ms, by_operator))


async def test_a_stations_pause_and_continue_reach_every_station_with_their_instant_and_who_asked(broker):
    bridges = {name: bridge(broker, name) for name in ("A", "B")}
    flows = {name: PausingWorkflow() for name in bridges}
    for name in bridges:
        relay_pauses(flows[name], bridges[name], name)
    stop = asyncio.Event()
    tasks = [asyncio.create_task(b.run(stop)) for b in bridges.values()]
    try:
        async with asyncio.timeout(20):
            await asyncio.gather(*(b.connected.wait() for b in bridges.values()))
            flows["A"].share_pause(False, 1_400_000_010_250, True)  # A's operator: hold
            flows["B"].share_pause(True, 1_400_000_020_000, False)  # B: RTK fixed back, continue
            while min(len(f.pauses) for f in flows.values()) < 2:
                await asyncio.sleep(0.02)  # polling, bounded by the timeout
    finally:
        stop.set()
        await asyncio.wait_for(asyncio.gather(*tasks), 10)
    assert flows["A"].pauses == flows["B"].pauses
    assert sorted(flows["A"].pauses) == [(False, 1_400_000_010_250, True), (True, 1_400_000_020_000, False)]
