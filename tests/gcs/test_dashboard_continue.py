"""The operator's continue on the dashboard: the ``c`` key, confirmed, asks the workflow to continue a paused show."""

import asyncio

from fleet.state import FleetState
from gcs.dashboard import Dashboard
from gcs.station_view import OperatorActions, StationView


def test_the_c_key_confirmed_puts_continue_on_the_operator_queue_and_is_not_offered_without_the_action():
    operator: asyncio.Queue[str] = asyncio.Queue()
    dashboard = Dashboard(StationView(FleetState()), OperatorActions.to_queue(operator))
    dashboard.press("c")
    assert operator.empty()  # asks first
    dashboard.press("y")
    assert operator.get_nowait() == "continue"
    remote = Dashboard(StationView(FleetState()), OperatorActions(lambda: None, lambda: None, lambda: None))
    remote.press("c")
    remote.press("y")
    assert remote.pending is None and "CONTINUE" not in remote.status.plain
