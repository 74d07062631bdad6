"""Test-session wide: the pytest header names the MQTT broker the tests start."""

from gcs.broker import broker_class
from planner.errors import InputError


def pytest_report_header(config) -> str:
    try:
        return f"broker: {broker_class().describe()}"
    except InputError as error:  # no broker, or DRONESHOW_BROKER names none: the broker tests will say so too
        return f"broker: {error}"
