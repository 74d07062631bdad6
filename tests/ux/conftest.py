"""The operator-experience tests' broker: a real mosquitto per test, with the test module's ``USERS``."""

import pytest
from ux_helpers import Mosquitto


@pytest.fixture
def broker(tmp_path, request):
    mosquitto = Mosquitto(tmp_path, request.module.USERS)
    mosquitto.start()
    yield mosquitto
    mosquitto.stop()
