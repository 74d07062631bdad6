"""The MQTT bridge against a real mosquitto broker: states of a simulated fleet, signed and forged commands, restarts."""

from __future__ import annotations

import asyncio
import contextlib
import json
import math
import time

import aiomqtt
import numpy as np
import pytest

from fleet import gpstime
from fleet.mavlink.link import MavlinkLink
from fleet.state import DroneId, FleetState
from gcs.operation import show_frame_of
from gcs.rtk import RtkForwarder, file_source
from gcs.workflow import ShowWorkflow, WorkflowOptions
from gcs.station_view import OperatorActions, StationView
from gcs.mqtt import (
    BrokerConfig,
    CommandRefused,
    CommandVerifier,
    MqttBridge,
    MqttConfigError,
    broker_config_from_dict,
    sign_command,
    topic_root,
)
from gcs.retry import Backoff
from sitl.fleet import SimFleet

from ux_helpers import RTCM_CAPTURE, LocalBroker

from showkit import small_assets  # the workflow tests' tiny hover show

KEY = bytes(range(32))
USERS = {"station": "station-pw", "operator": "operator-pw"}


class Recorder:
    """Operator actions that note each call and let a test wait for one."""

    def __init__(self) -> None:
        self.calls: list[str] = []
        self.changed = asyncio.Event()
        self.actions = OperatorActions(lambda: self._note("abort"), lambda: self._note("land"),
                                       lambda: self._note("return"))

    def _note(self, name: str) -> None:
        self.calls.append(name)
        self.changed.set()


def operator_client(broker: LocalBroker, user: str | None = "operator", password: str | None = None) -> aiomqtt.Client:
    return aiomqtt.Client("127.0.0.1", broker.port, username=user, password=password or USERS.get(user or ""),
                          timeout=5.0, identifier=f"test-{user}-{time.monotonic_ns()}")


async def collect(client: aiomqtt.Client, want: int, timeout_s: float, only: set[str] | None = None) -> dict[str, dict]:
    """Payloads by topic until ``want`` distinct topics (of ``only``, when given) arrived."""
    seen: dict[str, dict] = {}
    async with asyncio.timeout(timeout_s):
        async for message in client.messages:
            if only is None or message.topic.value in only:
                seen[message.topic.value] = json.loads(message.payload)
            if len(seen) >= want:
                return seen
    return seen


async def start_bridge(view: StationView, recorder: Recorder, broker: LocalBroker, **kwargs):
    bridge = MqttBridge(view, recorder.actions, BrokerConfig("127.0.0.1", broker.port, "station", USERS["station"]),
                        KEY, **kwargs)
    stop = asyncio.Event()
    task = asyncio.create_task(bridge.run(stop))
    await asyncio.wait_for(bridge.connected.wait(), 10.0)
    return bridge, stop, task


async def test_a_subscriber_sees_every_drone_and_a_signed_abort_is_acted_on(broker):
    recorder = Recorder()
    async with MavlinkLink() as link, SimFleet(3, gcs=link.local_address) as sim:
        assert len(await link.wait_for_drones(3, timeout_s=10.0)) == 3
        await sim.wait_until(lambda f: all(math.isfinite(s.lat_deg) for s in link.fleet.values()), timeout_s=5.0)
        view = StationView(link.fleet, phase=lambda: "show", name="demo")
        bridge, stop, task = await start_bridge(view, recorder, broker, state_period_s=0.2)
        try:
            async with operator_client(broker) as client:
                await client.subscribe(f"{topic_root('demo')}/drones/+/state")
                states = await collect(client, 3, timeout_s=10.0)
                expected = {f"droneshow/demo/drones/127.0.0.1:{port}:{k + 1}/state" for k, (_, port) in enumerate(sim.endpoints)}
                assert set(states) == expected
                assert all(s["lat"] is not None and s["stage"] == 0 and s["age"] < 2.0 for s in states.values())

                await client.subscribe("droneshow/demo/cmd/result")
                await client.subscribe("droneshow/demo/events/command")
                await client.publish("droneshow/demo/cmd", sign_command(KEY, "demo", "abort"), qos=1)
                await asyncio.wait_for(recorder.changed.wait(), 5.0)
                assert recorder.calls == ["abort"]
                replies = await collect(client, 2, timeout_s=5.0,  # the drones' states keep coming meanwhile
                                        only={"droneshow/demo/cmd/result", "droneshow/demo/events/command"})
                assert replies["droneshow/demo/cmd/result"]["accepted"] is True
                assert replies["droneshow/demo/events/command"]["text"] == "abort"
                assert replies["droneshow/demo/events/command"]["source"] == "mqtt"
        finally:
            stop.set()
            await asyncio.wait_for(task, 10.0)
    assert bridge.counters["commands_accepted"] == 1


