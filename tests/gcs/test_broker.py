"""The local MQTT broker the tests and ``rehearse --stations`` start: each installed broker refuses a
login it does not know and keeps what the stations rely on (retained messages, QoS 1); mosquitto is
chosen when found, amqtt otherwise, and ``DRONESHOW_BROKER`` insists on one."""

from __future__ import annotations

import asyncio
import importlib.util
import os
import shutil
import sys

import aiomqtt
import pytest

import gcs.broker
from gcs.broker import Amqtt, BrokerMissing, Mosquitto, broker_class, local_broker
from planner.errors import InputError

USERS = {"station": "station-pw", "operator": "operator-pw"}
MOSQUITTO_FOUND = shutil.which("mosquitto", path=f"{os.environ.get('PATH', '')}:/usr/sbin") is not None
INSTALLED = [kind for kind, found in ((Mosquitto, MOSQUITTO_FOUND), (Amqtt, importlib.util.find_spec("amqtt") is not None))
             if found]


def hide_mosquitto(monkeypatch, tmp_path) -> None:
    monkeypatch.setenv("PATH", str(tmp_path))
    monkeypatch.setattr(gcs.broker, "SBIN", tmp_path)


@pytest.mark.parametrize("kind", INSTALLED, ids=lambda kind: kind.name)
async def test_each_installed_broker_refuses_unknown_logins_and_delivers_retained_qos1_messages(tmp_path, kind):
    with kind(tmp_path, USERS) as broker:
        for username, password in (("station", "operator-pw"), ("intruder", "station-pw"), (None, None)):
            with pytest.raises(aiomqtt.MqttError):
                async with aiomqtt.Client("127.0.0.1", broker.port, username=username, password=password, timeout=5.0):
                    pass
        async with aiomqtt.Client("127.0.0.1", broker.port, username="station", password="station-pw", timeout=5.0) as station:
            await station.subscribe("droneshow/t/stations/+/phase", qos=1)  # as a station does, before it publishes
            await station.publish("droneshow/t/stations/A/phase", b"show", qos=1, retain=True)
        async with aiomqtt.Client("127.0.0.1", broker.port, username="operator", password="operator-pw", timeout=5.0) as operator:
            await operator.subscribe("droneshow/t/stations/+/phase", qos=1)
            await operator.publish("droneshow/t/stations/Z/phase", b"end", qos=1)  # not retained: marks the end
            heard = []
            async with asyncio.timeout(5.0):
                async for message in operator.messages:
                    heard.append((str(message.topic), message.payload, message.retain, message.qos))
                    if {m[1] for m in heard} == {b"show", b"end"}:
                        break
    # the retained state once, at the subscription's QoS 1: not again at connection (amqtt 0.12 alone would)
    assert sorted(heard) == [("droneshow/t/stations/A/phase", b"show", True, 1), ("droneshow/t/stations/Z/phase", b"end", False, 1)]


def test_mosquitto_is_chosen_when_found_else_amqtt_and_the_environment_variable_insists(tmp_path, monkeypatch):
    monkeypatch.delenv("DRONESHOW_BROKER", raising=False)
    assert broker_class() is (Mosquitto if MOSQUITTO_FOUND else Amqtt)
    monkeypatch.setenv("DRONESHOW_BROKER", "amqtt")
    assert broker_class() is Amqtt and isinstance(local_broker(tmp_path, USERS), Amqtt)
    monkeypatch.setenv("DRONESHOW_BROKER", "rabbitmq")
    with pytest.raises(InputError, match=r"^DRONESHOW_BROKER: expected one of mosquitto, amqtt, got 'rabbitmq'$"):
        broker_class()
    hide_mosquitto(monkeypatch, tmp_path)
    monkeypatch.setenv("DRONESHOW_BROKER", "mosquitto")
    with pytest.raises(BrokerMissing, match=r"mosquitto not found on PATH or in .*apt-get install mosquitto"):
        broker_class()
    monkeypatch.delenv("DRONESHOW_BROKER")
    assert broker_class() is Amqtt
    monkeypatch.setitem(sys.modules, "amqtt", None)
    with pytest.raises(BrokerMissing, match=r"^no MQTT broker: mosquitto not found .*; amqtt is not installed: pip install amqtt"):
        broker_class()
