"""The operator-experience tests' broker: a real MQTT broker per test (mosquitto, else amqtt), with the
test module's ``USERS``."""

import pytest
from ux_helpers import local_broker


@pytest.fixture
def broker(tmp_path, request):
    with local_broker(tmp_path, request.module.USERS) as started:
        yield started