async def test_a_signed_abort_over_mqtt_lands_a_flying_fleet(broker):
    n = 4
    _, assets = small_assets(n)
    async with MavlinkLink() as link, SimFleet(n, gcs=link.local_address, takeoff=assets.takeoff, origin=assets.origin) as sim:
        rtk = asyncio.create_task(RtkForwarder(link, file_source(RTCM_CAPTURE, period_s=0.5)).run())
        operator: asyncio.Queue[str] = asyncio.Queue()
        flow = ShowWorkflow(link, assets, WorkflowOptions(expected_drones=n), show_frame_of(assets), gpstime.unix_to_gps,
                            operator)
        view = StationView(link.fleet, phase=lambda: flow.phase, start_gps_s=lambda: flow.result.start_gps_s, name="demo")
        bridge = MqttBridge(view, OperatorActions.to_queue(operator),
                            BrokerConfig("127.0.0.1", broker.port, "station", USERS["station"]), KEY)
        stop = asyncio.Event()
        bridge_task = asyncio.create_task(bridge.run(stop))
        show = asyncio.create_task(flow.run())
        try:
            await sim.wait_until(lambda s: all(v.position[2] > 1.5 for v in s.vehicles), timeout_s=60)
            async with operator_client(broker) as client:
                await client.publish("droneshow/demo/cmd", sign_command(KEY, "demo", "abort"), qos=1)
            async with asyncio.timeout(60):
                result = await show
        finally:
            stop.set()
            await asyncio.wait_for(bridge_task, 10.0)
            rtk.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await rtk
        assert result.aborted and bridge.counters["commands_accepted"] == 1
        assert sorted(result.landed) == sorted(result.flying) and len(result.flying) == n
        truth = sim.recorder.arrays()
        # the show paused in step and every drone came down on the planned landing (gcs.landing), on its own spot
        slots = [{d.port: s for d, s in result.mapping.slots.items()}[port] for _, port in sim.endpoints]
        assert np.linalg.norm(truth["positions"][-1, :, :2] - assets.takeoff[slots, :2], axis=1).max() < 0.3


async def test_forged_replayed_and_unauthenticated_commands_do_nothing(broker, caplog):
    recorder = Recorder()
    view = StationView(FleetState(), name="demo")
    bridge, stop, task = await start_bridge(view, recorder, broker)
    try:
        forged = [
            sign_command(b"\x01" * 32, "demo", "abort"),  # the wrong key
            json.dumps({"show": "demo", "command": "abort", "ts_ms": int(time.time() * 1000), "nonce": "n1"}).encode(),
            sign_command(KEY, "demo", "abort", ts_ms=int((time.time() - 300) * 1000)),  # stale
            sign_command(KEY, "other-show", "abort"),
            b"\xff not json",
        ]
        signed = sign_command(KEY, "demo", "land")
        async with operator_client(broker) as client:
            await client.subscribe("droneshow/demo/cmd/result")
            for payload in forged:
                await client.publish("droneshow/demo/cmd", payload, qos=1)
            await client.publish("droneshow/demo/cmd", signed, qos=1)
            await client.publish("droneshow/demo/cmd", signed, qos=1)  # replayed
            verdicts = []
            async with asyncio.timeout(10.0):
                async for message in client.messages:
                    verdicts.append(json.loads(message.payload))
                    if len(verdicts) == len(forged) + 2:
                        break
        assert [v["accepted"] for v in verdicts] == [False] * len(forged) + [True, False]
        reasons = [v.get("reason", "") for v in verdicts]
        assert reasons[0] == "bad signature" and reasons[1] == "unsigned (no hmac)"
        assert reasons[2].startswith("stale") and reasons[-1] == "replayed nonce"
        assert recorder.calls == ["land"]  # only the one genuine command
        assert "mqtt: command refused: bad signature" in caplog.text

        for user, password in ((None, None), ("operator", "wrong")):  # the broker refuses the login itself
            with pytest.raises(aiomqtt.MqttError):
                async with operator_client(broker, user, password) as client:
                    await client.publish("droneshow/demo/cmd", sign_command(KEY, "demo", "abort"), qos=1)
        assert recorder.calls == ["land"]
    finally:
        stop.set()
        await asyncio.wait_for(task, 10.0)


async def test_the_bridge_reconnects_after_a_broker_restart(broker):
    recorder = Recorder()
    fleet = FleetState()
    fleet.record(DroneId("127.0.0.1", 40001, 1)).last_seen_s = time.monotonic()
    view = StationView(fleet, phase=lambda: "show", name="demo")
    fast = Backoff(max_retries=30, base_timeout_s=0.2, factor=1.5, max_timeout_s=1.0)
    bridge, stop, task = await start_bridge(view, recorder, broker, state_period_s=0.2, reconnect=fast)
    try:
        broker.stop()
        async with asyncio.timeout(10.0):
            while bridge.connected.is_set():
                await asyncio.sleep(0.05)  # no disconnect notification to await; poll, bounded
        view.emit("alert", "raised while the broker was away")
        broker.start()
        async with asyncio.timeout(15.0):
            while bridge.counters["connections"] < 2:
                await asyncio.sleep(0.05)
        assert not task.done()  # the bridge rode it out
        async with operator_client(broker) as client:
            await client.subscribe("droneshow/demo/drones/+/state")
            await client.subscribe("droneshow/demo/events/alert")
            await client.publish("droneshow/demo/cmd", sign_command(KEY, "demo", "return"), qos=1)
            seen = await collect(client, 1, timeout_s=5.0)
            assert "droneshow/demo/drones/127.0.0.1:40001:1/state" in seen
            await asyncio.wait_for(recorder.changed.wait(), 5.0)
        assert recorder.calls == ["return"]
        assert bridge.counters["connection_failures"] >= 1
    finally:
        stop.set()
        await asyncio.wait_for(task, 10.0)


async def test_the_bridge_gives_up_after_bounded_retries():
    recorder = Recorder()
    bridge = MqttBridge(StationView(FleetState(), name="demo"), recorder.actions, BrokerConfig("127.0.0.1", 1, timeout_s=1.0),
                        KEY, reconnect=Backoff(max_retries=2, base_timeout_s=0.01, factor=1.0, max_timeout_s=0.01))
    await asyncio.wait_for(bridge.run(asyncio.Event()), 10.0)
    assert bridge.counters["connection_failures"] == 3  # the first attempt and max_retries more


def test_verifier_window_and_bad_config():
    clock = [1_700_000_000.0]
    verifier = CommandVerifier(KEY, "demo", max_age_s=30.0, clock=lambda: clock[0])
    payload = sign_command(KEY, "demo", "abort", ts_ms=int(clock[0] * 1000), nonce="abc")
    assert verifier.verify(payload) == "abort"
    with pytest.raises(CommandRefused, match="replayed"):
        verifier.verify(payload)
    clock[0] += 31.0
    with pytest.raises(CommandRefused, match="stale"):
        verifier.verify(payload)
    with pytest.raises(CommandRefused, match="malformed"):
        verifier.verify(sign_command(KEY, "demo", "selfdestruct"))
    with pytest.raises(MqttConfigError, match="topic level"):
        topic_root("a/b")
    with pytest.raises(MqttConfigError, match="16 bytes"):
        CommandVerifier(b"short", "demo")


def test_broker_config_from_the_fleet_file():
    config = broker_config_from_dict({"host": "127.0.0.2", "port": 8883, "username": "station", "password": "pw"})
    assert config == BrokerConfig("127.0.0.2", 8883, "station", "pw")
    assert broker_config_from_dict({"username": "u", "password": "p"}).host == "127.0.0.1"
    for raw, key in [({"username": "u"}, "mqtt.password"), ({"username": "u", "password": "p", "port": 0}, "mqtt.port"),
                     ({"username": "u", "password": "p", "tls": True}, "mqtt.tls"), ({"username": "", "password": "p"}, "mqtt.username"),
                     ("broker", "mqtt")]:
        with pytest.raises(MqttConfigError, match=key.replace(".", r"\.")):
            broker_config_from_dict(raw)
